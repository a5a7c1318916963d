//! `planguard collect` (random executions, D_M), `planguard demo` (scripted teleoperator) and
//! `planguard teleop` (keyboard teleoperation in the terminal).

mod tui;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use planguard_collect::{
    collect, AfterFailure, CollectConfig, CollectReport, Perturbation, Shard, DEFAULT_PERTURB,
    DEFAULT_PER_KIND,
};
use planguard_collect::{record_demos, DemoConfig};
use planguard_sim::EpisodeConfig;

use crate::world_args::{World, WorldArgs};

const COLLECT_EXAMPLES: &str = "\
Examples:
  # The default D_M: 300 random executions of the pick-and-place task in SeR, all cores:
  planguard collect --scenario assets/scenarios/ser.toml --task assets/tasks/pick_place.toml \\
      --episodes 300 --seed 0 --out runs/dm
  # Resume or grow it: only the missing episodes are simulated.
  planguard collect --scenario assets/scenarios/ser.toml --task assets/tasks/pick_place.toml \\
      --episodes 600 --seed 0 --out runs/dm
  # Cluster array job k of 4 (then: planguard data merge runs/dm-0 ... runs/dm-3 --out runs/dm):
  planguard collect --episodes 1000 --seed 0 --shard $k/4 --out runs/dm-$k

Episode i depends only on (--seed, i) and the settings: never on --episodes, --shard or --jobs.";

/// Arguments of `planguard collect`.
#[derive(Args, Debug)]
#[command(after_help = COLLECT_EXAMPLES)]
pub struct CollectArgs {
    #[command(flatten)]
    world: WorldArgs,
    /// Total episodes of the collection (indices 0..N; a shard makes its part of them).
    #[arg(long, default_value_t = 300)]
    episodes: u64,
    /// Base seed (episode i uses a seed derived from it and i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output dataset folder (created, or resumed if it holds this collection).
    #[arg(long)]
    out: PathBuf,
    /// Collect only shard i of n (episodes with index % n == i), e.g. 0/4.
    #[arg(long, default_value = "0/1")]
    shard: String,
    /// Global perturbation scale of the skill parameters (0 = nominal skills).
    #[arg(long, default_value_t = DEFAULT_PERTURB)]
    perturb: f64,
    /// Per-action factors of the perturbation: move,pick,transport,place.
    #[arg(long, value_delimiter = ',')]
    perturb_per_kind: Option<Vec<f64>>,
    /// Go on with the next action after a failed one (the default).
    #[arg(long, conflicts_with = "stop_after_failure")]
    continue_after_failure: bool,
    /// End each episode at its first failed action.
    #[arg(long)]
    stop_after_failure: bool,
    /// Worker threads (default: all cores).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Include the object_perception feature group in the state.
    #[arg(long)]
    object_perception: bool,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

const DEMO_EXAMPLES: &str = "\
Examples:
  # Ten demonstrations by the scripted teleoperator (failed demos are kept, with their verdict):
  planguard demo --scenario assets/scenarios/ser.toml --task assets/tasks/pick_place.toml \\
      --count 10 --seed 7 --out runs/demos
  # Demos in the variable environment:
  planguard demo --scenario assets/scenarios/ver.toml --count 5 --seed 1 --out runs/demos-ver
  # The operator redoes a failed demo up to 3 times (as `reproduce` does):
  planguard demo --count 5 --seed 10 --redo-failed 3 --out runs/demos-redo
  # Operators who grip firmly (32-44 N instead of 14-22 N): the controllers learned from these
  # demos grip as firmly, and their detectors learn that grip (docs/controllers.md):
  planguard demo --count 7 --seed 10 --redo-failed 3 --grip-force 32,44 --out runs/demos-firm

Demos have no visible action labels (-1); the true labels are kept in truth.action_label for
scoring segmentation only. Rerunning with a larger --count appends the missing demos.";

/// Arguments of `planguard demo`.
#[derive(Args, Debug)]
#[command(after_help = DEMO_EXAMPLES)]
pub struct DemoArgs {
    #[command(flatten)]
    world: WorldArgs,
    /// Number of demonstrations.
    #[arg(long, default_value_t = 10)]
    count: u64,
    /// Base seed (demo i uses a seed derived from it and i, for its scene and its operator).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output dataset folder (created, or resumed).
    #[arg(long)]
    out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Include the object_perception feature group in the state.
    #[arg(long)]
    object_perception: bool,
    /// Redo a failed demo up to this many times, each with a fresh draw of physics and
    /// operator (0: keep every demo as it came out). The failed attempts stay in the dataset,
    /// labelled failure with the action that failed, before the attempt that ended the demo.
    #[arg(long, default_value_t = 0)]
    redo_failed: u32,
    /// With --redo-failed: keep only the attempt that ended each demo (an ablation; the paper's
    /// fine-tuning then never sees a failed end).
    #[arg(long)]
    drop_failed_attempts: bool,
    /// The range the operators' grip force is drawn from, LOW,HIGH in newtons (at most the
    /// fingers' 60 N; default 14,22). The learned controllers grip as the demos did.
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_grip_range)]
    grip_force: Option<[f64; 2]>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// `LOW,HIGH`: two numbers (the library checks their bounds and order).
