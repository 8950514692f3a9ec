//! `facenorm figures` (being written).

use super::Outcome;
use anyhow::Result;
use clap::Args;

/// Not yet implemented.
#[derive(Args, Debug)]
pub struct FiguresArgs {}

pub fn run(_a: FiguresArgs) -> Result<Outcome> {
    anyhow::bail!("facenorm figures is not implemented yet")
}
