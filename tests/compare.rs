//! `facenorm compare` on the London set and on the synthetic set, and the
//! piecewise-affine map on real landmarks.

use crate::common;

use facenorm::compare::{self, parse_modes, CompareJob, HeldOut};
use facenorm::composite::Background;
use facenorm::landmarks::{read_path, ReadOptions};
use facenorm::pipeline::{LoadOptions, TemplateSpec};
use facenorm::template::Template;
use facenorm::transform::{fit, Affine2, Model, Transform};
use facenorm::warp::WarpOptions;
use facenorm::Point;
use std::path::{Path, PathBuf};

fn job(
    landmarks: &Path,
    template: TemplateSpec,
    size: u32,
    modes: &str,
    held: HeldOut,
    out: &Path,
) -> CompareJob {
    CompareJob {
        landmarks: landmarks.to_path_buf(),
        images: None,
        template,
        size: Some((size, size)),
        points: "all".into(),
        modes: Some(parse_modes(modes).unwrap()),
        held_out: held,
        warp: WarpOptions::default(),
        merge_distance: 0.5,
        background: Background::MeanBorder,
        load: LoadOptions::default(),
        out: out.to_path_buf(),
        worst: 2,
        thumb_width: 120,
        smooth_step: 8.0,
        progress: false,
    }
}

/// The first `n` faces of a folder of `.tem` + `.jpg` pairs, copied into `to`.
fn subset(dir: &Path, n: usize, to: &Path) {
    let mut tems: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "tem"))
        .collect();
    tems.sort();
    assert!(
        tems.len() >= n,
        "{} has {} faces",
        dir.display(),
        tems.len()
    );
    for t in &tems[..n] {
        for p in [t.clone(), t.with_extension("jpg")] {
            std::fs::copy(&p, to.join(p.file_name().unwrap())).unwrap();
        }
    }
}

fn synthetic() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/synthetic")
}

/// Reads a CSV into its header and rows.
fn read_csv(p: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(p).unwrap();
    let head = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|x| x.unwrap().iter().map(String::from).collect())
        .collect();
    (head, rows)
}

#[test]
fn london_heldout_orders_tps_affine_similarity_and_tps_is_sharper() {
    let dir = require!(common::faces("frl_london_neutral"));
    let out = tempfile::tempdir().unwrap();
    let j = job(
        &dir,
        TemplateSpec::Builtin("frl189".into()),
        256,
        "similarity:eyes,affine,tps",
        HeldOut::Split("eyes-mouth".into()),
        out.path(),
    );
    let s = compare::run(&j).unwrap();
    assert_eq!(s.faces, 102);
    let (sim, aff, tps) = (&s.modes[0], &s.modes[1], &s.modes[2]);
    for m in &s.modes {
        assert_eq!((m.ok, m.failed), (102, 0), "{}", m.mode.label);
    }
    eprintln!(
        "held-out rms (eyes-mouth → rest, 256 px canvas): similarity:eyes {:.3}, affine {:.3}, tps {:.3} px; sharpness (mean gradient) similarity:eyes {:.3}, tps {:.3}",
        sim.heldout_mean, aff.heldout_mean, tps.heldout_mean, sim.sharpness.gradient, tps.sharpness.gradient
    );
    // Three alignment points: the thin-plate map through them is the
    // affine map through them, so tps = affine exactly (up to rounding);
    // the two-point similarity cannot follow the mouth and does worse.
    assert!(
        tps.heldout_mean <= aff.heldout_mean + 1e-6,
        "tps {} affine {}",
        tps.heldout_mean,
        aff.heldout_mean
    );
    assert!((tps.heldout_mean - aff.heldout_mean).abs() < 1e-6);
    assert!(
        aff.heldout_mean < sim.heldout_mean,
        "affine {} similarity {}",
        aff.heldout_mean,
        sim.heldout_mean
    );
    // Composites on all points (tps) against Galton's two points.
    assert!(
        tps.sharpness.gradient > 1.1 * sim.sharpness.gradient,
        "tps {:?} similarity:eyes {:?}",
        tps.sharpness,
        sim.sharpness
    );
    assert!(tps.sharpness.laplacian_var > sim.sharpness.laplacian_var);
    // Thin-plate through all points puts every landmark on the template
    // (merged near-coincident pairs keep half their spread).
    assert!(
        tps.spread_mean < 0.2 * sim.spread_mean,
        "{} {}",
        tps.spread_mean,
        sim.spread_mean
    );
    assert!(out.path().join("index.html").is_file());
}

