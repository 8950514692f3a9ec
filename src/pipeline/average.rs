//! Averaging a folder of already aligned images (`facenorm composite`).

use crate::composite::{Background, Pool};
use crate::error::{Error, Result};
use crate::pipeline::{image_io, progress};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The aligned images under `dir` (PNG, TIFF, WebP, which can carry
/// alpha = coverage; JPEG counts as fully covered), sorted by path.
pub fn aligned_images(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        return Err(Error::Invalid(format!("{} is not a folder", dir.display())));
    }
    let mut v: Vec<PathBuf> = walkdir::WalkDir::new(dir)
        .sort_by_file_name()
        .into_iter()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_file())
        .map(|e| e.into_path())
        .filter(|p| {
            let hidden = p
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with('.'));
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .map(|e| e.to_ascii_lowercase());
            !hidden
                && matches!(
                    ext.as_deref(),
                    Some("png" | "tif" | "tiff" | "webp" | "jpg" | "jpeg")
                )
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Averages `images` (same size; alpha = coverage) into `out`. Returns the
/// number averaged and the images that could not be used, with why.
pub fn average(
    images: &[PathBuf],
    out: &Path,
    background: Background,
    show_progress: bool,
) -> Result<(usize, Vec<(PathBuf, Error)>)> {
    let first = images
        .first()
        .ok_or_else(|| Error::Invalid("no aligned images to average".into()))?;
    let (w, h) = image::image_dimensions(first).map_err(|e| Error::image(first, e.to_string()))?;
    let pool = Pool::new(w, h, 3);
    let pb = progress::bar(images.len() as u64, show_progress, "averaging");
    let failures: Vec<(PathBuf, Error)> = images
        .par_iter()
        .filter_map(|p| {
            let r = (|| -> Result<()> {
                // A truncated JPEG decodes to grey without an error.
                crate::pipeline::check_jpeg(p)?;
                let (img, _) = image_io::load(p, &image_io::LoadOptions::default())?;
                if (img.width(), img.height()) != (w, h) {
                    return Err(Error::image(
                        p,
                        format!("is {}x{}, the others are {w}x{h}: aligned images must share one canvas", img.width(), img.height()),
                    ));
                }
                pool.add(&img).map_err(|e| Error::image(p, e.to_string()))
            })();
            pb.inc(1);
            r.err().map(|e| (p.clone(), e))
        })
        .collect();
    pb.finish_and_clear();
    let total = pool.total()?;
    let acc = total.ok_or_else(|| Error::Invalid("no image could be averaged".into()))?;
    image_io::save(out, &acc.finish(background), 92)?;
    Ok((images.len() - failures.len(), failures))
}
