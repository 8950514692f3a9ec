//! The benchmark harness behind `facenorm bench` and `cargo bench`: JPEG
//! decoding, similarity / affine / thin-plate / Gaussian warps and the full
//! pipeline per mode, on the London faces (1350² JPEG → 1024² canvas), each
//! timed as the median of several runs, with the map error of every
//! non-affine warp measured against the exact per-pixel map
//! ([`map_error`]). The maps are the ones the pipeline fits
//! ([`pipeline::align_face`]): template `ibug68` on the dlib 68-point CSV,
//! `frl189` on the `.tem` files, anchors closer than 0.5 px merged.
//!
//! [`run`] measures, [`Report::table`] prints the table of BENCHMARKS.md,
//! [`Report::ratios`] the ratios the speed targets name (issue #5). OpenCV
//! and scikit-image numbers come from `bench/compare.py`, whose JSON output
//! [`read_reference`] loads so that the ratios against OpenCV are printed
//! side by side.

use crate::error::{Error, Result};
use crate::landmarks::{self, Face, ReadOptions};
use crate::pipeline::{self, image_io, AlignConfig, Job, TemplateSpec};
use crate::transform::{Kernel, Model, PerAnchor, RbfParams, Transform, Units};
use crate::warp::{self, map_error, Direction, WarpOptions};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// The London set: `NNN_03.jpg` + `.tem` files and `dlib68_wide.csv`.
    pub faces: PathBuf,
    /// Output canvas side, px.
    pub size: u32,
    /// Timed runs per row (the median is reported).
    pub runs: usize,
    /// Faces in the pipeline rows (`None`: all).
    pub images: Option<usize>,
    /// Measure the pipeline rows (decode-only and `pipeline::run` per mode).
    pub pipeline: bool,
    /// Measure the map error of each non-affine warp (slow: the exact map
    /// at every pixel).
    pub map_error: bool,
    /// JSON written by `bench/compare.py` (OpenCV / scikit-image timings).
    pub reference: Option<PathBuf>,
    /// Measure only the rows whose key starts with one of these (all when empty).
    pub only: Vec<String>,
}

impl Options {
    fn wants(&self, key: &str) -> bool {
        self.only.is_empty() || self.only.iter().any(|p| key.starts_with(p.as_str()))
    }

    /// Whether any wanted row lies in the group `group` (`--only
    /// pipeline.tps189` wants the pipeline group, and with it the
    /// decode-only row that its ratios divide by).
    fn wants_group(&self, group: &str) -> bool {
        self.wants(group) || self.only.iter().any(|p| p.starts_with(group))
    }
}

impl Options {
    /// The full benchmark: 1024² canvas, median of 7 runs, all faces.
    pub fn full(faces: PathBuf) -> Options {
        Options {
            faces,
            size: 1024,
            runs: 7,
            images: None,
            pipeline: true,
            map_error: true,
            reference: None,
            only: Vec::new(),
        }
    }

