//! `planguard controllers`: learn DMP action controllers from demonstrations and run them in
//! the world, next to the scripted skills on the same seeds.

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use planguard_controllers::{
    fragments_from_dataset, fragments_from_records, ControllersConfig, LabelSource,
    LearnedController, LearnedControllers, LearnedFactory,
};
use planguard_sim::{
    episode_seed, run_episode, ActionStats, EpisodeConfig, EpisodeRecord, RunSummary,
    ScriptedFactory,
};
use std::path::PathBuf;
use std::sync::Arc;

use crate::world_args::{RobotArg, World, WorldArgs, DEFAULT_SCENARIO, DEFAULT_TASK};

/// Arguments of `planguard controllers`.
#[derive(Args, Debug)]
pub struct ControllersArgs {
    #[command(subcommand)]
    command: ControllersCommand,
}

#[derive(Subcommand, Debug)]
enum ControllersCommand {
    /// Learn one DMP controller per action from demonstration fragments and save them as JSON.
    #[command(
        after_help = "Examples:\n  planguard controllers fit --demos demos/ --out controllers.json --demos-used 5\n  planguard controllers fit --demos demos/ --out firm.json --demos-used 5 --grip-margin 2\n  planguard controllers fit --demos demos/ --out as-demos.json --demos-used 5 --grip-feedback off --regrasps 0\n  planguard controllers fit --scripted-demos 5 --scenario assets/scenarios/ser.toml --out controllers.json"
    )]
    Fit(FitArgs),
    /// Run the learned controllers on a task and print per-action failures and completions.
    #[command(
        after_help = "Example:\n  planguard controllers run --controllers controllers.json --scenario assets/scenarios/ver.toml --task assets/tasks/pick_place.toml --episodes 50 --seed 0 --compare-scripted"
    )]
    Run(RunArgs),
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Labels {
    /// The hidden ground truth `truth.action_label` (teleoperated demos).
    Truth,
    /// The visible `action_label` (e.g. after `planguard segment`).
    Visible,
}

#[derive(Args, Debug)]
struct FitArgs {
    /// Demonstration dataset folder (planguard-data format).
    #[arg(long, conflicts_with = "scripted_demos")]
    demos: Option<PathBuf>,
    /// Instead of a dataset: record this many successful nominal scripted-skill episodes in
    /// `--scenario` (seeds from 10000 on) and learn from them.
    #[arg(long)]
    scripted_demos: Option<usize>,
    /// Use only the first N episodes of the dataset (at least 1, at most all of them).
    #[arg(long)]
    demos_used: Option<usize>,
    /// Which labels cut the demos into fragments.
    #[arg(long, value_enum, default_value = "truth")]
    labels: Labels,
    #[command(flatten)]
    world: FitWorldArgs,
    /// Also learn from action fragments the demos' metadata marks as failed.
    #[arg(long)]
    keep_failed: bool,
    /// DMP basis functions.
    #[arg(long, default_value_t = 30)]
    basis: usize,
    /// How the DMP weights are fitted: `locally-weighted` (one regression per basis function,
    /// the default) or `least-squares` (joint; closer to the demos with few basis functions).
    #[arg(long, default_value = "locally-weighted")]
    regression: String,
    #[command(flatten)]
    grip: crate::grip_args::GripArgs,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
}

/// The world flags of `controllers fit`: those of [`WorldArgs`], but the task first and both
/// explained for fitting (the scenario matters only to scripted demos and the task check).
#[derive(Args, Debug)]
struct FitWorldArgs {
    /// The task the demos perform (matches fragments to actions and targets).
    #[arg(long, default_value = DEFAULT_TASK)]
    task: PathBuf,
    /// Scenario (for `--scripted-demos`, and to check the task).
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    scenario: PathBuf,
    #[command(flatten)]
    robot: RobotArg,
}

impl FitWorldArgs {
    /// Loads the three files through the shared loader ([`World::load`]).
    fn load(&self) -> anyhow::Result<World> {
        World::load(&self.scenario, &self.task, &self.robot.robot)
    }
}

