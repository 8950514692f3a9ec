//! Regression inputs from the `fuzz/` targets (issue #6), and hand-made
//! nasty inputs of the kind the fuzzers explore: each must give a clean
//! `Err` (or a skipped entry naming its line), never a panic, a hang or a
//! non-finite result.
//!
//! The map-solver cases are the crashing inputs `cargo fuzz` found, decoded
//! to the points and parameters the target built from their bytes.

use facenorm::landmarks::{read_path, LandmarkSet, ReadOptions};
use facenorm::transform::{self, Kernel, Model, PerAnchor, RbfParams, Transform, Units};
use facenorm::{Error, Point};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn pts(v: &[(f64, f64)]) -> Vec<Point> {
    v.iter().map(|&(x, y)| Point::new(x, y)).collect()
}

/// Writes `bytes` to `dir/name`.
fn file(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Reads `bytes` as a landmark file called `name`.
fn read(name: &str, bytes: &[u8]) -> (PathBuf, facenorm::Result<LandmarkSet>) {
    let dir = tempfile::tempdir().unwrap();
    let p = file(dir.path(), name, bytes);
    let r = read_path(&p, &ReadOptions::default());
    (p, r)
}

/// Reads `bytes` as `name` and returns the error's text, which must name the
/// file (and, where given, contain `want`).
fn read_err(name: &str, bytes: &[u8], want: &str) -> String {
    let (p, r) = read(name, bytes);
    let e = match r {
        Err(e) => e.to_string(),
        Ok(set) => panic!(
            "{name}: expected an error, read {} faces, skipped {:?}",
            set.faces.len(),
            set.skipped
        ),
    };
    assert!(e.contains(&*p.to_string_lossy()), "{e} does not name {p:?}");
    assert!(e.contains(want), "{e:?} lacks {want:?}");
    e
}

/// Reads a face CSV and returns its one skipped entry's text (no face read).
fn only_skip(name: &str, bytes: &[u8], want: &str) -> String {
    let (p, r) = read(name, bytes);
    let set = r.unwrap_or_else(|e| panic!("{name}: whole-file error {e}"));
    assert!(set.faces.is_empty(), "{name}: read {:?}", set.faces);
    assert_eq!(set.skipped.len(), 1, "{name}: {:?}", set.skipped);
    let e = set.skipped[0].error.to_string();
    assert!(e.contains(&*p.to_string_lossy()), "{e} does not name {p:?}");
    assert!(e.contains(want), "{e:?} lacks {want:?}");
    e
}

/// A fit must fail as degenerate with `want` in the message.
fn degenerate(r: facenorm::Result<Transform>, want: &str) {
    match r {
        Err(Error::Degenerate(m)) => assert!(m.contains(want), "{m:?} lacks {want:?}"),
        Err(e) => panic!("expected Degenerate ({want}), got {e}"),
        Ok(t) => panic!("expected Degenerate ({want}), got a map {t:?}"),
    }
}

// ------------------------------------------------------------- map solver

/// fuzz/map_solver crash-b321f496…: a Gaussian RBF fit with finite
/// coefficients whose sum overflowed, T(anchor 0) = (89.6, -inf).
#[test]
fn rbf_target_near_f64_max_is_an_error_not_infinity() {
    let params = RbfParams {
        kernel: Kernel::Gaussian,
        sigma: PerAnchor::Global(3.46875),
        lambda: PerAnchor::Global(1022.921875),
        units: Units::Raw,
    };
    let src = pts(&[
        (440.90625, 1023.984375),
        (4.0, 779.984375),
        (748.671875, 778.546875),
        (580.90625, 1020.015625),
    ]);
    let dst = pts(&[
        (1.5285940975932058e-307, -8.4266917095597e+307),
        (1022.921875, 977.4375),
        (0.0, 0.0),
        (0.0, 0.0),
    ]);
    degenerate(
        transform::fit(&Model::Rbf(params), &src, &dst),
        "not finite at anchor 0 (440.91, 1023.98): coordinates too large",
    );
}

/// A multiquadric with c = 1e-300 (c² underflows, the derivative at an
/// anchor is 0/0) over ordinary coordinates: the message blames the
/// kernel's parameters, not the coordinates.
#[test]
fn multiquadric_with_a_vanishing_c_blames_the_kernel() {
    let params = RbfParams {
        kernel: Kernel::Multiquadric {
            alpha: 0.5,
            c: 1e-300,
        },
        sigma: PerAnchor::Global(0.1),
        lambda: PerAnchor::Global(0.0),
        units: Units::Raw,
    };
    let src = pts(&[(10.0, 10.0), (90.0, 12.0), (50.0, 80.0), (40.0, 40.0)]);
    let dst = pts(&[(12.0, 9.0), (88.0, 14.0), (51.0, 78.0), (42.0, 41.0)]);
    degenerate(
        transform::fit(&Model::Rbf(params), &src, &dst),
        "kernel's parameters (Multiquadric { alpha: 0.5, c: 1e-300 }) are too extreme",
    );
}

/// fuzz/map_solver crash-f7d7961a…: a piecewise-affine map over finite
/// points gave T(point 1) = (NaN, 0).
#[test]
fn piecewise_target_near_f64_max_is_an_error_not_nan() {
    let src = pts(&[
        (4.0, 1023.984375),
        (749.90625, 440.90625),
        (1023.984375, 4.0),
        (1023.984375, 748.671875),
    ]);
    let dst = pts(&[
        (778.546875, 580.90625),
        (1020.015625, 1.5285940975932058e-307),
        (-8.4266917095597e+307, 1022.921875),
        (977.4375, 0.0),
    ]);
    degenerate(
        transform::fit(&Model::PiecewiseAffine, &src, &dst),
        "overflows",
    );
}

/// Sums of squares of huge coordinates overflow to infinity; the fits must
/// say so instead of returning a NaN matrix or a misleading "coincident" /
/// "zero scale" error.
#[test]
fn similarity_and_affine_with_huge_coordinates_are_errors() {
    let big = 1e300;
    let huge = pts(&[(0.0, 0.0), (big, 0.0), (0.0, big), (big, big)]);
    let unit = pts(&[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]);
    let overflow = |model: &Model, s: &[Point], d: &[Point]| match transform::fit(model, s, d) {
        Err(Error::Degenerate(m)) => assert!(m.contains("overflows"), "{model:?}: {m}"),
        Err(e) => panic!("{model:?}: expected Degenerate, got {e}"),
        Ok(t) => panic!("{model:?}: expected Degenerate, got {t:?}"),
    };
    overflow(&Model::Similarity, &huge, &unit);
    overflow(&Model::Similarity, &unit, &huge);
    overflow(&Model::Affine, &huge, &unit);
    // The other way the affine fit is exact and finite: T = 1e300 · I.
    let t = transform::fit(&Model::Affine, &unit, &huge).unwrap();
    for (p, q) in unit.iter().zip(&huge) {
        assert_eq!(t.apply(*p), *q);
    }
}

/// The raw bit patterns the fuzzer feeds: NaN, infinities, subnormals and
/// f64::MAX as anchors or targets, for every model.
#[test]
fn non_finite_and_extreme_points_never_give_non_finite_maps() {
    let tps = RbfParams {
        kernel: Kernel::ThinPlate,
        sigma: PerAnchor::Global(1.0),
        lambda: PerAnchor::Global(0.0),
        units: Units::Raw,
    };
    let models = [
        Model::Similarity,
        Model::Affine,
        Model::PiecewiseAffine,
        Model::Rbf(tps),
    ];
    let base = [(10.0, 10.0), (90.0, 12.0), (50.0, 80.0), (20.0, 60.0)];
    for bad in [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::MAX,
        -f64::MAX,
        f64::MIN_POSITIVE / 4.0,
    ] {
        for k in 0..base.len() {
            let mut v = base;
            v[k].1 = bad;
            let (odd, good) = (pts(&v), pts(&base));
            for model in &models {
                for (s, d) in [(&odd, &good), (&good, &odd)] {
                    let Ok(t) = transform::fit(model, s, d) else {
                        continue;
                    };
                    for p in s.iter() {
                        let q = t.apply(*p);
                        let j = t.jacobian(*p);
                        assert!(
                            q.x.is_finite() && q.y.is_finite() && j.iter().all(|x| x.is_finite()),
                            "{model:?} with {bad:e} at point {k}: T({p}) = {q}, J = {j}"
                        );
                        let _ = t.invert_point(q);
                    }
                    let _ = t.inverse();
                }
            }
        }
    }
}

// ------------------------------------------------------------------- CSV

/// Must finish in linear time: the duplicate-column check was a pairwise
/// scan, 5·10^11 comparisons for this header.
#[test]
fn csv_header_of_a_million_columns_is_read_in_linear_time() {
    let n = 500_000;
    let mut text = String::from("image");
    for i in 0..n {
        text.push_str(&format!(",x{i},y{i}"));
    }
    text.push_str("\na.jpg,1,2\n");
    let t0 = Instant::now();
    let e = only_skip(
        "wide.csv",
        text.as_bytes(),
        "3 columns, but the header has 1000001",
    );
    assert!(e.contains("wide.csv:2"), "{e}");
    // Duplicated last column: found, and named, without a pairwise scan.
    let dup = text.replacen("\na.jpg", ",x7\na.jpg", 1);
    read_err(
        "dup.csv",
        dup.as_bytes(),
        "\"x7\" appears twice (columns 16 and 1000002)",
    );
    assert!(
        t0.elapsed() < Duration::from_secs(60),
        "took {:?}",
        t0.elapsed()
    );
}

#[test]
fn csv_nan_and_infinite_text_is_not_a_point() {
    for v in ["NaN", "nan", "inf", "-inf", "infinity", "1e999", "-1e400"] {
        only_skip(
            "w.csv",
            format!("image,x0,y0\na.jpg,{v},1\n").as_bytes(),
            "not a finite number",
        );
        read_err(
            "xy.csv",
            format!("x,y\n1,2\n3,{v}\n").as_bytes(),
            "not a finite number",
        );
        only_skip(
            "long.csv",
            format!("image,point,x,y\na.jpg,0,{v},1\n").as_bytes(),
            "not a finite number",
        );
    }
    for v in ["0x10", "1,5", "--1", "", "1e", "\u{00a0}"] {
        let e = only_skip(
            "w.csv",
            format!("image,x0,y0\na.jpg,\"{v}\",1\n").as_bytes(),
            "not a number",
        );
        assert!(e.contains("w.csv:2"), "{e}");
    }
}

#[test]
fn csv_huge_point_indices_and_counts() {
    // A point index past usize, and one that is a valid usize but leaves
    // points 1.. missing.
    only_skip(
        "l.csv",
        b"image,point,x,y\na.jpg,18446744073709551616,1,2\n",
        "is not a whole number",
    );
    only_skip(
        "l.csv",
        b"image,point,x,y\na.jpg,0,1,2\na.jpg,18446744073709551615,1,2\n",
        "l.csv:3: a.jpg: point 18446744073709551615 skips over 1-18446744073709551614",
    );
    // Column x<huge>: not a point column, so the header has a gap.
    read_err(
        "w.csv",
        b"image,x0,y0,x99999999999999999999999999,y1\na.jpg,1,2,3,4\n",
        "no x1",
    );
}

#[test]
fn csv_broken_bytes_are_errors() {
    read_err("e.csv", b"", "empty file");
    read_err("bom.csv", b"\xef\xbb\xbf", "empty file");
    read_err("u.csv", b"image,x\xff0,y0\na.jpg,1,2\n", "");
    read_err("q.csv", b"image,\"x0,y0\na.jpg,1,2\n", "");
    read_err("nul.csv", b"\0\0\0\0", "unrecognised landmark CSV header");
    // Invalid UTF-8 in a row: that row is skipped, naming its line.
    let e = only_skip("r.csv", b"image,x0,y0\na.jpg,1,\xff\n", "not valid UTF-8");
    assert!(e.contains("r.csv:2"), "{e}");
}

// ------------------------------------------------------------------- .tem

#[test]
fn tem_huge_counts_are_clean_errors() {
    read_err("a.tem", b"18446744073709551615\n1 2\n", "file ends early");
    read_err("a.tem", b"18446744073709551616\n1 2\n", "a whole number");
    read_err("a.tem", b"-1\n", "a whole number");
    read_err(
        "a.tem",
        b"2\n1 2\n3 4\n18446744073709551615\n0\n2\n0 1\n",
        "file ends early",
    );
    read_err(
        "a.tem",
        b"2\n1 2\n3 4\n1\n0\n18446744073709551615\n0 1\n",
        "2 point indices, but its count line says 18446744073709551615",
    );
    read_err(
        "a.tem",
        b"2\n1 2\n3 4\n1\n0\n2\n0 18446744073709551615\n",
        "point index 18446744073709551615 is past the 2 points",
    );
    read_err(
        "a.tem",
        b"2\n1 2\n3 4\n1\n4294967296\n",
        "is not a whole number",
    );
}

#[test]
fn tem_nan_truncated_and_broken_bytes_are_errors() {
    read_err("a.tem", b"", "file ends early");
    read_err("a.tem", b"1\nnan 2\n", "not a finite number");
    read_err("a.tem", b"1\n1 inf\n", "not a finite number");
    read_err("a.tem", b"1\n1e309 0\n", "not a finite number");
    read_err("a.tem", b"3\n1 2\n3 4\n", "point 2 of the 3");
    read_err("a.tem", b"2\n1 2\n3\n", "expected point 1 as `x y`");
    read_err("a.tem", b"1\n1 2\n3 4\n", "more points than the header's 1");
    // A byte-order mark is dropped (see landmarks.rs); what follows it is read.
    read_err("a.tem", b"\xef\xbb\xbfx\n1 2\n", "the point count");
    read_err("a.tem", b"1\n1 \xff\n", "");
}

// ------------------------------------------------------------------- .pts

#[test]
fn pts_truncated_braces_and_counts() {
    read_err(
        "a.pts",
        b"version: 1\nn_points: 68\n{\n1 2\n",
        "file ends before the closing `}` (truncated?): 1 of 68 points read",
    );
    read_err("a.pts", b"version: 1\nn_points: 1\n", "no `{`");
    read_err("a.pts", b"version: 1\n{\n1 2\n}\n", "no `n_points:` line");
    read_err(
        "a.pts",
        b"version: 1\nn_points: 18446744073709551615\n{\n}\n",
        "0 points, but n_points on line 2 says 18446744073709551615",
    );
    read_err(
        "a.pts",
        b"n_points: 18446744073709551616\n{\n}\n",
        "is not a whole number",
    );
    read_err("a.pts", b"n_points: 1\n{\n1 2\n{\n}\n", "expected point 1");
    read_err("a.pts", b"n_points: 1\n{{\n", "");
    read_err("a.pts", b"", "no `{`");
    read_err("a.pts", b"\xff", "");
}

#[test]
fn pts_nan_and_extreme_decimals() {
    for v in [
        "nan",
        "NaN",
        "inf",
        "-infinity",
        "1e401",
        "0x1p3",
        "1e",
        "+-1",
        ".",
    ] {
        read_err(
            "a.pts",
            format!("n_points: 1\n{{\n{v} 2\n}}\n").as_bytes(),
            "x of point 0",
        );
    }
    // Valid but extreme: exponents past the exact-shift range, 1-based.
    let (_, r) = read("a.pts", b"n_points: 2\n{\n1e-401 1e300\n-0 1E+2\n}\n");
    let set = r.unwrap();
    let p = &set.faces[0].shape.points;
    assert_eq!((p[0].x, p[0].y), (-1.0, 1e300));
    assert_eq!((p[1].x, p[1].y), (-1.0, 99.0));
}

/// A coordinate with a million digits: the 1-based shift works on the
/// decimal text and must stay linear in its length.
#[test]
fn pts_coordinate_with_a_million_digits() {
    let digits = "3".repeat(1_000_000);
    let text = format!("n_points: 2\n{{\n0.{digits}e-400 1\n1.{digits} 2\n}}\n");
    let t0 = Instant::now();
    let (_, r) = read("long.pts", text.as_bytes());
    let set = r.unwrap();
    let p = &set.faces[0].shape.points;
    assert_eq!(p[0].x, -1.0);
    assert_eq!(p[1].x, 1.0 / 3.0);
    assert!(
        t0.elapsed() < Duration::from_secs(30),
        "took {:?}",
        t0.elapsed()
    );
}
