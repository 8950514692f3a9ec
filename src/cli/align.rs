//! `facenorm align` and `facenorm run`: the pipeline over a batch.

use super::args::{background, size, DirectionArg, KernelArg, KernelArgs, SamplingArg};
use super::{usage, Outcome};
use anyhow::Result;
use clap::{Args, ValueEnum};
use facenorm::composite::Background;
use facenorm::pipeline::average::Depth;
use facenorm::pipeline::{self, AlignedFormat, Exif, Job, LoadOptions, TemplateSpec};
use facenorm::transform::{Model, Units};
use facenorm::warp::WarpOptions;
use std::path::PathBuf;

/// Alignment modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Rotation, uniform scale, translation: exact from 2 points (Galton), least squares from more.
    Similarity,
    /// Affine: exact from 3 points, least squares from more.
    Affine,
    /// Thin-plate spline through the points (exact, or smoothed by --lambda).
    Tps,
    /// Radial-basis map with --kernel and its parameters.
    Rbf,
}

/// Format of aligned images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// PNG, alpha = coverage.
    Png,
    /// JPEG, no alpha.
    Jpg,
}

/// EXIF orientation handling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExifArg {
    /// Rotate as the tag says (what a viewer shows).
    Apply,
    /// Use the stored pixels.
    Ignore,
}

/// Inputs and alignment options shared by `align` and `run`.
#[derive(Args, Debug, Clone)]
pub struct PipelineArgs {
    /// Landmarks: a CSV (wide, long or split layout), a .tem/.pts file, or a
    /// folder where each image has a .tem or .pts beside it.
    #[arg(long, value_name = "CSV|DIR")]
    pub landmarks: PathBuf,
    /// Folder the CSV's image names are relative to [default: the CSV's folder].
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// Template: built-in (frl189, ibug68, fpp106, arcface), a landmark or
    /// template file, or `mean` (Procrustes mean of the inputs).
    #[arg(long, value_name = "NAME|FILE|mean", default_value = "mean")]
    pub template: String,
    /// Alignment mode.
    #[arg(long, value_enum, default_value = "similarity")]
    pub mode: ModeArg,
    /// Kernel for --mode rbf.
    #[arg(long, value_enum, default_value = "gaussian")]
    pub kernel: KernelArg,
    #[command(flatten)]
    pub params: KernelArgs,
    /// Units of λ, σ and c (normalized: relative to the output canvas).
    #[arg(long, value_enum, default_value = "normalized")]
    pub units: super::args::UnitsArg,
    /// Points that drive the alignment: `all`, a named set of the template
    /// (eyes, eyes-mouth, ...), or indices `0,1,5-9`, `mean(36-41)`.
    #[arg(long, value_name = "SET", default_value = "all")]
    pub points: String,
    /// Output canvas [default: the template's canvas].
    #[arg(long, value_name = "WxH", value_parser = size)]
    pub size: Option<(u32, u32)>,
    /// Mapping direction.
    #[arg(long, value_enum, default_value = "backward")]
    pub direction: DirectionArg,
    /// Source sampling.
    #[arg(long, value_enum, default_value = "bilinear")]
    pub sampling: SamplingArg,
    /// Largest error (source px) allowed to the fast evaluation of radial maps; 0 = exact.
    #[arg(
        long,
        value_name = "PX",
        default_value = "0.01",
        allow_negative_numbers = true
    )]
    pub max_map_error: f64,
    /// Radial-basis anchors within this distance are merged, targets averaged (0: exact duplicates only): canvas px, or the image's px with --direction forward (where the anchors are the face's points).
    #[arg(
        long,
        value_name = "PX",
        default_value = "0.5",
        allow_negative_numbers = true
    )]
    pub merge_distance: f64,
    /// Output folder: report.csv, and aligned/ (align, or run --keep-aligned); run also writes its composite there.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Format of aligned images (PNG has alpha = coverage).
    #[arg(long, value_enum, default_value = "png")]
    pub format: FormatArg,
    /// JPEG quality (1-100).
    #[arg(long, default_value = "92", value_parser = clap::value_parser!(u8).range(1..=100))]
    pub quality: u8,
    /// Refuse images with more pixels than this.
    #[arg(long, value_name = "N", default_value = "100000000")]
    pub max_pixels: u64,
    /// EXIF orientation: apply (default) or ignore.
    #[arg(long, value_enum, default_value = "apply")]
    pub exif: ExifArg,
    /// Background of composite pixels nothing covers: mean, black, white, grey, #rrggbb, r,g,b.
    #[arg(long, value_parser = background, default_value = "mean")]
    pub background: Background,
    /// Bits per channel of the composite [default: 16 for PNG; JPEG is always 8].
    #[arg(long, value_name = "8|16")]
    pub depth: Option<Depth>,
    /// Treat folded maps and badly conditioned systems as errors, not warnings.
    #[arg(long)]
    pub strict: bool,
    /// Keep faces flagged as outliers (robust z of the Procrustes residual > 5) in the composite.
    #[arg(long)]
    pub keep_outliers: bool,
    /// Finish a killed run from its checkpoint in OUT/.facenorm-resume (same outputs, byte for byte).
    #[arg(long)]
    pub resume: bool,
    /// Least seconds between checkpoints (0 = after every chunk of faces).
    #[arg(
        long,
        value_name = "SECS",
        default_value = "10",
        allow_negative_numbers = true
    )]
    pub checkpoint: f64,
}

