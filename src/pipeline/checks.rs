//! Checks on the inputs and the fitted maps, beyond what the readers and
//! the solver already refuse: landmarks far outside their image, EXIF
//! orientation mismatches, outlier shapes, and folds in the map.

use crate::landmarks::{Point, Shape};
use crate::template::procrustes;
use crate::transform::{Affine2, Transform};

/// A landmark may lie outside its image (a chin below the frame), but one
/// more than this fraction of the image's larger side beyond an edge is
/// taken for an error in the landmark file.
pub const FAR_OUTSIDE: f64 = 0.5;

/// The first landmark far outside a `w × h` image (see [`FAR_OUTSIDE`]).
pub fn far_outside(shape: &Shape, w: u32, h: u32) -> Option<(usize, Point)> {
    let m = FAR_OUTSIDE * w.max(h) as f64;
    shape.points.iter().copied().enumerate().find(|(_, p)| {
        !(p.x >= -m && p.y >= -m && p.x <= w as f64 - 1.0 + m && p.y <= h as f64 - 1.0 + m)
    })
}

/// Fraction of points inside a `w × h` image.
pub fn fraction_inside(shape: &Shape, w: u32, h: u32) -> f64 {
    if shape.is_empty() {
        return 1.0;
    }
    let inside = shape
        .points
        .iter()
        .filter(|p| p.x >= -0.5 && p.y >= -0.5 && p.x <= w as f64 - 0.5 && p.y <= h as f64 - 0.5)
        .count();
    inside as f64 / shape.len() as f64
}

/// Radial-basis systems whose reciprocal condition estimate is below this
/// get a warning (an error under `--strict`); the solver itself refuses
/// systems below [`crate::transform::rbf::RCOND_MIN`].
pub const RCOND_WARN: f64 = 1e-10;

/// Robust z-scores above this flag a face as an outlier. Conservative on
/// purpose (Iglewicz & Hoaglin suggest 3.5): natural variation among the
/// 102 clean London faces reaches z = 4.1, while a detector's gross error
/// (a mouth put on the chin) scores far higher.
pub const OUTLIER_Z: f64 = 5.0;

/// Outlier scores of each shape's Procrustes residual: the rms distance
/// between the shape, normalised and aligned by a least-squares similarity,
/// and the generalised-Procrustes mean of all `shapes`;
/// `z = 0.6745 (r − median) / MAD`. `None` for shapes that could not be
/// measured, and for every shape when fewer than 5 share the point count
/// of the first or the residuals do not vary.
pub fn outlier_scores(shapes: &[Shape]) -> Vec<Option<OutlierScore>> {
    let mut out = vec![None; shapes.len()];
    let Some(n) = shapes.first().map(|s| s.len()) else {
        return out;
    };
    let idx: Vec<usize> = (0..shapes.len())
        .filter(|&i| shapes[i].len() == n)
        .collect();
    if idx.len() < 5 {
        return out;
    }
    let subset: Vec<Shape> = idx.iter().map(|&i| shapes[i].clone()).collect();
    let Ok(mean) = procrustes::gpa_mean(&subset) else {
        return out;
    };
    let mut res: Vec<(usize, f64)> = Vec::new();
    for &i in &idx {
        let Ok(s) = procrustes::normalise(&shapes[i]) else {
            continue;
        };
        let Ok(t) = Affine2::fit_similarity(&s.points, &mean.points) else {
            continue;
        };
        let r = (s
            .points
            .iter()
            .zip(&mean.points)
            .map(|(p, q)| (t.apply(*p) - q).norm_squared())
            .sum::<f64>()
            / n as f64)
            .sqrt();
        res.push((i, r));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let m = v.len() / 2;
        if v.len() % 2 == 1 {
            v[m]
        } else {
            0.5 * (v[m - 1] + v[m])
        }
    };
    let mut rs: Vec<f64> = res.iter().map(|r| r.1).collect();
    if rs.is_empty() {
        return out;
    }
    let med = median(&mut rs);
    let mut dev: Vec<f64> = res.iter().map(|r| (r.1 - med).abs()).collect();
    let mad = median(&mut dev);
    if mad.is_nan() || mad <= 0.0 {
        return out;
    }
    for (i, r) in res {
        out[i] = Some(OutlierScore {
            z: 0.6745 * (r - med) / mad,
            ratio: if med > 0.0 { r / med } else { f64::INFINITY },
        });
    }
    out
}

