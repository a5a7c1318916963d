//! The reproduction pipeline: data, plans, baselines, every table row, Figure 3, the report.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use planguard_collect::{collect, CollectConfig};
use planguard_collect::{record_demos, DemoConfig};
use planguard_eval::{
    write_report, AblationRow, ActionInterval, AlphaRow, CompletionRow, ConvergenceCurve,
    ErrorCount, FirstFailure, MapFigure, MonitoringRow, NamedSeed, ProbabilityTrace, Provenance,
    RecoveryRow, ReportFiles, RequestType, Results, SceneRow, SegmentationTrace, StageTiming,
    Table1Row, Table2Row, Table3Row, TableRow,
};
use planguard_learn::{
    align_to_task, demo_groups, episode_fragments, episode_labels, episode_sequence,
    fit_interval_checker, learn, open_dataset, segment_episodes, select_demos, ControllerChoice,
    FineTuneSettings, LearnConfig,
};
use planguard_nn::{self as nn, Functional as _};
use planguard_plan::FailureAwarePlan;
use planguard_plan::{
    execute, ActionChecker, AlwaysSuccess, CheckRecord, Controllers, DetectorSet, ExecuteOptions,
    ExecutionTrace, IntervalChecker, Monitor, MonitoringStats, Recovery,
};
use planguard_sim::{ActionKind, EpisodeConfig, EpisodeRecord, RobotModel, Scenario, Task};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::anomaly::{self, AnomalyChecker};
use crate::cache::{self, code_version, PIPELINE_REVISION};
use crate::config::{LongTask, ReproduceConfig};
use crate::error::{stage, ExperimentError, Result};

mod firm_grip;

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

/// Executions drawn per failure reason in a row's maps.
const MAPS_PER_REASON: usize = 2;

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

    /// Runs (or reuses) one row: `runs` executions of `task` in `scenario`.
    #[allow(clippy::too_many_arguments)]
    fn row(
        &mut self,
        id: &str,
        scenario: &(PathBuf, Scenario),
        task: &Task,
        controllers: &Controllers,
        checker: &dyn ActionChecker,
        opts: ExecuteOptions,
        experiment: &str,
        maps: bool,
    ) -> Result<RowResult> {
        let t0 = StageStart::now();
        let path = self.out.join("rows").join(format!("{id}.json"));
        let mut key = serde_json::json!({
            "upstream": self.key, "row": id, "scenario": scenario.0, "task": task,
            "options": opts, "maps": maps,
        });
        if opts.recover != Recovery::None {
            // Recovery's behaviour changes without a change to the rows that do not recover.
            key["recovery_revision"] = serde_json::json!(cache::RECOVERY_REVISION);
        }
        let name = format!("run {id}");
        if let Some(r) = cache::load::<RowResult>(&path, &key)? {
            // A row whose map files were deleted is run again (its maps need its records).
            if r.maps.iter().all(|m| self.out.join(&m.path).is_file()) {
                self.notes.extend(r.notes.iter().cloned());
                self.done(&name, t0, true, &row_summary(&r.row));
                return Ok(r);
            }
        }
        let opts = opts.keep_records(maps);
        self.say(&format!("[{name}] {} executions ...", opts.runs));
        let dt = opts.episode.world.control_dt();
        let threshold = self.cfg.fine_tune.threshold;
        let rep = execute(
            &self.robot,
            &scenario.1,
            task,
            controllers,
            checker,
            &opts,
            &|| {},
        )
        .map_err(stage(name.clone()))?;
        let mut errors = rep.errors.clone();
        for e in &mut errors {
            e.experiment = experiment.to_string();
        }
        let probability = if rep.monitoring.is_some() {
            probability_traces(
                experiment,
                &rep.traces,
                &rep.online_probability,
                dt,
                threshold,
                false,
            )
        } else if maps {
            // End checks of a failed and a completed execution: the report's traces when the
            // monitoring row has none of that kind.
            probability_traces(experiment, &rep.traces, &[], dt, threshold, true)
        } else {
            Vec::new()
        };
        let (maps, notes) = if maps {
            let (maps, note) =
                self.draw_maps(id, experiment, &rep.traces, &rep.records, MAPS_PER_REASON)?;
            (maps, note.into_iter().collect())
        } else {
            (Vec::new(), Vec::new())
        };
        let r = RowResult {
            row: rep.row.clone(),
            errors,
            task_completed: rep.task_completed,
            recovery_attempts: rep.recovery_attempts,
            successful_recoveries: rep.successful_recoveries,
            monitoring: rep.monitoring.clone(),
            probability,
            maps,
            notes,
            first_failures: first_failures(&rep.traces),
        };
        cache::store(&path, &key, &r)?;
        self.notes.extend(r.notes.iter().cloned());
        self.done(&name, t0, false, &row_summary(&r.row));
        Ok(r)
    }
}

impl Ctx<'_> {
    /// Draws the maps of a row's typical executions into `DIR/maps/<id>-<k>.svg`; returns the
    /// figures and, when no execution could serve as the success map, a note saying so.
    fn draw_maps(
        &self,
        id: &str,
        experiment: &str,
        traces: &[ExecutionTrace],
        records: &[EpisodeRecord],
        per_reason: usize,
    ) -> Result<(Vec<MapFigure>, Option<String>)> {
        let (picks, note) = typical_executions(traces, per_reason);
        let mut maps = Vec::new();
        for (k, (i, what)) in picks.into_iter().enumerate() {
            let (t, rec) = (&traces[i], &records[i]);
            let rel = PathBuf::from("maps").join(format!("{id}-{k}.svg"));
            let path = self.out.join(&rel);
            cache::mkdir(&self.out.join("maps"))?;
            planguard_sim::write_map(std::slice::from_ref(rec), &self.robot, &path)
                .map_err(stage(format!("writing map {}", path.display())))?;
            maps.push(MapFigure {
                caption: format!(
                    "{experiment}, execution {} (seed {}): {what}",
                    t.run, t.seed
                ),
                path: rel,
            });
        }
        Ok((maps, note.map(|n| format!("{experiment}: {n}"))))
    }
}

/// The executions a row's maps show: per supervisor failure reason of the executions' first
/// true failure (most frequent reason first), the first `per_reason` executions; then one
/// execution that completed the task (else one with no true failure, stopped by a false
/// alarm). Returns (trace index, what it shows) and a note when no success could be shown.
fn typical_executions(
    traces: &[ExecutionTrace],
    per_reason: usize,
) -> (Vec<(usize, String)>, Option<String>) {
    // reason -> per execution: (trace index, first truly failed action, its verdict)
    type Firsts = Vec<(usize, String, bool)>;
    let mut by_reason: BTreeMap<String, Firsts> = BTreeMap::new();
    for (i, t) in traces.iter().enumerate() {
        if let Some((c, reason)) = first_true_failure(t) {
            by_reason
                .entry(reason)
                .or_default()
                .push((i, c.action.clone(), c.verdict));
        }
    }
    let mut reasons: Vec<(String, Firsts)> = by_reason.into_iter().collect();
    // Most frequent first; ties by name (the map's order is already by name: deterministic).
    reasons.sort_by(|a, b| b.1.len().cmp(&a.1.len()).then_with(|| a.0.cmp(&b.0)));
    let n = traces.len();
    let mut out = Vec::new();
    for (reason, execs) in &reasons {
        for (i, action, verdict) in execs.iter().take(per_reason) {
            let judged = if *verdict {
                "its detector judged it a success (missed failure, FN)"
            } else {
                "its detector caught it (TN)"
            };
            out.push((
                *i,
                format!(
                    "typical failure `{reason}` (the first true failure in {} of {n} executions): `{action}` truly failed, {judged}.",
                    execs.len()
                ),
            ));
        }
    }
    let has_failure =
        |t: &ExecutionTrace| t.physical_failures > 0 || t.checks.iter().any(|c| !c.truth_success);
    let completed = traces.iter().position(|t| t.task_completed);
    let clean = traces
        .iter()
        .position(|t| !has_failure(t) && !t.checks.is_empty());
    let mut note = None;
    match (completed, clean) {
        (Some(i), _) => out.push((
            i,
            "success: every action truly succeeded and was judged so; the task completed.".into(),
        )),
        (None, Some(i)) => {
            out.push((
                i,
                "no true failure, but a detector stopped it (false alarm, FP).".into(),
            ));
            note = Some(format!("no execution of {n} completed the task: the success map shows one stopped by a false alarm instead."));
        }
        (None, None) => {
            note = Some(format!(
                "every one of the {n} executions had a true failure: no success map."
            ))
        }
    }
    (out, note)
}

/// A scene and task whose completion is measured: the request type (`None` for a held-out
/// scene), the scenario, the task, the controllers and the executions' seed.
type CompletionScene<'s> = (
    Option<RequestType>,
    &'s (PathBuf, Scenario),
    &'s Task,
    &'s Controllers,
    u64,
);