/// Align faces onto a template; write aligned/<name>.png (alpha = coverage),
/// aligned/landmarks.csv (landmarks in the output frame) and report.csv.
#[derive(Args, Debug)]
pub struct AlignArgs {
    #[command(flatten)]
    pub common: PipelineArgs,
    /// Also average the aligned faces into this composite image.
    #[arg(long, value_name = "PATH")]
    pub composite: Option<PathBuf>,
}

/// Align and average in one streamed pass. Writes the composite (PNG, 16-bit
/// unless --depth 8, or JPEG, by extension), its mean landmarks beside it,
/// and report.csv.
#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub common: PipelineArgs,
    /// Composite output, by extension: .png or .tif (16-bit unless --depth 8), .jpg, .webp or .bmp [default: OUT/composite.png].
    #[arg(long, value_name = "PATH")]
    pub composite: Option<PathBuf>,
    /// Also write the aligned images, as `align` does.
    #[arg(long)]
    pub keep_aligned: bool,
}

fn job(
    a: &PipelineArgs,
    write_aligned: bool,
    composite: Option<PathBuf>,
    progress: bool,
) -> Result<Job> {
    if !(a.max_map_error >= 0.0 && a.max_map_error.is_finite()) {
        return Err(usage("--max-map-error must be a number ≥ 0"));
    }
    if !(a.merge_distance >= 0.0 && a.merge_distance.is_finite()) {
        return Err(usage("--merge-distance must be a number ≥ 0"));
    }
    // It was clamped to 0 (a checkpoint after every chunk), so -1 passed
    // for a valid value, and NaN too.
    if !(a.checkpoint >= 0.0 && a.checkpoint.is_finite()) {
        return Err(usage(format!(
            "--checkpoint {}: give the least seconds between checkpoints, a number ≥ 0 (0 = after every chunk of faces)",
            a.checkpoint
        )));
    }
    // Normalized units are resolved against the output canvas by the
    // pipeline once the template is known.
    let units = match a.units {
        super::args::UnitsArg::Raw => Units::Raw,
        super::args::UnitsArg::Normalized => Units::Normalized { w: 1.0, h: 1.0 },
    };
    let model = match a.mode {
        ModeArg::Similarity => Model::Similarity,
        ModeArg::Affine => Model::Affine,
        ModeArg::Tps => a.params.model(KernelArg::ThinPlate, units)?,
        ModeArg::Rbf => {
            if matches!(a.kernel, KernelArg::Similarity | KernelArg::Affine) {
                return Err(usage(
                    "--mode rbf needs a radial --kernel; use --mode similarity or affine instead",
                ));
            }
            a.params.model(a.kernel, units)?
        }
    };
    Ok(Job {
        landmarks: a.landmarks.clone(),
        images: a.images.clone(),
        template: TemplateSpec::parse(&a.template),
        size: a.size,
        points: a.points.clone(),
        model,
        direction: a.direction.into(),
        warp: WarpOptions {
            sampling: a.sampling.into(),
            max_map_error: a.max_map_error,
        },
        merge_distance: a.merge_distance,
        out: a.out.clone(),
        write_aligned,
        aligned_format: match a.format {
            FormatArg::Png => AlignedFormat::Png,
            FormatArg::Jpg => AlignedFormat::Jpg,
        },
        jpeg_quality: a.quality,
        composite,
        composite_depth: a.depth,
        background: a.background,
        load: LoadOptions {
            max_pixels: a.max_pixels,
            exif: match a.exif {
                ExifArg::Apply => Exif::Apply,
                ExifArg::Ignore => Exif::Ignore,
            },
        },
        progress,
        strict: a.strict,
        keep_outliers: a.keep_outliers,
        resume: a.resume,
        checkpoint_secs: a.checkpoint,
    })
}

