//! The paper's warping tools: one-image warps, λ animations, Figure 1,
//! and the commands that expose them.

use crate::common;

use facenorm::landmarks::Point;
use facenorm::tools::animate::{frames, Sweep};
use facenorm::tools::figures::{fig1_anchors, figure1_panels, FIG1_MARGIN, FIG1_SIZE};
use facenorm::tools::grid::MARGIN_GREY;
use facenorm::tools::{fit_warp, warp_image, Anchors, WarpSpec};
use facenorm::transform::{Affine2, Kernel, Model, PerAnchor, RbfParams, Transform, Units};
use facenorm::warp::{warp_backward, Direction, WarpOptions};
use image::{DynamicImage, Rgb, RgbImage};
use std::path::{Path, PathBuf};
use std::process::Command;

fn synthetic_face() -> DynamicImage {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic/face.png");
    image::open(p).unwrap()
}

fn rbf(kernel: Kernel, lambda: f64, sigma: f64) -> Model {
    Model::Rbf(RbfParams {
        kernel,
        sigma: PerAnchor::Global(sigma),
        lambda: PerAnchor::Global(lambda),
        units: Units::Normalized { w: 1.0, h: 1.0 },
    })
}

fn all_kernels() -> Vec<(&'static str, Model)> {
    vec![
        ("thin-plate", rbf(Kernel::ThinPlate, 0.0, 0.1)),
        ("gaussian", rbf(Kernel::Gaussian, 0.0, 0.1)),
        (
            "multiquadric",
            rbf(
                Kernel::Multiquadric {
                    alpha: 0.5,
                    c: 0.05,
                },
                0.0,
                0.1,
            ),
        ),
        ("shifted-log", rbf(Kernel::ShiftedLog { c: 0.05 }, 0.0, 0.1)),
        ("power", rbf(Kernel::Power { alpha: 1.5 }, 0.0, 0.1)),
    ]
}

fn exact() -> WarpOptions {
    WarpOptions {
        max_map_error: 0.0,
        ..WarpOptions::default()
    }
}

/// Largest per-channel difference over pixels both images cover fully.
fn max_diff(a: &DynamicImage, b: &DynamicImage) -> (u8, usize) {
    let (a, b) = (a.to_rgba8(), b.to_rgba8());
    let mut m = 0u8;
    let mut n = 0;
    for (p, q) in a.pixels().zip(b.pixels()) {
        if p[3] == 255 && q[3] == 255 {
            n += 1;
            for k in 0..3 {
                m = m.max(p[k].abs_diff(q[k]));
            }
        }
    }
    (m, n)
}

fn mean_abs_diff(a: &DynamicImage, b: &DynamicImage) -> f64 {
    let (a, b) = (a.to_rgb8(), b.to_rgb8());
    let s: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, y)| x.abs_diff(*y) as u64)
        .sum();
    s as f64 / a.as_raw().len() as f64
}

#[test]
fn identity_anchors_give_the_image_itself() {
    let img = synthetic_face();
    let p = Point::new;
    let pts = vec![
        p(30.0, 40.0),
        p(200.0, 35.0),
        p(128.0, 128.0),
        p(50.0, 210.0),
        p(220.0, 200.0),
    ];
    let a = Anchors::new(pts.clone(), pts).unwrap();
    for (name, model) in all_kernels() {
        for dir in [Direction::Backward, Direction::Forward] {
            let mut spec = WarpSpec::new(model.clone());
            spec.direction = dir;
            let out = warp_image(&img, &a, &spec).unwrap();
            let (m, n) = max_diff(&out, &img);
            // Every interior pixel is compared; sampling at integer positions is exact
            // up to rounding (forward splatting samples through the triangles).
            assert!(n > 250 * 250, "{name} {dir:?}: only {n} covered");
            assert!(m <= 1, "{name} {dir:?}: max difference {m}");
        }
    }
}

#[test]
fn three_anchors_give_the_affine_warp_for_every_kernel() {
    let img = synthetic_face();
    let p = Point::new;
    let a = Anchors::new(
        vec![p(60.0, 70.0), p(190.0, 80.0), p(120.0, 200.0)],
        vec![p(70.0, 60.0), p(185.0, 95.0), p(110.0, 205.0)],
    )
    .unwrap();
    let affine = Affine2::fit_affine(&a.dst, &a.src).unwrap();
    let reference = warp_backward(&img, &Transform::Affine(affine), 256, 256, &exact()).unwrap();
    for (name, model) in all_kernels() {
        let mut spec = WarpSpec::new(model);
        spec.opts = exact();
        let out = warp_image(&img, &a, &spec).unwrap();
        let (m, n) = max_diff(&out, &reference);
        assert!(n > 40_000, "{name}: {n} pixels compared");
        assert!(m <= 1, "{name}: differs from the affine warp by {m}");
    }
}

