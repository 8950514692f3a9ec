//! Directory walk: pairs `DIR/a/name.jpg` (any of [`IMAGE_EXTENSIONS`],
//! any case) with `DIR/a/name.tem` or `DIR/a/name.pts`.
//!
//! Files are visited sorted by path, so the batch order does not depend on
//! the file system. A face's name is its path below `DIR` without the
//! extension (`a/name`), so same-named files in different folders stay
//! distinct. Hidden files and folders (`.name`, e.g. macOS `._x.tem`
//! resource forks) are not visited. An image without a landmark file is
//! noted, not an error; a landmark file without an image is skipped with an
//! [`Error::Image`] naming the image it expected. When both `name.tem` and
//! `name.pts` exist the `.tem` is used and the other noted. A folder that
//! holds a facenorm `report.csv` (a job's output) is noted and not read.

use super::{
    extension, path_name, read_landmark_file, Face, LandmarkSet, Skipped, IMAGE_EXTENSIONS,
};
use crate::error::{Error, Location, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Whether `dir` is the output folder of a facenorm job: it holds a
/// `report.csv` that starts with facenorm's header. Its composite and
/// aligned images, beside their landmarks, would otherwise be read back as
/// faces when the output lies inside the folder walked.
fn is_facenorm_output(dir: &Path) -> bool {
    use std::io::BufRead;
    let Ok(f) = std::fs::File::open(dir.join("report.csv")) else {
        return false;
    };
    let mut first = String::new();
    std::io::BufReader::new(f).read_line(&mut first).is_ok()
        && first.starts_with(&crate::pipeline::report::HEADER[..3].join(","))
}

/// Whether a walk of `root` would visit the file `file` (which need not
/// exist yet): it lies below `root`, and no folder on the way, nor the file
/// itself, is hidden or a facenorm job's output folder. `out`, where given,
/// counts as an output folder (a job about to write its report there).
pub(crate) fn walk_reaches(root: &Path, file: &Path, out: Option<&Path>) -> bool {
    // Resolved (links followed), and as written: the walk follows links,
    // so `root/ext/c.png` with `ext` a link to a folder elsewhere is
    // visited although its resolved path lies outside `root`.
    let resolved = reaches_below(
        &super::resolved(root),
        &super::resolved(file),
        out.map(super::resolved).as_deref(),
    );
    resolved || reaches_below(&lexical(root), &lexical(file), out.map(lexical).as_deref())
}

/// `path` made absolute, `.` and `..` taken lexically (links not followed).
fn lexical(path: &Path) -> PathBuf {
    use std::path::Component;
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

/// [`walk_reaches`] for paths already made comparable.
fn reaches_below(root: &Path, file: &Path, out: Option<&Path>) -> bool {
    let Ok(rel) = file.strip_prefix(root) else {
        return false;
    };
    let mut dir = root.to_path_buf();
    for c in rel.components() {
        if c.as_os_str().to_string_lossy().starts_with('.') {
            return false;
        }
        dir.push(c);
        if dir == file {
            break;
        }
        if out == Some(dir.as_path()) || is_facenorm_output(&dir) {
            return false;
        }
    }
    true
}

/// The files found for one `folder/stem`.
#[derive(Default)]
struct Entry {
    images: Vec<PathBuf>,
    /// Landmark files, `.tem` before `.pts`.
    marks: Vec<PathBuf>,
}

/// Walks `dir` and reads every paired landmark file.
pub(crate) fn walk(dir: &Path) -> Result<LandmarkSet> {
    let mut set = LandmarkSet::default();
    let mut entries: BTreeMap<PathBuf, Entry> = BTreeMap::new();
    let mut outputs = Vec::new();
    let walker = walkdir::WalkDir::new(dir)
        .follow_links(true)
        .sort_by_file_name()
        .into_iter()
        .filter_entry(|e| {
            if e.depth() == 0 {
                return true;
            }
            if e.file_name().to_string_lossy().starts_with('.') {
                return false;
            }
            let output = e.file_type().is_dir() && is_facenorm_output(e.path());
            if output {
                outputs.push(e.path().to_path_buf());
            }
            !output
        });
    for item in walker {
        let entry = match item {
            Ok(e) => e,
            Err(e) => {
                let (_, error) = crate::fsutil::walk_error(e, dir)?;
                set.skipped.push(Skipped {
                    name: None,
                    image: None,
                    error,
                });
                continue;
            }
        };
        if !entry.file_type().is_file() {
            continue;
        }
        let path = entry.into_path();
        let Some(ext) = extension(&path) else {
            continue;
        };
        let key = path.with_extension("");
        match ext.as_str() {
            "tem" => entries.entry(key).or_default().marks.insert(0, path),
            "pts" => entries.entry(key).or_default().marks.push(path),
            e if IMAGE_EXTENSIONS.contains(&e) => entries.entry(key).or_default().images.push(path),
            _ => {}
        }
    }
    for o in outputs {
        set.notes.push(format!(
            "{}: not read, it holds a facenorm report.csv (an earlier run's output)",
            o.display()
        ));
    }
    for (key, entry) in entries {
        let name = path_name(key.strip_prefix(dir).unwrap_or(&key));
        let Some(mark) = entry.marks.first() else {
            for image in &entry.images {
                set.notes.push(format!(
                    "{}: no .tem or .pts beside it, not used",
                    image.display()
                ));
            }
            continue;
        };
        for other in &entry.marks[1..] {
            set.notes.push(format!(
                "{}: ignored, {} is used",
                other.display(),
                mark.display()
            ));
        }
        let Some(image) = entry.images.first() else {
            let stem = key
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let error = Error::image(
                &key,
                format!(
                    "no image for {} (looked for {stem}.jpg, .png, ... beside it)",
                    mark.display()
                ),
            );
            set.skipped.push(Skipped {
                name: Some(name),
                image: None,
                error,
            });
            continue;
        };
        for other in &entry.images[1..] {
            set.notes.push(format!(
                "{}: ignored, {} is used for {name}",
                other.display(),
                image.display()
            ));
        }
        match read_landmark_file(mark) {
            Ok((shape, lines)) => set.faces.push(Face {
                image: Some(image.clone()),
                name,
                shape,
                lines,
                source: Location::file(mark),
            }),
            Err(error) => set.skipped.push(Skipped {
                name: Some(name),
                image: Some(image.clone()),
                error,
            }),
        }
    }
    Ok(set)
}
