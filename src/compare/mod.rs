//! Comparison of alignment modes: held-out landmark error, composite sharpness, landmark spread, warp smoothness, and the HTML report.
//!
//! [`run`] works in two passes over a set of faces:
//! 1. **Held-out error** (landmarks only): for every mode, fit on a subset
//!    of the points and measure the rms distance (canvas px) of the other
//!    points, carried into the template frame, to the template. The subsets
//!    are a named split (`eyes-mouth` → the rest) or k folds over the
//!    points. All modes are scored on the same held-out points: points of a
//!    mode's own set (`similarity:eyes`) are never held out, and with a split
//!    they must lie inside the split's set.
//! 2. **Images**: each image is decoded once and, per mode, aligned on the
//!    mode's own point set (or `--points`), warped onto the canvas and added
//!    to that mode's composite; the fit and warp are timed, the map's
//!    bending energy and folded area measured, and the carried landmarks
//!    kept for the spread. The worst images of pass 1 get thumbnails.
//!
//! Then the composites' sharpness is measured inside the convex hull of the
//! template, and [`report`] writes `summary.csv`, `per_image.csv`, the
//! composites, plots and `index.html`.

pub mod align;
pub mod measures;
pub mod modes;
pub mod report;
pub mod thumbs;

pub use modes::{default_modes, parse_mode, parse_modes, Mode, DEFAULT_MODES};

use crate::composite::{Background, Pool};
use crate::error::{Error, Result};
use crate::landmarks::{self, Face, ReadOptions, Shape};
use crate::pipeline::{self, image_io, on_canvas, LoadOptions, TemplateSpec};
use crate::template::{Item, Selection, Template};
use crate::transform::Affine2;
use crate::transform::Model;
use crate::warp::{self, WarpOptions};
use rayon::prelude::*;
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::Instant;

/// How the held-out points are chosen.
#[derive(Debug, Clone, PartialEq)]
pub enum HeldOut {
    /// Fit on a named point set (or selection) of the template; hold out
    /// every landmark it does not use.
    Split(String),
    /// Deal the landmarks (those no mode fixes) into `k` folds by index
    /// (`i mod k`); fit on the rest, hold out each fold in turn.
    Folds(usize),
}

/// Everything a comparison needs.
#[derive(Debug, Clone)]
pub struct CompareJob {
    /// A landmark file (CSV, `.tem`, `.pts`) or a folder to walk.
    pub landmarks: PathBuf,
    /// Folder the CSV's image paths are relative to.
    pub images: Option<PathBuf>,
    /// The template.
    pub template: TemplateSpec,
    /// Output canvas; default the template's own.
    pub size: Option<(u32, u32)>,
    /// The point set of modes that name none (`all`, `eyes`, ...).
    pub points: String,
    /// The modes to compare; `None` for [`default_modes`] (fitted to the
    /// template's point sets).
    pub modes: Option<Vec<Mode>>,
    /// The held-out scheme.
    pub held_out: HeldOut,
    /// Sampling and fast-map error bound of the warps.
    pub warp: WarpOptions,
    /// Merge distance for coincident radial-basis anchors, canvas px.
    pub merge_distance: f64,
    /// Background of uncovered composite pixels.
    pub background: Background,
    /// Decoding options.
    pub load: LoadOptions,
    /// Output folder.
    pub out: PathBuf,
    /// Thumbnails per mode of the images with the worst held-out error.
    pub worst: usize,
    /// Thumbnail width, px.
    pub thumb_width: u32,
    /// Node spacing (canvas px) of the smoothness measures.
    pub smooth_step: f64,
    /// Draw a progress bar.
    pub progress: bool,
}

/// The measures of one image under one mode.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageRow {
    /// The face's name.
    pub image: String,
    /// Index into the job's modes.
    pub mode: usize,
    /// Empty when everything was measured, else what failed.
    pub error: String,
    /// rms distance of the held-out points to the template, canvas px.
    pub heldout_rms: Option<f64>,
    /// Number of held-out points measured.
    pub heldout_points: usize,
    /// The fold whose held-out error was largest (0 for a split).
    pub worst_fold: usize,
    /// Held-out landmarks left out because the map folds over them (no preimage found).
    pub heldout_lost: usize,
    /// Landmarks of the composite alignment that could not be carried (left out of the spread).
    pub carry_lost: usize,
    /// rms residual of the mode's alignment points (composite alignment), px.
    pub align_rms: Option<f64>,
    /// rms distance of all carried points to the template (composite alignment), px.
    pub all_rms: Option<f64>,
    /// Bending energy of the composite alignment's map (see [`measures::smoothness`]).
    pub bending: Option<f64>,
    /// Folded fraction of the canvas under that map.
    pub folded: Option<f64>,
    /// Wall time of fitting, carrying the landmarks and warping, ms.
    pub time_ms: Option<f64>,
}

