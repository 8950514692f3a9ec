//! `facenorm map`: the maths, point by point, for checking against other tools.

use super::args::{number_or_file, KernelArg, KernelArgs, UnitsArg};
use super::{usage, Outcome};
use anyhow::{Context, Result};
use clap::Args;
use facenorm::landmarks::read_shape;
use facenorm::transform::{fit, Units};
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
    let t = fit(&model, &src.points, &dst.points)?;
    let out = std::io::stdout();
    let mut out = out.lock();
    writeln!(out, "x,y")?;
    let mut overflowed = 0;
    for (i, p) in q.points.iter().enumerate() {
        let m = if a.inverse {
            t.invert_point(*p)
                .with_context(|| format!("query point {i}"))?
        } else {
            t.apply(*p)
        };
        // The row stays (rows pair with the query points), but is flagged.
        if !(m.x.is_finite() && m.y.is_finite()) {
            if overflowed == 0 {
                eprintln!(
                    "warning: query point {i} of {} maps to ({}, {}): its coordinates are too large for the map's arithmetic",
                    a.points.display(),
                    m.x,
                    m.y
                );
            }
            overflowed += 1;
        }
        writeln!(out, "{},{}", m.x, m.y)?;
    }
    if overflowed > 1 {
        eprintln!("warning: {overflowed} query points in all map to non-finite values");
    }
    Ok(if overflowed == 0 {
        Outcome::Ok
    } else {
        Outcome::Partial
    })
}
