//! Radial-basis maps: an affine part plus radial terms, exact or regularised.

use super::Kernel;
use crate::error::Result;
use crate::landmarks::Point;
use nalgebra::Matrix2;

/// A parameter given once for all anchors or once per anchor.
#[derive(Debug, Clone, PartialEq)]
pub enum PerAnchor {
    /// One value for every anchor.
    Global(f64),
    /// One value per anchor, in anchor order.
    Each(Vec<f64>),
}

/// Units of λ, σ and c.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Units {
    /// Pixels: λ, σ and c go into the system as given.
    Raw,
    /// Independent of the image size, on a `w × h` canvas:
    /// `λ_raw = λ · N · 10⁻⁴ · w · h`, and σ, c scale with `√(w·h)`.
    Normalized {
        /// Canvas width in pixels.
        w: f64,
        /// Canvas height in pixels.
        h: f64,
    },
}

/// How to fit a radial-basis map.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfParams {
    /// The kernel.
    pub kernel: Kernel,
    /// Gaussian σ (ignored by other kernels).
    pub sigma: PerAnchor,
    /// Regularisation λ added to the diagonal of G (0 = exact interpolation).
    pub lambda: PerAnchor,
    /// Units of λ, σ and c.
    pub units: Units,
}

/// A fitted radial-basis map `T(x) = Σ a_i g_i(|x − x_i|) + A·[x, y, 1]`.
/// All lengths are raw pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfMap {
    /// The kernel, with c in raw pixels.
    pub kernel: Kernel,
    /// The anchors `x_i` (the map's domain points).
    pub centres: Vec<Point>,
    /// Per-anchor σ in raw pixels (Gaussian), empty for other kernels.
    pub sigma: Vec<f64>,
    /// Radial weights `a_i`, one `[a_u, a_v]` per anchor.
    pub weights: Vec<[f64; 2]>,
    /// The affine part, `[[c0, c1, c2] for u, [c0, c1, c2] for v]`: `u = c0 + c1·x + c2·y`.
    pub affine: [[f64; 3]; 2],
}

impl RbfMap {
    /// Fits the map sending `src[i]` to `dst[i]`.
    pub fn fit(_src: &[Point], _dst: &[Point], _params: &RbfParams) -> Result<Self> {
        todo!()
    }
    /// Maps one point.
    pub fn apply(&self, _p: Point) -> Point {
        todo!()
    }
    /// The Jacobian at `p`.
    pub fn jacobian(&self, _p: Point) -> Matrix2<f64> {
        todo!()
    }
}

/// Anchors merged because they coincide in the map's domain.
#[derive(Debug, Clone, PartialEq)]
pub struct Merged {
    /// The surviving anchors.
    pub src: Vec<Point>,
    /// Their targets (the mean of the merged targets).
    pub dst: Vec<Point>,
    /// Groups of original indices that were merged (only groups of 2 or more).
    pub groups: Vec<Vec<usize>>,
    /// For each original index, the index of the surviving anchor it went into.
    pub index_of: Vec<usize>,
}

/// Merges anchors of `src` closer than `tol` px into one anchor whose target
/// is the mean of their targets.
pub fn merge_coincident(_src: &[Point], _dst: &[Point], _tol: f64) -> Merged {
    todo!()
}
