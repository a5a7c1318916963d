//! `planguard collect`, `planguard demo` and `planguard teleop`: not built yet.

use clap::Args;

/// Arguments of `planguard collect`.
#[derive(Args, Debug)]
pub struct CollectArgs {}

/// Arguments of `planguard demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {}

/// Arguments of `planguard teleop`.
#[derive(Args, Debug)]
pub struct TeleopArgs {}

/// Runs `planguard collect`.
pub fn run_collect(_args: CollectArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard collect` is not implemented yet")
}

/// Runs `planguard demo`.
pub fn run_demo(_args: DemoArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard demo` is not implemented yet")
}

/// Runs `planguard teleop`.
pub fn run_teleop(_args: TeleopArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard teleop` is not implemented yet")
}
