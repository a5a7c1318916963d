//! The reproduction pipeline: data, plans, baselines, every table row, Figure 3, the report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use planguard_collect::{collect, CollectConfig};
use planguard_collect::{record_demos, DemoConfig};
use planguard_eval::{
    write_report, ErrorCount, FirstFailure, MapFigure, NamedSeed, ProbabilityTrace, Provenance,
    ReportFiles, Results, StageTiming, TableRow,
};
use planguard_learn::{learn, ControllerChoice, FineTuneSettings, LearnConfig};
use planguard_nn as nn;
use planguard_plan::FailureAwarePlan;
use planguard_plan::{Controllers, ExecuteOptions, MonitoringStats};
use planguard_sim::{ActionKind, EpisodeConfig, RobotModel, Scenario, Task};
use serde::{Deserialize, Serialize};

use crate::cache::{self, code_version, PIPELINE_REVISION};
use crate::config::ReproduceConfig;
use crate::error::{stage, ExperimentError, Result};

mod ablation;
mod baselines;
mod beyond;
mod figure3;
mod finish;
mod firm_grip;
mod inputs;
mod plans;
mod rows;
mod tables;

use ablation::{ablation, AblationRuns};
use baselines::{anomaly_baseline, baseline, demo_fragments};
use figure3::figure3;
use rows::{recovery_row, COMPLETED};

use inputs::Inputs;
use plans::{Plans, Shared};

/// What one table row measured, as cached in `DIR/rows/<id>.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RowResult {
    /// The paper's counts.
    pub row: TableRow,
    /// Errors per detector and failure reason.
    pub errors: Vec<ErrorCount>,
    /// Executions whose task truly completed.
    pub task_completed: u64,
    /// Recovery attempts (recovery rows).
    pub recovery_attempts: u64,
    /// Attempts after which the retried action truly succeeded.
    pub successful_recoveries: u64,
    /// Online-monitoring figures (monitoring rows).
    pub monitoring: Option<MonitoringStats>,
    /// Probability traces of a failed and a successful execution (monitoring rows).
    pub probability: Vec<ProbabilityTrace>,
    /// Top-down maps of typical failures (per failure reason) and of one success, drawn by the
    /// simulator into `DIR/maps/` (rows run with maps); paths relative to `DIR`.
    #[serde(default)]
    pub maps: Vec<MapFigure>,
    /// Remarks for the report's notes (e.g. why a row has no success map).
    #[serde(default)]
    pub notes: Vec<String>,
    /// The first true failure of each execution that did not complete the task, counted.
    #[serde(default)]
    pub first_failures: Vec<FirstFailure>,
}

struct Ctx<'a> {
    cfg: &'a ReproduceConfig,
    out: PathBuf,
    key: serde_json::Value,
    /// The asset files' content fingerprint ([`assets_fingerprint`]), in every cache key: an
    /// edited scenario is not mistaken for the cached one (keys hold only its path).
    assets: String,
    robot: RobotModel,
    stages: Vec<StageTiming>,
    notes: Vec<String>,
    /// Executions simulated once for the rows that judge them ([`rows::SharedExecutions`]).
    shared: rows::SharedExecutions,
    on: &'a mut (dyn FnMut(&str) + Send),
}

/// When a stage started, by the wall clock and by the process's CPU time (all threads), so
/// its provenance entry says how many cores it kept busy.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StageStart {
    wall: Instant,
    cpu: Option<f64>,
}

impl StageStart {
    pub(crate) fn now() -> Self {
        StageStart {
            wall: Instant::now(),
            cpu: planguard_data::process_cpu_seconds(),
        }
    }

    pub(crate) fn elapsed(&self) -> std::time::Duration {
        self.wall.elapsed()
    }

    /// CPU seconds since the start, if the OS says.
    pub(crate) fn cpu_seconds(&self) -> Option<f64> {
        Some(planguard_data::process_cpu_seconds()? - self.cpu?)
    }
}

impl Ctx<'_> {
    fn say(&mut self, msg: &str) {
        (self.on)(msg);
    }
    /// Records a stage's wall time and says it is done.
    fn done(&mut self, name: &str, t0: StageStart, cached: bool, summary: &str) {
        let s = t0.elapsed().as_secs_f64();
        self.stages.push(StageTiming {
            name: name.to_string(),
            wall_seconds: s,
            cached,
            cpu_seconds: t0.cpu_seconds(),
        });
        let c = if cached { " (cached)" } else { "" };
        (self.on)(&format!("[{name}] {summary}{c} in {s:.1} s"));
    }

    fn episode_cfg(&self, object_perception: bool) -> EpisodeConfig {
        let mut e = EpisodeConfig::default();
        e.world.object_perception = object_perception;
        e
    }
}

