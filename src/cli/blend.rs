//! `facenorm blend` (being written).

use super::Outcome;
use anyhow::Result;
use clap::Args;

/// Not yet implemented.
#[derive(Args, Debug)]
pub struct BlendArgs {}

pub fn run(_a: BlendArgs) -> Result<Outcome> {
    anyhow::bail!("facenorm blend is not implemented yet")
}
