//! Command-line interface: argument parsing (clap) and exit codes. Each
//! subcommand lives in its own file and calls into the library.
//!
//! Exit codes: 0 all succeeded, 1 failure (nothing could be done),
//! 2 usage error, 3 partial failure (some inputs failed, outputs written).

mod align;
mod animate;
mod args;
mod bench;
mod blend;
mod compare;
mod composite;
mod convert;
mod figures;
mod grid;
mod map;
mod overlay;
mod synth;
mod template;
mod warp;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Normalise face images onto a template and average them into composites.
///
/// Landmarks are read from CSV (wide, long or OpenFace split layouts),
/// WebMorph `.tem` or iBUG `.pts` files. Faces are aligned by similarity,
/// affine, thin-plate or radial-basis maps (Arad et al. 1994) and averaged
/// with coverage weights. Coordinates are pixels, pixel centres at integer
/// positions, x right, y down.
#[derive(Parser, Debug)]
#[command(name = "facenorm", version, about, long_about, max_term_width = 100)]
pub struct Cli {
    /// Worker threads (default: RAYON_NUM_THREADS, else all cores; at most
    /// 256 or 4 per core, whichever is more).
    #[arg(long, global = true, value_name = "N")]
    threads: Option<usize>,
    /// No progress bar.
    #[arg(long, short, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Map points through a map fitted from SRC to DST points (prints CSV x,y).
    Map(map::MapArgs),
    /// Convert landmark files between CSV layouts, .tem and .pts.
    Convert(convert::ConvertArgs),
    /// Align faces onto a template and write the aligned images.
    Align(align::AlignArgs),
    /// Align and average in one streamed pass: the composite portrait.
    Run(align::RunArgs),
    /// Average a folder of aligned images (alpha = coverage).
    Composite(composite::CompositeArgs),
    /// List, show or build templates (including the Procrustes mean of a set).
    Template(template::TemplateArgs),
    /// Make the synthetic example set (a drawn face and warped copies).
    Synth(synth::SynthArgs),
    /// Warp one image so that anchor points SRC move to DST (any kernel).
    Warp(warp::WarpArgs),
    /// Animate a warp by sweeping λ or the anchor positions, or morph two faces.
    Animate(animate::AnimateArgs),
    /// Superimpose aligned images (Galton's multiple exposure).
    Blend(blend::BlendArgs),
    /// Draw landmarks (and optionally a warped grid) over an image.
    Overlay(overlay::OverlayArgs),
    /// Render a checkerboard or grid through a map (the paper's Figure 1).
    Grid(grid::GridArgs),
    /// Regenerate the paper's figures from data/ and ../shared.
    Figures(figures::FiguresArgs),
    /// Compare alignment modes: numbers, composites and an HTML report.
    Compare(compare::CompareArgs),
    /// Benchmark decoding, warps and the pipeline.
    Bench(bench::BenchArgs),
}

/// Prints one of the library's notes on stderr as `note: …`, or as it is
/// when the library already made it a `warning: …`.
pub(crate) fn print_note(n: &str) {
    if n.starts_with("warning: ") {
        eprintln!("{n}");
    } else {
        eprintln!("note: {n}");
    }
}

/// What a subcommand ended with.
pub enum Outcome {
    /// Everything succeeded.
    Ok,
    /// Some inputs failed; outputs were written.
    Partial,
    /// Nothing could be done.
    Failed,
}

/// Caps glibc's malloc arenas at `n` (one per worker thread and the main
/// thread). glibc makes a new arena whenever a thread finds its own locked,
/// up to 8 per core, and each keeps its own fragmented heap: peak memory of
/// `run` then grew with the length of the batch (thin-plate, 102 → 408
/// faces: 71 → 84 MB, +17%; capped: 71 → 73 MB, +2.4%, measured with
/// `bench/memory.sh tps`). Elsewhere (musl, other systems) it does nothing.
fn limit_malloc_arenas(n: usize) {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::ffi::c_int;
        extern "C" {
            fn mallopt(param: c_int, value: c_int) -> c_int;
        }
        /// `M_ARENA_MAX` of glibc's `<malloc.h>`.
        const M_ARENA_MAX: c_int = -8;
        // SAFETY: mallopt only sets a malloc parameter; any value is valid
        // (it returns 0 for one it refuses, which leaves the default).
        unsafe {
            mallopt(M_ARENA_MAX, n.clamp(1, c_int::MAX as usize) as c_int);
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    let _ = n;
}

/// The most worker threads `--threads` accepts: 256, or 4 per core where
/// that is more. More only adds stacks and arenas; the work has no more
/// parallelism to use.
fn max_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    cores.saturating_mul(4).max(256)
}

/// Runs the command line and maps the outcome to an exit code.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        if n == 0 {
            eprintln!("error: --threads must be at least 1");
            return ExitCode::from(2);
        }
        let cap = max_threads();
        if n > cap {
            // Each thread has its own stack and malloc arena: 5000 took
            // 900 MB and 100000 hung while starting them.
            eprintln!(
                "error: --threads {n} is more than this machine can use; at most {cap} (256, or 4 per core if that is more)"
            );
            return ExitCode::from(2);
        }
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
        {
            eprintln!("error: cannot start {n} threads: {e}");
            return ExitCode::from(1);
        }
    }
    limit_malloc_arenas(rayon::current_num_threads() + 1);
    if let Err(m) = facenorm::simd::requested() {
        eprintln!("warning: {m}");
    }
    let progress = !cli.quiet;
    let result = match cli.command {
        Command::Map(a) => map::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Align(a) => align::run_align(a, progress),
        Command::Run(a) => align::run_run(a, progress),
        Command::Composite(a) => composite::run(a, progress),
        Command::Template(a) => template::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Warp(a) => warp::run(a),
        Command::Animate(a) => animate::run(a),
        Command::Blend(a) => blend::run(a),
        Command::Overlay(a) => overlay::run(a),
        Command::Grid(a) => grid::run(a),
        Command::Figures(a) => figures::run(a),
        Command::Compare(a) => compare::run(a, progress),
        Command::Bench(a) => bench::run(a),
    };
    match result {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::Partial) => ExitCode::from(3),
        Ok(Outcome::Failed) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {}", message(&e));
            // Usage problems found after parsing (bad option values, an
            // output that would overwrite an input) are usage errors.
            if e.downcast_ref::<UsageError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}

/// The error and its causes, each cause once: a cause whose text the
/// message already holds is left out. The library's errors include their
/// source's text (a file error reads `PATH: OS message`), and anyhow's
/// `{:#}` would print that text a second time.
fn message(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

/// An error in how the command was called, found after parsing (exit 2).
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// A library error where the library's `Invalid` (a bad parameter) is
/// a usage error of the command, for calls whose every `Invalid` comes from
/// the options; other errors stay as they are.
pub fn invalid_is_usage(e: facenorm::Error) -> anyhow::Error {
    match e {
        facenorm::Error::Invalid(m) => usage(m),
        e => e.into(),
    }
}

/// Shorthand for a usage error.
pub fn usage(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(UsageError(msg.into()))
}