fn load_scenario(p: &Path) -> Result<(PathBuf, Scenario)> {
    let s = Scenario::load(p).map_err(stage(format!("loading scenario {}", p.display())))?;
    Ok((p.to_path_buf(), s))
}

fn kinds_of(task: &Task) -> Vec<ActionKind> {
    let mut k: Vec<ActionKind> = task.actions.iter().map(|a| a.kind).collect();
    k.sort();
    k.dedup();
    k
}

/// Runs the whole reproduction into `cfg.out` and writes the report; returns the results and
/// the report's files. Progress lines go to `on`. `command_line` is recorded in provenance.
pub fn reproduce(
    cfg: &ReproduceConfig,
    command_line: Vec<String>,
    on: &mut (dyn FnMut(&str) + Send),
) -> Result<(Results, ReportFiles)> {
    cfg.validate()?;
    // `--jobs 0` is every core, resolved here: the CLI sets RAYON_NUM_THREADS=1 for candle's
    // matmuls, and a pool of `num_threads(0)` would read it too.
    let cfg = &ReproduceConfig {
        jobs: nn::runtime::worker_threads(cfg.jobs),
        ..cfg.clone()
    };
    let out = cfg.out.clone();
    if out.exists() && !out.is_dir() {
        return Err(ExperimentError::OutDir {
            path: out,
            problem: "exists and is not a folder".into(),
        });
    }
    cache::mkdir(&out)?;
    // Spelled one way: `--out report` and `--out /abs/path/report` share their caches (the
    // keys hold paths under it).
    let out = std::fs::canonicalize(&out).unwrap_or(out);
    // One reproduction per folder: a second is refused, naming the first.
    let _lock = planguard_data::FolderLock::acquire(&out).map_err(|e| ExperimentError::OutDir {
        path: out.clone(),
        problem: e.to_string(),
    })?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.jobs)
        .build()
        .map_err(stage("starting the worker threads"))?;
    pool.install(|| run(cfg, out, command_line, on))
}

/// Records `count` demos of `task` in SeR into `dir` (seed `seed`, the protocol's redos), or
/// reuses them when `dir`'s key matches. `grip` (the operators' grip range, the firm-grip arm)
/// enters the key only when given, so the paper's demo folders keep theirs.
fn record_demo_set(
    cx: &Ctx<'_>,
    ser: &(PathBuf, Scenario),
    task: &Task,
    dir: &Path,
    count: usize,
    seed: u64,
    grip: Option<[f64; 2]>,
) -> Result<planguard_collect::CollectReport> {
    let cfg = cx.cfg;
    let mut dkey = serde_json::json!({"count": count, "seed": seed,
        "scenario": cfg.assets.ser, "task": cfg.assets.task, "redo_failed": cfg.demo_redos,
        "code": code_version(), "assets": cx.assets});
    if let Some(g) = grip {
        dkey["grip_force"] = serde_json::json!(g);
    }
    cache::keyed_dir(dir, &dkey)?;
    let dcfg = DemoConfig {
        count: count as u64,
        seed,
        jobs: cfg.jobs,
        scenario_file: Some(cfg.assets.ser.clone()),
        task_file: Some(cfg.assets.task.clone()),
        redo_failed: cfg.demo_redos,
        grip_force: grip,
        ..DemoConfig::default()
    };
    record_demos(&cx.robot, &ser.1, task, dir, &dcfg, &|_, _| {})
        .map_err(stage(format!("record demos into {}", dir.display())))
}

/// FNV-1a 64 over the text of every asset file the run reads (robot, scenarios, tasks), each
/// as loaded (a file on disk, or the built-in copy of a shipped asset).
fn assets_fingerprint(cfg: &ReproduceConfig) -> Result<String> {
    let a = &cfg.assets;
    let mut paths = vec![&a.robot, &a.ser, &a.ver, &a.random, &a.task, &a.task8];
    paths.extend(&a.heldout);
    if let Some(l) = &a.long_task {
        paths.push(&l.scenario);
        paths.push(&l.task);
    }
    let mut all = Vec::new();
    for p in paths {
        let text =
            planguard_sim::assets::read_to_string(p).map_err(|source| ExperimentError::Io {
                action: "reading",
                path: p.clone(),
                source,
            })?;
        all.extend_from_slice(text.as_bytes());
        all.push(0);
    }
    Ok(planguard_data::fnv1a64(&all))
}

