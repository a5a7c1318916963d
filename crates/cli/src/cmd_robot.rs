//! `planguard robot`: not built yet (see the open issues).

use clap::Args;

/// Arguments of `planguard robot`.
#[derive(Args, Debug)]
pub struct RobotArgs {}

/// Runs `planguard robot`.
pub fn run(_args: RobotArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard robot` is not implemented yet")
}
