//! The staged pipeline: read landmarks → resolve the template → align and
//! warp every face → write aligned images and/or average them → report.
//!
//! Faces are processed in parallel (rayon), each decoded, warped and added
//! to its worker's accumulator, so memory holds one accumulator per worker
//! plus the images in flight, never the whole set. Composites are exact
//! integer sums, so they do not depend on thread count or input order.

pub mod align;
pub mod average;
pub mod checks;
pub mod image_io;
pub mod png_encode;
pub mod progress;
pub mod report;

pub use align::{align_face, align_face_cached, on_canvas, AlignConfig, Alignment};
pub use image_io::{Exif, LoadOptions};
pub use report::{Row, Status};

use crate::composite::{Accumulator, Background, Pool};
use crate::error::{Error, Result};
use crate::landmarks::{self, Face, Format, LandmarkSet, ReadOptions, Shape};
use crate::template::{self, MeanPlacement, Template};
use crate::transform::SystemCache;
use crate::warp::{self, Direction, WarpOptions};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use std::path::{Component, Path, PathBuf};

/// Where the template comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum TemplateSpec {
    /// A built-in template (`frl189`, `ibug68`, `fpp106`, `arcface`).
    Builtin(String),
    /// A landmark or template file.
    File(PathBuf),
    /// The generalised-Procrustes mean of the input set.
    Mean,
}

impl TemplateSpec {
    /// A built-in name, `mean`, or else a file path.
    pub fn parse(s: &str) -> TemplateSpec {
        if s == "mean" {
            TemplateSpec::Mean
        } else if template::BUILTIN.iter().any(|(n, _)| *n == s) {
            TemplateSpec::Builtin(s.to_string())
        } else {
            TemplateSpec::File(PathBuf::from(s))
        }
    }
}

/// Output format of aligned images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AlignedFormat {
    /// PNG with alpha = coverage (8 or 16 bit, as the input).
    #[default]
    Png,
    /// JPEG (no alpha: coverage is in the report only).
    Jpg,
}

/// Everything a batch needs.
#[derive(Debug, Clone)]
pub struct Job {
    /// A landmark file (CSV, `.tem`, `.pts`) or a folder to walk.
    pub landmarks: PathBuf,
    /// Folder the CSV's image paths are relative to (default: the CSV's folder).
    pub images: Option<PathBuf>,
    /// The template.
    pub template: TemplateSpec,
    /// Output canvas; default the template's own.
    pub size: Option<(u32, u32)>,
    /// The point set driving the alignment (`all`, `eyes`, `0,1,5-9`, ...).
    pub points: String,
    /// The map family and its parameters.
    pub model: crate::transform::Model,
    /// Backward (default) or forward mapping.
    pub direction: Direction,
    /// Sampling and fast-map error bound.
    pub warp: WarpOptions,
    /// Merge distance for coincident radial-basis anchors, canvas px.
    pub merge_distance: f64,
    /// Output folder (report, aligned images).
    pub out: PathBuf,
    /// Write aligned images under `out/aligned/`.
    pub write_aligned: bool,
    /// Format of aligned images.
    pub aligned_format: AlignedFormat,
    /// JPEG quality for JPEG outputs.
    pub jpeg_quality: u8,
    /// Composite output path, if a composite is wanted.
    pub composite: Option<PathBuf>,
    /// Bits per channel of the composite; `None`: 16 for PNG, 8 for JPEG
    /// (see [`average::composite_depth`]).
    pub composite_depth: Option<average::Depth>,
    /// Colour of pixels that nothing covers.
    pub background: Background,
    /// Decoding options.
    pub load: LoadOptions,
    /// Draw a progress bar (on a terminal).
    pub progress: bool,
    /// Turn warnings about the maps (folds, bad conditioning) into errors.
    pub strict: bool,
    /// Keep outlier faces in the composite.
    pub keep_outliers: bool,
    /// Continue a killed run from its checkpoint in `out/.facenorm-resume`.
    pub resume: bool,
    /// Least seconds between checkpoints (0: after every chunk of faces).
    pub checkpoint_secs: f64,
}

impl Job {
    /// A job with the defaults of the command line: all points, backward
    /// bilinear warps within 0.01 px, anchors merged within 0.5 px, no
    /// aligned images, a composite at `out/composite.png` on the mean border
    /// colour, checkpoints every 10 s.
    pub fn new(
        landmarks: impl Into<PathBuf>,
        template: TemplateSpec,
        model: crate::transform::Model,
        out: impl Into<PathBuf>,
    ) -> Job {
        let out = out.into();
        Job {
            landmarks: landmarks.into(),
            images: None,
            template,
            size: None,
            points: "all".into(),
            model,
            direction: Direction::Backward,
            warp: WarpOptions::default(),
            merge_distance: 0.5,
            composite: Some(out.join("composite.png")),
            composite_depth: None,
            out,
            write_aligned: false,
            aligned_format: AlignedFormat::Png,
            jpeg_quality: 92,
            background: Background::MeanBorder,
            load: LoadOptions::default(),
            progress: false,
            strict: false,
            keep_outliers: false,
            resume: false,
            checkpoint_secs: 10.0,
        }
    }
}

/// The outcome of a batch.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Faces aligned.
    pub ok: usize,
    /// Faces that failed (read, fit, decode or warp).
    pub failed: usize,
    /// Faces flagged as outliers (left out of the composite unless kept).
    pub outliers: usize,
    /// The report's rows, in input order.
    pub rows: Vec<Row>,
    /// The template used, on the output canvas; `None` when none could be
    /// built (`--template mean` with no usable face: every row is an error).
    pub template: Option<Template>,
    /// Files written.
    pub written: Vec<PathBuf>,
    /// Notes from reading (rows skipped on purpose, duplicates).
    pub notes: Vec<String>,
}

/// The relative output path (without extension) for a face name: its
/// folders are kept, so `id1/0001.jpg` and `id2/0001.jpg` never collide;
/// the image extension, absolute prefixes and `..` are dropped.
pub fn output_stem(name: &str) -> PathBuf {
    let mut out = relative_name(name);
    let is_image_ext = out
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| landmarks::IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
    if is_image_ext {
        out.set_extension("");
    }
    out
}