/// What every row of the run shares: the scenes and tasks, the plans, the main plan's
/// controllers (every row but the firm-grip and composed ones runs them), the executions'
/// options and the seeds.
struct Runs<'a> {
    inputs: &'a Inputs,
    plans: &'a Plans,
    controllers: &'a Controllers,
    base_opts: &'a ExecuteOptions,
    seeds: &'a Seeds,
}

/// The reproduction, step by step (numbered as the paper's pipeline runs): each step is a
/// function in its own module, and reads what the steps before it returned.
fn run(
    cfg: &ReproduceConfig,
    out: PathBuf,
    command_line: Vec<String>,
    on: &mut (dyn FnMut(&str) + Send),
) -> Result<(Results, ReportFiles)> {
    let total0 = StageStart::now();
    // Read at the start: the git commit of the code that runs (others may commit meanwhile).
    let mut provenance = Provenance::current(
        command_line,
        &format!(
            "{} (pipeline revision {PIPELINE_REVISION})",
            env!("CARGO_PKG_VERSION")
        ),
    );
    provenance.worker_threads = cfg.jobs;
    let robot = RobotModel::load(&cfg.assets.robot).map_err(stage(format!(
        "loading robot {}",
        cfg.assets.robot.display()
    )))?;
    let inputs = Inputs::load(cfg)?;
    let (key, assets) = inputs::upstream_key(cfg)?;
    let mut cx = Ctx {
        cfg,
        out: out.clone(),
        key: key.clone(),
        assets: assets.clone(),
        robot,
        stages: Vec::new(),
        notes: Vec::new(),
        shared: Default::default(),
        on,
    };
    let seeds = Seeds::new(cfg.seed);
    // 1-2. D_M and the demonstrations; 3. the plans; 4. the baselines and Ours (no-ft).
    let data = inputs::collect_data(&mut cx, &inputs, &seeds)?;
    let plans = plans::learn_plans(&mut cx, &inputs, &data, &seeds)?;
    let shared = Shared::load(&plans, &data, &inputs.task)?;
    let judges = tables::judges(&mut cx, &data, &shared, &inputs.task)?;

    // 5-7. Tables 1, 2 and 3.
    let controllers = plans.main.controllers().clone();
    let base_opts = ExecuteOptions::default()
        .runs(cfg.executions)
        .episode(cx.episode_cfg(shared.op));
    let runs = Runs {
        inputs: &inputs,
        plans: &plans,
        controllers: &controllers,
        base_opts: &base_opts,
        seeds: &seeds,
    };
    let mut results = Results::new(
        if cfg.quick {
            "planguard reproduction (quick mode: reduced counts)"
        } else {
            "planguard reproduction of the paper's experiments"
        },
        provenance,
    );
    results.quick = cfg.quick;
    results.alpha = plans.alpha_rows.clone();
    let mut errors: Vec<ErrorCount> = Vec::new();
    let t1 = tables::table1(&mut cx, &runs, &judges, &mut results, &mut errors)?;
    tables::table2(&mut cx, &runs, &t1.main_ser, &mut results, &mut errors)?;
    let t3 = tables::table3(&mut cx, &runs, &mut results, &mut errors)?;

    // 8. Beyond the paper.
    let beyond_judges = beyond::judges_of(&plans, cfg.main_demos);
    beyond::heldout_rows(&mut cx, &runs, &beyond_judges, &mut results, &mut errors)?;
    beyond::completion(&mut cx, &runs, &t3, &mut results)?;
    // Table 1-3's, the held-out scenes' and the completion rows have judged their executions.
    cx.forget_shared_executions();
    beyond::recovery_rows(&mut cx, &runs, &beyond_judges, &t1, &t3, &mut results)?;
    beyond::firm_grip_and_long_task(&mut cx, &runs, &data, &mut results)?;
    cx.forget_shared_executions();
    beyond::monitoring_rows(&mut cx, &runs, &beyond_judges, &mut results)?;
    beyond::fill_traces(&mut results, &t1.main_traces);
    if cfg.feature_ablation {
        beyond::feature_ablation(&mut cx, &runs, shared.op, &t1.main_rows, &mut results)?;
    }

    // 9. Figure 3; 10. a segmented demo against its truth.
    let Shared {
        action_model,
        meta,
        plan_demos,
        names,
        task_labels,
        ..
    } = &shared;
    results.figure3 = figure3(
        &mut cx,
        plan_demos,
        action_model,
        meta,
        names,
        &inputs.task,
        task_labels,
    )?;
    if let Some(trace) = finish::segmentation_trace(&cx, &shared)? {
        results.traces.segmentation = Some(trace);
    }
    finish::finish(&mut cx, results, errors, &seeds, total0)
}

