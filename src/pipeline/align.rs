//! One face: fit the map between the template and the face, carry the
//! landmarks into the output frame and measure the residuals.

use crate::error::{Error, Result};
use crate::landmarks::{Point, Shape};
use crate::template::{Selection, Template};
use crate::transform::{self, inverse, merge_coincident, Model, SystemCache, Transform, Units};
use crate::warp::Direction;

/// How faces are aligned to the template.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignConfig {
    /// The family of map.
    pub model: Model,
    /// Which points drive the alignment (in the template's indices).
    pub selection: Selection,
    /// Radial-basis anchors closer than this (canvas px) in the map's domain
    /// are merged into one, their targets averaged (see [`align_face`]).
    pub merge_distance: f64,
    /// Backward (default) or forward mapping.
    pub direction: Direction,
}

/// The alignment of one face.
#[derive(Debug, Clone)]
pub struct Alignment {
    /// The fitted map: output → source for backward mapping, source →
    /// output for forward mapping.
    pub map: Transform,
    /// Every landmark of the face carried into the output frame.
    pub carried: Shape,
    /// rms distance (canvas px) between the carried alignment points and
    /// the template's.
    pub align_rms: f64,
    /// rms distance (canvas px) between all carried points, in the
    /// template's scheme, and the template.
    pub all_rms: f64,
    /// Notes for the report (merged anchors, ...).
    pub notes: Vec<String>,
    /// Reciprocal condition estimate of the radial-basis system, if any.
    pub rcond: Option<f64>,
}

/// The model with normalised units resolved against a `w × h` canvas
/// (raw units and linear models are returned as they are).
pub fn on_canvas(model: &Model, w: f64, h: f64) -> Model {
    match model {
        Model::Rbf(p) if matches!(p.units, Units::Normalized { .. }) => {
            let mut p = p.clone();
            p.units = Units::Normalized { w, h };
            Model::Rbf(p)
        }
        m => m.clone(),
    }
}

fn rms(a: &[Point], b: &[Point]) -> f64 {
    if a.is_empty() {
        return 0.0;
    }
    (a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm_squared())
        .sum::<f64>()
        / a.len() as f64)
        .sqrt()
}