/// The aligned image (relative to `aligned/`, with extension `ext`) of
/// every face name in `names`: its [`output_stem`], unless names share
/// one (`a.png` and `a.ppm`, `x.png` and `../x.png`, or names that differ
/// only in letter case, which share a file where the file system ignores
/// case). Then each of them keeps its own extension (`a.png.png`,
/// `a.ppm.png`), and those still shared get `~2`, `~3`, … in name order,
/// so that no aligned image overwrites another.
pub fn output_paths<'a>(
    names: impl IntoIterator<Item = &'a str>,
    ext: &str,
) -> std::collections::HashMap<String, PathBuf> {
    let mut names: Vec<&str> = names.into_iter().collect();
    names.sort_unstable();
    names.dedup();
    let key = |p: &Path| p.to_string_lossy().to_lowercase();
    let mut shared: std::collections::HashMap<String, usize> = Default::default();
    for n in &names {
        *shared.entry(key(&output_stem(n))).or_default() += 1;
    }
    let mut taken = HashSet::new();
    let mut out = std::collections::HashMap::with_capacity(names.len());
    for n in names {
        let plain = output_stem(n);
        let stem = if shared[&key(&plain)] > 1 {
            relative_name(n)
        } else {
            plain
        };
        let mut s = stem.clone();
        for k in 2.. {
            if taken.insert(key(&s)) {
                break;
            }
            s = with_suffix(&stem, &format!("~{k}"));
        }
        out.insert(n.to_string(), with_suffix(&s, &format!(".{ext}")));
    }
    out
}

/// `name`'s folders and file name, its absolute prefix and `..` dropped.
fn relative_name(name: &str) -> PathBuf {
    let mut out: PathBuf = Path::new(name)
        .components()
        .filter_map(|c| match c {
            Component::Normal(s) => Some(s),
            _ => None,
        })
        .collect();
    if out.as_os_str().is_empty() {
        out.push("face");
    }
    out
}

/// `p` with `suffix` appended to its file name.
fn with_suffix(p: &Path, suffix: &str) -> PathBuf {
    let mut s = p.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// A warning when some of `t`'s points lie outside its canvas (a template
/// file in other coordinates than `--size`, say): the faces would be cut.
fn outside_canvas(t: &Template) -> Option<String> {
    let (w, h) = (t.width as f64, t.height as f64);
    let inside = |p: &crate::Point| p.x >= -0.5 && p.x <= w - 0.5 && p.y >= -0.5 && p.y <= h - 0.5;
    let n = t.shape.points.iter().filter(|p| !inside(p)).count();
    if n == 0 {
        return None;
    }
    let (mut x1, mut y1) = (f64::INFINITY, f64::INFINITY);
    let (mut x2, mut y2) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in &t.shape.points {
        (x1, y1, x2, y2) = (x1.min(p.x), y1.min(p.y), x2.max(p.x), y2.max(p.y));
    }
    Some(format!(
        "warning: {n} of the template's {} points lie outside its {}×{} canvas (they span x {x1:.0}..{x2:.0}, y {y1:.0}..{y2:.0}): the aligned faces will be cut off; is the template in other coordinates than --size?",
        t.shape.len(),
        t.width,
        t.height
    ))
}

/// The landmark format of the inputs, used for the composite's own
/// landmark file.
fn input_format(job: &Job, set: &LandmarkSet) -> Format {
    let ext = |p: &Path| {
        p.extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
    };
    let src = set
        .faces
        .first()
        .map(|f| f.source.path.clone())
        .unwrap_or_else(|| job.landmarks.clone());
    match ext(&src).as_deref() {
        Some("tem") => Format::Tem,
        Some("pts") => Format::Pts,
        // A CSV keeps its layout (long in, long out).
        _ => set.format.unwrap_or(Format::CsvWide),
    }
}

/// Resolves the template on the output canvas.
pub fn resolve_template(
    spec: &TemplateSpec,
    size: Option<(u32, u32)>,
    faces: &[Face],
) -> Result<Template> {
    let t = match spec {
        TemplateSpec::Builtin(name) => Template::builtin(name)
            .ok_or_else(|| Error::Invalid(format!("no built-in template '{name}'")))?,
        TemplateSpec::File(path) if !path.exists() && path.extension().is_none() => {
            // A bare name that is no file: most likely a built-in's, mistyped.
            let names: Vec<&str> = template::BUILTIN.iter().map(|(n, _)| *n).collect();
            return Err(Error::Invalid(format!(
                "no built-in template '{}' and no such file; the built-ins are {} (or mean, or a landmark file)",
                path.display(),
                names.join(", ")
            )));
        }
        TemplateSpec::File(path) => return Template::from_file(path, size),
        TemplateSpec::Mean => {
            // No face to average is a fault of the data, not of the command
            // line: a data-error variant, so the command exits 1, not 2.
            let n = faces.first().map(|f| f.shape.len()).ok_or_else(|| {
                Error::Degenerate(
                    "--template mean needs at least one readable face, and none could be read"
                        .into(),
                )
            })?;
            // A face whose points all coincide has no shape to average;
            // leave it to its own error instead of failing the whole run.
            let shapes: Vec<Shape> = faces
                .iter()
                .filter(|f| f.shape.len() == n)
                .filter(|f| template::procrustes::normalise(&f.shape).is_ok())
                .map(|f| f.shape.clone())
                .collect();
            if shapes.is_empty() {
                return Err(Error::Degenerate(format!(
                    "--template mean needs at least one face whose points do not all coincide; none of the {} read has one",
                    faces.len()
                )));
            }
            // The inputs' frame: the size most images decode to by default,
            // EXIF applied (all faces of a set normally share it), read from
            // their headers; else the landmarks' bounding box.
            let images: Vec<PathBuf> = faces.iter().filter_map(|f| f.image.clone()).collect();
            let sizes: Vec<Option<(u32, u32)>> = images
                .par_iter()
                .map(|p| image_io::dimensions(p, image_io::Exif::Apply).ok())
                .collect();
            let frame = average::majority_size(&images, &sizes, "the mean template's frame");
            let (w, h) = frame.as_ref().map(|f| f.0).unwrap_or_else(|| {
                let m = shapes
                    .iter()
                    .flat_map(|s| s.points.iter())
                    .fold((1.0f64, 1.0f64), |(a, b), p| {
                        (a.max(p.x + 1.0), b.max(p.y + 1.0))
                    });
                (m.0.ceil() as u32, m.1.ceil() as u32)
            });
            let mut t = template::mean(
                &shapes,
                MeanPlacement {
                    width: w,
                    height: h,
                },
            )?;
            if let Some((_, why, false)) = frame {
                t.notes.push(why);
            }
            t
        }
    };
    Ok(match size {
        Some((w, h)) if (w, h) != (t.width, t.height) => t.placed(w, h),
        _ => t,
    })
}

/// Refuses to run when an output would overwrite an input (an image or
/// landmark file of any face, also one skipped while reading), when the
/// composite would be read back as a face by the next run over the
/// landmarks folder or the next `composite` of the aligned images, or
/// when `--out` names something other than a folder.
fn check_outputs(job: &Job, set: &LandmarkSet) -> Result<()> {
    if job.out.exists() && !job.out.is_dir() {
        return Err(Error::Invalid(format!(
            "--out {} is a file; --out names the folder for the report and the aligned images",
            job.out.display()
        )));
    }
    let canon = |p: &Path| landmarks::resolved(p);
    // report.csv and aligned/ among the faces: the next run over the
    // folder would read them back.
    if job.landmarks.is_dir() && canon(&job.out) == canon(&job.landmarks) {
        return Err(Error::Invalid(format!(
            "--out {}: the report{} would lie inside the landmarks folder {}, among the faces the next run reads; choose another --out (a subfolder is fine)",
            job.out.display(),
            if job.write_aligned { " and aligned images" } else { "" },
            job.landmarks.display()
        )));
    }
    let mut inputs: HashSet<PathBuf> = set
        .faces
        .iter()
        .filter_map(|f| f.image.as_deref())
        .map(canon)
        .collect();
    inputs.extend(set.faces.iter().map(|f| canon(&f.source.path)));
    // A face skipped now (another point count, a bad row) is still the
    // user's photo: a fixed landmark file makes it an input next time.
    inputs.extend(set.skipped.iter().flat_map(|s| s.paths()).map(canon));
    inputs.insert(canon(&job.landmarks));
    // Each output with the option that names it.
    let mut outs = vec![
        (job.out.join("report.csv"), "--out"),
        (job.out.join("aligned").join("landmarks.csv"), "--out"),
    ];
    if let Some(c) = &job.composite {
        outs.push((c.clone(), "--composite"));
        // The mean landmarks written beside it.
        for ext in ["tem", "pts", "csv"] {
            outs.push((c.with_extension(ext), "--composite"));
        }
    }
    for (o, option) in outs {
        if inputs.contains(&canon(&o)) {
            return Err(Error::Invalid(format!(
                "output {} would overwrite an input; choose another {option}",
                o.display()
            )));
        }
    }
    if let (Some(c), true) = (&job.composite, job.landmarks.is_dir()) {
        // A composite and its mean landmarks (a .tem or .pts beside it)
        // anywhere the walk of the landmarks folder goes would be read as a
        // face by the next run; under --out (whose report makes the walk
        // skip it) or a hidden folder they are not.
        if landmarks::walk_would_read(&job.landmarks, c, Some(&job.out)) {
            return Err(Error::Invalid(format!(
                "the composite {} would lie inside the landmarks folder {}, where the next run over that folder would read it and its landmarks as a face; put it under --out {} or outside {}",
                c.display(),
                job.landmarks.display(),
                job.out.display(),
                job.landmarks.display(),
            )));
        }
    }
    if job.write_aligned {
        let aligned = canon(&job.out.join("aligned"));
        if let Some(p) = inputs.iter().find(|p| p.starts_with(&aligned)) {
            return Err(Error::Invalid(format!(
                "input {} lies under the output folder {}; aligned images could overwrite it: choose another --out",
                p.display(),
                aligned.display()
            )));
        }
        if let Some(c) = job
            .composite
            .as_ref()
            .filter(|c| canon(c).starts_with(&aligned))
        {
            return Err(Error::Invalid(format!(
                "the composite {} would lie among the aligned images in {}, where `facenorm composite` of that folder would average it as a face; choose another --composite",
                c.display(),
                aligned.display()
            )));
        }
    }
    Ok(())
}

/// What became of one face; kept in checkpoints so `--resume` can rebuild
/// the report and landmark files exactly.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Done {
    name: String,
    status: String,
    message: String,
    align_rms_px: Option<f64>,
    all_rms_px: Option<f64>,
    /// Mean alpha of the aligned image (absent in older checkpoints).
    #[serde(default)]
    coverage: Option<f64>,
    /// Carried landmarks as f64 bit patterns (exact through JSON).
    carried: Option<Vec<[u64; 2]>>,
}

