//! Shared helpers for the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// The `../shared` folder beside the checkout, or `None` (with a printed
/// reason) when it is missing outside CI. Under `CI=true` a missing folder
/// fails the test loudly.
pub fn shared() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared");
    if dir.join("DESIGN.md").is_file() {
        return Some(dir);
    }
    if std::env::var("CI")
        .map(|v| v == "true" || v == "1")
        .unwrap_or(false)
    {
        panic!(
            "../shared is missing at {} and CI=true: the real-data tests cannot run",
            dir.display()
        );
    }
    eprintln!("skipping: ../shared not found at {}", dir.display());
    None
}

/// A folder under `../shared/data/faces`, or `None` as for [`shared`].
pub fn faces(set: &str) -> Option<PathBuf> {
    shared().map(|s| s.join("data/faces").join(set))
}

/// The oracle folder, or `None` as for [`shared`].
pub fn oracle() -> Option<PathBuf> {
    shared().map(|s| s.join("oracle"))
}

/// Returns early from a test when `../shared` is absent (outside CI).
macro_rules! require {
    ($e:expr) => {
        match $e {
            Some(v) => v,
            None => return,
        }
    };
}

/// Asserts the exit status of a finished command, showing its stderr when
/// it differs.
pub fn assert_exit(o: &std::process::Output, code: i32) {
    assert_eq!(
        o.status.code(),
        Some(code),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Runs `cmd`, asserts its exit status (showing stderr when it differs) and
/// returns its stderr.
pub fn stderr_of(cmd: &mut std::process::Command, code: i32) -> String {
    let o = cmd.output().unwrap();
    assert_exit(&o, code);
    String::from_utf8_lossy(&o.stderr).into_owned()
}
