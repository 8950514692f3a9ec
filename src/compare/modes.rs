//! Alignment modes as `facenorm compare --modes` names them.
//!
//! A mode is a family followed by `:`-separated options:
//! `similarity`, `affine`, `tps`, `rbf`, `piecewise-affine` (or `pwa`);
//! options are `key=value` parameters (`lambda`, `sigma`, `alpha`, `c`,
//! `units=raw|normalized`), a kernel name for `rbf` (`gaussian`,
//! `thin-plate`, `multiquadric`, `shifted-log`, `power`), or a point set
//! (`eyes`, `eyes-mouth`, `all`, `0-9`, `0+1`, or `points=...`) that replaces
//! the run's `--points` for this mode. Modes are separated by commas:
//! `similarity:eyes,affine,tps,tps:lambda=0.01,rbf:gaussian:sigma=0.05:lambda=0.001,piecewise-affine`.

use crate::error::{Error, Result};
use crate::transform::{Kernel, Model, PerAnchor, RbfParams, Units};

/// One alignment mode to compare.
#[derive(Debug, Clone, PartialEq)]
pub struct Mode {
    /// The mode as written (after trimming), used as its name in reports.
    pub label: String,
    /// The map family and parameters (normalised units resolved later
    /// against the canvas).
    pub model: Model,
    /// The mode's own point set, replacing the run's `--points`.
    pub points: Option<String>,
    /// Parameters the mode was given that its map does not read
    /// (`tps:sigma=0.1`), in words: a silent no-op reads as if it worked.
    pub notes: Vec<String>,
}

impl Mode {
    /// A file-name-safe form of the label (`tps_lambda-0.01`).
    pub fn slug(&self) -> String {
        let mut s: String = self
            .label
            .chars()
            .map(|c| match c {
                'a'..='z' | 'A'..='Z' | '0'..='9' | '.' | '-' => c,
                '=' => '-',
                _ => '_',
            })
            .collect();
        if s.is_empty() {
            s.push_str("mode");
        }
        s
    }

    /// The parameters in words, for captions.
    pub fn describe(&self) -> String {
        let pts = self
            .points
            .as_deref()
            .map(|p| format!(", points {p}"))
            .unwrap_or_default();
        let body = match &self.model {
            Model::Similarity => "similarity (4 dof, least squares)".to_string(),
            Model::Affine => "affine (6 dof, least squares)".to_string(),
            Model::PiecewiseAffine => {
                "piecewise affine on the Delaunay triangulation of the template".to_string()
            }
            Model::Rbf(p) => {
                let units = match p.units {
                    Units::Raw => "raw px",
                    Units::Normalized { .. } => "normalised",
                };
                let lam = per_anchor(&p.lambda);
                match p.kernel {
                    Kernel::ThinPlate => format!("thin-plate spline, λ = {lam} ({units})"),
                    Kernel::Gaussian => format!(
                        "Gaussian RBF, σ = {}, λ = {lam} ({units})",
                        per_anchor(&p.sigma)
                    ),
                    Kernel::Multiquadric { alpha, c } => {
                        format!("multiquadric RBF, α = {alpha}, c = {c}, λ = {lam} ({units})")
                    }
                    Kernel::ShiftedLog { c } => {
                        format!("shifted-log RBF, c = {c}, λ = {lam} ({units})")
                    }
                    Kernel::Power { alpha } => {
                        format!("power RBF, α = {alpha}, λ = {lam} ({units})")
                    }
                }
            }
        };
        format!("{body}{pts}")
    }
}

fn per_anchor(p: &PerAnchor) -> String {
    match p {
        PerAnchor::Global(v) => format!("{v}"),
        PerAnchor::Each(v) => format!("per anchor ({} values)", v.len()),
    }
}