fn parse_grip_range(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [lo, hi] = parts.as_slice() else {
        return Err(format!("`{s}` is not two forces LOW,HIGH (e.g. 32,44)"));
    };
    let num = |t: &str| {
        t.parse::<f64>()
            .map_err(|_| format!("`{t}` in `{s}` is not a number"))
    };
    Ok([num(lo)?, num(hi)?])
}

const TELEOP_EXAMPLES: &str = "\
Examples:
  planguard teleop --scenario assets/scenarios/ser.toml --out runs/my-demos
  planguard teleop --scenario assets/scenarios/ver.toml --task assets/tasks/pick_place.toml --seed 3 --out runs/my-demos

Keys: arrows/WASD base speed and turn levels, space stops the base; 1-7 select an arm joint,
+/- move it (hold to keep moving); u/j torso up/down; o/c open/close the gripper; n marks the
end of the current action; f finishes and asks for your verdict (y = success, N = failure);
q or Esc quits without saving. The recording is appended to --out as a demo.";

/// Arguments of `planguard teleop`.
#[derive(Args, Debug)]
// The task's help line says what the task means here (the person marks its actions).
#[command(
    after_help = TELEOP_EXAMPLES,
    mut_arg("task", |a| a.help("Task file (its actions are the ones you mark with n)"))
)]
pub struct TeleopArgs {
    #[command(flatten)]
    pub(crate) world: WorldArgs,
    /// Scene seed.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Output dataset folder (the demo is appended).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Simulation speed relative to real time (1 = real time).
    #[arg(long, default_value_t = 1.0)]
    pub(crate) speed: f64,
}

/// A progress bar on stderr with episodes/s; hidden when stderr is not a terminal.
pub(crate) fn episode_bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {per_sec} elapsed {elapsed_precise} eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

pub(crate) fn print_report(r: &CollectReport, wall: f64, json: bool) -> anyhow::Result<()> {
    if json {
        let mut v = serde_json::to_value(r)?;
        v["wall_seconds"] = serde_json::json!(wall);
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "{}: wrote {} episodes ({} already there) in {:.1} s wall ({:.2} episodes/s, {:.0} simulated s)",
        r.out.display(),
        r.written,
        r.skipped,
        wall,
        r.written as f64 / wall.max(1e-9),
        r.sim_seconds
    );
    println!("dataset: {} episodes, {} frames", r.episodes, r.frames);
    for n in &r.not_written {
        println!("not written: episode {}: {}", n.episode, n.reason);
    }
    println!(
        "{:<10} {:>8} {:>8} {:>7} {:>9}  reasons",
        "action", "attempts", "failures", "rate", "own rate"
    );
    for a in &r.actions {
        let reasons: Vec<String> = a.reasons.iter().map(|(k, v)| format!("{k}={v}")).collect();
        // "own": leaving out the actions that started without the cube (an earlier failure).
        let inherited = a.reasons.get("not_held").copied().unwrap_or(0);
        let own = if a.attempts > inherited {
            100.0 * (a.failures - inherited) as f64 / (a.attempts - inherited) as f64
        } else {
            0.0
        };
        println!(
            "{:<10} {:>8} {:>8} {:>6.1}% {:>8.1}%  {}",
            a.action,
            a.attempts,
            a.failures,
            100.0 * a.failure_rate(),
            own,
            reasons.join(" ")
        );
    }
    Ok(())
}