/// Task completion of the learned controllers alone (issue 13): each scene's executions with
/// every check judged a success, so none stops before the task's end, on the seeds of the
/// scene's detection rows.
fn completion_rows<'s>(
    cx: &mut Ctx<'_>,
    results: &mut Results,
    window_len: usize,
    scenes: impl Iterator<Item = CompletionScene<'s>>,
    base_opts: &ExecuteOptions,
) -> Result<()> {
    let always = AlwaysSuccess { window_len };
    for (request, scenario, task, controllers, seed) in scenes {
        let name = &scenario.1.name;
        let r = cx.row(
            &format!("completion-{name}-{}", task.name),
            scenario,
            task,
            controllers,
            &always,
            base_opts.clone().seed(seed),
            &format!("Completion {name} {}", task.name),
            false,
        )?;
        results.completion.push(CompletionRow {
            scene: name.clone(),
            file: scenario.0.display().to_string(),
            task: task.name.clone(),
            request,
            seed,
            executions: r.row.executions,
            completed: r.task_completed,
            first_failures: r.first_failures,
        });
    }
    Ok(())
}

/// The longer task's rows: its plan composed from the main plan (`plans[0]`) and saved; the
/// controllers' completion row; and, with recovery on, per approach (the main plan's detectors
/// and, when run, Ours+'s `plans[1]`) the executions with the paper's stop-on-failure and with
/// the retry policy.
fn long_task_rows(
    cx: &mut Ctx<'_>,
    results: &mut Results,
    long: &LongTask,
    plans: [Option<&FailureAwarePlan>; 2],
    main_n: usize,
    base_opts: &ExecuteOptions,
    seed: u64,
) -> Result<()> {
    let scen = load_scenario(&long.scenario)?;
    let task = Task::load_for(&long.task, &scen.1)
        .map_err(stage(format!("loading task {}", long.task.display())))?;
    let mut composed = Vec::new();
    for (p, tag) in plans.iter().zip(["ours", "ours-plus"]) {
        if let Some(p) = p {
            let plan = p
                .compose(&task, &format!("plans/{tag}-{main_n}"))
                .map_err(stage(format!("composing the {} plan", task.name)))?;
            composed.push((tag, plan));
        }
    }
    let Some((_, main)) = composed.first() else {
        return Ok(());
    };
    let dir = cx
        .out
        .join("plans")
        .join(format!("ours-{main_n}-{}", task.name));
    main.save(&dir)
        .map_err(stage(format!("saving {}", dir.display())))?;
    let controllers = main.controllers();
    completion_rows(
        cx,
        results,
        main.detectors().window_len(),
        [(Some(RequestType::SeR), &scen, &task, controllers, seed)].into_iter(),
        base_opts,
    )?;
    let Some(n) = cx.cfg.recovery_retries else {
        return Ok(());
    };
    let rec = Recovery::Retry(n);
    for (tag, plan) in &composed {
        let approach = if *tag == "ours" {
            format!("Ours ({main_n})")
        } else {
            format!("Ours+ ({main_n})")
        };
        let id = format!("{tag}-{main_n}-{}-ser", task.name);
        let mut run = |row: String, opts: ExecuteOptions, what: String| {
            cx.row(
                &row,
                &scen,
                &task,
                controllers,
                plan.detectors(),
                opts,
                &what,
                false,
            )
        };
        let stop = run(
            format!("long-{id}"),
            base_opts.clone().seed(seed),
            format!("{approach} {}", task.name),
        )?;
        let r = run(
            format!("recovery-retry{n}-{id}"),
            base_opts.clone().seed(seed).recover(rec.clone()),
            format!("Recovery {rec} {approach} {}", task.name),
        )?;
        results.recovery.push(recovery_row(
            approach,
            RequestType::SeR,
            &task.name,
            &rec,
            stop.task_completed,
            &r,
        ));
    }
    Ok(())
}

/// The first check of `t` whose action truly failed, with the supervisor's reason (`unknown`
/// when it gave none).
fn first_true_failure(t: &ExecutionTrace) -> Option<(&CheckRecord, String)> {
    let c = t.checks.iter().find(|c| !c.truth_success)?;
    Some((
        c,
        c.truth_reason.clone().unwrap_or_else(|| "unknown".into()),
    ))
}

/// The first truly failed action of each execution that did not complete its task, counted by
/// action and reason, most frequent first (ties by action, then reason). An execution that
/// failed no check (its physics became invalid, or it stopped early) counts under `(end)`.
fn first_failures(traces: &[ExecutionTrace]) -> Vec<FirstFailure> {
    let mut n: BTreeMap<(String, String), u64> = BTreeMap::new();
    for t in traces.iter().filter(|t| !t.task_completed) {
        let key = match first_true_failure(t) {
            Some((c, reason)) => (c.action.clone(), reason),
            None if t.invalid.is_some() => ("(end)".into(), "invalid_physics".into()),
            None => ("(end)".into(), "not_completed".into()),
        };
        *n.entry(key).or_default() += 1;
    }
    let mut out: Vec<FirstFailure> = n
        .into_iter()
        .map(|((action, reason), executions)| FirstFailure {
            action,
            reason,
            executions,
        })
        .collect();
    out.sort_by_key(|f| std::cmp::Reverse(f.executions));
    out
}

fn row_summary(r: &TableRow) -> String {
    let c = &r.counts;
    format!(
        "cnt {} TP {} TN {} FP {} FN {} accuracy {} #ES {} #EF {}",
        c.cnt(),
        c.tp,
        c.tn,
        c.fp,
        c.fn_,
        c.accuracy()
            .map_or("-".into(), |a| format!("{:.1}%", 100.0 * a)),
        r.es,
        r.ef
    )
}

/// Marks the title of a probability trace whose execution completed the task.
const COMPLETED: &str = "task completed";

