//! Every test vector in `../shared/oracle/` (scipy / scikit-image / numpy)
//! against facenorm's transforms. Unknown files or fields fail the test, so a
//! new vector cannot be skipped silently.

use crate::common;

use facenorm::transform::{Affine2, Kernel, PerAnchor, RbfMap, RbfParams, Units};
use facenorm::{Error, Point};
use serde_json::Value;
use std::path::Path;

/// Agreement required: max(1e-6 px, 1e-9 relative).
fn tol(expected: f64) -> f64 {
    1e-6_f64.max(1e-9 * expected.abs())
}

fn num(v: &Value, what: &str, file: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{file}: {what} is not a number: {v}"))
}

fn points(v: &Value, what: &str, file: &str) -> Vec<Point> {
    let arr = v
        .as_array()
        .unwrap_or_else(|| panic!("{file}: {what} is not a list"));
    arr.iter()
        .map(|p| match p.as_array().map(|a| a.as_slice()) {
            Some([x, y]) => Point::new(num(x, what, file), num(y, what, file)),
            _ => panic!("{file}: {what} has a non-point entry {p}"),
        })
        .collect()
}

fn per_anchor(v: &Value, what: &str, file: &str) -> PerAnchor {
    match v {
        Value::Array(a) => PerAnchor::Each(a.iter().map(|x| num(x, what, file)).collect()),
        x => PerAnchor::Global(num(x, what, file)),
    }
}

fn check_keys(obj: &serde_json::Map<String, Value>, allowed: &[&str], file: &str) {
    for k in obj.keys() {
        assert!(
            allowed.contains(&k.as_str()),
            "{file}: unknown field `{k}`: teach tests/oracle.rs about it"
        );
    }
}

fn assert_close(got: f64, want: f64, what: &str, file: &str) -> f64 {
    let err = (got - want).abs();
    assert!(
        err <= tol(want),
        "{file}: {what}: got {got}, expected {want} (error {err:e})"
    );
    err
}

/// The problem the oracle's error vector exhibits, found independently of
/// the library: the words its message must contain.
fn expected_problem(src: &[Point]) -> Vec<String> {
    if src.len() < 3 {
        return vec!["at least 3 anchors".into(), format!("got {}", src.len())];
    }
    for i in 0..src.len() {
        for j in i + 1..src.len() {
            if src[i] == src[j] {
                return vec![format!("anchors {i} and {j} coincide")];
            }
        }
    }
    let (a, b) = (src[0], src[1]);
    let collinear = src
        .iter()
        .all(|p| ((b - a).perp(&(p - a))).abs() <= 1e-9 * (b - a).norm_squared());
    if collinear {
        return vec!["collinear".into()];
    }
    vec!["condition".into()]
}

fn check_rbf(obj: &serde_json::Map<String, Value>, file: &str) -> usize {
    check_keys(
        obj,
        &[
            "src",
            "dst",
            "kernel",
            "sigma",
            "c",
            "alpha",
            "lambda",
            "lambda_units",
            "canvas",
            "query",
            "expected",
            "expect_error",
            "about",
        ],
        file,
    );
    let src = points(&obj["src"], "src", file);
    let dst = points(&obj["dst"], "dst", file);
    let get = |k: &str| obj.get(k).map(|v| num(v, k, file));
    let kernel = match obj["kernel"].as_str() {
        Some("thin_plate_spline") => Kernel::ThinPlate,
        Some("gaussian") => Kernel::Gaussian,
        Some("multiquadric") => Kernel::Multiquadric {
            alpha: get("alpha").unwrap_or(0.5),
            c: get("c").unwrap_or_else(|| panic!("{file}: multiquadric without c")),
        },
        Some("shifted_log") => Kernel::ShiftedLog {
            c: get("c").unwrap_or_else(|| panic!("{file}: shifted_log without c")),
        },
        Some("power") => Kernel::Power {
            alpha: get("alpha").unwrap_or_else(|| panic!("{file}: power without alpha")),
        },
        k => panic!("{file}: unknown kernel {k:?}"),
    };
    let units = match obj.get("lambda_units").map(|v| v.as_str()) {
        None => Units::Raw,
        Some(Some("raw")) => Units::Raw,
        Some(Some("normalized")) => match obj["canvas"].as_array().map(|a| a.as_slice()) {
            Some([w, h]) => Units::Normalized {
                w: num(w, "canvas", file),
                h: num(h, "canvas", file),
            },
            c => panic!("{file}: canvas must be [w, h], got {c:?}"),
        },
        u => panic!("{file}: unknown lambda_units {u:?}"),
    };
    let sigma = obj
        .get("sigma")
        .map(|v| per_anchor(v, "sigma", file))
        .unwrap_or(PerAnchor::Global(1.0));
    let lambda = per_anchor(&obj["lambda"], "lambda", file);
    // The oracle's normalised units apply to λ only (σ and c stay raw), so
    // a normalised-λ vector with a σ or c is outside what Units expresses.
    if units != Units::Raw {
        assert!(
            !obj.contains_key("sigma") && !obj.contains_key("c"),
            "{file}: normalised λ with raw σ/c cannot be expressed in one Units"
        );
    }
    let params = RbfParams {
        kernel,
        sigma,
        lambda,
        units,
    };
    let fitted = RbfMap::fit_report(&src, &dst, &params);

    if let Some(kind) = obj.get("expect_error") {
        assert_eq!(
            kind.as_str(),
            Some("singular"),
            "{file}: unknown expect_error {kind}"
        );
        let err = match fitted {
            Err(e) => e,
            Ok((m, _)) => panic!(
                "{file}: expected an error, got a map with weights {:?}",
                m.weights
            ),
        };
        assert!(
            matches!(err, Error::Degenerate(_) | Error::Singular(_)),
            "{file}: wrong error kind {err:?}"
        );
        let msg = err.to_string();
        for word in expected_problem(&src) {
            assert!(
                msg.contains(&word),
                "{file}: message `{msg}` does not name the problem (`{word}`)"
            );
        }
        eprintln!("  {file}: error as expected: {msg}");
        return 1;
    }

    let (map, report) = fitted.unwrap_or_else(|e| panic!("{file}: fit failed: {e}"));
    let query = points(&obj["query"], "query", file);
    let expected = points(&obj["expected"], "expected", file);
    assert_eq!(
        query.len(),
        expected.len(),
        "{file}: query and expected differ in length"
    );
    assert!(!query.is_empty(), "{file}: no queries");
    let mut worst = 0.0_f64;
    for (i, (q, e)) in query.iter().zip(&expected).enumerate() {
        let got = map.apply(*q);
        worst = worst.max(assert_close(got.x, e.x, &format!("query {i} u"), file));
        worst = worst.max(assert_close(got.y, e.y, &format!("query {i} v"), file));
    }
    eprintln!(
        "  {file}: {} queries, worst error {worst:.2e} px, rcond {:.1e}",
        query.len(),
        report.rcond
    );
    query.len()
}

