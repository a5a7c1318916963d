//! `planguard dmp`: not built yet (see the open issues).

use clap::Args;

/// Arguments of `planguard dmp`.
#[derive(Args, Debug)]
pub struct DmpArgs {}

/// Runs `planguard dmp`.
pub fn run(_args: DmpArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard dmp` is not implemented yet")
}
