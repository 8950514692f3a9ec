//! Landmark CSV files in four layouts, told apart by the header:
//!
//! - `x,y`: one shape, one row per point, no image;
//! - long: an image column, `point`, `x`, `y`: one row per point, rows of
//!   an image in any order, every point 0..n-1 exactly once;
//! - split (OpenFace): an image column, `x_0..x_{n-1}`, `y_0..y_{n-1}`, other
//!   columns ignored; rows with `success` 0 are skipped with a note;
//! - wide: an image column, `x0,y0,x1,y1,...`, other columns ignored.
//!
//! Fields are trimmed (OpenFace writes `, ` between columns). The image
//! column may be called `image`, `img`, `file`, `filename`, `path`,
//! `input`, `name`, ... (case-insensitive). `x_N`/`y_N` are matched
//! case-sensitively because OpenFace's `X_N, Y_N, Z_N` are 3-D landmarks.

use super::{
    parse_coord, CsvLayout, Face, Format, LandmarkSet, Point, ReadOptions, Shape, Skipped,
};
use crate::error::{Error, Location, Result};
use crate::fsutil::write_atomic_with;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Names accepted for the image column, in order of preference.
const IMAGE_COLUMNS: &[&str] = &[
    "image",
    "img",
    "image_path",
    "imagepath",
    "image_file",
    "image_name",
    "file",
    "filename",
    "file_name",
    "filepath",
    "file_path",
    "path",
    "input",
    "name",
];

/// Names accepted for the point-index column of the long layout.
const POINT_COLUMNS: &[&str] = &["point", "index", "landmark", "idx", "pt"];

/// The columns of a recognised header.
enum Layout {
    Xy,
    Long {
        image: usize,
        point: usize,
        x: usize,
        y: usize,
    },
    /// Wide or split: one row per face, point i in columns `xs[i]`, `ys[i]`.
    Columns {
        image: usize,
        xs: Vec<usize>,
        ys: Vec<usize>,
        success: Option<usize>,
        /// OpenFace's split layout (`x_0..x_N, y_0..y_N`), not the wide one.
        split: bool,
    },
}

impl Layout {
    /// The format a file of this layout is written back in.
    fn format(&self) -> Format {
        match self {
            Layout::Xy => Format::CsvXy,
            Layout::Long { .. } => Format::CsvLong,
            Layout::Columns { split: true, .. } => Format::CsvSplit,
            Layout::Columns { split: false, .. } => Format::CsvWide,
        }
    }
}

/// Finds the header's point columns named `x{sep}{i}` / `y{sep}{i}` (`names`
/// already cased as they must match), or `None` when there is no `x…0`.
fn indexed_columns(
    names: &[String],
    sep: &str,
    at: &Location,
) -> Result<Option<(Vec<usize>, Vec<usize>)>> {
    let mut xs: BTreeMap<usize, usize> = BTreeMap::new();
    let mut ys: BTreeMap<usize, usize> = BTreeMap::new();
    for (c, name) in names.iter().enumerate() {
        let (map, rest) = if let Some(r) = name.strip_prefix('x') {
            (&mut xs, r)
        } else if let Some(r) = name.strip_prefix('y') {
            (&mut ys, r)
        } else {
            continue;
        };
        let Some(digits) = rest.strip_prefix(sep) else {
            continue;
        };
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Ok(i) = digits.parse::<usize>() else {
            continue;
        };
        if let Some(prev) = map.insert(i, c) {
            return Err(Error::parse(
                at.clone(),
                format!("columns {} and {} both name point {i}", prev + 1, c + 1),
            ));
        }
    }
    if !xs.contains_key(&0) {
        return Ok(None);
    }
    let n = xs.len().max(ys.len());
    for i in 0..n {
        for (axis, map) in [("x", &xs), ("y", &ys)] {
            if !map.contains_key(&i) {
                return Err(Error::parse(
                    at.clone(),
                    format!(
                        "header has point columns up to {} but no {axis}{sep}{i}",
                        n - 1
                    ),
                ));
            }
        }
    }
    Ok(Some((
        xs.into_values().collect(),
        ys.into_values().collect(),
    )))
}