/// A dark image with a small bright Gaussian blob at `c` (radius ~1 px).
fn marker_image(c: Point) -> DynamicImage {
    let img = RgbImage::from_fn(128, 128, |x, y| {
        let d2 = (x as f64 - c.x).powi(2) + (y as f64 - c.y).powi(2);
        let v = 30.0 + 220.0 * (-d2 / 1.5).exp();
        Rgb([v as u8, 30, 30])
    });
    DynamicImage::ImageRgb8(img)
}

/// Intensity-weighted centroid of the blob near `guess`.
fn centroid(img: &DynamicImage, guess: Point) -> Point {
    let rgb = img.to_rgba8();
    let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
    // A small window: the warp bends the blob's tails, not its peak.
    let (gx, gy) = (guess.x.round() as i64, guess.y.round() as i64);
    for y in gy - 3..=gy + 3 {
        for x in gx - 3..=gx + 3 {
            let v = rgb.get_pixel(x as u32, y as u32)[0] as f64 - 30.0;
            if v > 0.0 {
                sx += v * x as f64;
                sy += v * y as f64;
                sw += v;
            }
        }
    }
    Point::new(sx / sw, sy / sw)
}

#[test]
fn a_moved_anchor_carries_its_neighbourhood() {
    let p = Point::new;
    let src = vec![
        p(20.0, 20.0),
        p(108.0, 20.0),
        p(20.0, 108.0),
        p(108.0, 108.0),
        p(60.3, 58.7),
    ];
    let mut dst = src.clone();
    dst[4] = p(69.6, 66.2);
    let a = Anchors::new(src.clone(), dst.clone()).unwrap();
    let img = marker_image(src[4]);
    let before = centroid(&img, src[4]);
    assert!((before - src[4]).norm() < 0.1, "marker at {before}");
    for (name, model) in all_kernels() {
        for dir in [Direction::Backward, Direction::Forward] {
            let mut spec = WarpSpec::new(model.clone());
            spec.direction = dir;
            let out = warp_image(&img, &a, &spec).unwrap();
            let c = centroid(&out, dst[4]);
            let e = (c - dst[4]).norm();
            assert!(
                e < 0.5,
                "{name} {dir:?}: marker lands at {c}, {e:.3} px from {}",
                dst[4]
            );
        }
    }
}

#[test]
fn gaussian_is_affine_far_from_anchors_and_thin_plate_is_not() {
    let a = fig1_anchors();
    let (w, h) = (FIG1_SIZE, FIG1_SIZE);
    let sigma = 0.05; // 12.8 px on the 256 px canvas
    let sigma_px = sigma * w as f64;
    const K: f64 = 3.0; // the stated multiple of σ
    let far = |q: Point| a.dst.iter().all(|d| (q - d).norm() > K * sigma_px);
    let worst = |t: &Transform| {
        let Transform::Rbf(m) = t else {
            panic!("not a radial map")
        };
        let aff = m.affine_part();
        let mut worst: f64 = 0.0;
        let mut n = 0;
        for y in 0..h {
            for x in 0..w {
                let q = Point::new(x as f64, y as f64);
                if far(q) {
                    n += 1;
                    worst = worst.max((t.apply(q) - aff.apply(q)).norm());
                }
            }
        }
        (worst, n)
    };
    let g = fit_warp(
        &a,
        &rbf(Kernel::Gaussian, 0.0, sigma),
        Direction::Backward,
        w,
        h,
        0.0,
    )
    .unwrap();
    let (wg, n) = worst(&g);
    assert!(n > 40_000, "{n} far pixels");
    assert!(
        wg < 0.5,
        "Gaussian: {wg:.3} px from its affine part beyond {K}σ"
    );
    let t = fit_warp(
        &a,
        &rbf(Kernel::ThinPlate, 0.0, 0.1),
        Direction::Backward,
        w,
        h,
        0.0,
    )
    .unwrap();
    let (wt, _) = worst(&t);
    assert!(wt > 2.0, "thin-plate: only {wt:.3} px from its affine part");
}

