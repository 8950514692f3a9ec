//! `facenorm composite`: average a folder of aligned images.

use super::args::background;
use super::Outcome;
use anyhow::Result;
use clap::Args;
use facenorm::composite::Background;
use facenorm::pipeline::average;
use std::path::PathBuf;

/// Average a folder of aligned images (as `align` writes them) into a
/// composite: Σ alpha·value / Σ alpha per pixel, alpha being coverage.
#[derive(Args, Debug)]
pub struct CompositeArgs {
    /// Folder of aligned images (PNG with alpha = coverage; searched recursively).
    dir: PathBuf,
    /// Composite output (.png 16-bit, or .jpg).
    #[arg(long)]
    out: PathBuf,
    /// Background where nothing covers: mean, black, white, grey, #rrggbb, r,g,b.
    #[arg(long, value_parser = background, default_value = "mean")]
    background: Background,
}

pub fn run(a: CompositeArgs, progress: bool) -> Result<Outcome> {
    let images = average::aligned_images(&a.dir)?;
    let canon = |p: &std::path::Path| std::fs::canonicalize(p).ok();
    if images
        .iter()
        .any(|p| canon(p).is_some() && canon(p) == canon(&a.out))
    {
        return Err(super::usage(format!(
            "--out {} is one of the inputs; refusing to overwrite it",
            a.out.display()
        )));
    }
    let (n, failed) = average::average(&images, &a.out, a.background, progress)?;
    for (p, e) in &failed {
        eprintln!("failed: {}: {e}", p.display());
    }
    eprintln!("wrote {}", a.out.display());
    println!("{n} averaged, {} failed", failed.len());
    Ok(if failed.is_empty() {
        Outcome::Ok
    } else {
        Outcome::Partial
    })
}