fn notes(cfg: &ReproduceConfig, main_n: usize) -> Vec<String> {
    let mut v = Vec::new();
    if cfg.quick {
        v.push(format!(
            "Quick mode: {} random executions, {} executions per row, demo counts {:?}, baselines on {:?} demos, {} seed(s) per Figure 3 curve, small models. Not the paper's protocol.",
            cfg.random_episodes, cfg.executions, cfg.demo_counts, cfg.baseline_demos, cfg.figure3_seeds
        ));
    }
    v.push(format!(
        "Every row of Tables 1 and 2 executes the controllers learned from the {main_n} demos with the same execution seeds per request type, so the rows differ only by their detectors (a paired comparison); Table 3 composes the same plan for the 8-step task."
    ));
    v.push("baseline (N): the Detect Model's architecture trained from freshly initialised weights (no meta-learning, no D_M) with full-batch SGD on windows of the N demos labelled by the rule-based interval postconditions (positive: end stage of a fragment of the action whose last state satisfies the action's postcondition). baseline-rules (N): those interval postconditions used directly as detectors.".into());
    v.push("Ours (no-ft): the pre-trained (meta-learned) Detect Model used as every action's detector, without fine-tuning.".into());
    v.push(format!(
        "Demonstrations: a failed demo is redone up to {} times and every failed attempt is kept, labelled failure (the paper's demos are \"labeled as either success or failure\"); Ours (N) learns from the first N successful demos and the failed attempts recorded on the way to them, shown as \"N (+K failed)\". Fine-tuning gives the failed ends of the detector's action {:.0}% of the negatives' loss, and the Detect Model's pre-training keeps the failed ends of D_M in categories of their own ({:?}); each detector keeps its fine-tuning step with the best held-out balanced accuracy ({}).",
        cfg.demo_redos,
        100.0 * cfg.fine_tune.failed_share,
        cfg.detect.failed_ends,
        if cfg.fine_tune.keep_best { "on" } else { "off" }
    ));
    v.push(if cfg.dm_random_world {
        format!("D_M: {} random executions in the randomised world ({}): tables, cubes, doorway, start pose, noise levels and physics drawn per episode.", cfg.random_episodes, cfg.assets.random.display())
    } else {
        format!("D_M: {} random executions in SeR.", cfg.random_episodes)
    });
    v.push(format!(
        "Figure 3: per seed, N demos are drawn at random from the first {} demos and the detectors fine-tuned from the meta-learned weights; accuracy is measured on the stage windows of {} held-out demos.",
        cfg.plan_demo_pool(),
        cfg.heldout_demos
    ));
    if cfg.feature_ablation {
        v.push(format!("Feature-group ablation (beyond the paper): the Ours ({main_n}) rows of Table 1 against Ours ({main_n}) learned again, with its own Action Model and Detect Model, from a D_M and {main_n} demos recorded with the other feature layout (same seeds, so the same worlds); its detectors judge executions with the same controllers and execution seeds, in a world whose state vector has that layout."));
    } else {
        v.push("Feature-group ablation (proprioception only vs with object perception): not run (`feature_ablation` is off).".into());
    }
    v
}

/// The seeds of every stage, derived from the base seed.
struct Seeds {
    base: u64,
    random: u64,
    demos: u64,
    ser: u64,
    ver: u64,
    task8: u64,
    heldout: u64,
    long_task: u64,
}

