//! `facenorm overlay` (being written).

use super::Outcome;
use anyhow::Result;
use clap::Args;

/// Not yet implemented.
#[derive(Args, Debug)]
pub struct OverlayArgs {}

pub fn run(_a: OverlayArgs) -> Result<Outcome> {
    anyhow::bail!("facenorm overlay is not implemented yet")
}
