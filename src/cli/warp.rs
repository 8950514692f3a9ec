//! `facenorm warp`: warp one image so that anchor points SRC move to DST.
//! Also holds the anchor and map options that `animate`, `grid` and
//! `overlay` share.

use super::args::{background, size, DirectionArg, KernelArg, KernelArgs, SamplingArg, UnitsArg};
use super::{usage, Outcome};
use anyhow::{Context, Result};
use clap::Args;
use facenorm::composite::Background;
use facenorm::landmarks::Shape;
use facenorm::pipeline::checks::far_outside_message;
use facenorm::pipeline::image_io::{load, save, LoadOptions};
use facenorm::tools::{flatten, warp_image, Anchors, WarpSpec};
use facenorm::transform::Units;
use facenorm::warp::WarpOptions;
use image::DynamicImage;
use std::path::{Path, PathBuf};

/// Where the anchors come from.
#[derive(Args, Debug, Clone)]
pub struct AnchorArgs {
    /// Anchor points in the input (CSV x,y, .tem, .pts, or a one-face CSV).
    #[arg(long, value_name = "SRC", requires = "to", conflicts_with = "pairs")]
    pub from: Option<PathBuf>,
    /// Where they should go, in the same order.
    #[arg(long, value_name = "DST", requires = "from")]
    pub to: Option<PathBuf>,
    /// Anchor moves as one CSV `x,y,u,v`: (x, y) moves to (u, v).
    #[arg(long, value_name = "CSV")]
    pub pairs: Option<PathBuf>,
}

impl AnchorArgs {
    /// The files the anchors are read from.
    pub fn files(&self) -> Vec<&Path> {
        [&self.from, &self.to, &self.pairs]
            .into_iter()
            .flatten()
            .map(PathBuf::as_path)
            .collect()
    }

    /// Reads the anchors; a usage error when none are given.
    pub fn read(&self) -> Result<Anchors> {
        match (&self.from, &self.to, &self.pairs) {
            (_, _, Some(p)) => Ok(Anchors::read_pairs(p)?),
            (Some(f), Some(t), None) => Ok(Anchors::from_files(f, t)?),
            _ => Err(usage(
                "give the anchors as --from SRC --to DST or --pairs CSV",
            )),
        }
    }
}

/// The map and how it is applied.
#[derive(Args, Debug, Clone)]
pub struct MapOptions {
    /// Radial kernel, or similarity / affine.
    #[arg(long, value_enum, default_value = "thin-plate")]
    pub kernel: KernelArg,
    #[command(flatten)]
    pub params: KernelArgs,
    /// Units of λ, σ and c: normalized (relative to the output canvas) or raw pixels.
    #[arg(long, value_enum, default_value = "normalized")]
    pub units: UnitsArg,
    /// Backward (sample) or forward (splat) mapping.
    #[arg(long, value_enum, default_value = "backward")]
    pub direction: DirectionArg,
    /// Sampling of the source.
    #[arg(long, value_enum, default_value = "bilinear")]
    pub sampling: SamplingArg,
    /// Largest error (px) of the fast map evaluation against the exact map.
    #[arg(
        long,
        value_name = "PX",
        default_value = "0.01",
        allow_negative_numbers = true
    )]
    pub max_map_error: f64,
    /// Merge radial anchors within this distance (px) in the map's domain
    /// into one, targets averaged (0: exact duplicates only). As in `run`,
    /// 0.5 px merges the points real schemes put on top of each other
    /// (closed lips, irises under the lids), which a radial fit cannot take
    /// twice.
    #[arg(
        long,
        value_name = "PX",
        default_value = "0.5",
        allow_negative_numbers = true
    )]
    pub merge_distance: f64,
}

impl MapOptions {
    /// The files the map's options read (per-anchor λ and σ).
    pub fn files(&self) -> Vec<&Path> {
        self.params.files()
    }

    /// The warp spec for an output canvas of `w × h`.
    pub fn spec(&self, w: u32, h: u32) -> Result<WarpSpec> {
        if !(self.max_map_error.is_finite() && self.max_map_error >= 0.0) {
            return Err(usage("--max-map-error must be a number ≥ 0"));
        }
        if !(self.merge_distance.is_finite() && self.merge_distance >= 0.0) {
            return Err(usage("--merge-distance must be a number ≥ 0"));
        }
        let units = match self.units {
            UnitsArg::Raw => Units::Raw,
            UnitsArg::Normalized => Units::Normalized {
                w: w as f64,
                h: h as f64,
            },
        };
        let model = self.params.model(self.kernel, units)?;
        Ok(WarpSpec {
            model,
            direction: self.direction.into(),
            opts: WarpOptions {
                sampling: self.sampling.into(),
                max_map_error: self.max_map_error,
            },
            size: Some((w, h)),
            merge_distance: self.merge_distance,
        })
    }
}