#[test]
fn lambda_animation_goes_from_least_squares_affine_to_exact() {
    let img = synthetic_face();
    let p = Point::new;
    let src = vec![
        p(40.0, 40.0),
        p(216.0, 40.0),
        p(40.0, 216.0),
        p(216.0, 216.0),
        p(100.0, 184.0),
        p(156.0, 184.0),
        p(128.0, 90.0),
    ];
    let mut dst = src.clone();
    dst[4] = p(94.0, 172.0);
    dst[5] = p(162.0, 172.0);
    dst[6] = p(128.0, 80.0);
    let a = Anchors::new(src, dst).unwrap();
    let lambdas = vec![1e4, 1.0, 0.1, 0.03, 0.01, 0.003, 0.0];
    let spec = WarpSpec::new(rbf(Kernel::Gaussian, 0.0, 0.1));
    let fr = frames(&img, &a, &spec, &Sweep::Lambdas(lambdas.clone())).unwrap();
    assert_eq!(fr.len(), lambdas.len());
    // Starts near the least-squares affine warp (DST → SRC for backward mapping).
    let ls = Affine2::fit_affine(&a.dst, &a.src).unwrap();
    let affine = warp_backward(
        &img,
        &Transform::Affine(ls),
        256,
        256,
        &WarpOptions::default(),
    )
    .unwrap();
    let start = mean_abs_diff(&fr[0], &affine);
    assert!(
        start < 0.5,
        "first frame differs from the least-squares affine warp by {start}"
    );
    // Ends at the exact warp.
    let exact_warp = warp_image(&img, &a, &spec).unwrap();
    assert_eq!(fr[fr.len() - 1], exact_warp);
    // Monotone: the frames' distance to the exact warp never grows, and so
    // does the largest anchor residual of their maps.
    let d: Vec<f64> = fr.iter().map(|f| mean_abs_diff(f, &exact_warp)).collect();
    for k in 1..d.len() {
        assert!(
            d[k] <= d[k - 1] + 1e-9,
            "distance to the exact warp grows at frame {k}: {d:?}"
        );
    }
    assert!(d[0] > 2.0, "the animation hardly moves: {d:?}");
    let resid: Vec<f64> = lambdas
        .iter()
        .map(|&l| {
            let t = fit_warp(
                &a,
                &rbf(Kernel::Gaussian, l, 0.1),
                Direction::Backward,
                256,
                256,
                0.0,
            )
            .unwrap();
            a.dst
                .iter()
                .zip(&a.src)
                .map(|(d, s)| (t.apply(*d) - s).norm())
                .fold(0.0, f64::max)
        })
        .collect();
    for k in 1..resid.len() {
        assert!(resid[k] <= resid[k - 1] + 1e-9, "residuals {resid:?}");
    }
    assert!(resid[resid.len() - 1] < 1e-6);
}

#[test]
fn anchor_frames_start_at_the_image_and_end_at_the_warp() {
    let img = synthetic_face();
    let p = Point::new;
    let src = vec![
        p(40.0, 40.0),
        p(216.0, 40.0),
        p(40.0, 216.0),
        p(216.0, 216.0),
        p(128.0, 170.0),
    ];
    let mut dst = src.clone();
    dst[4] = p(128.0, 160.0);
    let a = Anchors::new(src, dst).unwrap();
    let spec = WarpSpec::new(rbf(Kernel::ThinPlate, 0.0, 0.1));
    let fr = frames(&img, &a, &spec, &Sweep::Frames(4)).unwrap();
    assert_eq!(fr.len(), 4);
    assert!(max_diff(&fr[0], &img).0 <= 1);
    assert_eq!(fr[3], warp_image(&img, &a, &spec).unwrap());
    assert!(frames(&img, &a, &spec, &Sweep::Frames(1)).is_err());
}

#[test]
fn figure1_keeps_fixed_anchors_and_stays_on_the_canvas() {
    let panels = figure1_panels().unwrap();
    assert_eq!(panels.len(), 9);
    let source = panels[0].image.to_rgba8();
    let a = fig1_anchors();
    let fixed: Vec<Point> = a
        .src
        .iter()
        .zip(&a.dst)
        .filter(|(s, d)| s == d)
        .map(|(s, _)| *s)
        .collect();
    assert_eq!(fixed.len(), 4);
    for p in &panels[1..] {
        let img = p.image.to_rgba8();
        assert_eq!(img.dimensions(), (FIG1_SIZE, FIG1_SIZE));
        // Fixed anchors stay fixed where the map interpolates (λ = 0): the
        // pixels around each show the source's cell.
        if p.params.contains("λ = 0") {
            for f in &fixed {
                for (dx, dy) in [(3i64, 3i64), (-3, 3), (3, -3), (-3, -3)] {
                    let (x, y) = ((f.x as i64 + dx) as u32, (f.y as i64 + dy) as u32);
                    let (o, s) = (img.get_pixel(x, y), source.get_pixel(x, y));
                    assert!(
                        o[0].abs_diff(s[0]) < 60,
                        "{}: pixel ({x},{y}) is {} not {}",
                        p.name,
                        o[0],
                        s[0]
                    );
                }
            }
        }
        // The board stays inside the canvas: the outermost ring is margin or
        // uncovered, never board black or white.
        let (w, h) = img.dimensions();
        for (x, y) in (0..w)
            .flat_map(|x| [(x, 0), (x, h - 1)])
            .chain((0..h).flat_map(|y| [(0, y), (w - 1, y)]))
        {
            let px = img.get_pixel(x, y);
            assert!(
                px[3] < 128 || px[0].abs_diff(MARGIN_GREY) < 40,
                "{}: board reaches the edge at ({x},{y}): {:?}",
                p.name,
                px.0
            );
        }
        // ...and it is still most of the picture.
        let board = img
            .pixels()
            .filter(|q| q[3] > 128 && q[0].abs_diff(MARGIN_GREY) > 40)
            .count();
        let area = ((FIG1_SIZE - 2 * FIG1_MARGIN) as usize).pow(2);
        assert!(
            board as f64 > 0.8 * area as f64,
            "{}: board covers {board} of {area}",
            p.name
        );
    }
}

