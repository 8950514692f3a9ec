//! How the command line reports errors: each cause once, and the files
//! named.

use std::path::Path;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_facenorm"))
}

/// The operating system's text for a missing file, as Rust prints it.
fn not_found_text() -> String {
    std::fs::File::open("/definitely/not/here/facenorm")
        .unwrap_err()
        .to_string()
}

/// Runs facenorm in `dir` and returns (exit code, stderr).
fn run(dir: &Path, args: &[&str]) -> (Option<i32>, String) {
    let out = bin().current_dir(dir).args(args).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_missing_file_is_named_with_its_os_error_once() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("q.csv"), "x,y\n1,2\n").unwrap();
    let (code, err) = run(
        d.path(),
        &[
            "map",
            "--from",
            "nosuch.csv",
            "--to",
            "q.csv",
            "--points",
            "q.csv",
        ],
    );
    assert_eq!(code, Some(1), "{err}");
    let os = not_found_text();
    assert!(err.contains(&format!("nosuch.csv: {os}")), "{err}");
    assert_eq!(err.matches(&os).count(), 1, "{err}");
}

#[test]
fn a_context_over_an_os_error_keeps_the_os_error_once() {
    // `--lambda FILE` wraps the raw I/O error in a context: the chain must
    // still show the OS text (it is not in the context's message), once.
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("q.csv"), "x,y\n1,2\n3,4\n5,7\n").unwrap();
    let (code, err) = run(
        d.path(),
        &[
            "map",
            "--from",
            "q.csv",
            "--to",
            "q.csv",
            "--points",
            "q.csv",
            "--lambda",
            "nolambdas.txt",
        ],
    );
    assert_ne!(code, Some(0), "{err}");
    let os = not_found_text();
    assert!(err.contains("nolambdas.txt"), "{err}");
    assert_eq!(err.matches(&os).count(), 1, "{err}");
}

#[test]
fn a_missing_image_is_named_once() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("p.csv"), "x,y,u,v\n1,2,1,2\n").unwrap();
    let (code, err) = run(
        d.path(),
        &["warp", "nosuch.png", "--pairs", "p.csv", "--out", "o.png"],
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("nosuch.png"), "{err}");
    let os = not_found_text();
    assert_eq!(err.matches(&os).count(), 1, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
