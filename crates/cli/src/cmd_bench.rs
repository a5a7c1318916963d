//! `planguard bench`: the speed of every part that decides how long a reproduction takes, each
//! as a median over repeats with the CPU time beside the wall time (issue 15).
//!
//! The shapes are the (and `scripts/peer_torch.py`'s, which times the same nets in
//! PyTorch so a ratio can be taken on one machine in one sitting).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use candle_core::{DType, Device, Tensor};
use clap::Args;
use planguard_collect::{collect, CollectConfig};
use planguard_dmp::{Dmp, DmpConfig, RolloutSpec, Trajectory, ARM_TORSO_DOFS};
use planguard_nn::{
    init_params, value_and_grad, ActionModel, ActionModelConfig, Adam, DetectModel,
    DetectModelConfig, Detector, Functional, Loss, Normalizer, Rng, Window,
};
use planguard_plan::end_window;
use planguard_plan::PlanProvenance;
use planguard_plan::{
    ActionChecker, Controllers, FailureAwarePlan, Monitor, StreamMonitor, StreamSettings,
};
use planguard_sim::{
    run_batch, ActionKind, EpisodeConfig, FeatureLayout, RobotModel, RunSummary, Scenario,
    SkillParams, Task, WorldConfig,
};

use crate::world_args::{DEFAULT_SCENARIO, DEFAULT_TASK};

/// Arguments of `planguard bench`.
#[derive(Args, Debug)]
#[command(after_help = "\
Examples:
  planguard bench
  planguard bench --json > bench.json
  planguard bench --only bilstm,transformer,check --reps 50
  planguard bench --only world,collect --threads 2