// ---- the commands ----

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_facenorm"))
}

fn face_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic/face.png")
}

#[test]
fn warp_command_takes_pairs_and_point_files_alike() {
    let d = tempfile::tempdir().unwrap();
    let pairs = d.path().join("moves.csv");
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,40,40\n216,40,216,40\n40,216,40,216\n216,216,216,216\n128,170,128,158\n",
    )
    .unwrap();
    std::fs::write(
        d.path().join("src.csv"),
        "x,y\n40,40\n216,40\n40,216\n216,216\n128,170\n",
    )
    .unwrap();
    std::fs::write(
        d.path().join("dst.csv"),
        "x,y\n40,40\n216,40\n40,216\n216,216\n128,158\n",
    )
    .unwrap();
    let a = d.path().join("a.png");
    let b = d.path().join("b.png");
    let st = bin()
        .arg("warp")
        .arg(face_path())
        .arg("--pairs")
        .arg(&pairs)
        .arg("--kernel")
        .arg("gaussian")
        .arg("--sigma")
        .arg("0.1")
        .arg("--out")
        .arg(&a)
        .status()
        .unwrap();
    assert!(st.success());
    let st = bin()
        .arg("warp")
        .arg(face_path())
        .arg("--from")
        .arg(d.path().join("src.csv"))
        .arg("--to")
        .arg(d.path().join("dst.csv"))
        .args(["--kernel", "gaussian", "--sigma", "0.1", "--out"])
        .arg(&b)
        .status()
        .unwrap();
    assert!(st.success());
    let (ia, ib) = (image::open(&a).unwrap(), image::open(&b).unwrap());
    assert_eq!(ia, ib);
    assert!(ia.color().has_alpha(), "alpha = coverage is kept in PNG");
    assert!(
        mean_abs_diff(&ia, &synthetic_face()) > 0.05,
        "the warp moved nothing"
    );
    // Normalised units: the same warp on a 2× canvas looks the same.
    let big = d.path().join("big.png");
    let pairs2 = d.path().join("moves2.csv");
    std::fs::write(&pairs2, "x,y,u,v\n80.5,80.5,80.5,80.5\n432.5,80.5,432.5,80.5\n80.5,432.5,80.5,432.5\n432.5,432.5,432.5,432.5\n256.5,340.5,256.5,316.5\n").unwrap();
    let face2 = d.path().join("face2.png");
    synthetic_face()
        .resize_exact(512, 512, image::imageops::FilterType::Triangle)
        .save(&face2)
        .unwrap();
    let st = bin()
        .arg("warp")
        .arg(&face2)
        .arg("--pairs")
        .arg(&pairs2)
        .args(["--kernel", "gaussian", "--sigma", "0.1", "--out"])
        .arg(&big)
        .status()
        .unwrap();
    assert!(st.success());
    let small =
        image::open(&big)
            .unwrap()
            .resize_exact(256, 256, image::imageops::FilterType::Triangle);
    let m = mean_abs_diff(&small, &ia);
    assert!(m < 2.0, "2× canvas differs by {m} per channel");
    // Per-anchor λ of the wrong length is reported.
    let lam = d.path().join("lambda.txt");
    std::fs::write(&lam, "lambda\n0\n0\n").unwrap();
    let out = bin()
        .arg("warp")
        .arg(face_path())
        .arg("--pairs")
        .arg(&pairs)
        .arg("--lambda")
        .arg(&lam)
        .arg("--out")
        .arg(d.path().join("c.png"))
        .output()
        .unwrap();
    common::assert_exit(&out, 1);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("per anchor"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // No anchors: a usage error.
    let out = bin()
        .arg("warp")
        .arg(face_path())
        .arg("--out")
        .arg(d.path().join("c.png"))
        .output()
        .unwrap();
    common::assert_exit(&out, 2);
}

