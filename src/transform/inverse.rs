//! Inverse maps: closed form for affine maps, Newton for radial ones.

use super::{Affine2, RbfMap, Transform};
use crate::error::{At, Error, Result};
use crate::landmarks::Point;
use nalgebra::{Matrix2, Vector2};

/// Newton stops when `|T(p) − q|` is at most this many pixels.
pub const NEWTON_TOL: f64 = 1e-9;
/// Most Newton iterations per map before [`Error::NotConverged`].
pub const NEWTON_MAX_ITER: usize = 50;

/// Closed-form inverse (affine and compositions of affine maps).
///
/// A composition of affine maps is collapsed into one [`Transform::Affine`].
/// Fails with [`Error::Invalid`] for anything containing a radial-basis map
/// (use [`invert_point`]) and with [`Error::Degenerate`] for a singular
/// affine map.
pub fn inverse(t: &Transform) -> Result<Transform> {
    Ok(Transform::Affine(collapse(t)?.inverse()?))
}

/// The single affine map equal to `t`, or the radial-basis error.
fn collapse(t: &Transform) -> Result<Affine2> {
    match t {
        Transform::Affine(a) => Ok(*a),
        Transform::Rbf(_) => Err(Error::Invalid(
            "radial-basis maps have no closed-form inverse; invert points with invert_point".into(),
        )),
        Transform::PiecewiseAffine(_) => Err(Error::Invalid(
            "piecewise-affine maps are inverted piece by piece; invert points with invert_point"
                .into(),
        )),
        Transform::Compose(ts) => {
            let mut acc = Affine2::identity();
            for t in ts {
                acc = acc.then(&collapse(t)?);
            }
            Ok(acc)
        }
    }
}

/// Newton inversion of one point: finds `p` with `T(p) = q`.
///
/// - Affine: the closed-form inverse (exact).
/// - Radial-basis: damped Newton on `T(p) − q = 0` with the analytic
///   Jacobian, started from the inverse of the map's affine part; each step
///   is halved until the residual drops. Converges when the residual is at
///   most [`NEWTON_TOL`] px, else [`Error::NotConverged`] after
///   [`NEWTON_MAX_ITER`] iterations or where the Jacobian is singular.
/// - Piecewise-affine: exact, piece by piece ([`super::PiecewiseAffine::invert_point`]).
/// - Composition: each map inverted in turn, from the last back to the first.
///
/// Where the map folds, Newton finds one of the preimages, the one nearest
/// (in the Newton sense) to the affine starting point.
pub fn invert_point(t: &Transform, q: Point) -> Result<Point> {
    if !(q.x.is_finite() && q.y.is_finite()) {
        return Err(Error::Invalid(format!(
            "cannot invert the non-finite point ({}, {})",
            q.x, q.y
        )));
    }
    match t {
        Transform::Affine(a) => Ok(a.inverse()?.apply(q)),
        Transform::Rbf(r) => newton(r, q),
        Transform::PiecewiseAffine(m) => m.invert_point(q),
        Transform::Compose(ts) => ts.iter().rev().try_fold(q, |q, t| invert_point(t, q)),
    }
}

/// Newton inversion of one point started from `guess` (for radial-basis
/// maps; other maps are inverted exactly and ignore it). Where the map folds
/// and `q` has several preimages, this finds the one nearest the guess: the
/// pipeline starts each landmark at its template position, which is the
/// exact answer for an interpolated anchor.
pub fn invert_point_near(t: &Transform, q: Point, guess: Point) -> Result<Point> {
    match t {
        Transform::Rbf(r) if guess.x.is_finite() && guess.y.is_finite() => newton_from(r, q, guess),
        t => invert_point(t, q),
    }
}

fn newton(r: &RbfMap, q: Point) -> Result<Point> {
    // Start from the affine part's inverse: exact where the radial terms
    // vanish, and a good guess for the smooth warps of faces.
    let start = r.affine_part().inverse().map(|a| a.apply(q)).unwrap_or(q);
    newton_from(r, q, start)
}

fn newton_from(r: &RbfMap, q: Point, start: Point) -> Result<Point> {
    let mut p = start;
    let (mut tp, mut j) = r.apply_with_jacobian(p);
    let mut res = (tp - q).norm();
    for _ in 0..NEWTON_MAX_ITER {
        if res <= NEWTON_TOL {
            return Ok(p);
        }
        let step = solve2(&j, &(q - tp)).ok_or_else(|| {
            Error::NotConverged(format!(
                "inverting the radial-basis map at {}: its Jacobian is singular at {} (the map folds there); residual {res:.3e} px",
                At(q.x, q.y, 4),
                At(p.x, p.y, 4)
            ))
        })?;
        // Damping: halve the step until the residual decreases.
        let mut t = 1.0;
        let mut accepted = false;
        for _ in 0..40 {
            let cand = p + step * t;
            let (tc, jc) = r.apply_with_jacobian(cand);
            let rc = (tc - q).norm();
            if rc < res || rc <= NEWTON_TOL {
                (p, tp, j, res) = (cand, tc, jc, rc);
                accepted = true;
                break;
            }
            t *= 0.5;
        }
        if !accepted {
            // No step reduces the residual: rounding floor or a fold.
            break;
        }
    }
    if res <= NEWTON_TOL {
        return Ok(p);
    }
    Err(Error::NotConverged(format!(
        "inverting the radial-basis map at {}: stopped at {} with residual {res:.3e} px (tolerance {NEWTON_TOL:e} px)",
        At(q.x, q.y, 4),
        At(p.x, p.y, 4)
    )))
}

