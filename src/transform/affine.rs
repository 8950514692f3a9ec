//! Similarity and affine maps: `[u, v] = M · [x, y, 1]`.

use crate::error::Result;
use crate::landmarks::Point;
use nalgebra::Matrix2;

/// A 2×3 affine matrix `M`, `dst = M · [x, y, 1]`. Similarities are the
/// affine maps whose linear part is a scaled rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine2 {
    /// Row-major 2×3 matrix: `[[a, b, tx], [c, d, ty]]`.
    pub m: [[f64; 3]; 2],
}

impl Affine2 {
    /// The identity map.
    pub fn identity() -> Self {
        Affine2 {
            m: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        }
    }
    /// Maps a point.
    #[inline]
    pub fn apply(&self, p: Point) -> Point {
        let m = &self.m;
        Point::new(
            m[0][0] * p.x + m[0][1] * p.y + m[0][2],
            m[1][0] * p.x + m[1][1] * p.y + m[1][2],
        )
    }
    /// The linear part.
    pub fn linear(&self) -> Matrix2<f64> {
        Matrix2::new(self.m[0][0], self.m[0][1], self.m[1][0], self.m[1][1])
    }
    /// Least-squares similarity (Umeyama, never a reflection); exact from 2 points.
    pub fn fit_similarity(_src: &[Point], _dst: &[Point]) -> Result<Self> {
        todo!()
    }
    /// Least-squares affine; exact from 3 points.
    pub fn fit_affine(_src: &[Point], _dst: &[Point]) -> Result<Self> {
        todo!()
    }
}