#[test]
fn animate_refuses_more_frames_than_memory_holds() {
    let d = tempfile::tempdir().unwrap();
    let pairs = d.path().join("moves.csv");
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,40,40\n216,40,216,40\n40,216,40,216\n128,170,128,158\n",
    )
    .unwrap();
    // 100 000 frames of 4096² are 20 TB, held at once: refused up front.
    let out = bin()
        .arg("animate")
        .arg(face_path())
        .arg("--pairs")
        .arg(&pairs)
        .args(["--frames", "100000", "--size", "4096x4096", "--out"])
        .arg(d.path().join("a.gif"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("an animation of 100000 frames of 4096×4096")
            && err.contains("choose fewer frames"),
        "{err}"
    );
    assert!(!d.path().join("a_gif_frames").exists());
}

#[test]
fn animate_command_writes_frames_and_an_animation() {
    let d = tempfile::tempdir().unwrap();
    let pairs = d.path().join("moves.csv");
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,40,40\n216,40,216,40\n40,216,40,216\n216,216,216,216\n128,170,128,158\n",
    )
    .unwrap();
    let gif = d.path().join("anim.gif");
    let st = bin()
        .arg("animate")
        .arg(face_path())
        .arg("--pairs")
        .arg(&pairs)
        .args(["--kernel", "gaussian", "--lambdas", "1,0.01,0", "--out"])
        .arg(&gif)
        .status()
        .unwrap();
    assert!(st.success());
    let frames_dir = d.path().join("anim_gif_frames");
    for k in 0..3 {
        assert!(frames_dir.join(format!("frame_{k:03}.png")).is_file());
    }
    assert!(!frames_dir.join("frame_003.png").exists());
    let apng = d.path().join("anim.apng");
    let st = bin()
        .arg("animate")
        .arg(face_path())
        .arg("--pairs")
        .arg(&pairs)
        .args(["--frames", "3", "--frames-dir"])
        .arg(d.path().join("f2"))
        .arg("--out")
        .arg(&apng)
        .status()
        .unwrap();
    assert!(st.success());
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&apng).unwrap()));
    assert_eq!(
        dec.read_info()
            .unwrap()
            .info()
            .animation_control()
            .unwrap()
            .num_frames,
        3
    );
    // Morph between the face and one of its copies.
    let syn = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic");
    let lb = d.path().join("copy00.csv");
    // copy00's landmarks: the first row of the wide CSV, as x,y.
    let text = std::fs::read_to_string(syn.join("landmarks.csv")).unwrap();
    let row: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
    let mut s = String::from("x,y\n");
    for k in 0..25 {
        s.push_str(&format!("{},{}\n", row[1 + 2 * k], row[2 + 2 * k]));
    }
    std::fs::write(&lb, s).unwrap();
    // The face morphed into copy00, whose landmarks are `lb`, into `out`.
    let morph_to = |lb: &std::path::Path, out: &std::path::Path| {
        bin()
            .arg("animate")
            .arg(face_path())
            .arg("--landmarks")
            .arg(syn.join("template.csv"))
            .arg("--morph")
            .arg(syn.join("copy00.png"))
            .arg("--morph-landmarks")
            .arg(lb)
            .args(["--frames", "3", "--out"])
            .arg(out)
            .output()
            .unwrap()
    };
    let out = morph_to(&lb, &d.path().join("morph.gif"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Landmarks of a larger photograph for B: refused, naming the file.
    let far = d.path().join("far.csv");
    let scaled: String = std::fs::read_to_string(&lb)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            format!("{},{}\n", 6.0 * v[0], 6.0 * v[1])
        })
        .collect();
    std::fs::write(&far, format!("x,y\n{scaled}")).unwrap();
    let out = morph_to(&far, &d.path().join("far.gif"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("far.csv") && err.contains("far outside"),
        "{err}"
    );
    assert!(!d.path().join("far.gif").exists());
    let mid = image::open(d.path().join("morph_gif_frames/frame_001.png")).unwrap();
    let first = image::open(d.path().join("morph_gif_frames/frame_000.png")).unwrap();
    assert!(
        mean_abs_diff(&mid, &first) > 0.5,
        "the morph does not change"
    );
    // Neither --lambdas nor --frames: usage error.
    let out = bin()
        .arg("animate")
        .arg(face_path())
        .arg("--pairs")
        .arg(&pairs)
        .arg("--out")
        .arg(d.path().join("x.gif"))
        .output()
        .unwrap();
    common::assert_exit(&out, 2);
}

