//! File-system helpers: atomic writes, so that a killed run never leaves a
//! half-written file under its final name, and the errors of folder walks.

use crate::error::{Error, Result};
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The temporary name used while `path` is being written: same folder, so
/// the final rename is atomic.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Writes a file atomically: `write` fills a temporary file in the same
/// folder, which is then renamed onto `path`. Parent folders are created.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    let tmp = temp_path(path);
    let result = (|| {
        let file = File::create(&tmp)?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        w.flush()?;
        w.get_ref().sync_data()?;
        Ok(())
    })();
    match result {
        Ok(()) => fs::rename(&tmp, path).map_err(|e| Error::io(path, e)),
        Err(e) => {
            let _ = fs::remove_file(&tmp);
            Err(Error::io(path, e))
        }
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// An error of a folder walk rooted at `root`, as the entry it names and
/// an error a user can act on; `Err` when it is the root itself, which
/// leaves nothing of the folder to read. The walks of landmark folders and
/// of aligned images report the other entries and go on.
pub fn walk_error(e: walkdir::Error, root: &Path) -> Result<(PathBuf, Error)> {
    let path = e.path().unwrap_or(root).to_path_buf();
    if e.depth() == 0 {
        return Err(Error::Invalid(format!(
            "{}: cannot read the folder: {e}",
            path.display()
        )));
    }
    let error = match e.into_io_error() {
        Some(io) => Error::io(&path, io),
        None => Error::Invalid(format!(
            "{}: cannot be read (a symlink loop?)",
            path.display()
        )),
    };
    Ok((path, error))
}
