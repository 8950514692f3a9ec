//! Averaging a folder of already aligned images (`facenorm composite`).

use crate::composite::{Accumulator, Background, Pool};
use crate::error::{Error, Result};
use crate::landmarks::{self, Face, Format, ReadOptions};
use crate::pipeline::{image_io, output_stem, progress, write_mean_landmarks};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

/// Whether `p` has the extension of an aligned image [`find_aligned`] takes.
fn is_aligned_format(p: &Path) -> bool {
    matches!(
        extension(p).as_deref(),
        Some("png" | "tif" | "tiff" | "webp" | "jpg" | "jpeg")
    )
}

/// What [`find_aligned`] found under a folder.
#[derive(Debug, Default)]
pub struct Found {
    /// The aligned images, sorted by path.
    pub images: Vec<PathBuf>,
    /// Subfolders (or entries) that could not be read, with why: the
    /// images in them, if any, are missing from `images`.
    pub unreadable: Vec<(PathBuf, Error)>,
}

/// The aligned images under `dir` (PNG, TIFF, WebP, which can carry
/// alpha = coverage; JPEG counts as fully covered; hidden files left
/// out), and the entries of the walk that could not be read. Fails only
/// when `dir` itself is no readable folder.
pub fn find_aligned(dir: &Path) -> Result<Found> {
    if !dir.is_dir() {
        return Err(Error::Invalid(format!("{} is not a folder", dir.display())));
    }
    let mut found = Found::default();
    for entry in walkdir::WalkDir::new(dir).sort_by_file_name() {
        let e = match entry {
            Ok(e) => e,
            Err(e) => {
                found.unreadable.push(crate::fsutil::walk_error(e, dir)?);
                continue;
            }
        };
        if !e.file_type().is_file() {
            continue;
        }
        let p = e.into_path();
        let hidden = p
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with('.'));
        if !hidden && is_aligned_format(&p) {
            found.images.push(p);
        }
    }
    found.images.sort();
    Ok(found)
}

/// The inputs of [`average`] for the folder `dir`: its aligned images
/// ([`find_aligned`]) and, sorted in among them, the entries that could
/// not be read, which [`average`] then reports as failures (with the
/// operating system's reason) instead of leaving their images out
/// unsaid.
pub fn aligned_images(dir: &Path) -> Result<Vec<PathBuf>> {
    let found = find_aligned(dir)?;
    let mut v = found.images;
    v.extend(found.unreadable.into_iter().map(|(p, _)| p));
    v.sort();
    Ok(v)
}

/// Refuses `out` where [`find_aligned`] of `dir` would find it (an
/// aligned image format, below `dir`, not hidden): a composite written
/// there would be averaged as a face by the next composite of `dir`.
pub fn outside_of(dir: &Path, out: &Path) -> Result<()> {
    let o = crate::landmarks::resolved(out);
    let hidden = o
        .file_name()
        .is_some_and(|n| n.to_string_lossy().starts_with('.'));
    if o.starts_with(crate::landmarks::resolved(dir)) && is_aligned_format(&o) && !hidden {
        return Err(Error::Invalid(format!(
            "the composite {} would lie in {}, among the aligned images it averages, where the next composite of that folder would average it as a face; choose an --out outside {}",
            out.display(),
            dir.display(),
            dir.display()
        )));
    }
    Ok(())
}

/// The deepest folder holding all of `images` (the one searched for them,
/// or below it).
fn common_folder(images: &[PathBuf]) -> Option<PathBuf> {
    let folder = |p: &PathBuf| {
        let p = crate::landmarks::resolved(p);
        p.parent().map(Path::to_path_buf).unwrap_or(p)
    };
    let mut common = folder(images.first()?);
    for p in &images[1..] {
        let f = folder(p);
        while !f.starts_with(&common) {
            if !common.pop() {
                return None;
            }
        }
    }
    Some(common)
}

/// An input of [`average`] that is no file: a folder that
/// [`aligned_images`] could not read. Its error, read again now.
fn unreadable_entry(p: &Path) -> Option<Error> {
    if !std::fs::metadata(p).is_ok_and(|m| m.is_dir()) {
        return None;
    }
    let why = match std::fs::read_dir(p) {
        Err(e) => e.to_string(),
        Ok(_) => "it could not be read when the folder was searched".into(),
    };
    Some(Error::image(
        p,
        format!("cannot read this folder ({why}): the aligned images in it, if any, are left out"),
    ))
}

/// Bits per channel of a composite image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Depth {
    /// 8 bits (rounded from the exact 16-bit mean); what JPEG holds.
    Eight,
    /// 16 bits (PNG, TIFF).
    Sixteen,
}

impl std::str::FromStr for Depth {
    type Err = String;

    /// `8` or `16`.
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s.trim() {
            "8" => Ok(Depth::Eight),
            "16" => Ok(Depth::Sixteen),
            other => Err(format!("bit depth is 8 or 16, not '{other}'")),
        }
    }
}

