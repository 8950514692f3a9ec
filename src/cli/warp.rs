//! `facenorm warp` (being written).

use super::Outcome;
use anyhow::Result;
use clap::Args;

/// Not yet implemented.
#[derive(Args, Debug)]
pub struct WarpArgs {}

pub fn run(_a: WarpArgs) -> Result<Outcome> {
    anyhow::bail!("facenorm warp is not implemented yet")
}