    /// A smoke run: one timed run per row, 4 faces, 256² canvas.
    pub fn quick(faces: PathBuf) -> Options {
        Options {
            faces,
            size: 256,
            runs: 1,
            images: Some(4),
            pipeline: true,
            map_error: true,
            reference: None,
            only: Vec::new(),
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Short key (`decode`, `warp.similarity`, `pipeline.tps68`, ...).
    pub key: String,
    /// What was timed, in words.
    pub what: String,
    /// Median time per image, ms.
    pub median_ms: f64,
    /// Fastest and slowest run, ms per image.
    pub min_ms: f64,
    /// Slowest run, ms per image.
    pub max_ms: f64,
    /// Timed runs.
    pub runs: usize,
    /// Largest distance between the fast and the exact map over every
    /// output pixel, source px (`Some(0.0)` for exact affine maps, `None`
    /// when not measured).
    pub map_error: Option<f64>,
    /// Anchors of the radial map (after merging), if any.
    pub anchors: Option<usize>,
}

/// A ratio that a speed target names.
#[derive(Debug, Clone, PartialEq)]
pub struct Ratio {
    /// The ratio in words, e.g. `tps 68 / similarity warp`.
    pub what: String,
    /// Its value.
    pub value: f64,
    /// The target, e.g. `≤ 2`.
    pub target: String,
    /// Whether the target is met.
    pub met: bool,
}

/// Everything measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Rows in table order.
    pub rows: Vec<Row>,
    /// Worker threads (rayon).
    pub threads: usize,
    /// Faces in the pipeline rows.
    pub images: usize,
    /// Canvas side, px.
    pub size: u32,
    /// Reference timings (ms per image) from `bench/compare.py`, by key.
    pub reference: BTreeMap<String, f64>,
}

/// Runs `f` once untimed (warm-up) and then `runs` times; returns the
/// median, min and max in ms divided by `per` (items per run).
pub fn time_ms(runs: usize, per: usize, mut f: impl FnMut() -> Result<()>) -> Result<[f64; 3]> {
    f()?;
    let mut t = Vec::with_capacity(runs.max(1));
    for _ in 0..runs.max(1) {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64() * 1e3 / per.max(1) as f64);
    }
    Ok(median_min_max(&mut t))
}

/// A timed task: one run of what a row measures.
type Task<'a> = Box<dyn FnMut() -> Result<()> + 'a>;

/// Runs the tasks round-robin, one warm-up round and then `runs` timed
/// rounds, so that every row sees the same machine load (this machine is
/// shared); sets each row's median, min and max, per `per[i]` items.
fn round_robin(runs: usize, tasks: &mut [(Row, Task<'_>, usize)]) -> Result<()> {
    let mut t: Vec<Vec<f64>> = vec![Vec::with_capacity(runs); tasks.len()];
    for round in 0..=runs.max(1) {
        for (k, (_, f, per)) in tasks.iter_mut().enumerate() {
            let s = Instant::now();
            f()?;
            if round > 0 {
                t[k].push(s.elapsed().as_secs_f64() * 1e3 / (*per).max(1) as f64);
            }
        }
    }
    for ((r, _, _), mut v) in tasks.iter_mut().zip(t) {
        [r.median_ms, r.min_ms, r.max_ms] = median_min_max(&mut v);
        r.runs = v.len();
    }
    Ok(())
}

/// Median (mean of the middle two for an even count), min and max of `t`;
/// zeros for an empty slice.
pub fn median_min_max(t: &mut [f64]) -> [f64; 3] {
    if t.is_empty() {
        return [0.0; 3];
    }
    t.sort_by(f64::total_cmp);
    let n = t.len();
    let med = if n % 2 == 1 {
        t[n / 2]
    } else {
        0.5 * (t[n / 2 - 1] + t[n / 2])
    };
    [med, t[0], t[n - 1]]
}

/// A pipeline mode: model, template and landmark input.
struct Mode {
    key: &'static str,
    what: &'static str,
    model: Model,
    template: &'static str,
    /// Landmarks relative to the faces folder (`""`: the folder itself).
    landmarks: &'static str,
}

fn rbf(kernel: Kernel, sigma: f64) -> Model {
    Model::Rbf(RbfParams {
        kernel,
        sigma: PerAnchor::Global(sigma),
        lambda: PerAnchor::Global(0.0),
        units: Units::Normalized { w: 1.0, h: 1.0 },
    })
}

fn modes() -> Vec<Mode> {
    vec![
        Mode {
            key: "similarity",
            what: "similarity (ibug68, dlib 68)",
            model: Model::Similarity,
            template: "ibug68",
            landmarks: "dlib68_wide.csv",
        },
        Mode {
            key: "affine",
            what: "affine (ibug68, dlib 68)",
            model: Model::Affine,
            template: "ibug68",
            landmarks: "dlib68_wide.csv",
        },
        Mode {
            key: "tps68",
            what: "thin-plate, 68 anchors (ibug68)",
            model: rbf(Kernel::ThinPlate, 0.1),
            template: "ibug68",
            landmarks: "dlib68_wide.csv",
        },
        Mode {
            key: "tps189",
            what: "thin-plate, 189 points (frl189, .tem)",
            model: rbf(Kernel::ThinPlate, 0.1),
            template: "frl189",
            landmarks: "",
        },
        Mode {
            key: "gauss68",
            what: "Gaussian σ = 0.05, 68 anchors (ibug68)",
            model: rbf(Kernel::Gaussian, 0.05),
            template: "ibug68",
            landmarks: "dlib68_wide.csv",
        },
    ]
}

fn landmark_path(faces: &Path, m: &Mode) -> PathBuf {
    if m.landmarks.is_empty() {
        faces.to_path_buf()
    } else {
        faces.join(m.landmarks)
    }
}

/// The faces of a mode's landmark input, sorted by name.
fn read_faces(faces: &Path, m: &Mode) -> Result<Vec<Face>> {
    let set = landmarks::read_path(
        &landmark_path(faces, m),
        &ReadOptions {
            images_dir: None,
            check_images: true,
        },
    )?;
    let mut f = set.faces;
    f.sort_by(|a, b| a.name.cmp(&b.name));
    if f.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no faces with images",
            landmark_path(faces, m).display()
        )));
    }
    Ok(f)
}

