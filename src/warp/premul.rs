//! Premultiplied-alpha resampling for sources with an alpha channel.
//!
//! Interpolating straight colour lets the colour stored under transparent
//! pixels (often green, black or white: it is invisible there) leak into
//! every partially transparent output pixel near a transparency edge, and a
//! composite weighted by alpha shows that fringe at full strength. So a
//! source with alpha that is not fully opaque is premultiplied once per warp
//! (`c' = round(c · a / max)`, [`premultiplied`]), sampled by the unchanged
//! kernels, and each output pixel is divided by its alpha afterwards
//! ([`unpremultiply`]). That division needs colour premultiplied by the
//! output alpha (coverage × source alpha): the fast interior paths have
//! coverage 1, and the general per-pixel sampler (the border ramp, and all
//! of nearest, bicubic and 16-bit) rescales its colour to the output alpha
//! (see `sample::pixel`), so one division restores the colour everywhere.
//! An 8-bit colour premultiplied at alpha `a` keeps `a + 1` levels: exact to
//! about `127.5 / a` levels, half a level once weighted by alpha.
//! Opaque sources (and sources without alpha) are not copied and give the
//! same bytes as before, and nearest sampling, which blends no pixels,
//! samples the straight colour.

use super::sample::Px;
use super::Sampling;
use crate::error::Result;
use image::{DynamicImage, ImageBuffer, Pixel};
use rayon::prelude::*;
use std::borrow::Cow;

/// Pixels per parallel chunk of the passes here.
const CHUNK: usize = 1 << 14;

/// The source the samplers read: `src` itself when it has no alpha, is
/// fully opaque, or is sampled by nearest (which blends no pixels, so it
/// needs no premultiplying and keeps colour exact), else a premultiplied
/// copy (16-bit RGBA for float images, which the warp converts to that
/// anyway). The flag says which.
pub(crate) fn prepare(
    src: &DynamicImage,
    sampling: Sampling,
) -> Result<(Cow<'_, DynamicImage>, bool)> {
    if sampling == Sampling::Nearest {
        return Ok((Cow::Borrowed(src), false));
    }
    Ok(match premultiplied(src)? {
        Some(p) => (Cow::Owned(p), true),
        None => (Cow::Borrowed(src), false),
    })
}

/// A premultiplied copy of `src`, or `None` where it has no alpha channel or
/// every alpha is full scale (checked in one pass that stops at the first
/// other value).
pub(crate) fn premultiplied(src: &DynamicImage) -> Result<Option<DynamicImage>> {
    use DynamicImage as D;
    Ok(match src {
        D::ImageLuma8(_) | D::ImageRgb8(_) | D::ImageLuma16(_) | D::ImageRgb16(_) => None,
        D::ImageLumaA8(b) => copy::<_, u8, 2>(b)?.map(D::ImageLumaA8),
        D::ImageRgba8(b) => copy::<_, u8, 4>(b)?.map(D::ImageRgba8),
        D::ImageLumaA16(b) => copy::<_, u16, 2>(b)?.map(D::ImageLumaA16),
        D::ImageRgba16(b) => copy::<_, u16, 4>(b)?.map(D::ImageRgba16),
        // Float (and future) colour types, as the warp samples them.
        other if other.color().has_alpha() => {
            let b = other.to_rgba16();
            copy::<_, u16, 4>(&b)?.map(D::ImageRgba16)
        }
        _ => None,
    })
}

/// The premultiplied copy of `b` (`C` channels, alpha last), `None` when
/// `b` is opaque.
fn copy<P, T, const C: usize>(b: &ImageBuffer<P, Vec<T>>) -> Result<Option<ImageBuffer<P, Vec<T>>>>
where
    P: Pixel<Subpixel = T>,
    T: Px + image::Primitive,
{
    let data = b.as_raw();
    if data.chunks_exact(C).all(|p| p[C - 1] == T::FULL) {
        return Ok(None);
    }
    crate::mem::check_fits(
        std::mem::size_of_val(data.as_slice()) as u64,
        &format!(
            "a premultiplied copy of a {}×{} image",
            b.width(),
            b.height()
        ),
    )?;
    let mut v = crate::mem::zeroed::<T>(data.len());
    v.par_chunks_mut(CHUNK * C)
        .zip(data.par_chunks(CHUNK * C))
        .for_each(|(o, s)| {
            for (o, s) in o.chunks_exact_mut(C).zip(s.chunks_exact(C)) {
                let a = s[C - 1];
                for c in 0..C - 1 {
                    o[c] = T::premultiply(s[c], a);
                }
                o[C - 1] = a;
            }
        });
    Ok(ImageBuffer::from_raw(b.width(), b.height(), v))
}

