//! `planguard reproduce` and `planguard report`: not built yet.

use clap::Args;

/// Arguments of `planguard reproduce`.
#[derive(Args, Debug)]
pub struct ReproduceArgs {}

/// Arguments of `planguard report`.
#[derive(Args, Debug)]
pub struct ReportArgs {}

/// Runs `planguard reproduce`.
pub fn run_reproduce(_args: ReproduceArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard reproduce` is not implemented yet")
}

/// Runs `planguard report`.
pub fn run_report(_args: ReportArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard report` is not implemented yet")
}
