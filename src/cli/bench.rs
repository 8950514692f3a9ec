//! `facenorm bench`: the speed table of BENCHMARKS.md (see `facenorm::bench`).

use super::{usage, Outcome};
use anyhow::Result;
use clap::Args;
use facenorm::bench::{self, Options};
use std::path::PathBuf;

/// Times JPEG decoding, the warps and the pipeline on the London faces and
/// prints a Markdown table with the medians, the measured map errors and
/// the ratios the speed targets name.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// The London set (NNN_03.jpg + .tem, dlib68_wide.csv); default
    /// ../shared/data/faces/frl_london_neutral beside the current folder.
    #[arg(long, value_name = "DIR")]
    pub faces: Option<PathBuf>,
    /// A smoke run: 1 run per row, 4 faces, 256² canvas.
    #[arg(long)]
    pub quick: bool,
    /// Timed runs per row (the median is reported; at least 5 for the table).
    #[arg(long, value_name = "N")]
    pub runs: Option<usize>,
    /// Output canvas side in px.
    #[arg(long, value_name = "PX")]
    pub size: Option<u32>,
    /// Faces in the pipeline rows (default all).
    #[arg(long, value_name = "N")]
    pub images: Option<usize>,
    /// Skip the pipeline rows.
    #[arg(long)]
    pub no_pipeline: bool,
    /// Do not measure the map errors (the exact map at every pixel: slow).
    #[arg(long)]
    pub no_map_error: bool,
    /// JSON timings from bench/compare.py (OpenCV, scikit-image), printed
    /// beside ours with the ratios against them.
    #[arg(long, value_name = "JSON")]
    pub reference: Option<PathBuf>,
    /// Only the rows whose key starts with one of these (comma-separated:
    /// decode, warp.similarity, warp.tps68, imageproc, pipeline.tps189, ...).
    #[arg(long, value_name = "KEYS", value_delimiter = ',')]
    pub only: Vec<String>,
}

/// Runs the benchmark and prints the table.
pub fn run(a: BenchArgs) -> Result<Outcome> {
    let faces = a
        .faces
        .unwrap_or_else(|| PathBuf::from("../shared/data/faces/frl_london_neutral"));
    if !faces.join("dlib68_wide.csv").is_file() {
        return Err(usage(format!(
            "{}: not the London set (no dlib68_wide.csv); pass --faces DIR",
            faces.display()
        )));
    }
    let mut o = if a.quick {
        Options::quick(faces)
    } else {
        Options::full(faces)
    };
    if let Some(r) = a.runs {
        if r == 0 {
            return Err(usage("--runs must be at least 1"));
        }
        o.runs = r;
    }
    if let Some(s) = a.size {
        if s == 0 {
            return Err(usage("--size must be at least 1"));
        }
        o.size = s;
    }
    if a.images.is_some() {
        o.images = a.images;
    }
    o.pipeline = !a.no_pipeline;
    o.map_error = !a.no_map_error;
    o.reference = a.reference;
    o.only = a.only;
    let report = bench::run(&o)?;
    print!("{}", report.table());
    Ok(Outcome::Ok)
}
