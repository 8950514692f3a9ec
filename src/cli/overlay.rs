//! `facenorm overlay`: draw landmarks (and a warped grid) over an image.

use super::warp::{image_out, load_image, not_an_input, save_image, AnchorArgs, MapOptions};
use super::{usage, Outcome};
use anyhow::Result;
use clap::Args;
use facenorm::composite::Background;
use facenorm::landmarks::read_shape;
use facenorm::landmarks::Point;
use facenorm::tools::fit_warp;
use facenorm::tools::overlay::{draw_grid, draw_landmarks, draw_moves, Style};
use image::{DynamicImage, Rgba, RgbaImage};
use std::path::{Path, PathBuf};

/// Parses `#rrggbb` or `r,g,b`.
fn colour(s: &str) -> Result<Rgba<u8>, String> {
    let not_one = || format!("colour '{s}' is not black, white, grey, #rrggbb or r,g,b (0-255)");
    match super::args::background(s).map_err(|_| not_one())? {
        Background::Color([r, g, b]) => Ok(Rgba([
            (r / 257) as u8,
            (g / 257) as u8,
            (b / 257) as u8,
            255,
        ])),
        Background::MeanBorder => Err(not_one()),
    }
}

/// Draw landmarks, numbered on request, and optionally a grid, over an image.
///
/// Landmarks are drawn as crosses. With --targets, each landmark's move to
/// its target is drawn (line and box). --grid S draws a grid of S px;
/// with --from/--to (or --pairs) it is carried through the forward map of
/// that warp, i.e. drawn over a warped image it shows where the input's
/// straight lines went.
#[derive(Args, Debug)]
pub struct OverlayArgs {
    /// The image to draw on.
    image: PathBuf,
    /// Landmarks to draw (CSV x,y, .tem, .pts, or a one-face CSV).
    #[arg(long, value_name = "L")]
    landmarks: PathBuf,
    /// Write each landmark's 0-based index beside it.
    #[arg(long)]
    numbers: bool,
    /// Targets of the landmarks: draw each move as a line to a box.
    #[arg(long, value_name = "T")]
    targets: Option<PathBuf>,
    /// Marker colour (#rrggbb or r,g,b).
    #[arg(long, value_parser = colour, default_value = "#ff2828")]
    color: Rgba<u8>,
    /// Marker size in px [default: by image size].
    #[arg(long, value_name = "PX")]
    radius: Option<u32>,
    /// Draw a grid with this spacing (px).
    #[arg(long, value_name = "PX")]
    grid: Option<u32>,
    /// The warp whose grid to draw (anchors SRC → DST).
    #[command(flatten)]
    anchors: AnchorArgs,
    #[command(flatten)]
    map: MapOptions,
    /// Output image.
    #[arg(long)]
    out: PathBuf,
}

/// Warns (stderr) of points that lie off the `w × h` image, where nothing
/// of them is drawn: with all of them off, the output was the image alone
/// and exit 0, as if the landmarks had been drawn.
fn warn_outside(path: &Path, points: &[Point], w: u32, h: u32) {
    // Pixel centres are at integers: the image spans −0.5 … w − 0.5.
    let inside = |v: f64, n: u32| v >= -0.5 && v <= n as f64 - 0.5;
    let off = points
        .iter()
        .filter(|p| !(inside(p.x, w) && inside(p.y, h)))
        .count();
    if off > 0 {
        eprintln!(
            "warning: {off} of the {} points of {} lie outside the {w}×{h} image and are not drawn{}",
            points.len(),
            path.display(),
            if off == points.len() {
                ": are these this image's landmarks?"
            } else {
                ""
            }
        );
    }
}

pub fn run(a: OverlayArgs) -> Result<Outcome> {
    image_out(&a.out)?;
    not_an_input(&a.out, &[&a.image])?;
    let img = load_image(&a.image)?;
    let shape = read_shape(&a.landmarks)?;
    let (w, h) = (img.width(), img.height());
    warn_outside(&a.landmarks, &shape.points, w, h);
    let mut style = Style::for_size(w.min(h));
    style.color = a.color;
    style.numbers = a.numbers;
    if let Some(r) = a.radius {
        style.radius = r;
    }
    // Drawn over white so that uncovered (transparent) pixels read as empty.
    let mut canvas = RgbaImage::from_pixel(w, h, Rgba([255, 255, 255, 255]));
    image::imageops::overlay(&mut canvas, &img.to_rgba8(), 0, 0);
    let has_map = a.anchors.from.is_some() || a.anchors.pairs.is_some();
    if let Some(sp) = a.grid {
        if sp < 2 {
            return Err(usage("--grid spacing must be at least 2 px"));
        }
        let map = if has_map {
            let anchors = a.anchors.read()?;
            let spec = a.map.spec(w, h)?;
            Some(fit_warp(
                &anchors,
                &spec.model,
                facenorm::warp::Direction::Forward,
                w,
                h,
                spec.merge_distance,
            )?)
        } else {
            None
        };
        draw_grid(
            &mut canvas,
            map.as_ref(),
            w,
            h,
            sp,
            style.width,
            Rgba([0, 200, 255, 170]),
        );
    } else if has_map {
        return Err(usage(
            "--from/--to/--pairs give the warp of --grid; add --grid SPACING",
        ));
    }
    match &a.targets {
        Some(t) => {
            let targets = read_shape(t)?;
            warn_outside(t, &targets.points, w, h);
            if targets.len() != shape.len() {
                return Err(usage(format!(
                    "--targets has {} points but --landmarks {}",
                    targets.len(),
                    shape.len()
                )));
            }
            draw_moves(&mut canvas, &shape.points, &targets.points, &style);
            if style.numbers {
                draw_landmarks(&mut canvas, &shape, &style);
            }
        }
        None => draw_landmarks(&mut canvas, &shape, &style),
    }
    save_image(
        &a.out,
        &DynamicImage::ImageRgba8(canvas),
        Background::Color([65535; 3]),
        92,
    )?;
    println!("{}", a.out.display());
    Ok(Outcome::Ok)
}