/// How far one face's Procrustes residual stands out from the set's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutlierScore {
    /// Robust z-score, `0.6745 (r − median) / MAD`.
    pub z: f64,
    /// The residual over the median residual.
    pub ratio: f64,
}

/// A residual must also be this many times the median to count as an
/// outlier, so that a set of near-identical faces (a tiny MAD) does not
/// flag ordinary variation.
pub const OUTLIER_RATIO: f64 = 2.0;

impl OutlierScore {
    /// Both criteria: `z >` [`OUTLIER_Z`] and `ratio >` [`OUTLIER_RATIO`].
    pub fn is_outlier(&self) -> bool {
        self.z > OUTLIER_Z && self.ratio > OUTLIER_RATIO
    }
}

/// The fraction of the `w × h` canvas where the map folds (its Jacobian
/// determinant is not positive), sampled on a grid of about 64 × 64 points.
/// Similarities never fold; an affine map folds everywhere or nowhere.
pub fn folded_fraction(map: &Transform, w: u32, h: u32) -> f64 {
    if let Transform::Affine(a) = map {
        return if a.det() > 0.0 { 0.0 } else { 1.0 };
    }
    let step = (w.max(h) as f64 / 64.0).max(1.0);
    let (nx, ny) = (
        (w as f64 / step).ceil() as usize,
        (h as f64 / step).ceil() as usize,
    );
    let mut folded = 0usize;
    for j in 0..ny {
        for i in 0..nx {
            let p = Point::new((i as f64 + 0.5) * step - 0.5, (j as f64 + 0.5) * step - 0.5);
            if map.jacobian(p).determinant() <= 0.0 {
                folded += 1;
            }
        }
    }
    folded as f64 / (nx * ny) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_outside_threshold() {
        let s = Shape::new(vec![Point::new(10.0, 10.0), Point::new(-40.0, 50.0)]);
        assert_eq!(far_outside(&s, 100, 100), None);
        let s = Shape::new(vec![Point::new(10.0, 10.0), Point::new(170.0, 50.0)]);
        assert_eq!(far_outside(&s, 100, 100).map(|x| x.0), Some(1));
        let s = Shape::new(vec![Point::new(f64::NAN, 10.0)]);
        assert!(far_outside(&s, 100, 100).is_some());
    }

    #[test]
    fn outlier_is_flagged() {
        let base = [
            (0.0, 0.0),
            (10.0, 0.0),
            (5.0, 8.0),
            (2.0, 12.0),
            (8.0, 12.0),
            (5.0, 16.0),
        ];
        let mut shapes = Vec::new();
        for k in 0..12 {
            let j = 0.05 * ((k * 7 % 5) as f64 - 2.0);
            shapes.push(Shape::new(
                base.iter()
                    .enumerate()
                    .map(|(i, &(x, y))| Point::new(x + j * i as f64, y - j))
                    .collect(),
            ));
        }
        // Mouth on the chin.
        let mut bad = shapes[0].clone();
        bad.points[5] = Point::new(5.0, 30.0);
        shapes.push(bad);
        let z = outlier_scores(&shapes);
        assert!(z[12].unwrap().is_outlier(), "{z:?}");
        assert!(z[..12].iter().all(|v| !v.unwrap().is_outlier()), "{z:?}");
    }

    #[test]
    fn affine_fold() {
        let flip = Transform::Affine(Affine2 {
            m: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        });
        assert_eq!(folded_fraction(&flip, 10, 10), 1.0);
        assert_eq!(
            folded_fraction(&Transform::Affine(Affine2::identity()), 10, 10),
            0.0
        );
    }
}