#[test]
fn synthetic_report_has_a_row_per_mode_and_per_image_and_mode() {
    let out = tempfile::tempdir().unwrap();
    let modes = "similarity:0-1,affine,tps,tps:lambda=0.01,rbf:gaussian:sigma=0.2,piecewise-affine";
    let j = job(
        &synthetic().join("landmarks.csv"),
        TemplateSpec::File(synthetic().join("template.csv")),
        160,
        modes,
        HeldOut::Folds(4),
        out.path(),
    );
    let s = compare::run(&j).unwrap();
    let n_img = s.faces;
    assert_eq!(n_img, 8);
    let (head, rows) = read_csv(&out.path().join("summary.csv"));
    assert_eq!(rows.len(), 6);
    let labels: Vec<&str> = modes.split(',').collect();
    for (r, l) in rows.iter().zip(&labels) {
        assert_eq!(&r[0], l);
        assert_eq!(r[2], "8", "{l}: images_ok");
        assert_eq!(head.last().unwrap(), "warning");
        assert_eq!(
            r.last().unwrap(),
            "",
            "{l}: no warning on the synthetic set"
        );
        for (h, v) in head.iter().zip(r).skip(4).take(head.len() - 5) {
            let x: f64 = v.parse().unwrap_or_else(|_| panic!("{l} {h}: '{v}'"));
            assert!(x.is_finite(), "{l} {h}: {v}");
        }
    }
    let (head, rows) = read_csv(&out.path().join("per_image.csv"));
    assert_eq!(rows.len(), 6 * n_img);
    for r in &rows {
        assert_eq!(r.last().unwrap(), "", "error column: {r:?}");
        for (h, v) in head.iter().zip(r).skip(2).take(head.len() - 3) {
            let x: f64 = v.parse().unwrap_or_else(|_| panic!("{h}: '{v}' in {r:?}"));
            assert!(x.is_finite(), "{h}: {v}");
        }
    }
    // Every image and mode appears exactly once.
    for l in &labels {
        assert_eq!(rows.iter().filter(|r| r[1] == *l).count(), n_img);
    }
    // The synthetic copies are warps of one face: interpolating maps
    // predict held-out points better than a two-point similarity.
    let he = |l: &str| {
        s.modes
            .iter()
            .find(|m| m.mode.label == l)
            .unwrap()
            .heldout_mean
    };
    assert!(
        he("tps") < he("similarity:0-1"),
        "{} {}",
        he("tps"),
        he("similarity:0-1")
    );
    // Composites, plots, thumbnails and the page.
    for l in &s.modes {
        assert!(l.composite.is_file());
    }
    assert_eq!(s.thumbs.len(), 6 * 2);
    assert!(s.thumbs.iter().all(|t| t.path.is_file()));
    let html = std::fs::read_to_string(out.path().join("index.html")).unwrap();
    assert_eq!(html.matches("<tr class=\"mode-row").count(), 6);
    assert!(!html.contains("mode-row unreliable"));
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"));
    assert!(html.matches("<img ").count() >= 6 + 1 + 2 + 12);
    let svg = std::fs::read_to_string(out.path().join("plots/heldout.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("piecewise-affine"));
}

#[test]
fn cli_compare_runs_and_rejects_bad_modes() {
    let out = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_facenorm");
    let lm = synthetic().join("landmarks.csv");
    let tm = synthetic().join("template.csv");
    let base = |modes: &str| {
        let mut c = std::process::Command::new(bin);
        c.args(["compare", "-q", "--landmarks"])
            .arg(&lm)
            .arg("--template")
            .arg(&tm)
            .args(["--size", "96x96", "--folds", "3"]);
        if !modes.is_empty() {
            c.args(["--modes", modes]);
        }
        c.arg("--out").arg(out.path()).output().unwrap()
    };
    // The default modes on a template without an eyes set: similarity
    // falls back to all points, with a note, instead of failing.
    let def = base("");
    let err = String::from_utf8_lossy(&def.stderr);
    assert_eq!(def.status.code(), Some(0), "{err}");
    assert!(err.contains("no 'eyes' point set"), "{err}");
    let (_, rows) = read_csv(&out.path().join("summary.csv"));
    assert_eq!(rows.len(), 7);
    assert_eq!(rows[0][0], "similarity");
    assert!(!err.contains("not ranked"), "{err}");
    let bad = base("tps,spline");
    common::assert_exit(&bad, 2);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown family 'spline'"));
    let ok = base("affine,piecewise-affine");
    common::assert_exit(&ok, 0);
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(
        stdout.contains("piecewise-affine") && stdout.contains("held-out"),
        "{stdout}"
    );
    let (_, rows) = read_csv(&out.path().join("summary.csv"));
    assert_eq!(rows.len(), 2);
    // Landmarks with no face: a data failure (exit 1) naming the file.
    let empty = out.path().join("empty.csv");
    let header = std::fs::read_to_string(&lm).unwrap();
    std::fs::write(&empty, header.lines().next().unwrap().to_string() + "\n").unwrap();
    let err = common::stderr_of(
        std::process::Command::new(bin)
            .args(["compare", "-q", "--landmarks"])
            .arg(&empty)
            .arg("--template")
            .arg(&tm)
            .args(["--size", "96x96", "--out"])
            .arg(out.path().join("empty-report")),
        1,
    );
    assert!(
        err.contains("empty.csv") && err.contains("no readable faces"),
        "{err}"
    );
}

/// The affine map of one triangle, from its three vertices and targets.
fn tri_map(m: &facenorm::transform::PiecewiseAffine, t: [usize; 3]) -> Affine2 {
    let s: Vec<Point> = t.iter().map(|&i| m.vertices[i]).collect();
    let d: Vec<Point> = t.iter().map(|&i| m.targets[i]).collect();
    Affine2::fit_affine(&s, &d).unwrap()
}

#[test]
fn piecewise_affine_reproduces_landmarks_and_is_continuous_on_real_faces() {
    // Template → each synthetic face (25 distinct points), and template →
    // a London face (189 points, near-coincident pairs merged).
    let t = facenorm::landmarks::read_shape(&synthetic().join("template.csv")).unwrap();
    let set = read_path(&synthetic().join("landmarks.csv"), &ReadOptions::default()).unwrap();
    let mut cases: Vec<(Vec<Point>, Vec<Point>)> = set
        .faces
        .iter()
        .map(|f| (t.points.clone(), f.shape.points.clone()))
        .collect();
    if let Some(dir) = common::faces("frl_london_neutral") {
        let tl = Template::builtin("frl189").unwrap();
        let face = facenorm::landmarks::read_shape(&dir.join("001_03.tem")).unwrap();
        cases.push((tl.shape.points.clone(), face.points));
    }
    for (k, (src, dst)) in cases.iter().enumerate() {
        let Transform::PiecewiseAffine(m) = fit(&Model::PiecewiseAffine, src, dst).unwrap() else {
            panic!("not a piecewise-affine map")
        };
        // Every landmark exactly; merged groups go to the mean of their targets.
        let merged: Vec<usize> = m.merged.iter().flatten().copied().collect();
        for (i, (p, q)) in src.iter().zip(dst).enumerate() {
            if merged.contains(&i) {
                continue;
            }
            let e = (m.apply(*p) - q).norm();
            assert!(e < 1e-9, "case {k}, landmark {i}: off by {e}");
        }
        if k < set.faces.len() {
            assert!(m.merged.is_empty(), "synthetic points are distinct");
        }
        for g in &m.merged {
            let mean = g
                .iter()
                .fold(nalgebra::Vector2::zeros(), |a, &i| a + dst[i].coords)
                / g.len() as f64;
            let at = g
                .iter()
                .fold(nalgebra::Vector2::zeros(), |a, &i| a + src[i].coords)
                / g.len() as f64;
            assert!((m.apply(Point::from(at)).coords - mean).norm() < 1e-9);
        }
        // Continuity: at every edge midpoint, just either side of the edge,
        // the map agrees with the affine map of each triangle sharing it.
        let mut checked = 0;
        for t in &m.triangles {
            let a = tri_map(&m, *t);
            for e in 0..3 {
                let (p, q) = (m.vertices[t[e]], m.vertices[t[(e + 1) % 3]]);
                let mid = Point::from((p.coords + q.coords) / 2.0);
                let n = nalgebra::Vector2::new(q.y - p.y, p.x - q.x).normalize() * 1e-6;
                for x in [mid + n, mid - n, mid] {
                    let d = (m.apply(x) - a.apply(x)).norm();
                    // Off the triangle the map follows its neighbour, which
                    // agrees on the edge: the gap is O(|n| · |ΔJ|).
                    assert!(d < 1e-4, "case {k}: jump {d} at {x}");
                }
                checked += 1;
            }
        }
        assert_eq!(checked, 3 * m.triangles.len());
        // Exact inversion of every landmark.
        for p in src.iter().take(30) {
            let q = m.apply(*p);
            assert!((m.apply(m.invert_point(q).unwrap()) - q).norm() < 1e-8);
        }
    }
}

#[test]
fn default_modes_include_regularised_gaussians_at_two_widths() {
    let m = parse_modes(compare::DEFAULT_MODES).unwrap();
    let sigmas: Vec<f64> = m
        .iter()
        .filter_map(|m| match &m.model {
            Model::Rbf(p) if p.kernel == facenorm::transform::Kernel::Gaussian => {
                // λ = 0 on 189 real landmarks folds or is singular.
                assert!(
                    matches!(p.lambda, facenorm::transform::PerAnchor::Global(l) if l > 0.0),
                    "{}: {:?}",
                    m.label,
                    p.lambda
                );
                match p.sigma {
                    facenorm::transform::PerAnchor::Global(s) => Some(s),
                    _ => None,
                }
            }
            _ => None,
        })
        .collect();
    assert_eq!(sigmas, [0.05, 0.1]);
    assert!(m.iter().any(|m| m.label == "tps"));
    assert!(m.iter().any(|m| m.model == Model::PiecewiseAffine));
}

#[test]
fn london_default_modes_are_sane_and_a_folding_mode_is_never_best() {
    let dir = require!(common::faces("frl_london_neutral"));
    let faces = tempfile::tempdir().unwrap();
    subset(&dir, 12, faces.path());
    let out = tempfile::tempdir().unwrap();
    // The default list plus the old default, unregularised σ = 0.05.
    let modes = format!("{},rbf:gaussian:sigma=0.05", compare::DEFAULT_MODES);
    let j = job(
        faces.path(),
        TemplateSpec::Builtin("frl189".into()),
        160,
        &modes,
        HeldOut::Folds(5),
        out.path(),
    );
    let s = compare::run(&j).unwrap();
    assert_eq!(s.faces, 12);
    let n = s.modes.len();
    for m in &s.modes[..n - 1] {
        eprintln!(
            "{}: held-out {:.3} px, spread {:.3} px, folded {:.5}",
            m.mode.label, m.heldout_mean, m.spread_mean, m.folded_mean
        );
        assert_eq!((m.ok, m.failed), (12, 0), "{}", m.mode.label);
        assert_eq!(
            compare::report::unreliable(m),
            None,
            "{}: folded {}",
            m.mode.label,
            m.folded_mean
        );
        // Every default mode lands the held-out points within a few px
        // (similarity on the eyes alone: ~2 px on this canvas).
        assert!(m.heldout_mean < 4.0, "{}: {}", m.mode.label, m.heldout_mean);
    }
    for g in s
        .modes
        .iter()
        .filter(|m| m.mode.label.starts_with("rbf:gaussian"))
    {
        let rows = s
            .rows
            .iter()
            .filter(|r| s.modes[r.mode].mode.label == g.mode.label);
        for r in rows {
            let a = r.align_rms.unwrap();
            if g.mode.label.contains("lambda") {
                // Regularised: near the landmarks, no folds.
                assert!(a < 3.0, "{} {}: align rms {a}", g.mode.label, r.image);
                assert!(r.folded.unwrap() < 0.01, "{} {}", g.mode.label, r.image);
            }
        }
    }
    // The unregularised Gaussian folds, is flagged and never highlighted,
    // though its folded composite is the "sharpest".
    let bad = &s.modes[n - 1];
    assert!(bad.folded_mean > 0.01, "{}", bad.folded_mean);
    assert!(compare::report::unreliable(bad).unwrap().contains("folds"));
    let best = compare::report::best_cells(&s.modes);
    assert!(best[n - 1].iter().all(|b| !b));
    let html = std::fs::read_to_string(out.path().join("index.html")).unwrap();
    let row = html
        .split("<tr class=\"mode-row")
        .find(|r| r.contains("<code>rbf:gaussian:sigma=0.05</code>"))
        .expect("a row for the folding mode");
    let row = &row[..row.find("</tr>").unwrap()];
    assert!(row.starts_with(" unreliable\""), "{row}");
    assert!(row.contains("not ranked"), "{row}");
    assert!(!row.contains("class=\"best\""), "{row}");
    assert_eq!(html.matches("mode-row unreliable").count(), 1);
    // Every other column still has a best value among the ranked modes.
    assert!(html.matches("class=\"best\"").count() >= 8);
    let (head, rows) = read_csv(&out.path().join("summary.csv"));
    let wcol = head.iter().position(|h| h == "warning").unwrap();
    assert!(rows[n - 1][wcol].contains("folds"), "{:?}", rows[n - 1]);
    // The spread plot keeps every disc inside its own panel (3 columns of
    // equal panels): before clipping, the folding mode's discs (radius
    // ~200 canvas px) covered its neighbours.
    let svg = std::fs::read_to_string(out.path().join("plots/spread.svg")).unwrap();
    let dim = |k: &str| -> f64 {
        let i = svg.find(&format!(" {k}=\"")).unwrap() + k.len() + 3;
        svg[i..i + svg[i..].find('"').unwrap()].parse().unwrap()
    };
    let (pw, ph) = (dim("width") / 3.0, dim("height") / n.div_ceil(3) as f64);
    let mut polygons = 0;
    for tag in svg.split("<polygon ").skip(1) {
        let i = tag.find("points=\"").unwrap() + 8;
        let pts = &tag[i..i + tag[i..].find('"').unwrap()];
        let xy: Vec<(f64, f64)> = pts
            .split_whitespace()
            .map(|p| {
                let (x, y) = p.split_once(',').unwrap();
                (x.parse().unwrap(), y.parse().unwrap())
            })
            .collect();
        let lo = xy
            .iter()
            .fold((f64::MAX, f64::MAX), |a, p| (a.0.min(p.0), a.1.min(p.1)));
        let hi = xy
            .iter()
            .fold((f64::MIN, f64::MIN), |a, p| (a.0.max(p.0), a.1.max(p.1)));
        let (col, row) = (
            ((lo.0 + hi.0) / 2.0 / pw).floor(),
            ((lo.1 + hi.1) / 2.0 / ph).floor(),
        );
        assert!(
            lo.0 >= col * pw
                && hi.0 <= (col + 1.0) * pw
                && lo.1 >= row * ph
                && hi.1 <= (row + 1.0) * ph,
            "a disc spills out of panel ({col}, {row}): {lo:?}..{hi:?}"
        );
        polygons += 1;
    }
    // A disc inside its canvas is a circle, which must stay in its panel too.
    let attr = |tag: &str, k: &str| -> f64 {
        let i = tag.find(&format!(" {k}=\"")).unwrap() + k.len() + 3;
        tag[i..i + tag[i..].find('"').unwrap()].parse().unwrap()
    };
    let mut circles = 0;
    for tag in svg.split("<circle").skip(1) {
        let (x, y, r) = (attr(tag, "cx"), attr(tag, "cy"), attr(tag, "r"));
        let (col, row) = ((x / pw).floor(), (y / ph).floor());
        assert!(
            x - r >= col * pw
                && x + r <= (col + 1.0) * pw
                && y - r >= row * ph
                && y + r <= (row + 1.0) * ph,
            "a disc spills out of panel ({col}, {row}): ({x}, {y}) r {r}"
        );
        circles += 1;
    }
    assert!(
        polygons >= 189 / 2,
        "{polygons} clipped discs of the folding mode"
    );
    assert_eq!(circles + polygons, 189 * n, "one element per disc");
    // Compact: no longer a 64-gon of repeated whole pixels per disc
    // (1.1 MB for these 8 modes).
    assert!(svg.len() < 150_000, "spread.svg is {} bytes", svg.len());
}

/// Runs `facenorm compare -q ARGS`, returning the exit code and stderr.
fn compare_cli(args: &[&std::ffi::OsStr]) -> (Option<i32>, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_facenorm"))
        .args(["compare", "-q"])
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Checks a report of `ok` faces compared and the unreadable inputs
/// `failed` (name, a word of the reason): each named on stderr, counted in
/// `images_failed` of every mode, listed in `per_image.csv` and the page,
/// and no mode unranked for it.
fn assert_failed_inputs(out: &Path, err: &str, ok: usize, failed: &[(&str, &str)], modes: usize) {
    assert!(!err.contains("skipped while reading"), "{err}");
    assert!(!err.contains("not ranked"), "{err}");
    for (name, why) in failed {
        let line = err
            .lines()
            .find(|l| l.starts_with(&format!("failed: {name}: ")))
            .unwrap_or_else(|| panic!("{name} is not named as failed: {err}"));
        assert!(line.contains(why), "{line}");
    }
    let (head, rows) = read_csv(&out.join("summary.csv"));
    let col = |h: &str| head.iter().position(|x| x == h).unwrap();
    assert_eq!(rows.len(), modes);
    for r in &rows {
        assert_eq!(r[col("images_ok")], ok.to_string(), "{r:?}");
        assert_eq!(r[col("images_failed")], failed.len().to_string(), "{r:?}");
        assert_eq!(r[col("warning")], "", "{r:?}");
    }
    let (head, rows) = read_csv(&out.join("per_image.csv"));
    let ecol = head.iter().position(|x| x == "error").unwrap();
    assert_eq!(rows.len(), modes * (ok + failed.len()));
    for (name, why) in failed {
        let mine: Vec<_> = rows.iter().filter(|r| r[0] == *name).collect();
        assert_eq!(mine.len(), modes, "{name}");
        assert!(mine.iter().all(|r| r[ecol].contains(why)), "{mine:?}");
    }
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(
        html.contains(&format!("{} more could not be read", failed.len())),
        "the page does not say so"
    );
    for (name, _) in failed {
        assert!(html.contains(&format!("<li><b>{name}</b>: ")), "{name}");
    }
}

#[test]
fn cli_compare_counts_unreadable_rows_as_failed_and_exits_3() {
    // The synthetic CSV plus a row with a NaN coordinate and a row whose
    // image is missing: both were only a note, with exit 0.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(synthetic().join("landmarks.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let coords = lines[1].split_once(',').unwrap().1.to_string();
    let mut nan: Vec<&str> = lines[2].split(',').collect();
    nan[1] = "NaN";
    lines[2] = nan.join(",");
    lines.push(format!("missing.png,{coords}"));
    let csv = dir.path().join("landmarks.csv");
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let out = dir.path().join("out");
    let (code, err) = compare_cli(&[
        "--landmarks".as_ref(),
        csv.as_os_str(),
        "--images".as_ref(),
        synthetic().as_os_str(),
        "--template".as_ref(),
        synthetic().join("template.csv").as_os_str(),
        "--size".as_ref(),
        "96x96".as_ref(),
        "--folds".as_ref(),
        "3".as_ref(),
        "--modes".as_ref(),
        "affine,tps".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert_eq!(code, Some(3), "{err}");
    assert_failed_inputs(
        &out,
        &err,
        7,
        &[
            ("copy01.png", "not a finite number"),
            ("missing.png", "missing.png"),
        ],
        2,
    );
}

#[test]
fn cli_compare_on_a_london_folder_names_unreadable_faces_and_exits_3() {
    let dir = require!(common::faces("frl_london_neutral"));
    let faces = tempfile::tempdir().unwrap();
    subset(&dir, 6, faces.path());
    let f = faces.path();
    // 006_03: coordinates that are not numbers; 005_03: no image beside it.
    let tem = std::fs::read_to_string(f.join("006_03.tem")).unwrap();
    let mut lines: Vec<&str> = tem.lines().collect();
    lines[1] = "NaN\tabc";
    std::fs::write(f.join("006_03.tem"), lines.join("\n") + "\n").unwrap();
    std::fs::remove_file(f.join("005_03.jpg")).unwrap();
    // 004_03: an image cut off after 5000 bytes, which fails only when it
    // is decoded (it was measured from its landmarks and unranked the modes).
    let jpg = std::fs::read(f.join("004_03.jpg")).unwrap();
    std::fs::write(f.join("004_03.jpg"), &jpg[..5000]).unwrap();
    let out = tempfile::tempdir().unwrap();
    // compare on the folder with `modes`, into `to`.
    let on_folder = |modes: &str, to: &std::path::Path| {
        compare_cli(&[
            "--landmarks".as_ref(),
            f.as_os_str(),
            "--template".as_ref(),
            "frl189".as_ref(),
            "--size".as_ref(),
            "64x64".as_ref(),
            "--modes".as_ref(),
            modes.as_ref(),
            "--out".as_ref(),
            to.as_os_str(),
        ])
    };
    let (code, err) = on_folder("similarity,tps", out.path());
    assert_eq!(code, Some(3), "{err}");
    assert_failed_inputs(
        out.path(),
        &err,
        3,
        &[
            ("006_03", "not a finite number"),
            ("005_03", "no image"),
            ("004_03", "truncated JPEG"),
        ],
        2,
    );
    // Nothing readable at all: exit 1, saying why.
    for n in ["001_03", "002_03", "003_03", "004_03"] {
        std::fs::remove_file(f.join(format!("{n}.jpg"))).unwrap();
    }
    let (code, err) = on_folder("similarity", &out.path().join("none"));
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("no readable faces (6 could not be read; first: "),
        "{err}"
    );
}

#[test]
fn london_spread_plot_stays_small_for_5_and_20_faces() {
    let dir = require!(common::faces("frl_london_neutral"));
    let mut sizes = Vec::new();
    for n in [5, 20] {
        let faces = tempfile::tempdir().unwrap();
        subset(&dir, n, faces.path());
        let out = tempfile::tempdir().unwrap();
        let mut j = job(
            faces.path(),
            TemplateSpec::Builtin("frl189".into()),
            64,
            compare::DEFAULT_MODES,
            HeldOut::Folds(5),
            out.path(),
        );
        j.worst = 0;
        compare::run(&j).unwrap();
        let svg = std::fs::read_to_string(out.path().join("plots/spread.svg")).unwrap();
        // 7 modes × 189 landmarks: a disc and a dot each, ~50 bytes the
        // pair (868 KB before: 64 whole-pixel vertices per disc).
        assert_eq!(
            svg.matches("<circle ").count() + svg.matches("<polygon ").count(),
            7 * 189
        );
        assert!(
            svg.len() < 100_000,
            "{n} faces: spread.svg is {} bytes",
            svg.len()
        );
        let html = std::fs::metadata(out.path().join("index.html"))
            .unwrap()
            .len();
        sizes.push((svg.len(), html));
    }
    eprintln!("spread.svg and index.html bytes, 5 and 20 faces: {sizes:?}");
}