/// The backward map the pipeline fits for `face` in mode `m` on a
/// `size²` canvas.
pub fn pipeline_map(
    face: &Face,
    all: &[Face],
    template: &TemplateSpec,
    model: &Model,
    size: u32,
) -> Result<Transform> {
    let t = pipeline::resolve_template(template, Some((size, size)), all)?;
    let cfg = AlignConfig {
        model: pipeline::on_canvas(model, t.width as f64, t.height as f64),
        selection: t.selection("all")?,
        merge_distance: 0.5,
        direction: Direction::Backward,
    };
    Ok(pipeline::align_face(&face.shape, &t, &cfg)?.map)
}

fn anchors(t: &Transform) -> Option<usize> {
    match t {
        Transform::Rbf(r) => Some(r.centres.len()),
        Transform::Compose(v) => v.iter().filter_map(anchors).max(),
        _ => None,
    }
}

fn row(key: &str, what: String, t: [f64; 3], runs: usize) -> Row {
    Row {
        key: key.to_string(),
        what,
        median_ms: t[0],
        min_ms: t[1],
        max_ms: t[2],
        runs,
        map_error: None,
        anchors: None,
    }
}

/// Measures everything `opts` asks for.
pub fn run(opts: &Options) -> Result<Report> {
    let size = opts.size;
    let runs = opts.runs.max(1);
    let wopts = WarpOptions::default();
    let modes = modes();
    let mut rows = Vec::new();

    // The first face (001_03) for the single-image rows.
    let dlib = read_faces(&opts.faces, &modes[0])?;
    let face0 = &dlib[0];
    let path0 = face0
        .image
        .clone()
        .ok_or_else(|| Error::Invalid(format!("{}: no image", face0.name)))?;
    let load = image_io::LoadOptions::default();
    if opts.wants("decode") {
        let t = time_ms(runs, 1, || {
            image_io::load(&path0, &load).map(|(img, _)| image_io::recycle(img))
        })?;
        rows.push(row(
            "decode",
            format!("decode one JPEG ({}, 1 thread)", face0.name),
            t,
            runs,
        ));
    }
    let (img, _) = image_io::load(&path0, &load)?;

    // Maps first, then all warp rows timed round-robin.
    let mut maps = Vec::new();
    for m in &modes {
        let key = format!("warp.{}", m.key);
        if !(opts.wants(&key) || m.key == "similarity" && opts.wants("imageproc")) {
            continue;
        }
        let faces = if m.landmarks.is_empty() {
            read_faces(&opts.faces, m)?
        } else {
            dlib.clone()
        };
        // The first face (001_03); where the pipeline cannot align it on
        // this canvas (its Newton inversion of the landmarks fails), the
        // next face that it can.
        let start = faces
            .iter()
            .position(|f| f.name.contains(face0.name.trim_end_matches(".jpg")))
            .unwrap_or(0);
        let mut fitted = None;
        for f in faces[start..].iter().chain(&faces[..start]) {
            let spec = TemplateSpec::Builtin(m.template.to_string());
            match pipeline_map(f, &faces, &spec, &m.model, size) {
                Ok(map) => {
                    fitted = Some(map);
                    break;
                }
                Err(e) => eprintln!("note: {key}: {}: {e}; trying the next face", f.name),
            }
        }
        let map = fitted.ok_or_else(|| {
            Error::Invalid(format!("{key}: the pipeline aligns none of the faces"))
        })?;
        if std::env::var_os("FACENORM_BENCH_STATS").is_some() {
            let f = warp::MapField::new(&map, size, size, &wopts)?;
            eprintln!("{key}: {:?}", f.stats());
            // The two halves of a fast warp's map work, timed apart (min
            // of 20): building the field (on the bench's threads), then
            // every row of it on this thread.
            let time = |f: &mut dyn FnMut() -> Result<()>| -> Result<f64> {
                let mut best = f64::INFINITY;
                for _ in 0..20 {
                    let t = Instant::now();
                    f()?;
                    best = best.min(t.elapsed().as_secs_f64() * 1e3);
                }
                Ok(best)
            };
            let build =
                time(&mut || warp::MapField::new(&map, size, size, &wopts).map(|f| f.build_all()))?;
            let (mut xs, mut ys) = (vec![0.0; size as usize], vec![0.0; size as usize]);
            let rows = time(&mut || {
                (0..size).for_each(|y| f.row(y, &mut xs, &mut ys));
                Ok(())
            })?;
            eprintln!("{key}: field build {build:.3} ms, rows {rows:.3} ms (min of 20)");
        }
        maps.push((m, key, map));
    }
    let src_rgb = img.to_rgb8();
    let mut tasks: Vec<(Row, Task<'_>, usize)> = Vec::new();
    for (m, key, map) in &maps {
        if opts.wants(key) {
            let mut r = row(
                key,
                format!("warp {}, {}²→{size}², bilinear", m.what, img.width()),
                [0.0; 3],
                runs,
            );
            r.anchors = anchors(map);
            r.map_error = match map {
                Transform::Affine(_) => Some(0.0),
                _ if opts.map_error => Some(map_error(map, size, size, &wopts)),
                _ => None,
            };
            let img = &img;
            // Into the previous run's canvas, as a caller warping many
            // images would (OpenCV's `warpAffine` gets its output from
            // malloc's free list after the first run): a fresh canvas is
            // zeroed and, its large block handed back to the kernel when
            // freed, faulted in again every run (11% of a similarity warp
            // on Zen 3).
            let mut canvas = None;
            let task: Task<'_> = Box::new(move || {
                let w = warp::Backward::new(img, map, size, size, &wopts)?;
                canvas = Some(w.render_reusing(canvas.take())?);
                Ok(())
            });
            tasks.push((r, task, 1));
        }
        if m.key == "similarity" && opts.wants("imageproc") {
            if let Some((r, task)) = imageproc_task(&src_rgb, map, size)? {
                tasks.push((r, task, 1));
            }
        }
    }
    round_robin(runs, &mut tasks)?;
    rows.extend(tasks.into_iter().map(|(r, _, _)| r));

    let mut images = 0;
    if opts.pipeline && opts.wants_group("pipeline") {
        let n = opts.images.unwrap_or(usize::MAX).min(dlib.len());
        images = n;
        let paths: Vec<PathBuf> = dlib[..n].iter().filter_map(|f| f.image.clone()).collect();
        let tmp = std::env::temp_dir().join(format!("facenorm-bench-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let result = (|| -> Result<Vec<Row>> {
            let paths = &paths;
            let mut tasks: Vec<(Row, Task<'_>, usize)> = vec![(
                row(
                    "pipeline.decode",
                    format!("decode only, {n} JPEGs in parallel"),
                    [0.0; 3],
                    runs,
                ),
                Box::new(move || {
                    paths.par_iter().try_for_each(|p| {
                        image_io::load(p, &load).map(|(img, _)| image_io::recycle(img))
                    })
                }),
                paths.len(),
            )];
            for m in modes
                .iter()
                .filter(|m| opts.wants(&format!("pipeline.{}", m.key)))
            {
                let lm = tmp.join(format!("input-{}.csv", m.key));
                // The first n faces of the mode's input, as a wide CSV with
                // absolute image paths.
                let faces = read_faces(&opts.faces, m)?;
                let sub: Vec<Face> = faces
                    .into_iter()
                    .take(n)
                    .map(|mut f| {
                        if let Some(p) = &f.image {
                            f.name = p.display().to_string();
                        }
                        f
                    })
                    .collect();
                landmarks::write_faces(&lm, &sub, landmarks::Format::CsvWide)?;
                let out = tmp.join(m.key);
                let job = Job {
                    size: Some((size, size)),
                    warp: wopts,
                    load,
                    ..Job::new(
                        lm,
                        TemplateSpec::Builtin(m.template.to_string()),
                        m.model.clone(),
                        out,
                    )
                };
                let key = m.key;
                tasks.push((
                    row(
                        &format!("pipeline.{key}"),
                        format!("pipeline {}: decode + fit + warp + accumulate", m.what),
                        [0.0; 3],
                        runs,
                    ),
                    {
                        let mut warned = false;
                        Box::new(move || {
                            let s = pipeline::run(&job)?;
                            if s.ok == 0 {
                                let why = s
                                    .rows
                                    .first()
                                    .map(|r| r.message.clone())
                                    .unwrap_or_default();
                                return Err(Error::Invalid(format!(
                                    "pipeline {key}: every face failed ({why})"
                                )));
                            }
                            if s.failed > 0 && !warned {
                                // Failed faces stay in the per-image time
                                // (they were read and fitted).
                                eprintln!("note: pipeline {key}: {} of {n} faces failed", s.failed);
                                warned = true;
                            }
                            Ok(())
                        })
                    },
                    n,
                ));
            }
            round_robin(runs, &mut tasks)?;
            Ok(tasks.into_iter().map(|(r, _, _)| r).collect())
        })();
        let _ = std::fs::remove_dir_all(&tmp);
        rows.extend(result?);
    }
    let reference = match &opts.reference {
        Some(p) => read_reference(p)?,
        None => BTreeMap::new(),
    };
    Ok(Report {
        rows,
        threads: rayon::current_num_threads(),
        images,
        size,
        reference,
    })
}

