//! The `facenorm` binary: `map` against every oracle vector, `convert`,
//! exit codes and messages.

use crate::common;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_facenorm"))
}

/// `facenorm map --from SRC --to DST --points Q`.
fn map_cmd(src: &Path, dst: &Path, q: &Path) -> Command {
    let mut c = bin();
    c.arg("map")
        .arg("--from")
        .arg(src)
        .arg("--to")
        .arg(dst)
        .arg("--points")
        .arg(q);
    c
}

fn write_points(path: &Path, pts: &Value) {
    let mut s = String::from("x,y\n");
    for p in pts.as_array().unwrap() {
        s.push_str(&format!(
            "{},{}\n",
            p[0].as_f64().unwrap(),
            p[1].as_f64().unwrap()
        ));
    }
    std::fs::write(path, s).unwrap();
}

fn points(v: &Value) -> Vec<[f64; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

fn number_or_file(dir: &Path, name: &str, v: &Value) -> String {
    match v {
        Value::Array(a) => {
            let p = dir.join(format!("{name}.txt"));
            let body: Vec<String> = a.iter().map(|x| x.as_f64().unwrap().to_string()).collect();
            std::fs::write(&p, format!("{name}\n{}\n", body.join("\n"))).unwrap();
            p.display().to_string()
        }
        v => v.as_f64().unwrap().to_string(),
    }
}

#[test]
fn map_agrees_with_every_oracle_vector() {
    let dir = require!(common::oracle());
    let mut checked = 0;
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    names.sort();
    let total = names.len();
    for path in names {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        write_points(&tmp.path().join("src.csv"), &v["src"]);
        write_points(&tmp.path().join("dst.csv"), &v["dst"]);
        write_points(&tmp.path().join("q.csv"), &v["query"]);
        let mut cmd = map_cmd(
            &tmp.path().join("src.csv"),
            &tmp.path().join("dst.csv"),
            &tmp.path().join("q.csv"),
        );
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        let expected = if stem.starts_with("fit_") {
            cmd.args(["--kernel", v["model"].as_str().unwrap()]);
            points(&v["expected"]["query_mapped"])
        } else {
            let k = match v["kernel"].as_str().unwrap() {
                "thin_plate_spline" => "thin-plate",
                "gaussian" => "gaussian",
                "multiquadric" => "multiquadric",
                "shifted_log" => "shifted-log",
                "power" => "power",
                other => panic!("{stem}: unknown kernel {other}"),
            };
            cmd.args(["--kernel", k]);
            if let Some(s) = v.get("sigma") {
                cmd.arg("--sigma")
                    .arg(number_or_file(tmp.path(), "sigma", s));
            }
            if let Some(l) = v.get("lambda") {
                cmd.arg("--lambda")
                    .arg(number_or_file(tmp.path(), "lambda", l));
            }
            if let Some(a) = v.get("alpha") {
                cmd.arg("--alpha").arg(a.as_f64().unwrap().to_string());
            } else if k == "multiquadric" {
                cmd.args(["--alpha", "0.5"]);
            }
            if let Some(c) = v.get("c") {
                cmd.arg("--c").arg(c.as_f64().unwrap().to_string());
            }
            if v.get("lambda_units").and_then(|u| u.as_str()) == Some("normalized") {
                let c = &v["canvas"];
                cmd.args(["--units", "normalized", "--canvas"]);
                cmd.arg(format!(
                    "{}x{}",
                    c[0].as_f64().unwrap(),
                    c[1].as_f64().unwrap()
                ));
            }
            if v.get("expect_error").is_some() {
                let out = cmd.output().unwrap();
                assert_eq!(out.status.code(), Some(1), "{stem}: expected exit 1");
                let err = String::from_utf8_lossy(&out.stderr).to_lowercase();
                assert!(
                    ["coincide", "collinear", "at least 3", "singular"]
                        .iter()
                        .any(|w| err.contains(w)),
                    "{stem}: message does not name the problem: {err}"
                );
                checked += 1;
                continue;
            }
            points(&v["expected"])
        };
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{stem}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("x,y"), "{stem}: header");
        let got: Vec<[f64; 2]> = lines
            .map(|l| {
                let (x, y) = l.split_once(',').unwrap();
                [x.parse().unwrap(), y.parse().unwrap()]
            })
            .collect();
        assert_eq!(got.len(), expected.len(), "{stem}: row count");
        for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
            for c in 0..2 {
                let tol = 1e-6f64.max(1e-9 * e[c].abs());
                assert!(
                    (g[c] - e[c]).abs() <= tol,
                    "{stem}: query {i} coord {c}: {} vs {}",
                    g[c],
                    e[c]
                );
            }
        }
        checked += 1;
    }
    eprintln!("{checked} oracle vectors checked through `facenorm map`");
    assert_eq!(checked, total, "every oracle file must be checked");
    assert!(checked >= 47, "only {checked} oracle vectors found");
}

#[test]
fn map_usage_errors_exit_2() {
    let out = bin().args(["map", "--from"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a.csv");
    let b = tmp.path().join("b.csv");
    std::fs::write(&a, "x,y\n0,0\n1,0\n0,1\n").unwrap();
    std::fs::write(&b, "x,y\n0,0\n1,0\n").unwrap();
    let out = map_cmd(&a, &b, &a).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("3 points but --to has 2"));
}

#[test]
fn bad_parameter_values_are_usage_errors_naming_the_option() {
    let tmp = tempfile::tempdir().unwrap();
    let t = |name: &str| tmp.path().join(name).to_string_lossy().into_owned();
    let d = synthetic();
    let face = d.join("face.png").to_string_lossy().into_owned();
    std::fs::write(t("p.csv"), "x,y\n0,0\n100,0\n0,100\n100,100\n").unwrap();
    std::fs::write(
        t("moves.csv"),
        "x,y,u,v\n72,72,72,72\n184,72,184,72\n128,184,130,180\n",
    )
    .unwrap();
    let (p, moves) = (t("p.csv"), t("moves.csv"));
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "map", "--from", &p, "--to", &p, "--points", &p, "--kernel", "power", "--alpha",
                "5",
            ],
            "--alpha",
        ),
        (
            vec![
                "map",
                "--from",
                &p,
                "--to",
                &p,
                "--points",
                &p,
                "--kernel",
                "multiquadric",
                "--c",
                "-1",
            ],
            "--c",
        ),
        (
            vec!["template", "show", "nosuch"],
            "no built-in template 'nosuch'",
        ),
        (
            vec!["convert", &p, "x.txt"],
            "cannot tell the landmark format",
        ),
        (
            vec!["blend", &face, &face, "--weights", "1,-1", "--out", "b.png"],
            "--weights",
        ),
        (
            vec![
                "grid",
                "--size",
                "64x64",
                "--pairs",
                &moves,
                "--margin",
                "4294967295",
                "--out",
                "g.png",
            ],
            "leaves no room",
        ),
        (
            vec![
                "animate",
                &face,
                "--pairs",
                &moves,
                "--lambdas",
                "0.1,-1",
                "--out",
                "a.gif",
            ],
            "--lambdas",
        ),
    ];
    for (args, says) in cases {
        let out = bin().current_dir(tmp.path()).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    // Nothing was written for any of them.
    for f in ["x.txt", "b.png", "g.png", "a.gif"] {
        assert!(!tmp.path().join(f).exists(), "{f}");
    }
}

