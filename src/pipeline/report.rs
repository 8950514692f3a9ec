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
    // Sums of alpha on the image's own scale, so no copy is made.
    fn mean<T: Copy + Into<f64>>(data: &[T], stride: usize, full: f64) -> f64 {
        let n = data.len() / stride;
        if n == 0 {
            return 0.0;
        }
        let s: f64 = data
            .chunks_exact(stride)
            .map(|p| p[stride - 1].into())
            .sum();
        s / (n as f64 * full)
    }
    use DynamicImage as D;
    match img {
        D::ImageLumaA8(b) => mean(b.as_raw(), 2, 255.0),
        D::ImageRgba8(b) => mean(b.as_raw(), 4, 255.0),
        D::ImageLumaA16(b) => mean(b.as_raw(), 2, 65535.0),
        D::ImageRgba16(b) => mean(b.as_raw(), 4, 65535.0),
        D::ImageRgba32F(b) => mean(b.as_raw(), 4, 1.0),
        _ => 1.0,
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