/// Recognises the layout from the (trimmed) header fields; errors point at
/// `at`, the header's line.
fn sniff(header: &[String], at: &Location) -> Result<Layout> {
    let at = at.clone();
    // A map, not a pairwise scan: a header of 10^6 columns must not take
    // 10^12 comparisons.
    let mut seen: HashMap<&str, usize> = HashMap::with_capacity(header.len());
    for (i, a) in header.iter().enumerate() {
        if let Some(first) = seen.insert(a, i) {
            return Err(Error::parse(
                at,
                format!(
                    "column {a:?} appears twice (columns {} and {})",
                    first + 1,
                    i + 1
                ),
            ));
        }
    }
    let lower: Vec<String> = header.iter().map(|h| h.to_ascii_lowercase()).collect();
    let col = |names: &[&str]| names.iter().find_map(|n| lower.iter().position(|h| h == n));
    if lower == ["x", "y"] {
        return Ok(Layout::Xy);
    }
    let image = col(IMAGE_COLUMNS);
    let no_image = || {
        Error::parse(
            at.clone(),
            format!(
                "no image column (name one of: {})",
                IMAGE_COLUMNS.join(", ")
            ),
        )
    };
    if let (Some(point), Some(x), Some(y)) = (col(POINT_COLUMNS), col(&["x"]), col(&["y"])) {
        let image = image.ok_or_else(no_image)?;
        return Ok(Layout::Long { image, point, x, y });
    }
    let success = col(&["success"]);
    // Split first: its `x_0` must not be taken for something else.
    if let Some((xs, ys)) = indexed_columns(header, "_", &at)? {
        return Ok(Layout::Columns {
            image: image.ok_or_else(no_image)?,
            xs,
            ys,
            success,
            split: true,
        });
    }
    if let Some((xs, ys)) = indexed_columns(&lower, "", &at)? {
        return Ok(Layout::Columns {
            image: image.ok_or_else(no_image)?,
            xs,
            ys,
            success: None,
            split: false,
        });
    }
    Err(Error::parse(
        at,
        format!(
            "unrecognised landmark CSV header {:?}: expected `x,y`, `image,point,x,y`, \
             `image,x0,y0,x1,y1,...` or OpenFace `...,x_0,..,x_N,y_0,..,y_N`",
            header.join(",")
        ),
    ))
}

/// One image's rows in the long layout.
struct Group {
    name: String,
    line: usize,
    points: BTreeMap<usize, (Point, usize)>,
    error: Option<Error>,
}

/// Wraps the file the csv crate reads and notes where each non-empty line
/// starts, so a record's line can be told from its byte position.
///
/// The csv crate's own line count is wrong for CRLF files (a record ends at
/// the `\r`, so the next record's position sits before the `\n` and counts
/// one line too few) and after blank lines (its position is the end of the
/// previous record, before the blank lines it then skips).
struct LineIndex<R> {
    inner: R,
    /// Bytes passed on so far.
    offset: u64,
    /// Line breaks seen so far (`\r\n`, `\n` or a lone `\r`).
    breaks: usize,
    /// The last byte passed on was `\r` (a `\n` after it ends no new line).
    after_cr: bool,
    /// The last byte passed on ended a line (or nothing was passed on yet).
    at_line_start: bool,
    /// (offset, 1-based line) of the first byte of each non-empty line not
    /// yet asked about.
    starts: std::collections::VecDeque<(u64, usize)>,
}

impl<R> LineIndex<R> {
    fn new(inner: R) -> Self {
        LineIndex {
            inner,
            offset: 0,
            breaks: 0,
            after_cr: false,
            at_line_start: true,
            starts: std::collections::VecDeque::new(),
        }
    }

    /// The 1-based line of the first record byte at or after `pos`, the
    /// position the csv crate gives a record: records start a non-empty
    /// line, and only line breaks lie between `pos` and that start.
    /// Positions must be asked for in increasing order (lines before are
    /// forgotten).
    fn line_at(&mut self, pos: u64) -> usize {
        while self.starts.front().is_some_and(|&(o, _)| o < pos) {
            self.starts.pop_front();
        }
        self.starts.front().map_or(self.breaks + 1, |&(_, l)| l)
    }
}

impl<R: std::io::Read> std::io::Read for LineIndex<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for (i, &b) in buf[..n].iter().enumerate() {
            match b {
                b'\r' => {
                    self.breaks += 1;
                    self.after_cr = true;
                    self.at_line_start = true;
                }
                b'\n' => {
                    if !self.after_cr {
                        self.breaks += 1;
                    }
                    self.after_cr = false;
                    self.at_line_start = true;
                }
                _ => {
                    if self.at_line_start {
                        self.starts
                            .push_back((self.offset + i as u64, self.breaks + 1));
                    }
                    self.after_cr = false;
                    self.at_line_start = false;
                }
            }
        }
        self.offset += n as u64;
        Ok(n)
    }
}