impl ImageRow {
    /// The row of `image` under mode `mode` with nothing measured yet, and
    /// `error` (empty: none).
    pub fn unmeasured(image: String, mode: usize, error: String) -> Self {
        ImageRow {
            image,
            mode,
            error,
            heldout_rms: None,
            heldout_points: 0,
            worst_fold: 0,
            heldout_lost: 0,
            carry_lost: 0,
            align_rms: None,
            all_rms: None,
            bending: None,
            folded: None,
            time_ms: None,
        }
    }
}

/// The summary of one mode.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeSummary {
    /// The mode.
    pub mode: Mode,
    /// Images with every measure.
    pub ok: usize,
    /// Inputs where something failed, the [`unread`](Self::unread) ones included.
    pub failed: usize,
    /// Of `failed`, the inputs that could not be read at all (the same for
    /// every mode; they do not count against the mode's ranking).
    pub unread: usize,
    /// Mean per-image held-out rms, px.
    pub heldout_mean: f64,
    /// Median per-image held-out rms, px.
    pub heldout_median: f64,
    /// Sharpness of the composite inside the template's hull.
    pub sharpness: measures::Sharpness,
    /// Mean over landmarks of the per-landmark spread, px.
    pub spread_mean: f64,
    /// Per-landmark spread (template scheme), px.
    pub spread: Vec<f64>,
    /// Mean bending energy.
    pub bending_mean: f64,
    /// Mean folded fraction.
    pub folded_mean: f64,
    /// Mean time per image, ms.
    pub time_ms_mean: f64,
    /// The composite file.
    pub composite: PathBuf,
}

/// A thumbnail of one of the worst images of a mode.
#[derive(Debug, Clone, PartialEq)]
pub struct Thumb {
    /// Mode index.
    pub mode: usize,
    /// Face name.
    pub image: String,
    /// Its held-out rms, px.
    pub heldout_rms: f64,
    /// The fold shown.
    pub fold: usize,
    /// The PNG file.
    pub path: PathBuf,
}

/// An input skipped while reading the landmarks (bad coordinates, no image
/// beside its landmark file, another point count, ...): a failed input that
/// no mode saw.
#[derive(Debug, Clone, PartialEq)]
pub struct Unread {
    /// The face's name, else its image, else its place in the file.
    pub name: String,
    /// Why it could not be read.
    pub error: String,
}

/// The outcome of a comparison.
#[derive(Debug, Clone)]
pub struct CompareSummary {
    /// One per mode, in the job's order.
    pub modes: Vec<ModeSummary>,
    /// One per image read and mode (image-major).
    pub rows: Vec<ImageRow>,
    /// Faces read.
    pub faces: usize,
    /// Inputs that could not be read, in input order: failed in every mode.
    pub unread: Vec<Unread>,
    /// The template on the canvas.
    pub template: Template,
    /// The held-out points of each fold (template indices).
    pub folds: Vec<Vec<usize>>,
    /// Thumbnails written.
    pub thumbs: Vec<Thumb>,
    /// Files written.
    pub written: Vec<PathBuf>,
    /// Notes (rows skipped on purpose while reading, failed thumbnails,
    /// lost landmarks).
    pub notes: Vec<String>,
}

/// The entries of `set` that could not be read, named as `run` names them
/// in its report: by face name, else image, else place in the file (a
/// repeated header line has no name).
fn unread(set: &landmarks::LandmarkSet) -> Vec<Unread> {
    set.skipped
        .iter()
        .map(|s| Unread {
            name: s.label(),
            error: s.reason(),
        })
        .collect()
}

/// The held-out plan: per fold the held-out points and each mode's training selection.
struct Plan {
    held: Vec<Vec<usize>>,
    /// `training[fold][mode]`, `None` where the mode has no point left.
    training: Vec<Vec<Option<Selection>>>,
}

fn indices(sel: &Selection) -> BTreeSet<usize> {
    sel.items.iter().flat_map(|i| i.0.iter().copied()).collect()
}