/// imageproc's `warp_into` with the same map (bilinear, 3 channels), for
/// comparison; `None` for a map that is not affine.
fn imageproc_task<'a>(
    src: &'a image::RgbImage,
    map: &Transform,
    size: u32,
) -> Result<Option<(Row, Task<'a>)>> {
    use imageproc::geometric_transformations::{warp_into, Border, Interpolation, Projection};
    let Transform::Affine(a) = map else {
        return Ok(None);
    };
    // imageproc takes the forward map (source → output) and inverts it.
    let m = a.m;
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    if det.abs() < 1e-12 {
        return Ok(None);
    }
    let (ia, ib, ic, id) = (m[1][1] / det, -m[0][1] / det, -m[1][0] / det, m[0][0] / det);
    let tx = -(ia * m[0][2] + ib * m[1][2]);
    let ty = -(ic * m[0][2] + id * m[1][2]);
    let p = Projection::from_matrix([
        ia as f32, ib as f32, tx as f32, ic as f32, id as f32, ty as f32, 0.0, 0.0, 1.0,
    ])
    .ok_or_else(|| Error::Invalid("imageproc refused the projection".into()))?;
    let mut r = row(
        "imageproc.similarity",
        "imageproc warp_into, same similarity map (RGB8 → RGB8)".into(),
        [0.0; 3],
        0,
    );
    r.map_error = Some(0.0);
    // One output for every run, as our warp rows reuse theirs.
    let mut out = image::RgbImage::new(size, size);
    let task: Task<'a> = Box::new(move || {
        warp_into(
            src,
            p,
            Interpolation::Bilinear,
            Border::Constant(image::Rgb([0, 0, 0])),
            &mut out,
        );
        Ok(())
    });
    Ok(Some((r, task)))
}

