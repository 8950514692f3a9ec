//! Small images of a comparison: thumbnails of aligned faces with their
//! landmarks drawn, and difference images between two composites.

use crate::error::{Error, Result};
use crate::landmarks::Point;
use crate::transform::Transform;
use crate::warp::{self, WarpOptions};
use image::{DynamicImage, Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_hollow_circle_mut, draw_line_segment_mut};

/// Template position of a landmark (drawn hollow).
pub const TEMPLATE_COLOUR: Rgb<u8> = Rgb([40, 220, 90]);
/// Where the face's landmark landed (drawn filled).
pub const FACE_COLOUR: Rgb<u8> = Rgb([235, 40, 40]);

/// The face `src` warped by `map` (output canvas `w × h` → source),
/// cropped to `crop` (`x0, y0, x1, y1` in canvas px; the whole canvas if
/// empty) and shrunk to `thumb` px wide, over mid-grey where nothing covers; then, for
/// each pair `(template, face)` of points in canvas px, a line between them,
/// a hollow green circle at the template position and a red dot at the face's.
#[allow(clippy::too_many_arguments)]
pub fn thumbnail(
    src: &DynamicImage,
    map: &Transform,
    w: u32,
    h: u32,
    crop: (u32, u32, u32, u32),
    thumb: u32,
    pairs: &[(Point, Point)],
    opts: &WarpOptions,
) -> Result<RgbImage> {
    if thumb == 0 {
        return Err(Error::Invalid("thumbnail size must be > 0".into()));
    }
    let warped = warp::warp_backward(src, map, w, h, opts)?.to_rgba8();
    let (x0, y0) = (crop.0.min(w - 1), crop.1.min(h - 1));
    let (x1, y1) = (crop.2.clamp(x0 + 1, w), crop.3.clamp(y0 + 1, h));
    let (x0, y0, x1, y1) = if crop.2 <= crop.0 || crop.3 <= crop.1 {
        (0, 0, w, h)
    } else {
        (x0, y0, x1, y1)
    };
    let (cw, ch) = (x1 - x0, y1 - y0);
    let cut = image::imageops::crop_imm(&warped, x0, y0, cw, ch).to_image();
    let th = ((ch as f64 * thumb as f64 / cw as f64).round() as u32).max(1);
    let small = image::imageops::resize(&cut, thumb, th, image::imageops::FilterType::Triangle);
    let mut out = RgbImage::new(thumb, th);
    for (o, p) in out.pixels_mut().zip(small.pixels()) {
        let a = p[3] as u32;
        for c in 0..3 {
            o[c] = ((p[c] as u32 * a + 128 * (255 - a) + 127) / 255) as u8;
        }
    }
    let k = thumb as f64 / cw as f64;
    // Canvas px → thumbnail px under the pixel-centre convention.
    let (ox, oy) = (x0 as f64, y0 as f64);
    let to = |p: Point| {
        (
            ((p.x - ox + 0.5) * k - 0.5) as f32,
            ((p.y - oy + 0.5) * k - 0.5) as f32,
        )
    };
    for &(t, f) in pairs {
        let (a, b) = (to(t), to(f));
        if [a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
            draw_line_segment_mut(&mut out, a, b, Rgb([255, 230, 80]));
        }
    }
    for &(t, f) in pairs {
        let (a, b) = (to(t), to(f));
        if a.0.is_finite() && a.1.is_finite() {
            draw_hollow_circle_mut(
                &mut out,
                (a.0.round() as i32, a.1.round() as i32),
                2,
                TEMPLATE_COLOUR,
            );
        }
        if b.0.is_finite() && b.1.is_finite() {
            draw_filled_circle_mut(
                &mut out,
                (b.0.round() as i32, b.1.round() as i32),
                1,
                FACE_COLOUR,
            );
        }
    }
    Ok(out)
}

/// Gain of [`difference`]: a luma difference of 255/`GAIN` saturates.
pub const GAIN: f64 = 4.0;

/// The signed luma difference `a − b` of two images of one size, ×[`GAIN`]:
/// white where equal, red where `a` is brighter, blue where `b` is.
pub fn difference(a: &DynamicImage, b: &DynamicImage) -> Result<RgbImage> {
    if a.width() != b.width() || a.height() != b.height() {
        return Err(Error::Invalid(format!(
            "cannot difference a {}×{} and a {}×{} image",
            a.width(),
            a.height(),
            b.width(),
            b.height()
        )));
    }
    let (la, lb) = (super::measures::luma(a), super::measures::luma(b));
    let mut out = RgbImage::new(a.width(), a.height());
    for ((o, &x), &y) in out.pixels_mut().zip(&la).zip(&lb) {
        let d = ((x - y) * GAIN).clamp(-255.0, 255.0);
        let fade = (255.0 - d.abs()).round() as u8;
        *o = if d >= 0.0 {
            Rgb([255, fade, fade])
        } else {
            Rgb([fade, fade, 255])
        };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transform::Affine2;
    use image::Luma;

    #[test]
    fn difference_colours_sign_and_size() {
        let a = DynamicImage::ImageLuma8(image::ImageBuffer::from_fn(4, 1, |x, _| {
            Luma([100 + 10 * x as u8])
        }));
        let b = DynamicImage::ImageLuma8(image::ImageBuffer::from_pixel(4, 1, Luma([110u8])));
        let d = difference(&a, &b).unwrap();
        assert_eq!(d.get_pixel(1, 0), &Rgb([255, 255, 255]));
        assert_eq!(d.get_pixel(0, 0), &Rgb([215, 215, 255]));
        assert_eq!(d.get_pixel(3, 0), &Rgb([255, 175, 175]));
        assert!(difference(&a, &DynamicImage::new_luma8(3, 1)).is_err());
    }

    #[test]
    fn thumbnail_draws_points_where_they_are() {
        let src = DynamicImage::ImageRgb8(RgbImage::from_pixel(100, 100, Rgb([0, 0, 0])));
        let id = Transform::Affine(Affine2::identity());
        let pairs = [(Point::new(50.0, 50.0), Point::new(50.0, 50.0))];
        let t = thumbnail(
            &src,
            &id,
            100,
            100,
            (0, 0, 0, 0),
            50,
            &pairs,
            &WarpOptions::default(),
        )
        .unwrap();
        assert_eq!(t.dimensions(), (50, 50));
        // The red dot sits at the thumbnail position of (50, 50): (24.75, 24.75).
        assert_eq!(t.get_pixel(25, 25), &FACE_COLOUR);
        assert_eq!(t.get_pixel(5, 5), &Rgb([0, 0, 0]));
        // Outside the source: mid grey.
        let shifted = Transform::Affine(Affine2::translation(60.0, 0.0));
        let g = thumbnail(
            &src,
            &shifted,
            100,
            100,
            (0, 0, 0, 0),
            50,
            &[],
            &WarpOptions::default(),
        )
        .unwrap();
        // A crop of (40..60)², doubled.
        let c = thumbnail(
            &src,
            &id,
            100,
            100,
            (40, 40, 60, 60),
            40,
            &pairs,
            &WarpOptions::default(),
        )
        .unwrap();
        assert_eq!(c.dimensions(), (40, 40));
        // (50 − 40 + 0.5)·2 − 0.5 = 20.5, drawn at 21.
        assert_eq!(c.get_pixel(21, 21), &FACE_COLOUR);
        assert_eq!(g.get_pixel(45, 10), &Rgb([128, 128, 128]));
    }
}