/// The fewest points a map of `model` is fitted to: 2 for a similarity,
/// 3 for the others (an affine part).
fn min_points(model: &Model) -> usize {
    if matches!(model, Model::Similarity) {
        2
    } else {
        3
    }
}

fn plan(
    job: &CompareJob,
    modes: &[Mode],
    template: &Template,
    own: &[Option<Selection>],
    default: &Selection,
) -> Result<Plan> {
    let n = template.shape.len();
    let fixed: BTreeSet<usize> = own.iter().flatten().flat_map(indices).collect();
    match &job.held_out {
        HeldOut::Split(name) => {
            let s = template.selection(name)?;
            let used = indices(&s);
            for (m, o) in modes.iter().zip(own) {
                if let Some(o) = o {
                    if let Some(i) = indices(o).difference(&used).next() {
                        return Err(Error::Invalid(format!(
                            "mode '{}' aligns on landmark {i}, which the split '{name}' holds out; give the mode points inside the split",
                            m.label
                        )));
                    }
                }
            }
            // Modes without points of their own fit on the split: one too
            // small for them would fail every face, each with its own error.
            let short: Vec<&str> = modes
                .iter()
                .zip(own)
                .filter(|(m, o)| o.is_none() && s.items.len() < min_points(&m.model))
                .map(|(m, _)| m.label.as_str())
                .collect();
            if !short.is_empty() {
                return Err(Error::Invalid(format!(
                    "--split {name} gives {} point(s) to fit on, too few for mode(s) {} (similarity needs 2, the others 3): every face would fail there; choose a larger split (eyes-mouth, say) or use --folds",
                    s.items.len(),
                    short.join(", ")
                )));
            }
            let held: Vec<usize> = (0..n).filter(|i| !used.contains(i)).collect();
            if held.is_empty() {
                return Err(Error::Invalid(format!(
                    "the split '{name}' uses every landmark; nothing is held out"
                )));
            }
            let tr = own
                .iter()
                .map(|o| Some(o.clone().unwrap_or_else(|| s.clone())))
                .collect();
            Ok(Plan {
                held: vec![held],
                training: vec![tr],
            })
        }
        HeldOut::Folds(k) => {
            let cand: Vec<usize> = (0..n).filter(|i| !fixed.contains(i)).collect();
            if *k < 2 || *k > cand.len() {
                return Err(Error::Invalid(format!(
                    "--folds {k}: need 2 to {} folds ({} landmarks are not fixed by a mode's own point set)",
                    cand.len(),
                    cand.len()
                )));
            }
            let mut held = vec![Vec::new(); *k];
            for (j, &i) in cand.iter().enumerate() {
                held[j % k].push(i);
            }
            let training = held
                .iter()
                .map(|h| {
                    let hs: BTreeSet<usize> = h.iter().copied().collect();
                    own.iter()
                        .map(|o| match o {
                            Some(o) => Some(o.clone()),
                            None => {
                                let items: Vec<Item> = default
                                    .items
                                    .iter()
                                    .filter(|it| it.0.iter().all(|i| !hs.contains(i)))
                                    .cloned()
                                    .collect();
                                (!items.is_empty()).then_some(Selection { items })
                            }
                        })
                        .collect()
                })
                .collect();
            Ok(Plan { held, training })
        }
    }
}

/// Held-out squared error sum over the carried points of `held`, their
/// count, and the count of points that could not be carried.
fn heldout_fit(
    face: &Shape,
    template: &Template,
    model: &Model,
    sel: &Selection,
    merge: f64,
    held: &[usize],
) -> Result<(f64, usize, usize)> {
    let f = align::fit(face, template, model, sel, merge)?;
    let (c, bad) = f.carry(template, held);
    let s = c
        .iter()
        .zip(held)
        .map(|(p, &i)| (p - template.shape.points[i]).norm_squared())
        .filter(|d| d.is_finite())
        .sum();
    Ok((s, held.len() - bad, bad))
}

