//! A progress bar on a terminal, nothing otherwise.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};
use std::io::IsTerminal;

/// A progress bar over `len` items, drawn on stderr only when it is a
/// terminal and `enabled` is set.
pub fn bar(len: u64, enabled: bool, what: &str) -> ProgressBar {
    if !enabled || !std::io::stderr().is_terminal() {
        return ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::hidden());
    }
    let pb = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} {rate} eta {eta} {wide_msg}")
    {
        // indicatif's own {per_sec} prints four decimals and a thousands
        // separator ("6,329.0104/s"): one decimal is what a rate needs.
        let rate = |s: &ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = write!(w, "{:.1}/s", s.per_sec());
        };
        pb.set_style(style.with_key("rate", rate).progress_chars("=> "));
    }
    pb.set_prefix(what.to_string());
    pb
}
