//! Landmark shapes and the files that hold them.
//!
//! Readers and writers for CSV (wide, long, split and plain `x,y` layouts),
//! WebMorph/Psychomorph `.tem` and iBUG `.pts`, and the directory walk that
//! pairs images with their landmark files. All coordinates are in the frame
//! of `DESIGN.md` §2: pixel centres at integer coordinates, 0-based, x right,
//! y down. `.pts` files are 1-based on disk and converted on read and write.

//!
//! Reading is batch-tolerant: a face CSV or a directory walk gives a
//! [`LandmarkSet`] in which each bad row or file becomes a [`Skipped`] entry
//! naming the file and 1-based line, and the rest of the batch goes on. A
//! file that holds one shape (`.tem`, `.pts`, `x,y` CSV) read on its own, and
//! whole-file problems (cannot open, unrecognised header), give `Err`.
//!
//! Point counts: every face of a batch must have the same number of points.
//! The count that most faces have wins (ties go to the count seen first);
//! faces with another count are skipped with an error naming their file and
//! line. The majority is used rather than the first face so that one broken
//! first file does not throw out the rest of a batch.

pub use nalgebra::Point2;

use crate::error::{Error, Location, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

mod csv;
mod discover;
mod pts;
mod tem;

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

impl Skipped {
    /// What a report calls the entry: its face name, else its image, else
    /// the place its error names (a repeated header line, an unreadable
    /// file of a folder walked).
    pub fn label(&self) -> String {
        if let Some(n) = &self.name {
            return n.clone();
        }
        if let Some(p) = &self.image {
            return p.display().to_string();
        }
        match &self.error {
            Error::Parse { at, .. } => at.to_string(),
            e => e
                .path()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
        }
    }

    /// The files the entry came from, where known: its image and the file
    /// its error names.
    pub fn paths(&self) -> impl Iterator<Item = &Path> {
        self.image.as_deref().into_iter().chain(self.error.path())
    }

    /// Why, as one line of a report (no trailing newline).
    pub fn reason(&self) -> String {
        self.error.to_string().trim_end().to_string()
    }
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
    /// The format of the file read, where it is a CSV (its layout), so that
    /// what is written from it can keep that layout; `None` otherwise.
    pub format: Option<Format>,
}

/// How to read a batch of landmarks.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Folder that CSV image paths (and the images of single `.tem`/`.pts`
    /// files) are relative to; `None`: the landmark file's own folder.
    /// A directory walk always pairs images found beside their landmarks.
    pub images_dir: Option<PathBuf>,
    /// Skip faces whose image file does not exist (an [`Error::Image`]
    /// naming the image).
    pub check_images: bool,
}

/// The layout of a landmark CSV (see [`Format`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CsvLayout {
    /// `image,x0,y0,x1,y1,...`: one row per face.
    Wide,
    /// `image,point,x,y`: one row per point.
    Long,
    /// OpenFace style: `image, x_0..x_{n-1}, y_0..y_{n-1}`.
    Split,
    /// `x,y`: one shape with no image, one row per point.
    Xy,
}

impl From<CsvLayout> for Format {
    fn from(layout: CsvLayout) -> Format {
        match layout {
            CsvLayout::Wide => Format::CsvWide,
            CsvLayout::Long => Format::CsvLong,
            CsvLayout::Split => Format::CsvSplit,
            CsvLayout::Xy => Format::CsvXy,
        }
    }
}

impl Format {
    /// The format for `path`, by its extension (case-insensitive): `.tem`,
    /// `.pts`, or `.csv` in `layout` (default [`CsvLayout::Wide`]). `layout`
    /// is ignored for `.tem` and `.pts`.
    pub fn from_path(path: &Path, layout: Option<CsvLayout>) -> Result<Format> {
        match extension(path).as_deref() {
            Some("csv") => Ok(layout.unwrap_or(CsvLayout::Wide).into()),
            Some("tem") => Ok(Format::Tem),
            Some("pts") => Ok(Format::Pts),
            _ => Err(Error::Invalid(format!(
                "{}: cannot tell the landmark format from the name; use .csv, .tem or .pts",
                path.display()
            ))),
        }
    }