/// Reads a landmark CSV.
pub(crate) fn read(path: &Path, opts: &ReadOptions) -> Result<LandmarkSet> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    // The csv reader buffers; the index sees the bytes as it reads them.
    let mut rdr = ::csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(::csv::Trim::All)
        .from_reader(LineIndex::new(file));
    let mut set = LandmarkSet::default();
    let mut rec = ::csv::StringRecord::new();
    let header: Vec<String> = match rdr.read_record(&mut rec) {
        Ok(false) => {
            return Err(Error::parse(
                Location::file(path),
                "empty file: no CSV header",
            ))
        }
        Err(e) => return Err(csv_error(path, e, &mut rdr)),
        Ok(true) => rec
            .iter()
            .enumerate()
            .map(|(i, f)| {
                if i == 0 {
                    f.trim_start_matches('\u{feff}').trim().to_string()
                } else {
                    f.to_string()
                }
            })
            .collect(),
    };
    // Blank lines before the header are skipped by the reader: name the
    // header's own line.
    let header_line = rec
        .position()
        .map_or(1, |p| rdr.get_mut().line_at(p.byte()));
    let layout = sniff(&header, &Location::line(path, header_line))?;
    set.format = Some(layout.format());
    let base = match &opts.images_dir {
        Some(d) => d.clone(),
        None => path.parent().map(Path::to_path_buf).unwrap_or_default(),
    };
    let mut xy_points = Vec::new();
    let mut groups: Vec<Group> = Vec::new();
    let mut group_of: HashMap<String, usize> = HashMap::new();
    // The line and points of each name's first row.
    let mut first_row: HashMap<String, (usize, Vec<Point>)> = HashMap::new();
    loop {
        match rdr.read_record(&mut rec) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => match e.kind() {
                ::csv::ErrorKind::Utf8 { pos: Some(p), .. } => {
                    let line = rdr.get_mut().line_at(p.byte());
                    let at = Location::line(path, line);
                    set.skipped.push(Skipped {
                        name: None,
                        image: None,
                        error: Error::parse(at, "not valid UTF-8"),
                    });
                    continue;
                }
                _ => return Err(csv_error(path, e, &mut rdr)),
            },
        }
        let rec = &rec;
        let line = match rec.position() {
            Some(p) => rdr.get_mut().line_at(p.byte()),
            None => 0,
        };
        let at = Location::line(path, line);
        if rec.iter().eq(header.iter().map(String::as_str)) {
            set.skipped.push(Skipped {
                name: None,
                image: None,
                error: Error::parse(
                    at,
                    "the header line appears again (files joined?); line ignored",
                ),
            });
            continue;
        }
        let wrong_width = (rec.len() != header.len()).then(|| {
            Error::parse(
                at.clone(),
                format!("{} columns, but the header has {}", rec.len(), header.len()),
            )
        });
        match &layout {
            Layout::Xy => {
                // One shape per file: any bad row makes the file unusable.
                if let Some(e) = wrong_width {
                    return Err(e);
                }
                let i = xy_points.len();
                xy_points.push(Point::new(
                    parse_coord(&rec[0], &at, &format!("x of point {i}"))?,
                    parse_coord(&rec[1], &at, &format!("y of point {i}"))?,
                ));
            }
            Layout::Long { image, point, x, y } => {
                let name = rec.get(*image).unwrap_or("");
                if name.is_empty() {
                    let error = wrong_width
                        .unwrap_or_else(|| Error::parse(at.clone(), "empty image column"));
                    set.skipped.push(Skipped {
                        name: None,
                        image: None,
                        error,
                    });
                    continue;
                }
                let g = *group_of.entry(name.to_string()).or_insert_with(|| {
                    groups.push(Group {
                        name: name.to_string(),
                        line,
                        points: BTreeMap::new(),
                        error: None,
                    });
                    groups.len() - 1
                });
                let g = &mut groups[g];
                if g.error.is_some() {
                    continue;
                }
                if let Some(e) = wrong_width {
                    g.error = Some(e);
                    continue;
                }
                let parsed = parse_long_row(rec, *point, *x, *y, &at);
                match parsed {
                    Err(e) => g.error = Some(e),
                    Ok((i, p)) => {
                        if let Some(&(_, first)) = g.points.get(&i) {
                            g.error = Some(Error::parse(
                                at,
                                format!(
                                    "point {i} of {} is given twice, on lines {first} and {line}",
                                    g.name
                                ),
                            ));
                        } else {
                            g.points.insert(i, (p, line));
                        }
                    }
                }
            }
            Layout::Columns {
                image,
                xs,
                ys,
                success,
                ..
            } => {
                let name = rec.get(*image).unwrap_or("").to_string();
                let known = (!name.is_empty()).then(|| name.clone());
                // The image the row names, kept with its error: an output
                // must not overwrite it, and its report row is the image's.
                let named = known.as_ref().map(|n| base.join(n));
                let skip = |error| Skipped {
                    name: known.clone(),
                    image: named.clone(),
                    error,
                };
                if let Some(e) = wrong_width {
                    set.skipped.push(skip(e));
                    continue;
                }
                if name.is_empty() {
                    set.skipped
                        .push(skip(Error::parse(at, "empty image column")));
                    continue;
                }
                if let Some(c) = success {
                    match parse_coord(&rec[*c], &at, "success") {
                        Ok(0.0) => {
                            set.notes
                                .push(format!("{at}: {name}: OpenFace success is 0, row skipped"));
                            continue;
                        }
                        Ok(_) => {}
                        Err(e) => {
                            set.skipped.push(skip(e));
                            continue;
                        }
                    }
                }
                let parsed: Result<Vec<Point>> = xs
                    .iter()
                    .zip(ys)
                    .enumerate()
                    .map(|(i, (&cx, &cy))| {
                        Ok(Point::new(
                            parse_coord(
                                &rec[cx],
                                &at,
                                &format!("x of point {i} (column {})", cx + 1),
                            )?,
                            parse_coord(
                                &rec[cy],
                                &at,
                                &format!("y of point {i} (column {})", cy + 1),
                            )?,
                        ))
                    })
                    .collect();
                let points = match parsed {
                    Ok(p) => p,
                    Err(e) => {
                        set.skipped.push(skip(e));
                        continue;
                    }
                };
                if let Some((first, seen)) = first_row.get(&name) {
                    // The same row twice (files joined) loses nothing: a
                    // note. Other coordinates for the same image are a
                    // conflict the user must settle: an error row.
                    if *seen == points {
                        set.notes.push(format!(
                            "{at}: {name} appears again with the same points as line {first}; this row is ignored"
                        ));
                    } else {
                        set.skipped.push(skip(Error::parse(
                            at,
                            format!("{name} appears again with other points than line {first}; line {first} is used, this row is ignored"),
                        )));
                    }
                    continue;
                }
                first_row.insert(name.clone(), (line, points.clone()));
                push_face(&mut set, &base, opts, name, Shape::new(points), at);
            }
        }
    }
    match layout {
        Layout::Xy => {
            let name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            set.faces.push(Face {
                image: None,
                name,
                shape: Shape::new(xy_points),
                lines: Vec::new(),
                source: Location::file(path),
            });
        }
        Layout::Long { .. } => {
            for g in groups {
                let at = Location::line(path, g.line);
                let image = Some(base.join(&g.name));
                if let Some(error) = g.error {
                    set.skipped.push(Skipped {
                        name: Some(g.name),
                        image,
                        error,
                    });
                    continue;
                }
                if let Some(error) = numbering_error(&g, path) {
                    set.skipped.push(Skipped {
                        name: Some(g.name),
                        image,
                        error,
                    });
                    continue;
                }
                let shape = Shape::new(g.points.into_values().map(|(p, _)| p).collect());
                push_face(&mut set, &base, opts, g.name, shape, at);
            }
        }
        Layout::Columns { .. } => {}
    }
    Ok(set)
}

