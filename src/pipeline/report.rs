//! `report.csv`: one row per input face.

use crate::error::Result;
use crate::fsutil::write_atomic_with;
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
}

/// The report header.
pub const HEADER: [&str; 5] = ["image", "status", "message", "align_rms_px", "all_rms_px"];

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
            ])?;
        }
        csv.flush()?;
        Ok(())
    })
}