/// Refuses alignment points that cannot define a map with an affine part:
/// all coincident, or all on one line (such a map would flatten the image
/// onto a point or a line and the warp would give a grey or smeared image
/// without any other error). `whose` names the point set in the message.
fn check_spread(points: &[Point], whose: &str, model: &Model) -> Result<()> {
    // Similarities are fine with collinear points (two points always are);
    // their zero-scale case is refused by the fit itself.
    if matches!(model, Model::Similarity) || points.len() < 2 {
        return Ok(());
    }
    // Fewer than three are collinear by count, not by where they lie.
    if points.len() < 3 {
        return Err(Error::Degenerate(format!(
            "an affine or radial-basis map needs at least 3 alignment points not on one line, {whose} has {}",
            points.len()
        )));
    }
    let n = points.len() as f64;
    let c = points
        .iter()
        .fold(nalgebra::Vector2::zeros(), |s, p| s + p.coords)
        / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p.coords - c;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let (sxx, sxy, syy) = (sxx / n, sxy / n, syy / n);
    // Eigenvalues of the covariance: the squared rms spread along the main
    // axis and across it (the latter as det / major, which keeps precision).
    let major = 0.5 * (sxx + syy) + (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let minor = ((sxx * syy - sxy * sxy) / major).max(0.0);
    let count = points.len();
    if major.is_nan() || major.sqrt() <= 1e-6 {
        return Err(Error::Degenerate(format!(
            "all {count} alignment points of {whose} coincide at {}",
            crate::error::At(c.x, c.y, 2)
        )));
    }
    if minor.is_nan() || minor.sqrt() <= 1e-6 * major.sqrt() {
        return Err(Error::Degenerate(format!(
            "all {count} alignment points of {whose} lie on one line (rms spread across it {:.2e} px): \
             an affine or radial-basis map would flatten the image onto it",
            minor.sqrt()
        )));
    }
    Ok(())
}

/// Aligns one face (its landmarks in any scheme the template knows) to
/// `template`.
///
/// Backward mapping fits the map from the template's alignment points to
/// the face's. For radial-basis maps, alignment points that coincide in the
/// template (closer than `merge_distance`, as the FRL scheme's closed lips
/// and lid-covered irises do) would make the system singular: they are
/// merged into one anchor at their mean, whose target is the mean of their
/// targets. Their residual is then half their spread on the face. The
/// landmarks are carried into the output frame by inverting the map
/// (exactly for affine maps, by Newton for radial ones).
pub fn align_face(face: &Shape, template: &Template, cfg: &AlignConfig) -> Result<Alignment> {
    align_face_cached(face, template, cfg, &SystemCache::default())
}

/// [`align_face`], taking radial-basis factorisations from `cache` and
/// leaving new ones there: a batch aligned backward to one template
/// factorises its system once. Same result as [`align_face`].
pub fn align_face_cached(
    face: &Shape,
    template: &Template,
    cfg: &AlignConfig,
    cache: &SystemCache,
) -> Result<Alignment> {
    let in_scheme = template.to_scheme(face)?;
    let tsel = cfg.selection.apply(&template.shape)?;
    let fsel = cfg.selection.apply(&in_scheme)?;
    if let Some((i, _)) = face
        .points
        .iter()
        .enumerate()
        .find(|(_, p)| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Err(Error::Invalid(format!(
            "landmark {i} is not a finite number"
        )));
    }
    check_spread(&tsel, "the template", &cfg.model)?;
    check_spread(&fsel, "the face", &cfg.model)?;
    let mut notes = Vec::new();
    let mut rcond = None;
    let (domain, target) = match cfg.direction {
        Direction::Backward => (&tsel, &fsel),
        Direction::Forward => (&fsel, &tsel),
    };
    let map = match &cfg.model {
        Model::Rbf(params) => {
            let m = merge_coincident(domain, target, cfg.merge_distance);
            if m.src.len() < 3 && domain.len() >= 3 {
                return Err(Error::Degenerate(format!(
                    "--merge-distance {} px merged the {} alignment points into {} anchor(s) (a canvas or image too small for them?); a radial-basis map needs at least 3: use a larger --size or a smaller --merge-distance",
                    cfg.merge_distance,
                    domain.len(),
                    m.src.len()
                )));
            }
            if !m.groups.is_empty() {
                notes.push(format!(
                    "merged coincident alignment points {} (targets averaged)",
                    m.groups_text()
                ));
            }
            let p = m.checked_params(params)?;
            let (map, report) = cache.fit_report(&m.src, &m.dst, &p)?;
            rcond = Some(report.rcond);
            Transform::Rbf(map)
        }
        model => transform::fit(model, domain, target)?,
    };
    let carried = match cfg.direction {
        Direction::Forward => Shape::new(face.points.iter().map(|p| map.apply(*p)).collect()),
        Direction::Backward => match map.inverse() {
            Ok(inv) => Shape::new(face.points.iter().map(|p| inv.apply(*p)).collect()),
            Err(_) => {
                // Start each landmark that is an alignment point at its
                // template position (its exact preimage when λ = 0), so
                // Newton finds the right preimage even where the map folds.
                let same_scheme = face.len() == template.shape.len();
                let mut guess = vec![None; face.len()];
                if same_scheme {
                    for (item, t) in cfg.selection.items.iter().zip(&tsel) {
                        if let [k] = item.0.as_slice() {
                            guess[*k] = Some(*t);
                        }
                    }
                }
                let mut pts = Vec::with_capacity(face.len());
                let mut failed = Vec::new();
                for (i, p) in face.points.iter().enumerate() {
                    let r = match guess[i] {
                        Some(g) => inverse::invert_point_near(&map, *p, g)
                            .or_else(|_| map.invert_point(*p)),
                        None => map.invert_point(*p),
                    };
                    match r {
                        Ok(q) => pts.push(q),
                        Err(_) => {
                            failed.push(i);
                            pts.push(guess[i].unwrap_or_else(|| Point::new(f64::NAN, f64::NAN)));
                        }
                    }
                }
                if !failed.is_empty() {
                    let list = failed
                        .iter()
                        .map(|i| i.to_string())
                        .collect::<Vec<_>>()
                        .join(" ");
                    if failed.iter().any(|&i| guess[i].is_none()) {
                        return Err(Error::NotConverged(format!(
                            "landmarks {list} cannot be carried into the output frame: the map folds there"
                        )));
                    }
                    notes.push(format!(
                        "landmarks {list} not carried exactly (the map folds there): their template positions are reported"
                    ));
                }
                Shape::new(pts)
            }
        },
    };
    let carried_scheme = template.to_scheme(&carried)?;
    let align_rms = rms(&cfg.selection.apply(&carried_scheme)?, &tsel);
    let all_rms = rms(&carried_scheme.points, &template.shape.points);
    Ok(Alignment {
        map,
        carried,
        align_rms,
        all_rms,
        notes,
        rcond,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_refuses_coincident_and_collinear_points() {
        let line: Vec<Point> = (0..5)
            .map(|i| Point::new(i as f64 * 7.0, 3.0 + i as f64 * 3.5))
            .collect();
        let e = check_spread(&line, "the face", &Model::Affine).unwrap_err();
        assert!(e.to_string().contains("lie on one line"), "{e}");
        assert!(check_spread(&line, "the face", &Model::Similarity).is_ok());
        let same = vec![Point::new(4.0, 4.0); 6];
        let e = check_spread(&same, "the face", &Model::Affine).unwrap_err();
        assert!(e.to_string().contains("coincide at (4.00, 4.00)"), "{e}");
        let mut tri = line.clone();
        tri[2].y += 0.5;
        assert!(check_spread(&tri, "the face", &Model::Affine).is_ok());
    }
}