    /// The CSV layout of a CSV format, `None` for `.tem` and `.pts`.
    pub fn csv_layout(self) -> Option<CsvLayout> {
        match self {
            Format::CsvWide => Some(CsvLayout::Wide),
            Format::CsvLong => Some(CsvLayout::Long),
            Format::CsvSplit => Some(CsvLayout::Split),
            Format::CsvXy => Some(CsvLayout::Xy),
            Format::Tem | Format::Pts => None,
        }
    }

    /// The file extension for this format, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Tem => "tem",
            Format::Pts => "pts",
            _ => "csv",
        }
    }
}

/// What [`convert`] did.
#[derive(Debug, Default)]
pub struct ConvertSummary {
    /// The files written, in input order.
    pub outputs: Vec<PathBuf>,
    /// How many faces were written.
    pub written: usize,
    /// Input entries that could not be read or written.
    pub skipped: Vec<Skipped>,
    /// Notes from reading the input.
    pub notes: Vec<String>,
}

/// Image extensions paired with landmark files (compared case-insensitively).
pub const IMAGE_EXTENSIONS: &[&str] = &[
    "jpg", "jpeg", "png", "ppm", "pgm", "tif", "tiff", "bmp", "webp",
];

/// Reads landmarks from `path`: a CSV (layout told by its header), a `.tem`,
/// a `.pts`, or a directory, walked for images paired with `.tem`/`.pts`
/// files of the same name (see the module docs for what is skipped). Faces
/// whose point count differs from the batch's majority are skipped
/// ([`majority_point_count`]).
pub fn read_path(path: &Path, opts: &ReadOptions) -> Result<LandmarkSet> {
    let mut set = read_batch(path, opts)?;
    majority_point_count(&mut set);
    Ok(set)
}

/// [`read_path`] without the majority vote on point counts, for a caller
/// that knows which counts it can use (a template and the schemes it
/// derives its points from): the vote would drop the faces that fit the
/// template when most of the batch does not.
pub fn read_batch(path: &Path, opts: &ReadOptions) -> Result<LandmarkSet> {
    // Said once, not as "image not found" for every row; a folder not
    // there is fine where the images are not looked for.
    let wrong = |d: &&Path| !d.is_dir() && (d.exists() || opts.check_images);
    if let Some(dir) = opts.images_dir.as_deref().filter(wrong) {
        return Err(Error::Invalid(format!(
            "--images {}: {}; it names the folder the images are found in",
            dir.display(),
            if dir.exists() {
                "not a folder"
            } else {
                "no such folder"
            }
        )));
    }
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return discover::walk(path);
    }
    match extension(path).as_deref() {
        Some("csv") => self::csv::read(path, opts).map(each_image_once),
        Some("tem") | Some("pts") => read_single(path, opts),
        _ => Err(Error::Invalid(format!(
            "{}: not a landmark file (expected .csv, .tem, .pts or a directory)",
            path.display()
        ))),
    }
}

/// Keeps the first face of each image file: rows that name one image in
/// two spellings (`a.png`, `./a.png`, through a link) would weigh it twice
/// in a composite. Same points: a note; other points: an error entry, as
/// for a row repeated under the same name.
fn each_image_once(mut set: LandmarkSet) -> LandmarkSet {
    let key = |p: &Path| {
        std::fs::canonicalize(p).unwrap_or_else(|_| {
            p.components()
                .filter(|c| *c != std::path::Component::CurDir)
                .collect()
        })
    };
    let mut first: HashMap<PathBuf, usize> = HashMap::new();
    let faces = std::mem::take(&mut set.faces);
    for f in faces {
        let Some(image) = &f.image else {
            set.faces.push(f);
            continue;
        };
        let k = key(image);
        match first.get(&k) {
            None => {
                first.insert(k, set.faces.len());
                set.faces.push(f);
            }
            Some(&i) => {
                let seen = &set.faces[i];
                let what = format!(
                    "{} ({}) names the image of {} ({}), {}",
                    f.name,
                    f.source,
                    seen.name,
                    seen.source,
                    image.display()
                );
                if seen.shape == f.shape {
                    set.notes
                        .push(format!("{what}, with the same points; it is ignored"));
                } else {
                    set.skipped.push(Skipped {
                        name: Some(f.name.clone()),
                        image: Some(image.clone()),
                        error: Error::parse(
                            f.source.clone(),
                            format!(
                                "{what}, with other points; {} is used, this row is ignored",
                                seen.name
                            ),
                        ),
                    });
                }
            }
        }
    }
    set
}

