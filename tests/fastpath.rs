//! The fast evaluation of radial maps ([`MapField`]: an adaptive grid with
//! local correction and batched kernels) held to the exact map: for every
//! kernel, on every face of the London set and of the synthetic set, the
//! largest distance between the fast and the exact per-pixel map
//! ([`map_error`], computed at every pixel centre with the standard
//! library's `ln`/`exp`) stays under the default bound of 0.01 px.
//!
//! The maps are the ones `facenorm run` fits (same template placement,
//! anchor merging and canvas units). London faces are checked on a 256²
//! canvas (every face under thin-plate, every tenth under the other
//! kernels), on 512² (every 17th face, thin-plate) and the benchmark's face
//! at its 1024² (thin-plate and Gaussian σ = 0.05), every kernel on 1024²
//! for every 34th face; the synthetic set on its
//! own 256² canvas. Every London face at 1024² is an ignored test, run by
//! hand after a change to the grid. (The first version of
//! this test found 0.0115 px where the grid's own estimate said 0.005: the
//! estimate is only trusted because this test keeps checking it.)

use crate::common;

use facenorm::bench::pipeline_map;
use facenorm::landmarks::{self, Face, ReadOptions};
use facenorm::pipeline::TemplateSpec;
use facenorm::transform::{Kernel, Model, PerAnchor, RbfParams, Transform, Units};
use facenorm::warp::{map_error, MapField, WarpOptions};
use std::path::{Path, PathBuf};

fn rbf(kernel: Kernel, sigma: f64, lambda: f64) -> Model {
    Model::Rbf(RbfParams {
        kernel,
        sigma: PerAnchor::Global(sigma),
        lambda: PerAnchor::Global(lambda),
        units: Units::Normalized { w: 1.0, h: 1.0 },
    })
}

/// One model per kernel (and a regularised thin-plate), in canvas-normalised units.
fn kernels() -> Vec<(&'static str, Model)> {
    vec![
        ("thin-plate", rbf(Kernel::ThinPlate, 0.1, 0.0)),
        ("thin-plate λ=0.01", rbf(Kernel::ThinPlate, 0.1, 0.01)),
        ("gaussian σ=0.05", rbf(Kernel::Gaussian, 0.05, 0.0)),
        // Wider Gaussians are singular without regularisation (the fit refuses them).
        ("gaussian σ=0.2 λ=0.01", rbf(Kernel::Gaussian, 0.2, 0.01)),
        (
            "multiquadric α=0.5 c=0.05",
            rbf(
                Kernel::Multiquadric {
                    alpha: 0.5,
                    c: 0.05,
                },
                0.1,
                0.0,
            ),
        ),
        // c ≥ 1 (canvas units) makes the kernel nearly flat: singular unless regularised.
        (
            "shifted-log c=1 λ=0.01",
            rbf(Kernel::ShiftedLog { c: 1.0 }, 0.1, 0.01),
        ),
        ("power α=1.5", rbf(Kernel::Power { alpha: 1.5 }, 0.1, 0.0)),
    ]
}

fn read(path: &Path) -> Vec<Face> {
    let set = landmarks::read_path(
        path,
        &ReadOptions {
            images_dir: None,
            check_images: false,
        },
    )
    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(set.skipped.is_empty(), "{:?}", set.skipped);
    let mut f = set.faces;
    f.sort_by(|a, b| a.name.cmp(&b.name));
    f
}