/// Probability traces of the execution with a true failure that has the most checks and of the
/// first completed one
/// (else one without a true failure, stopped by a false alarm): online checks plus the end
/// checks, in time order. `online[i]`: every online check of `traces[i]` (`[time,
/// probability]`; empty or missing without online monitoring). `end_only`: the row has no
/// online checks (the titles say so).
fn probability_traces(
    experiment: &str,
    traces: &[ExecutionTrace],
    online: &[Vec<[f64; 2]>],
    dt: f64,
    threshold: f64,
    end_only: bool,
) -> Vec<ProbabilityTrace> {
    let mut out = Vec::new();
    // An execution with a true failure (physical, or an action the supervisor failed); a
    // completed one, else one without any true failure (stopped by a false alarm).
    let has_failure =
        |t: &ExecutionTrace| t.physical_failures > 0 || t.checks.iter().any(|c| !c.truth_success);
    // Of the executions with a true failure, the one with the most checks (the first such):
    // the longest trace before things went wrong.
    let failed = traces
        .iter()
        .filter(|t| has_failure(t) && !t.checks.is_empty())
        .fold(None::<&ExecutionTrace>, |best, t| match best {
            Some(b) if b.checks.len() >= t.checks.len() => Some(b),
            _ => Some(t),
        });
    let ok = traces
        .iter()
        .find(|t| t.task_completed && !t.checks.is_empty())
        .or_else(|| {
            traces
                .iter()
                .find(|t| !has_failure(t) && !t.checks.is_empty())
        });
    for (t, is_failed) in [(failed, true), (ok, false)] {
        let Some(t) = t else { continue };
        let idx = traces.iter().position(|x| std::ptr::eq(x, t));
        let on: &[[f64; 2]] = idx
            .and_then(|i| online.get(i))
            .map_or(&[], |v| v.as_slice());
        let what = if is_failed {
            "an action truly failed"
        } else if t.task_completed {
            COMPLETED
        } else {
            "no true failure; stopped by a false alarm"
        };
        let what = if end_only {
            format!("{what}; end-of-action checks only")
        } else {
            what.to_string()
        };
        // End checks plus every online check (which include the alarms), in time order.
        let mut points: Vec<[f64; 2]> = t
            .checks
            .iter()
            .filter(|c| on.is_empty() || !c.online)
            .map(|c| [c.time, c.probability])
            .chain(on.iter().copied())
            .collect();
        points.sort_by(|a, b| a[0].total_cmp(&b[0]));
        // Every judged action, an online alarm's too (judged failed where the alarm ended it).
        let segments = t
            .checks
            .iter()
            .map(|c| ActionInterval {
                action: c.action.clone(),
                start: c.steps.0 as f64 * dt,
                end: (c.steps.1 as f64 * dt).max(c.steps.0 as f64 * dt),
                truly_succeeded: c.truth_success,
                judged_success: Some(c.verdict),
            })
            .collect();
        out.push(ProbabilityTrace {
            title: format!("{experiment}, execution {} ({what})", t.run),
            failed: is_failed,
            times: points.iter().map(|p| p[0]).collect(),
            probability: points.iter().map(|p| p[1].clamp(0.0, 1.0)).collect(),
            threshold,
            segments,
            failure_time: t.checks.iter().find_map(|c| c.physical_failure_at),
        });
    }
    out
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
    let ser = load_scenario(&cfg.assets.ser)?;
    let ver = load_scenario(&cfg.assets.ver)?;
    let dm_world = if cfg.dm_random_world {
        load_scenario(&cfg.assets.random)?
    } else {
        ser.clone()
    };
    let heldout: Vec<(PathBuf, Scenario)> = cfg
        .assets
        .heldout
        .iter()
        .map(|p| load_scenario(p))
        .collect::<Result<_>>()?;
    let task = Task::load_for(&cfg.assets.task, &ser.1)
        .map_err(stage(format!("loading task {}", cfg.assets.task.display())))?;
    let task8 = Task::load_for(&cfg.assets.task8, &ser.1).map_err(stage(format!(
        "loading task {}",
        cfg.assets.task8.display()
    )))?;
    // Every cache key holds the settings and the code version (crate version and pipeline
    // revision), so folders made by other settings or older code are recomputed. The learned
    // controllers' settings are the library's defaults: they are in the key of everything
    // learned or executed (not of D_M and the demos, which the scripted skills make), so a
    // change to a default relearns the plans and reruns the rows without a revision bump.
    let assets = assets_fingerprint(cfg)?;
    let key = serde_json::json!({
        "settings": serde_json::to_value(cfg).map_err(stage("settings key"))?,
        "code": code_version(),
        "assets": assets,
        "controllers": planguard_controllers::ControllersConfig::default(),
    });
    let mut cx = Ctx {
        cfg,
        out: out.clone(),
        key: key.clone(),
        assets: assets.clone(),
        robot,
        stages: Vec::new(),
        notes: Vec::new(),
        on,
    };
    let seeds = Seeds::new(cfg.seed);

    // 1. D_M.
    let t0 = StageStart::now();
    let random_dir = out.join("data").join("random");
    collect_dm(
        &mut cx,
        &random_dir,
        &dm_world,
        &task,
        seeds.random,
        "collect D_M",
        t0,
    )?;

    // 2. Demonstrations: the plans' pool (+ held out) and the baselines' set (same seed, so
    // its first demos are the same demos).
    let t0 = StageStart::now();
    let n_plan = cfg.plan_demo_pool() + cfg.heldout_demos;
    // A demo still failed after every redo does not count towards "baseline (N)"'s N
    // successful demos: a tenth more demos, and two, make up for them (measured: 2 of 100
    // failed all 4 attempts at seed 10).
    let n_base = cfg
        .baseline_demos
        .iter()
        .copied()
        .max()
        .map_or(0, |n| n + n / 10 + 2);
    let demos_dir = out.join("data").join("demos");
    let base_dir = out.join("data").join("demos-baseline");
    let mut written = 0;
    let mut demo_summary = Vec::new();
    for (dir, count) in [(&demos_dir, n_plan), (&base_dir, n_base)] {
        if count == 0 {
            continue;
        }
        let r = record_demo_set(&cx, &ser, &task, dir, count, seeds.demos, None)?;
        written += r.written;
        demo_summary.push(format!(
            "{}: {} episodes ({} successful demos, {} failed attempts)",
            dir.file_name().unwrap_or_default().to_string_lossy(),
            r.episodes,
            r.successful_demos,
            r.episodes - r.successful_demos
        ));
    }
    cx.done("record demos", t0, written == 0, &demo_summary.join("; "));

    // 3. Plans: Ours(main) trains the Action Model and the Detect Model; the others reuse them.
    let main_n = cfg.main_demos;
    let main_plan = learn_plan(
        &mut cx,
        &random_dir,
        &demos_dir,
        &task,
        PlanSpec {
            main: true,
            ..PlanSpec::of(
                main_n,
                format!("ours-{main_n}"),
                format!("learn Ours ({main_n})"),
            )
        },
    )?
    .expect("the main plan either learns or errors");
    let main_cache = out.join("plans").join(format!("ours-{main_n}.cache"));
    let am_dir = main_cache.join("action_model");
    let dm_dir = main_cache.join("detect_model");
    let mut plans: BTreeMap<usize, FailureAwarePlan> = BTreeMap::new();
    for &n in &cfg.demo_counts {
        if n == main_n {
            continue;
        }
        if let Some(p) = learn_plan(
            &mut cx,
            &random_dir,
            &demos_dir,
            &task,
            PlanSpec {
                shared: Some((&am_dir, &dm_dir)),
                ..PlanSpec::of(n, format!("ours-{n}"), format!("learn Ours ({n})"))
            },
        )? {
            plans.insert(n, p);
        }
    }
    // Beyond the paper: Ours+ (main), the same Action Model and demos with the improved
    // detector options (its Detect Model pre-trained again through their view).
    let plus_plan = match &cfg.ours_plus {
        Some(ft) => learn_plan(
            &mut cx,
            &random_dir,
            &demos_dir,
            &task,
            PlanSpec {
                share_action: Some(&am_dir),
                fine_tune: Some(ft),
                ..PlanSpec::of(
                    main_n,
                    format!("ours-plus-{main_n}"),
                    format!("learn Ours+ ({main_n})"),
                )
            },
        )?,
        None => None,
    };
    // Beyond the paper: the main plan's learning choices, ablated. Each judges the Table 1
    // executions (the main plan's controllers).
    let mut ablated: Vec<(String, String, FailureAwarePlan)> = Vec::new();
    if cfg.learning_ablations {
        let id = format!("ours-{main_n}-successful-only");
        let approach = format!("Ours ({main_n}), successful demos only");
        let spec = PlanSpec {
            shared: Some((&am_dir, &dm_dir)),
            successful_only: true,
            ..PlanSpec::of(main_n, &id, format!("learn {approach}"))
        };
        if let Some(p) = learn_plan(&mut cx, &random_dir, &demos_dir, &task, spec)? {
            ablated.push((approach, id, p));
        }
        if cfg.dm_random_world {
            let t0 = StageStart::now();
            let ser_dm = out.join("data").join("random-ser");
            collect_dm(
                &mut cx,
                &ser_dm,
                &ser,
                &task,
                seeds.random,
                "collect D_M in SeR",
                t0,
            )?;
            let id = format!("ours-{main_n}-dm-ser");
            let approach = format!("Ours ({main_n}), D_M in SeR only");
            let spec = PlanSpec::of(main_n, &id, format!("learn {approach}"));
            if let Some(p) = learn_plan(&mut cx, &ser_dm, &demos_dir, &task, spec)? {
                ablated.push((approach, id, p));
            }
        }
    }
    // Beyond the paper: the same plans with conformal thresholds at alpha.
    let mut alpha_rows: Vec<AlphaRow> = Vec::new();
    if let Some(alpha) = cfg.alpha {
        let ours = FineTuneSettings {
            alpha: Some(alpha),
            ..cfg.fine_tune.clone()
        };
        let plus = cfg
            .ours_plus
            .as_ref()
            .filter(|_| plus_plan.is_some())
            .map(|f| FineTuneSettings {
                alpha: Some(alpha),
                ..f.clone()
            });
        let variants = [
            (
                format!("Ours ({main_n})"),
                format!("ours-{main_n}"),
                Some(&ours),
                true,
            ),
            (
                format!("Ours+ ({main_n})"),
                format!("ours-plus-{main_n}"),
                plus.as_ref(),
                false,
            ),
        ];
        for (base, base_id, ft, shared) in variants {
            let Some(ft) = ft else { continue };
            let approach = format!("{base}, alpha {alpha}");
            let id = format!("{base_id}-alpha-{alpha}");
            // Ours shares the main plan's models; Ours+ pre-trains its Detect Model through its
            // view again (same seed and settings as Ours+, so the same weights).
            let spec = PlanSpec {
                shared: shared.then_some((am_dir.as_path(), dm_dir.as_path())),
                share_action: (!shared).then_some(am_dir.as_path()),
                fine_tune: Some(ft),
                no_monitors: true,
                ..PlanSpec::of(main_n, &id, format!("learn {approach}"))
            };
            if let Some(p) = learn_plan(&mut cx, &random_dir, &demos_dir, &task, spec)? {
                let detectors =
                    serde_json::from_value(p.manifest().provenance.learning["conformal"].clone())
                        .map_err(stage(format!(
                        "{approach}: the conformal calibration in {}/plan.json",
                        id
                    )))?;
                alpha_rows.push(AlphaRow {
                    approach: approach.clone(),
                    base,
                    alpha,
                    detectors,
                });
                ablated.push((approach, id, p));
            }
        }
    }
    let action_model =
        nn::load_action_model(&am_dir).map_err(stage(format!("loading {}", am_dir.display())))?;
    let meta =
        nn::load_detect_model(&dm_dir).map_err(stage(format!("loading {}", dm_dir.display())))?;
    let op = main_plan.manifest().object_perception;
    let (_, plan_demos) = open_dataset(&demos_dir).map_err(stage("reading the demos"))?;
    let (rds, _) = planguard_learn::open_dataset(&random_dir).map_err(stage("reading D_M"))?;
    let names = rds.info().action_labels.clone();
    let task_labels: Vec<usize> = task
        .actions
        .iter()
        .filter_map(|a| names.iter().position(|n| n == a.kind.label()))
        .collect();

    // 4. Baselines and Ours(no-ft).
    let mut baselines: Vec<(usize, DetectorSet, IntervalChecker)> = Vec::new();
    for &n in &cfg.baseline_demos {
        match baseline(
            &mut cx,
            &base_dir,
            n,
            &action_model,
            &meta,
            &names,
            &task,
            &task_labels,
        ) {
            Ok(b) => baselines.push((n, b.0, b.1)),
            Err(e) => {
                let msg = format!("baseline ({n}) not run: {e}");
                cx.say(&msg);
                cx.notes.push(msg);
            }
        }
    }
    // Beyond the paper: the anomaly baseline (successful ends only, conformal thresholds).
    let anomaly = match anomaly_baseline(
        &mut cx,
        &random_dir,
        &demos_dir,
        &plan_demos,
        &action_model,
        &names,
        &task,
        &task_labels,
        meta.model.config.window_len,
    ) {
        Ok(a) => Some(a),
        Err(e) => {
            let msg = format!("anomaly ({main_n}) not run: {e}");
            cx.say(&msg);
            cx.notes.push(msg);
            None
        }
    };
    let noft = {
        let mut d = BTreeMap::new();
        for k in kinds_of(&task) {
            d.insert(
                k,
                nn::Detector::new(
                    k.label(),
                    meta.model.clone(),
                    meta.params.clone(),
                    meta.norm.clone(),
                    cfg.fine_tune.threshold,
                )
                .map_err(stage("Ours (no-ft) detectors"))?,
            );
        }
        DetectorSet::new(d).map_err(stage("Ours (no-ft) detectors"))?
    };

    // 5. Table 1 (and the shared rows of Table 2, recovery and monitoring).
    let controllers = main_plan.controllers().clone();
    let base_opts = ExecuteOptions::default()
        .runs(cfg.executions)
        .episode(cx.episode_cfg(op));
    let mut results = Results::new(
        if cfg.quick {
            "planguard reproduction (quick mode: reduced counts)"
        } else {
            "planguard reproduction of the paper's experiments"
        },
        provenance,
    );
    results.quick = cfg.quick;
    results.alpha = alpha_rows;
    let mut errors: Vec<ErrorCount> = Vec::new();
    let mut main_ser: Option<RowResult> = None;
    let mut main_rows: Vec<(RequestType, TableRow)> = Vec::new();
    let mut main_traces: Vec<ProbabilityTrace> = Vec::new();
    // Task completions of each Table 1 row (approach, request): the recovery rows' baseline.
    let mut completed: BTreeMap<(String, RequestType), u64> = BTreeMap::new();
    for (req, scen, seed) in [
        (RequestType::SeR, &ser, seeds.ser),
        (RequestType::VeR, &ver, seeds.ver),
    ] {
        let opts = base_opts.clone().seed(seed);
        // (approach, row id, judge, failed demo attempts its detectors learned from)
        let mut rows: Vec<(String, String, &dyn ActionChecker, Option<u32>)> = Vec::new();
        for (i, (n, net, rules)) in baselines.iter().enumerate() {
            rows.push((
                format!("baseline ({n})"),
                format!("baseline-{n}"),
                net,
                None,
            ));
            if i == 0 {
                rows.push((
                    format!("baseline-rules ({n})"),
                    format!("baseline-rules-{n}"),
                    rules,
                    None,
                ));
            }
        }
        if let Some(a) = &anomaly {
            rows.push((
                format!("anomaly ({main_n})"),
                format!("anomaly-{main_n}"),
                a,
                None,
            ));
        }
        rows.push(("Ours (no-ft)".into(), "ours-noft".into(), &noft, None));
        let plans_judging = std::iter::once((
            format!("Ours ({main_n})"),
            format!("ours-{main_n}"),
            &main_plan,
        ))
        .chain(ablated.iter().map(|(a, id, p)| (a.clone(), id.clone(), p)))
        .chain(plus_plan.iter().map(|p| {
            (
                format!("Ours+ ({main_n})"),
                format!("ours-plus-{main_n}"),
                p,
            )
        }));
        for (approach, id, p) in plans_judging {
            rows.push((approach, id, p.detectors(), failed_demos_of(p)));
        }
        for (approach, id, checker, failed_demos) in rows {
            let experiment = format!("Table 1 {approach} {req}");
            let r = cx.row(
                &format!("table1-{id}-{}", req.label().to_lowercase()),
                scen,
                &task,
                &controllers,
                checker,
                opts.clone(),
                &experiment,
                approach == format!("Ours ({main_n})"),
            )?;
            errors.extend(r.errors.iter().cloned());
            completed.insert((approach.clone(), req), r.task_completed);
            if approach == format!("Ours ({main_n})") {
                results.traces.maps.extend(r.maps.iter().cloned());
                main_traces.extend(r.probability.iter().cloned());
                main_rows.push((req, r.row.clone()));
                if req == RequestType::SeR {
                    main_ser = Some(r.clone());
                }
            }
            results.upsert_table1(Table1Row {
                approach,
                request: req,
                row: r.row,
                failed_demos,
            });
        }
    }
    let main_ser = main_ser.expect("the main SeR row always runs");

    // 6. Table 2: Ours(N), SeR, same controllers and executions as Ours(main).
    for &n in &cfg.demo_counts {
        let failed_demos = if n == main_n {
            failed_demos_of(&main_plan)
        } else {
            plans.get(&n).and_then(failed_demos_of)
        };
        let row = if n == main_n {
            main_ser.row.clone()
        } else if let Some(p) = plans.get(&n) {
            let r = cx.row(
                &format!("table2-ours-{n}-ser"),
                &ser,
                &task,
                &controllers,
                p.detectors(),
                base_opts.clone().seed(seeds.ser),
                &format!("Table 2 Ours ({n}) SeR"),
                false,
            )?;
            errors.extend(r.errors.iter().cloned());
            r.row
        } else {
            continue;
        };
        results.upsert_table2(Table2Row {
            demos: n as u32,
            row,
            failed_demos,
        });
    }

    // 7. Table 3: the 8-step task with the 4-step plan's detectors and controllers.
    let plan8_dir = out
        .join("plans")
        .join(format!("ours-{main_n}-{}", task8.name));
    let plan8 = main_plan
        .compose(&task8, &format!("plans/ours-{main_n}"))
        .map_err(stage("composing the 8-step plan"))?;
    plan8
        .save(&plan8_dir)
        .map_err(stage(format!("saving {}", plan8_dir.display())))?;
    // Beyond the paper: the Ours+ detectors on the same 8-step executions (the main plan's
    // composed controllers and seeds).
    let plus8 = match &plus_plan {
        Some(p) => Some(
            p.compose(&task8, &format!("plans/ours-plus-{main_n}"))
                .map_err(stage("composing the 8-step Ours+ plan"))?,
        ),
        None => None,
    };
    let mut table3_rows = vec![(
        "ours",
        "Ours",
        plan8.detectors(),
        failed_demos_of(&main_plan),
        &mut results.table3,
    )];
    if let Some(p8) = &plus8 {
        table3_rows.push((
            "ours-plus",
            "Ours+",
            p8.detectors(),
            plus_plan.as_ref().and_then(failed_demos_of),
            &mut results.table3_plus,
        ));
    }
    // Task completions of each Table 3 row, by approach label: the 8-step recovery rows' baseline.
    let mut completed8: BTreeMap<String, u64> = BTreeMap::new();
    for (tag, label, detectors, failed_demos, slot) in table3_rows {
        let r = cx.row(
            &format!("table3-{tag}-{main_n}-{}-ser", task8.name),
            &ser,
            &task8,
            plan8.controllers(),
            detectors,
            base_opts.clone().seed(seeds.task8),
            &format!("Table 3 {label} ({main_n}) {}", task8.name),
            false,
        )?;
        errors.extend(r.errors.iter().cloned());
        completed8.insert(format!("{label} ({main_n})"), r.task_completed);
        *slot = Some(Table3Row {
            demos: main_n as u32,
            task: task8.name.clone(),
            row: r.row,
            failed_demos,
        });
    }

    // 8. Beyond the paper: recovery and online monitoring.
    // The beyond-the-paper rows are judged by the paper's detectors and by Ours+ (when run).
    let mut judges: Vec<(String, String, &dyn ActionChecker)> = vec![(
        format!("Ours ({main_n})"),
        format!("ours-{main_n}"),
        main_plan.detectors(),
    )];
    if let Some(p) = &plus_plan {
        judges.push((
            format!("Ours+ ({main_n})"),
            format!("ours-plus-{main_n}"),
            p.detectors(),
        ));
    }
    // Held-out scenes: the same plan in scenario files no option was chosen on.
    for (scen_path, scen) in &heldout {
        for (approach, id, checker) in judges.iter().cloned() {
            let r = cx.row(
                &format!("{}-{id}", scen.name),
                &(scen_path.clone(), scen.clone()),
                &task,
                &controllers,
                checker,
                base_opts.clone().seed(seeds.heldout),
                &format!("Held-out {} {approach}", scen.name),
                false,
            )?;
            errors.extend(r.errors.iter().cloned());
            results.heldout_scenes.push(SceneRow {
                scene: scen.name.clone(),
                file: scen_path.display().to_string(),
                approach,
                row: r.row,
            });
        }
    }
    completion_rows(
        &mut cx,
        &mut results,
        main_plan.detectors().window_len(),
        [
            (Some(RequestType::SeR), &ser, &task, &controllers, seeds.ser),
            (Some(RequestType::VeR), &ver, &task, &controllers, seeds.ver),
            (
                Some(RequestType::SeR),
                &ser,
                &task8,
                plan8.controllers(),
                seeds.task8,
            ),
        ]
        .into_iter()
        .chain(
            heldout
                .iter()
                .map(|s| (None, s, &task, &controllers, seeds.heldout)),
        ),
        &base_opts,
    )?;
    // Both the paper's detectors and Ours+ (when run): recovery can only follow a failure the
    // detectors see, and SeR's slips are seen mostly by Ours+.
    if let Some(n) = cfg.recovery_retries {
        let rec = Recovery::Retry(n);
        for (approach, id, checker) in judges.iter().cloned() {
            for (req, scen, seed) in [
                (RequestType::SeR, &ser, seeds.ser),
                (RequestType::VeR, &ver, seeds.ver),
            ] {
                let r = cx.row(
                    &format!("recovery-retry{n}-{id}-{}", req.label().to_lowercase()),
                    scen,
                    &task,
                    &controllers,
                    checker,
                    base_opts.clone().seed(seed).recover(rec.clone()),
                    &format!("Recovery {rec} {approach} {req}"),
                    false,
                )?;
                let without = completed
                    .get(&(approach.clone(), req))
                    .copied()
                    .unwrap_or_default();
                results.recovery.push(recovery_row(
                    approach.clone(),
                    req,
                    &task.name,
                    &rec,
                    without,
                    &r,
                ));
            }
        }
    }
    // The 8-step task with recovery (issue 13): Table 3's executions (same seeds, composed plans)
    // with the retry policy.
    if let Some(n) = cfg.recovery_retries {
        let rec = Recovery::Retry(n);
        let mut judges8: Vec<(String, &str, &dyn ActionChecker)> =
            vec![(format!("Ours ({main_n})"), "ours", plan8.detectors())];
        if let Some(p8) = &plus8 {
            judges8.push((format!("Ours+ ({main_n})"), "ours-plus", p8.detectors()));
        }
        for (approach, tag, checker) in judges8 {
            let r = cx.row(
                &format!("recovery-retry{n}-{tag}-{main_n}-{}-ser", task8.name),
                &ser,
                &task8,
                plan8.controllers(),
                checker,
                base_opts.clone().seed(seeds.task8).recover(rec.clone()),
                &format!("Recovery {rec} {approach} {}", task8.name),
                false,
            )?;
            let without = completed8.get(&approach).copied().unwrap_or_default();
            results.recovery.push(recovery_row(
                approach,
                RequestType::SeR,
                &task8.name,
                &rec,
                without,
                &r,
            ));
        }
    }
    // Beyond the paper: the main plan learned again from demos that grip firmly (issue 13).
    if let Some(grip) = cfg.firm_grip {
        let plus_dm_dir = out
            .join("plans")
            .join(format!("ours-plus-{main_n}.cache"))
            .join("detect_model");
        firm_grip::firm_grip_rows(
            &mut cx,
            &mut results,
            firm_grip::FirmGripRuns {
                grip,
                ser: &ser,
                ver: &ver,
                task: &task,
                random_dir: &random_dir,
                models: (&am_dir, &dm_dir),
                plus_detect_model: plus_plan.as_ref().map(|_| plus_dm_dir.as_path()),
                demo_count: n_plan,
                base_opts: &base_opts,
                seeds: &seeds,
            },
        )?;
    }
    // Beyond the paper: a longer task of our own (issue 13), composed from the main plan as the
    // 8-step one is.
    if let Some(long) = &cfg.assets.long_task {
        long_task_rows(
            &mut cx,
            &mut results,
            long,
            [Some(&main_plan), plus_plan.as_ref()],
            main_n,
            &base_opts,
            seeds.long_task,
        )?;
    }
    // Online monitoring, with the paper plan's monitors and with Ours+'s (whose no-pose view
    // does not false-alarm on a transport path the random executions never drove). The
    // probability traces come from the last row (Ours+ when run).
    if let Some(period_s) = cfg.monitor_period_s {
        for (approach, id, checker) in judges.iter().cloned() {
            let r = cx.row(
                &format!("monitor-online-{id}-ser"),
                &ser,
                &task,
                &controllers,
                checker,
                ExecuteOptions {
                    // The actions that carry the cube, where a mid-action failure (a drop, a
                    // cube lost while placing) is worth stopping at once; a pick's own middle
                    // looks like a failed grasp until the fingers close, so monitoring it
                    // online only raises false alarms (docs/plan.md).
                    online_kinds: Some(vec![ActionKind::Transport, ActionKind::Place]),
                    ..base_opts.clone().seed(seeds.ser).monitor(Monitor::Online {
                        period_s,
                        window_s: 1.0,
                    })
                },
                &format!("Online monitoring {approach} SeR"),
                false,
            )?;
            if let Some(m) = &r.monitoring {
                results.monitoring.push(MonitoringRow {
                    approach: approach.clone(),
                    request: RequestType::SeR,
                    period_s: m.period_s,
                    executions: r.row.executions,
                    physical_failures: m.physical_failures,
                    detected_failures: m.detected_failures,
                    delays_s: m.delays_s.clone(),
                    false_alarms: m.false_alarms,
                    action_seconds: m.action_seconds,
                    row: Some(r.row.clone()),
                });
            }
            results.traces.probability = r.probability.clone();
        }
    }
    // A failed and a completed execution's traces: the monitoring row's, else the end checks
    // of such a Table 1 execution of the main plan (a false-alarm trace, if any, stays).
    let probs = &mut results.traces.probability;
    if !probs.iter().any(|p| p.failed) {
        if let Some(p) = main_traces.iter().find(|p| p.failed) {
            probs.insert(0, p.clone());
        }
    }
    if !probs
        .iter()
        .any(|p| !p.failed && p.title.contains(COMPLETED))
    {
        if let Some(p) = main_traces
            .iter()
            .find(|p| !p.failed && p.title.contains(COMPLETED))
        {
            probs.push(p.clone());
        }
    }
    if cfg.feature_ablation {
        let runs = AblationRuns {
            dm: &dm_world,
            ser: &ser,
            ver: &ver,
            task: &task,
            controllers: &controllers,
            base_opts: &base_opts,
            seeds: &seeds,
            op,
            main_rows: &main_rows,
        };
        results.ablation = ablation(&mut cx, runs)?;
    }

    // 9. Figure 3.
    results.figure3 = figure3(
        &mut cx,
        &plan_demos,
        &action_model,
        &meta,
        &names,
        &task,
        &task_labels,
    )?;

    // 10. A segmented demo against its truth.
    if let Some(ep) = plan_demos.first() {
        let (labels, _) = segment_episodes(&action_model, std::slice::from_ref(ep))
            .map_err(stage("segmenting demo 0"))?;
        if let (Some(pred), Some(truth)) = (labels.first(), &ep.truth_labels) {
            let pred = align_to_task(pred, &task_labels);
            if truth.iter().all(|&t| t >= 0 && (t as usize) < names.len()) {
                results.traces.segmentation = Some(SegmentationTrace {
                    episode: format!("demo {}", ep.meta.episode_index),
                    labels: names.clone(),
                    truth: truth.iter().map(|&t| t as u32).collect(),
                    predicted: pred.iter().map(|&p| p as u32).collect(),
                    frame_dt: cx.episode_cfg(op).world.control_dt(),
                });
            }
        }
    }

    // Provenance and notes.
    results.errors = errors;
    let p = &mut results.provenance;
    p.seeds = seeds.named();
    let q = if cfg.quick { " --quick" } else { "" };
    let d = out.display();
    p.rerun_commands = vec![
        format!("planguard reproduce --out {d} --seed {}{q}", cfg.seed),
        format!("rm {d}/rows/table1-ours-{main_n}-ser.json && planguard reproduce --out {d} --seed {}{q}   # rerun one row", cfg.seed),
        format!(
            "planguard run --plan {d}/plans/ours-{main_n} --scenario {} --runs {} --seed {}",
            cfg.assets.ser.display(),
            cfg.executions,
            seeds.ser
        ),
        format!("planguard report --results {d}/results.json --out {d}"),
    ];
    results.notes = notes(cfg, main_n);
    results.notes.append(&mut cx.notes);
    let t0 = StageStart::now();
    results.provenance.stages = std::mem::take(&mut cx.stages);
    let files = write_report(&results, &out)?;
    results.provenance.stages.push(StageTiming {
        name: "report".into(),
        wall_seconds: t0.elapsed().as_secs_f64(),
        cached: false,
        cpu_seconds: t0.cpu_seconds(),
    });
    results.provenance.total_wall_seconds = total0.elapsed().as_secs_f64();
    let files2 = write_report(&results, &out)?;
    debug_assert_eq!(files.markdown, files2.markdown);
    (cx.on)(&format!(
        "[report] {} and {} ({:.1} s in all)",
        files2.markdown.display(),
        files2.html.display(),
        results.provenance.total_wall_seconds
    ));
    Ok((results, files2))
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

/// Beyond the paper: the anomaly baseline ([`AnomalyChecker`]): per kind an autoencoder of the
/// successful end windows of the main plan's demos (segmented by the Action Model) and of
/// D_M's successful fragments, thresholded conformally on the held-out demos' successful ends.
#[allow(clippy::too_many_arguments)]
fn anomaly_baseline(
    cx: &mut Ctx<'_>,
    random_dir: &Path,
    demos_dir: &Path,
    plan_demos: &[planguard_data::Episode],
    am: &nn::TrainedActionModel,
    names: &[String],
    task: &Task,
    task_labels: &[usize],
    wl: usize,
) -> Result<AnomalyChecker> {
    let t0 = StageStart::now();
    let n = cx.cfg.main_demos;
    let path = cx
        .out
        .join("plans")
        .join(format!("anomaly-{n}"))
        .join("models.json");
    let key = serde_json::json!({"upstream": cx.key, "anomaly": n, "window": wl,
        "config": nn::AnomalyConfig::default(), "alpha": anomaly::ANOMALY_ALPHA});
    type Cached = (Vec<(ActionKind, nn::AnomalyModelData, f64)>, String);
    let cached = cache::load::<Cached>(&path, &key)?;
    let was_cached = cached.is_some();
    let (checker, summary) = match cached {
        Some((data, summary)) => (AnomalyChecker::from_data(wl, &data)?, summary),
        None => {
            let (c, summary) = train_anomaly(
                cx.cfg,
                demos_dir,
                plan_demos,
                am,
                names,
                task,
                task_labels,
                random_dir,
                wl,
            )?;
            if let Some(dir) = path.parent() {
                cache::mkdir(dir)?;
            }
            cache::store(&path, &key, &(c.to_data()?, &summary))?;
            (c, summary)
        }
    };
    cx.notes.push(format!(
        "anomaly ({n}) (beyond the paper; successful ends only, conformal thresholds): {summary}"
    ));
    cx.done(&format!("anomaly ({n})"), t0, was_cached, &summary);
    Ok(checker)
}

/// Trains [`anomaly_baseline`]'s checker; returns it with a summary of its thresholds.
#[allow(clippy::too_many_arguments)]
fn train_anomaly(
    cfg: &ReproduceConfig,
    demos_dir: &Path,
    plan_demos: &[planguard_data::Episode],
    am: &nn::TrainedActionModel,
    names: &[String],
    task: &Task,
    task_labels: &[usize],
    random_dir: &Path,
    wl: usize,
) -> Result<(AnomalyChecker, String)> {
    let n = cfg.main_demos;
    let st = |e: planguard_plan::PlanError| ExperimentError::Stage {
        stage: format!("anomaly ({n})"),
        message: e.to_string(),
    };
    let (used, held) = select_demos(plan_demos.to_vec(), Some(n), false, demos_dir).map_err(st)?;
    let (_, used_f) = demo_fragments(&used, am, names, task_labels)?;
    let (_, held_f) = demo_fragments(&held, am, names, task_labels)?;
    let (_, dm) = open_dataset(random_dir).map_err(st)?;
    let mut dm_f = Vec::new();
    for ep in &dm {
        let seq = episode_sequence(ep, false).map_err(st)?;
        let l = episode_labels(ep, names.len()).map_err(st)?;
        dm_f.extend(episode_fragments(ep, &seq, &l, names));
    }
    let train_f: Vec<&nn::Fragment> = used_f.iter().flatten().chain(dm_f.iter()).collect();
    let held_f: Vec<&nn::Fragment> = held_f.iter().flatten().collect();
    let mut checker = AnomalyChecker::new(wl);
    let mut summary = Vec::new();
    for k in kinds_of(task) {
        let act =
            names
                .iter()
                .position(|x| x == k.label())
                .ok_or_else(|| ExperimentError::Stage {
                    stage: format!("anomaly ({n})"),
                    message: format!("no action label `{k}` in D_M"),
                })?;
        let train = anomaly::successful_ends(&train_f, act, wl)?;
        let held = anomaly::successful_ends(&held_f, act, wl)?;
        let acfg = nn::AnomalyConfig {
            seed: cfg.seed ^ (0xA40 + act as u64),
            ..Default::default()
        };
        let (t, fa, alpha) = checker.add(k, &train, &held, &acfg)?;
        summary.push(format!(
            "{k}: trained on {} successful ends, threshold {t:.4} for at most {:.1}% false alarms ({} held-out ends: {:.1}%)",
            train.len(),
            100.0 * alpha,
            held.len(),
            100.0 * fa
        ));
    }
    Ok((checker, summary.join("; ")))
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

/// What the feature-group ablation runs on: the main plan's world, controllers and rows.
struct AblationRuns<'a> {
    /// The world D_M is collected in.
    dm: &'a (PathBuf, Scenario),
    ser: &'a (PathBuf, Scenario),
    ver: &'a (PathBuf, Scenario),
    task: &'a Task,
    controllers: &'a Controllers,
    base_opts: &'a ExecuteOptions,
    seeds: &'a Seeds,
    /// The main plans' object-perception setting.
    op: bool,
    /// The main plan's Table 1 rows per request type.
    main_rows: &'a [(RequestType, TableRow)],
}

/// The feature groups a plan with object perception `op` reads, as the report names them.
fn features_label(op: bool) -> &'static str {
    if op {
        "proprioception + object perception"
    } else {
        "proprioception only"
    }
}

