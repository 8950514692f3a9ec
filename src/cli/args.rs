//! Arguments shared by several subcommands: the map family and its
//! parameters, numbers given inline or as per-anchor files, sizes, colours.

use super::usage;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use facenorm::composite::Background;
use facenorm::transform::{Kernel, Model, PerAnchor, RbfParams, Units};
use std::path::Path;

/// Radial kernels and, for `map`, the two linear families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KernelArg {
    /// r² log r (thin-plate spline).
    ThinPlate,
    /// exp(−r²/σ²), local support.
    Gaussian,
    /// (r² + c²)^α.
    Multiquadric,
    /// ½ log(r² + c²).
    ShiftedLog,
    /// r^α.
    Power,
    /// Rotation + uniform scale + translation (no radial terms).
    Similarity,
    /// Affine (no radial terms).
    Affine,
}

/// Units of λ, σ and c.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum UnitsArg {
    /// Pixels, as scipy's RBFInterpolator (λ = smoothing, σ = 1/epsilon).
    Raw,
    /// Canvas-independent: λ_raw = λ·N·1e-4·w·h, σ_raw = σ·√(w·h), c_raw = c·√(w·h).
    Normalized,
}

/// Kernel parameters.
#[derive(Args, Debug, Clone)]
pub struct KernelArgs {
    /// Regularisation λ (0 = exact): a number, or a file with one number per point (or per merged anchor).
    #[arg(
        long,
        value_name = "L|FILE",
        default_value = "0",
        allow_hyphen_values = true
    )]
    pub lambda: String,
    /// Gaussian σ: a number, or a file with one per point (or per merged anchor) [default: 0.1 normalized, 100 raw].
    #[arg(long, value_name = "S|FILE", allow_hyphen_values = true)]
    pub sigma: Option<String>,
    /// Exponent α of the multiquadric (0 < α < 1) [default 0.5] or power (1 < α < 2) [default 1.5] kernel.
    #[arg(long, value_name = "A", allow_negative_numbers = true)]
    pub alpha: Option<f64>,
    /// Shift c of the multiquadric or shifted-log kernel [default: 0.05 normalized, 10 raw].
    #[arg(long, value_name = "C", allow_negative_numbers = true)]
    pub c: Option<f64>,
}

/// Reads a number, or a file of one number per line (a header line allowed).
pub fn number_or_file(s: &str, what: &str) -> Result<PerAnchor> {
    if let Ok(v) = s.trim().parse::<f64>() {
        if !v.is_finite() {
            return Err(usage(format!("--{what} {s} is not a finite number")));
        }
        return Ok(PerAnchor::Global(v));
    }
    let path = Path::new(s);
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--{what} '{s}' is neither a number nor a readable file"))?;
    let mut vals = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim().trim_end_matches(',');
        if t.is_empty() {
            continue;
        }
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => vals.push(v),
            Ok(_) => anyhow::bail!(
                "{}:{}: {what} value '{t}' is not finite",
                path.display(),
                i + 1
            ),
            Err(_) if i == 0 => continue, // header
            Err(_) => anyhow::bail!("{}:{}: '{t}' is not a number", path.display(), i + 1),
        }
    }
    if vals.is_empty() {
        anyhow::bail!("{}: no {what} values", path.display());
    }
    Ok(PerAnchor::Each(vals))
}

impl KernelArgs {
    /// The per-anchor files given for λ and σ (values that are not numbers).
    pub fn files(&self) -> Vec<&Path> {
        std::iter::once(&self.lambda)
            .chain(&self.sigma)
            .filter(|s| s.trim().parse::<f64>().is_err())
            .map(Path::new)
            .collect()
    }

