//! Landmark shapes and the files that hold them.
//!
//! Readers and writers for CSV (wide, long, split and plain `x,y` layouts),
//! WebMorph/Psychomorph `.tem` and iBUG `.pts`, and the directory walk that
//! pairs images with their landmark files. All coordinates are in the frame
//! of `DESIGN.md` §2: pixel centres at integer coordinates, 0-based, x right,
//! y down. `.pts` files are 1-based on disk and converted on read and write.

pub use nalgebra::Point2;

use crate::error::{Error, Location};
use std::path::PathBuf;

/// A 2-D point in pixel coordinates.
pub type Point = Point2<f64>;

/// One face's landmarks: an ordered list of points.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Shape {
    /// The points, in the order of the landmark scheme.
    pub points: Vec<Point>,
}

impl Shape {
    /// A shape from points.
    pub fn new(points: Vec<Point>) -> Self {
        Shape { points }
    }
    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }
    /// True when the shape has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// A WebMorph line definition from a `.tem` file: kept so that a `.tem`
/// written back is still a valid WebMorph template.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TemLine {
    /// The type flag WebMorph writes before each line (0 open, 1 closed).
    pub flag: u32,
    /// The point indices on the line.
    pub points: Vec<usize>,
}

/// One face read from a landmark file.
#[derive(Debug, Clone, PartialEq)]
pub struct Face {
    /// The image this face belongs to, resolved against the CSV's folder (or
    /// `--images`), or the image found beside a `.tem`/`.pts` file. `None`
    /// for files that name no image (a plain `x,y` point file).
    pub image: Option<PathBuf>,
    /// The name of the face as the input spells it (the CSV's image column,
    /// or the landmark file's stem), used in reports and output names.
    pub name: String,
    /// The landmarks.
    pub shape: Shape,
    /// `.tem` line definitions, empty for other formats.
    pub lines: Vec<TemLine>,
    /// Where the face was read from (file, and first line for CSV rows).
    pub source: Location,
}

/// A landmark file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// CSV `image,x0,y0,x1,y1,...`, one row per face.
    CsvWide,
    /// CSV `image,point,x,y`, one row per point.
    CsvLong,
    /// CSV as OpenFace writes it: an image column, `x_0..x_{n-1}`, `y_0..y_{n-1}`.
    CsvSplit,
    /// CSV `x,y`: one shape, one row per point, no image.
    CsvXy,
    /// WebMorph/Psychomorph `.tem`.
    Tem,
    /// iBUG `.pts` (1-based on disk).
    Pts,
}

/// A face that could not be read, kept so the batch can report it and go on.
#[derive(Debug)]
pub struct Skipped {
    /// The face's name or image, where known.
    pub name: Option<String>,
    /// The image path, where known.
    pub image: Option<PathBuf>,
    /// Why it was skipped.
    pub error: Error,
}

/// The result of reading a batch of landmarks: the faces read, the entries
/// skipped with their errors, and notes (rows skipped on purpose, such as
/// OpenFace rows with `success` 0).
#[derive(Debug, Default)]
pub struct LandmarkSet {
    /// The faces read, in input order.
    pub faces: Vec<Face>,
    /// Entries that could not be read.
    pub skipped: Vec<Skipped>,
    /// Informational notes for the report.
    pub notes: Vec<String>,
}