impl Seeds {
    fn new(base: u64) -> Self {
        Seeds {
            base,
            random: base,
            demos: base.wrapping_add(10),
            ser: base.wrapping_add(100),
            ver: base.wrapping_add(200),
            task8: base.wrapping_add(300),
            heldout: base.wrapping_add(400),
            long_task: base.wrapping_add(500),
        }
    }
    fn named(&self) -> Vec<NamedSeed> {
        [
            ("reproduce (learning, figure 3)", self.base),
            ("collect D_M", self.random),
            ("demos", self.demos),
            ("executions SeR", self.ser),
            ("executions VeR", self.ver),
            ("executions two_cubes", self.task8),
            ("executions in held-out scenes", self.heldout),
            ("executions of the longer task", self.long_task),
        ]
        .into_iter()
        .map(|(n, s)| NamedSeed {
            name: n.into(),
            seed: s,
        })
        .collect()
    }
}

/// A plan's learning warnings (e.g. a detector near chance) go into the report's notes: a
/// detector that would false-alarm on every execution must not ship silently.
fn warn_of(cx: &mut Ctx<'_>, name: &str, p: &FailureAwarePlan) {
    for n in &p.manifest().provenance.notes {
        if n.starts_with("warning:") {
            cx.notes.push(format!("{name}: {n}"));
        }
    }
}

/// The failed demo attempts a plan's detectors learned from (its provenance), if any.
fn failed_demos_of(p: &FailureAwarePlan) -> Option<u32> {
    p.manifest().provenance.learning["failed_demos_used"]
        .as_u64()
        .filter(|&k| k > 0)
        .map(|k| k as u32)
}

/// Collects (or reuses) `cfg.random_episodes` random executions of `task` in `world` into
/// `dir`: the plans' D_M.
fn collect_dm(
    cx: &mut Ctx<'_>,
    dir: &Path,
    world: &(PathBuf, Scenario),
    task: &Task,
    seed: u64,
    name: &str,
    t0: StageStart,
) -> Result<()> {
    let cfg = cx.cfg;
    let rkey = serde_json::json!({"episodes": cfg.random_episodes, "seed": seed,
        "scenario": world.0, "task": cfg.assets.task, "code": code_version(),
        "assets": cx.assets});
    cache::keyed_dir(dir, &rkey)?;
    cx.say(&format!(
        "[{name}] {} random executions in {} ...",
        cfg.random_episodes, world.1.name
    ));
    let ccfg = CollectConfig {
        episodes: cfg.random_episodes,
        seed,
        jobs: cfg.jobs,
        scenario_file: Some(world.0.clone()),
        task_file: Some(cfg.assets.task.clone()),
        ..CollectConfig::default()
    };
    let rep = collect(&cx.robot, &world.1, task, dir, &ccfg, &|_, _| {}).map_err(stage(name))?;
    cx.done(
        name,
        t0,
        rep.written == 0,
        &format!(
            "{} episodes, {} frames, in {}",
            rep.episodes, rep.frames, world.1.name
        ),
    );
    Ok(())
}

/// Which plan [`learn_plan`] learns.
struct PlanSpec<'a> {
    /// Demos used (the first `n`).
    n: usize,
    /// Folder name under `DIR/plans/` (`ours-5`, `ours-5-objects`).
    id: String,
    /// Stage name (`learn Ours (5)`).
    name: String,
    /// The Action Model and Detect Model to reuse; `None` trains both.
    shared: Option<(&'a Path, &'a Path)>,
    /// With `shared` None: the Action Model to reuse while the Detect Model is pre-trained
    /// again (Ours+, whose detectors read another view).
    share_action: Option<&'a Path>,
    /// Fine-tuning settings other than the configuration's (Ours+).
    fine_tune: Option<&'a FineTuneSettings>,
    /// The main plan: its DMP controllers are learned (every row executes them) and a failure
    /// is an error. Other plans get the scripted skills (unused) and a failure becomes a note.
    main: bool,
    /// Drop the failed demo attempts (the "successful demos only" ablation).
    successful_only: bool,
    /// Learn no online monitors (a plan that only judges Table 1 rows).
    no_monitors: bool,
}

impl PlanSpec<'_> {
    /// A non-main plan from `n` demos with the configuration's settings, training its own
    /// models; adjust with struct update.
    fn of(n: usize, id: impl Into<String>, name: impl Into<String>) -> Self {
        PlanSpec {
            n,
            id: id.into(),
            name: name.into(),
            shared: None,
            share_action: None,
            fine_tune: None,
            main: false,
            successful_only: false,
            no_monitors: false,
        }
    }
}

