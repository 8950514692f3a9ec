//! `facenorm grid`: a checkerboard or grid rendered through a warp.

use super::args::size;
use super::warp::{image_out, save_image, AnchorArgs, MapOptions};
use super::{usage, Outcome};
use anyhow::Result;
use clap::{Args, ValueEnum};
use facenorm::composite::Background;
use facenorm::tools::grid::{render, Pattern};
use facenorm::tools::overlay::{draw_box, draw_cross, Style};
use image::{DynamicImage, Rgba, RgbaImage};
use std::path::PathBuf;

/// Test patterns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PatternArg {
    /// Black and white squares.
    Checkerboard,
    /// Dark grid lines on white.
    Lines,
}

/// Render a checkerboard or grid warped so that SRC moves to DST.
///
/// The paper's Figure 1 is made this way: e.g.
/// `facenorm grid --size 256x256 --pairs moves.csv --kernel gaussian --sigma 0.1 --margin 32 --out g.png`.
/// A grey margin around the pattern shows how the warp moves its edges.
#[derive(Args, Debug)]
pub struct GridArgs {
    /// Canvas size.
    #[arg(long, value_name = "WxH", value_parser = size)]
    size: (u32, u32),
    #[command(flatten)]
    anchors: AnchorArgs,
    #[command(flatten)]
    map: MapOptions,
    /// Pattern.
    #[arg(long, value_enum, default_value = "checkerboard")]
    pattern: PatternArg,
    /// Checkerboard square or grid spacing (px).
    #[arg(long, value_name = "PX", default_value = "24")]
    cell: u32,
    /// Grid line width (px).
    #[arg(long, value_name = "PX", default_value = "2")]
    line_width: u32,
    /// Grey margin around the pattern (px).
    #[arg(long, value_name = "PX", default_value = "0")]
    margin: u32,
    /// Mark the anchors' destinations (boxes) and sources (crosses).
    #[arg(long)]
    show_anchors: bool,
    /// Output image (PNG keeps alpha = coverage).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: GridArgs) -> Result<Outcome> {
    image_out(&a.out)?;
    let anchors = a.anchors.read()?;
    let (w, h) = a.size;
    let spec = a.map.spec(w, h)?;
    let pat = match a.pattern {
        PatternArg::Checkerboard => Pattern::Checkerboard { cell: a.cell },
        PatternArg::Lines => Pattern::Lines {
            spacing: a.cell,
            width: a.line_width,
        },
    };
    if a.cell == 0 {
        return Err(usage("--cell must be at least 1 px"));
    }
    // The pattern's parameters (margin, line width) are checked by the
    // library as Invalid: options, so usage errors here.
    let img = render(&anchors, &spec, pat, a.margin).map_err(super::invalid_is_usage)?;
    let out = if a.show_anchors {
        let mut c = RgbaImage::from_pixel(w, h, Rgba([255, 255, 255, 255]));
        image::imageops::overlay(&mut c, &img.to_rgba8(), 0, 0);
        let style = Style::for_size(w.min(h));
        for (s, d) in anchors.src.iter().zip(&anchors.dst) {
            draw_box(&mut c, *d, &style);
            draw_cross(
                &mut c,
                *s,
                &Style {
                    color: Rgba([255, 230, 0, 255]),
                    ..style
                },
            );
        }
        DynamicImage::ImageRgba8(c)
    } else {
        img
    };
    save_image(&a.out, &out, Background::Color([65535; 3]), 92)?;
    println!("{}", a.out.display());
    Ok(Outcome::Ok)
}
