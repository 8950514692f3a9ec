//! `facenorm grid` (being written).

use super::Outcome;
use anyhow::Result;
use clap::Args;

/// Not yet implemented.
#[derive(Args, Debug)]
pub struct GridArgs {}

pub fn run(_a: GridArgs) -> Result<Outcome> {
    anyhow::bail!("facenorm grid is not implemented yet")
}