/// Why the point indices of a long-layout image are not `0..n-1`, if they
/// are not. Indices are distinct, so there is a gap below the largest. A
/// run of indices that goes on right after the gap (`0-30, 32-67`) is a
/// point missing from the middle: named at the image's first line. Indices
/// that start further on (`0-67, 99`) are more likely a stray row (a typo in
/// the index, another scheme's row): named at the line of the first of them.
fn numbering_error(g: &Group, path: &Path) -> Option<Error> {
    let n = g.points.len();
    // Keys are sorted and distinct: 0..n-1 are all there iff the last is n-1.
    if g.points.keys().next_back() == Some(&(n - 1)) {
        return None;
    }
    let missing = (0..)
        .zip(g.points.keys())
        .find(|(i, k)| i != *k)
        .map_or(n, |(i, _)| i);
    let given = ranges(g.points.keys().copied());
    let (&next, &(_, line)) = g.points.range(missing..).next()?;
    let (at, msg) = if next > missing + 1 {
        let before = if missing == 0 {
            "no point 0 to start from".to_string()
        } else {
            format!("the points before it are numbered 0-{}", missing - 1)
        };
        (
            Location::line(path, line),
            format!(
                "{}: point {next} skips over {missing}-{}: {before} (the rows give points {given}; each image's points are numbered 0..n-1, one row each)",
                g.name,
                next - 1
            ),
        )
    } else {
        (
            Location::line(path, g.line),
            format!(
                "{}: point {missing} is missing (the rows give points {given}; each image's points are numbered 0..n-1, one row each)",
                g.name
            ),
        )
    };
    Some(Error::parse(at, msg))
}