impl Done {
    fn row(&self) -> Row {
        Row {
            image: self.name.clone(),
            status: match self.status.as_str() {
                "ok" => Status::Ok,
                "outlier" => Status::Outlier,
                _ => Status::Error,
            },
            message: self.message.clone(),
            align_rms_px: self.align_rms_px,
            all_rms_px: self.all_rms_px,
            coverage: self.coverage,
        }
    }
    fn carried(&self) -> Option<Shape> {
        self.carried.as_ref().map(|v| {
            Shape::new(
                v.iter()
                    .map(|[x, y]| crate::Point::new(f64::from_bits(*x), f64::from_bits(*y)))
                    .collect(),
            )
        })
    }
    fn failed(name: &str, status: Status, message: String) -> Done {
        Done {
            name: name.to_string(),
            status: status.as_str().into(),
            message,
            align_rms_px: None,
            all_rms_px: None,
            coverage: None,
            carried: None,
        }
    }
}

/// The checkpoint of a run: the faces done and the composite's exact sums.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Checkpoint {
    fingerprint: Fingerprint,
    done: Vec<Done>,
    /// File (in the checkpoint folder) holding the accumulator, if any.
    accumulator: Option<String>,
}

const STATE_DIR: &str = ".facenorm-resume";

/// What determines a run's outputs, so that `--resume` never mixes two
/// different jobs, hashed in parts so that a refusal can say which differs.
/// Where the inputs and outputs are does not count (a folder moved, copied
/// or spelled another way resumes); what they hold does: the options, the
/// template, and each face's name, landmarks and image file (its size and
/// modification time, so that an image replaced since is noticed).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct Fingerprint {
    options: String,
    template: String,
    /// Per face, in input order: its name and the hash of the rest.
    faces: Vec<(String, String)>,
}

