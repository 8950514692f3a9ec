//! `facenorm bench` (being written).

use super::Outcome;
use anyhow::Result;
use clap::Args;

/// Not yet implemented.
#[derive(Args, Debug)]
pub struct BenchArgs {}

pub fn run(_a: BenchArgs) -> Result<Outcome> {
    anyhow::bail!("facenorm bench is not implemented yet")
}