/// The modes compared when `--modes` is not given.
///
/// The Gaussian modes carry a small `lambda`: with λ = 0 a Gaussian system
/// on 189 real landmarks (near-coincident pairs, σ of the order of their
/// spacing) is either ill-conditioned (σ = 0.1 fails on every London face)
/// or interpolates with wild oscillations (σ = 0.05 folds ~20% of the
/// canvas). λ = 0.001 keeps both σ sane: no folds, ~1 px landmark spread.
pub const DEFAULT_MODES: &str = "similarity:eyes,affine,tps,tps:lambda=0.01,\
rbf:gaussian:sigma=0.05:lambda=0.001,rbf:gaussian:sigma=0.1:lambda=0.001,piecewise-affine";

/// The default modes for a template: [`DEFAULT_MODES`], except that
/// `similarity:eyes` becomes plain `similarity` (all points) on a template
/// that names no `eyes` set (a template read from a plain CSV, say). The
/// second value says so when it happens.
pub fn default_modes(has_eyes: bool) -> (Vec<Mode>, Option<String>) {
    // Cannot fail: DEFAULT_MODES is a constant, parsed by the unit test
    // `parses_the_default_list` (no user data reaches here).
    let mut modes = parse_modes(DEFAULT_MODES).expect("the default modes parse");
    let mut note = None;
    if !has_eyes {
        for m in modes
            .iter_mut()
            .filter(|m| m.points.as_deref() == Some("eyes"))
        {
            let label = m.label.clone();
            m.points = None;
            m.label = label.trim_end_matches(":eyes").to_string();
            note = Some(format!(
                "the template has no 'eyes' point set, so the default mode '{label}' aligns on the run's --points instead (give --modes to choose)"
            ));
        }
    }
    (modes, note)
}

/// Parses a comma-separated list of modes. Fails with [`Error::Invalid`]
/// naming the mode and the option at fault; duplicate labels are refused
/// (their reports would collide).
pub fn parse_modes(spec: &str) -> Result<Vec<Mode>> {
    let mut out: Vec<Mode> = Vec::new();
    for part in spec.split(',') {
        let part = part.trim();
        if part.is_empty() {
            continue;
        }
        let m = parse_mode(part)?;
        if out.iter().any(|o| o.label == m.label) {
            return Err(Error::Invalid(format!("mode '{part}' is listed twice")));
        }
        out.push(m);
    }
    if out.is_empty() {
        return Err(Error::Invalid(format!("--modes '{spec}' names no mode")));
    }
    Ok(out)
}