/// Learns (or reuses) a plan from the first `spec.n` demos. Returns `None` (with a note) when a
/// non-main plan cannot be learned (e.g. its single demo failed).
fn learn_plan(
    cx: &mut Ctx<'_>,
    random: &Path,
    demos: &Path,
    task: &Task,
    spec: PlanSpec<'_>,
) -> Result<Option<FailureAwarePlan>> {
    let PlanSpec {
        n,
        id,
        name,
        shared,
        share_action,
        fine_tune,
        main,
        successful_only,
        no_monitors,
    } = spec;
    let t0 = StageStart::now();
    let dir = cx.out.join("plans").join(&id);
    let key_path = cache::key_file(&dir);
    let mut key = serde_json::json!({"upstream": cx.key, "demos": n, "shared": shared.is_some(),
        "main": main, "random": random, "demo_dir": demos});
    if let Some(f) = fine_tune {
        key["fine_tune"] = serde_json::to_value(f).unwrap_or_default();
        key["share_action"] = serde_json::json!(share_action);
    }
    if successful_only {
        key["successful_only"] = serde_json::json!(true);
    }
    if no_monitors {
        key["no_monitors"] = serde_json::json!(true);
    }
    if cache::load::<()>(&key_path, &key)?.is_some() {
        if let Ok(p) = FailureAwarePlan::load(&dir) {
            warn_of(cx, &name, &p);
            cx.done(&name, t0, true, &format!("{}", dir.display()));
            return Ok(Some(p));
        }
    }
    cx.say(&format!("[{name}] learning from {n} demos ..."));
    let mut lc = LearnConfig::new(random, demos, task.clone(), &dir, cx.robot.clone());
    // The learning checkpoints of other settings or older code are removed (an interrupted
    // run with the same key resumes from them).
    cache::keyed_dir(&lc.cache_dir(), &key)?;
    lc.demos_used = Some(n);
    lc.successful_demos_only = successful_only;
    lc.seed = cx.cfg.seed;
    lc.action = cx.cfg.action.clone();
    lc.detect = cx.cfg.detect.clone();
    lc.fine_tune = fine_tune.unwrap_or(&cx.cfg.fine_tune).clone();
    if let Some((am, dm)) = shared {
        lc.action_model = Some(am.to_path_buf());
        lc.detect_model = Some(dm.to_path_buf());
    } else if let Some(am) = share_action {
        lc.action_model = Some(am.to_path_buf());
    }
    if !main {
        lc.controllers = ControllerChoice::Scripted;
    }
    if no_monitors || (!main && fine_tune.is_none()) {
        // Only the main plan's and Ours+'s online monitors judge a row.
        lc.monitors.enabled = false;
    }
    let mut lines = Vec::new();
    let res = learn(&lc, &mut |e| {
        if let planguard_learn::LearnEvent::Done {
            stage,
            seconds,
            summary,
        } = e
        {
            lines.push(format!("  {stage}: {summary} ({seconds:.1} s)"));
        }
    });
    for l in &lines {
        cx.say(l);
    }
    match res {
        Ok(r) => {
            warn_of(cx, &name, &r.plan);
            cache::store(&key_path, &key, &())?;
            cx.done(&name, t0, false, &format!("{}", dir.display()));
            Ok(Some(r.plan))
        }
        Err(e) if !main => {
            let msg = format!("{name}: not run: learning failed: {e}");
            cx.say(&msg);
            cx.notes.push(msg);
            cx.done(&name, t0, false, "failed");
            Ok(None)
        }
        Err(e) => Err(stage(name)(e)),
    }
}

/// Rebuilds the report in `out` from a `results.json` without rerunning anything.
pub fn rebuild_report(results: &Path, out: &Path) -> Result<ReportFiles> {
    if out.exists() && !out.is_dir() {
        return Err(ExperimentError::OutDir {
            path: out.to_path_buf(),
            problem: "exists and is not a folder".into(),
        });
    }
    let r = Results::load(results)?;
    cache::mkdir(out)?;
    // Relative map paths are relative to the results' folder: copy those maps into `out`, so
    // the report there (and a later rebuild in it) finds them.
    let from = results.parent().unwrap_or(Path::new(""));
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if !same(from, out) {
        for m in r.traces.maps.iter().filter(|m| m.path.is_relative()) {
            let src = from.join(&m.path);
            let bytes = std::fs::read(&src).map_err(|source| ExperimentError::Io {
                action: "reading map",
                path: src.clone(),
                source,
            })?;
            cache::write_atomic(&out.join(&m.path), &bytes)?;
        }
    }
    Ok(write_report(&r, out)?)
}