/// Reads the `{"key": ms, ...}` JSON of `bench/compare.py` (keys such as
/// `opencv.warp_affine`, `opencv.pipeline.similarity`); non-numeric values
/// are skipped.
pub fn read_reference(path: &Path) -> Result<BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::Invalid(format!("{}: not JSON: {e}", path.display())))?;
    let obj = v.as_object().ok_or_else(|| {
        Error::Invalid(format!(
            "{}: expected a JSON object of timings",
            path.display()
        ))
    })?;
    Ok(obj
        .iter()
        .filter_map(|(k, v)| v.as_f64().map(|x| (k.clone(), x)))
        .collect())
}

impl Report {
    /// The row with `key`.
    pub fn get(&self, key: &str) -> Option<&Row> {
        self.rows.iter().find(|r| r.key == key)
    }

    fn ms(&self, key: &str) -> Option<f64> {
        self.get(key).map(|r| r.median_ms)
    }

    /// The ratios the targets of issue #5 name, for the rows measured.
    pub fn ratios(&self) -> Vec<Ratio> {
        let mut v = Vec::new();
        let mut push = |what: String,
                        num: Option<f64>,
                        den: Option<f64>,
                        target: &str,
                        max: f64,
                        at_most: bool| {
            if let (Some(a), Some(b)) = (num, den) {
                if b > 0.0 {
                    let value = a / b;
                    let met = if at_most { value <= max } else { value >= max };
                    v.push(Ratio {
                        what,
                        value,
                        target: target.to_string(),
                        met,
                    });
                }
            }
        };
        let sim = self.ms("warp.similarity");
        for k in ["tps68", "tps189", "gauss68"] {
            push(
                format!("warp {k} / warp similarity"),
                self.ms(&format!("warp.{k}")),
                sim,
                "≤ 2",
                2.0,
                true,
            );
        }
        push(
            "warp affine / OpenCV warpAffine".into(),
            self.ms("warp.affine"),
            self.reference.get("opencv.warp_affine").copied(),
            "≤ 1",
            1.0,
            true,
        );
        push(
            "imageproc warp / our similarity warp".into(),
            self.ms("imageproc.similarity"),
            sim,
            "(for comparison)",
            0.0,
            false,
        );
        let dec = self.ms("pipeline.decode");
        for m in ["similarity", "affine", "tps68", "tps189", "gauss68"] {
            push(
                format!("pipeline {m} / decode only"),
                self.ms(&format!("pipeline.{m}")),
                dec,
                "≤ 1.25",
                1.25,
                true,
            );
        }
        push(
            "OpenCV pipeline similarity / ours".into(),
            self.reference.get("opencv.pipeline.similarity").copied(),
            self.ms("pipeline.similarity"),
            "≥ 2",
            2.0,
            false,
        );
        for k in ["tps68", "tps189"] {
            push(
                format!("OpenCV pipeline tps / ours ({k})"),
                self.reference.get("opencv.pipeline.tps").copied(),
                self.ms(&format!("pipeline.{k}")),
                "≥ 30",
                30.0,
                false,
            );
        }
        v
    }