/// Beyond the paper: the feature-group ablation. D_M and the main plan's demos are recorded
/// again with the other feature layout (same seeds, so the same worlds), Ours (main) is learned
/// from them (its own Action Model and Detect Model), and its detectors judge the Table 1
/// executions (same controllers, same execution seeds). Returns the main rows and the
/// ablation rows, per request type; a plan that cannot be learned leaves a note.
fn ablation(cx: &mut Ctx<'_>, a: AblationRuns<'_>) -> Result<Vec<AblationRow>> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let other = !a.op;
    let tag = if other { "objects" } else { "proprio" };
    let label = features_label(other);
    let t0 = StageStart::now();
    let ecfg = cx.episode_cfg(other);
    let data = cx.out.join("data");
    let random_dir = data.join(format!("random-{tag}"));
    let demos_dir = data.join(format!("demos-{tag}"));
    cx.say(&format!(
        "[ablation data] {} random executions and {main_n} demos with {label} ...",
        cfg.random_episodes
    ));
    let rkey = serde_json::json!({"episodes": cfg.random_episodes, "seed": a.seeds.random,
        "scenario": a.dm.0, "task": cfg.assets.task, "object_perception": other,
        "redo_failed": cfg.demo_redos, "code": code_version(), "assets": cx.assets});
    cache::keyed_dir(&random_dir, &rkey)?;
    let ccfg = CollectConfig {
        episodes: cfg.random_episodes,
        seed: a.seeds.random,
        jobs: cfg.jobs,
        episode: ecfg.clone(),
        scenario_file: Some(a.dm.0.clone()),
        task_file: Some(cfg.assets.task.clone()),
        ..CollectConfig::default()
    };
    let rep = collect(&cx.robot, &a.dm.1, a.task, &random_dir, &ccfg, &|_, _| {})
        .map_err(stage(format!("ablation: collect D_M with {label}")))?;
    // Two demos more than the plan's count: a demo still failed after every redo does not
    // count towards the successful demos the plan learns from.
    let n_demos = main_n + 2;
    let dkey = serde_json::json!({"count": n_demos, "seed": a.seeds.demos,
        "scenario": cfg.assets.ser, "task": cfg.assets.task, "object_perception": other,
        "redo_failed": cfg.demo_redos, "code": code_version(), "assets": cx.assets});
    cache::keyed_dir(&demos_dir, &dkey)?;
    let dcfg = DemoConfig {
        count: n_demos as u64,
        seed: a.seeds.demos,
        jobs: cfg.jobs,
        episode: ecfg.clone(),
        scenario_file: Some(cfg.assets.ser.clone()),
        task_file: Some(cfg.assets.task.clone()),
        redo_failed: cfg.demo_redos,
        drop_failed_attempts: false,
        grip_force: None,
    };
    let d = record_demos(&cx.robot, &a.ser.1, a.task, &demos_dir, &dcfg, &|_, _| {})
        .map_err(stage(format!("ablation: record demos with {label}")))?;
    cx.done(
        "ablation data",
        t0,
        rep.written == 0 && d.written == 0,
        &format!(
            "{} random executions, {} demos ({} successful), {label}",
            rep.episodes, d.episodes, d.successful_demos
        ),
    );
    let Some(plan) = learn_plan(
        cx,
        &random_dir,
        &demos_dir,
        a.task,
        PlanSpec::of(
            main_n,
            format!("ours-{main_n}-{tag}"),
            format!("learn Ours ({main_n}) {label}"),
        ),
    )?
    else {
        return Ok(Vec::new());
    };
    if plan.manifest().object_perception != other {
        return Err(ExperimentError::Stage {
            stage: "ablation".into(),
            message: format!(
                "the plan learned from {} reads object perception {}, expected {other}",
                demos_dir.display(),
                plan.manifest().object_perception
            ),
        });
    }
    let mut rows = Vec::new();
    for (req, scen, seed) in [
        (RequestType::SeR, a.ser, a.seeds.ser),
        (RequestType::VeR, a.ver, a.seeds.ver),
    ] {
        let Some((_, main_row)) = a.main_rows.iter().find(|(r, _)| *r == req) else {
            continue;
        };
        let r = cx.row(
            &format!(
                "ablation-ours-{main_n}-{tag}-{}",
                req.label().to_lowercase()
            ),
            scen,
            a.task,
            a.controllers,
            plan.detectors(),
            a.base_opts.clone().seed(seed).episode(ecfg.clone()),
            &format!("Ablation Ours ({main_n}) {label} {req}"),
            false,
        )?;
        rows.push(AblationRow {
            features: features_label(a.op).into(),
            request: req,
            demos: main_n as u32,
            row: main_row.clone(),
        });
        rows.push(AblationRow {
            features: label.into(),
            request: req,
            demos: main_n as u32,
            row: r.row,
        });
    }
    Ok(rows)
}