/// The lower-case extension of `path`, if any.
fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

/// The depth of a composite saved to `path`: `asked`, or by default 16 bits
/// where the format holds them (PNG, TIFF) and 8 elsewhere (JPEG, WebP,
/// BMP). Fails with [`Error::Invalid`], before any work is done, when the
/// extension names no format a composite can be saved in, or when 16 bits
/// are asked of a format that cannot hold them.
pub fn composite_depth(path: &Path, asked: Option<Depth>) -> Result<Depth> {
    let holds_16_bits = match extension(path).as_deref() {
        Some("png" | "tif" | "tiff") => true,
        Some("jpg" | "jpeg" | "webp" | "bmp") => false,
        _ => {
            return Err(Error::Invalid(format!(
                "{}: a composite is saved by its extension as .png, .tif, .jpg, .webp or .bmp",
                path.display()
            )))
        }
    };
    match (asked, holds_16_bits) {
        (Some(Depth::Sixteen), false) => Err(Error::Invalid(format!(
            "{}: this format holds 8 bits per channel; --depth 16 needs a .png or .tif composite",
            path.display()
        ))),
        (Some(d), _) => Ok(d),
        (None, true) => Ok(Depth::Sixteen),
        (None, false) => Ok(Depth::Eight),
    }
}

/// Finishes `acc` at `depth` on `background` and saves it to `path` (by
/// extension; `jpeg_quality` for JPEG). `run`, `align --composite` and
/// `composite` all save through here.
pub fn save_composite(
    path: &Path,
    acc: &Accumulator,
    background: Background,
    depth: Depth,
    jpeg_quality: u8,
) -> Result<()> {
    let img = match depth {
        Depth::Eight => acc.finish_8bit(background),
        Depth::Sixteen => acc.finish(background),
    };
    image_io::save(path, &img, jpeg_quality)
}

/// What [`average`] did.
#[derive(Debug)]
pub struct Averaged {
    /// The images that went into the composite, in input order.
    pub averaged: Vec<PathBuf>,
    /// The images that could not be used, with why, in input order. Each
    /// error names its image: print it alone, not after the path.
    pub failed: Vec<(PathBuf, Error)>,
}

/// The size most of `sizes` have (`None` for an image whose header could
/// not be read), ties going to the size of the first path by name: the
/// canvas of a composite, the frame of a mean template. With it comes the
/// reason, to follow "is WxH, but", that names the size as `what`, and
/// whether every readable image has that size.
pub(crate) fn majority_size(
    images: &[PathBuf],
    sizes: &[Option<(u32, u32)>],
    what: &str,
) -> Option<((u32, u32), String, bool)> {
    // Per size: how many images have it, and the first of them by name.
    let mut count: HashMap<(u32, u32), (usize, &PathBuf)> = HashMap::new();
    for (p, s) in images.iter().zip(sizes) {
        if let Some(s) = s {
            let e = count.entry(*s).or_insert((0, p));
            e.0 += 1;
            e.1 = e.1.min(p);
        }
    }
    let most = count.values().map(|c| c.0).max()?;
    let tied: Vec<_> = count.iter().filter(|(_, c)| c.0 == most).collect();
    let (&(w, h), &(n, first)) = *tied.iter().min_by_key(|(_, c)| c.1)?;
    let read: usize = count.values().map(|c| c.0).sum();
    let of = if read == images.len() {
        format!("{read} images")
    } else {
        format!("{read} images whose header could be read")
    };
    let why = if tied.len() > 1 {
        format!(
            "{n} of the {of} are {w}x{h} ({what}: {} sizes tie at {n} images, and {} comes first by name)",
            tied.len(),
            first.display()
        )
    } else {
        format!("{n} of the {of} are {w}x{h} ({what})")
    };
    Some(((w, h), why, n == read))
}

/// `e`, an error of the image `path`, as one that names `path` exactly
/// once: most already do, and wrapping those again would repeat the path.
fn named_once(path: &Path, e: Error) -> Error {
    if e.path() == Some(path) {
        e
    } else {
        Error::image(path, e.to_string())
    }
}

