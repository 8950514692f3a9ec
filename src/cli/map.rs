//! `facenorm map`: the maths, point by point, for checking against other tools.

use super::args::{number_or_file, KernelArg, KernelArgs, UnitsArg};
use super::{usage, Outcome};
use anyhow::Result;
use clap::Args;
use facenorm::error::At;
use facenorm::landmarks::{read_shape, Point};
use facenorm::transform::{fit, fit_merging, Model, Transform, Units};
use std::io::Write;
use std::path::PathBuf;

/// Fit a map from SRC to DST and print where it sends the query points.
///
/// Output: CSV with header `x,y`, one row per query point, in order.
/// SRC, DST and Q are point files: CSV `x,y` with a header, or any landmark
/// file holding one shape. Units default to raw pixels here (the numbers
/// scipy's RBFInterpolator takes); `--units normalized` needs `--canvas`.
#[derive(Args, Debug)]
pub struct MapArgs {
    /// Anchor points (the map's domain).
    #[arg(long, value_name = "SRC")]
    from: PathBuf,
    /// Their targets.
    #[arg(long, value_name = "DST")]
    to: PathBuf,
    /// Points to map.
    #[arg(long, value_name = "Q")]
    points: PathBuf,
    /// Map family.
    #[arg(long, value_enum, default_value = "thin-plate")]
    kernel: KernelArg,
    #[command(flatten)]
    params: KernelArgs,
    /// Units of λ, σ and c.
    #[arg(long, value_enum, default_value = "raw")]
    units: UnitsArg,
    /// Canvas for normalized units.
    #[arg(long, value_name = "WxH", value_parser = super::args::size)]
    canvas: Option<(u32, u32)>,
    /// Map the query points through the inverse map instead.
    #[arg(long)]
    inverse: bool,
    /// Merge radial anchors within this distance (px) in SRC into one,
    /// targets averaged (0: exact duplicates only). Without it nothing is
    /// merged: coincident anchors are an error, as they are to scipy's fit.
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    merge_distance: Option<f64>,
}

pub fn run(a: MapArgs) -> Result<Outcome> {
    let src = read_shape(&a.from)?;
    let dst = read_shape(&a.to)?;
    let q = read_shape(&a.points)?;
    if src.len() != dst.len() {
        return Err(usage(format!(
            "--from has {} points but --to has {}: they must correspond one to one",
            src.len(),
            dst.len()
        )));
    }
    let units = match (a.units, a.canvas) {
        (UnitsArg::Raw, _) => Units::Raw,
        (UnitsArg::Normalized, Some((w, h))) => Units::Normalized {
            w: w as f64,
            h: h as f64,
        },
        (UnitsArg::Normalized, None) => return Err(usage("--units normalized needs --canvas WxH")),
    };
    // Validate per-anchor files early, with their names.
    number_or_file(&a.params.lambda, "lambda")?;
    let model = a.params.model(a.kernel, units)?;
    if a.merge_distance
        .is_some_and(|d| !(d.is_finite() && d >= 0.0))
    {
        return Err(usage("--merge-distance must be a number ≥ 0"));
    }
    // λ, σ and c out of range are the options' fault.
    let (t, merged) = fit_merging(&model, &src.points, &dst.points, a.merge_distance)
        .map_err(super::invalid_is_usage)?;
    if let Some(m) = merged {
        eprintln!(
            "note: merged coincident anchors {} of {} (targets averaged)",
            m.groups_text(),
            a.from.display()
        );
    }
    let out = std::io::stdout();
    let mut out = out.lock();
    writeln!(out, "x,y")?;
    // The orientation the anchors give a radial map: the sign of their
    // least-squares affine fit's determinant. A preimage where the Jacobian's
    // sign differs lies where the map folds, and is one of several. (An
    // affine or similarity map never folds, and a similarity of mirrored
    // anchors must not be judged by a mirroring fit.)
    let orientation = match t {
        Transform::Affine(_) => None,
        _ => fit(&Model::Affine, &src.points, &dst.points)
            .ok()
            .map(|a| a.jacobian(Point::new(0.0, 0.0)).determinant().signum()),
    };
    let (mut flagged, mut folded) = (0, 0);
    for (i, p) in q.points.iter().enumerate() {
        let mapped = if a.inverse {
            t.invert_point(*p).map_err(|e| e.to_string())
        } else {
            Ok(t.apply(*p))
        };
        // A point the map cannot give keeps its row (rows pair with the
        // query points) as NaN,NaN, and is named.
        let nan = Point::new(f64::NAN, f64::NAN);
        let (m, why) = match mapped {
            Ok(m) if m.x.is_finite() && m.y.is_finite() => (m, None),
            Ok(m) => (
                nan,
                Some(format!(
                    "maps to ({}, {}): its coordinates are too large for the map's arithmetic",
                    m.x, m.y
                )),
            ),
            Err(e) => (nan, Some(format!("cannot be inverted: {e}"))),
        };
        if let Some(why) = why {
            if flagged == 0 {
                eprintln!("warning: query point {i} of {} {why}", a.points.display());
            }
            flagged += 1;
        } else if a.inverse
            && orientation.is_some_and(|o| t.jacobian(m).determinant().signum() != o)
        {
            if folded == 0 {
                eprintln!(
                    "warning: query point {i} of {}: its preimage {} lies where the map folds (its Jacobian's determinant changes sign), so other points map there too",
                    a.points.display(),
                    At(m.x, m.y, 4)
                );
            }
            folded += 1;
        }
        writeln!(out, "{},{}", m.x, m.y)?;
    }
    if flagged > 1 {
        eprintln!("warning: {flagged} query points in all have no finite result (NaN,NaN)");
    }
    if folded > 1 {
        eprintln!("warning: {folded} query points in all have preimages where the map folds");
    }
    Ok(if flagged == 0 {
        Outcome::Ok
    } else {
        Outcome::Partial
    })
}