/// FNV-1a of `parts`, as 16 hex digits.
fn hash(parts: &[&[u8]]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in parts.iter().flat_map(|p| p.iter()) {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn fingerprint(job: &Job, faces: &[Face], template: &Template) -> Fingerprint {
    let mut j = job.clone();
    j.progress = false;
    j.resume = false;
    j.checkpoint_secs = 0.0;
    // A composite inside the output folder counts by its place there.
    if let Some(c) = &mut j.composite {
        if let Ok(rel) = c.strip_prefix(&job.out) {
            *c = rel.to_path_buf();
        }
    }
    j.out = PathBuf::new();
    j.landmarks = PathBuf::new();
    j.images = None;
    let faces = faces
        .iter()
        .map(|f| {
            let points: Vec<u8> = f
                .shape
                .points
                .iter()
                .flat_map(|p| [p.x.to_le_bytes(), p.y.to_le_bytes()])
                .flatten()
                .collect();
            let file = f.image.as_ref().and_then(|p| std::fs::metadata(p).ok());
            let modified = file
                .as_ref()
                .and_then(|m| m.modified().ok())
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos());
            let size = file.map_or(u64::MAX, |m| m.len());
            let image = [size.to_le_bytes().as_slice(), &modified.to_le_bytes()].concat();
            (f.name.clone(), hash(&[&points, &image]))
        })
        .collect();
    Fingerprint {
        options: hash(&[format!("{j:?}").as_bytes()]),
        template: hash(&[format!("{template:?}").as_bytes()]),
        faces,
    }
}

/// What differs between the fingerprint of a checkpoint and the job's, as
/// a message names it.
fn difference(saved: &Fingerprint, now: &Fingerprint) -> String {
    if saved.options != now.options {
        return "the options differ".into();
    }
    if saved.template != now.template {
        return "the template differs".into();
    }
    let then: std::collections::HashMap<&str, &str> = saved
        .faces
        .iter()
        .map(|(n, h)| (n.as_str(), h.as_str()))
        .collect();
    let names: HashSet<&str> = now.faces.iter().map(|(n, _)| n.as_str()).collect();
    for (name, h) in &now.faces {
        match then.get(name.as_str()) {
            None => return format!("face {name} is new"),
            Some(t) if t != h => {
                return format!("face {name}'s landmarks or image file changed since")
            }
            Some(_) => {}
        }
    }
    match saved
        .faces
        .iter()
        .find(|(n, _)| !names.contains(n.as_str()))
    {
        Some((name, _)) => format!("face {name} is no longer among the inputs"),
        None => "the faces are in another order".into(),
    }
}

fn load_checkpoint(
    dir: &Path,
    fingerprint: &Fingerprint,
) -> Result<Option<(Vec<Done>, Option<Accumulator>)>> {
    let state = dir.join("state.json");
    if !state.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&state).map_err(|e| Error::io(&state, e))?;
    let cp: Checkpoint = serde_json::from_str(&text).map_err(|e| {
        Error::parse(
            crate::Location::file(&state),
            format!("unreadable checkpoint (or one of another facenorm version): {e}; run without --resume to start again"),
        )
    })?;
    if cp.fingerprint != *fingerprint {
        return Err(Error::Invalid(format!(
            "{} belongs to a different job ({}); run without --resume to start again",
            dir.display(),
            difference(&cp.fingerprint, fingerprint)
        )));
    }
    let acc = match &cp.accumulator {
        Some(name) => {
            let p = dir.join(name);
            let f = std::fs::File::open(&p).map_err(|e| Error::io(&p, e))?;
            let acc = Accumulator::read_from(&mut std::io::BufReader::new(f)).map_err(|e| {
                Error::parse(
                    crate::Location::file(&p),
                    format!("{e}; run without --resume to start again"),
                )
            })?;
            Some(acc)
        }
        None => None,
    };
    Ok(Some((cp.done, acc)))
}