#[test]
fn animations_of_one_stem_keep_their_frames_apart() {
    // an.gif then an.apng: each keeps its own frames folder; a shorter
    // animation written again into a folder leaves no stale frames.
    let d = tempfile::tempdir().unwrap();
    let pairs = d.path().join("moves.csv");
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,40,40\n216,40,216,40\n40,216,40,216\n216,216,216,216\n128,170,128,158\n",
    )
    .unwrap();
    let animate = |out: &str, n: &str| {
        let o = bin()
            .arg("animate")
            .arg(face_path())
            .arg("--pairs")
            .arg(&pairs)
            .args(["--size", "64x64", "--frames", n, "--out"])
            .arg(d.path().join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let frames_in = |dir: &str| {
        let mut v: Vec<String> = std::fs::read_dir(d.path().join(dir))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    let said = animate("an.gif", "4");
    assert!(said.contains("an_gif_frames"), "{said}");
    let gif_frame = std::fs::read(d.path().join("an_gif_frames/frame_003.png")).unwrap();
    animate("an.apng", "2");
    assert_eq!(
        frames_in("an_apng_frames"),
        ["frame_000.png", "frame_001.png"]
    );
    // The GIF's frames are untouched by the APNG.
    assert_eq!(frames_in("an_gif_frames").len(), 4);
    assert_eq!(
        std::fs::read(d.path().join("an_gif_frames/frame_003.png")).unwrap(),
        gif_frame
    );
    assert!(!d.path().join("an_frames").exists());
    // Written again with fewer frames: the folder holds only the new ones.
    animate("an.gif", "3");
    assert_eq!(
        frames_in("an_gif_frames"),
        ["frame_000.png", "frame_001.png", "frame_002.png"]
    );
}

/// A London face's 189-point .tem and a copy moved by a smooth field
/// (points that coincide still coincide), as x,y CSVs.
fn london_moves(dir: &std::path::Path) -> Option<(PathBuf, PathBuf, PathBuf)> {
    let faces = common::faces("frl_london_neutral")?;
    let tem = faces.join("001_03.tem");
    let shape = facenorm::landmarks::read_shape(&tem).unwrap();
    assert_eq!(shape.len(), 189);
    let mut moved = String::from("x,y\n");
    for p in &shape.points {
        let (dx, dy) = (3.0 * (p.y / 80.0).sin(), 2.0 * (p.x / 90.0).cos());
        moved.push_str(&format!("{},{}\n", p.x + dx, p.y + dy));
    }
    let to = dir.join("moved.csv");
    std::fs::write(&to, moved).unwrap();
    Some((faces.join("001_03.jpg"), tem, to))
}

#[test]
fn warp_of_a_real_tem_works_with_default_options() {
    // WebMorph .tem files put points on top of each other (closed lips,
    // irises under the lids): the default --merge-distance must merge them.
    let d = tempfile::tempdir().unwrap();
    let (image, tem, to) = require!(london_moves(d.path()));
    let out = d.path().join("w.png");
    // `facenorm warp` of the face from its .tem to the moved points.
    let warp = |extra: &[&str], out: &Path| {
        let o = bin()
            .arg("warp")
            .arg(&image)
            .arg("--from")
            .arg(&tem)
            .arg("--to")
            .arg(&to)
            .args(extra)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let t = std::time::Instant::now();
    warp(&[], &out);
    eprintln!("warp of 001_03.jpg: {:.2?}", t.elapsed());
    let w = image::open(&out).unwrap();
    assert_eq!((w.width(), w.height()), (1350, 1350));
    // A move of a few px keeps the face where it was: the centre is covered
    // and close to the input.
    let (a, b) = (image::open(&image).unwrap().to_rgba8(), w.to_rgba8());
    let c = b.get_pixel(675, 675);
    assert_eq!(c[3], 255);
    let diff = (0..3)
        .map(|k| (a.get_pixel(675, 675)[k] as i32 - c[k] as i32).abs())
        .max()
        .unwrap();
    assert!(diff < 40, "centre pixel moved too far: {diff}");

    // At distance 0 the exact duplicate (points 2 and 20) is still merged,
    // and the pairs 1 px apart are fitted as they are.
    warp(&["--merge-distance", "0"], &d.path().join("w0.png"));
}

#[test]
fn grid_and_overlay_grid_take_a_real_tem_by_default() {
    let d = tempfile::tempdir().unwrap();
    let (image, tem, to) = require!(london_moves(d.path()));
    let o = bin()
        .arg("grid")
        .args(["--size", "1350x1350", "--from"])
        .arg(&tem)
        .arg("--to")
        .arg(&to)
        .arg("--out")
        .arg(d.path().join("g.png"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .arg("overlay")
        .arg(&image)
        .arg("--landmarks")
        .arg(&tem)
        .args(["--grid", "40", "--from"])
        .arg(&tem)
        .arg("--to")
        .arg(&to)
        .arg("--out")
        .arg(d.path().join("o.png"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.path().join("o.png").is_file());
}

#[test]
fn blend_overlay_and_grid_commands() {
    let d = tempfile::tempdir().unwrap();
    let syn = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic");
    let out = d.path().join("blend.png");
    let st = bin()
        .arg("blend")
        .arg(syn.join("face.png"))
        .arg(syn.join("copy01.png"))
        .args(["--weights", "1,0", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    assert!(
        max_diff(&image::open(&out).unwrap(), &synthetic_face()).0 <= 1,
        "weight 0 ignores the second image"
    );
    let jpg = d.path().join("blend.jpg");
    assert!(bin()
        .arg("blend")
        .arg(syn.join("face.png"))
        .arg(syn.join("copy01.png"))
        .arg("--out")
        .arg(&jpg)
        .status()
        .unwrap()
        .success());
    let st = bin()
        .arg("blend")
        .arg(syn.join("face.png"))
        .arg(syn.join("copy01.png"))
        .args(["--weights", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    common::assert_exit(&st, 2);
    // Images of two sizes: the error names the files.
    let small = d.path().join("small.png");
    synthetic_face().thumbnail(64, 64).save(&small).unwrap();
    let err = common::stderr_of(
        bin()
            .arg("blend")
            .arg(syn.join("face.png"))
            .arg(&small)
            .arg("--out")
            .arg(d.path().join("two.png")),
        1,
    );
    assert!(
        err.contains("small.png: is 64×64, but") && err.contains("face.png is 256×256"),
        "{err}"
    );

    let ov = d.path().join("overlay.png");
    let st = bin()
        .arg("overlay")
        .arg(syn.join("face.png"))
        .arg("--landmarks")
        .arg(syn.join("template.csv"))
        .args(["--numbers", "--grid", "32", "--out"])
        .arg(&ov)
        .status()
        .unwrap();
    assert!(st.success());
    let o = image::open(&ov).unwrap().to_rgb8();
    let base = synthetic_face().to_rgb8();
    // A marker is drawn at landmark 0 (the left pupil, 96,116) in the marker colour.
    let px = o.get_pixel(96 + 2, 116);
    assert!(px[0] > 200 && px[1] < 80, "{px:?}");
    assert_ne!(o, base);

    let g = d.path().join("grid.png");
    let pairs = d.path().join("moves.csv");
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,40,40\n160,40,160,40\n40,160,40,160\n160,160,160,160\n100,100,110,90\n",
    )
    .unwrap();
    let st = bin()
        .args(["grid", "--size", "200x200", "--pairs"])
        .arg(&pairs)
        .args(["--pattern", "lines", "--cell", "20", "--out"])
        .arg(&g)
        .status()
        .unwrap();
    assert!(st.success());
    let gi = image::open(&g).unwrap().to_rgba8();
    assert_eq!(gi.dimensions(), (200, 200));
    // Fixed anchor (40,40) sits on a grid line crossing, and stays dark.
    assert!(gi.get_pixel(40, 40)[0] < 100);
}

#[test]
fn figures_command_writes_the_page_and_its_images() {
    let faces = require!(common::faces("frl_london_neutral"));
    let d = tempfile::tempdir().unwrap();
    let out = bin()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["figures", "--out"])
        .arg(d.path())
        .arg("--faces")
        .arg(faces.parent().unwrap())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let page = std::fs::read_to_string(d.path().join("README.md")).unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    for name in [
        "fig1_montage.png",
        "galton_montage.jpg",
        "lambda_animation.gif",
        "lambda_montage.jpg",
        "morph_continuum.jpg",
        "overlay_synthetic.png",
    ] {
        assert!(d.path().join(name).is_file(), "{name} missing");
        assert!(page.contains(name), "{name} not on the page");
        assert!(stdout.contains(name), "{name} not reported");
    }
}

#[test]
fn animate_overwrites_no_input_with_the_animation_or_a_frame() {
    // --out B.png replaced face B of a morph, and a --frames-dir holding
    // the inputs as frame_NNN.png had them overwritten (or removed as
    // stale frames): only IMAGE was checked.
    let syn = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic");
    let d = tempfile::tempdir().unwrap();
    let b = d.path().join("b.png");
    std::fs::copy(syn.join("copy00.png"), &b).unwrap();
    let fr = d.path().join("fr");
    std::fs::create_dir_all(&fr).unwrap();
    let (f0, f4) = (fr.join("frame_000.png"), fr.join("frame_004.png"));
    std::fs::copy(face_path(), &f0).unwrap();
    std::fs::copy(syn.join("copy00.png"), &f4).unwrap();
    let text = std::fs::read_to_string(syn.join("landmarks.csv")).unwrap();
    let row: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
    let lb = d.path().join("lb.csv");
    let pts: String = (0..25)
        .map(|k| format!("{},{}\n", row[1 + 2 * k], row[2 + 2 * k]))
        .collect();
    std::fs::write(&lb, format!("x,y\n{pts}")).unwrap();
    let before = |p: &Path| std::fs::read(p).unwrap();
    let (b0, f00, f40) = (before(&b), before(&f0), before(&f4));
    // A morph of `a` into `b`, written to `out`, frames in `dir`.
    let morph = |a: &Path, b: &Path, out: &Path, dir: Option<&Path>| {
        let mut c = bin();
        c.arg("animate")
            .arg(a)
            .arg("--landmarks")
            .arg(syn.join("template.csv"))
            .arg("--morph")
            .arg(b)
            .arg("--morph-landmarks")
            .arg(&lb)
            .args(["--frames", "3", "--out"])
            .arg(out);
        if let Some(dir) = dir {
            c.arg("--frames-dir").arg(dir);
        }
        c.output().unwrap()
    };
    let o = morph(&face_path(), &b, &b, None);
    common::assert_exit(&o, 2);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("would overwrite the input") && err.contains("b.png"),
        "{err}"
    );
    let gif = d.path().join("an.gif");
    for (a, b) in [(&f0, &b), (&face_path(), &f4)] {
        let o = morph(a, b, &gif, Some(&fr));
        common::assert_exit(&o, 2);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("frames folder") && err.contains("choose another --frames-dir"),
            "{err}"
        );
    }
    assert_eq!(before(&b), b0);
    assert_eq!(before(&f0), f00);
    assert_eq!(before(&f4), f40);
    assert!(!gif.exists());
    // The same folder is fine when no input lies in it as a frame.
    let o = morph(&face_path(), &b, &gif, Some(&fr));
    common::assert_exit(&o, 0);
}

#[test]
fn a_landmark_file_given_as_pairs_says_what_a_pairs_file_is() {
    // It said only "missing column y".
    let d = tempfile::tempdir().unwrap();
    let tem = d.path().join("face.tem");
    std::fs::write(&tem, "3\n10 10\n200 10\n10 200\n").unwrap();
    let o = bin()
        .arg("warp")
        .arg(face_path())
        .arg("--pairs")
        .arg(&tem)
        .arg("--out")
        .arg(d.path().join("w.png"))
        .output()
        .unwrap();
    common::assert_exit(&o, 1);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("face.tem:1")
            && err.contains("columns x,y,u,v")
            && err.contains("--from SRC --to DST"),
        "{err}"
    );
}

#[test]
fn overlay_warns_of_landmarks_off_the_image() {
    // All off the image: exit 0 and no word, the output the image alone.
    let d = tempfile::tempdir().unwrap();
    let off = d.path().join("off.csv");
    std::fs::write(&off, "x,y\n1000,1000\n2000,20\n100,100\n").unwrap();
    let o = bin()
        .arg("overlay")
        .arg(face_path())
        .arg("--landmarks")
        .arg(&off)
        .arg("--out")
        .arg(d.path().join("o.png"))
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning: 2 of the 3 points of") && err.contains("256×256"),
        "{err}"
    );
    let syn = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic");
    let o = bin()
        .arg("overlay")
        .arg(face_path())
        .arg("--landmarks")
        .arg(syn.join("template.csv"))
        .arg("--out")
        .arg(d.path().join("p.png"))
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("outside"));
}

#[test]
fn a_morph_takes_the_merge_distance_it_is_given() {
    // It raised --merge-distance to 0.5 without a word: 0 merged anchors
    // 0.1 px apart all the same.
    let syn = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic");
    let d = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(syn.join("template.csv")).unwrap();
    let first: Vec<f64> = text
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    // A point 4.2 px right of landmark 0 in A and 4 px left in B: halfway,
    // 0.1 px from it, where 0.5 merges them and 0 does not.
    let la = d.path().join("la.csv");
    let lb = d.path().join("lb.csv");
    std::fs::write(&la, format!("{text}{},{}\n", first[0] + 4.2, first[1])).unwrap();
    std::fs::write(&lb, format!("{text}{},{}\n", first[0] - 4.0, first[1])).unwrap();
    let frame = |merge: &str| {
        let dir = d.path().join(format!("f{merge}"));
        let o = bin()
            .arg("animate")
            .arg(face_path())
            .arg("--landmarks")
            .arg(&la)
            .arg("--morph")
            .arg(face_path())
            .arg("--morph-landmarks")
            .arg(&lb)
            .args(["--frames", "3", "--merge-distance", merge])
            .arg("--frames-dir")
            .arg(&dir)
            .arg("--out")
            .arg(d.path().join(format!("m{merge}.gif")))
            .output()
            .unwrap();
        common::assert_exit(&o, 0);
        image::open(dir.join("frame_001.png")).unwrap()
    };
    let (exact, merged) = (frame("0"), frame("0.5"));
    assert!(
        mean_abs_diff(&exact, &merged) > 0.0,
        "--merge-distance 0 and 0.5 gave the same morph"
    );
}