/// Reads exactly one shape: an `x,y` CSV, a face CSV with one row, a `.tem`
/// or a `.pts`. Anything else (several faces, a skipped row) is an error.
pub fn read_shape(path: &Path) -> Result<Shape> {
    let mut set = read_path(path, &ReadOptions::default())?;
    if let Some(s) = set.skipped.drain(..).next() {
        return Err(s.error);
    }
    match set.faces.len() {
        1 => Ok(set.faces.swap_remove(0).shape),
        n => Err(Error::Invalid(format!(
            "{}: expected one shape, found {n} faces",
            path.display()
        ))),
    }
}

/// Writes faces to `path` in `format`. CSV layouts write one row per face
/// (one shape for [`Format::CsvXy`]); the image column is the face's name
/// when that names its image from the CSV's folder, else the image path
/// (relative to the CSV's folder where it lies below it). `.tem` and `.pts`
/// need exactly one face. Written atomically.
pub fn write_faces(path: &Path, faces: &[Face], format: Format) -> Result<()> {
    match format {
        Format::Tem | Format::Pts => {
            let [face] = faces else {
                return Err(Error::Invalid(format!(
                    "{}: a .{} file holds one face, {} given",
                    path.display(),
                    format.extension(),
                    faces.len()
                )));
            };
            if format == Format::Tem {
                tem::write(path, &face.shape, &face.lines)
            } else {
                pts::write(path, &face.shape)
            }
        }
        _ => self::csv::write(path, faces, format),
    }
}

/// Writes one shape to `path`, format by extension: `.csv` as `x,y`, `.tem`
/// (with no line definitions), `.pts`.
pub fn write_shape(path: &Path, shape: &Shape) -> Result<()> {
    match Format::from_path(path, Some(CsvLayout::Xy))? {
        Format::Tem => tem::write(path, shape, &[]),
        Format::Pts => pts::write(path, shape),
        _ => self::csv::write_xy(path, shape),
    }
}

/// Converts landmarks from any readable input to any format, chosen by
/// `output`'s extension (`layout` picks the CSV layout, default wide).
/// For `.tem`/`.pts` output from an input holding several faces, `output`
/// is a directory (created) that receives one `NAME.tem`/`NAME.pts` per
/// face, `NAME` being the face's name without an image extension (only its
/// file name when the name is absolute or has `..`). An input with no
/// readable face is an error.
pub fn convert(input: &Path, output: &Path, layout: Option<CsvLayout>) -> Result<ConvertSummary> {
    let format = Format::from_path(output, layout)?;
    let set = read_path(input, &ReadOptions::default())?;
    let mut summary = ConvertSummary {
        skipped: set.skipped,
        notes: set.notes,
        ..Default::default()
    };
    if set.faces.is_empty() {
        // Say why: the first bad row, else the first row dropped on purpose
        // (an OpenFace `success` 0, say).
        let why = summary
            .skipped
            .first()
            .map(|s| format!(" (first skipped: {})", s.error))
            .or_else(|| summary.notes.first().map(|n| format!(" ({n})")))
            .unwrap_or_default();
        return Err(Error::parse(
            crate::Location::file(input),
            format!("no faces to write{why}"),
        ));
    }
    let one_file = format.csv_layout().is_some() || set.faces.len() == 1;
    if one_file {
        write_faces(output, &set.faces, format)?;
        summary.written = set.faces.len();
        summary.outputs.push(output.to_path_buf());
        return Ok(summary);
    }
    let mut used: HashMap<PathBuf, String> = HashMap::new();
    for face in set.faces {
        let rel = output_name(&face.name, format.extension());
        if let Some(first) = used.get(&rel) {
            summary.skipped.push(Skipped {
                name: Some(face.name.clone()),
                image: face.image.clone(),
                error: Error::Invalid(format!(
                    "{}: face {:?} would overwrite the file written for {first:?}",
                    output.join(&rel).display(),
                    face.name
                )),
            });
            continue;
        }
        let out = output.join(&rel);
        match write_faces(&out, std::slice::from_ref(&face), format) {
            Ok(()) => {
                summary.written += 1;
                summary.outputs.push(out);
                used.insert(rel, face.name);
            }
            Err(error) => summary.skipped.push(Skipped {
                name: Some(face.name),
                image: face.image,
                error,
            }),
        }
    }
    Ok(summary)
}

