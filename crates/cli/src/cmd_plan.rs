//! `planguard learn`, `planguard plan` and `planguard run`: not built yet.

use clap::Args;

/// Arguments of `planguard learn`.
#[derive(Args, Debug)]
pub struct LearnArgs {}

/// Arguments of `planguard plan`.
#[derive(Args, Debug)]
pub struct PlanArgs {}

/// Arguments of `planguard run`.
#[derive(Args, Debug)]
pub struct RunArgs {}

/// Runs `planguard learn`.
pub fn run_learn(_args: LearnArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard learn` is not implemented yet")
}

/// Runs `planguard plan`.
pub fn run_plan(_args: PlanArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard plan` is not implemented yet")
}

/// Runs `planguard run`.
pub fn run_run(_args: RunArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard run` is not implemented yet")
}
