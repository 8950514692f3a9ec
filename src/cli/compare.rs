//! `facenorm compare` (being written).

use super::Outcome;
use anyhow::Result;
use clap::Args;

/// Not yet implemented.
#[derive(Args, Debug)]
pub struct CompareArgs {}

pub fn run(_a: CompareArgs, _progress: bool) -> Result<Outcome> {
    anyhow::bail!("facenorm compare is not implemented yet")
}
