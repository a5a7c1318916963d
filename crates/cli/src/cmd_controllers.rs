//! `planguard controllers`: not built yet.

use clap::Args;

/// Arguments of `planguard controllers`.
#[derive(Args, Debug)]
pub struct ControllersArgs {}

/// Runs `planguard controllers`.
pub fn run(_args: ControllersArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard controllers` is not implemented yet")
}