/// True for extensions whose format has no alpha channel.
fn is_jpeg(path: &Path) -> bool {
    path.extension()
        .map(|e| {
            let e = e.to_string_lossy().to_ascii_lowercase();
            e == "jpg" || e == "jpeg"
        })
        .unwrap_or(false)
}

/// Saves `img` (alpha = coverage) to `path`: as it is for PNG, flattened
/// over `bg` for JPEG.
pub fn save_image(path: &Path, img: &DynamicImage, bg: Background, quality: u8) -> Result<()> {
    if is_jpeg(path) {
        save(path, &flatten(img, bg)?, quality)?;
    } else {
        save(path, img, quality)?;
    }
    Ok(())
}

/// Refuses an output that would overwrite an input.
pub fn not_an_input(out: &Path, inputs: &[&Path]) -> Result<()> {
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    if let Some(o) = canon(out) {
        for i in inputs {
            if canon(i).as_ref() == Some(&o) {
                return Err(usage(format!(
                    "--out {} would overwrite the input {}",
                    out.display(),
                    i.display()
                )));
            }
        }
    }
    Ok(())
}

/// Refuses, as a usage error (exit 2, as `run` and `composite` do), an
/// output image whose extension names no format this build can write;
/// checked before any work, which the save would otherwise waste.
pub fn image_out(out: &Path) -> Result<()> {
    match image::ImageFormat::from_path(out) {
        Ok(f) if f.writing_enabled() => Ok(()),
        _ => Err(usage(format!(
            "--out {}: give the image an extension it can be written as: .png (keeps alpha = coverage), .jpg, .tif, .webp or .bmp",
            out.display()
        ))),
    }
}

/// Loads an image, naming it in errors.
pub fn load_image(path: &Path) -> Result<DynamicImage> {
    Ok(load(path, &LoadOptions::default())?.0)
}

/// Warp one image so that the anchor points SRC move to DST.
///
/// The output pixel at DST_i shows what was at SRC_i. Backward mapping
/// (default) fits the map DST → SRC and samples the image; forward
/// mapping fits SRC → DST and splats it. λ and σ may be given per anchor
/// (a file with one number per line). Units are normalised by default
/// (λ_raw = λ·N·1e-4·w·h, σ_raw = σ·√(w·h) on the output canvas), so the
/// same parameters look the same at any resolution. The output keeps
/// alpha = coverage (PNG); JPEG output is flattened over --background.
#[derive(Args, Debug)]
pub struct WarpArgs {
    /// The image to warp.
    image: PathBuf,
    #[command(flatten)]
    anchors: AnchorArgs,
    #[command(flatten)]
    map: MapOptions,
    /// Output canvas [default: the image's size].
    #[arg(long, value_name = "WxH", value_parser = size)]
    size: Option<(u32, u32)>,
    /// Background under uncovered pixels for JPEG output.
    #[arg(long, value_name = "COLOUR", value_parser = background, default_value = "white")]
    background: Background,
    /// JPEG quality.
    #[arg(long, default_value = "92", value_parser = clap::value_parser!(u8).range(1..=100))]
    quality: u8,
    /// Output image (.png keeps alpha = coverage; .jpg is flattened).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: WarpArgs) -> Result<Outcome> {
    image_out(&a.out)?;
    let mut inputs = vec![a.image.as_path()];
    inputs.extend(a.anchors.files());
    inputs.extend(a.map.files());
    not_an_input(&a.out, &inputs)?;
    let anchors = a.anchors.read()?;
    let img = load_image(&a.image)?;
    let (w, h) = a.size.unwrap_or((img.width(), img.height()));
    // Points off their frame (DST in the output's pixels, SRC in the
    // image's) warp the face out of view: the output was a blank canvas
    // without a word.
    let frames = [
        (
            "target points (DST, the output's pixels)",
            &anchors.dst,
            (w, h),
        ),
        (
            "source points (SRC, the image's pixels)",
            &anchors.src,
            (img.width(), img.height()),
        ),
    ];
    for (what, pts, (fw, fh)) in frames {
        if let Some(m) = far_outside_message(&Shape::new(pts.clone()), fw, fh) {
            eprintln!("warning: the {what}: {m}");
        }
    }
    let spec = a.map.spec(w, h)?;
    let out = warp_image(&img, &anchors, &spec)
        .with_context(|| format!("warping {}", a.image.display()))?;
    save_image(&a.out, &out, a.background, a.quality)?;
    println!("{}", a.out.display());
    Ok(Outcome::Ok)
}
