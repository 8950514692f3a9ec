//! `facenorm convert`: landmark files from any supported format to any other.

use super::Outcome;
use anyhow::Result;
use clap::Args;
use facenorm::landmarks::{convert, CsvLayout};
use std::path::PathBuf;

/// Convert landmarks between CSV layouts (wide, long, split, xy), WebMorph
/// `.tem` and iBUG `.pts`; the output format follows OUT's extension.
///
/// A multi-face input written as `.tem` or `.pts` goes to a folder OUT, one
/// file per face. `.pts` files are 1-based on disk; facenorm converts.
#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// Input landmark file or folder.
    input: PathBuf,
    /// Output file (or folder, for many faces as .tem/.pts).
    output: PathBuf,
    /// CSV layout of the output.
    #[arg(long, value_enum)]
    layout: Option<CsvLayout>,
}

pub fn run(a: ConvertArgs) -> Result<Outcome> {
    if std::fs::canonicalize(&a.input).ok() == std::fs::canonicalize(&a.output).ok()
        && a.output.exists()
    {
        return Err(super::usage(
            "OUT is the same file as IN; refusing to overwrite an input",
        ));
    }
    // OUT's name picks the format: one it cannot is a bad argument.
    facenorm::landmarks::Format::from_path(&a.output, a.layout).map_err(super::invalid_is_usage)?;
    let s = convert(&a.input, &a.output, a.layout)?;
    // The rows the reader dropped on purpose (OpenFace `success` 0, ...), as
    // `run` prints them; a note that repeats a skipped row's error is left
    // to the `skipped:` line below.
    let skipped: Vec<String> = s.skipped.iter().map(|e| e.error.to_string()).collect();
    for n in s.notes.iter().filter(|n| !skipped.contains(n)) {
        super::print_note(n);
    }
    for e in &skipped {
        eprintln!("skipped: {e}");
    }
    eprintln!("{} faces written, {} skipped", s.written, s.skipped.len());
    Ok(if s.skipped.is_empty() {
        Outcome::Ok
    } else if s.written > 0 {
        Outcome::Partial
    } else {
        Outcome::Failed
    })
}