fn finish(j: &Job) -> Result<Outcome> {
    // The pipeline reports bad options and outputs over inputs as
    // `Invalid`; faults of the data (no readable face for a mean template,
    // say) come as other variants, or as report rows, and exit 1 or 3.
    let s = pipeline::run(j).map_err(super::invalid_is_usage)?;
    for n in &s.notes {
        super::print_note(n);
    }
    for r in s
        .rows
        .iter()
        .filter(|r| r.status == pipeline::Status::Error)
    {
        eprintln!("failed: {}: {}", r.image, r.message);
    }
    // Faces aligned with a warning (a folded map, a badly conditioned
    // system) are rows of the report; say on the terminal that there are some.
    let warned: Vec<(&str, &str)> = s
        .rows
        .iter()
        .filter(|r| r.status != pipeline::Status::Error)
        .filter_map(|r| {
            let w = r.message.split("; ").find(|m| m.starts_with("warning: "))?;
            Some((r.image.as_str(), &w["warning: ".len()..]))
        })
        .collect();
    if let Some((image, first)) = warned.first() {
        eprintln!(
            "warning: {} aligned face(s) have warnings in report.csv, e.g. {image}: {first}",
            warned.len()
        );
    }
    for w in &s.written {
        eprintln!("wrote {}", w.display());
    }
    if s.outliers > 0 {
        println!(
            "{} aligned, {} failed, {} outliers",
            s.ok, s.failed, s.outliers
        );
    } else {
        println!("{} aligned, {} failed", s.ok, s.failed);
    }
    if s.rows.is_empty() {
        // Nothing to align is a failure, not a success with no output.
        eprintln!("error: the landmarks hold no face to align");
        return Ok(Outcome::Failed);
    }
    Ok(if s.failed == 0 {
        Outcome::Ok
    } else if s.ok > 0 {
        Outcome::Partial
    } else {
        Outcome::Failed
    })
}

pub fn run_align(a: AlignArgs, progress: bool) -> Result<Outcome> {
    note_ignored(&a.common, true);
    finish(&job(&a.common, true, a.composite, progress)?)
}

pub fn run_run(a: RunArgs, progress: bool) -> Result<Outcome> {
    note_ignored(&a.common, a.keep_aligned);
    let composite = a
        .composite
        .unwrap_or_else(|| a.common.out.join("composite.png"));
    finish(&job(&a.common, a.keep_aligned, Some(composite), progress)?)
}

/// Notes the options given that this job does not use (a kernel's
/// parameters with another kernel or mode, the aligned images' format
/// when none are written): a silent no-op reads as if it had worked.
/// Options left at their defaults are not seen as given.
fn note_ignored(a: &PipelineArgs, writes_aligned: bool) {
    let p = &a.params;
    let given = [
        ("--lambda", p.lambda.trim() != "0"),
        ("--sigma", p.sigma.is_some()),
        ("--alpha", p.alpha.is_some()),
        ("--c", p.c.is_some()),
        ("--kernel", a.kernel != KernelArg::Gaussian),
    ];
    // What each mode (and kernel) reads.
    let used: &[&str] = match (a.mode, a.kernel) {
        (ModeArg::Similarity | ModeArg::Affine, _) => &[],
        (ModeArg::Tps, _) => &["--lambda"],
        (ModeArg::Rbf, KernelArg::Gaussian) => &["--lambda", "--sigma", "--kernel"],
        (ModeArg::Rbf, KernelArg::Multiquadric) => &["--lambda", "--alpha", "--c", "--kernel"],
        (ModeArg::Rbf, KernelArg::ShiftedLog) => &["--lambda", "--c", "--kernel"],
        (ModeArg::Rbf, KernelArg::Power) => &["--lambda", "--alpha", "--kernel"],
        (ModeArg::Rbf, _) => &["--lambda", "--kernel"],
    };
    let arg = |v: Option<clap::builder::PossibleValue>| {
        v.map_or(String::new(), |v| v.get_name().to_string())
    };
    let mut mode = arg(a.mode.to_possible_value());
    if a.mode == ModeArg::Rbf {
        mode = format!("{mode} --kernel {}", arg(a.kernel.to_possible_value()));
    }
    for (name, _) in given.iter().filter(|(n, g)| *g && !used.contains(n)) {
        eprintln!("note: {name} has no effect with --mode {mode}");
    }
    if !writes_aligned && (a.format != FormatArg::Png || a.quality != 92) {
        eprintln!("note: --format and --quality apply to aligned images, which this run does not write (add --keep-aligned)");
    }
}
