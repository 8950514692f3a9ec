//! `facenorm compare`: align a set under several modes and report numbers,
//! composites and an HTML page.

use super::args::{background, size};
use super::{usage, Outcome};
use anyhow::Result;
use clap::Args;
use facenorm::compare::{self, CompareJob, HeldOut};
use facenorm::composite::Background;
use facenorm::pipeline::{LoadOptions, TemplateSpec};
use facenorm::warp::WarpOptions;
use std::path::PathBuf;

/// Compare alignment modes on one set of faces. Writes OUT/summary.csv (one
/// row per mode), OUT/per_image.csv (one row per face and mode), the
/// composites under OUT/composites/, plots under OUT/plots/, thumbnails of
/// the worst faces under OUT/thumbs/, and OUT/index.html, a self-contained
/// page (opens from disk, fetches nothing). Exits 3 when some inputs failed
/// (an unreadable landmark file or image included) and the rest were
/// compared, 1 when no face could be compared.
#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Landmarks: a CSV, a .tem/.pts file, or a folder of .tem/.pts beside images.
    #[arg(long, value_name = "CSV|DIR")]
    pub landmarks: PathBuf,
    /// Folder the CSV's image names are relative to [default: the CSV's folder].
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// Template: built-in (frl189, ibug68, fpp106, arcface), a file, or `mean`.
    #[arg(long, value_name = "NAME|FILE|mean", default_value = "mean")]
    pub template: String,
    /// Output canvas [default: the template's canvas].
    #[arg(long, value_name = "WxH", value_parser = size)]
    pub size: Option<(u32, u32)>,
    /// Points of the modes that name no point set of their own.
    #[arg(long, value_name = "SET", default_value = "all")]
    pub points: String,
    /// Modes, comma-separated: FAMILY[:OPTION...], FAMILY one of similarity,
    /// affine, tps, rbf, piecewise-affine; OPTION a point set (eyes, 0-9), a
    /// kernel (gaussian, multiquadric, ...) or lambda=, sigma=, alpha=, c=, units=raw.
    /// [default: similarity:eyes,affine,tps,tps:lambda=0.01,rbf:gaussian:sigma=0.05:lambda=0.001,
    /// rbf:gaussian:sigma=0.1:lambda=0.001,piecewise-affine; plain `similarity` when the
    /// template has no eyes set]. See docs/compare.md.
    #[arg(long, value_name = "LIST")]
    pub modes: Option<String>,
    /// Held-out error from a named split: every mode without its own point
    /// set fits on SET, and the other landmarks are measured. Affine, tps,
    /// rbf and piecewise-affine modes need 3 points or more (eyes-mouth, say);
    /// a 2-point SET such as eyes suits similarity modes only.
    #[arg(long, value_name = "SET", conflicts_with = "folds")]
    pub split: Option<String>,
    /// Held-out error from K folds over the landmarks [default: 5].
    #[arg(long, value_name = "K")]
    pub folds: Option<usize>,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Largest error (source px) allowed to the fast evaluation of radial maps; 0 = exact.
    #[arg(
        long,
        value_name = "PX",
        default_value = "0.01",
        allow_negative_numbers = true
    )]
    pub max_map_error: f64,
    /// Radial-basis anchors within this distance (canvas px) are merged, targets averaged (0: exact duplicates only).
    #[arg(
        long,
        value_name = "PX",
        default_value = "0.5",
        allow_negative_numbers = true
    )]
    pub merge_distance: f64,
    /// Background of composite pixels nothing covers.
    #[arg(long, value_parser = background, default_value = "mean")]
    pub background: Background,
    /// Thumbnails per mode of the faces with the largest held-out error.
    #[arg(long, value_name = "N", default_value = "3")]
    pub worst: usize,
    /// Thumbnail width, px (16-4096: each thumbnail is held in memory at
    /// this width, and a page of them wider than a screen shows nothing more).
    #[arg(long, value_name = "PX", default_value = "240",
          value_parser = clap::value_parser!(u32).range(16..=4096))]
    pub thumb_width: u32,
    /// Node spacing (canvas px) of the bending-energy and folding measures.
    #[arg(
        long,
        value_name = "PX",
        default_value = "8",
        allow_negative_numbers = true
    )]
    pub smooth_step: f64,
}

pub fn run(a: CompareArgs, progress: bool) -> Result<Outcome> {
    if !(a.max_map_error >= 0.0 && a.max_map_error.is_finite()) {
        return Err(usage("--max-map-error must be a number ≥ 0"));
    }
    if !(a.merge_distance >= 0.0 && a.merge_distance.is_finite()) {
        return Err(usage("--merge-distance must be a number ≥ 0"));
    }
    if !(a.smooth_step >= 1.0 && a.smooth_step.is_finite()) {
        return Err(usage("--smooth-step must be a number ≥ 1 (px)"));
    }
    let modes = a
        .modes
        .as_deref()
        .map(compare::parse_modes)
        .transpose()
        .map_err(|e| usage(e.to_string()))?;
    for n in modes.iter().flatten().flat_map(|m| &m.notes) {
        eprintln!("note: {n}");
    }
    let held_out = match (a.split, a.folds) {
        (Some(s), _) => HeldOut::Split(s),
        (None, k) => HeldOut::Folds(k.unwrap_or(5)),
    };
    let job = CompareJob {
        landmarks: a.landmarks,
        images: a.images,
        template: TemplateSpec::parse(&a.template),
        size: a.size,
        points: a.points,
        modes,
        held_out,
        warp: WarpOptions {
            max_map_error: a.max_map_error,
            ..WarpOptions::default()
        },
        merge_distance: a.merge_distance,
        background: a.background,
        load: LoadOptions::default(),
        out: a.out,
        worst: a.worst,
        thumb_width: a.thumb_width,
        smooth_step: a.smooth_step,
        progress,
    };
    let s = compare::run(&job).map_err(super::invalid_is_usage)?;
    for n in &s.notes {
        super::print_note(n);
    }
    // Entries skipped while reading failed in every mode: named once, as
    // `run` names them, and counted like any other failed input.
    let mut failed = s.unread.len();
    for u in &s.unread {
        eprintln!("failed: {}: {}", u.name, u.error);
    }
    for r in s.rows.iter().filter(|r| !r.error.is_empty()) {
        failed += 1;
        eprintln!(
            "failed: {} ({}): {}",
            r.image, s.modes[r.mode].mode.label, r.error
        );
    }
    for m in &s.modes {
        println!(
            "{:<28} held-out {:>7.2} px  sharpness {:>6.3}  spread {:>6.2} px  {:>6.1} ms/face  ({} ok{})",
            m.mode.label,
            m.heldout_mean,
            m.sharpness.gradient,
            m.spread_mean,
            m.time_ms_mean,
            m.ok,
            if m.failed > 0 {
                format!(", {} failed", m.failed)
            } else {
                String::new()
            }
        );
    }
    for m in &s.modes {
        if let Some(why) = compare::report::unreliable(m) {
            eprintln!(
                "warning: mode '{}' is not ranked in the report: {why}",
                m.mode.label
            );
        }
    }
    eprintln!("wrote {}", job.out.join("index.html").display());
    Ok(if failed == 0 {
        Outcome::Ok
    } else if s.modes.iter().any(|m| m.ok > 0) {
        Outcome::Partial
    } else {
        Outcome::Failed
    })
}