    /// The table and the ratios as Markdown.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{} threads, {}² canvas, pipeline rows over {} faces, {} kernels; times are ms per image, median of the runs\n\n",
            self.threads,
            self.size,
            self.images,
            crate::simd::level().name()
        );
        s += "| what | median ms | min–max ms | runs | anchors | max map error px |\n|---|---:|---:|---:|---:|---:|\n";
        for r in &self.rows {
            s += &format!(
                "| {} | {:.2} | {:.2}–{:.2} | {} | {} | {} |\n",
                r.what,
                r.median_ms,
                r.min_ms,
                r.max_ms,
                r.runs,
                r.anchors.map(|a| a.to_string()).unwrap_or_default(),
                r.map_error
                    .map(|e| if e == 0.0 {
                        "0 (exact)".to_string()
                    } else {
                        format!("{e:.4}")
                    })
                    .unwrap_or_default()
            );
        }
        for (k, ms) in &self.reference {
            s += &format!("| reference: {k} | {ms:.2} | | | | |\n");
        }
        s += "\n| ratio | value | target | met |\n|---|---:|---|---|\n";
        for r in self.ratios() {
            s += &format!(
                "| {} | {:.2} | {} | {} |\n",
                r.what,
                r.value,
                r.target,
                if r.target.starts_with('(') {
                    ""
                } else if r.met {
                    "yes"
                } else {
                    "**no**"
                }
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median_min_max(&mut [3.0, 1.0, 2.0]), [2.0, 1.0, 3.0]);
        assert_eq!(median_min_max(&mut [4.0, 1.0, 2.0, 3.0]), [2.5, 1.0, 4.0]);
        assert_eq!(median_min_max(&mut []), [0.0; 3]);
    }

    #[test]
    fn only_picks_rows_and_their_groups() {
        let mut o = Options::full(PathBuf::from("faces"));
        assert!(o.wants("pipeline.tps189") && o.wants_group("pipeline"));
        o.only = vec!["pipeline.tps189".into(), "warp.tps".into()];
        assert!(o.wants("pipeline.tps189") && !o.wants("pipeline.tps68"));
        assert!(o.wants("warp.tps68") && o.wants("warp.tps189") && !o.wants("warp.similarity"));
        assert!(o.wants_group("pipeline") && o.wants_group("warp"));
        assert!(!o.wants_group("decode") && !o.wants("decode"));
        o.only = vec!["pipeline".into()];
        assert!(o.wants_group("pipeline") && o.wants("pipeline.similarity"));
    }

    #[test]
    fn ratios_compare_against_targets() {
        let mk = |key: &str, ms: f64| Row {
            key: key.into(),
            what: key.into(),
            median_ms: ms,
            min_ms: ms,
            max_ms: ms,
            runs: 5,
            map_error: None,
            anchors: None,
        };
        let mut reference = BTreeMap::new();
        reference.insert("opencv.warp_affine".to_string(), 3.3);
        let r = Report {
            rows: vec![
                mk("warp.similarity", 4.0),
                mk("warp.tps68", 7.0),
                mk("warp.affine", 4.0),
            ],
            threads: 2,
            images: 0,
            size: 1024,
            reference,
        };
        let v = r.ratios();
        let tps = v.iter().find(|x| x.what.contains("tps68")).unwrap();
        assert!((tps.value - 1.75).abs() < 1e-12 && tps.met);
        let cv = v.iter().find(|x| x.what.contains("warpAffine")).unwrap();
        assert!(!cv.met && (cv.value - 4.0 / 3.3).abs() < 1e-12);
        assert!(r
            .table()
            .contains("| warp tps68 / warp similarity | 1.75 | ≤ 2 | yes |"));
    }
}
