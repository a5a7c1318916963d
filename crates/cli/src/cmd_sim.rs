//! `planguard sim`: run, inspect and benchmark the simulated world.

use crate::world_args::{World, WorldArgs};
use anyhow::Context;
use clap::{Args, Subcommand};
use planguard_sim::{run_batch, write_map, EpisodeConfig, FeatureLayout, RobotCommand, RunSummary};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `planguard sim`.
#[derive(Args, Debug)]
pub struct SimArgs {
    #[command(subcommand)]
    command: SimCommand,
}

#[derive(Subcommand, Debug)]
enum SimCommand {
    /// Run nominal scripted episodes and print per-action failure statistics.
    #[command(
        after_help = "Example:\n  planguard sim run --scenario assets/scenarios/ser.toml --task assets/tasks/pick_place.toml --episodes 100 --seed 0 --map map.svg"
    )]
    Run(RunArgs),
    /// List the state-vector feature layout (names, units, groups).
    #[command(after_help = "Example:\n  planguard sim features --json")]
    Features(FeaturesArgs),
    /// Measure simulation speed (steps/s, real-time factor) on the 4-step task, one core.
    #[command(after_help = "Example:\n  planguard sim bench --episodes 4")]
    Bench(BenchArgs),
}

#[derive(Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    world: WorldArgs,
    /// Number of episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Base seed (episode i uses a seed derived from it and i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Perturbation scale of the skill parameters (0 = nominal skills).
    #[arg(long, default_value_t = 0.0)]
    perturb: f64,
    /// Keep executing after a failed action (by default an episode stops at its first failure,
    /// so each action's rate is conditional on the plan having reached it).
    #[arg(long)]
    continue_after_failure: bool,
    /// Include the object_perception feature group.
    #[arg(long)]
    object_perception: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Physics substeps per control step (default 10: 1/500 s at 50 Hz).
    #[arg(long)]
    substeps: Option<usize>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Write a top-down SVG map of the episodes here (the first episode bold, with a side view of
    /// the arm at the end of each action).
    #[arg(long)]
    map: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct FeaturesArgs {
    /// Include the object_perception group.
    #[arg(long)]
    object_perception: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct BenchArgs {
    #[command(flatten)]
    world: WorldArgs,
    /// Episodes to run (sequentially, one thread).
    #[arg(long, default_value_t = 4)]
    episodes: usize,
    /// Physics substeps per control step.
    #[arg(long)]
    substeps: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `planguard sim`.
pub fn run(args: SimArgs) -> anyhow::Result<()> {
    match args.command {
        SimCommand::Run(a) => run_cmd(a),
        SimCommand::Features(a) => features(a),
        SimCommand::Bench(a) => bench(a),
    }
}

fn print_summary(s: &RunSummary, wall: f64) {
    println!(
        "{:<12} {:>8} {:>8} {:>7}  reasons",
        "action", "attempts", "failures", "rate"
    );
    for a in &s.actions {
        let rate = if a.attempts > 0 {
            100.0 * a.failures as f64 / a.attempts as f64
        } else {
            0.0
        };
        let reasons: Vec<String> = a.reasons.iter().map(|(k, v)| format!("{k}={v}")).collect();
        println!(
            "{:<12} {:>8} {:>8} {:>6.1}%  {}",
            a.name,
            a.attempts,
            a.failures,
            rate,
            reasons.join(" ")
        );
    }
    let pct = if s.episodes > 0 {
        100.0 * s.episodes_with_failure as f64 / s.episodes as f64
    } else {
        0.0
    };
    println!(
        "episodes {}  with a failed action {} ({pct:.1}%)  invalid {}",
        s.episodes, s.episodes_with_failure, s.invalid
    );
    println!(
        "simulated {:.1} s  wall {:.2} s  real-time factor {:.0}x (all threads)",
        s.sim_seconds,
        wall,
        s.sim_seconds / wall.max(1e-9)
    );
}

fn run_cmd(a: RunArgs) -> anyhow::Result<()> {
    if let Some(p) = &a.map {
        if p.extension().and_then(|e| e.to_str()) != Some("svg") {
            anyhow::bail!(
                "--map {}: only SVG maps are written; use a .svg file name",
                p.display()
            );
        }
    }
    let World {
        scenario,
        task,
        robot: model,
    } = a.world.load()?;
    if a.episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    if !a.perturb.is_finite() || a.perturb < 0.0 {
        anyhow::bail!("--perturb must be a finite number >= 0, got {}", a.perturb);
    }
    let mut cfg = EpisodeConfig {
        perturb_scale: a.perturb,
        stop_on_failure: !a.continue_after_failure,
        record_steps: a.map.is_some(),
        ..Default::default()
    };
    cfg.world.object_perception = a.object_perception;
    if let Some(n) = a.substeps {
        if n == 0 {
            anyhow::bail!("--substeps must be at least 1");
        }
        cfg.world.substeps = n;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.unwrap_or(0))
        .build()
        .context("cannot start the worker pool")?;
    let t0 = Instant::now();
    let records = pool.install(|| run_batch(&model, &scenario, &task, a.seed, a.episodes, &cfg))?;
    let wall = t0.elapsed().as_secs_f64();
    let summary = RunSummary::from_records(&task, &records);
    if let Some(p) = &a.map {
        write_map(&records, &model, p)?;
    }
    if a.json {
        let v = serde_json::json!({
            "scenario": scenario.name,
            "task": task.name,
            "seed": a.seed,
            "summary": summary,
            "wall_seconds": wall,
            "real_time_factor": summary.sim_seconds / wall.max(1e-9),
            "episodes": records.iter().map(|r| serde_json::json!({
                "seed": r.seed,
                "invalid": r.invalid,
                "sim_seconds": r.sim_seconds,
                "actions": r.actions.iter().map(|x| serde_json::json!({
                    "name": x.name, "success": x.success, "reason": x.reason,
                    "start_time": x.start_time, "end_time": x.end_time,
                })).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "scenario {} ({})  task {}  seed {}",
            scenario.name,
            a.world.scenario.display(),
            task.name,
            a.seed
        );
        print_summary(&summary, wall);
        if let Some(p) = &a.map {
            println!("map written to {}", p.display());
        }
    }
    Ok(())
}

fn features(a: FeaturesArgs) -> anyhow::Result<()> {
    let l = FeatureLayout::new(a.object_perception);
    if a.json {
        let v = serde_json::json!({ "features": l.features, "commands": RobotCommand::NAMES });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("{:>3}  {:<22} {:<7} group", "#", "name", "unit");
    for (i, f) in l.features.iter().enumerate() {
        println!("{i:>3}  {:<22} {:<7} {}", f.name, f.unit, f.group);
    }
    println!(
        "{} features (object_perception {}); command vector: {}",
        l.len(),
        if a.object_perception { "on" } else { "off" },
        RobotCommand::NAMES.join(", ")
    );
    Ok(())
}

fn bench(a: BenchArgs) -> anyhow::Result<()> {
    let World {
        scenario,
        task,
        robot: model,
    } = a.world.load()?;
    let mut cfg = EpisodeConfig {
        record_steps: false,
        ..Default::default()
    };
    if let Some(n) = a.substeps {
        cfg.world.substeps = n.max(1);
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let cpu0 = planguard_data::process_cpu_seconds();
    let t0 = Instant::now();
    let records =
        pool.install(|| run_batch(&model, &scenario, &task, 0, a.episodes.max(1), &cfg))?;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = match (cpu0, planguard_data::process_cpu_seconds()) {
        (Some(a), Some(b)) if b > a => Some(b - a),
        _ => None,
    };
    let s = RunSummary::from_records(&task, &records);
    let steps_per_s = s.steps as f64 / wall;
    let physics_steps = s.steps * cfg.world.substeps;
    let rtf = s.sim_seconds / wall;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "episodes": s.episodes, "control_steps": s.steps, "physics_steps": physics_steps,
                "sim_seconds": s.sim_seconds, "wall_seconds": wall,
                "control_steps_per_second": steps_per_s, "physics_steps_per_second": physics_steps as f64 / wall,
                "real_time_factor": rtf, "threads": 1,
                "cpu_seconds": cpu, "cpu_real_time_factor": cpu.map(|c| s.sim_seconds / c),
            }))?
        );
    } else {
        println!(
            "{} episodes of {}: {} control steps ({} physics steps) in {:.2} s wall for {:.1} s simulated",
            s.episodes, task.name, s.steps, physics_steps, wall, s.sim_seconds
        );
        println!("{steps_per_s:.0} control steps/s, {:.0} physics steps/s, real-time factor {rtf:.0}x on one core", physics_steps as f64 / wall);
        if let Some(c) = cpu {
            println!("process CPU time {c:.2} s: {:.0}x real time per CPU-second (unaffected by other load on the machine)", s.sim_seconds / c);
        }
    }
    Ok(())
}
