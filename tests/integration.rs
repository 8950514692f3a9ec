//! All integration tests, in one binary: one crate to compile and link
//! instead of thirteen (each linked the whole library and its
//! dependencies), which is most of what `cargo test --release` spends after
//! building the library. Each module is one topic; filter by its name, e.g.
//! `cargo test --release --test integration fastpath::`.

#[macro_use]
mod common;

mod cli;
mod compare;
mod errors;
mod fastpath;
mod fuzz_regressions;
mod landmarks;
mod landmarks_roundtrip;
mod oracle;
mod pipeline;
mod reliability;
mod tools;
mod transform_props;
mod warp;