/// Divides the colour of every pixel of `out` (`CO` channels, alpha last)
/// by its alpha: `c = round(c' · max / a)`, clamped. Pixels with alpha 0 are
/// already all zero and opaque ones need nothing.
pub(crate) fn unpremultiply<T: Px, const CO: usize>(out: &mut [T], parallel: bool) {
    let pass = |chunk: &mut [T]| {
        for p in chunk.chunks_exact_mut(CO) {
            let a = p[CO - 1];
            if a == T::FULL || a == T::default() {
                continue;
            }
            for c in &mut p[..CO - 1] {
                *c = T::unpremultiply(*c, a);
            }
        }
    };
    if parallel {
        out.par_chunks_mut(CHUNK * CO).for_each(pass);
    } else {
        pass(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transform::{Affine2, Transform};
    use crate::warp::{warp_backward, warp_forward, WarpOptions};
    use image::{LumaA, Rgb, Rgba};

    #[test]
    fn premultiply_and_back_round_trip() {
        for a in 1..=255u8 {
            for c in 0..=255u8 {
                let p = u8::premultiply(c, a);
                assert_eq!(p as u32, (c as u32 * a as u32 + 127) / 255);
                let back = u8::unpremultiply(p, a);
                // The premultiplied value holds a + 1 levels of colour.
                assert!(
                    (back as i32 - c as i32).abs() as f32 <= 127.5 / a as f32 + 0.5,
                    "c {c} a {a}: {back}"
                );
            }
        }
        assert_eq!(u8::premultiply(200, 255), 200);
        assert_eq!(u8::unpremultiply(200, 255), 200);
        assert_eq!(u8::unpremultiply(9, 3), 255); // clamped (bicubic overshoot)
        assert_eq!(u16::premultiply(65535, 65535), 65535);
        assert_eq!(u16::premultiply(40000, 32768), 20000);
        assert_eq!(u16::unpremultiply(20000, 32768), 39999);
        assert_eq!(u16::unpremultiply(65535, 1), 65535);
    }

    /// A small rotation about the canvas centre plus a shift: output →
    /// source for the backward warp (its inverse for the forward one).
    fn maps(w: f64, h: f64) -> (Transform, Transform) {
        let fwd = Affine2::translation(-w / 2.0, -h / 2.0)
            .then(&Affine2::rotation_by(0.12))
            .then(&Affine2::translation(w / 2.0 + 0.37, h / 2.0 - 0.61));
        let back = fwd.inverse().unwrap();
        (Transform::Affine(back), Transform::Affine(fwd))
    }

    /// Every warp the tests check: (name, backward or forward, sampler).
    fn warps(src: &DynamicImage) -> Vec<(String, DynamicImage)> {
        let (w, h) = (src.width(), src.height());
        let (back, fwd) = maps(w as f64, h as f64);
        let mut v = Vec::new();
        for sampling in [Sampling::Nearest, Sampling::Bilinear, Sampling::Bicubic] {
            let opts = WarpOptions {
                sampling,
                ..WarpOptions::default()
            };
            let b = warp_backward(src, &back, w, h, &opts).unwrap();
            v.push((format!("backward {sampling:?}"), b));
            let f = warp_forward(src, &fwd, w, h, &opts).unwrap();
            v.push((format!("forward {sampling:?}"), f));
        }
        v
    }

    /// Left half transparent with `hidden` colour, right half opaque `grey`.
    fn half<P: Pixel>(w: u32, h: u32, hidden: P, grey: P) -> ImageBuffer<P, Vec<P::Subpixel>> {
        ImageBuffer::from_fn(w, h, |x, _| if x < w / 2 { hidden } else { grey })
    }

    /// Channels of every output pixel as floats in 0..=255, alpha last.
    fn pixels(img: &DynamicImage) -> Vec<[f32; 4]> {
        img.to_rgba32f()
            .pixels()
            .map(|p| p.0.map(|v| v * 255.0))
            .collect()
    }

    /// Checks the half-transparent source's warps: every output pixel with
    /// 0 < α has a green excess `G − (R + B)/2` of at most `tol` (straight
    /// interpolation gives about half the hidden colour's) and the colour
    /// `want` (0..=255) within `tol + k/α`: colour premultiplied at a small
    /// α keeps few levels (`k` is half a level of the source's depth in
    /// 0..=255 units, times 255, twice: the copy, then the border ramp).
    /// Opaque output pixels away from the edge are exactly `want`.
    fn check(src: &DynamicImage, want: [f32; 3], tol: f32, k: f32) {
        let (w, h) = (src.width() as usize, src.height() as usize);
        let mut bad = Vec::new();
        for (name, out) in warps(src) {
            let (mut partial, mut opaque, mut first) = (0, 0, None);
            for (i, p) in pixels(&out).iter().enumerate() {
                let (x, y) = (i % w, i / w);
                if p[3] == 0.0 {
                    assert_eq!(*p, [0.0; 4], "{name}: ({x}, {y}) transparent but coloured");
                    continue;
                }
                let dev = (0..3).map(|c| (p[c] - want[c]).abs()).fold(0.0, f32::max);
                let excess = p[1] - (p[0] + p[2]) / 2.0;
                if !(excess <= tol && dev <= tol + k / p[3]) && first.is_none() {
                    first = Some(format!("{name}: ({x}, {y}) = {p:?}"));
                }
                // Partially transparent from the source's alpha edge, not
                // from the canvas border ramp.
                let inner = x > 4 && x + 4 < w && y > 4 && y + 4 < h;
                if inner && p[3] < 255.0 - 1e-3 {
                    partial += 1;
                }
                // Well inside the opaque half and the canvas.
                if inner && x > w / 2 + 8 {
                    let same = (0..3).all(|c| (p[c] - want[c]).abs() < 1e-3);
                    assert!(same && p[3] > 255.0 - 1e-3, "{name}: ({x}, {y}) = {p:?}");
                    opaque += 1;
                }
            }
            bad.extend(first);
            // The edge is crossed, with blended pixels to check (nearest
            // blends none: each output pixel is one source pixel).
            if !name.ends_with("Nearest") {
                assert!(partial > h / 2, "{name}: {partial} blended pixels");
            }
            assert!(opaque > 100, "{name}");
        }
        assert!(bad.is_empty(), "want {want:?}: {bad:#?}");
    }

    #[test]
    fn transparent_colour_does_not_leak_rgba8() {
        let src = DynamicImage::ImageRgba8(half(
            40,
            32,
            Rgba([0, 255, 0, 0]),
            Rgba([128, 128, 128, 255]),
        ));
        // Straight interpolation gave blended pixels up to half-way to
        // (0, 255, 0): a green excess of about 127.
        check(&src, [128.0; 3], 1.0, 255.0);
    }

    #[test]
    fn transparent_colour_does_not_leak_rgba16() {
        let src = DynamicImage::ImageRgba16(half(
            40,
            32,
            Rgba([0, 65535, 0, 0]),
            Rgba([32896, 32896, 32896, 65535]),
        ));
        check(&src, [128.0; 3], 0.02, 1.0);
    }

    #[test]
    fn transparent_colour_does_not_leak_luma_alpha8() {
        // The transparent half stores white, the opaque half black: the
        // blended pixels must stay black, not grey.
        let src = DynamicImage::ImageLumaA8(half(40, 32, LumaA([255, 0]), LumaA([0, 255])));
        check(&src, [0.0; 3], 0.0, 0.0);
    }

    #[test]
    fn coverage_and_source_alpha_combine_as_before() {
        // A uniform half-transparent colour: the border ramp (coverage < 1)
        // must keep the colour, with alpha = coverage × 128 as before.
        let src =
            DynamicImage::ImageRgba8(ImageBuffer::from_pixel(30, 20, Rgba([40, 90, 200, 128])));
        let (back, _) = maps(30.0, 20.0);
        for sampling in [Sampling::Nearest, Sampling::Bilinear, Sampling::Bicubic] {
            let opts = WarpOptions {
                sampling,
                ..WarpOptions::default()
            };
            let out = warp_backward(&src, &back, 30, 20, &opts)
                .unwrap()
                .to_rgba8();
            let (mut ramp, mut inner) = (0, 0);
            for p in out.pixels().filter(|p| p[3] != 0) {
                assert!(p[3] <= 128, "{sampling:?}: {p:?}");
                let dev = (0..3).map(|c| p[c].abs_diff([40, 90, 200][c])).max();
                // An output alpha of a few levels leaves few colour levels.
                let tol = 2 + 128 / p[3];
                assert!(dev.unwrap() <= tol, "{sampling:?}: {p:?}");
                if p[3] < 120 {
                    ramp += 1;
                } else {
                    inner += 1;
                }
            }
            assert!(ramp > 20 && inner > 200, "{sampling:?}: {ramp} {inner}");
        }
    }

    #[test]
    fn opaque_alpha_gives_the_bytes_of_no_alpha() {
        // An RGBA image whose alpha is 255 everywhere warps to exactly the
        // bytes of the same image without alpha, for every sampler and
        // direction (no premultiplied copy, no division).
        let rgb = ImageBuffer::from_fn(37, 29, |x, y| {
            Rgb([
                (x * 7 + y * 3) as u8,
                (x * y % 251) as u8,
                (200 - x - y) as u8,
            ])
        });
        let rgba = DynamicImage::ImageRgba8(DynamicImage::ImageRgb8(rgb.clone()).to_rgba8());
        assert!(premultiplied(&rgba).unwrap().is_none());
        let a = warps(&DynamicImage::ImageRgb8(rgb));
        let b = warps(&rgba);
        for ((name, a), (_, b)) in a.iter().zip(&b) {
            assert!(a.as_bytes() == b.as_bytes(), "{name}");
        }
    }
}
