//! `facenorm animate` (being written).

use super::Outcome;
use anyhow::Result;
use clap::Args;

/// Not yet implemented.
#[derive(Args, Debug)]
pub struct AnimateArgs {}

pub fn run(_a: AnimateArgs) -> Result<Outcome> {
    anyhow::bail!("facenorm animate is not implemented yet")
}