/// The relative output file for a face named `name`: a relative name keeps
/// its folders (`id1/0001`); an absolute name or one with `..` keeps only
/// its file name, so nothing lands outside the output folder. An image
/// extension is dropped and `ext` added.
fn output_name(name: &str, ext: &str) -> PathBuf {
    use std::path::Component;
    let path = Path::new(name);
    let clean = path
        .components()
        .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
    let mut rel: PathBuf = if clean {
        path.components()
            .filter(|c| matches!(c, Component::Normal(_)))
            .collect()
    } else {
        path.file_name().map(PathBuf::from).unwrap_or_default()
    };
    if rel.as_os_str().is_empty() {
        rel = PathBuf::from("face");
    }
    if extension(&rel).is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.as_str())) {
        rel.set_extension("");
    }
    let mut file = rel.into_os_string();
    file.push(".");
    file.push(ext);
    PathBuf::from(file)
}

/// `path` as the file system will resolve it, also where it does not
/// exist yet: its deepest existing folder canonicalised (links followed),
/// the missing rest appended, a `..` there taking off the name before it
/// (below a missing folder there is no link to follow). Two spellings of
/// one place compare equal, which an output check needs before anything is
/// written.
pub(crate) fn resolved(path: &Path) -> PathBuf {
    use std::path::Component;
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut base = abs.as_path();
    let mut rest = Vec::new();
    let canon = loop {
        if let Ok(c) = std::fs::canonicalize(base) {
            break c;
        }
        match (base.parent(), base.components().next_back()) {
            (Some(p), Some(Component::Normal(n))) => {
                rest.push(Some(n.to_os_string()));
                base = p;
            }
            // `faces/o3/..` with o3 missing: `faces`, once o3 is known.
            (Some(p), Some(Component::ParentDir)) => {
                rest.push(None);
                base = p;
            }
            // The root itself unreadable: as written.
            _ => return abs,
        }
    };
    let mut out = canon;
    for name in rest.into_iter().rev() {
        match name {
            Some(n) => out.push(n),
            None => {
                out.pop();
            }
        }
    }
    out
}

/// Whether a walk of the folder `root` (as [`read_path`] does it) would
/// visit `file`, so that a composite written there would be read back as
/// a face by the next run over `root`. `out` counts as a job's output
/// folder, which the walk skips once its report is written.
pub fn walk_would_read(root: &Path, file: &Path, out: Option<&Path>) -> bool {
    discover::walk_reaches(root, file, out)
}

/// A path's extension, lower-cased.
pub(crate) fn extension(path: &Path) -> Option<String> {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
}

