//! `planguard sim`: not built yet (see the open issues).

use clap::Args;

/// Arguments of `planguard sim`.
#[derive(Args, Debug)]
pub struct SimArgs {}

/// Runs `planguard sim`.
pub fn run(_args: SimArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard sim` is not implemented yet")
}