/// Runs a comparison (see the module documentation) and writes its report.
pub fn run(job: &CompareJob) -> Result<CompareSummary> {
    if job.modes.as_ref().is_some_and(|m| m.is_empty()) {
        return Err(Error::Invalid("no modes to compare".into()));
    }
    if !(job.smooth_step >= 1.0 && job.smooth_step.is_finite()) {
        return Err(Error::Invalid(format!(
            "smoothness step {} must be ≥ 1 px",
            job.smooth_step
        )));
    }
    let read = ReadOptions {
        images_dir: job.images.clone(),
        check_images: true,
    };
    let set = landmarks::read_path(&job.landmarks, &read)?;
    let mut unread = unread(&set);
    if set.faces.is_empty() {
        // A data failure (exit 1), not a usage error; say why the entries
        // there were failed.
        let why = match unread.first() {
            Some(u) => format!(
                " ({} could not be read; first: {}: {})",
                unread.len(),
                u.name,
                u.error
            ),
            None => String::new(),
        };
        return Err(Error::parse(
            crate::Location::file(&job.landmarks),
            format!("no readable faces{why}"),
        ));
    }
    let template = pipeline::resolve_template(&job.template, job.size, &set.faces)?;
    let mut early_notes = Vec::new();
    let resolved;
    let job = match &job.modes {
        Some(_) => job,
        None => {
            let has_eyes = template.sets.iter().any(|(n, _)| n == "eyes");
            let (modes, note) = default_modes(has_eyes);
            early_notes.extend(note);
            resolved = CompareJob {
                modes: Some(modes),
                ..job.clone()
            };
            &resolved
        }
    };
    let job_modes: &[Mode] = job.modes.as_deref().unwrap_or_default();
    let (w, h) = (template.width, template.height);
    let default_sel = template.selection(&job.points)?;
    let own: Vec<Option<Selection>> = job_modes
        .iter()
        .map(|m| {
            m.points
                .as_deref()
                .map(|p| template.selection(p))
                .transpose()
        })
        .collect::<Result<_>>()?;
    let plan = plan(job, job_modes, &template, &own, &default_sel)?;
    let models: Vec<Model> = job_modes
        .iter()
        .map(|m| on_canvas(&m.model, w as f64, h as f64))
        .collect();
    let nm = job_modes.len();
    let faces = &set.faces;

    // Pass 1: held-out error, landmarks only.
    type Held = std::result::Result<(f64, usize, usize, usize), String>;
    let held: Vec<Vec<Held>> = faces
        .par_iter()
        .map(|face| {
            (0..nm)
                .map(|m| {
                    let (mut s, mut n, mut worst, mut worst_e, mut lost) = (0.0, 0, 0, -1.0, 0);
                    for (f, hset) in plan.held.iter().enumerate() {
                        let sel = plan.training[f][m].clone().ok_or_else(|| {
                            format!(
                                "fold {f} leaves mode '{}' no alignment point",
                                job_modes[m].label
                            )
                        })?;
                        let (fs, fnn, fbad) = heldout_fit(
                            &face.shape,
                            &template,
                            &models[m],
                            &sel,
                            job.merge_distance,
                            hset,
                        )
                        .map_err(|e| format!("held-out fit (fold {f}): {e}"))?;
                        let e = (fs / fnn.max(1) as f64).sqrt();
                        if e > worst_e {
                            (worst, worst_e) = (f, e);
                        }
                        s += fs;
                        n += fnn;
                        lost += fbad;
                    }
                    if n == 0 {
                        return Err(
                            "no held-out landmark could be carried into the template frame"
                                .to_string(),
                        );
                    }
                    Ok(((s / n as f64).sqrt(), n, worst, lost))
                })
                .collect()
        })
        .collect();

    // The worst images per mode get thumbnails.
    let mut want: Vec<Vec<usize>> = vec![Vec::new(); faces.len()];
    for m in 0..nm {
        let mut order: Vec<(f64, usize)> = held
            .iter()
            .enumerate()
            .filter_map(|(i, r)| r[m].as_ref().ok().map(|v| (v.0, i)))
            .collect();
        order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        for &(_, i) in order.iter().take(job.worst) {
            want[i].push(m);
        }
    }

    // Pass 2: images.
    let pools = (0..nm)
        .map(|_| Pool::new(w, h, 3))
        .collect::<Result<Vec<Pool>>>()?;
    let thumbs_dir = job.out.join("thumbs");
    let pb = pipeline::progress::bar(faces.len() as u64, job.progress, "comparing");
    /// Per mode, the face's measures; its thumbnails; or, for an image
    /// that cannot be decoded, why (an input that cannot be read).
    type PassOut = (
        Vec<std::result::Result<Per, String>>,
        Vec<std::result::Result<Thumb, String>>,
        Option<String>,
    );
    struct Per {
        lost: usize,
        carried: Option<Shape>,
        align_rms: f64,
        all_rms: f64,
        bending: f64,
        folded: f64,
        time_ms: f64,
    }
    let done: Vec<PassOut> = faces
        .par_iter()
        .enumerate()
        .map(|(fi, face)| {
            let r = image_pass(
                job,
                face,
                &template,
                &models,
                &plan,
                &own,
                &default_sel,
                &held[fi],
                &want[fi],
                &pools,
                &thumbs_dir,
            );
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();

    #[allow(clippy::too_many_arguments)]
    fn image_pass(
        job: &CompareJob,
        face: &Face,
        template: &Template,
        models: &[Model],
        plan: &Plan,
        own: &[Option<Selection>],
        default_sel: &Selection,
        held: &[Held],
        want: &[usize],
        pools: &[Pool],
        thumbs_dir: &std::path::Path,
    ) -> PassOut {
        let job_modes = job.modes.as_deref().unwrap_or_default();
        let nm = job_modes.len();
        let (w, h) = (template.width, template.height);
        let img = match face
            .image
            .as_ref()
            .ok_or_else(|| Error::Invalid(format!("{}: no image for this face", face.source)))
            .and_then(|p| image_io::load(p, &job.load))
        {
            Ok((img, _)) => img,
            Err(e) => return (Vec::new(), Vec::new(), Some(e.to_string())),
        };
        // The face's scale against the template, so bending energies are in canvas units.
        let scale = template
            .to_scheme(&face.shape)
            .ok()
            .and_then(|s| Affine2::fit_similarity(&template.shape.points, &s.points).ok())
            .map(|a| a.scale())
            .unwrap_or(1.0);
        let every: Vec<usize> = (0..template.shape.len()).collect();
        let mut per = Vec::with_capacity(nm);
        for m in 0..nm {
            let sel = own[m].clone().unwrap_or_else(|| default_sel.clone());
            let r = (|| -> Result<Per> {
                let t0 = Instant::now();
                let f = align::fit(&face.shape, template, &models[m], &sel, job.merge_distance)?;
                let (pts, lost) = f.carry(template, &every);
                let carried = Shape::new(pts);
                let out = warp::warp_backward(&img, &f.map, w, h, &job.warp)?;
                let time_ms = t0.elapsed().as_secs_f64() * 1e3;
                pools[m].add(&out)?;
                let sm = measures::smoothness(&f.map, w, h, job.smooth_step, scale);
                let tsel = sel.apply(&template.shape)?;
                let csel = sel.apply(&carried)?;
                Ok(Per {
                    lost,
                    align_rms: measures::rms(&csel, &tsel),
                    all_rms: measures::rms(&carried.points, &template.shape.points),
                    carried: Some(carried),
                    bending: sm.bending,
                    folded: sm.folded,
                    time_ms,
                })
            })();
            per.push(r.map_err(|e| e.to_string()));
        }
        let mut thumbs = Vec::new();
        for &m in want {
            let Ok((rms, _, fold, _)) = held[m] else {
                continue;
            };
            let r = (|| -> Result<Thumb> {
                let sel = plan.training[fold][m]
                    .clone()
                    .ok_or_else(|| Error::Invalid("no training points".into()))?;
                let f = align::fit(&face.shape, template, &models[m], &sel, job.merge_distance)?;
                let (c, _) = f.carry(template, &plan.held[fold]);
                let pairs: Vec<_> = plan.held[fold]
                    .iter()
                    .zip(&c)
                    .map(|(&i, &p)| (template.shape.points[i], p))
                    .collect();
                let t = thumbs::thumbnail(
                    &img,
                    &f.map,
                    w,
                    h,
                    face_box(template),
                    job.thumb_width,
                    &pairs,
                    &job.warp,
                )?;
                let path = thumbs_dir
                    .join(job_modes[m].slug())
                    .join(pipeline::output_stem(&face.name))
                    .with_extension("png");
                image_io::save(&path, &image::DynamicImage::ImageRgb8(t), 92)?;
                Ok(Thumb {
                    mode: m,
                    image: face.name.clone(),
                    heldout_rms: rms,
                    fold,
                    path,
                })
            })();
            thumbs.push(
                r.map_err(|e| format!("thumbnail of {} ({}): {e}", face.name, job_modes[m].label)),
            );
        }
        (per, thumbs, None)
    }

    // Collect rows.
    // Entries skipped while reading are failed inputs (`unread`), not notes.
    let mut notes: Vec<String> = set.notes.clone();
    notes.append(&mut early_notes);
    let mut rows = Vec::with_capacity(faces.len() * nm);
    let mut carried: Vec<Vec<Shape>> = vec![Vec::new(); nm];
    let mut thumbs_out = Vec::new();
    let mut read = faces.len();
    for ((face, hrow), (per, th, unreadable)) in faces.iter().zip(&held).zip(done) {
        if let Some(error) = unreadable {
            // An image that cannot be decoded fails in every mode alike, as
            // a missing one does: not measured, not counted in any mean.
            unread.push(Unread {
                name: face.name.clone(),
                error,
            });
            read -= 1;
            continue;
        }
        for (m, p) in per.into_iter().enumerate() {
            let mut row = ImageRow::unmeasured(face.name.clone(), m, String::new());
            let mut errs = Vec::new();
            match &hrow[m] {
                Ok((e, n, f, lost)) => {
                    row.heldout_rms = Some(*e);
                    row.heldout_points = *n;
                    row.worst_fold = *f;
                    row.heldout_lost = *lost;
                }
                Err(e) => errs.push(e.clone()),
            }
            match p {
                Ok(p) => {
                    row.carry_lost = p.lost;
                    row.align_rms = Some(p.align_rms);
                    row.all_rms = Some(p.all_rms);
                    row.bending = Some(p.bending);
                    row.folded = Some(p.folded);
                    row.time_ms = Some(p.time_ms);
                    if let Some(c) = p.carried {
                        carried[m].push(c);
                    }
                }
                Err(e) => errs.push(e),
            }
            row.error = errs.join("; ");
            rows.push(row);
        }
        for t in th {
            match t {
                Ok(t) => thumbs_out.push(t),
                Err(e) => notes.push(e),
            }
        }
    }
    for (m, mode) in job_modes.iter().enumerate() {
        let mr = rows.iter().filter(|r| r.mode == m);
        let (lost, faces_hit) = mr.fold((0, 0), |(l, f), r| {
            let k = r.heldout_lost + r.carry_lost;
            (l + k, f + usize::from(k > 0))
        });
        if lost > 0 {
            notes.push(format!(
                "mode '{}': {lost} landmarks in {faces_hit} faces could not be carried into the template frame (the map folds over them); they are left out of the held-out error and the spread (columns heldout_lost, carry_lost of per_image.csv)",
                mode.label
            ));
        }
    }
    thumbs_out.sort_by(|a, b| {
        a.mode
            .cmp(&b.mode)
            .then(b.heldout_rms.total_cmp(&a.heldout_rms))
    });

    // Composites and their measures.
    let mask = measures::hull_mask(&template.shape.points, w, h);
    let mut written = Vec::new();
    let mut summaries = Vec::with_capacity(nm);
    let mut composites = Vec::with_capacity(nm);
    for (m, pool) in pools.into_iter().enumerate() {
        let total = pool.total()?;
        let img = match total {
            Some(acc) => acc.finish_8bit(job.background),
            None => image::DynamicImage::new_rgb8(w, h),
        };
        let path = job
            .out
            .join("composites")
            .join(format!("{}.png", job_modes[m].slug()));
        image_io::save(&path, &img, 92)?;
        written.push(path.clone());
        let mrows: Vec<&ImageRow> = rows.iter().filter(|r| r.mode == m).collect();
        let col = |f: fn(&ImageRow) -> Option<f64>| -> Vec<f64> {
            mrows.iter().filter_map(|r| f(r)).collect()
        };
        let he = col(|r| r.heldout_rms);
        let spread = measures::spread(&carried[m]);
        let ok = mrows.iter().filter(|r| r.error.is_empty()).count();
        summaries.push(ModeSummary {
            mode: job_modes[m].clone(),
            ok,
            failed: mrows.len() - ok + unread.len(),
            unread: unread.len(),
            heldout_mean: measures::mean(&he),
            heldout_median: measures::median(&he),
            sharpness: measures::sharpness(&img, &mask),
            spread_mean: measures::mean(&spread),
            spread,
            bending_mean: measures::mean(&col(|r| r.bending)),
            folded_mean: measures::mean(&col(|r| r.folded)),
            time_ms_mean: measures::mean(&col(|r| r.time_ms)),
            composite: path,
        });
        composites.push(img);
    }
    let mut summary = CompareSummary {
        modes: summaries,
        rows,
        faces: read,
        unread,
        template,
        folds: plan.held,
        thumbs: thumbs_out,
        written,
        notes,
    };
    let more = report::write_all(job, &summary, &composites)?;
    summary.written.extend(more);
    summary
        .written
        .extend(summary.thumbs.iter().map(|t| t.path.clone()));
    Ok(summary)
}

/// The template's bounding box with a 10% margin, canvas px: the face region
/// the thumbnails show.
fn face_box(t: &Template) -> (u32, u32, u32, u32) {
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for p in &t.shape.points {
        lo = (lo.0.min(p.x), lo.1.min(p.y));
        hi = (hi.0.max(p.x), hi.1.max(p.y));
    }
    if !(lo.0.is_finite() && hi.0.is_finite()) {
        return (0, 0, 0, 0);
    }
    let m = 0.1 * (hi.0 - lo.0).max(hi.1 - lo.1);
    let c = |v: f64, n: u32| v.clamp(0.0, n as f64).round() as u32;
    (
        c(lo.0 - m, t.width),
        c(lo.1 - m, t.height),
        c(hi.0 + m, t.width),
        c(hi.1 + m, t.height),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpl() -> Template {
        Template::builtin("frl189").unwrap()
    }

    fn job(modes: &str, held: HeldOut) -> CompareJob {
        CompareJob {
            landmarks: PathBuf::new(),
            images: None,
            template: TemplateSpec::Builtin("frl189".into()),
            size: None,
            points: "all".into(),
            modes: Some(parse_modes(modes).unwrap()),
            held_out: held,
            warp: WarpOptions::default(),
            merge_distance: 0.5,
            background: Background::MeanBorder,
            load: LoadOptions::default(),
            out: PathBuf::new(),
            worst: 3,
            thumb_width: 160,
            smooth_step: 8.0,
            progress: false,
        }
    }

    fn own_of(j: &CompareJob, t: &Template) -> Vec<Option<Selection>> {
        j.modes
            .iter()
            .flatten()
            .map(|m| m.points.as_deref().map(|p| t.selection(p).unwrap()))
            .collect()
    }

    #[test]
    fn split_holds_out_the_rest_for_every_mode() {
        let t = tmpl();
        let j = job(
            "similarity:eyes,affine,tps",
            HeldOut::Split("eyes-mouth".into()),
        );
        let p = plan(
            &j,
            j.modes.as_deref().unwrap(),
            &t,
            &own_of(&j, &t),
            &Selection::all(189),
        )
        .unwrap();
        assert_eq!(p.held.len(), 1);
        assert_eq!(p.held[0].len(), 189 - 4);
        assert!(!p.held[0].contains(&87) && !p.held[0].contains(&0));
        assert_eq!(p.training[0][0].as_ref().unwrap().len(), 2);
        assert_eq!(p.training[0][2].as_ref().unwrap().len(), 3);
        let bad = job("tps:0-5", HeldOut::Split("eyes".into()));
        assert!(
            matches!(plan(&bad, bad.modes.as_deref().unwrap(), &t, &own_of(&bad, &t), &Selection::all(189)), Err(Error::Invalid(m)) if m.contains("holds out"))
        );
    }

    #[test]
    fn folds_cover_every_free_point_once() {
        let t = tmpl();
        let j = job("similarity:eyes,tps", HeldOut::Folds(5));
        let p = plan(
            &j,
            j.modes.as_deref().unwrap(),
            &t,
            &own_of(&j, &t),
            &Selection::all(189),
        )
        .unwrap();
        let mut all: Vec<usize> = p.held.iter().flatten().copied().collect();
        all.sort();
        assert_eq!(all, (2..189).collect::<Vec<_>>());
        for (f, h) in p.held.iter().enumerate() {
            let tr = indices(p.training[f][1].as_ref().unwrap());
            assert!(h.iter().all(|i| !tr.contains(i)));
            assert_eq!(tr.len() + h.len(), 189);
        }
        let bad = job("tps", HeldOut::Folds(1));
        assert!(plan(
            &bad,
            bad.modes.as_deref().unwrap(),
            &t,
            &own_of(&bad, &t),
            &Selection::all(189)
        )
        .is_err());
    }
}
