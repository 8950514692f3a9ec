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
pub mod progress;
pub mod report;

pub use align::{align_face, on_canvas, AlignConfig, Alignment};
pub use image_io::{Exif, LoadOptions};
pub use report::{Row, Status};

use crate::composite::{Accumulator, Background};
use crate::error::{Error, Result};
use crate::landmarks::{self, Face, Format, LandmarkSet, ReadOptions, Shape};
use crate::template::{self, MeanPlacement, Template};
use crate::warp::{self, Direction, WarpOptions};
use image::DynamicImage;
use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;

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
    /// Colour of pixels that nothing covers.
    pub background: Background,
    /// Decoding options.
    pub load: LoadOptions,
    /// Draw a progress bar (on a terminal).
    pub progress: bool,
}

/// The outcome of a batch.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Faces aligned.
    pub ok: usize,
    /// Faces that failed (read, fit, decode or warp).
    pub failed: usize,
    /// The report's rows, in input order.
    pub rows: Vec<Row>,
    /// The template used, on the output canvas.
    pub template: Template,
    /// Files written.
    pub written: Vec<PathBuf>,
    /// Notes from reading (rows skipped on purpose, duplicates).
    pub notes: Vec<String>,
}

/// The relative output path (without extension) for a face name: its
/// folders are kept, so `id1/0001.jpg` and `id2/0001.jpg` never collide;
/// the image extension, absolute prefixes and `..` are dropped.
pub fn output_stem(name: &str) -> PathBuf {
    let p = Path::new(name);
    let mut out = PathBuf::new();
    for c in p.components() {
        if let Component::Normal(s) = c {
            out.push(s);
        }
    }
    let is_image_ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| {
            matches!(
                e.to_ascii_lowercase().as_str(),
                "jpg" | "jpeg" | "png" | "ppm" | "pgm" | "bmp" | "tif" | "tiff" | "webp"
            )
        })
        .unwrap_or(false);
    if is_image_ext {
        out.set_extension("");
    }
    if out.as_os_str().is_empty() {
        out.push("face");
    }
    out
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
        _ => Format::CsvWide,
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
        TemplateSpec::File(path) => return Template::from_file(path, size),
        TemplateSpec::Mean => {
            let n = faces.first().map(|f| f.shape.len()).ok_or_else(|| {
                Error::Invalid("--template mean needs at least one readable face".into())
            })?;
            let shapes: Vec<Shape> = faces
                .iter()
                .filter(|f| f.shape.len() == n)
                .map(|f| f.shape.clone())
                .collect();
            // The inputs' frame: the first image's size (all faces of a set
            // normally share it), else the landmarks' bounding box.
            let (w, h) = faces
                .iter()
                .filter_map(|f| f.image.as_ref())
                .find_map(|p| image::image_dimensions(p).ok())
                .unwrap_or_else(|| {
                    let m = shapes
                        .iter()
                        .flat_map(|s| s.points.iter())
                        .fold((1.0f64, 1.0f64), |(a, b), p| {
                            (a.max(p.x + 1.0), b.max(p.y + 1.0))
                        });
                    (m.0.ceil() as u32, m.1.ceil() as u32)
                });
            template::mean(
                &shapes,
                MeanPlacement {
                    width: w,
                    height: h,
                },
            )?
        }
    };
    Ok(match size {
        Some((w, h)) if (w, h) != (t.width, t.height) => t.placed(w, h),
        _ => t,
    })
}

