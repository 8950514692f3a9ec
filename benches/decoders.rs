//! `cargo bench --bench decoders`: the JPEG decoders the registries offer,
//! on the London photographs (1350² baseline JPEG), one thread, median of
//! 5 passes over the first 20 files; the measurement behind the choice of
//! decoder in BENCHMARKS.md.
//!
//! - `image` 0.25 (its JPEG backend is zune-jpeg, SIMD): what facenorm uses;
//! - `jpeg-decoder` 0.3 (the `image` crate's former backend), full size,
//!   and with DCT scaling to ½, ¼ and ⅛ (what scaled decoding would use).
//!
//! libjpeg-turbo is timed through OpenCV's `imread` by bench/compare.py:
//! its Rust bindings (turbojpeg-sys) build the C library with cmake and
//! nasm, which this machine and CI do not have.

use std::path::PathBuf;
use std::time::Instant;

fn median_ms_per_file(files: &[Vec<u8>], mut f: impl FnMut(&[u8]) -> usize) -> (f64, usize) {
    let mut t = Vec::new();
    let mut px = 0;
    for _ in 0..5 {
        let s = Instant::now();
        px = files.iter().map(|b| f(b)).sum();
        t.push(s.elapsed().as_secs_f64() * 1e3 / files.len() as f64);
    }
    t.sort_by(f64::total_cmp);
    (t[2], px / files.len())
}

fn main() {
    let dir = std::env::var_os("FACENORM_FACES")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../shared/data/faces/frl_london_neutral")
        });
    let mut paths: Vec<PathBuf> = match std::fs::read_dir(&dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
            .collect(),
        Err(_) => {
            println!(
                "skipping: no London set at {} (set FACENORM_FACES)",
                dir.display()
            );
            return;
        }
    };
    paths.sort();
    paths.truncate(20);
    let files: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    println!(
        "{} JPEGs from {}, 1 thread, ms per file (median of 5 passes)\n",
        files.len(),
        dir.display()
    );
    println!("| decoder | ms | output px |\n|---|---:|---:|");
    let (ms, px) = median_ms_per_file(&files, |b| {
        image::load_from_memory_with_format(b, image::ImageFormat::Jpeg)
            .map(|i| (i.width() * i.height()) as usize)
            .unwrap_or(0)
    });
    println!("| image 0.25 (zune-jpeg) | {ms:.2} | {px} |");
    for (label, div) in [
        ("jpeg-decoder 0.3", 1u16),
        ("jpeg-decoder 0.3, DCT-scaled ½", 2),
        ("jpeg-decoder 0.3, DCT-scaled ¼", 4),
        ("jpeg-decoder 0.3, DCT-scaled ⅛", 8),
    ] {
        let (ms, px) = median_ms_per_file(&files, |b| {
            let mut d = jpeg_decoder::Decoder::new(b);
            if div > 1 {
                let Ok(()) = d.read_info() else { return 0 };
                let Some(info) = d.info() else { return 0 };
                if d.scale(info.width / div, info.height / div).is_err() {
                    return 0;
                }
            }
            match (d.decode(), d.info()) {
                (Ok(_), Some(i)) => i.width as usize * i.height as usize,
                _ => 0,
            }
        });
        println!("| {label} | {ms:.2} | {px} |");
    }
}