/// Runs `planguard collect`.
pub fn run_collect(a: CollectArgs) -> anyhow::Result<()> {
    let World {
        scenario,
        task,
        robot: model,
    } = a.world.load()?;
    let shard: Shard = a.shard.parse()?;
    let mut episode = EpisodeConfig::default();
    episode.world.object_perception = a.object_perception;
    let per_kind = match a.perturb_per_kind.as_deref() {
        Some(&[m, p, t, pl]) => [m, p, t, pl],
        Some(v) => anyhow::bail!(
            "--perturb-per-kind needs 4 values (move,pick,transport,place), got {}",
            v.len()
        ),
        None => DEFAULT_PER_KIND,
    };
    let cfg = CollectConfig {
        episodes: a.episodes,
        seed: a.seed,
        shard,
        perturb: Perturbation {
            scale: a.perturb,
            per_kind,
        },
        after_failure: if a.stop_after_failure {
            AfterFailure::Stop
        } else {
            AfterFailure::Continue
        },
        episode,
        jobs: a.jobs,
        scenario_file: Some(a.world.scenario.clone()),
        task_file: Some(a.world.task.clone()),
    };
    let pb = episode_bar(0, "collect");
    let t0 = Instant::now();
    let report = collect(&model, &scenario, &task, &a.out, &cfg, &|n, total| {
        if pb.length() != Some(total) {
            pb.set_length(total);
        }
        pb.set_position(n);
    })
    .with_context(|| format!("collecting into {}", a.out.display()))?;
    pb.finish_and_clear();
    print_report(&report, t0.elapsed().as_secs_f64(), a.json)
}

/// Runs `planguard demo`.
pub fn run_demo(a: DemoArgs) -> anyhow::Result<()> {
    let World {
        scenario,
        task,
        robot: model,
    } = a.world.load()?;
    if a.drop_failed_attempts && a.redo_failed == 0 {
        anyhow::bail!("--drop-failed-attempts needs --redo-failed N (N >= 1): without redos every demo is kept as it came out");
    }
    let mut episode = EpisodeConfig::default();
    episode.world.object_perception = a.object_perception;
    let cfg = DemoConfig {
        count: a.count,
        seed: a.seed,
        episode,
        jobs: a.jobs,
        scenario_file: Some(a.world.scenario.clone()),
        task_file: Some(a.world.task.clone()),
        redo_failed: a.redo_failed,
        drop_failed_attempts: a.drop_failed_attempts,
        grip_force: a.grip_force,
    };
    let pb = episode_bar(0, "demo");
    let t0 = Instant::now();
    let report = record_demos(&model, &scenario, &task, &a.out, &cfg, &|n, total| {
        if pb.length() != Some(total) {
            pb.set_length(total);
        }
        pb.set_position(n);
    })
    .with_context(|| format!("recording demos into {}", a.out.display()))?;
    pb.finish_and_clear();
    print_report(&report, t0.elapsed().as_secs_f64(), a.json)?;
    if !a.json {
        println!(
            "demos with a success verdict: {} of {}",
            report.successful_demos, report.episodes
        );
    }
    Ok(())
}

/// Runs `planguard teleop`.
pub fn run_teleop(a: TeleopArgs) -> anyhow::Result<()> {
    tui::run(a)
}
