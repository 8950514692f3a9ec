//! `cargo bench`: the speed table of BENCHMARKS.md, the same library code
//! as `facenorm bench` (`facenorm::bench`). Arguments after `--`: `--quick`
//! for a smoke run, `--no-pipeline` for the warp rows only.

use facenorm::bench::{run, Options};
use std::path::PathBuf;

/// The allocator of the `facenorm` binary, so that this table is the one
/// `facenorm bench` prints.
#[global_allocator]
static GLOBAL: facenorm::alloc::Allocator = facenorm::alloc::Allocator;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let faces = std::env::var_os("FACENORM_FACES")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../shared/data/faces/frl_london_neutral")
        });
    if !faces.join("dlib68_wide.csv").is_file() {
        println!(
            "skipping: the London set is not at {} (set FACENORM_FACES)",
            faces.display()
        );
        return;
    }
    let mut o = if args.iter().any(|a| a == "--quick") {
        Options::quick(faces)
    } else {
        Options::full(faces)
    };
    if args.iter().any(|a| a == "--no-pipeline") {
        o.pipeline = false;
    }
    match run(&o) {
        Ok(r) => print!("{}", r.table()),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
