//! Test patterns warped by anchors: the paper's Figure 1 is a checkerboard
//! warped by six anchors.

use super::image_warp::{warp_image, WarpSpec};
use super::Anchors;
use crate::error::{Error, Result};
use image::{DynamicImage, Rgb, RgbImage};

/// A pattern to warp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pattern {
    /// Black and white squares of `cell` px.
    Checkerboard {
        /// Side of one square in px.
        cell: u32,
    },
    /// Dark lines `width` px wide every `spacing` px on white.
    Lines {
        /// Distance between lines in px.
        spacing: u32,
        /// Line width in px.
        width: u32,
    },
}

/// Colour of the margin around the pattern: a mid grey, distinct from the
/// board's black and white so tests and eyes can tell the board from it.
pub const MARGIN_GREY: u8 = 160;

/// The pattern on a `w × h` canvas, leaving a grey margin of `margin` px
/// around it (the margin shows how a warp moves the board's edges).
pub fn pattern(w: u32, h: u32, pattern: Pattern, margin: u32) -> Result<RgbImage> {
    if w == 0 || h == 0 {
        return Err(Error::Invalid(format!("pattern canvas {w}×{h} is empty")));
    }
    if 2 * u64::from(margin) >= u64::from(w.min(h)) {
        return Err(Error::Invalid(format!(
            "margin {margin} px leaves no room on a {w}×{h} canvas"
        )));
    }
    match pattern {
        Pattern::Checkerboard { cell: 0 } => {
            return Err(Error::Invalid("checkerboard cell must be ≥ 1 px".into()))
        }
        Pattern::Lines { spacing, width } if spacing == 0 || width == 0 || width >= spacing => {
            return Err(Error::Invalid(format!(
                "grid lines need 0 < width < spacing (got width {width}, spacing {spacing})"
            )))
        }
        _ => {}
    }
    // The pattern, then its warp (4 bytes per pixel).
    crate::mem::check_fits(w as u64 * h as u64 * 7, &format!("a {w}×{h} grid"))?;
    let mut img = RgbImage::from_pixel(w, h, Rgb([MARGIN_GREY; 3]));
    for y in margin..h - margin {
        let yy = y - margin;
        for x in margin..w - margin {
            let xx = x - margin;
            let dark = match pattern {
                Pattern::Checkerboard { cell } => (xx / cell + yy / cell).is_multiple_of(2),
                Pattern::Lines { spacing, width } => xx % spacing < width || yy % spacing < width,
            };
            img.put_pixel(x, y, Rgb([if dark { 20 } else { 245 }; 3]));
        }
    }
    Ok(img)
}

/// Renders `pat` on the spec's canvas (`spec.size`, required) and warps it
/// so that `anchors.src` moves to `anchors.dst`. Uncovered pixels are
/// transparent.
pub fn render(
    anchors: &Anchors,
    spec: &WarpSpec,
    pat: Pattern,
    margin: u32,
) -> Result<DynamicImage> {
    let (w, h) = spec
        .size
        .ok_or_else(|| Error::Invalid("a grid needs a canvas size".into()))?;
    let board = DynamicImage::ImageRgb8(pattern(w, h, pat, margin)?);
    warp_image(&board, anchors, spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkerboard_alternates_inside_its_margin() {
        let b = pattern(20, 20, Pattern::Checkerboard { cell: 4 }, 2).unwrap();
        assert_eq!(b.get_pixel(0, 0)[0], MARGIN_GREY);
        assert_eq!(b.get_pixel(2, 2)[0], 20);
        assert_eq!(b.get_pixel(6, 2)[0], 245);
        assert_eq!(b.get_pixel(6, 6)[0], 20);
        let l = pattern(
            20,
            20,
            Pattern::Lines {
                spacing: 5,
                width: 1,
            },
            0,
        )
        .unwrap();
        assert_eq!(l.get_pixel(5, 3)[0], 20);
        assert_eq!(l.get_pixel(3, 3)[0], 245);
        assert!(pattern(10, 10, Pattern::Checkerboard { cell: 0 }, 0).is_err());
        assert!(pattern(
            10,
            10,
            Pattern::Lines {
                spacing: 2,
                width: 2
            },
            0
        )
        .is_err());
        assert!(pattern(10, 10, Pattern::Checkerboard { cell: 2 }, 5).is_err());
    }
}