/// Parses one mode (see the module documentation).
pub fn parse_mode(text: &str) -> Result<Mode> {
    let mut toks = text.split(':').map(str::trim);
    let family = toks.next().unwrap_or_default().to_ascii_lowercase();
    let bad = |msg: String| Error::Invalid(format!("mode '{text}': {msg}"));
    let mut kernel: Option<Kernel> = None;
    let mut lambda = 0.0;
    let mut sigma: Option<f64> = None;
    let mut alpha: Option<f64> = None;
    let mut c: Option<f64> = None;
    let mut raw = false;
    let mut points: Option<String> = None;
    // The parameters given, for the notes on those the map does not read.
    let mut given: Vec<String> = Vec::new();
    let radial = matches!(family.as_str(), "tps" | "rbf");
    if !matches!(
        family.as_str(),
        "similarity" | "affine" | "tps" | "rbf" | "piecewise-affine" | "pwa"
    ) {
        return Err(bad(format!(
            "unknown family '{family}'; use similarity, affine, tps, rbf or piecewise-affine"
        )));
    }
    for tok in toks {
        if tok.is_empty() {
            return Err(bad("empty option".into()));
        }
        if let Some((k, v)) = tok.split_once('=') {
            let k = k.trim().to_ascii_lowercase();
            let v = v.trim();
            let num = || -> Result<f64> {
                match v.parse::<f64>() {
                    Ok(x) if x.is_finite() => Ok(x),
                    _ => Err(bad(format!("{k}={v} is not a finite number"))),
                }
            };
            given.push(k.clone());
            match k.as_str() {
                "points" => points = Some(v.to_string()),
                "units" => {
                    raw = match v {
                        "raw" => true,
                        "normalized" | "normalised" => false,
                        _ => return Err(bad(format!("units={v}: use raw or normalized"))),
                    }
                }
                "lambda" | "sigma" | "alpha" | "c" if !radial => {
                    return Err(bad(format!("{k} applies only to tps and rbf modes")))
                }
                "lambda" => {
                    lambda = num()?;
                    if lambda < 0.0 {
                        return Err(bad(format!("lambda={v} must be ≥ 0")));
                    }
                }
                "sigma" => {
                    let s = num()?;
                    if s <= 0.0 {
                        return Err(bad(format!("sigma={v} must be > 0")));
                    }
                    sigma = Some(s);
                }
                "alpha" => alpha = Some(num()?),
                "c" => c = Some(num()?),
                _ => return Err(bad(format!("unknown parameter '{k}'"))),
            }
            continue;
        }
        let lower = tok.to_ascii_lowercase();
        let k = match lower.as_str() {
            "gaussian" => Some(Kernel::Gaussian),
            "thin-plate" | "tps" => Some(Kernel::ThinPlate),
            "multiquadric" => Some(Kernel::Multiquadric {
                alpha: 0.5,
                c: 0.05,
            }),
            "shifted-log" => Some(Kernel::ShiftedLog { c: 0.05 }),
            "power" => Some(Kernel::Power { alpha: 1.5 }),
            _ => None,
        };
        match k {
            Some(k) if family == "rbf" => {
                if kernel.is_some() {
                    return Err(bad("more than one kernel".into()));
                }
                kernel = Some(k);
            }
            _ => {
                if points.is_some() {
                    return Err(bad(format!("more than one point set ('{tok}')")));
                }
                points = Some(tok.to_string());
            }
        }
    }
    let units = if raw {
        Units::Raw
    } else {
        Units::Normalized { w: 1.0, h: 1.0 }
    };
    let model = match family.as_str() {
        "similarity" => Model::Similarity,
        "affine" => Model::Affine,
        "piecewise-affine" | "pwa" => Model::PiecewiseAffine,
        _ => {
            let mut k = if family == "tps" {
                Kernel::ThinPlate
            } else {
                kernel.unwrap_or(Kernel::Gaussian)
            };
            let dflt_c = if raw { 10.0 } else { 0.05 };
            match &mut k {
                Kernel::Multiquadric { alpha: a, c: cc } => {
                    *a = alpha.unwrap_or(0.5);
                    *cc = c.unwrap_or(dflt_c);
                }
                Kernel::ShiftedLog { c: cc } => *cc = c.unwrap_or(dflt_c),
                Kernel::Power { alpha: a } => *a = alpha.unwrap_or(1.5),
                _ => {}
            }
            Model::Rbf(RbfParams {
                kernel: k,
                sigma: PerAnchor::Global(sigma.unwrap_or(if raw { 100.0 } else { 0.1 })),
                lambda: PerAnchor::Global(lambda),
                units,
            })
        }
    };
    let label = text.trim().to_string();
    let notes = unread(&label, &model, &given);
    Ok(Mode {
        label,
        model,
        points,
        notes,
    })
}