/// Refuses to run when an output would overwrite an input.
fn check_outputs(job: &Job, faces: &[Face]) -> Result<()> {
    let canon = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let mut inputs: HashSet<PathBuf> = faces
        .iter()
        .filter_map(|f| f.image.as_deref())
        .map(canon)
        .collect();
    inputs.extend(faces.iter().map(|f| canon(&f.source.path)));
    inputs.insert(canon(&job.landmarks));
    let mut outs = vec![
        job.out.join("report.csv"),
        job.out.join("aligned").join("landmarks.csv"),
    ];
    if let Some(c) = &job.composite {
        outs.push(c.clone());
    }
    for o in outs {
        if inputs.contains(&canon(&o)) {
            return Err(Error::Invalid(format!(
                "output {} would overwrite an input; choose another --out",
                o.display()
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
    }
    Ok(())
}

struct Done {
    row: Row,
    carried: Option<Shape>,
}

/// Runs a batch: align every face, write what the job asks for, and report.
/// Faces that fail are reported and left out; the rest of the batch goes on.
pub fn run(job: &Job) -> Result<Summary> {
    let read = ReadOptions {
        images_dir: job.images.clone(),
        check_images: true,
    };
    let set = landmarks::read_path(&job.landmarks, &read)?;
    let template = resolve_template(&job.template, job.size, &set.faces)?;
    let selection = template.selection(&job.points)?;
    check_outputs(job, &set.faces)?;
    let cfg = AlignConfig {
        model: on_canvas(&job.model, template.width as f64, template.height as f64),
        selection,
        merge_distance: job.merge_distance,
        direction: job.direction,
    };
    let (w, h) = (template.width, template.height);
    // A pool of accumulators: a worker takes one, adds its image with no
    // lock held (the add may itself run in parallel and steal other faces'
    // work), and puts it back. The pool grows to the number of adds in
    // flight, about the thread count.
    let accs: Mutex<Vec<Accumulator>> = Mutex::new(Vec::new());
    let pb = progress::bar(set.faces.len() as u64, job.progress, "aligning");
    let aligned_dir = job.out.join("aligned");
    let ext = match job.aligned_format {
        AlignedFormat::Png => "png",
        AlignedFormat::Jpg => "jpg",
    };

    let process = |face: &Face| -> Result<(Alignment, Option<String>)> {
        let image_path = face
            .image
            .as_ref()
            .ok_or_else(|| Error::Invalid(format!("{}: no image for this face", face.source)))?;
        let al = align_face(&face.shape, &template, &cfg)?;
        let (img, _rotated) = image_io::load(image_path, &job.load)?;
        let out = match cfg.direction {
            Direction::Backward => warp::warp_backward(&img, &al.map, w, h, &job.warp)?,
            Direction::Forward => warp::warp_forward(&img, &al.map, w, h, &job.warp)?,
        };
        drop(img);
        if job.write_aligned {
            let path = aligned_dir
                .join(output_stem(&face.name))
                .with_extension(ext);
            image_io::save(&path, &out, job.jpeg_quality)?;
        }
        if job.composite.is_some() {
            add_to(&accs, &out, w, h)?;
        }
        Ok((al, None))
    };

    use rayon::prelude::*;
    let done: Vec<Done> = set
        .faces
        .par_iter()
        .map(|face| {
            let r = process(face);
            pb.inc(1);
            match r {
                Ok((al, _)) => Done {
                    row: Row {
                        image: face.name.clone(),
                        status: Status::Ok,
                        message: al.notes.join("; "),
                        align_rms_px: Some(al.align_rms),
                        all_rms_px: Some(al.all_rms),
                    },
                    carried: Some(al.carried),
                },
                Err(e) => Done {
                    row: Row {
                        image: face.name.clone(),
                        status: Status::Error,
                        message: e.to_string(),
                        align_rms_px: None,
                        all_rms_px: None,
                    },
                    carried: None,
                },
            }
        })
        .collect();
    pb.finish_and_clear();

    let mut rows: Vec<Row> = Vec::with_capacity(done.len() + set.skipped.len());
    for s in &set.skipped {
        rows.push(Row {
            image: s
                .name
                .clone()
                .or_else(|| s.image.as_ref().map(|p| p.display().to_string()))
                .unwrap_or_default(),
            status: Status::Error,
            message: s.error.to_string(),
            align_rms_px: None,
            all_rms_px: None,
        });
    }
    let mut carried_faces = Vec::new();
    for (face, d) in set.faces.iter().zip(&done) {
        rows.push(d.row.clone());
        if let Some(c) = &d.carried {
            carried_faces.push(Face {
                shape: c.clone(),
                image: None,
                ..face.clone()
            });
        }
    }
    let ok = done.iter().filter(|d| d.row.status == Status::Ok).count();
    let failed = rows.len() - ok;
    let mut written = Vec::new();

    let report_path = job.out.join("report.csv");
    report::write(&report_path, &rows)?;
    written.push(report_path);
    if job.write_aligned && !carried_faces.is_empty() {
        let p = aligned_dir.join("landmarks.csv");
        landmarks::write_faces(&p, &carried_faces, Format::CsvWide)?;
        written.push(p);
    }
    if let Some(cpath) = &job.composite {
        let mut total: Option<Accumulator> = None;
        for a in accs
            .into_inner()
            .map_err(|_| Error::Invalid("a worker panicked".into()))?
        {
            match &mut total {
                None => total = Some(a),
                Some(t) => t.merge(a)?,
            }
        }
        if let Some(acc) = total {
            let img = acc.finish(job.background);
            image_io::save(cpath, &img, job.jpeg_quality)?;
            written.push(cpath.clone());
            if let Some(p) = write_mean_landmarks(cpath, &carried_faces, input_format(job, &set))? {
                written.push(p);
            }
        }
    }
    Ok(Summary {
        ok,
        failed,
        rows,
        template,
        written,
        notes: set.notes,
    })
}

fn add_to(accs: &Mutex<Vec<Accumulator>>, img: &DynamicImage, w: u32, h: u32) -> Result<()> {
    let poisoned = || Error::Invalid("a worker panicked".into());
    let taken = accs.lock().map_err(|_| poisoned())?.pop();
    let mut acc = match taken {
        Some(a) => a,
        None => Accumulator::new(w, h, 3)?,
    };
    let r = acc.add(img);
    accs.lock().map_err(|_| poisoned())?.push(acc);
    r
}

/// Writes the mean of the aligned landmarks beside the composite, in the
/// inputs' format (`composite.tem`, `.pts` or `.csv`).
fn write_mean_landmarks(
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
    let face = Face {
        image: Some(PathBuf::from(&name)),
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