#[derive(Args, Debug)]
struct RunArgs {
    /// Controllers file from `planguard controllers fit`.
    #[arg(long)]
    controllers: PathBuf,
    #[command(flatten)]
    world: WorldArgs,
    /// Number of episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Base seed (episode i uses the same seed as `planguard sim run`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also run the nominal scripted skills on the same seeds.
    #[arg(long)]
    compare_scripted: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `planguard controllers`.
pub fn run(args: ControllersArgs) -> anyhow::Result<()> {
    match args.command {
        ControllersCommand::Fit(a) => fit(a),
        ControllersCommand::Run(a) => run_cmd(a),
    }
}

fn fit(a: FitArgs) -> anyhow::Result<()> {
    let World {
        scenario,
        task,
        robot: model,
    } = a.world.load()?;
    let (frags, source) = match (&a.demos, a.scripted_demos) {
        (Some(dir), _) => {
            let labels = match a.labels {
                Labels::Truth => LabelSource::Truth,
                Labels::Visible => LabelSource::Visible,
            };
            let f =
                fragments_from_dataset(dir, labels, &task, &model, a.demos_used, !a.keep_failed)?;
            (f, dir.display().to_string())
        }
        (None, Some(n)) => {
            if n == 0 {
                anyhow::bail!("--scripted-demos must be at least 1");
            }
            let cfg = EpisodeConfig::default();
            let dt = cfg.world.control_dt();
            let mut recs = Vec::new();
            let mut s = 10_000u64;
            while recs.len() < n && s < 10_000 + 20 * n as u64 {
                let mut f = ScriptedFactory::new(model.clone(), cfg.skills.clone(), 0.0, s, dt);
                let r = run_episode(&model, &scenario, &task, s, &cfg, &mut f, None)?;
                if !r.any_failure() {
                    recs.push(r);
                }
                s += 1;
            }
            (
                fragments_from_records(&recs, true),
                format!("{} scripted demos in {}", recs.len(), scenario.name),
            )
        }
        (None, None) => anyhow::bail!("give --demos DIR or --scripted-demos N"),
    };
    let cfg = ControllersConfig {
        n_basis: a.basis,
        regression: a.regression.parse()?,
        ..a.grip.config()
    };
    let learned = LearnedControllers::fit(&frags, &model, &cfg)
        .with_context(|| format!("learning controllers from {source}"))?;
    learned.check_task(&task)?;
    learned.save_json(&a.out)?;
    println!("learned from {source}:");
    for (label, n) in &learned.fragments_used {
        println!("  {label:<10} {n} fragments");
    }
    // Demos left out because their phases or route differ from most demos' (none usually).
    for (label, c) in &learned.actions {
        let (skipped, reverse_only): (&[String], &[String]) = match c {
            LearnedController::Arm(a) => (&a.skipped, &[]),
            LearnedController::Base(b) => (&b.skipped, &b.reverse_skipped),
        };
        for s in skipped {
            println!("  {label:<10} left out: {s}");
        }
        for s in reverse_only {
            println!("  {label:<10} left out of the reversed route: {s}");
        }
    }
    match (learned.grip_effort, learned.config.grip_feedback) {
        (Some(e), Some(q)) => println!(
            "  grip       servoed to the demos' holding effort {e:.2} N (quantile {q}), \
             {} re-grasp(s) after a slip",
            learned.config.regrasps
        ),
        _ => println!(
            "  grip       as learned (no grip feedback: off, a fixed force, or demos without \
             effort readings), {} re-grasp(s) after a slip",
            learned.config.regrasps
        ),
    }
    println!("written to {}", a.out.display());
    Ok(())
}

fn print_summary(title: &str, s: &RunSummary, completed: usize) {
    println!("{title}");
    println!(
        "  {:<12} {:>8} {:>8} {:>7}  reasons",
        "action", "attempts", "failures", "rate"
    );
    for a in &s.actions {
        print_action(a);
    }
    println!(
        "  task completed {completed}/{} episodes  invalid {}",
        s.episodes, s.invalid
    );
}

fn print_action(a: &ActionStats) {
    let rate = if a.attempts > 0 {
        100.0 * a.failures as f64 / a.attempts as f64
    } else {
        0.0
    };
    let reasons: Vec<String> = a.reasons.iter().map(|(k, v)| format!("{k}={v}")).collect();
    println!(
        "  {:<12} {:>8} {:>8} {:>6.1}%  {}",
        a.name,
        a.attempts,
        a.failures,
        rate,
        reasons.join(" ")
    );
}

fn run_cmd(a: RunArgs) -> anyhow::Result<()> {
    if a.episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    let World {
        scenario,
        task,
        robot: model,
    } = a.world.load()?;
    let learned = Arc::new(LearnedControllers::load_json(&a.controllers)?);
    learned.check_task(&task)?;
    let cfg = EpisodeConfig {
        record_steps: false,
        ..EpisodeConfig::default()
    };
    let dt = cfg.world.control_dt();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.unwrap_or(0))
        .build()
        .context("cannot start the worker pool")?;
    let run_all = |scripted: bool| -> anyhow::Result<Vec<EpisodeRecord>> {
        use rayon::prelude::*;
        let recs: Result<Vec<_>, _> = pool.install(|| {
            (0..a.episodes)
                .into_par_iter()
                .map(|i| {
                    let s = episode_seed(a.seed, i);
                    if scripted {
                        let mut f =
                            ScriptedFactory::new(model.clone(), cfg.skills.clone(), 0.0, s, dt);
                        run_episode(&model, &scenario, &task, s, &cfg, &mut f, None)
                    } else {
                        let mut f = LearnedFactory::new(learned.clone(), model.clone(), dt);
                        run_episode(&model, &scenario, &task, s, &cfg, &mut f, None)
                    }
                })
                .collect()
        });
        Ok(recs?)
    };
    let mut results = vec![("learned", run_all(false)?)];
    if a.compare_scripted {
        results.push(("scripted", run_all(true)?));
    }
    let completed = |r: &[EpisodeRecord]| r.iter().filter(|e| !e.any_failure()).count();
    if a.json {
        let v: Vec<serde_json::Value> = results
            .iter()
            .map(|(name, recs)| {
                serde_json::json!({
                    "controllers": name,
                    "summary": RunSummary::from_records(&task, recs),
                    "completed": completed(recs),
                    "episodes": recs.iter().map(|r| serde_json::json!({
                        "seed": r.seed,
                        "completed": !r.any_failure(),
                        "actions": r.actions.iter().map(|x| serde_json::json!({
                            "name": x.name, "success": x.success, "reason": x.reason,
                            "collision_with": x.collision_with,
                        })).collect::<Vec<_>>(),
                    })).collect::<Vec<_>>(),
                })
            })
            .collect();
        let out = serde_json::json!({
            "scenario": scenario.name,
            "task": task.name,
            "seed": a.seed,
            "controllers_file": a.controllers,
            "runs": v,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "scenario {} ({})  task {}  seed {}  episodes {}",
            scenario.name,
            a.world.scenario.display(),
            task.name,
            a.seed,
            a.episodes
        );
        for (name, recs) in &results {
            let s = RunSummary::from_records(&task, recs);
            print_summary(&format!("{name} controllers"), &s, completed(recs));
        }
    }
    Ok(())
}