/// What `facenorm map` printed for anchors `src` → `dst` (CSV texts) and
/// queries `q`, with extra `args`.
struct Mapped {
    code: Option<i32>,
    /// The rows after the header, parsed (`NaN,NaN` included).
    rows: Vec<[f64; 2]>,
    stderr: String,
}

fn map_texts(src: &str, dst: &str, q: &str, args: &[&str]) -> Mapped {
    let tmp = tempfile::tempdir().unwrap();
    let path = |name: &str, text: &str| {
        let p = tmp.path().join(name);
        std::fs::write(&p, format!("x,y\n{text}")).unwrap();
        p
    };
    let (a, b, q) = (path("a.csv", src), path("b.csv", dst), path("q.csv", q));
    let out = map_cmd(&a, &b, &q).args(args).output().unwrap();
    let rows = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            [v[0], v[1]]
        })
        .collect();
    Mapped {
        code: out.status.code(),
        rows,
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The unit square's corners, then `more` anchors.
fn square_and(more: &str) -> String {
    format!("0,0\n100,0\n0,100\n100,100\n{more}")
}

#[test]
fn map_flags_query_points_too_large_for_its_arithmetic() {
    let m = map_texts(
        &square_and("50,50\n"),
        "3,2\n104,1\n1,103\n98,99\n55,48\n",
        "10,10\n1e300,5\n",
        &[],
    );
    // Exit 3 (partial): every row is written, the bad one flagged.
    assert_eq!(m.code, Some(3), "{}", m.stderr);
    assert_eq!(m.rows.len(), 2);
    assert!(
        m.stderr.contains("warning: query point 1 of"),
        "{}",
        m.stderr
    );
}

#[test]
fn map_merges_coincident_anchors_when_asked_as_its_error_suggests() {
    let b = "1,1\n101,0\n0,101\n100,100\n52,50\n50,52\n";
    let exact = square_and("50,50\n50,50\n");
    let near = square_and("50,50\n50.000000001,50\n");
    // Unasked, nothing is merged, and the error names the option.
    let m = map_texts(&exact, b, "50,50\n", &[]);
    assert_eq!(m.code, Some(1));
    assert!(m.stderr.contains("--merge-distance"), "{}", m.stderr);
    // 0 merges exact duplicates only; 0.5 the near ones too. The merged
    // anchor goes to the mean of its targets, (51, 51).
    let m = map_texts(&near, b, "50,50\n", &["--merge-distance", "0"]);
    assert_eq!(m.code, Some(1), "{}", m.stderr);
    for (a, d) in [(&exact, "0"), (&near, "0.5")] {
        let m = map_texts(a, b, "50,50\n", &["--merge-distance", d]);
        assert_eq!(m.code, Some(0), "{}", m.stderr);
        assert!(
            m.stderr.contains("merged coincident anchors 4+5"),
            "{}",
            m.stderr
        );
        let [x, y] = m.rows[0];
        assert!(
            (x - 51.0).abs() < 1e-9 && (y - 51.0).abs() < 1e-9,
            "{:?}",
            m.rows
        );
    }
}

#[test]
fn map_inverse_keeps_going_past_a_point_it_cannot_invert() {
    // The centre anchor is pulled past the right edge: the map folds, and
    // (120, 50) has no preimage Newton reaches from the affine start.
    let m = map_texts(
        &square_and("50,50\n"),
        &square_and("160,50\n"),
        "120,50\n10,10\n",
        &["--inverse"],
    );
    assert_eq!(m.code, Some(3), "{}", m.stderr);
    assert_eq!(m.rows.len(), 2);
    assert!(m.rows[0].iter().all(|v| v.is_nan()), "{:?}", m.rows);
    assert!(m.rows[1].iter().all(|v| v.is_finite()), "{:?}", m.rows);
    assert!(
        m.stderr.contains("warning: query point 0 of") && m.stderr.contains("did not converge"),
        "{}",
        m.stderr
    );
}

#[test]
fn map_inverse_warns_of_a_preimage_where_the_map_folds() {
    // Two anchors swap places: the map reverses orientation between them.
    let m = map_texts(
        &square_and("40,50\n60,50\n"),
        &square_and("60,50\n40,50\n"),
        "50,50\n10,90\n",
        &["--inverse"],
    );
    // Still a preimage: written, exit 0, but flagged.
    assert_eq!(m.code, Some(0), "{}", m.stderr);
    let [x, y] = m.rows[0];
    assert!(
        (x - 50.0).abs() < 1e-6 && (y - 50.0).abs() < 1e-6,
        "{:?}",
        m.rows
    );
    assert!(
        m.stderr.contains("query point 0 of") && m.stderr.contains("folds"),
        "{}",
        m.stderr
    );
    // The second point's preimage is where the map keeps its orientation.
    assert!(!m.stderr.contains("query point 1 of"), "{}", m.stderr);
    // A similarity never folds, even fitted to anchors whose least-squares
    // affine fit mirrors ((x, y) → (2x, −y/2)).
    let mirrored = "0,0\n200,0\n0,-50\n200,-50\n";
    let m = map_texts(
        &square_and(""),
        mirrored,
        "50,50\n",
        &["--inverse", "--kernel", "similarity"],
    );
    assert_eq!(m.code, Some(0), "{}", m.stderr);
    assert!(!m.stderr.contains("folds"), "{}", m.stderr);
}

/// A copy of the shipped synthetic set in `dir/images`, for tests that
/// change it or could write into it.
fn synthetic_copy(dir: &Path) -> PathBuf {
    let d = dir.join("images");
    std::fs::create_dir(&d).unwrap();
    for e in std::fs::read_dir(synthetic()).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, d.join(p.file_name().unwrap())).unwrap();
    }
    d
}