fn check_fit(obj: &serde_json::Map<String, Value>, file: &str) -> usize {
    check_keys(
        obj,
        &["src", "dst", "model", "query", "expected", "about"],
        file,
    );
    let src = points(&obj["src"], "src", file);
    let dst = points(&obj["dst"], "dst", file);
    let exp = obj["expected"]
        .as_object()
        .unwrap_or_else(|| panic!("{file}: expected is not an object"));
    check_keys(
        exp,
        &["matrix", "rms", "scale", "rotation_rad", "query_mapped"],
        file,
    );
    let fit = match obj["model"].as_str() {
        Some("similarity") => Affine2::fit_similarity(&src, &dst),
        Some("affine") => Affine2::fit_affine(&src, &dst),
        m => panic!("{file}: unknown model {m:?}"),
    }
    .unwrap_or_else(|e| panic!("{file}: fit failed: {e}"));
    let mut checked = 0;
    let rows = exp["matrix"]
        .as_array()
        .unwrap_or_else(|| panic!("{file}: matrix is not a list"));
    assert_eq!(rows.len(), 2, "{file}: matrix must be 2×3");
    for (i, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .unwrap_or_else(|| panic!("{file}: matrix row {i}"));
        assert_eq!(row.len(), 3, "{file}: matrix must be 2×3");
        for (j, v) in row.iter().enumerate() {
            assert_close(
                fit.m[i][j],
                num(v, "matrix", file),
                &format!("matrix[{i}][{j}]"),
                file,
            );
            checked += 1;
        }
    }
    if let Some(r) = exp.get("rms") {
        let rms = fit
            .rms(&src, &dst)
            .unwrap_or_else(|e| panic!("{file}: rms: {e}"));
        assert_close(rms, num(r, "rms", file), "rms", file);
        checked += 1;
    }
    if let Some(s) = exp.get("scale") {
        assert_close(fit.scale(), num(s, "scale", file), "scale", file);
        checked += 1;
    }
    if let Some(r) = exp.get("rotation_rad") {
        assert_close(
            fit.rotation(),
            num(r, "rotation_rad", file),
            "rotation",
            file,
        );
        checked += 1;
    }
    if obj["model"] == "similarity" {
        assert!(fit.det() > 0.0, "{file}: similarity fit is a reflection");
    }
    let query = points(&obj["query"], "query", file);
    let mapped = points(&exp["query_mapped"], "query_mapped", file);
    assert_eq!(
        query.len(),
        mapped.len(),
        "{file}: query and query_mapped differ in length"
    );
    for (i, (q, e)) in query.iter().zip(&mapped).enumerate() {
        let got = fit.apply(*q);
        assert_close(got.x, e.x, &format!("query {i} x"), file);
        assert_close(got.y, e.y, &format!("query {i} y"), file);
        checked += 2;
    }
    checked
}

#[test]
fn every_oracle_vector_agrees() {
    let dir = require!(common::oracle());
    run_dir(&dir);
}

fn run_dir(dir: &Path) {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            e.unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
                .path()
        })
        .collect();
    files.sort();
    let (mut n_rbf, mut n_fit, mut n_err, mut n_values) = (0, 0, 0, 0);
    for path in &files {
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string();
        if name == "README.md" {
            continue;
        }
        assert!(
            name.ends_with(".json"),
            "{name}: unexpected file in the oracle folder: teach tests/oracle.rs about it"
        );
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{name}: {e}"));
        let v: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        let obj = v
            .as_object()
            .unwrap_or_else(|| panic!("{name}: not a JSON object"));
        if name.starts_with("rbf_") {
            if obj.contains_key("expect_error") {
                n_err += 1;
            } else {
                n_rbf += 1;
            }
            n_values += check_rbf(obj, &name);
        } else if name.starts_with("fit_") {
            n_fit += 1;
            n_values += check_fit(obj, &name);
        } else {
            panic!("{name}: unknown oracle vector kind: teach tests/oracle.rs about it");
        }
    }
    let total = n_rbf + n_fit + n_err;
    eprintln!(
        "oracle: checked {total} vectors ({n_rbf} radial-basis, {n_err} expected errors, {n_fit} similarity/affine fits; {n_values} values)"
    );
    assert!(total > 0, "no oracle vectors in {}", dir.display());
}
