//! `facenorm composite`: average a folder of aligned images.

use super::args::background;
use super::Outcome;
use anyhow::Result;
use clap::Args;
use facenorm::composite::Background;
use facenorm::pipeline::average::{self, Depth, MeanLandmarks};
use std::path::{Path, PathBuf};

/// Average a folder of aligned images (as `align` writes them) into a
/// composite: Σ alpha·value / Σ alpha per pixel, alpha being coverage.
/// When the folder holds `landmarks.csv` (as `align` writes it), the mean
/// landmarks of the averaged images are written beside the composite.
#[derive(Args, Debug)]
pub struct CompositeArgs {
    /// Folder of aligned images (PNG with alpha = coverage; searched recursively).
    dir: PathBuf,
    /// Composite output, by extension: .png or .tif (16-bit unless --depth 8), .jpg, .webp or .bmp.
    #[arg(long)]
    out: PathBuf,
    /// Background where nothing covers: mean, black, white, grey, #rrggbb, r,g,b.
    #[arg(long, value_parser = background, default_value = "mean")]
    background: Background,
    /// Bits per channel of the composite [default: 16 for PNG; JPEG is always 8].
    #[arg(long, value_name = "8|16")]
    depth: Option<Depth>,
}

pub fn run(a: CompositeArgs, progress: bool) -> Result<Outcome> {
    // Bad options first, before the folder is read.
    average::composite_depth(&a.out, a.depth).map_err(super::invalid_is_usage)?;
    // The folder searched, not only the images' common folder (which may
    // lie deeper, in aligned/): the next composite of it would find this one.
    average::outside_of(&a.dir, &a.out).map_err(super::invalid_is_usage)?;
    let images = average::aligned_images(&a.dir)?;
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    if images
        .iter()
        .any(|p| canon(p).is_some() && canon(p) == canon(&a.out))
    {
        return Err(super::usage(format!(
            "--out {} is one of the inputs; refusing to overwrite it",
            a.out.display()
        )));
    }
    let lm = a.dir.join("landmarks.csv");
    let lm_out = a.out.with_extension("csv");
    if canon(&lm).is_some() && canon(&lm) == canon(&lm_out) {
        return Err(super::usage(format!(
            "the composite's landmarks {} would overwrite the input {}; choose another --out",
            lm_out.display(),
            lm.display()
        )));
    }
    // Its refusals (no images, an --out where the next composite of the
    // folder would read it) are about the options, as in `run`: exit 2.
    let r = average::average(&images, &a.out, a.background, a.depth, progress)
        .map_err(super::invalid_is_usage)?;
    // Each error names its image already.
    for (_, e) in &r.failed {
        eprintln!("failed: {e}");
    }
    if !r.averaged.is_empty() {
        eprintln!("wrote {}", a.out.display());
        match average::mean_landmarks(&a.dir, &r.averaged, &a.out)? {
            MeanLandmarks::Written(p) => eprintln!("wrote {}", p.display()),
            MeanLandmarks::NoFile => eprintln!(
                "note: no {} (as align writes it): no landmark file for the composite",
                lm.display()
            ),
            MeanLandmarks::Unmatched(v) => eprintln!(
                "note: {} averaged image(s) have no row in {} (first: {}): no landmark file for the composite",
                v.len(),
                lm.display(),
                v[0].display()
            ),
        }
    }
    println!("{} averaged, {} failed", r.averaged.len(), r.failed.len());
    Ok(if r.averaged.is_empty() {
        Outcome::Failed
    } else if r.failed.is_empty() {
        Outcome::Ok
    } else {
        Outcome::Partial
    })
}
