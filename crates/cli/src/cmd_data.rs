//! `planguard data`: not built yet (see the open issues).

use clap::Args;

/// Arguments of `planguard data`.
#[derive(Args, Debug)]
pub struct DataArgs {}

/// Runs `planguard data`.
pub fn run(_args: DataArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard data` is not implemented yet")
}