/// Sorted distinct indices as ranges: `0-67, 99`.
fn ranges(indices: impl Iterator<Item = usize>) -> String {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for i in indices {
        match runs.last_mut() {
            Some((_, hi)) if *hi + 1 == i => *hi = i,
            _ => runs.push((i, i)),
        }
    }
    runs.iter()
        .map(|&(a, b)| {
            if a == b {
                a.to_string()
            } else {
                format!("{a}-{b}")
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Parses the point index and coordinates of one long-layout row.
fn parse_long_row(
    rec: &::csv::StringRecord,
    point: usize,
    x: usize,
    y: usize,
    at: &Location,
) -> Result<(usize, Point)> {
    let t = &rec[point];
    let i = t.parse::<usize>().map_err(|_| {
        Error::parse(
            at.clone(),
            format!("point index {t:?} is not a whole number"),
        )
    })?;
    let p = Point::new(
        parse_coord(&rec[x], at, &format!("x of point {i}"))?,
        parse_coord(&rec[y], at, &format!("y of point {i}"))?,
    );
    Ok((i, p))
}

/// Adds a face read from a CSV row, or a skipped entry when its image is
/// asked for and missing.
fn push_face(
    set: &mut LandmarkSet,
    base: &Path,
    opts: &ReadOptions,
    name: String,
    shape: Shape,
    at: Location,
) {
    let image = base.join(&name);
    if opts.check_images && !image.is_file() {
        let error = Error::image(&image, format!("image not found (named on {at})"));
        set.skipped.push(Skipped {
            name: Some(name),
            image: Some(image),
            error,
        });
        return;
    }
    set.faces.push(Face {
        image: Some(image),
        name,
        shape,
        lines: Vec::new(),
        source: at,
    });
}

/// A csv crate error as the library's error, naming the file (and line).
fn csv_error<R: std::io::Read>(
    path: &Path,
    e: ::csv::Error,
    rdr: &mut ::csv::Reader<LineIndex<R>>,
) -> Error {
    let line = e.position().map(|p| rdr.get_mut().line_at(p.byte()));
    let msg = e.to_string();
    match e.into_kind() {
        ::csv::ErrorKind::Io(io) => Error::io(path, io),
        _ => {
            let at = line.map_or_else(|| Location::file(path), |l| Location::line(path, l));
            Error::parse(at, msg)
        }
    }
}

/// The image column for `face` in a CSV written into `dir`: its name where
/// that resolves to its image from `dir`, else the image path relative to
/// `dir` where it lies below it, else the absolute image path. A face whose
/// image is not there (the name was meant for `--images`) keeps its name:
/// a path to nothing would only stop `--images` from applying.
fn image_column(face: &Face, dir: &Path) -> String {
    let Some(image) = face.image.as_ref().filter(|p| p.is_file()) else {
        return face.name.clone();
    };
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let image = abs(image);
    if abs(&dir.join(&face.name)) == image {
        return face.name.clone();
    }
    match image.strip_prefix(abs(dir)) {
        Ok(rel) => rel.to_string_lossy().into_owned(),
        Err(_) => image.to_string_lossy().into_owned(),
    }
}

/// Writes faces as a CSV in the layout of `format` (a CSV format).
pub(crate) fn write(path: &Path, faces: &[Face], format: Format) -> Result<()> {
    let layout = format.csv_layout().unwrap_or(CsvLayout::Wide);
    if layout == CsvLayout::Xy {
        return match faces {
            [face] => write_xy(path, &face.shape),
            _ => Err(Error::Invalid(format!(
                "{}: an x,y CSV holds one shape, {} faces given",
                path.display(),
                faces.len()
            ))),
        };
    }
    let Some(first) = faces.first() else {
        return Err(Error::Invalid(format!(
            "{}: no faces to write",
            path.display()
        )));
    };
    let n = first.shape.len();
    for f in faces {
        if f.shape.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: face {} has no points",
                path.display(),
                f.name
            )));
        }
        if layout != CsvLayout::Long && f.shape.len() != n {
            return Err(Error::Invalid(format!(
                "{}: face {} has {} points but {} has {n}; one CSV row layout needs one count",
                path.display(),
                f.name,
                f.shape.len(),
                first.name
            )));
        }
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    write_atomic_with(path, |w| {
        let mut out = ::csv::WriterBuilder::new().flexible(false).from_writer(w);
        let mut row: Vec<String> = Vec::with_capacity(2 * n + 1);
        row.push("image".into());
        match layout {
            CsvLayout::Long => row.extend(["point", "x", "y"].map(String::from)),
            CsvLayout::Split => {
                row.extend((0..n).map(|i| format!("x_{i}")));
                row.extend((0..n).map(|i| format!("y_{i}")));
            }
            _ => row.extend((0..n).flat_map(|i| [format!("x{i}"), format!("y{i}")])),
        }
        out.write_record(&row)?;
        for f in faces {
            let image = image_column(f, &dir);
            let pts = &f.shape.points;
            if layout == CsvLayout::Long {
                for (i, p) in pts.iter().enumerate() {
                    // `{}` on f64 prints the shortest text that parses back exactly.
                    out.write_record([
                        image.clone(),
                        i.to_string(),
                        p.x.to_string(),
                        p.y.to_string(),
                    ])?;
                }
                continue;
            }
            row.clear();
            row.push(image);
            if layout == CsvLayout::Split {
                row.extend(pts.iter().map(|p| p.x.to_string()));
                row.extend(pts.iter().map(|p| p.y.to_string()));
            } else {
                row.extend(pts.iter().flat_map(|p| [p.x.to_string(), p.y.to_string()]));
            }
            out.write_record(&row)?;
        }
        out.flush()
    })
}

/// Writes one shape as an `x,y` CSV.
pub(crate) fn write_xy(path: &Path, shape: &Shape) -> Result<()> {
    write_atomic_with(path, |w| {
        let mut out = ::csv::Writer::from_writer(w);
        out.write_record(["x", "y"])?;
        for p in &shape.points {
            out.write_record([p.x.to_string(), p.y.to_string()])?;
        }
        out.flush()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(s: &str) -> Vec<String> {
        s.split(',').map(|f| f.trim().to_string()).collect()
    }

    #[test]
    fn sniffs_each_layout() {
        let p = &Location::line(Path::new("a.csv"), 1);
        assert!(matches!(sniff(&h("x,y"), p), Ok(Layout::Xy)));
        assert!(matches!(sniff(&h("X,Y"), p), Ok(Layout::Xy)));
        assert!(matches!(
            sniff(&h("image,point,x,y"), p),
            Ok(Layout::Long {
                image: 0,
                point: 1,
                x: 2,
                y: 3
            })
        ));
        match sniff(&h("image,x0,y0,x1,y1"), p) {
            Ok(Layout::Columns {
                image: 0,
                xs,
                ys,
                success: None,
                split: false,
            }) => {
                assert_eq!((xs, ys), (vec![1, 3], vec![2, 4]));
            }
            _ => panic!("wide not recognised"),
        }
        match sniff(
            &h("frame, face_id, success, file, x_0, x_1, y_0, y_1, X_0, X_1, Y_0, Y_1, Z_0, Z_1"),
            p,
        ) {
            Ok(Layout::Columns {
                image: 3,
                xs,
                ys,
                success: Some(2),
                split: true,
            }) => {
                assert_eq!((xs, ys), (vec![4, 5], vec![6, 7]));
            }
            _ => panic!("split not recognised"),
        }
    }

    #[test]
    fn rejects_bad_headers() {
        let p = Path::new("a.csv");
        for bad in [
            "image,x0,y0,x0,y1",
            "image,x0,y0,x1",
            "x0,y0",
            "image,a,b",
            "image,x0,y0,x00,y1",
            "file,point,x",
        ] {
            assert!(sniff(&h(bad), &Location::line(p, 1)).is_err(), "{bad}");
        }
    }
}
