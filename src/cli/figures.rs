//! `facenorm figures`: regenerate the paper's figures.

use super::Outcome;
use anyhow::Result;
use clap::Args;
use facenorm::tools::figures::{make_all, FigureOptions};
use std::path::PathBuf;

/// Regenerate the paper's figures (Figure 1 checkerboards, Galton's
/// superimposition, the λ animation, a morph and an overlay) and a
/// README.md page showing them with their parameters.
#[derive(Args, Debug)]
pub struct FiguresArgs {
    /// Output folder.
    #[arg(long, default_value = "docs/figures")]
    out: PathBuf,
    /// The synthetic example set.
    #[arg(long, value_name = "DIR", default_value = "data/synthetic")]
    data: PathBuf,
    /// The real faces (with frl_london_neutral/); face figures are skipped if missing.
    #[arg(long, value_name = "DIR", default_value = "../shared/data/faces")]
    faces: PathBuf,
}

pub fn run(a: FiguresArgs) -> Result<Outcome> {
    let faces = if a.faces.join("frl_london_neutral").is_dir() {
        Some(a.faces.clone())
    } else {
        eprintln!(
            "note: {} has no frl_london_neutral/: the face figures are skipped",
            a.faces.display()
        );
        None
    };
    let partial = faces.is_none();
    let written = make_all(&FigureOptions {
        out: a.out,
        synthetic: a.data,
        faces,
    })?;
    for w in &written {
        println!("{}\t{}", w.path.display(), w.caption);
    }
    Ok(if partial {
        Outcome::Partial
    } else {
        Outcome::Ok
    })
}
