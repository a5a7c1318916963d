//! `planguard replay`: one episode or plan execution as a rerun recording (.rrd).

use crate::world_args::RobotArg;
use anyhow::Context;
use clap::Args;
use planguard_plan::ExecuteOptions;
use planguard_plan::{Monitor, Recovery};
use planguard_replay::{build_replay, require_rerun, write_rrd, ReplayRequest};
use std::path::PathBuf;

const EXAMPLES: &str = "\
Examples:
  planguard replay data/random --episode 3 --rrd ep3.rrd
  planguard replay data/demos --episode 0 --plan plans/ours-5 --rrd demo0.rrd
  planguard replay report --source demos --episode 2 --rrd demo2.rrd
  planguard replay plans/ours-5 --scenario assets/scenarios/ver.toml --seed 0 --episode 7 --rrd run7.rrd
  rerun ep3.rrd            # open it in the rerun viewer (pip install rerun-sdk==0.36.*)

INPUT is a dataset folder (meta/info.json), a report folder of `planguard reproduce` (its
data/SOURCE dataset, with the detectors of plans/ours-5 if present), a plan bundle (execution
N of `planguard run --plan P --scenario S --seed K` is run again, with the true cube paths and
the executor's verdicts) or an execution recording (.json, or a folder of run_NNNNNN.json).
Writing needs the `rerun` feature: cargo build --release -p planguard-cli --features rerun";

/// Arguments of `planguard replay`.
#[derive(Args, Debug)]
#[command(after_help = EXAMPLES)]
pub struct ReplayArgs {
    /// Dataset, report folder, plan bundle or execution recording.
    input: PathBuf,
    /// Episode index (dataset) or execution index (plan, recordings).
    #[arg(long, default_value_t = 0)]
    episode: u64,
    /// The rerun recording to write.
    #[arg(long)]
    rrd: PathBuf,
    /// Report folder: the dataset under data/ to replay (random, demos, demos-baseline).
    #[arg(long, default_value = "random")]
    source: String,
    /// Dataset: a plan bundle whose detectors judge the episode's action fragments.
    #[arg(long)]
    plan: Option<PathBuf>,
    /// Dataset: no detector probabilities (even from a report's plan).
    #[arg(long)]
    no_detectors: bool,
    /// Dataset: a detector probability every this many steps of a fragment.
    #[arg(long, default_value_t = 5)]
    every: usize,
    /// Dataset: do not re-simulate a random execution for its true base and cube paths.
    #[arg(long)]
    no_resimulate: bool,
    /// Plan bundle: the scenario it is executed in.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Plan bundle: the base seed of `planguard run`.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Plan bundle: recovery, none or retry:N (as `planguard run`).
    #[arg(long, default_value = "none")]
    recover: String,
    /// Plan bundle: monitoring, end, online or online:SECONDS (as `planguard run`).
    #[arg(long, default_value = "end")]
    monitor: String,
    #[command(flatten)]
    robot: RobotArg,
}

/// Runs `planguard replay`.
pub fn run(a: ReplayArgs) -> anyhow::Result<()> {
    // Say so before any work if this build cannot write (a plan execution takes seconds).
    require_rerun(&a.rrd)?;
    let recover: Recovery = a.recover.parse()?;
    let monitor: Monitor = a.monitor.parse()?;
    let req = ReplayRequest {
        input: a.input.clone(),
        episode: a.episode,
        robot: a.robot.robot,
        source: a.source,
        plan: a.plan,
        no_detectors: a.no_detectors,
        scenario: a.scenario,
        execute: ExecuteOptions::default()
            .seed(a.seed)
            .recover(recover)
            .monitor(monitor),
        every: a.every,
        resimulate: !a.no_resimulate,
    };
    let replay = build_replay(&req)?;
    let summary =
        write_rrd(&replay, &a.rrd).with_context(|| format!("writing {}", a.rrd.display()))?;
    println!(
        "wrote {}: {} ({} steps, {:.1} s), {} entities, {} chunks, {} bytes",
        a.rrd.display(),
        replay.title,
        replay.times.len(),
        replay.times.last().copied().unwrap_or(0.0),
        summary.entity_paths.len(),
        summary.chunks,
        summary.bytes
    );
    for note in &replay.notes {
        println!("  note: {note}");
    }
    println!("open it with: rerun {}", a.rrd.display());
    Ok(())
}
