//! `facenorm template`: list, show and build templates.

use super::warp::not_an_input;
use super::Outcome;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use facenorm::landmarks::{read_path, ReadOptions};
use facenorm::pipeline::{resolve_template, TemplateSpec};
use facenorm::template::{Template, BUILTIN};
use std::path::{Path, PathBuf};

/// Templates: the built-ins, and the Procrustes mean of a set.
#[derive(Args, Debug)]
pub struct TemplateArgs {
    #[command(subcommand)]
    cmd: TemplateCmd,
}

#[derive(Subcommand, Debug)]
enum TemplateCmd {
    /// List the built-in templates.
    List,
    /// Print a template (built-in name or file) in facenorm's template format.
    Show {
        /// Built-in name or file.
        name: String,
        /// Place it on this canvas.
        #[arg(long, value_name = "WxH", value_parser = super::args::size)]
        size: Option<(u32, u32)>,
    },
    /// Build the generalised-Procrustes mean of a landmark set as a template.
    Mean {
        /// Landmarks: CSV, .tem/.pts file or folder.
        #[arg(long)]
        landmarks: PathBuf,
        /// Folder the CSV's image names are relative to [default: the CSV's folder].
        #[arg(long, value_name = "DIR")]
        images: Option<PathBuf>,
        /// Place it on this canvas [default: the input images' size].
        #[arg(long, value_name = "WxH", value_parser = super::args::size)]
        size: Option<(u32, u32)>,
        /// Header lines (name, notes, sets) to write above the points, from a file.
        #[arg(long)]
        header: Option<PathBuf>,
        /// Point labels from another template (its point count must match).
        #[arg(long)]
        labels_from: Option<String>,
        /// Output file (template text format); stdout if absent.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

pub fn run(a: TemplateArgs) -> Result<Outcome> {
    match a.cmd {
        TemplateCmd::List => {
            for (name, _) in BUILTIN {
                if let Some(t) = Template::builtin(name) {
                    println!(
                        "{name:10} {:4} points  {}x{}  sets: {}",
                        t.shape.len(),
                        t.width,
                        t.height,
                        t.sets
                            .iter()
                            .map(|(n, _)| n.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                }
            }
        }
        TemplateCmd::Show { name, size } => {
            // An unknown name is a bad option, as for `run --template`.
            let t = resolve_template(&TemplateSpec::parse(&name), size, &[])
                .map_err(super::invalid_is_usage)?;
            print!("{}", t.to_text());
        }
        TemplateCmd::Mean {
            landmarks,
            images,
            size,
            header,
            labels_from,
            out,
        } => {
            let set = read_path(
                &landmarks,
                &ReadOptions {
                    images_dir: images,
                    check_images: true,
                },
            )?;
            for s in &set.skipped {
                eprintln!("skipped: {}", s.error);
            }
            if let Some(o) = &out {
                // The landmark files, their images and the header: a mean
                // written over one of them would lose a face.
                let mut inputs: Vec<&Path> = vec![landmarks.as_path()];
                inputs.extend(set.faces.iter().map(|f| f.source.path.as_path()));
                inputs.extend(set.faces.iter().filter_map(|f| f.image.as_deref()));
                // Entries that failed to read are inputs too.
                inputs.extend(set.skipped.iter().flat_map(|s| s.paths()));
                inputs.extend(header.as_deref());
                not_an_input(o, &inputs)?;
            }
            let mut t = resolve_template(&TemplateSpec::Mean, size, &set.faces)?;
            if let Some(l) = labels_from {
                let other = resolve_template(&TemplateSpec::parse(&l), None, &[])?;
                if other.labels.len() != t.shape.len() {
                    bail!(
                        "--labels-from {l} has {} points, the mean has {}",
                        other.labels.len(),
                        t.shape.len()
                    );
                }
                t.labels = other.labels;
            }
            let text = if let Some(h) = header {
                let mut text = std::fs::read_to_string(&h)
                    .with_context(|| format!("--header {}", h.display()))?;
                text.push_str(&format!("canvas: {}x{}\n", t.width, t.height));
                text.push_str("points:\n");
                let body = t.to_text();
                text.push_str(body.split_once("points:\n").map(|(_, b)| b).unwrap_or(""));
                text
            } else {
                t.to_text()
            };
            match out {
                Some(p) => facenorm::fsutil::write_atomic(&p, text.as_bytes())?,
                None => print!("{text}"),
            }
            eprintln!("mean of {} faces", set.faces.len());
        }
    }
    Ok(Outcome::Ok)
}