/// The action fragments of each demo.
type DemoFragments = Vec<Vec<nn::Fragment>>;

/// Labels and fragments of demos, segmented by the Action Model and aligned to the task.
fn demo_fragments(
    eps: &[planguard_data::Episode],
    am: &nn::TrainedActionModel,
    names: &[String],
    task_labels: &[usize],
) -> Result<(Vec<Vec<usize>>, DemoFragments)> {
    let (raw, _) = segment_episodes(am, eps).map_err(stage("segmenting demos"))?;
    let labels: Vec<Vec<usize>> = raw.iter().map(|l| align_to_task(l, task_labels)).collect();
    let mut frags = Vec::new();
    for (ep, l) in eps.iter().zip(&labels) {
        let seq = episode_sequence(ep, false).map_err(stage("demo features"))?;
        frags.push(episode_fragments(ep, &seq, l, names));
    }
    Ok((labels, frags))
}

#[derive(Serialize, Deserialize)]
struct BaselineCache {
    rules: BTreeMap<ActionKind, planguard_plan::IntervalPostcondition>,
    window_len: usize,
}

/// The paper's baseline from the first `n` demos of `dir`: interval postconditions fitted on
/// the segmented demos (after Konidaris et al. 2018) and the Detect Model's network trained from
/// scratch on windows labelled by them.
#[allow(clippy::too_many_arguments)]
fn baseline(
    cx: &mut Ctx<'_>,
    dir: &Path,
    n: usize,
    am: &nn::TrainedActionModel,
    meta: &nn::MetaDetectModel,
    names: &[String],
    task: &Task,
    task_labels: &[usize],
) -> Result<(DetectorSet, IntervalChecker)> {
    let t0 = StageStart::now();
    let name = format!("baseline ({n})");
    let bdir = cx.out.join("plans").join(format!("baseline-{n}"));
    let rules_path = bdir.join("rules.json");
    let key = serde_json::json!({"upstream": cx.key, "demos": n});
    let kinds = kinds_of(task);
    let wl = meta.model.config.window_len;
    if let Some(c) = cache::load::<BaselineCache>(&rules_path, &key)? {
        let mut d = BTreeMap::new();
        for k in &kinds {
            let p = bdir.join(k.label());
            let det = nn::load_detector(&p).map_err(|e| ExperimentError::CorruptCache {
                path: p.clone(),
                problem: e.to_string(),
            })?;
            d.insert(*k, det);
        }
        let set = DetectorSet::new(d).map_err(stage(name.clone()))?;
        cx.done(&name, t0, true, &format!("{}", bdir.display()));
        return Ok((
            set,
            IntervalChecker {
                rules: c.rules,
                window_len: c.window_len,
            },
        ));
    }
    cx.say(&format!(
        "[{name}] rules and from-scratch networks from {n} demos ..."
    ));
    let (_, eps) = open_dataset(dir).map_err(stage(name.clone()))?;
    // The first n successful demos and the failed attempts on the way, as the plans select.
    let (eps, _) = select_demos(eps, Some(n), false, dir).map_err(stage(name.clone()))?;
    let (labels, frags) = demo_fragments(&eps, am, names, task_labels)?;
    let rules = fit_interval_checker(
        &eps,
        &labels,
        names,
        &planguard_plan::IntervalOptions::default(),
        wl,
    )
    .map_err(stage(name.clone()))?;
    let all: Vec<&nn::Fragment> = frags.iter().flatten().collect();
    let cfg = cx.cfg;
    let trained: Vec<Result<(ActionKind, nn::Detector)>> = kinds
        .par_iter()
        .enumerate()
        .map(|(i, k)| {
            let act = names.iter().position(|x| x == k.label()).ok_or_else(|| {
                ExperimentError::Stage {
                    stage: format!("baseline ({n})"),
                    message: format!("no action label `{k}` in D_M"),
                }
            })?;
            let rule = rules.rules.get(k).ok_or_else(|| ExperimentError::Stage {
                stage: format!("baseline ({n})"),
                message: format!("no successful `{k}` fragment in the {n} demos: no postcondition"),
            })?;
            let mut rng = nn::Rng::new(cfg.seed ^ (0xBA5E_0000 + 16 * n as u64 + i as u64));
            let mut train = Vec::new();
            for f in &all {
                let last = f.seq.row(f.seq.len().saturating_sub(1));
                for st in nn::Stage::ALL {
                    let positive = f.action == act && st == nn::Stage::End && rule.holds(last);
                    for w in nn::stage_windows(&f.seq, st, wl, 1, &mut rng)
                        .map_err(stage(format!("baseline ({n}) windows")))?
                    {
                        train.push(nn::LabeledWindow {
                            window: w,
                            success: positive,
                        });
                    }
                }
            }
            let dim = meta.model.config.input_dim;
            let norm = nn::Normalizer::fit(
                train
                    .iter()
                    .flat_map(|w| w.window.data.chunks(w.window.dim)),
                dim,
            )
            .map_err(stage(format!("baseline ({n}) normalisation")))?;
            let params = nn::init_params(&meta.model.specs(), meta.model.dtype(), &mut rng)
                .map_err(stage(format!("baseline ({n}) init")))?;
            let ft = nn::FineTuneConfig {
                steps: cfg.baseline_steps,
                lr: cfg.baseline_lr,
                threshold: cfg.fine_tune.threshold,
                keep_best: false,
            };
            let (det, _) = nn::fine_tune(&meta.model, &params, &norm, &train, &[], &ft, k.label())
                .map_err(stage(format!("baseline ({n}) Detector_{k}")))?;
            Ok((*k, det))
        })
        .collect();
    let mut d = BTreeMap::new();
    for t in trained {
        let (k, det) = t?;
        let p = bdir.join(k.label());
        cache::mkdir(&p)?;
        nn::save_detector(&det, &p).map_err(stage(format!("saving {}", p.display())))?;
        d.insert(k, det);
    }
    let set = DetectorSet::new(d).map_err(stage(name.clone()))?;
    cache::store(
        &rules_path,
        &key,
        &BaselineCache {
            rules: rules.rules.clone(),
            window_len: rules.window_len,
        },
    )?;
    cx.done(&name, t0, false, &format!("{}", bdir.display()));
    Ok((set, rules))
}