/// Averages `images` (alpha = coverage) into `out`, at `depth` (see
/// [`composite_depth`]). The canvas is the size most of the images have
/// (read from their headers first; a tie goes to the first image by
/// name); images of another size fail, named with both sizes. When no
/// image can be used, nothing is written and [`Averaged::averaged`] is
/// empty.
pub fn average(
    images: &[PathBuf],
    out: &Path,
    background: Background,
    depth: Option<Depth>,
    show_progress: bool,
) -> Result<Averaged> {
    let depth = composite_depth(out, depth)?;
    if images.is_empty() {
        return Err(Error::Invalid("no aligned images to average".into()));
    }
    if let Some(folder) = common_folder(images) {
        outside_of(&folder, out)?;
    }
    // Headers only, so that one odd image (even the first by name) cannot
    // set the canvas for all the others; a broken file fails alone.
    let headers: Vec<Result<(u32, u32)>> = images
        .par_iter()
        .map(|p| match unreadable_entry(p) {
            Some(e) => Err(e),
            None => image_io::dimensions(p, image_io::Exif::Apply),
        })
        .collect();
    let sizes: Vec<Option<(u32, u32)>> = headers.iter().map(|r| r.as_ref().ok().copied()).collect();
    let Some(((w, h), why, _)) = majority_size(images, &sizes, "the composite's canvas") else {
        let failed = images
            .iter()
            .zip(headers)
            .filter_map(|(p, r)| r.err().map(|e| (p.clone(), named_once(p, e))))
            .collect();
        return Ok(Averaged {
            averaged: Vec::new(),
            failed,
        });
    };
    let pool = Pool::new(w, h, 3)?;
    let pb = progress::bar(images.len() as u64, show_progress, "averaging");
    let failures: Vec<(PathBuf, Error)> = images
        .par_iter()
        .zip(headers)
        .filter_map(|(p, header)| {
            let r = (|| -> Result<()> {
                let (iw, ih) = header?;
                if (iw, ih) != (w, h) {
                    return Err(Error::image(
                        p,
                        format!("is {iw}x{ih}, but {why}: aligned images must share one canvas"),
                    ));
                }
                let (img, _) = image_io::load(p, &image_io::LoadOptions::default())?;
                // The header said otherwise; the accumulator must not see it.
                if (img.width(), img.height()) != (w, h) {
                    return Err(Error::image(
                        p,
                        format!(
                            "decodes to {}x{}, not the {iw}x{ih} of its header",
                            img.width(),
                            img.height()
                        ),
                    ));
                }
                // Alpha is coverage: an image with none adds nothing.
                if crate::pipeline::report::covered(&img) == 0.0 {
                    return Err(Error::image(
                        p,
                        "covers no pixel (its alpha is 0 everywhere), so it adds nothing to the composite",
                    ));
                }
                pool.add(&img)?;
                image_io::recycle(img);
                Ok(())
            })();
            pb.inc(1);
            r.err().map(|e| (p.clone(), named_once(p, e)))
        })
        .collect();
    pb.finish_and_clear();
    let bad: HashSet<&PathBuf> = failures.iter().map(|(p, _)| p).collect();
    let averaged: Vec<PathBuf> = images
        .iter()
        .filter(|p| !bad.contains(p))
        .cloned()
        .collect();
    if let Some(acc) = pool.total()? {
        save_composite(out, &acc, background, depth, 92)?;
    }
    Ok(Averaged {
        averaged,
        failed: failures,
    })
}

/// What became of a composite's landmark file (see [`mean_landmarks`]).
#[derive(Debug, Clone, PartialEq)]
pub enum MeanLandmarks {
    /// The mean landmarks were written to this file.
    Written(PathBuf),
    /// The folder has no `landmarks.csv`: nothing to average.
    NoFile,
    /// These averaged images have no row in `landmarks.csv`. Nothing was
    /// written: the mean of only some of the faces is not the composite's.
    Unmatched(Vec<PathBuf>),
}

/// Writes the mean landmarks of the `averaged` images (found under `dir`)
/// beside `composite`, as `run` does (`composite.csv` for `composite.png`),
/// from `dir/landmarks.csv`, which `align` writes beside its aligned
/// images. Rows are matched to images by name, the way `align` names its
/// outputs: the row's image name and the image's path under `dir`, both
/// without extension (`id1/0001.jpg` ↔ `id1/0001.png`). Rows of images
/// that are not averaged are ignored.
pub fn mean_landmarks(dir: &Path, averaged: &[PathBuf], composite: &Path) -> Result<MeanLandmarks> {
    let file = dir.join("landmarks.csv");
    if !file.is_file() {
        return Ok(MeanLandmarks::NoFile);
    }
    let read = ReadOptions {
        images_dir: None,
        check_images: false,
    };
    let set = landmarks::read_path(&file, &read)?;
    let by_stem: HashMap<PathBuf, &Face> = set
        .faces
        .iter()
        .map(|f| (output_stem(&f.name), f))
        .collect();
    let mut faces = Vec::with_capacity(averaged.len());
    let mut unmatched = Vec::new();
    for p in averaged {
        let rel = p.strip_prefix(dir).unwrap_or(p);
        match by_stem.get(&output_stem(&rel.to_string_lossy())) {
            Some(f) => faces.push((*f).clone()),
            None => unmatched.push(p.clone()),
        }
    }
    if !unmatched.is_empty() {
        return Ok(MeanLandmarks::Unmatched(unmatched));
    }
    Ok(
        match write_mean_landmarks(composite, &faces, Format::CsvWide)? {
            Some(p) => MeanLandmarks::Written(p),
            None => MeanLandmarks::NoFile,
        },
    )
}
