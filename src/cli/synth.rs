//! `facenorm synth`: make the synthetic example set shipped in `data/`.

use super::{usage, Outcome};
use anyhow::Result;
use clap::Args;
use facenorm::error::Location;
use facenorm::landmarks::{write_faces, write_shape, Face, Format};
use facenorm::synth::{copy, distortion, face, SplitMix};
use std::path::PathBuf;

/// Draw a synthetic face with exact landmarks and warped copies of it.
///
/// Writes OUT/face.png (the undistorted face), OUT/template.csv (its 25
/// landmarks, CSV x,y), OUT/copyNN.png and OUT/landmarks.csv (the copies'
/// exact landmarks, wide layout). The same seed gives the same files.
#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of warped copies.
    #[arg(long, default_value = "8")]
    copies: usize,
    /// Random seed.
    #[arg(long, default_value = "1994")]
    seed: u64,
}

pub fn run(a: SynthArgs) -> Result<Outcome> {
    // Checked first: with none, face.png and template.csv were written
    // before landmarks.csv failed ("no faces to write").
    if a.copies == 0 {
        return Err(usage(
            "--copies must be at least 1 (the set is the warped copies and their landmarks)",
        ));
    }
    let (img, pts) = face();
    std::fs::create_dir_all(&a.out)?;
    facenorm::pipeline::image_io::save(
        &a.out.join("face.png"),
        &image::DynamicImage::ImageRgb8(img.clone()),
        92,
    )?;
    write_shape(&a.out.join("template.csv"), &pts)?;
    let mut rng = SplitMix(a.seed);
    let mut faces = Vec::new();
    for k in 0..a.copies {
        let map = distortion(&mut rng);
        let (c, shape) = copy(&img, &pts, &map)?;
        let name = format!("copy{k:02}.png");
        facenorm::pipeline::image_io::save(
            &a.out.join(&name),
            &image::DynamicImage::ImageRgb8(c),
            92,
        )?;
        faces.push(Face {
            image: Some(a.out.join(&name)),
            name,
            shape,
            lines: Vec::new(),
            source: Location::file(a.out.join("landmarks.csv")),
        });
    }
    write_faces(&a.out.join("landmarks.csv"), &faces, Format::CsvWide)?;
    eprintln!("wrote {} copies to {}", a.copies, a.out.display());
    Ok(Outcome::Ok)
}