/// The image beside `dir/stem.*` with an image extension, first in
/// [`IMAGE_EXTENSIONS`] order (either case).
pub(crate) fn find_image(dir: &Path, stem: &str) -> Option<PathBuf> {
    for ext in IMAGE_EXTENSIONS {
        for e in [ext.to_string(), ext.to_ascii_uppercase()] {
            let p = dir.join(format!("{stem}.{e}"));
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Parses one coordinate: a finite decimal number.
pub(crate) fn parse_coord(text: &str, at: &Location, what: &str) -> Result<f64> {
    let t = text.trim();
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(Error::parse(
            at.clone(),
            format!("{what} is {t:?}, not a finite number"),
        )),
        Err(_) => Err(Error::parse(
            at.clone(),
            format!("{what} is {t:?}, not a number"),
        )),
    }
}

/// A path as a face's name: itself where it is UTF-8; on Unix, each byte
/// that is not UTF-8 written as `\xHH`, so that two names that differ only
/// there stay two names (lossily, both `a\xff` and `a\xfe` became `a�`,
/// and one face's aligned image overwrote the other's).
fn path_name(p: &Path) -> String {
    #[cfg(unix)]
    {
        use std::fmt::Write;
        use std::os::unix::ffi::OsStrExt;
        let mut out = String::new();
        for chunk in p.as_os_str().as_bytes().utf8_chunks() {
            out.push_str(chunk.valid());
            for b in chunk.invalid() {
                let _ = write!(out, "\\x{b:02x}");
            }
        }
        out
    }
    #[cfg(not(unix))]
    {
        p.to_string_lossy().into_owned()
    }
}

/// Reads one `.tem` or `.pts` file as a one-face set; its image is looked
/// for beside it (or in `opts.images_dir`).
fn read_single(path: &Path, opts: &ReadOptions) -> Result<LandmarkSet> {
    let (shape, lines) = read_landmark_file(path)?;
    let stem = path
        .file_stem()
        .map(|s| path_name(Path::new(s)))
        .unwrap_or_default();
    let dir = match &opts.images_dir {
        Some(d) => d.clone(),
        None => path.parent().map(Path::to_path_buf).unwrap_or_default(),
    };
    let image = find_image(&dir, &stem);
    let mut set = LandmarkSet::default();
    if opts.check_images && image.is_none() {
        set.skipped.push(Skipped {
            name: Some(stem.clone()),
            image: None,
            error: Error::image(
                dir.join(&stem),
                format!(
                    "no image for {} (looked for {stem}.jpg, .png, ...)",
                    path.display()
                ),
            ),
        });
        return Ok(set);
    }
    set.faces.push(Face {
        image,
        name: stem,
        shape,
        lines,
        source: Location::file(path),
    });
    Ok(set)
}

/// Parses a `.tem` or `.pts` file by extension.
pub(crate) fn read_landmark_file(path: &Path) -> Result<(Shape, Vec<TemLine>)> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    // Editors on Windows start UTF-8 files with a byte-order mark.
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    if extension(path).as_deref() == Some("pts") {
        Ok((pts::parse(text, path)?, Vec::new()))
    } else {
        tem::parse(text, path)
    }
}

/// Moves faces whose point count differs from the batch's majority count
/// (ties: the count seen first) into `skipped`.
pub fn majority_point_count(set: &mut LandmarkSet) {
    if set.faces.len() < 2 {
        return;
    }
    // (count, first position): ties go to the count seen first.
    let mut tally: HashMap<usize, (usize, usize)> = HashMap::new();
    for (i, f) in set.faces.iter().enumerate() {
        tally.entry(f.shape.len()).or_insert((0, i)).0 += 1;
    }
    let Some((&want, _)) = tally
        .iter()
        .max_by(|a, b| a.1 .0.cmp(&b.1 .0).then(b.1 .1.cmp(&a.1 .1)))
    else {
        return;
    };
    if tally.len() == 1 {
        return;
    }
    let n_want = tally[&want].0;
    let faces = std::mem::take(&mut set.faces);
    for f in faces {
        if f.shape.len() == want {
            set.faces.push(f);
        } else {
            let msg = format!(
                "{} has {} points, but {n_want} of the batch's faces have {want}",
                f.name,
                f.shape.len()
            );
            set.skipped.push(Skipped {
                name: Some(f.name),
                image: f.image,
                error: Error::parse(f.source, msg),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walks_reach_below_missing_folders_and_through_links() {
        // `faces/o3/../c.png` with o3 missing is `faces/c.png`, which the
        // next walk of faces reads: it was left as written, and the
        // composite guard took `..` for a hidden folder.
        let tmp = tempfile::tempdir().unwrap();
        let faces = tmp.path().join("faces");
        std::fs::create_dir(&faces).unwrap();
        let canon = std::fs::canonicalize(&faces).unwrap();
        let sneaky = faces.join("o3").join("..").join("c.png");
        assert_eq!(resolved(&sneaky), canon.join("c.png"));
        assert_eq!(
            resolved(&faces.join("a/b/../../c.png")),
            canon.join("c.png")
        );
        assert!(walk_would_read(&faces, &sneaky, Some(&faces.join("o3"))));
        assert!(!walk_would_read(
            &faces,
            &faces.join("o3/c.png"),
            Some(&faces.join("o3"))
        ));
        // Through a link to a folder elsewhere, which the walk follows.
        #[cfg(unix)]
        {
            let elsewhere = tmp.path().join("elsewhere");
            std::fs::create_dir(&elsewhere).unwrap();
            std::os::unix::fs::symlink(&elsewhere, faces.join("ext")).unwrap();
            assert!(walk_would_read(&faces, &faces.join("ext/c.png"), None));
            assert!(!walk_would_read(&faces, &elsewhere.join("c.png"), None));
        }
    }

    #[test]
    fn an_image_named_twice_in_other_spellings_is_read_once() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        std::fs::create_dir(d.join("sub")).unwrap();
        for f in ["a face.png", "b.png"] {
            std::fs::write(d.join(f), b"").unwrap();
        }
        let csv = d.join("lm.csv");
        std::fs::write(
            &csv,
            "image,x0,y0,x1,y1\n\
             a face.png,1,2,3,4\n\
             ./a face.png,1,2,3,4\n\
             b.png,5,6,7,8\n\
             sub/../b.png,5,6,7,9\n",
        )
        .unwrap();
        let set = read_batch(&csv, &ReadOptions::default()).unwrap();
        let names: Vec<&str> = set.faces.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["a face.png", "b.png"]);
        assert!(
            set.notes.iter().any(|n| n.contains("./a face.png")
                && n.contains("names the image of a face.png")
                && n.contains("same points")),
            "{:?}",
            set.notes
        );
        assert_eq!(set.skipped.len(), 1, "{:?}", set.skipped);
        let e = set.skipped[0].error.to_string();
        assert!(e.contains("lm.csv:5") && e.contains("other points"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn names_that_are_not_utf8_stay_apart() {
        use std::ffi::OsStr;
        use std::os::unix::ffi::OsStrExt;
        let a = path_name(Path::new(OsStr::from_bytes(b"dir/a\xff")));
        let b = path_name(Path::new(OsStr::from_bytes(b"dir/a\xfe")));
        assert_eq!(a, "dir/a\\xff");
        assert_eq!(b, "dir/a\\xfe");
        assert_eq!(path_name(Path::new("Zoë/顔 3")), "Zoë/顔 3");
    }

    #[test]
    fn output_names_stay_below_the_folder() {
        for (name, want) in [
            ("001_03.jpg", "001_03.tem"),
            ("id1/0001", "id1/0001.tem"),
            ("./a/b.PNG", "a/b.tem"),
            ("/abs/dir/x.jpg", "x.tem"),
            ("../up/y.jpeg", "y.tem"),
            ("a.b", "a.b.tem"),
            ("", "face.tem"),
        ] {
            assert_eq!(output_name(name, "tem"), PathBuf::from(want), "{name:?}");
        }
    }

    fn face(n: usize, line: usize) -> Face {
        Face {
            image: None,
            name: format!("f{line}"),
            shape: Shape::new(vec![Point::origin(); n]),
            lines: Vec::new(),
            source: Location::line("x.csv", line),
        }
    }

    #[test]
    fn majority_point_count_wins_ties_go_to_the_first() {
        let mut set = LandmarkSet {
            faces: vec![face(5, 2), face(3, 3), face(3, 4), face(5, 5), face(3, 6)],
            ..Default::default()
        };
        majority_point_count(&mut set);
        let kept: Vec<usize> = set
            .faces
            .iter()
            .map(|f| f.source.line.unwrap_or(0))
            .collect();
        assert_eq!(kept, [3, 4, 6]);
        assert_eq!(set.skipped.len(), 2);
        assert!(matches!(&set.skipped[0].error, Error::Parse { at, .. } if at.line == Some(2)));
        let mut tie = LandmarkSet {
            faces: vec![face(4, 2), face(6, 3)],
            ..Default::default()
        };
        majority_point_count(&mut tie);
        assert_eq!(tie.faces[0].shape.len(), 4);
        assert_eq!(tie.skipped.len(), 1);
    }
}