Items (--only takes the groups): world (one SeR pick-and-place episode on one thread: real-time
factor), bilstm and transformer (a training step, forward + backward + Adam, at batch 32, 40 steps,
24 features: BiLSTM hidden 64; transformer 2 layers, d_model 64, 4 heads, ff 128), check (one
Detector check of one window, and of 32), monitor (a stream monitor on a plan with
Detectors of that shape over the world's 40 state features: the cost of one row of a 500-row
action with online checks every 0.1 s on the last 1 s at 50 Hz, the same without online
checks, and the end check of that action), dmp (fitting an 8-DoF DMP on 5 demos of 500 samples,
and a 5 s rollout at 100 Hz), collect (random executions into a temporary dataset on --threads
threads, then reading it back). Each is a median of wall times over repeats; the CPU time is the
process's, all threads, per repeat. Nets run on one thread and again on --threads. Keep the
machine otherwise idle: other load shows as wall time above the CPU time.")]
pub struct BenchArgs {
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Comma-separated groups to run (world, bilstm, transformer, check, monitor, dmp,
    /// collect); all if absent.
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Repeats of each item (each item has its own default, from 1 world episode's 3 to a
    /// check's 400).
    #[arg(long)]
    reps: Option<usize>,
    /// Threads of the multi-threaded runs (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

const GROUPS: [&str; 7] = [
    "world",
    "bilstm",
    "transformer",
    "check",
    "monitor",
    "dmp",
    "collect",
];
const B: usize = 32;
const S: usize = 40;
const F: usize = 24;

/// One measured item.
struct Item {
    name: String,
    what: String,
    threads: usize,
    timing: Timing,
    /// Derived rates, (name, value).
    rates: Vec<(&'static str, f64)>,
}

/// What [`measure`] found.
#[derive(Clone, Copy)]
struct Timing {
    reps: usize,
    wall_median_s: f64,
    cpu_mean_s: Option<f64>,
}

/// The median wall time and the mean CPU time of `reps` runs of `f` after `warmup` runs.
fn measure(
    reps: usize,
    warmup: usize,
    mut f: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<Timing> {
    for _ in 0..warmup {
        f()?;
    }
    let reps = reps.max(1);
    let cpu0 = planguard_data::process_cpu_seconds();
    let mut walls = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Instant::now();
        f()?;
        walls.push(t.elapsed().as_secs_f64());
    }
    let cpu = cpu0
        .zip(planguard_data::process_cpu_seconds())
        .map(|(a, b)| (b - a) / reps as f64);
    walls.sort_by(f64::total_cmp);
    Ok(Timing {
        reps,
        wall_median_s: walls[walls.len() / 2],
        cpu_mean_s: cpu,
    })
}

fn pool(threads: usize) -> anyhow::Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the worker pool")
}

/// One training step (forward, backward, Adam) of `model` on a fixed random batch.
fn train_step<'m, M: Functional>(
    model: &'m M,
    specs: &[planguard_nn::ParamSpec],
    classes: u32,
) -> anyhow::Result<impl FnMut() -> anyhow::Result<()> + 'm> {
    let mut rng = Rng::new(0);
    let mut params = init_params(specs, DType::F32, &mut rng)?.tensors;
    let x: Vec<f32> = (0..B * S * F).map(|_| rng.normal() as f32).collect();
    let x = Tensor::from_vec(x, (B, S, F), &Device::Cpu)?;
    let y: Vec<u32> = (0..B as u32).map(|i| i % classes).collect();
    let y = Tensor::from_vec(y, B, &Device::Cpu)?;
    let mut opt = Adam::new(1e-3);
    Ok(move || {
        let (_, g) = value_and_grad(&params, |p| {
            Loss::CrossEntropy.compute(&model.forward(p, &x)?, &y)
        })?;
        opt.step(&mut params, &g)?;
        Ok(())
    })
}

/// The bench's transformer: the Detect Model's default shape (2 layers, d_model 64, 4 heads, ff
/// 128) over windows of S steps of F features.
fn transformer() -> anyhow::Result<DetectModel> {
    Ok(DetectModel::new(
        DetectModelConfig {
            input_dim: F,
            window_len: S,
            ..Default::default()
        },
        DType::F32,
    )?)
}

fn nets(
    group: &str,
    reps: Option<usize>,
    threads: &[usize],
    out: &mut Vec<Item>,
) -> anyhow::Result<()> {
    let lstm = ActionModel::new(
        ActionModelConfig {
            input_dim: F,
            hidden: 64,
            num_classes: 5,
            window_len: S,
            stride: 5,
            inference_stride: 1,
        },
        DType::F32,
    )?;
    let tf = transformer()?;
    for &t in threads {
        let (name, what, m) = match group {
            "bilstm" => (
                "bilstm-train-step",
                "BiLSTM training step, batch 32 x 40 steps x 24 features, hidden 64",
                pool(t)?.install(|| -> anyhow::Result<_> {
                    let mut step = train_step(&lstm, &lstm.specs(), 5)?;
                    measure(reps.unwrap_or(30), 3, &mut step)
                })?,
            ),
            _ => (
                "transformer-train-step",
                "transformer training step, batch 32 x 40 x 24, 2 layers, d_model 64, 4 heads, ff 128",
                pool(t)?.install(|| -> anyhow::Result<_> {
                    let mut step = train_step(&tf, &tf.specs(), 2)?;
                    measure(reps.unwrap_or(30), 3, &mut step)
                })?,
            ),
        };
        out.push(Item {
            name: name.into(),
            what: what.into(),
            threads: t,
            timing: m,
            rates: vec![],
        });
    }
    Ok(())
}

fn checks(reps: Option<usize>, out: &mut Vec<Item>) -> anyhow::Result<()> {
    let tf = transformer()?;
    let params = init_params(&tf.specs(), DType::F32, &mut Rng::new(1))?;
    let det = Detector::new("bench", tf, params, Normalizer::identity(F), 0.5)?;
    let mut rng = Rng::new(2);
    let w = Window::new((0..S * F).map(|_| rng.normal() as f32).collect(), S, F)?;
    let n = reps.unwrap_or(400);
    let one = measure(n, 20, || {
        det.check(&w)?;
        Ok(())
    })?;
    let many = vec![w.clone(); B];
    let n32 = reps.unwrap_or(30);
    let batch = measure(n32, 3, || {
        det.check_many(&many)?;
        Ok(())
    })?;
    out.push(Item {
        name: "detector-check".into(),
        what: "one Detector check of one 40-step window (the transformer above)".into(),
        threads: 1,
        timing: one,
        rates: vec![("checks_per_second", 1.0 / one.wall_median_s)],
    });
    out.push(Item {
        name: "detector-check-32".into(),
        what: "one Detector check of 32 windows at once".into(),
        threads: 1,
        timing: batch,
        rates: vec![("windows_per_second", B as f64 / batch.wall_median_s)],
    });
    Ok(())
}

/// A plan of the pick-and-place task whose Detectors have the bench's transformer shape over
/// the world's state features, with threshold 0 (every check passes, so online checks go on
/// to the action's end, the most work a stream can cost).
fn bench_plan() -> anyhow::Result<FailureAwarePlan> {
    let op = WorldConfig::default().object_perception;
    let dim = FeatureLayout::new(op).len();
    let scenario = Scenario::load(DEFAULT_SCENARIO)?;
    let task = Task::load_for(DEFAULT_TASK, &scenario)?;
    let mut dets = std::collections::BTreeMap::new();
    for (i, k) in ActionKind::ALL.iter().enumerate() {
        let m = DetectModel::new(
            DetectModelConfig {
                input_dim: dim,
                window_len: S,
                ..Default::default()
            },
            DType::F32,
        )?;
        let p = init_params(&m.specs(), DType::F32, &mut Rng::new(i as u64))?;
        dets.insert(
            *k,
            Detector::new(k.label(), m, p, Normalizer::identity(dim), 0.0)?,
        );
    }
    Ok(FailureAwarePlan::new(
        task,
        dets,
        Controllers::Scripted(SkillParams::default()),
        op,
        PlanProvenance {
            tool_version: "bench".into(),
            ..Default::default()
        },
    )?)
}

fn monitor(reps: Option<usize>, out: &mut Vec<Item>) -> anyhow::Result<()> {
    let plan = std::sync::Arc::new(bench_plan()?);
    let width = plan.manifest().features.len();
    let mut rng = Rng::new(3);
    let rows: Vec<Vec<f64>> = (0..500)
        .map(|_| (0..width).map(|_| rng.normal()).collect())
        .collect();
    let n = reps.unwrap_or(10);
    for (name, what, monitor) in [
        (
            "monitor-row-online",
            "one state row of a 500-row action, online checks every 0.1 s on the last 1 s at 50 Hz",
            Monitor::Online {
                period_s: 0.1,
                window_s: 1.0,
            },
        ),
        (
            "monitor-row",
            "one state row of a 500-row action, end check only",
            Monitor::End,
        ),
    ] {
        let settings = StreamSettings {
            monitor,
            ..StreamSettings::default()
        };
        let mut m = StreamMonitor::new(plan.clone(), settings)?;
        // Only the rows are timed: each repeat starts the action before and ends it after.
        let mut pushes = |timed: bool| -> anyhow::Result<(f64, Option<f64>)> {
            m.start("pick")?;
            let cpu0 = planguard_data::process_cpu_seconds();
            let t = Instant::now();
            for r in &rows {
                m.push(r)?;
            }
            let wall = t.elapsed().as_secs_f64();
            let cpu = cpu0
                .zip(planguard_data::process_cpu_seconds())
                .map(|(a, b)| b - a);
            m.end()?;
            Ok(if timed { (wall, cpu) } else { (0.0, None) })
        };
        pushes(false)?;
        let mut walls = Vec::with_capacity(n);
        let mut cpu = Some(0.0);
        for _ in 0..n.max(1) {
            let (w, c) = pushes(true)?;
            walls.push(w / rows.len() as f64);
            cpu = cpu.zip(c).map(|(a, b)| a + b / rows.len() as f64);
        }
        walls.sort_by(f64::total_cmp);
        let median = walls[walls.len() / 2];
        out.push(Item {
            name: name.into(),
            what: what.into(),
            threads: 1,
            timing: Timing {
                reps: walls.len(),
                wall_median_s: median,
                cpu_mean_s: cpu.map(|c| c / walls.len() as f64),
            },
            rates: vec![("rows_per_second", 1.0 / median)],
        });
    }
    let checker = plan.detectors();
    let end = measure(reps.unwrap_or(200), 10, || {
        let w = end_window(&rows, checker.window_len())?;
        checker.check(ActionKind::Pick, &w)?;
        Ok(())
    })?;
    out.push(Item {
        name: "monitor-end-check".into(),
        what: "the end check of that 500-row action (its end-stage window, then the Detector)"
            .into(),
        threads: 1,
        timing: end,
        rates: vec![("checks_per_second", 1.0 / end.wall_median_s)],
    });
    Ok(())
}

/// Five smooth 8-DoF demos of 500 samples over 5 s (minimum-jerk plus a bump per joint).
fn dmp_demos() -> anyhow::Result<Vec<Trajectory>> {
    let (k, n, duration) = (5, 500, 5.0);
    (0..k)
        .map(|j| {
            let times: Vec<f64> = (0..n)
                .map(|i| duration * i as f64 / (n - 1) as f64)
                .collect();
            let rows = times
                .iter()
                .map(|t| {
                    let s = t / duration;
                    let mj = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
                    (0..ARM_TORSO_DOFS.len())
                        .map(|d| {
                            let a = 0.3 + 0.1 * d as f64 + 0.01 * j as f64;
                            a * mj
                                + 0.1
                                    * (std::f64::consts::PI * s).sin().powi(3)
                                    * (d as f64 + 1.0).sin()
                        })
                        .collect()
                })
                .collect();
            let names = ARM_TORSO_DOFS.iter().map(|s| s.to_string()).collect();
            Ok(Trajectory::new(names, times, rows)?)
        })
        .collect()
}

fn dmps(reps: Option<usize>, out: &mut Vec<Item>) -> anyhow::Result<()> {
    let demos = dmp_demos()?;
    let cfg = DmpConfig::arm_torso();
    let n = reps.unwrap_or(20);
    let fit = measure(n, 2, || {
        Dmp::fit(&cfg, &demos)?;
        Ok(())
    })?;
    let dmp = Dmp::fit(&cfg, &demos)?;
    let spec = RolloutSpec::new().with_dt(0.01);
    let nr = reps.unwrap_or(50);
    let roll = measure(nr, 3, || {
        dmp.rollout(&spec)?;
        Ok(())
    })?;
    out.push(Item {
        name: "dmp-fit".into(),
        what: format!(
            "fitting an 8-DoF DMP ({} basis functions) on 5 demos of 500 samples",
            dmp.basis().len()
        ),
        threads: 1,
        timing: fit,
        rates: vec![],
    });
    out.push(Item {
        name: "dmp-rollout".into(),
        what: "rolling that DMP out for 5 s at 100 Hz".into(),
        threads: 1,
        timing: roll,
        rates: vec![("samples_per_second", 500.0 / roll.wall_median_s)],
    });
    Ok(())
}

struct World {
    robot: RobotModel,
    scenario: Scenario,
    task: Task,
}

fn load_world() -> anyhow::Result<World> {
    let scenario = Scenario::load(DEFAULT_SCENARIO)?;
    let task = Task::load_for(DEFAULT_TASK, &scenario)?;
    let robot = RobotModel::load(planguard_sim::DEFAULT_ROBOT)?;
    Ok(World {
        robot,
        scenario,
        task,
    })
}

fn world(w: &World, reps: Option<usize>, out: &mut Vec<Item>) -> anyhow::Result<()> {
    let cfg = EpisodeConfig {
        record_steps: false,
        ..Default::default()
    };
    let n = reps.unwrap_or(3);
    let mut summary = None;
    let one = pool(1)?;
    let m = measure(n, 0, || {
        let records = one.install(|| run_batch(&w.robot, &w.scenario, &w.task, 0, 1, &cfg))?;
        summary = Some(RunSummary::from_records(&w.task, &records));
        Ok(())
    })?;
    let s = summary.expect("measured at least once");
    let physics = (s.steps * cfg.world.substeps) as f64;
    let mut rates = vec![
        ("real_time_factor", s.sim_seconds / m.wall_median_s),
        ("physics_steps_per_second", physics / m.wall_median_s),
    ];
    if let Some(c) = m.cpu_mean_s {
        rates.push(("real_time_factor_per_cpu_second", s.sim_seconds / c));
    }
    out.push(Item {
        name: "world".into(),
        what: format!(
            "one {} episode in {} (seed 0, {:.1} s simulated, {} control steps)",
            w.task.name, w.scenario.name, s.sim_seconds, s.steps
        ),
        threads: 1,
        timing: m,
        rates,
    });
    Ok(())
}

/// A temporary folder removed on drop (also when a measurement fails).
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn collect_and_read(
    w: &World,
    reps: Option<usize>,
    threads: usize,
    out: &mut Vec<Item>,
) -> anyhow::Result<()> {
    let tmp = TempDir(std::env::temp_dir().join(format!("planguard-bench-{}", std::process::id())));
    let episodes = 2 * threads as u64;
    let n = reps.unwrap_or(1);
    let mut k = 0;
    let mut last: Option<(PathBuf, f64, u64)> = None;
    let m = measure(n, 0, || {
        let dir = tmp.0.join(format!("run-{k}"));
        k += 1;
        let cfg = CollectConfig {
            episodes,
            seed: 0,
            jobs: threads,
            ..Default::default()
        };
        let r = collect(&w.robot, &w.scenario, &w.task, &dir, &cfg, &|_, _| {})?;
        last = Some((dir, r.sim_seconds, r.frames));
        Ok(())
    })?;
    let (dir, sim_seconds, frames) = last.expect("measured at least once");
    out.push(Item {
        name: "collect".into(),
        what: format!(
            "{episodes} random executions of {} in {} into a new dataset",
            w.task.name, w.scenario.name
        ),
        threads,
        timing: m,
        rates: vec![
            ("episodes_per_second", episodes as f64 / m.wall_median_s),
            ("real_time_factor", sim_seconds / m.wall_median_s),
        ],
    });
    let nr = reps.unwrap_or(5);
    let read = measure(nr, 1, || read_all(&dir))?;
    out.push(Item {
        name: "dataset-read".into(),
        what: format!("opening that dataset and reading its {frames} frames (checksums checked)"),
        threads: 1,
        timing: read,
        rates: vec![("frames_per_second", frames as f64 / read.wall_median_s)],
    });
    Ok(())
}

fn read_all(dir: &Path) -> anyhow::Result<()> {
    let ds = planguard_data::Dataset::open(dir)?;
    for ep in ds.iter() {
        std::hint::black_box(ep?);
    }
    Ok(())
}

/// Runs `planguard bench`.
pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    planguard_nn::runtime::set_single_threaded();
    planguard_nn::runtime::tune_allocator();
    for g in &a.only {
        if !GROUPS.contains(&g.as_str()) {
            anyhow::bail!("--only: unknown group `{g}` (known: {})", GROUPS.join(", "));
        }
    }
    if a.reps == Some(0) {
        anyhow::bail!("--reps must be at least 1");
    }
    let want = |g: &str| a.only.is_empty() || a.only.iter().any(|x| x == g);
    let threads = planguard_nn::runtime::worker_threads(a.threads);
    let net_threads: Vec<usize> = if threads > 1 {
        vec![1, threads]
    } else {
        vec![1]
    };
    let mut items = Vec::new();
    let world_needed = want("world") || want("collect");
    let w = if world_needed {
        Some(load_world()?)
    } else {
        None
    };
    for g in GROUPS.iter().copied().filter(|g| want(g)) {
        if !a.json {
            eprintln!("bench: {g} ...");
        }
        match g {
            "world" => world(w.as_ref().expect("loaded"), a.reps, &mut items)?,
            "bilstm" | "transformer" => nets(g, a.reps, &net_threads, &mut items)?,
            "check" => checks(a.reps, &mut items)?,
            "monitor" => monitor(a.reps, &mut items)?,
            "dmp" => dmps(a.reps, &mut items)?,
            _ => collect_and_read(w.as_ref().expect("loaded"), a.reps, threads, &mut items)?,
        }
    }
    if a.json {
        let v = serde_json::json!({
            "machine_cores": planguard_nn::runtime::worker_threads(0),
            "threads": threads,
            "items": items.iter().map(|i| {
                let mut o = serde_json::json!({
                    "name": i.name, "what": i.what, "threads": i.threads, "reps": i.timing.reps,
                    "wall_median_ms": i.timing.wall_median_s * 1e3,
                    "cpu_mean_ms": i.timing.cpu_mean_s.map(|c| c * 1e3),
                });
                for (k, v) in &i.rates {
                    o[*k] = serde_json::json!(v);
                }
                o
            }).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "{:<24} {:>7} {:>5} {:>12} {:>12}  rates",
        "item", "threads", "reps", "wall median", "CPU mean"
    );
    for i in &items {
        let rates: Vec<String> = i
            .rates
            .iter()
            .map(|(k, v)| {
                if *v >= 100.0 {
                    format!("{k} {v:.0}")
                } else {
                    format!("{k} {v:.2}")
                }
            })
            .collect();
        println!(
            "{:<24} {:>7} {:>5} {:>12} {:>12}  {}",
            i.name,
            i.threads,
            i.timing.reps,
            fmt_s(i.timing.wall_median_s),
            i.timing.cpu_mean_s.map_or("-".into(), fmt_s),
            rates.join(", ")
        );
    }
    println!();
    let mut said = std::collections::BTreeSet::new();
    for i in items.iter().filter(|i| said.insert(i.name.clone())) {
        println!("{}: {}", i.name, i.what);
    }
    Ok(())
}

/// Seconds in the unit that reads best (us, ms or s).
fn fmt_s(s: f64) -> String {
    if s < 1e-3 {
        format!("{:.1} us", s * 1e6)
    } else if s < 1.0 {
        format!("{:.2} ms", s * 1e3)
    } else {
        format!("{s:.2} s")
    }
}
