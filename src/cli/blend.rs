//! `facenorm blend`: superimpose aligned images.

use super::args::background;
use super::warp::{image_out, load_image, not_an_input, save_image};
use super::{usage, Outcome};
use anyhow::Result;
use clap::Args;
use facenorm::composite::Background;
use std::path::{Path, PathBuf};

/// Superimpose already aligned images, like Galton's multiple exposure.
///
/// Each pixel is the weighted mean over the images that cover it
/// (alpha = coverage, as `align` and `warp` write them):
/// Σ w·α·v / Σ w·α, with alpha Σ w·α / Σ w. All images must have one size.
#[derive(Args, Debug)]
pub struct BlendArgs {
    /// The images (two or more).
    #[arg(num_args = 2.., required = true)]
    images: Vec<PathBuf>,
    /// Weights, one per image [default: equal].
    // Hyphen values: `-1,2` is no negative number to clap, so it would
    // take it for an option and suggest `-- -1`, which does not work here.
    #[arg(
        long,
        value_name = "W,W,...",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    weights: Option<Vec<f64>>,
    /// Background under uncovered pixels for JPEG output.
    #[arg(long, value_name = "COLOUR", value_parser = background, default_value = "white")]
    background: Background,
    /// JPEG quality.
    #[arg(long, default_value = "92", value_parser = clap::value_parser!(u8).range(1..=100))]
    quality: u8,
    /// Output image (.png keeps alpha; .jpg is flattened).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: BlendArgs) -> Result<Outcome> {
    let inputs: Vec<&Path> = a.images.iter().map(|p| p.as_path()).collect();
    image_out(&a.out)?;
    not_an_input(&a.out, &inputs)?;
    // Before any image is decoded: the weights are the options'.
    facenorm::tools::blend::blend_weights(a.weights.as_deref(), a.images.len()).map_err(
        |e| match e {
            facenorm::Error::Invalid(m) => usage(format!("--weights: {m}")),
            e => e.into(),
        },
    )?;
    let imgs = a
        .images
        .iter()
        .map(|p| load_image(p))
        .collect::<Result<Vec<_>>>()?;
    // Named by file here (the library can only count them).
    let size = |i: &image::DynamicImage| (i.width(), i.height());
    if let Some((p, img)) = a
        .images
        .iter()
        .zip(&imgs)
        .find(|(_, i)| size(i) != size(&imgs[0]))
    {
        anyhow::bail!(
            "{}: is {}×{}, but {} is {}×{}: blend needs aligned images of one size",
            p.display(),
            img.width(),
            img.height(),
            a.images[0].display(),
            imgs[0].width(),
            imgs[0].height()
        );
    }
    let out = facenorm::tools::blend(&imgs, a.weights.as_deref())?;
    save_image(&a.out, &out, a.background, a.quality)?;
    println!("{}", a.out.display());
    Ok(Outcome::Ok)
}
