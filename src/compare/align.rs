//! Fitting one mode to one face and carrying its landmarks into the
//! template frame, robustly enough to score every mode.
//!
//! Unlike [`crate::pipeline::align_face`], this works in the template's
//! scheme throughout (a face in another scheme is first converted by the
//! template's derive rule) and carries only the landmarks asked for. For a
//! map without a closed-form inverse, landmark `i` is found by damped Newton
//! started from template point `i`, which an interpolating map sends
//! (almost) onto face point `i`; only if that fails is
//! [`Transform::invert_point`] (started from the affine part) tried. This
//! converges for the strongly curved Gaussian maps where the affine start
//! does not.

use crate::error::{Error, Result};
use crate::landmarks::{Point, Shape};
use crate::template::{Selection, Template};
use crate::transform::{self, merge_coincident, Model, Transform};

/// Newton residual accepted when carrying landmarks, px: far below any
/// error a comparison reports.
pub const CARRY_TOL: f64 = 1e-6;

/// A fitted mode for one face.
#[derive(Debug, Clone)]
pub struct Fit {
    /// Output (template canvas) → face image.
    pub map: Transform,
    /// The face in the template's scheme.
    pub face: Shape,
}

/// Fits `model` (normalised units already resolved) from the template's
/// points `sel` to the face's. Radial-basis anchors closer than `merge` px
/// in the template are merged (targets averaged) as the pipeline does.
pub fn fit(
    face: &Shape,
    template: &Template,
    model: &Model,
    sel: &Selection,
    merge: f64,
) -> Result<Fit> {
    let face = template.to_scheme(face)?;
    if let Some(i) = face
        .points
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Err(Error::Invalid(format!(
            "landmark {i} is not a finite number"
        )));
    }
    let tsel = sel.apply(&template.shape)?;
    let fsel = sel.apply(&face)?;
    let map = match model {
        Model::Rbf(_) => {
            let m = merge_coincident(&tsel, &fsel, merge);
            transform::fit(model, &m.src, &m.dst)?
        }
        _ => transform::fit(model, &tsel, &fsel)?,
    };
    Ok(Fit { map, face })
}

impl Fit {
    /// Landmarks `idx` of the face carried into the template frame. A
    /// landmark that cannot be carried (the map folds over it, so Newton
    /// finds no preimage) is NaN; the count of those is returned too.
    pub fn carry(&self, template: &Template, idx: &[usize]) -> (Vec<Point>, usize) {
        if let Ok(inv) = self.map.inverse() {
            return (
                idx.iter()
                    .map(|&i| inv.apply(self.face.points[i]))
                    .collect(),
                0,
            );
        }
        let mut out = Vec::with_capacity(idx.len());
        let mut failed = 0;
        for &i in idx {
            let q = self.face.points[i];
            let p = match &self.map {
                Transform::PiecewiseAffine(m) => m.invert_point(q).ok(),
                t => crate::transform::inverse::invert_point_near(t, q, template.shape.points[i])
                    .or_else(|_| t.invert_point(q))
                    .ok(),
            };
            out.push(p.unwrap_or_else(|| {
                failed += 1;
                Point::new(f64::NAN, f64::NAN)
            }));
        }
        (out, failed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transform::{Kernel, PerAnchor, RbfParams, Units};

    #[test]
    fn carries_landmarks_back_onto_the_template() {
        let t = Template::builtin("ibug68").unwrap();
        // A face: the template bent by a smooth wave.
        let face = Shape::new(
            t.shape
                .points
                .iter()
                .map(|p| {
                    Point::new(
                        1.3 * p.x + 4.0 * (p.y * 0.05).sin() + 10.0,
                        1.3 * p.y + 3.0 * (p.x * 0.04).cos(),
                    )
                })
                .collect(),
        );
        let all = Selection::all(68);
        let tps = Model::Rbf(RbfParams {
            kernel: Kernel::Gaussian,
            sigma: PerAnchor::Global(15.0),
            lambda: PerAnchor::Global(0.0),
            units: Units::Raw,
        });
        let idx: Vec<usize> = (0..68).collect();
        for model in [Model::Affine, Model::PiecewiseAffine, tps] {
            let f = fit(&face, &t, &model, &all, 0.0).unwrap();
            let (c, bad) = f.carry(&t, &idx);
            assert_eq!(bad, 0);
            let worst = c
                .iter()
                .zip(&t.shape.points)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            match model {
                // Least squares: the wave remains, ~3 px.
                Model::Affine => assert!(worst > 0.5 && worst < 20.0, "{worst}"),
                // Interpolating maps put every landmark back.
                _ => assert!(worst < 1e-5, "{model:?}: {worst}"),
            }
        }
    }
}
