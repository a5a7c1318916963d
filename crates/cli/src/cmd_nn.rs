//! `planguard train` and `planguard segment`: not built yet (see the open issues).

use clap::Args;

/// Arguments of `planguard train`.
#[derive(Args, Debug)]
pub struct TrainArgs {}

/// Arguments of `planguard segment`.
#[derive(Args, Debug)]
pub struct SegmentArgs {}

/// Runs `planguard train`.
pub fn run_train(_args: TrainArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard train` is not implemented yet")
}

/// Runs `planguard segment`.
pub fn run_segment(_args: SegmentArgs) -> anyhow::Result<()> {
    anyhow::bail!("`planguard segment` is not implemented yet")
}