/// Figure 3: held-out accuracy per fine-tuning step, per detector, demo count and seed.
#[allow(clippy::too_many_arguments)]
fn figure3(
    cx: &mut Ctx<'_>,
    demos: &[planguard_data::Episode],
    am: &nn::TrainedActionModel,
    meta: &nn::MetaDetectModel,
    names: &[String],
    task: &Task,
    task_labels: &[usize],
) -> Result<Vec<ConvergenceCurve>> {
    let t0 = StageStart::now();
    let path = cx.out.join("rows").join("figure3.json");
    let key = serde_json::json!({"upstream": cx.key, "figure3": true});
    if let Some((c, notes)) = cache::load::<(Vec<ConvergenceCurve>, Vec<String>)>(&path, &key)? {
        cx.done("figure 3", t0, true, &format!("{} curves", c.len()));
        cx.notes.extend(notes);
        return Ok(c);
    }
    let cfg = cx.cfg;
    // A demo is its failed attempts and the attempt that ended it.
    let groups = demo_groups(demos);
    let pool = cfg.plan_demo_pool().min(groups.len());
    cx.say(&format!(
        "[figure 3] fine-tuning {} detectors x {:?} demos x {} seeds ...",
        kinds_of(task).len(),
        cfg.demo_counts,
        cfg.figure3_seeds
    ));
    let (_, frags) = demo_fragments(demos, am, names, task_labels)?;
    let held: Vec<nn::Fragment> = groups[pool..]
        .iter()
        .flatten()
        .flat_map(|&i| frags[i].iter().cloned())
        .collect();
    let wl = meta.model.config.window_len;
    let ft = nn::FineTuneConfig {
        steps: cfg.fine_tune.steps,
        lr: cfg.fine_tune.lr.unwrap_or(meta.maml.inner_lr),
        threshold: cfg.fine_tune.threshold,
        // The curves are every step's accuracy; which step a plan keeps does not enter them.
        keep_best: false,
    };
    let mut jobs = Vec::new();
    for k in planguard_eval::DETECTOR_ORDER {
        let Some(kind) = kinds_of(task).into_iter().find(|x| x.label() == k) else {
            continue;
        };
        for &n in &cfg.demo_counts {
            for seed in 0..cfg.figure3_seeds {
                jobs.push((kind, n, seed));
            }
        }
    }
    let curves: Vec<Result<Option<ConvergenceCurve>>> = jobs
        .par_iter()
        .map(|&(kind, n, seed)| {
            let act = names
                .iter()
                .position(|x| x == kind.label())
                .unwrap_or(usize::MAX);
            let mut rng = nn::Rng::new(
                cfg.seed
                    ^ (seed.wrapping_mul(0x9E37_79B9_7F4A_7C15))
                    ^ ((n as u64) << 40)
                    ^ (act as u64) << 56,
            );
            let mut idx: Vec<usize> = (0..pool).collect();
            rng.shuffle(&mut idx);
            let train_frags: Vec<nn::Fragment> = idx
                .iter()
                .take(n)
                .flat_map(|&g| groups[g].iter())
                .flat_map(|&i| frags[i].iter().cloned())
                .collect();
            let st = |e| stage(format!("figure 3 {kind} {n} demos seed {seed}"))(e);
            let grouped =
                nn::fine_tune_set_grouped(&train_frags, act, wl, cfg.figure3_crops + 1, &mut rng)
                    .map_err(st)?;
            if !grouped.iter().any(|(w, _)| w.success) {
                return Ok(None);
            }
            let heldout = nn::fine_tune_set(&held, act, wl, 1, &mut rng).map_err(st)?;
            if heldout.is_empty() {
                return Ok(None);
            }
            // The plans' loss: the failed ends' share of the negatives (0: plain balance).
            let (train, groups): (Vec<nn::LabeledWindow>, Vec<nn::WindowGroup>) =
                grouped.into_iter().unzip();
            let weights = nn::group_weights(&groups, cfg.fine_tune.failed_share);
            let (_, curve) = nn::fine_tune_weighted(
                &meta.model,
                &meta.params,
                &meta.norm,
                &train,
                &weights,
                &heldout,
                &ft,
                kind.label(),
            )
            .map_err(st)?;
            Ok(Some(ConvergenceCurve {
                detector: kind.label().to_string(),
                demos: n as u32,
                seed,
                accuracy: curve.accuracy,
            }))
        })
        .collect();
    let mut out = Vec::new();
    let mut skipped = 0;
    let mut notes = Vec::new();
    for c in curves {
        match c? {
            Some(c) => out.push(c),
            None => skipped += 1,
        }
    }
    if skipped > 0 {
        notes.push(format!(
            "Figure 3: {skipped} of {} (detector, demos, seed) runs skipped: their drawn demos hold no successful fragment of the action.",
            jobs.len()
        ));
    }
    cache::store(&path, &key, &(&out, &notes))?;
    cx.notes.extend(notes);
    cx.done("figure 3", t0, false, &format!("{} curves", out.len()));
    Ok(out)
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

/// A recovery row: the executions `r` with recovery `policy`, beside the completions of the same
/// executions without it (the Table 1 or Table 3 row).
fn recovery_row(
    approach: String,
    request: RequestType,
    task: &str,
    policy: &Recovery,
    completed_without_recovery: u64,
    r: &RowResult,
) -> RecoveryRow {
    RecoveryRow {
        approach,
        request,
        task: task.to_string(),
        policy: policy.to_string(),
        executions: r.row.executions,
        completed_without_recovery,
        completed_with_recovery: r.task_completed,
        recovery_attempts: r.recovery_attempts,
        successful_recoveries: r.successful_recoveries,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planguard_eval::Judgement;
    use planguard_plan::{CheckRecord, StopReason};

    fn check(action: &str, i: usize, verdict: bool, truth: Option<&str>) -> CheckRecord {
        CheckRecord {
            action: action.into(),
            index: i,
            attempt: 0,
            kind: [
                ActionKind::Move,
                ActionKind::Pick,
                ActionKind::Transport,
                ActionKind::Place,
            ][i],
            verdict,
            probability: if verdict { 0.9 } else { 0.1 },
            truth_success: truth.is_none(),
            truth_reason: truth.map(str::to_string),
            judgement: Judgement::classify(verdict, truth.is_none()),
            online: false,
            time: 10.0 * (i + 1) as f64,
            physical_failure_at: None,
            steps: (500 * i, 500 * (i + 1)),
        }
    }

    fn trace(run: usize, checks: Vec<CheckRecord>, completed: bool) -> ExecutionTrace {
        ExecutionTrace {
            run,
            seed: 100 + run as u64,
            physical_failures: checks.iter().filter(|c| !c.truth_success).count() as u32,
            checks,
            stop: if completed {
                StopReason::Completed
            } else {
                StopReason::DetectedFailure
            },
            task_completed: completed,
            retries: 0,
            successful_retries: 0,
            sim_seconds: 40.0,
            monitored_seconds: 0.0,
            invalid: None,
        }
    }

    fn traces() -> Vec<ExecutionTrace> {
        let ok = |a, i| check(a, i, true, None);
        vec![
            // slipped in transport, missed by the detector (FN), stopped later
            trace(
                0,
                vec![
                    ok("move", 0),
                    ok("pick", 1),
                    check("transport", 2, true, Some("slipped")),
                    check("place", 3, false, Some("not_held")),
                ],
                false,
            ),
            // missed grasp, caught (TN)
            trace(
                1,
                vec![ok("move", 0), check("pick", 1, false, Some("missed"))],
                false,
            ),
            // slipped again, caught
            trace(
                2,
                vec![
                    ok("move", 0),
                    ok("pick", 1),
                    check("transport", 2, false, Some("slipped")),
                ],
                false,
            ),
            // completed
            trace(
                3,
                vec![
                    ok("move", 0),
                    ok("pick", 1),
                    ok("transport", 2),
                    ok("place", 3),
                ],
                true,
            ),
        ]
    }

    #[test]
    fn typical_executions_are_per_first_failure_reason_most_frequent_first_then_a_success() {
        let t = traces();
        let (picks, note) = typical_executions(&t, 1);
        let idx: Vec<usize> = picks.iter().map(|p| p.0).collect();
        assert_eq!(idx, vec![0, 1, 3], "{picks:?}");
        assert!(picks[0].1.contains("`slipped`") && picks[0].1.contains("2 of 4"));
        assert!(picks[0].1.contains("FN"), "{}", picks[0].1);
        assert!(picks[1].1.contains("`missed`") && picks[1].1.contains("TN"));
        assert!(picks[2].1.starts_with("success"));
        assert_eq!(note, None);
        let (picks, _) = typical_executions(&t, 2);
        let idx: Vec<usize> = picks.iter().map(|p| p.0).collect();
        assert_eq!(idx, vec![0, 2, 1, 3]);
        // Without any success: the note says so.
        let (picks, note) = typical_executions(&t[..3], 1);
        assert_eq!(picks.len(), 2);
        assert!(note.unwrap().contains("no success map"));
    }

    #[test]
    fn probability_traces_show_a_failure_and_a_completed_execution() {
        let t = traces();
        let p = probability_traces("Row", &t, &[], 0.02, 0.5, false);
        assert_eq!(p.len(), 2);
        assert!(p[0].failed && p[0].title.starts_with("Row, execution 0"));
        // The failed execution with the most checks, not merely the first.
        let q = probability_traces("Row", &t[1..], &[], 0.02, 0.5, false);
        assert!(
            q[0].failed && q[0].title.contains("execution 2"),
            "{}",
            q[0].title
        );
        assert!(!p[1].failed && p[1].title.contains(COMPLETED));
        assert_eq!(p[1].times, vec![10.0, 20.0, 30.0, 40.0]);
        assert_eq!(p[1].segments.len(), 4);
        assert_eq!(p[1].segments[1].start, 10.0);
        // End checks only: the titles say so.
        let c = probability_traces("Row", &t, &[], 0.02, 0.5, true);
        assert!(c[1].title.contains("execution 3") && c[1].title.contains(COMPLETED));
        assert!(
            c[1].title.contains("end-of-action checks only"),
            "{}",
            c[1].title
        );
        // Nothing completed, nothing without a true failure: the failed one only.
        let f = probability_traces("Row", &t[..3], &[], 0.02, 0.5, false);
        assert_eq!(f.len(), 1);
        assert!(f[0].failed);
        // Online checks are merged in time order (the alarm, an online check record, once).
        let mut t2 = traces();
        t2[0].checks[3].online = true;
        t2[0].checks[3].time = 35.0;
        let on = vec![vec![[5.0, 0.8], [33.0, 0.4], [35.0, 0.1]]];
        let p = probability_traces("Row", &t2, &on, 0.02, 0.5, false);
        assert_eq!(p[0].times, vec![5.0, 10.0, 20.0, 30.0, 33.0, 35.0]);
        assert_eq!(p[0].probability[4], 0.4);
        assert_eq!(
            p[0].segments.len(),
            4,
            "the alarmed action is a segment too"
        );
        assert_eq!(p[0].segments[3].judged_success, Some(false));
    }
}