/// Solves the 2×2 system `j · x = b`, or `None` when `j` is singular
/// relative to its size.
fn solve2(j: &Matrix2<f64>, b: &Vector2<f64>) -> Option<Vector2<f64>> {
    let det = j[(0, 0)] * j[(1, 1)] - j[(0, 1)] * j[(1, 0)];
    let norm2 = j.norm_squared();
    if !det.is_finite() || det.abs() <= 1e-14 * norm2 || norm2 == 0.0 {
        return None;
    }
    Some(Vector2::new(
        (j[(1, 1)] * b.x - j[(0, 1)] * b.y) / det,
        (j[(0, 0)] * b.y - j[(1, 0)] * b.x) / det,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transform::{Kernel, PerAnchor, RbfParams, Units};

    fn tps_map(bump: f64) -> RbfMap {
        let mut s = Vec::new();
        let mut d = Vec::new();
        for j in 0..4 {
            for i in 0..4 {
                let p = Point::new(i as f64 * 100.0, j as f64 * 100.0);
                s.push(p);
                d.push(Point::new(
                    1.1 * p.x + bump * (p.y * 0.02).sin() + 5.0,
                    0.9 * p.y + bump * (p.x * 0.03).cos(),
                ));
            }
        }
        let params = RbfParams {
            kernel: Kernel::ThinPlate,
            sigma: PerAnchor::Global(1.0),
            lambda: PerAnchor::Global(0.0),
            units: Units::Raw,
        };
        RbfMap::fit(&s, &d, &params).unwrap()
    }

    #[test]
    fn affine_inverse_is_exact() {
        let a = Affine2 {
            m: [[1.2, 0.3, -4.0], [-0.2, 0.9, 7.0]],
        };
        let t = Transform::Affine(a);
        let p = Point::new(12.0, -30.0);
        let back = t.invert_point(a.apply(p)).unwrap();
        assert!((back - p).norm() < 1e-12);
        let inv = t.inverse().unwrap();
        assert!((inv.apply(a.apply(p)) - p).norm() < 1e-12);
    }

    #[test]
    fn composition_of_affine_maps_inverts_in_closed_form() {
        let a = Transform::Affine(Affine2 {
            m: [[1.2, 0.3, -4.0], [-0.2, 0.9, 7.0]],
        });
        let b =
            Transform::Affine(Affine2::translation(3.0, 4.0).compose(&Affine2::rotation_by(1.0)));
        let ab = a.clone().then(b);
        let p = Point::new(5.0, 6.0);
        let inv = ab.inverse().unwrap();
        assert!(matches!(inv, Transform::Affine(_)));
        assert!((inv.apply(ab.apply(p)) - p).norm() < 1e-12);
        assert!((ab.invert_point(ab.apply(p)).unwrap() - p).norm() < 1e-12);
        assert!(Transform::Compose(vec![]).inverse().unwrap().apply(p) == p);
    }

    #[test]
    fn radial_maps_have_no_closed_form_inverse() {
        let t = Transform::Rbf(tps_map(10.0));
        let nested = Transform::Affine(Affine2::identity()).then(t.clone());
        for t in [t, nested] {
            match t.inverse() {
                Err(Error::Invalid(m)) => {
                    assert_eq!(m, "radial-basis maps have no closed-form inverse; invert points with invert_point")
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn singular_affine_map_fails_to_invert() {
        let t = Transform::Affine(Affine2::scaling(0.0));
        assert!(matches!(t.inverse(), Err(Error::Degenerate(_))));
        assert!(matches!(
            t.invert_point(Point::new(1.0, 1.0)),
            Err(Error::Degenerate(_))
        ));
    }

    #[test]
    fn newton_inverts_a_smooth_thin_plate_map() {
        let t = Transform::Rbf(tps_map(15.0));
        for p in [
            Point::new(50.0, 50.0),
            Point::new(250.0, 120.0),
            Point::new(0.0, 300.0),
        ] {
            let q = t.apply(p);
            let back = t.invert_point(q).unwrap();
            assert!((t.apply(back) - q).norm() <= NEWTON_TOL);
            assert!((back - p).norm() < 1e-8, "{p} -> {q} -> {back}");
        }
        // Through a composition: RBF then affine.
        let c = t.clone().then(Transform::Affine(Affine2::rotation_by(0.2)));
        let p = Point::new(120.0, 80.0);
        assert!((c.invert_point(c.apply(p)).unwrap() - p).norm() < 1e-8);
    }

    #[test]
    fn newton_reports_failure_where_the_map_folds() {
        // Zero the u part: u ≡ 0, so the Jacobian is singular everywhere and
        // Newton must fail with a message, not return garbage.
        let mut m = tps_map(0.0);
        m.affine = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        for w in &mut m.weights {
            w[0] = 0.0;
        }
        match Transform::Rbf(m).invert_point(Point::new(10.0, 10.0)) {
            Err(Error::NotConverged(msg)) => assert!(msg.contains("(10.0000, 10.0000)"), "{msg}"),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            Transform::Rbf(tps_map(1.0)).invert_point(Point::new(f64::NAN, 0.0)),
            Err(Error::Invalid(_))
        ));
    }
}