fn save_checkpoint(
    dir: &Path,
    fingerprint: &Fingerprint,
    done: &[Done],
    acc: Option<&Accumulator>,
) -> Result<()> {
    // The accumulator goes to a new file first; the state that names it is
    // renamed into place last, so a kill at any moment leaves a consistent
    // checkpoint (the old one or the new one).
    let accumulator = match acc {
        Some(a) => {
            // Named by the number of faces done, which grows with every
            // checkpoint, also across resumed runs: a new accumulator never
            // replaces the one the current state names.
            let name = format!("composite-{:08}.acc", done.len());
            crate::fsutil::write_atomic_with(&dir.join(&name), |w| a.write_to(w))?;
            Some(name)
        }
        None => None,
    };
    let cp = Checkpoint {
        fingerprint: fingerprint.clone(),
        done: done.to_vec(),
        accumulator: accumulator.clone(),
    };
    let text =
        serde_json::to_string(&cp).map_err(|e| Error::Invalid(format!("checkpoint: {e}")))?;
    crate::fsutil::write_atomic(&dir.join("state.json"), text.as_bytes())?;
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.ends_with(".acc") && Some(&n) != accumulator.as_ref() {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// Fails a face whose aligned image covers no pixel of the canvas (`covered`
/// is 0): its image is fully transparent, or the map takes the whole canvas
/// outside it. It would add nothing to the composite but its landmarks.
fn uncovered(face: &Face, covered: f64) -> Result<()> {
    if covered > 0.0 {
        return Ok(());
    }
    let why = "the aligned face covers no pixel of the canvas (the image is fully transparent, or the map takes the canvas outside it)";
    Err(match &face.image {
        Some(p) => Error::image(p, why),
        None => Error::Degenerate(why.into()),
    })
}

/// Rows per band of a streamed warp: a band of RGBA8 rows (64 KiB at
/// 1024 px) and its rows of narrow sums stay in the core's cache.
const BAND_ROWS: u32 = 16;

/// Runs a batch: align every face, write what the job asks for, and report.
/// Faces that fail are reported and left out; the rest of the batch goes on.
///
/// Outputs do not depend on the thread count or on the order the inputs are
/// listed in: faces are processed and reported in name order, and the
/// composite is an exact integer sum. Progress is checkpointed in
/// `out/.facenorm-resume` (every `checkpoint_secs`), so a killed run
/// finishes with `resume` and gives the same bytes as an uninterrupted one.
pub fn run(job: &Job) -> Result<Summary> {
    let read = ReadOptions {
        images_dir: job.images.clone(),
        check_images: true,
    };
    // A named template says which point counts it takes (its own and the
    // schemes it derives from): a face it cannot take fails on its own.
    // Only a mean template leaves it to the batch's majority.
    let mut set = landmarks::read_batch(&job.landmarks, &read)?;
    if job.template == TemplateSpec::Mean {
        landmarks::majority_point_count(&mut set);
    }
    set.faces.sort_by(|a, b| a.name.cmp(&b.name));
    check_outputs(job, &set)?;
    let repeats = one_row_per_image(&mut set);
    // Refused before any face is aligned: 16 bits asked of a JPEG.
    let depth = match &job.composite {
        Some(c) => Some(average::composite_depth(c, job.composite_depth)?),
        None => None,
    };
    let template = match resolve_template(&job.template, job.size, &set.faces) {
        Ok(t) => t,
        // A mean of no usable face is a data failure: every face is
        // reported, as when each of them fails on its own.
        Err(e) if job.template == TemplateSpec::Mean && !matches!(e, Error::Invalid(_)) => {
            return without_template(job, set, &repeats, &e);
        }
        Err(e) => return Err(e),
    };
    if job.template == TemplateSpec::Mean {
        // How the mean was made and placed, which a named template's file
        // says for itself.
        set.notes.extend(template.notes.iter().cloned());
    }
    let selection = template.selection(&job.points)?;
    let cfg = AlignConfig {
        model: on_canvas(&job.model, template.width as f64, template.height as f64),
        selection,
        merge_distance: job.merge_distance,
        direction: job.direction,
    };
    // Backward radial-basis fits share the template's anchors: one
    // factorisation serves every face.
    let systems = SystemCache::default();
    // What the options and the template alone decide fails every face the
    // same way (λ < 0, σ = 0, too few --points for the model, the
    // template's points on a line, a backward radial system too badly
    // conditioned): aligning the template onto itself finds it once,
    // before any face, as a bad option. A backward fit leaves its
    // factorisation in the cache for the faces.
    if let Err(e) = align::align_face_cached(&template.shape, &template, &cfg, &systems) {
        let every_face = match e {
            Error::Invalid(_) | Error::Degenerate(_) => true,
            Error::Singular(_) => job.direction == Direction::Backward,
            _ => false,
        };
        if every_face {
            return Err(Error::Invalid(format!(
                "these options cannot align any face onto the template: {e}"
            )));
        }
    }
    let (w, h) = (template.width, template.height);
    if let Some(m) = outside_canvas(&template) {
        set.notes.push(m);
    }
    let aligned_dir = job.out.join("aligned");
    let ext = match job.aligned_format {
        AlignedFormat::Png => "png",
        AlignedFormat::Jpg => "jpg",
    };
    // Empty unless aligned images are written.
    let aligned_paths = if job.write_aligned {
        output_paths(set.faces.iter().map(|f| f.name.as_str()), ext)
    } else {
        Default::default()
    };

    // Outliers: faces whose shape fits the set's Procrustes mean far worse
    // than the others (robust z-score).
    let shapes: Vec<Shape> = set.faces.iter().map(|f| f.shape.clone()).collect();
    let scores = checks::outlier_scores(&shapes);

    let state_dir = job.out.join(STATE_DIR);
    let fp = fingerprint(job, &set.faces, &template);
    let resumed = if job.resume {
        let r = load_checkpoint(&state_dir, &fp)?;
        if r.is_none() {
            set.notes.push(format!(
                "--resume: no checkpoint in {}, so every face was done from the start",
                state_dir.display()
            ));
        }
        r
    } else {
        None
    };
    if !job.resume && state_dir.exists() {
        std::fs::remove_dir_all(&state_dir).map_err(|e| Error::io(&state_dir, e))?;
    }
    let (mut done, mut master) = resumed.unwrap_or_default();
    let finished: HashSet<String> = done.iter().map(|d| d.name.clone()).collect();

    // The composite's sums, only when one is asked for (their memory check
    // would refuse canvases that aligned images alone fit).
    let pool = job
        .composite
        .as_ref()
        .map(|_| Pool::new(w, h, 3))
        .transpose()?;
    let process = |face: &Face, outlier_note: Option<String>| -> Result<Done> {
        let image_path = face
            .image
            .as_ref()
            .ok_or_else(|| Error::Invalid(format!("{}: no image for this face", face.source)))?;
        let (img, rotated) = image_io::load(image_path, &job.load)?;
        let mut notes = Vec::new();
        if let Some(m) = checks::far_outside_message(&face.shape, img.width(), img.height()) {
            let other = checks::fraction_inside(&face.shape, img.height(), img.width());
            let hint = if rotated && other > 0.9 {
                format!(
                    "; {:.0}% fall inside the stored frame: try --exif ignore",
                    100.0 * other
                )
            } else {
                String::new()
            };
            return Err(Error::parse(
                face.source.clone(),
                format!("{m} (image {}){hint}", image_path.display()),
            ));
        }
        if let Some(w) =
            orientation_warning(face, &template, &cfg, image_path, job.load.exif, rotated)
        {
            notes.push(w);
        } else if rotated {
            // Not an error, but it changes which frame the landmarks are
            // read in: said, so that a sideways face can be traced to it.
            notes.push(
                "EXIF orientation applied: landmarks read in the displayed frame (--exif ignore for the stored one)"
                    .into(),
            );
        }
        let (iw, ih) = (img.width(), img.height());
        let inside = checks::fraction_inside(&face.shape, iw, ih);
        // The stored frame of a tag that turns the image by 90°: the
        // displayed one transposed (for the other tags they are the same).
        let stored = checks::fraction_inside(&face.shape, ih, iw);
        // Landmarks that leave the displayed frame but all fit the stored
        // one were most likely found with the tag ignored: the face would
        // come out on its side. Mostly outside yet mostly inside the
        // stored frame counts too.
        // (An ear past the edge of a tight portrait fits this too, hence
        // a question, not an instruction.)
        if rotated && stored > inside && (stored == 1.0 || (inside < 0.6 && stored > 0.9)) {
            let n = face.shape.len();
            let out = n - (inside * n as f64).round() as usize;
            notes.push(format!(
                "warning: {out} of the {n} landmarks lie outside the {iw}x{ih} image as displayed (its EXIF orientation applied) but {:.0}% inside the {ih}x{iw} frame it is stored in: were they found with the tag ignored? If so, use --exif ignore",
                100.0 * stored
            ));
        } else if inside < 0.6 {
            notes.push(format!(
                "warning: only {:.0}% of the landmarks fall inside the image",
                100.0 * inside
            ));
        }
        let al = align_face_cached(&face.shape, &template, &cfg, &systems)?;
        notes.extend(al.notes.iter().cloned());
        if let Some(rc) = al.rcond {
            if rc < checks::RCOND_WARN {
                let m = format!("badly conditioned radial-basis system (reciprocal condition estimate {rc:.2e})");
                if job.strict {
                    return Err(Error::Singular(m));
                }
                notes.push(format!("warning: {m}"));
            }
        }
        let folded = checks::folded_fraction(&al.map, w, h);
        if folded > 0.0 {
            let m = format!(
                "the map folds over {:.2}% of the canvas (negative Jacobian determinant)",
                100.0 * folded
            );
            if job.strict {
                return Err(Error::Invalid(format!("{m}; --strict refuses folded maps")));
            }
            notes.push(format!("warning: {m}"));
        }
        // An outlier left out of the composite has passed every check (an
        // error outranks the outlier flag) but is not warped.
        let left_out = outlier_note.is_some() && !job.keep_outliers;
        if left_out {
            notes.extend(outlier_note.iter().cloned());
            return Ok(Done {
                status: Status::Outlier.as_str().into(),
                message: notes.join("; "),
                align_rms_px: Some(al.align_rms),
                all_rms_px: Some(al.all_rms),
                coverage: None,
                carried: None,
                name: face.name.clone(),
            });
        }
        let coverage = if cfg.direction == Direction::Backward && !job.write_aligned {
            // Streamed: each band of rows goes into the composite as it is
            // rendered, so no canvas of the face is written, zeroed or
            // read back. Saving aligned images needs the whole canvas
            // first (a face whose save fails stays out of the composite).
            let warp = warp::Backward::new(&img, &al.map, w, h, &job.warp)?;
            let mut covered = 0.0;
            let mut bands =
                |push: &mut dyn FnMut(&image::DynamicImage) -> Result<()>| -> Result<()> {
                    // One band buffer per face, overwritten band by band.
                    let mut band = None;
                    for y0 in (0..h).step_by(BAND_ROWS as usize) {
                        let b = warp.render_rows_reusing(y0..y0 + BAND_ROWS, band.take())?;
                        covered += report::covered(&b);
                        push(&b)?;
                        band = Some(b);
                    }
                    Ok(())
                };
            match &pool {
                Some(pool) => pool.with(|acc| {
                    let mut adding = acc.start_image();
                    bands(&mut |b| adding.push(b))?;
                    adding.finish()
                })?,
                None => bands(&mut |_| Ok(()))?,
            }
            drop(warp);
            image_io::recycle(img);
            // Bands that cover nothing added nothing to the sums.
            uncovered(face, covered)?;
            covered / (w as f64 * h as f64)
        } else {
            let out = match cfg.direction {
                Direction::Backward => warp::warp_backward(&img, &al.map, w, h, &job.warp)?,
                Direction::Forward => warp::warp_forward(&img, &al.map, w, h, &job.warp)?,
            };
            image_io::recycle(img);
            let coverage = report::coverage(&out);
            uncovered(face, coverage)?;
            if job.write_aligned {
                let path = aligned_dir.join(&aligned_paths[&face.name]);
                image_io::save(&path, &out, job.jpeg_quality)?;
            }
            if let Some(pool) = &pool {
                pool.add(&out)?;
            }
            coverage
        };
        if let Some(n) = &outlier_note {
            notes.push(n.clone());
        }
        let status = if outlier_note.is_some() {
            Status::Outlier
        } else {
            Status::Ok
        };
        Ok(Done {
            name: face.name.clone(),
            status: status.as_str().into(),
            message: notes.join("; "),
            align_rms_px: Some(al.align_rms),
            all_rms_px: Some(al.all_rms),
            coverage: Some(coverage),
            carried: Some(
                al.carried
                    .points
                    .iter()
                    .map(|p| [p.x.to_bits(), p.y.to_bits()])
                    .collect(),
            ),
        })
    };

    // The faces still to do, in name order.
    let mut todo: Vec<(&Face, Option<String>)> = Vec::new();
    for (face, z) in set.faces.iter().zip(&scores) {
        if finished.contains(&face.name) {
            continue;
        }
        let note = z.filter(|z| z.is_outlier()).map(|z| {
            format!(
                "outlier: Procrustes residual {:.1}x the median, robust z = {:.1} > {}; {}",
                z.ratio,
                z.z,
                checks::OUTLIER_Z,
                if job.keep_outliers {
                    "kept (--keep-outliers)"
                } else {
                    "left out of the composite (use --keep-outliers to keep it)"
                }
            )
        });
        todo.push((face, note));
    }

    let pb = progress::bar(set.faces.len() as u64, job.progress, "aligning");
    pb.inc(finished.len() as u64);
    let chunk = (8 * rayon::current_num_threads()).max(8);
    let mut last_checkpoint = std::time::Instant::now();
    use rayon::prelude::*;
    for part in todo.chunks(chunk) {
        let results: Vec<Done> = part
            .par_iter()
            .map(|(face, note)| {
                let r = process(face, note.clone()).unwrap_or_else(|e| {
                    Done::failed(&face.name, Status::Error, describe(face, &e))
                });
                pb.inc(1);
                r
            })
            .collect();
        done.extend(results);
        // Workers keep their accumulators between chunks (a merge reads and
        // writes a whole canvas of sums); they are merged only when a
        // checkpoint must hold every face done, and at the end.
        if last_checkpoint.elapsed().as_secs_f64() >= job.checkpoint_secs {
            if let Some(pool) = &pool {
                pool.drain_into(&mut master)?;
            }
            save_checkpoint(&state_dir, &fp, &done, master.as_ref())?;
            last_checkpoint = std::time::Instant::now();
        }
    }
    if let Some(pool) = &pool {
        pool.drain_into(&mut master)?;
    }
    if let Some(m) = &mut master {
        m.settle();
    }
    pb.finish_and_clear();

    // Report: reading failures first, then every face in name order.
    done.sort_by(|a, b| a.name.cmp(&b.name));
    let mut rows = skipped_rows(&set);
    let by_name: std::collections::HashMap<&str, &Face> =
        set.faces.iter().map(|f| (f.name.as_str(), f)).collect();
    let mut carried_faces = Vec::new();
    for d in &done {
        rows.push(with_repeats(d.row(), &repeats));
        let included = d.status == "ok" || (d.status == "outlier" && job.keep_outliers);
        if let (Some(c), Some(face), true) = (d.carried(), by_name.get(d.name.as_str()), included) {
            // Named by its aligned image, which is what the landmarks now
            // lie on (and what `composite` matches them with).
            let name = aligned_paths
                .get(&d.name)
                .map_or_else(|| face.name.clone(), |p| p.to_string_lossy().into_owned());
            carried_faces.push(Face {
                name,
                shape: c,
                image: None,
                ..(*face).clone()
            });
        }
    }
    let ok = done.iter().filter(|d| d.status == "ok").count();
    let outliers = done.iter().filter(|d| d.status == "outlier").count();
    let failed = rows.iter().filter(|r| r.status == Status::Error).count();
    let mut written = Vec::new();

    let report_path = job.out.join("report.csv");
    report::write(&report_path, &rows)?;
    written.push(report_path);
    if job.write_aligned && !carried_faces.is_empty() {
        let p = aligned_dir.join("landmarks.csv");
        // One row per face where every face has the same points; faces of
        // several schemes (a template's derive rules accept them all) need
        // one row per point.
        let counts = carried_faces.iter().map(|f| f.shape.len());
        let (lo, hi) = (counts.clone().min(), counts.max());
        let format = if lo == hi {
            Format::CsvWide
        } else {
            set.notes.push(format!(
                "{} is in the long layout (image,point,x,y): the faces have {} to {} points",
                p.display(),
                lo.unwrap_or(0),
                hi.unwrap_or(0)
            ));
            Format::CsvLong
        };
        landmarks::write_faces(&p, &carried_faces, format)?;
        written.push(p);
    }
    if job.write_aligned && aligned_dir.is_dir() {
        // Aligned images of an earlier run into the same folder stay (an
        // output is never deleted), but a composite of the folder would
        // average them with this run's.
        let ours: HashSet<PathBuf> = done
            .iter()
            .filter(|d| d.coverage.is_some())
            .filter_map(|d| aligned_paths.get(&d.name))
            .map(|p| aligned_dir.join(p))
            .collect();
        let found = average::find_aligned(&aligned_dir)?;
        for (_, e) in &found.unreadable {
            set.notes.push(format!(
                "{e}: not searched for earlier runs' aligned images"
            ));
        }
        let others = found.images.iter().filter(|p| !ours.contains(*p)).count();
        if others > 0 {
            set.notes.push(format!(
                "{} also holds {others} aligned image(s) this run did not write (an earlier run's?): a composite of that folder would average them too",
                aligned_dir.display()
            ));
        }
    }
    if let (Some(cpath), Some(depth)) = (&job.composite, depth) {
        if let Some(acc) = &master {
            average::save_composite(cpath, acc, job.background, depth, job.jpeg_quality)?;
            written.push(cpath.clone());
            if let Some(p) = write_mean_landmarks(cpath, &carried_faces, input_format(job, &set))? {
                written.push(p);
            }
        }
    }
    if state_dir.exists() {
        std::fs::remove_dir_all(&state_dir).map_err(|e| Error::io(&state_dir, e))?;
    }
    Ok(Summary {
        ok,
        failed,
        outliers,
        rows,
        template: Some(template),
        written,
        notes: set.notes,
    })
}

/// One report row per image: entries skipped while reading that name the
/// image of a face read from another row or file (a row repeating it with
/// other points, an unreadable row before a good one, another spelling of
/// its path) leave `set.skipped` and come back, keyed by the face's name,
/// as warnings for its row; the face is aligned from the row it was read
/// from, as the warning says. Entries of one image that no face was read
/// for become one entry, their reasons joined. So the report's rows, and
/// its counts, are the images.
fn one_row_per_image(set: &mut LandmarkSet) -> HashMap<String, Vec<String>> {
    let key = |p: &Path| landmarks::resolved(p);
    let face_of: HashMap<PathBuf, &Face> = set
        .faces
        .iter()
        .filter_map(|f| Some((key(f.image.as_deref()?), f)))
        .collect();
    let mut warnings: HashMap<String, Vec<String>> = Default::default();
    let mut first_skip: HashMap<PathBuf, usize> = Default::default();
    let mut kept: Vec<landmarks::Skipped> = Vec::with_capacity(set.skipped.len());
    for s in std::mem::take(&mut set.skipped) {
        let Some(k) = s.image.as_deref().map(key) else {
            kept.push(s);
            continue;
        };
        if let Some(face) = face_of.get(&k) {
            warnings.entry(face.name.clone()).or_default().push(format!(
                "warning: {} (the image is aligned from {})",
                s.reason(),
                face.source
            ));
        } else if let Some(&i) = first_skip.get(&k) {
            let also = format!("; also {}", s.reason());
            let first = &mut kept[i].error;
            match first {
                Error::Parse { msg, .. } | Error::Image { msg, .. } => msg.push_str(&also),
                e => *e = Error::Invalid(format!("{e}{also}")),
            }
        } else {
            first_skip.insert(k, kept.len());
            kept.push(s);
        }
    }
    set.skipped = kept;
    warnings
}

/// `row` with the warnings of its image's other entries ([`one_row_per_image`]).
fn with_repeats(mut row: Row, repeats: &HashMap<String, Vec<String>>) -> Row {
    for w in repeats.get(&row.image).into_iter().flatten() {
        if !row.message.is_empty() {
            row.message.push_str("; ");
        }
        row.message.push_str(w);
    }
    row
}

/// The report rows of the entries skipped while reading.
fn skipped_rows(set: &LandmarkSet) -> Vec<Row> {
    set.skipped
        .iter()
        .map(|s| Row {
            image: s.label(),
            status: Status::Error,
            message: s.reason(),
            align_rms_px: None,
            all_rms_px: None,
            coverage: None,
        })
        .collect()
}

/// The end of a run whose template could not be built (`why`): every face
/// read is an error too, the report is written, and nothing else is.
fn without_template(
    job: &Job,
    set: LandmarkSet,
    repeats: &HashMap<String, Vec<String>>,
    why: &Error,
) -> Result<Summary> {
    let mut rows = skipped_rows(&set);
    for f in &set.faces {
        let row = Done::failed(&f.name, Status::Error, describe(f, why)).row();
        rows.push(with_repeats(row, repeats));
    }
    let report_path = job.out.join("report.csv");
    report::write(&report_path, &rows)?;
    // When nothing was read at all, no row carries the reason.
    let mut notes = set.notes;
    notes.push(format!("no template could be built: {why}"));
    Ok(Summary {
        ok: 0,
        failed: rows.len(),
        outliers: 0,
        rows,
        template: None,
        written: vec![report_path],
        notes,
    })
}

/// The report message for a face's error: it names the face's landmark
/// file (and line) unless the error already names a file; decoders' trailing
/// newlines are dropped.
fn describe(face: &Face, e: &Error) -> String {
    let m = match e {
        Error::Io { .. } | Error::Image { .. } | Error::Parse { .. } => e.to_string(),
        _ => format!("{}: {e}", face.source),
    };
    m.trim_end().to_string()
}

/// A warning when the landmarks fit the image's other EXIF frame (stored
/// or displayed) much better than the one they are used in: found with
/// the tag ignored but used with it applied, or the other way round. Under
/// `--exif apply` a face lying on its side that stands upright in the
/// stored frame counts too (a displayed photo is upright); a mirrored
/// frame shows as a much larger residual either way. `None` when the image
/// has no orientation tag or the fit cannot be measured.
fn orientation_warning(
    face: &Face,
    template: &Template,
    cfg: &AlignConfig,
    path: &Path,
    exif: Exif,
    rotated: bool,
) -> Option<String> {
    if exif == Exif::Apply && !rotated {
        return None;
    }
    // Only the header is read again, for the tag that `load` applied (or
    // ignored).
    let o = image::ImageReader::open(path)
        .ok()?
        .with_guessed_format()
        .ok()?
        .into_decoder()
        .ok()
        .and_then(|mut d| image::ImageDecoder::orientation(&mut d).ok())?;
    if o == image::metadata::Orientation::NoTransforms {
        return None;
    }
    let tsel = cfg.selection.apply(&template.shape).ok()?;
    let fsel = cfg
        .selection
        .apply(&template.to_scheme(&face.shape).ok()?)
        .ok()?;
    // Stored → displayed for landmarks used as displayed, and back (the
    // transpose of an orthogonal matrix) for landmarks used as stored.
    let m = checks::orientation_linear(o);
    let m = match exif {
        Exif::Apply => m,
        Exif::Ignore => [[m[0][0], m[1][0]], [m[0][1], m[1][1]]],
    };
    let turned: Vec<crate::Point> = fsel
        .iter()
        .map(|p| crate::Point::new(m[0][0] * p.x + m[0][1] * p.y, m[1][0] * p.x + m[1][1] * p.y))
        .collect();
    let used = checks::similarity_fit(&tsel, &fsel)?;
    let other = checks::similarity_fit(&tsel, &turned)?;
    let better = checks::other_frame_fits_better(used, other, exif == Exif::Apply)?;
    let (frame, fix) = match exif {
        Exif::Apply => ("stored (EXIF tag ignored)", "--exif ignore"),
        Exif::Ignore => ("displayed (EXIF tag applied)", "--exif apply"),
    };
    let how = match better {
        checks::BetterFrame::Residual => format!(
            "fit the image's {frame} frame much better (residual {:.3} against {:.3}, roll {:.0}° against {:.0}°)",
            other.0, used.0, other.1, used.1
        ),
        checks::BetterFrame::Upright => format!(
            "stand upright in the image's {frame} frame (roll {:.0}° there, {:.0}° as used)",
            other.1, used.1
        ),
    };
    Some(format!(
        "warning: the landmarks {how}: were they found in that frame? (try {fix})"
    ))
}

/// Writes the mean of the aligned landmarks beside the composite, in the
/// inputs' format (`composite.tem`, `.pts` or `.csv`).
pub(crate) fn write_mean_landmarks(
    composite: &Path,
    faces: &[Face],
    format: Format,
) -> Result<Option<PathBuf>> {
    let Some(first) = faces.first() else {
        return Ok(None);
    };
    let n = first.shape.len();
    let same: Vec<&Face> = faces.iter().filter(|f| f.shape.len() == n).collect();
    let mut mean = vec![nalgebra::Vector2::zeros(); n];
    for f in &same {
        for (m, p) in mean.iter_mut().zip(&f.shape.points) {
            *m += p.coords;
        }
    }
    let shape = Shape::new(
        mean.into_iter()
            .map(|v| crate::Point::from(v / same.len() as f64))
            .collect(),
    );
    let ext = match format {
        Format::Tem => "tem",
        Format::Pts => "pts",
        _ => "csv",
    };
    let path = composite.with_extension(ext);
    let name = composite
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    // The image is the composite itself, so the CSV's image column names
    // it relative to the CSV (an image relative to the working folder
    // would be written as an absolute path).
    let face = Face {
        image: Some(composite.to_path_buf()),
        name,
        shape,
        lines: first.lines.clone(),
        source: first.source.clone(),
    };
    landmarks::write_faces(&path, &[face], format)?;
    Ok(Some(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aligned_paths_never_collide() {
        let p = output_paths(
            [
                "a.png",
                "a.ppm",
                "x.png",
                "../x.png",
                "B.jpg",
                "b.jpg",
                "id1/0001.jpg",
                "id2/0001.jpg",
                "c.d",
            ],
            "png",
        );
        let get = |n: &str| p[n].to_string_lossy().into_owned();
        assert_eq!(get("a.png"), "a.png.png");
        assert_eq!(get("a.ppm"), "a.ppm.png");
        // Sorted: "../x.png" comes first and keeps the name.
        assert_eq!(get("../x.png"), "x.png.png");
        assert_eq!(get("x.png"), "x.png~2.png");
        assert_eq!(get("B.jpg"), "B.jpg.png");
        assert_eq!(get("b.jpg"), "b.jpg~2.png");
        assert_eq!(get("id1/0001.jpg"), "id1/0001.png");
        assert_eq!(get("id2/0001.jpg"), "id2/0001.png");
        assert_eq!(get("c.d"), "c.d.png");
        let lower: HashSet<String> = p
            .values()
            .map(|v| v.to_string_lossy().to_lowercase())
            .collect();
        assert_eq!(lower.len(), p.len());
    }

    #[test]
    fn output_stems_mirror_folders() {
        assert_eq!(output_stem("001_03.jpg"), PathBuf::from("001_03"));
        assert_eq!(output_stem("id1/0001.jpg"), PathBuf::from("id1/0001"));
        assert_eq!(output_stem("../../etc/x.png"), PathBuf::from("etc/x"));
        assert_eq!(output_stem("/abs/a b/ü.JPG"), PathBuf::from("abs/a b/ü"));
        assert_eq!(
            output_stem("name.with.dots"),
            PathBuf::from("name.with.dots")
        );
    }
}
