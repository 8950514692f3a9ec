//! Superimposing aligned images (Galton's multiple exposure, paper §3.2):
//! the weighted, coverage-weighted mean `Σ wₖ αₖ vₖ / Σ wₖ αₖ`.

use crate::composite::{Accumulator, Background};
use crate::error::{Error, Result};
use image::{DynamicImage, ImageBuffer, Rgba};

/// The weights of a blend of `n` images: equal when `None`; given ones
/// must be `n`, finite and ≥ 0, and not all 0 ([`Error::Invalid`] otherwise).
pub fn blend_weights(weights: Option<&[f64]>, n: usize) -> Result<Vec<f64>> {
    let ws: Vec<f64> = match weights {
        Some(ws) if ws.len() != n => {
            return Err(Error::Invalid(format!(
                "{} weights for {n} images",
                ws.len()
            )))
        }
        Some(ws) => ws.to_vec(),
        None => vec![1.0; n],
    };
    if let Some((k, v)) = ws
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
    {
        return Err(Error::Invalid(format!(
            "weight {k} is {v}: weights must be finite and ≥ 0"
        )));
    }
    if ws.iter().sum::<f64>() <= 0.0 {
        return Err(Error::Invalid("the weights sum to 0".into()));
    }
    Ok(ws)
}

/// Superimposes `images` (all the same size; alpha = coverage, none =
/// fully covered) with optional non-negative `weights` (default equal).
/// Each output pixel is `Σ wₖ αₖ vₖ / Σ wₖ αₖ` with alpha
/// `Σ wₖ αₖ / Σ wₖ`, so a pixel covered by only some images shows those.
/// The result is RGBA8, or RGBA16 when any input has 16 bits or more.
pub fn blend(images: &[DynamicImage], weights: Option<&[f64]>) -> Result<DynamicImage> {
    let first = images
        .first()
        .ok_or_else(|| Error::Invalid("nothing to blend: no images".into()))?;
    let (w, h) = (first.width(), first.height());
    let ws = blend_weights(weights, images.len())?;
    let total: f64 = ws.iter().sum();
    let n = w as usize * h as usize;
    let mut sum = vec![0f32; n * 3];
    let mut cov = vec![0f32; n];
    let mut deep = false;
    for (k, (img, &wk)) in images.iter().zip(&ws).enumerate() {
        if (img.width(), img.height()) != (w, h) {
            return Err(Error::Invalid(format!(
                "image {k} is {}×{}, image 0 is {w}×{h}: blend needs aligned images of one size",
                img.width(),
                img.height()
            )));
        }
        deep |= img.color().bits_per_pixel() / u16::from(img.color().channel_count()) > 8;
        if wk == 0.0 {
            continue;
        }
        let rgba = img.to_rgba32f();
        let wk = wk as f32;
        // Plain slices, one pass: no per-pixel bounds checks or closures.
        for ((s, c), p) in sum
            .chunks_exact_mut(3)
            .zip(cov.iter_mut())
            .zip(rgba.as_raw().chunks_exact(4))
        {
            let a = wk * p[3];
            s[0] += a * p[0];
            s[1] += a * p[1];
            s[2] += a * p[2];
            *c += a;
        }
    }
    let inv_total = (1.0 / total) as f32;
    let mut out = vec![0f32; n * 4];
    for ((o, s), &c) in out.chunks_exact_mut(4).zip(sum.chunks_exact(3)).zip(&cov) {
        if c > 0.0 {
            let r = 1.0 / c;
            o[0] = s[0] * r;
            o[1] = s[1] * r;
            o[2] = s[2] * r;
            o[3] = (c * inv_total).min(1.0);
        }
    }
    let img = ImageBuffer::<Rgba<f32>, _>::from_raw(w, h, out)
        .map(DynamicImage::ImageRgba32F)
        .ok_or_else(|| Error::Invalid(format!("blend buffer does not fit {w}×{h}")))?;
    Ok(if deep {
        DynamicImage::ImageRgba16(img.to_rgba16())
    } else {
        DynamicImage::ImageRgba8(img.to_rgba8())
    })
}

/// Flattens an image with alpha (coverage) to RGB8 for formats without
/// alpha: `α·v + (1 − α)·colour` for [`Background::Color`]; for
/// [`Background::MeanBorder`], uncovered pixels take the mean colour of
/// the covered area's rim and covered ones keep their colour.
pub fn flatten(img: &DynamicImage, background: Background) -> Result<DynamicImage> {
    match background {
        Background::Color(c) => {
            let bg = [
                c[0] as f32 / 65535.0,
                c[1] as f32 / 65535.0,
                c[2] as f32 / 65535.0,
            ];
            let rgba = img.to_rgba32f();
            let mut out = Vec::with_capacity(rgba.as_raw().len() / 4 * 3);
            for p in rgba.as_raw().chunks_exact(4) {
                let a = p[3];
                for k in 0..3 {
                    let v = a * p[k] + (1.0 - a) * bg[k];
                    out.push((v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8);
                }
            }
            ImageBuffer::from_raw(img.width(), img.height(), out)
                .map(DynamicImage::ImageRgb8)
                .ok_or_else(|| Error::Invalid("flatten buffer size".into()))
        }
        Background::MeanBorder => {
            let mut acc = Accumulator::new(img.width(), img.height(), 3)?;
            acc.add(img)?;
            Ok(acc.finish_8bit(Background::MeanBorder))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::RgbaImage;

    fn solid(v: [u8; 4]) -> DynamicImage {
        DynamicImage::ImageRgba8(RgbaImage::from_pixel(4, 3, Rgba(v)))
    }

    #[test]
    fn weighted_mean_over_covered_pixels() {
        let out = blend(
            &[solid([200, 0, 0, 255]), solid([0, 100, 0, 255])],
            Some(&[3.0, 1.0]),
        )
        .unwrap()
        .to_rgba8();
        assert_eq!(out.get_pixel(1, 1).0, [150, 25, 0, 255]);
        // An uncovered image does not darken the other; alpha is the covered share.
        let out = blend(&[solid([200, 0, 0, 255]), solid([0, 0, 0, 0])], None)
            .unwrap()
            .to_rgba8();
        assert_eq!(out.get_pixel(0, 0).0, [200, 0, 0, 128]);
    }

    #[test]
    fn bad_blends_are_errors() {
        assert!(blend(&[], None).is_err());
        assert!(blend(&[solid([0; 4])], Some(&[1.0, 2.0])).is_err());
        assert!(blend(&[solid([0; 4])], Some(&[-1.0])).is_err());
        assert!(blend(&[solid([0; 4])], Some(&[0.0])).is_err());
        let other = DynamicImage::new_rgba8(5, 5);
        assert!(blend(&[solid([0; 4]), other], None).is_err());
    }

    #[test]
    fn flatten_composites_over_the_colour() {
        let f = flatten(&solid([255, 0, 0, 128]), Background::Color([0, 0, 65535]))
            .unwrap()
            .to_rgb8();
        let p = f.get_pixel(0, 0).0;
        assert!((p[0] as i32 - 128).abs() <= 1 && p[1] == 0 && (p[2] as i32 - 127).abs() <= 1);
    }
}