#[test]
fn template_mean_refuses_to_overwrite_an_input() {
    let tmp = tempfile::tempdir().unwrap();
    // A copy of the synthetic set: should the refusal break, the test's
    // outputs must not land on the shipped data.
    let d = synthetic_copy(tmp.path());
    let csv = tmp.path().join("landmarks.csv");
    std::fs::copy(d.join("landmarks.csv"), &csv).unwrap();
    let before = std::fs::read(&csv).unwrap();
    for out in [csv.clone(), d.join("copy00.png")] {
        let o = bin()
            .args(["template", "mean", "--landmarks"])
            .arg(&csv)
            .arg("--images")
            .arg(&d)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(2),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("would overwrite the input"), "{err}");
    }
    assert_eq!(std::fs::read(&csv).unwrap(), before);
}

#[test]
fn template_mean_takes_the_frame_most_images_have() {
    // The first image by name has another size than the seven others: the
    // mean is placed on the majority's canvas, and a note says why.
    let tmp = tempfile::tempdir().unwrap();
    let d = synthetic_copy(tmp.path());
    image::RgbImage::new(300, 200)
        .save(d.join("copy00.png"))
        .unwrap();
    let out = tmp.path().join("mean.txt");
    let o = bin()
        .args(["template", "mean", "--landmarks"])
        .arg(d.join("landmarks.csv"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    let t = std::fs::read_to_string(&out).unwrap();
    assert!(t.contains("canvas: 256x256\n"), "{t}");
    assert!(
        t.contains("note: 7 of the 8 images are 256x256 (the mean template's frame)"),
        "{t}"
    );
}

#[test]
fn a_canvas_too_small_for_its_anchors_says_they_were_merged() {
    // On a 2×2 canvas frl189's points lie within 0.5 px of each other: the
    // error says the merge left too few anchors (it said "needs at least 3
    // anchors, got 1" of 189 points).
    let faces = require!(common::faces("frl_london_neutral"));
    let tmp = tempfile::tempdir().unwrap();
    let o = bin()
        .args(["-q", "run", "--landmarks"])
        .arg(faces.join("001_03.tem"))
        .args([
            "--template",
            "frl189",
            "--size",
            "2x2",
            "--mode",
            "tps",
            "--out",
        ])
        .arg(tmp.path().join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("--merge-distance 0.5 px merged the 189 alignment points into"),
        "{err}"
    );
}

#[test]
fn huge_coordinates_print_in_scientific_notation() {
    let tmp = tempfile::tempdir().unwrap();
    let d = synthetic();
    let lm = tmp.path().join("huge.csv");
    std::fs::write(
        &lm,
        format!(
            "image,x0,y0,x1,y1,x2,y2\n{},1e300,5,10,10,20,5\n",
            d.join("face.png").display()
        ),
    )
    .unwrap();
    let tpl = tmp.path().join("tpl.csv");
    std::fs::write(&tpl, "x,y\n1,5\n10,10\n20,5\n").unwrap();
    let out = bin()
        .args(["-q", "run", "--landmarks"])
        .arg(&lm)
        .arg("--template")
        .arg(&tpl)
        .args(["--size", "64x64", "--out"])
        .arg(tmp.path().join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("landmark 0 at (1.000e300, 5.0)"), "{err}");
    assert!(err.len() < 400, "{err}");
}

#[test]
fn map_inverse_round_trips() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a.csv");
    let b = tmp.path().join("b.csv");
    std::fs::write(&a, "x,y\n0,0\n100,0\n0,100\n100,100\n50,50\n").unwrap();
    std::fs::write(&b, "x,y\n3,2\n104,1\n1,103\n98,99\n55,48\n").unwrap();
    let out = map_cmd(&a, &b, &b).arg("--inverse").output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let want = [
        [0.0, 0.0],
        [100.0, 0.0],
        [0.0, 100.0],
        [100.0, 100.0],
        [50.0, 50.0],
    ];
    for (l, w) in text.lines().skip(1).zip(want) {
        let (x, y) = l.split_once(',').unwrap();
        assert!(
            (x.parse::<f64>().unwrap() - w[0]).abs() < 1e-6
                && (y.parse::<f64>().unwrap() - w[1]).abs() < 1e-6,
            "{l}"
        );
    }
}

#[test]
fn run_on_shipped_data_and_exit_codes() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/synthetic");
    let tmp = tempfile::tempdir().unwrap();
    let out = bin()
        .args(["--quiet", "run", "--landmarks"])
        .arg(data.join("landmarks.csv"))
        .arg("--template")
        .arg(data.join("template.csv"))
        .args(["--size", "256x256", "--mode", "tps", "--out"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("8 aligned, 0 failed"));
    assert!(tmp.path().join("composite.png").is_file());
    assert!(tmp.path().join("composite.csv").is_file());
    let report = std::fs::read_to_string(tmp.path().join("report.csv")).unwrap();
    assert!(report.starts_with("image,status,message,align_rms_px,all_rms_px"));
    assert_eq!(report.lines().count(), 9);

    // One missing image: partial failure, exit 3, the rest goes on.
    let text = std::fs::read_to_string(data.join("landmarks.csv")).unwrap();
    let broken = tmp.path().join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    for f in std::fs::read_dir(&data).unwrap() {
        let p = f.unwrap().path();
        if p.extension().is_some_and(|e| e == "png") {
            std::fs::copy(&p, broken.join(p.file_name().unwrap())).unwrap();
        }
    }
    std::fs::remove_file(broken.join("copy03.png")).unwrap();
    std::fs::write(broken.join("lm.csv"), &text).unwrap();
    let out2 = tmp.path().join("out2");
    let o = bin()
        .args(["--quiet", "run", "--landmarks"])
        .arg(broken.join("lm.csv"))
        .arg("--template")
        .arg(data.join("template.csv"))
        .args(["--size", "256x256", "--mode", "similarity", "--out"])
        .arg(&out2)
        .output()
        .unwrap();
    common::assert_exit(&o, 3);
    assert!(String::from_utf8_lossy(&o.stdout).contains("7 aligned, 1 failed"));
    let report = std::fs::read_to_string(out2.join("report.csv")).unwrap();
    assert!(
        report
            .lines()
            .any(|l| l.contains("copy03") && l.contains(",error,")),
        "{report}"
    );

    // Landmarks with a header and no face: nothing could be done, exit 1.
    let header = text.lines().next().unwrap().to_string() + "\n";
    std::fs::write(broken.join("empty.csv"), header).unwrap();
    let o = bin()
        .args(["--quiet", "run", "--landmarks"])
        .arg(broken.join("empty.csv"))
        .arg("--template")
        .arg(data.join("template.csv"))
        .args(["--size", "64x64", "--out"])
        .arg(tmp.path().join("out-empty"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no face"),
        "{o:?}"
    );

    // --out over an input is refused with exit 2.
    let o = bin()
        .args(["--quiet", "run", "--landmarks"])
        .arg(broken.join("lm.csv"))
        .arg("--template")
        .arg(data.join("template.csv"))
        .args(["--size", "256x256", "--out"])
        .arg(&broken)
        .arg("--composite")
        .arg(broken.join("copy00.png"))
        .output()
        .unwrap();
    common::assert_exit(&o, 2);
}

fn synthetic() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/synthetic")
}

/// `facenorm --quiet CMD` on the synthetic set and its template; the
/// caller adds the size, options and output.
fn on_synthetic(cmd: &str) -> Command {
    let d = synthetic();
    let mut c = bin();
    c.args(["--quiet", cmd, "--landmarks"])
        .arg(d.join("landmarks.csv"))
        .arg("--template")
        .arg(d.join("template.csv"));
    c
}

/// `facenorm -q run` of the synthetic set on a `size` canvas, with `args`,
/// into `out`.
fn run_synthetic(size: &str, args: &[&str], out: &Path) -> std::process::Output {
    on_synthetic("run")
        .args(["--size", size])
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// `facenorm -q align` of the synthetic set onto its template, 128×128.
fn align_synthetic(out: &Path, extra: &[&str]) -> std::process::Output {
    let d = synthetic();
    bin()
        .args(["--quiet", "align", "--landmarks"])
        .arg(d.join("landmarks.csv"))
        .arg("--template")
        .arg(d.join("template.csv"))
        .args(["--size", "128x128", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// The rows of a wide landmark CSV: name and flat coordinates.
fn wide_rows(path: &Path) -> Vec<(String, Vec<f64>)> {
    let mut r = csv::Reader::from_path(path).unwrap();
    r.records()
        .map(|x| {
            let x = x.unwrap();
            (
                x[0].to_string(),
                x.iter().skip(1).map(|v| v.parse().unwrap()).collect(),
            )
        })
        .collect()
}

#[test]
fn composite_writes_the_mean_landmarks_of_what_it_averaged() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("a");
    let o = align_synthetic(&out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dir = out.join("aligned");
    let rows = wide_rows(&dir.join("landmarks.csv"));
    assert_eq!(rows.len(), 8);
    // Leave one image out: its row must not count.
    std::fs::remove_file(dir.join("copy02.png")).unwrap();
    let comp = tmp.path().join("comp.png");
    let o = bin()
        .args(["--quiet", "composite"])
        .arg(&dir)
        .arg("--out")
        .arg(&comp)
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    assert!(String::from_utf8_lossy(&o.stdout).contains("7 averaged, 0 failed"));
    let mean = wide_rows(&tmp.path().join("comp.csv"));
    assert_eq!(mean.len(), 1);
    assert_eq!(
        mean[0].0, "comp.png",
        "the row names the composite beside it"
    );
    let kept: Vec<&Vec<f64>> = rows
        .iter()
        .filter(|(n, _)| n != "copy02.png")
        .map(|(_, v)| v)
        .collect();
    for (k, got) in mean[0].1.iter().enumerate() {
        let want = kept.iter().map(|v| v[k]).sum::<f64>() / kept.len() as f64;
        assert!((got - want).abs() < 1e-9, "coordinate {k}: {got} vs {want}");
    }
    // The mean of all eight differs, so the left-out row really was left out.
    let all = rows.iter().map(|(_, v)| v[0]).sum::<f64>() / 8.0;
    assert!((mean[0].1[0] - all).abs() > 1e-6);

    // An image with no row: no landmark file rather than a wrong mean.
    std::fs::copy(dir.join("copy00.png"), dir.join("extra.png")).unwrap();
    let comp2 = tmp.path().join("comp2.png");
    let o = bin()
        .args(["--quiet", "composite"])
        .arg(&dir)
        .arg("--out")
        .arg(&comp2)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no row in"));
    assert!(!tmp.path().join("comp2.csv").exists());

    // --out whose landmarks would replace DIR/landmarks.csv: usage error.
    let o = bin()
        .args(["--quiet", "composite"])
        .arg(&dir)
        .arg("--out")
        .arg(dir.join("landmarks.png"))
        .output()
        .unwrap();
    common::assert_exit(&o, 2);
    assert_eq!(wide_rows(&dir.join("landmarks.csv")).len(), 8);
}

#[test]
fn composite_exit_codes_and_closing_line() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("a");
    assert!(align_synthetic(&out, &[]).status.success());
    let dir = out.join("aligned");
    let comp = |name: &str| {
        bin()
            .args(["--quiet", "composite"])
            .arg(&dir)
            .arg("--out")
            .arg(tmp.path().join(name))
            .output()
            .unwrap()
    };
    std::fs::write(dir.join("copy00.png"), "not a picture").unwrap();
    let o = comp("c1.png");
    common::assert_exit(&o, 3);
    assert!(String::from_utf8_lossy(&o.stdout).contains("7 averaged, 1 failed"));
    assert!(tmp.path().join("c1.png").is_file());
    for i in 1..8 {
        std::fs::write(dir.join(format!("copy{i:02}.png")), "not a picture").unwrap();
    }
    let o = comp("c2.png");
    common::assert_exit(&o, 1);
    assert!(String::from_utf8_lossy(&o.stdout).contains("0 averaged, 8 failed"));
    assert!(String::from_utf8_lossy(&o.stderr).contains("copy07.png"));
    assert!(!tmp.path().join("c2.png").exists());
}

#[test]
fn depth_8_writes_an_8_bit_png_composite() {
    let tmp = tempfile::tempdir().unwrap();
    // run
    let o = run_synthetic("128x128", &["--depth", "8"], &tmp.path().join("r"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bits = |p: &Path| image::open(p).unwrap().color();
    assert_eq!(
        bits(&tmp.path().join("r/composite.png")),
        image::ColorType::Rgb8
    );
    // align --composite, 8 and the 16-bit default
    let a8 = tmp.path().join("a8.png");
    let o = align_synthetic(
        &tmp.path().join("a"),
        &["--depth", "8", "--composite", a8.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(bits(&a8), image::ColorType::Rgb8);
    let a16 = tmp.path().join("a16.png");
    let o = align_synthetic(
        &tmp.path().join("b"),
        &["--composite", a16.to_str().unwrap()],
    );
    assert!(o.status.success());
    assert_eq!(bits(&a16), image::ColorType::Rgb16);
    // composite
    let c8 = tmp.path().join("c8.png");
    let o = bin()
        .args(["--quiet", "composite"])
        .arg(tmp.path().join("a/aligned"))
        .arg("--out")
        .arg(&c8)
        .args(["--depth", "8"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(bits(&c8), image::ColorType::Rgb8);
    // 16 bits into a JPEG, or a depth that does not exist: usage errors.
    for (depth, out) in [("16", "c.jpg"), ("12", "c.png")] {
        let o = bin()
            .args(["--quiet", "composite"])
            .arg(tmp.path().join("a/aligned"))
            .arg("--out")
            .arg(tmp.path().join(out))
            .args(["--depth", depth])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "--depth {depth} {out}");
        assert!(!tmp.path().join(out).exists());
    }
    let o = align_synthetic(
        &tmp.path().join("j"),
        &[
            "--depth",
            "16",
            "--composite",
            tmp.path().join("j.jpg").to_str().unwrap(),
        ],
    );
    common::assert_exit(&o, 2);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--depth 16"));
}

#[test]
fn mean_template_with_every_image_missing_exits_1_with_a_report() {
    let tmp = tempfile::tempdir().unwrap();
    // The landmarks alone, without their images.
    let lm = tmp.path().join("lm.csv");
    std::fs::copy(synthetic().join("landmarks.csv"), &lm).unwrap();
    let out = tmp.path().join("out");
    for cmd in ["run", "align"] {
        let o = bin()
            .args(["--quiet", cmd, "--landmarks"])
            .arg(&lm)
            .args(["--template", "mean", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{cmd}: {err}");
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("0 aligned, 8 failed"),
            "{cmd}"
        );
        assert!(err.contains("image not found"), "{cmd}: {err}");
        let report = std::fs::read_to_string(out.join("report.csv")).unwrap();
        let rows: Vec<&str> = report.lines().skip(1).collect();
        assert_eq!(rows.len(), 8, "{report}");
        assert!(rows.iter().all(|r| r.contains(",error,")), "{report}");
        std::fs::remove_dir_all(&out).unwrap();
    }
    // A usage error with the same template still exits 2.
    let d = synthetic();
    let o = bin()
        .args(["--quiet", "run", "--landmarks"])
        .arg(d.join("landmarks.csv"))
        .args(["--template", "mean", "--points", "no-such-set", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    common::assert_exit(&o, 2);
}

#[test]
fn facenorm_simd_caps_the_kernels_and_a_bad_value_is_named() {
    // The main job on the shipped synthetic faces, once through the scalar
    // paths and once with a value that is not a level: both succeed, and
    // the second says which value it ignored.
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/synthetic");
    for (value, warned) in [("scalar", false), ("avx-2", true)] {
        let tmp = tempfile::tempdir().unwrap();
        let out = bin()
            .env("FACENORM_SIMD", value)
            .args([
                "-q",
                "run",
                "--mode",
                "tps",
                "--size",
                "64x64",
                "--landmarks",
            ])
            .arg(data.join("landmarks.csv"))
            .arg("--template")
            .arg(data.join("template.csv"))
            .arg("--out")
            .arg(tmp.path().join("out"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{value}: {err}");
        assert_eq!(
            err.contains("FACENORM_SIMD=\"avx-2\" is not one of scalar, avx2, avx512"),
            warned,
            "{value}: {err}"
        );
        assert!(tmp.path().join("out/composite.png").exists(), "{value}");
    }
}

#[test]
fn a_canvas_beyond_the_machines_memory_is_an_error_not_an_abort() {
    // 65536² composites need ~220 GB: the allocation used to abort the
    // process (SIGABRT, a backtrace) before any face was read.
    let tmp = tempfile::tempdir().unwrap();
    let out = run_synthetic(
        "65536x65536",
        &["--mode", "similarity"],
        &tmp.path().join("out"),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        matches!(out.status.code(), Some(1 | 2)),
        "{:?}: {err}",
        out.status
    );
    assert!(err.contains("65536×65536 composite needs about"), "{err}");
    assert!(
        !err.contains("panicked") && !err.contains("backtrace"),
        "{err}"
    );
}

#[test]
fn aligned_images_whose_names_collide_are_all_kept() {
    // `a.png` and `a.ppm` both became `aligned/a.png`: "2 aligned", one
    // file, and at 2 threads a random failure. Each keeps its extension.
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    let inp = tmp.path().join("in");
    std::fs::create_dir_all(&inp).unwrap();
    std::fs::copy(d.join("copy00.png"), inp.join("a.png")).unwrap();
    image::open(d.join("copy01.png"))
        .unwrap()
        .to_rgb8()
        .save(inp.join("a.ppm"))
        .unwrap();
    let text = std::fs::read_to_string(d.join("landmarks.csv")).unwrap();
    let header = text.lines().next().unwrap();
    let row = |name: &str, from: &str| {
        let l = text.lines().find(|l| l.starts_with(from)).unwrap();
        format!("{name}{}", &l[from.len()..])
    };
    let csv = format!(
        "{header}\n{}\n{}\n",
        row("a.png", "copy00.png"),
        row("a.ppm", "copy01.png")
    );
    std::fs::write(inp.join("lm.csv"), csv).unwrap();
    let out = tmp.path().join("out");
    let o = bin()
        .args(["--quiet", "--threads", "2", "align", "--landmarks"])
        .arg(inp.join("lm.csv"))
        .arg("--template")
        .arg(d.join("template.csv"))
        .args(["--size", "64x64", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    let aligned = out.join("aligned");
    for f in ["a.png.png", "a.ppm.png"] {
        assert!(aligned.join(f).is_file(), "{f} missing");
    }
    assert!(!aligned.join("a.png").exists());
    // Their landmarks name the aligned images, and `composite` finds them.
    let names: Vec<String> = wide_rows(&aligned.join("landmarks.csv"))
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    assert_eq!(names, ["a.png.png", "a.ppm.png"]);
    let o = bin()
        .args(["--quiet", "composite"])
        .arg(&aligned)
        .arg("--out")
        .arg(tmp.path().join("c.png"))
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    assert!(String::from_utf8_lossy(&o.stdout).contains("2 averaged, 0 failed"));
    assert!(tmp.path().join("c.csv").is_file());
}

#[test]
fn options_that_fail_every_face_are_refused_once_as_usage() {
    // They used to fail face after face, each blamed on its landmark line,
    // with exit 1.
    let tmp = tempfile::tempdir().unwrap();
    // Options the command can judge alone say so up front; the others are
    // found on the template itself ("cannot align any face").
    for (args, want, on_template) in [
        (&["--mode", "tps", "--lambda=-1"][..], "lambda", true),
        (
            &["--mode", "rbf", "--kernel", "gaussian", "--sigma", "0"],
            "sigma",
            true,
        ),
        (
            &["--mode", "rbf", "--kernel", "power", "--alpha", "5"],
            "--alpha: power exponent",
            false,
        ),
        (
            &["--mode", "similarity", "--points", "0"],
            "at least 2 point pairs",
            true,
        ),
        (
            &["--mode", "affine", "--points", "0,1"],
            "at least 3 alignment points",
            true,
        ),
    ] {
        let out = tmp.path().join(args.join("_").replace(['-', ','], ""));
        let o = run_synthetic("64x64", args, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.matches(want).count(), 1, "{args:?}: {err}");
        assert_eq!(
            err.contains("cannot align any face"),
            on_template,
            "{args:?}: {err}"
        );
        assert!(!out.join("report.csv").exists(), "{args:?}");
    }
}

#[test]
fn a_named_template_keeps_the_faces_it_fits_whatever_the_majority() {
    // One face fits the 25-point template, two have 3 points: the batch's
    // majority vote used to drop the one good face ("0 aligned").
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    let inp = tmp.path().join("in");
    std::fs::create_dir_all(&inp).unwrap();
    let text = std::fs::read_to_string(d.join("landmarks.csv")).unwrap();
    let pts = |name: &str, n: usize| {
        let row = text.lines().find(|l| l.starts_with("copy00.png")).unwrap();
        let v: Vec<&str> = row.split(',').skip(1).collect();
        let body: String = v[..2 * n]
            .chunks(2)
            .map(|p| format!("{} {}\n", p[0], p[1]))
            .collect();
        std::fs::write(
            inp.join(format!("{name}.pts")),
            format!("version: 1\nn_points: {n}\n{{\n{body}}}\n"),
        )
        .unwrap();
        std::fs::copy(d.join("copy00.png"), inp.join(format!("{name}.png"))).unwrap();
    };
    pts("good", 25);
    pts("short1", 3);
    pts("short2", 3);
    let out = tmp.path().join("out");
    let o = bin()
        .args(["--quiet", "run", "--landmarks"])
        .arg(&inp)
        .arg("--template")
        .arg(d.join("template.csv"))
        .args(["--size", "64x64", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("1 aligned, 2 failed"));
    assert_eq!(err.matches("has 3 points but template").count(), 2, "{err}");
}

#[test]
fn options_the_mode_ignores_are_noted_and_negative_values_parse() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |args: &[&str], out: &str| run_synthetic("64x64", args, &tmp.path().join(out));
    let o = run(
        &["--mode", "tps", "--sigma", "0.02", "--format", "jpg"],
        "a",
    );
    common::assert_exit(&o, 0);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("note: --sigma has no effect with --mode tps"),
        "{err}"
    );
    assert!(err.contains("add --keep-aligned"), "{err}");
    // `--lambda -1` reaches the check of λ (it was an unknown argument '-1').
    let o = run(&["--mode", "tps", "--lambda", "-1"], "b");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("lambda of anchor 0 is -1"), "{err}");
}

#[test]
fn a_mistyped_built_in_template_lists_the_built_ins() {
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    let o = bin()
        .args(["--quiet", "run", "--landmarks"])
        .arg(d.join("landmarks.csv"))
        .args(["--template", "frl189x", "--size", "64x64", "--out"])
        .arg(tmp.path().join("o"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("no built-in template 'frl189x'"), "{err}");
    assert!(err.contains("frl189, ibug68"), "{err}");
}

#[test]
fn a_template_off_its_canvas_and_stale_aligned_images_are_noted() {
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    // The synthetic template is drawn on 256²: on 128² most of it is off.
    let o = run_synthetic("128x128", &[], &tmp.path().join("small"));
    common::assert_exit(&o, 0);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("points lie outside its 128×128 canvas"),
        "{err}"
    );
    // A warning, not a note that says warning.
    assert!(
        err.contains("\nwarning: ") || err.starts_with("warning: "),
        "{err}"
    );
    assert!(!err.contains("note: warning"), "{err}");
    // On its own canvas, no such note.
    let out = tmp.path().join("al");
    let align = |lm: &Path| {
        bin()
            .args(["--quiet", "align", "--landmarks"])
            .arg(lm)
            .arg("--template")
            .arg(d.join("template.csv"))
            .args(["--size", "256x256", "--out"])
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = align(&d.join("landmarks.csv"));
    common::assert_exit(&o, 0);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("outside"), "{err}");
    assert!(!err.contains("did not write"), "{err}");
    // Three faces into the same folder: the other five stay, and are noted.
    let text = std::fs::read_to_string(d.join("landmarks.csv")).unwrap();
    let three: Vec<&str> = text.lines().take(4).collect();
    let inp = tmp.path().join("three");
    std::fs::create_dir_all(&inp).unwrap();
    std::fs::write(inp.join("lm.csv"), three.join("\n") + "\n").unwrap();
    for l in &three[1..] {
        let name = l.split(',').next().unwrap();
        std::fs::copy(d.join(name), inp.join(name)).unwrap();
    }
    let o = align(&inp.join("lm.csv"));
    common::assert_exit(&o, 0);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("also holds 5 aligned image(s) this run did not write"),
        "{err}"
    );
}

#[test]
fn two_alignment_points_are_too_few_for_an_affine_or_radial_map_and_say_so() {
    let tmp = tempfile::tempdir().unwrap();
    for mode in ["affine", "tps"] {
        let out = run_synthetic(
            "64x64",
            &["--mode", mode, "--points", "0,1"],
            &tmp.path().join(mode),
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{mode}: {err}");
        assert!(
            err.contains("needs at least 3 alignment points"),
            "{mode}: {err}"
        );
    }
}

#[test]
fn too_many_threads_are_refused_naming_the_cap() {
    // 100 000 threads hung while starting; 5000 took 900 MB.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("s");
    let err = common::stderr_of(
        bin()
            .args(["--threads", "100000", "synth", "--copies", "1", "--out"])
            .arg(&out),
        2,
    );
    assert!(
        err.contains("--threads 100000") && err.contains("at most"),
        "{err}"
    );
    assert!(!out.exists(), "nothing is written");
}

#[test]
fn a_thumbnail_width_beyond_memory_is_refused_before_any_work() {
    // --thumb-width 100000 aborted: "memory allocation of 49315200000 bytes failed".
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    for (w, code) in [("100000", 2), ("0", 2)] {
        let out = tmp.path().join(w);
        let err = common::stderr_of(
            bin()
                .args(["--quiet", "compare", "--landmarks"])
                .arg(d.join("landmarks.csv"))
                .arg("--template")
                .arg(d.join("template.csv"))
                .args(["--size", "64x64", "--thumb-width", w, "--out"])
                .arg(&out),
            code,
        );
        assert!(
            err.contains("--thumb-width") && err.contains("16..=4096"),
            "{err}"
        );
        assert!(!out.exists());
    }
}

#[test]
fn negative_option_values_reach_their_checks() {
    // `--weights -1,2` was clap's "unexpected argument '-1'", whose tip
    // (`-- -1`) does not work; each now gets the option's own message.
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (d.join("copy00.png"), d.join("copy01.png"));
    let pairs = tmp.path().join("p.csv");
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,40,40\n216,40,216,40\n40,216,40,216\n",
    )
    .unwrap();
    let out = tmp.path().join("o.png");
    let cases: Vec<(Command, &str)> = vec![
        (
            {
                let mut c = bin();
                c.arg("blend").arg(&a).arg(&b).args(["--weights", "-1,2"]);
                c
            },
            "weight 0 is -1",
        ),
        (
            {
                let mut c = bin();
                c.arg("warp").arg(&a).arg("--pairs").arg(&pairs);
                c.args(["--max-map-error", "-1"]);
                c
            },
            "--max-map-error must be a number ≥ 0",
        ),
        (
            {
                let mut c = bin();
                c.arg("warp").arg(&a).arg("--pairs").arg(&pairs);
                c.args(["--merge-distance", "-0.5"]);
                c
            },
            "--merge-distance must be a number ≥ 0",
        ),
        (
            {
                let mut c = bin();
                c.arg("animate").arg(&a).arg("--pairs").arg(&pairs);
                c.args(["--lambdas", "-1,0"]);
                c
            },
            "--lambdas: λ = -1",
        ),
    ];
    for (mut c, want) in cases {
        let err = common::stderr_of(c.arg("--out").arg(&out), 2);
        assert!(err.contains(want), "{want}: {err}");
        assert!(!err.contains("-- -1"), "{err}");
    }
    let err = common::stderr_of(
        on_synthetic("compare")
            .args(["--size", "64x64", "--smooth-step", "-2", "--out"])
            .arg(tmp.path().join("c")),
        2,
    );
    assert!(err.contains("--smooth-step must be a number ≥ 1"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_negative_checkpoint_interval_is_refused() {
    // --checkpoint=-1 was clamped to 0 without a word.
    let tmp = tempfile::tempdir().unwrap();
    for v in ["-1", "NaN"] {
        let out = tmp.path().join(v);
        let o = run_synthetic("64x64", &["--checkpoint", v], &out);
        common::assert_exit(&o, 2);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(&format!("--checkpoint {v}")) && err.contains("≥ 0"),
            "{err}"
        );
        assert!(!out.exists());
    }
}

#[test]
fn synth_with_no_copies_is_refused_before_writing() {
    // It wrote face.png and template.csv, then failed with exit 1.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    let err = common::stderr_of(bin().args(["synth", "--copies", "0", "--out"]).arg(&out), 2);
    assert!(err.contains("--copies must be at least 1"), "{err}");
    assert!(!out.exists());
}

#[test]
fn an_output_without_an_image_extension_is_a_usage_error_everywhere() {
    // warp and blend exited 1 after the work, run and composite 2.
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    let pairs = tmp.path().join("p.csv");
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,40,40\n216,40,216,40\n40,216,40,216\n",
    )
    .unwrap();
    let x = tmp.path().join("x");
    let mut warp = bin();
    warp.arg("warp")
        .arg(d.join("face.png"))
        .arg("--pairs")
        .arg(&pairs);
    let mut blend = bin();
    blend
        .arg("blend")
        .arg(d.join("copy00.png"))
        .arg(d.join("copy01.png"));
    let mut overlay = bin();
    overlay
        .arg("overlay")
        .arg(d.join("face.png"))
        .arg("--landmarks")
        .arg(d.join("template.csv"));
    let mut grid = bin();
    grid.args(["grid", "--size", "64x64", "--pairs"])
        .arg(&pairs);
    let mut composite = bin();
    composite.arg("composite").arg(&d);
    for mut c in [warp, blend, overlay, grid, composite] {
        let err = common::stderr_of(c.arg("--out").arg(&x), 2);
        assert!(err.contains(&*x.to_string_lossy()), "{err}");
        assert!(!x.exists());
    }
}

#[test]
fn align_refuses_the_landmarks_folder_as_out_as_run_does() {
    // align wrote report.csv and aligned/ among the faces; run refused.
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    let inp = tmp.path().join("in");
    std::fs::create_dir_all(&inp).unwrap();
    let text = std::fs::read_to_string(d.join("landmarks.csv")).unwrap();
    let row: Vec<&str> = text.lines().nth(1).unwrap().split(',').skip(1).collect();
    let body: String = row
        .chunks(2)
        .map(|p| format!("{} {}\n", p[0], p[1]))
        .collect();
    std::fs::write(
        inp.join("a.pts"),
        format!("version: 1\nn_points: 25\n{{\n{body}}}\n"),
    )
    .unwrap();
    std::fs::copy(d.join("copy00.png"), inp.join("a.png")).unwrap();
    for cmd in ["align", "run"] {
        let err = common::stderr_of(
            bin()
                .args(["--quiet", cmd, "--landmarks"])
                .arg(&inp)
                .arg("--template")
                .arg(d.join("template.csv"))
                .args(["--size", "64x64", "--out"])
                .arg(&inp),
            2,
        );
        assert!(
            err.contains("would lie inside the landmarks folder"),
            "{cmd}: {err}"
        );
        let mut names: Vec<_> = std::fs::read_dir(&inp)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        assert_eq!(names, ["a.png", "a.pts"], "{cmd}: nothing written");
    }
    // A subfolder is fine.
    let o = bin()
        .args(["--quiet", "align", "--landmarks"])
        .arg(&inp)
        .arg("--template")
        .arg(d.join("template.csv"))
        .args(["--size", "64x64", "--out"])
        .arg(inp.join("out"))
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
}

#[test]
fn compare_notes_unread_mode_parameters_and_refuses_a_split_too_small() {
    let tmp = tempfile::tempdir().unwrap();
    // `tps:sigma=0.1` ignored sigma without a word (run notes --sigma).
    let o = on_synthetic("compare")
        .args([
            "--size",
            "64x64",
            "--modes",
            "tps:sigma=0.1",
            "--folds",
            "2",
        ])
        .args(["--worst", "0", "--out"])
        .arg(tmp.path().join("a"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("note: sigma= has no effect in mode 'tps:sigma=0.1'"),
        "{err}"
    );
    // A 2-point split failed every face of every mode but similarity,
    // each with its own error, and exited 3.
    let out = tmp.path().join("b");
    let err = common::stderr_of(
        on_synthetic("compare")
            .args(["--size", "64x64", "--split", "0,1", "--out"])
            .arg(&out),
        2,
    );
    assert!(
        err.contains("--split 0,1 gives 2 point(s)")
            && err.contains("affine, tps")
            && !err.contains("failed:"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn warp_warns_when_its_points_lie_off_their_frames() {
    // DST given in the photograph's pixels with a small --size: the face
    // warped out of view, and a blank canvas was written without a word.
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    let pairs = tmp.path().join("p.csv");
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,400,400\n216,40,2160,400\n40,216,400,2160\n",
    )
    .unwrap();
    let out = tmp.path().join("o.png");
    let o = bin()
        .arg("warp")
        .arg(d.join("face.png"))
        .arg("--pairs")
        .arg(&pairs)
        .args(["--kernel", "affine", "--size", "64x64", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning: the target points (DST, the output's pixels)")
            && err.contains("64x64"),
        "{err}"
    );
    assert!(!err.contains("source points"), "{err}");
    // Points on their frames: no warning.
    std::fs::write(
        &pairs,
        "x,y,u,v\n40,40,40,40\n216,40,216,40\n40,216,40,216\n",
    )
    .unwrap();
    let o = bin()
        .arg("warp")
        .arg(d.join("face.png"))
        .arg("--pairs")
        .arg(&pairs)
        .args(["--kernel", "affine", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"));
}

#[test]
fn images_that_name_a_file_or_nothing_are_refused_once() {
    // A file as --images gave one "image not found" per row.
    let d = synthetic();
    let tmp = tempfile::tempdir().unwrap();
    for images in [d.join("face.png"), tmp.path().join("nowhere")] {
        let out = tmp.path().join("out");
        let err = common::stderr_of(
            on_synthetic("run")
                .args(["--size", "64x64", "--images"])
                .arg(&images)
                .arg("--out")
                .arg(&out),
            2,
        );
        assert!(
            err.contains(&format!("--images {}", images.display()))
                && err.contains("it names the folder the images are found in")
                && err.matches("--images").count() == 1,
            "{err}"
        );
        assert!(!out.exists());
    }
}

#[test]
fn composite_refuses_an_out_in_the_folder_it_searches() {
    // The images lie in o8/aligned/, their common folder: a composite in
    // o8 itself passed, and the next composite of o8 averaged it.
    let tmp = tempfile::tempdir().unwrap();
    let o8 = tmp.path().join("o8");
    let o = on_synthetic("align")
        .args(["--size", "64x64", "--out"])
        .arg(&o8)
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
    let c = o8.join("c.png");
    let err = common::stderr_of(bin().arg("composite").arg(&o8).arg("--out").arg(&c), 2);
    assert!(
        err.contains("among the aligned images it averages"),
        "{err}"
    );
    assert!(!c.exists());
    // Beside the folder is fine.
    let o = bin()
        .arg("composite")
        .arg(&o8)
        .arg("--out")
        .arg(tmp.path().join("c.png"))
        .output()
        .unwrap();
    common::assert_exit(&o, 0);
}
