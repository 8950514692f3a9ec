//! Geometric maps of the plane: similarity, affine and radial-basis maps
//! (DESIGN.md §1), their fitting, composition and inversion.
//!
//! A [`Transform`] maps points; the warp engine evaluates it per pixel. The
//! radial-basis system is solved in f64 with a pivoted factorisation, and
//! every degenerate input returns an [`Error`](crate::Error), never a NaN.

pub mod affine;
pub mod inverse;
pub mod kernel;
pub mod piecewise;
pub mod rbf;

pub use affine::Affine2;
pub use kernel::Kernel;
pub use piecewise::PiecewiseAffine;
pub use rbf::{
    merge_coincident, FitReport, Merged, PerAnchor, RbfMap, RbfParams, RbfSystem, SystemCache,
    Units, RCOND_MIN,
};

use crate::error::Result;
use crate::landmarks::Point;
use nalgebra::Matrix2;

/// Which family of map to fit.
#[derive(Debug, Clone, PartialEq)]
pub enum Model {
    /// Rotation, uniform scale and translation (4 dof): exact from 2 points,
    /// Umeyama least squares from more; never a reflection.
    Similarity,
    /// General affine (6 dof): exact from 3 points, least squares from more.
    Affine,
    /// Affine part plus radial terms, with the given kernel and parameters.
    Rbf(RbfParams),
    /// One affine map per triangle of the Delaunay triangulation of the
    /// domain points, continued outside their hull (see [`piecewise`]).
    PiecewiseAffine,
}

/// A fitted map of the plane.
#[derive(Debug, Clone, PartialEq)]
pub enum Transform {
    /// A similarity or affine map.
    Affine(Affine2),
    /// A radial-basis map.
    Rbf(RbfMap),
    /// A piecewise-affine map over a triangulation (boxed: it is large).
    PiecewiseAffine(Box<PiecewiseAffine>),
    /// `Compose(vec![a, b])` applies `a` first, then `b`.
    Compose(Vec<Transform>),
}

impl Transform {
    /// Maps one point.
    pub fn apply(&self, p: Point) -> Point {
        match self {
            Transform::Affine(a) => a.apply(p),
            Transform::Rbf(r) => r.apply(p),
            Transform::PiecewiseAffine(m) => m.apply(p),
            Transform::Compose(ts) => ts.iter().fold(p, |q, t| t.apply(q)),
        }
    }

    /// The Jacobian matrix `∂T/∂(x, y)` at `p` (rows: output u, v).
    pub fn jacobian(&self, p: Point) -> Matrix2<f64> {
        match self {
            Transform::Affine(a) => a.linear(),
            Transform::Rbf(r) => r.jacobian(p),
            Transform::PiecewiseAffine(m) => m.jacobian(p),
            Transform::Compose(ts) => {
                let mut q = p;
                let mut j = Matrix2::identity();
                for t in ts {
                    j = t.jacobian(q) * j;
                    q = t.apply(q);
                }
                j
            }
        }
    }

    /// `self` then `next`.
    pub fn then(self, next: Transform) -> Transform {
        let mut v = match self {
            Transform::Compose(v) => v,
            t => vec![t],
        };
        match next {
            Transform::Compose(w) => v.extend(w),
            t => v.push(t),
        }
        Transform::Compose(v)
    }

    /// The inverse map, where it has a closed form (affine maps and
    /// compositions of them). Radial and piecewise-affine maps are inverted
    /// point by point with [`Transform::invert_point`].
    pub fn inverse(&self) -> Result<Transform> {
        inverse::inverse(self)
    }

    /// Finds `p` with `T(p) = q` by damped Newton iteration (exact for affine
    /// and piecewise-affine maps). Returns [`crate::Error::NotConverged`] where it does not converge.
    pub fn invert_point(&self, q: Point) -> Result<Point> {
        inverse::invert_point(self, q)
    }

    /// The affine part, if this map is affine.
    pub fn as_affine(&self) -> Option<&Affine2> {
        match self {
            Transform::Affine(a) => Some(a),
            _ => None,
        }
    }
}

/// [`fit`], with a radial map's anchors within `merge` px of each other in
/// `src` merged first when `merge` is given ([`merge_coincident`]; `Some(0.0)`
/// merges exact duplicates only, which no radial fit takes twice); λ and σ
/// follow, [`Merged::checked_params`] (one value per point, or per merged
/// anchor). The merge is returned when it joined any.
/// Without `merge`, and for other models, the points are fitted as they are
/// (coincident radial anchors are then an error).
pub fn fit_merging(
    model: &Model,
    src: &[Point],
    dst: &[Point],
    merge: Option<f64>,
) -> Result<(Transform, Option<Merged>)> {
    match (model, merge) {
        (Model::Rbf(p), Some(tol)) => {
            let m = merge_coincident(src, dst, tol);
            let t = fit(&Model::Rbf(m.checked_params(p)?), &m.src, &m.dst)?;
            Ok((t, Some(m).filter(|m| !m.groups.is_empty())))
        }
        _ => Ok((fit(model, src, dst)?, None)),
    }
}

/// Fits a map of family `model` sending `src[i]` to `dst[i]`.
pub fn fit(model: &Model, src: &[Point], dst: &[Point]) -> Result<Transform> {
    match model {
        Model::Similarity => Affine2::fit_similarity(src, dst).map(Transform::Affine),
        Model::Affine => Affine2::fit_affine(src, dst).map(Transform::Affine),
        Model::Rbf(params) => RbfMap::fit(src, dst, params).map(Transform::Rbf),
        Model::PiecewiseAffine => {
            PiecewiseAffine::fit(src, dst).map(|m| Transform::PiecewiseAffine(Box::new(m)))
        }
    }
}