    /// The model for `kernel` with these parameters, in `units` on a canvas.
    pub fn model(&self, kernel: KernelArg, units: Units) -> Result<Model> {
        let raw = matches!(units, Units::Raw);
        let k = match kernel {
            KernelArg::Similarity => return Ok(Model::Similarity),
            KernelArg::Affine => return Ok(Model::Affine),
            KernelArg::ThinPlate => Kernel::ThinPlate,
            KernelArg::Gaussian => Kernel::Gaussian,
            KernelArg::Multiquadric => Kernel::Multiquadric {
                alpha: self.alpha.unwrap_or(0.5),
                c: self.c.unwrap_or(if raw { 10.0 } else { 0.05 }),
            },
            KernelArg::ShiftedLog => Kernel::ShiftedLog {
                c: self.c.unwrap_or(if raw { 10.0 } else { 0.05 }),
            },
            KernelArg::Power => Kernel::Power {
                alpha: self.alpha.unwrap_or(1.5),
            },
        };
        // The kernel's own ranges, as usage errors up front (c is checked
        // by the fit, in raw pixels, where c² ≥ 1 of the shifted log applies).
        let alpha_in_range = match k {
            Kernel::Multiquadric { alpha, .. } => Kernel::Multiquadric { alpha, c: 1.0 }.validate(),
            Kernel::Power { .. } => k.validate(),
            _ => Ok(()),
        };
        alpha_in_range.map_err(|e| match e {
            facenorm::Error::Invalid(m) => usage(format!("--alpha: {m}")),
            e => e.into(),
        })?;
        if let Kernel::Multiquadric { c, .. } | Kernel::ShiftedLog { c } = k {
            if !(c.is_finite() && c > 0.0) {
                return Err(usage(format!("--c must be a number > 0, got {c}")));
            }
        }
        let sigma = match &self.sigma {
            Some(s) => number_or_file(s, "sigma")?,
            None => PerAnchor::Global(if raw { 100.0 } else { 0.1 }),
        };
        Ok(Model::Rbf(RbfParams {
            kernel: k,
            sigma,
            lambda: number_or_file(&self.lambda, "lambda")?,
            units,
        }))
    }
}

/// Parses `WxH`.
pub fn size(s: &str) -> Result<(u32, u32), String> {
    facenorm::template::parse_size(s)
}

/// Parses a background: `mean`, `black`, `white`, `grey`, `#rrggbb` or `r,g,b` (0–255).
pub fn background(s: &str) -> Result<Background, String> {
    let c8 = |r: u16, g: u16, b: u16| Background::Color([r * 257, g * 257, b * 257]);
    match s.trim().to_ascii_lowercase().as_str() {
        "mean" => Ok(Background::MeanBorder),
        "black" => Ok(c8(0, 0, 0)),
        "white" => Ok(c8(255, 255, 255)),
        "grey" | "gray" => Ok(c8(128, 128, 128)),
        t if t.starts_with('#') => {
            // Six hex digits, checked before slicing: a multi-byte
            // character would put a slice off a char boundary.
            if t.len() != 7 || !t[1..].bytes().all(|b| b.is_ascii_hexdigit()) {
                return Err(format!(
                    "background '{s}': a colour in hex is # and six hex digits, like #808080"
                ));
            }
            let h = |i: usize| u16::from_str_radix(&t[i..i + 2], 16).unwrap_or(0);
            Ok(c8(h(1), h(3), h(5)))
        }
        t => {
            let v: Vec<u16> = t
                .split(',')
                .map(|x| x.trim().parse::<u16>())
                .collect::<Result<_, _>>()
                .map_err(|_| {
                    format!("background '{s}' is not mean, black, white, grey, #rrggbb or r,g,b")
                })?;
            match v.as_slice() {
                [r, g, b] if *r < 256 && *g < 256 && *b < 256 => Ok(c8(*r, *g, *b)),
                _ => Err(format!("background '{s}' needs three values 0-255")),
            }
        }
    }
}

/// Sampling of the source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SamplingArg {
    /// Nearest pixel.
    Nearest,
    /// Bilinear.
    Bilinear,
    /// Bicubic (Catmull-Rom).
    Bicubic,
}

/// Mapping direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DirectionArg {
    /// Fit DST → SRC and sample the source at every output pixel (default).
    Backward,
    /// Fit SRC → DST and splat the source pixels (the paper's Figures 6, 7).
    Forward,
}

impl From<SamplingArg> for facenorm::warp::Sampling {
    fn from(s: SamplingArg) -> Self {
        match s {
            SamplingArg::Nearest => Self::Nearest,
            SamplingArg::Bilinear => Self::Bilinear,
            SamplingArg::Bicubic => Self::Bicubic,
        }
    }
}

impl From<DirectionArg> for facenorm::warp::Direction {
    fn from(d: DirectionArg) -> Self {
        match d {
            DirectionArg::Backward => Self::Backward,
            DirectionArg::Forward => Self::Forward,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backgrounds_parse_and_bad_ones_are_errors_not_panics() {
        assert!(matches!(
            background("#ff0080"),
            Ok(Background::Color([65535, 0, 32896]))
        ));
        assert!(matches!(background(" Mean "), Ok(Background::MeanBorder)));
        assert!(matches!(
            background("0,128,255"),
            Ok(Background::Color([0, 32896, 65535]))
        ));
        // A multi-byte character where the hex digits go, a sign, a short code.
        for bad in ["#1é234", "#+f+f+f", "#12345", "#1234567", "1,2", "256,0,0"] {
            let e = background(bad).unwrap_err();
            assert!(e.contains(bad), "{bad}: {e}");
        }
    }
}
