//! `report.csv`: one row per input face.

use crate::error::Result;
use crate::fsutil::write_atomic_with;
use image::DynamicImage;
use std::path::Path;

/// What became of one face.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Aligned (and averaged, for `run`).
    Ok,
    /// Could not be read, fitted or warped; left out.
    Error,
    /// Its landmarks fit the set's mean far worse than the others'
    /// (robust z-score); left out of the composite unless kept.
    Outlier,
}

impl Status {
    /// The word written in the report.
    pub fn as_str(&self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Error => "error",
            Status::Outlier => "outlier",
        }
    }
}

/// One row of `report.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The face's name (the image as the input names it).
    pub image: String,
    /// Outcome.
    pub status: Status,
    /// The error, or notes for a face that was aligned.
    pub message: String,
    /// rms residual of the alignment points (canvas px).
    pub align_rms_px: Option<f64>,
    /// rms of all points against the template (canvas px).
    pub all_rms_px: Option<f64>,
    /// Mean coverage (alpha) of the aligned image over the canvas, 0..1:
    /// the share of the canvas the face fills. Kept here because a JPEG
    /// aligned image has no alpha to carry it. `None` where no aligned
    /// image was made (errors, and outliers left out of the composite).
    pub coverage: Option<f64>,
}

/// The report header. The first five columns keep their order (readers
/// index them); later columns are appended.
pub const HEADER: [&str; 6] = [
    "image",
    "status",
    "message",
    "align_rms_px",
    "all_rms_px",
    "coverage",
];

/// Mean alpha of `img` over its whole canvas, 0..1 (1 for an image
/// without alpha, which covers everything).
pub fn coverage(img: &DynamicImage) -> f64 {
    let n = img.width() as f64 * img.height() as f64;
    if n == 0.0 {
        return 0.0;
    }
    covered(img) / n
}

/// `Σ alpha` of `img` on the 0..1 scale: the pixels it covers, partly
/// covered ones counted in part (every pixel for an image without alpha).
pub fn covered(img: &DynamicImage) -> f64 {
    // Integer sums of alpha on the image's own scale: exact, no copy, and
    // in blocks the compiler vectorises (one f64 add per pixel was a
    // latency-bound chain that cost ~2 ms on a 1024² canvas).
    fn sum<T: Copy + Into<u64>, const S: usize>(data: &[T], full: f64) -> f64 {
        // A block of 4096 pixels of 16-bit alpha sums below 2³² in u32.
        let s: u64 = data
            .as_chunks::<S>()
            .0
            .chunks(4096)
            .map(|b| {
                b.iter()
                    .map(|p| Into::<u64>::into(p[S - 1]) as u32)
                    .sum::<u32>() as u64
            })
            .sum();
        s as f64 / full
    }
    use DynamicImage as D;
    match img {
        D::ImageLumaA8(b) => sum::<_, 2>(b.as_raw(), 255.0),
        D::ImageRgba8(b) => {
            // What the warp writes, per band in a pipeline run: alpha as the
            // top byte of each pixel's little-endian word vectorises (the
            // byte loop above is 2× slower here).
            let s: u64 = b
                .as_raw()
                .as_chunks::<4>()
                .0
                .chunks(4096)
                .map(|b| b.iter().map(|p| u32::from_le_bytes(*p) >> 24).sum::<u32>() as u64)
                .sum();
            s as f64 / 255.0
        }
        D::ImageLumaA16(b) => sum::<_, 2>(b.as_raw(), 65535.0),
        D::ImageRgba16(b) => sum::<_, 4>(b.as_raw(), 65535.0),
        D::ImageRgba32F(b) => b.as_raw().chunks_exact(4).map(|p| p[3] as f64).sum(),
        other => other.width() as f64 * other.height() as f64,
    }
}

/// Writes the rows atomically as CSV.
pub fn write(path: &Path, rows: &[Row]) -> Result<()> {
    write_atomic_with(path, |w| {
        let mut csv = csv::Writer::from_writer(w);
        csv.write_record(HEADER)?;
        let num = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
        for r in rows {
            csv.write_record([
                r.image.as_str(),
                r.status.as_str(),
                r.message.as_str(),
                &num(r.align_rms_px),
                &num(r.all_rms_px),
                &num(r.coverage),
            ])?;
        }
        csv.flush()?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, LumaA, Rgba};

    #[test]
    fn coverage_is_the_exact_mean_alpha() {
        // 5000 pixels: more than one 4096-pixel block.
        let img = ImageBuffer::from_fn(100, 50, |x, _| {
            Rgba([200, 9, 77, if x < 25 { 255 } else { 17 }])
        });
        // (25·255 + 75·17) / (100·255)
        assert_eq!(coverage(&DynamicImage::ImageRgba8(img)), 0.3);
        let img = ImageBuffer::from_fn(100, 50, |x, _| LumaA([201u8, (x < 50) as u8 * 255]));
        assert_eq!(coverage(&DynamicImage::ImageLumaA8(img)), 0.5);
        let img = ImageBuffer::from_fn(100, 50, |x, _| {
            LumaA([0u16, if x % 2 == 0 { 65535 } else { 0 }])
        });
        assert_eq!(coverage(&DynamicImage::ImageLumaA16(img)), 0.5);
        let img = ImageBuffer::from_pixel(3, 3, image::Rgb([1u8, 2, 3]));
        assert_eq!(coverage(&DynamicImage::ImageRgb8(img)), 1.0);
        let img: ImageBuffer<Rgba<f32>, Vec<f32>> =
            ImageBuffer::from_pixel(4, 4, Rgba([0.0, 0.0, 0.0, 0.5]));
        assert_eq!(coverage(&DynamicImage::ImageRgba32F(img)), 0.5);
    }
}