/// Checks every face of `faces` (every `step`-th) under every kernel on a
/// `size²` canvas; returns the largest error seen. Faces the pipeline
/// cannot align (a fit error) are counted, and must stay rare.
fn check_set(
    label: &str,
    faces: &[Face],
    template: &TemplateSpec,
    models: &[(&str, Model)],
    size: u32,
    step: usize,
) -> f64 {
    let opts = WarpOptions::default();
    let bound = opts.max_map_error;
    let mut worst = 0.0f64;
    let mut checked = 0;
    let mut failed = Vec::new();
    let mut exact = 0;
    for (name, model) in models {
        for f in faces.iter().step_by(step) {
            let map = match pipeline_map(f, faces, template, model, size) {
                Ok(m) => m,
                Err(e) => {
                    failed.push(format!("{name} {}: {e}", f.name));
                    continue;
                }
            };
            assert!(matches!(map, Transform::Rbf(_)), "{name}: not a radial map");
            // Thin-plate maps must take the fast path, or there is nothing
            // to check; a Gaussian one too large for the row evaluator falls
            // back to the exact map per pixel (counted).
            let field = MapField::new(&map, size, size, &opts).unwrap();
            if field.is_exact() {
                assert!(
                    !name.starts_with("thin-plate"),
                    "{name} {}: field is exact",
                    f.name
                );
                exact += 1;
            }
            let err = map_error(&map, size, size, &opts);
            assert!(
                err <= bound,
                "{label}, {name}, {} on {size}²: max map error {err:.5} px > {bound} px ({:?})",
                f.name,
                field.stats()
            );
            worst = worst.max(err);
            checked += 1;
        }
    }
    println!(
        "{label} on {size}²: {checked} maps ({exact} evaluated exactly), max map error {worst:.5} px"
    );
    assert!(
        failed.len() * 50 <= checked,
        "{label}: {} fits failed: {failed:?}",
        failed.len()
    );
    assert!(checked > 0);
    worst
}

fn london() -> Option<PathBuf> {
    common::faces("frl_london_neutral")
}

fn london_sets() -> Option<[(&'static str, Vec<Face>, TemplateSpec); 2]> {
    let dir = london()?;
    let dlib = read(&dir.join("dlib68_wide.csv"));
    let tem = read(&dir);
    assert_eq!((dlib.len(), tem.len()), (102, 102));
    Some([
        (
            "London dlib68 / ibug68",
            dlib,
            TemplateSpec::Builtin("ibug68".into()),
        ),
        (
            "London .tem / frl189",
            tem,
            TemplateSpec::Builtin("frl189".into()),
        ),
    ])
}

#[test]
fn london_every_face_256() {
    // Every face under thin-plate (the usual mode), every tenth under the
    // other kernels (the exact reference costs ~0.3 s per 189-point map).
    let (main, rest): (Vec<_>, Vec<_>) =
        kernels().into_iter().partition(|(n, _)| *n == "thin-plate");
    for (label, faces, t) in require!(london_sets()) {
        check_set(label, &faces, &t, &main, 256, 1);
        check_set(label, &faces, &t, &rest, 256, 10);
    }
}

#[test]
fn london_thin_plate_512_every_17th_face() {
    for (label, faces, t) in require!(london_sets()) {
        check_set(label, &faces, &t, &kernels()[..1], 512, 17);
    }
}

#[test]
fn london_at_the_benchmark_canvas_1024() {
    for (label, faces, t) in require!(london_sets()) {
        let main: Vec<_> = kernels()
            .into_iter()
            .filter(|(n, _)| *n == "thin-plate" || *n == "gaussian σ=0.05")
            .collect();
        check_set(label, &faces, &t, &main, 1024, 102);
    }
}

/// Every London face under thin-plate on the benchmark's 1024² canvas,
/// both landmark sets: ~3 minutes in release mode, so run by hand after a
/// change to the grid (`cargo test --release --test integration --
/// --ignored fastpath::`).
#[test]
#[ignore]
fn london_thin_plate_every_face_1024() {
    for (label, faces, t) in require!(london_sets()) {
        check_set(label, &faces, &t, &kernels()[..1], 1024, 1);
    }
}

/// Every kernel on the benchmark's 1024² canvas, every 34th London face
/// (three per set): the large-canvas counterpart of the 256² check of the
/// other kernels (~25 s in release mode on two cores).
#[test]
fn london_every_kernel_1024_every_34th_face() {
    for (label, faces, t) in require!(london_sets()) {
        check_set(label, &faces, &t, &kernels(), 1024, 34);
    }
}

#[test]
fn synthetic_set_every_face_every_kernel() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic");
    let faces = read(&dir.join("landmarks.csv"));
    assert_eq!(faces.len(), 8);
    let t = TemplateSpec::File(dir.join("template.csv"));
    check_set("synthetic", &faces, &t, &kernels(), 256, 1);
}