/// Notes on the parameters `given` to the mode `label` that its `model`
/// does not read (`sigma` of a thin-plate map; `units` of a similarity,
/// affine or piecewise-affine map).
fn unread(label: &str, model: &Model, given: &[String]) -> Vec<String> {
    let (reads, what) = match model {
        Model::Rbf(p) => {
            let reads: Vec<&str> = ["lambda", "units"]
                .into_iter()
                .chain(p.kernel.parameters().iter().copied())
                .collect();
            let takes = match p.kernel.parameters() {
                [] => "lambda only".to_string(),
                [one] => format!("lambda and {one}"),
                more => format!("lambda, {}", more.join(" and ")),
            };
            (reads, format!("a {} map takes {takes}", p.kernel.name()))
        }
        // The parser refuses λ, σ, α and c here; units= is all that passes.
        _ => (
            vec!["points"],
            "only tps and rbf modes have parameters".to_string(),
        ),
    };
    given
        .iter()
        .filter(|k| k.as_str() != "points" && !reads.contains(&k.as_str()))
        .map(|k| format!("{k}= has no effect in mode '{label}': {what}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_a_map_does_not_read_are_noted() {
        let notes = |t: &str| parse_mode(t).unwrap().notes;
        assert_eq!(
            notes("tps:sigma=0.1:c=2"),
            [
                "sigma= has no effect in mode 'tps:sigma=0.1:c=2': a thin-plate map takes lambda only",
                "c= has no effect in mode 'tps:sigma=0.1:c=2': a thin-plate map takes lambda only"
            ]
        );
        assert_eq!(
            notes("rbf:multiquadric:sigma=1"),
            ["sigma= has no effect in mode 'rbf:multiquadric:sigma=1': a multiquadric map takes lambda, alpha and c"]
        );
        assert_eq!(
            notes("similarity:units=raw"),
            ["units= has no effect in mode 'similarity:units=raw': only tps and rbf modes have parameters"]
        );
        for read in [
            "rbf:sigma=0.2:lambda=0.1:units=raw",
            "tps:eyes:lambda=1",
            "affine:points=eyes",
        ] {
            assert!(notes(read).is_empty(), "{read}");
        }
    }

    #[test]
    fn parses_the_default_list() {
        let m = parse_modes(DEFAULT_MODES).unwrap();
        assert_eq!(default_modes(true).0, m);
        let (plain, note) = default_modes(false);
        assert_eq!(plain[0].label, "similarity");
        assert_eq!(plain[0].points, None);
        assert!(note.unwrap().contains("no 'eyes' point set"));
        assert_eq!(m.len(), 7);
        assert_eq!(m[0].model, Model::Similarity);
        assert_eq!(m[0].points.as_deref(), Some("eyes"));
        assert_eq!(m[1].model, Model::Affine);
        assert_eq!(m[1].points, None);
        match &m[3].model {
            Model::Rbf(p) => {
                assert_eq!(p.kernel, Kernel::ThinPlate);
                assert_eq!(p.lambda, PerAnchor::Global(0.01));
            }
            other => panic!("{other:?}"),
        }
        // Two Gaussian widths, both regularised.
        for (k, sigma) in [(4, 0.05), (5, 0.1)] {
            match &m[k].model {
                Model::Rbf(p) => {
                    assert_eq!(p.kernel, Kernel::Gaussian);
                    assert_eq!(p.sigma, PerAnchor::Global(sigma));
                    assert_eq!(p.lambda, PerAnchor::Global(0.001));
                    assert!(matches!(p.units, Units::Normalized { .. }));
                }
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(m[6].model, Model::PiecewiseAffine);
        assert_eq!(m[3].slug(), "tps_lambda-0.01");
        assert_eq!(m[4].label, "rbf:gaussian:sigma=0.05:lambda=0.001");
        assert!(m[4].describe().contains("σ = 0.05"), "{}", m[4].describe());
        assert!(m[4].describe().contains("λ = 0.001"), "{}", m[4].describe());
    }

    #[test]
    fn options_and_errors() {
        let m = parse_mode("rbf:multiquadric:alpha=0.7:units=raw:points=0-9").unwrap();
        match &m.model {
            Model::Rbf(p) => {
                assert_eq!(
                    p.kernel,
                    Kernel::Multiquadric {
                        alpha: 0.7,
                        c: 10.0
                    }
                );
                assert_eq!(p.units, Units::Raw);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(m.points.as_deref(), Some("0-9"));
        for (bad, says) in [
            ("spline", "unknown family"),
            ("affine:lambda=1", "only to tps and rbf"),
            ("tps:lambda=-1", "≥ 0"),
            ("rbf:sigma=0", "> 0"),
            ("tps:lambda=x", "not a finite number"),
            ("tps:eyes:all", "more than one point set"),
            ("tps:foo=1", "unknown parameter"),
        ] {
            match parse_mode(bad) {
                Err(Error::Invalid(msg)) => assert!(msg.contains(says), "{bad}: {msg}"),
                other => panic!("{bad}: {other:?}"),
            }
        }
        assert!(parse_modes("tps,tps").is_err());
        assert!(parse_modes(" , ").is_err());
    }
}
