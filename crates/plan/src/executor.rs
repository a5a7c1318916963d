//! The executor of a failure-aware plan (paper, sections 3.1 and 4.2): the actions run in order
//! with their controllers; after each action the Detector of its kind judges the end-stage
//! window of the action's *sensor* states, and on "failure" the execution stops.
//!
//! The supervisor's ground truth (the simulator's [`ActionRecord`]) is recorded beside every
//! verdict, for scoring only: the decision to go on, stop or retry is taken from the verdict
//! alone. Every check becomes a [`Judgement`] with the paper's meanings (TN = a failure
//! correctly detected), and all executions together give the paper's [`TableRow`].
//!
//! Beyond the paper:
//! - **Recovery** ([`Recovery::Retry`]): a detected failure of a retryable action (by default
//!   all four kinds) is re-attempted up to N times per action. A `move` or `pick` starts again
//!   with a fresh controller from the current state. A `transport` or `place` first finds the
//!   cube from the sensors (the fingers' opening; the head camera's estimate in the map frame
//!   by the localisation; see the `recovery` module): still in the hand, the action runs
//!   again; lying on a table top or the floor, the plan's own `move` and `pick` controllers
//!   fetch it from where it lies (on the floor with the torso lowered; for a place, coming
//!   back to the place's work pose) before the action runs again; not perceived, or out of
//!   the arm's reach, the execution stops
//!   with [`StopReason::NotPerceived`] or [`StopReason::OutOfReach`] (and with
//!   [`StopReason::CannotRecover`] when the plan's world has no object perception). Every decision is kept
//!   in [`ExecutionReport::recovery`].
//! - **Online monitoring** ([`Monitor::Online`]): every `period_s` during an action, the running
//!   action's Detector also judges the last `window_s` seconds of states; `online_confirm`
//!   consecutive failing checks raise an alarm, which ends the action at once (then stops the execution, or retries it). The delay from the physical
//!   failure (the supervisor's `lost_at` / `collision_at`) to the alarm and the false alarms per
//!   action-second are measured.
//!
//! For maps and debugging, [`ExecuteOptions::keep_records`] keeps each execution's simulator
//! record (true base and cube paths, the drawn scene) in [`ExecutionReport::records`]; keeping
//! them changes no verdict.
//!
//! Executions run in parallel over rayon's global pool; each depends only on
//! `(options.seed, run index)`, so results are the same bit for bit whatever the thread count.

use std::collections::BTreeMap;

use planguard_metrics::{ConfusionCounts, ErrorCount, Judgement, TableRow};
use planguard_sim::{
    episode_seed, run_draw_observed, ActionKind, ActionRecord, EpisodeConfig, EpisodeDraw,
    EpisodeRecord, RobotModel, Scenario, Task,
};
use rayon::prelude::*;

use crate::bundle::FailureAwarePlan;
use crate::checks::{loc_indices, ActionChecker};
use crate::controllers::Controllers;
use crate::error::{PlanError, Result};
use crate::monitor::OnlineWindow;
use crate::observer::PlanObserver;
use crate::options::{ExecuteOptions, Monitor, Recovery};
use crate::recovery;
use crate::trace::{ExecutionReport, ExecutionTrace, MonitoringStats, RecoveryNote, StopReason};

/// One execution's trace, monitoring figures, record (if kept) and online probabilities.
pub(crate) type One = (
    ExecutionTrace,
    MonitoringStats,
    Option<EpisodeRecord>,
    Vec<[f64; 2]>,
    Vec<RecoveryNote>,
);

/// The observer that judges one execution in `draw` (the plan's side of the run: checks,
/// recovery decisions, online monitoring).
pub(crate) fn observer<'a>(
    robot: &'a RobotModel,
    checker: &'a dyn ActionChecker,
    opts: &'a ExecuteOptions,
    cfg: &'a EpisodeConfig,
    draw: &'a EpisodeDraw,
    grip: std::rc::Rc<std::cell::Cell<f64>>,
) -> Result<PlanObserver<'a>> {
    Ok(PlanObserver {
        checker,
        opts,
        robot,
        draw,
        skills: &cfg.skills,
        queue: Default::default(),
        fetching: None,
        recovery_starts: Vec::new(),
        grip,
        notes: Vec::new(),
        camera: (cfg.world.head_camera && !cfg.world.object_perception).then(Vec::new),
        online: match opts.monitor {
            Monitor::End => None,
            Monitor::Online { period_s, window_s } => Some(OnlineWindow::new(
                period_s,
                window_s,
                cfg.world.control_hz,
                checker.window_len(),
                opts.online_confirm,
            )?),
        },
        checks: Vec::new(),
        attempts: BTreeMap::new(),
        goal_loc: checker.goal_features().then(loc_indices).transpose()?,
        alarm: None,
        stop: None,
        error: None,
        retries: 0,
        successful_retries: 0,
        recovering_since: None,
        monitored: 0.0,
        physical: 0,
        stats: MonitoringStats::default(),
        online_probability: Vec::new(),
    })
}

/// Runs execution `run` of `task`.
#[allow(clippy::too_many_arguments)]
fn execute_one(
    robot: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    controllers: &Controllers,
    checker: &dyn ActionChecker,
    opts: &ExecuteOptions,
    cfg: &EpisodeConfig,
    run: usize,
) -> Result<One> {
    let seed = episode_seed(opts.seed, run);
    let draw = scenario.draw(seed);
    let map = draw.clone();
    // The plan's controllers; a recovery pick from the floor runs the plan's pick with the torso
    // lowered (every other action, and every action without recovery, is untouched).
    let grip = std::rc::Rc::new(std::cell::Cell::new(1.0));
    let mut factory = recovery::RecoveryFactory {
        inner: controllers.factory(robot, seed, cfg.world.control_dt()),
        grip: grip.clone(),
    };
    let mut obs = observer(robot, checker, opts, cfg, &map, grip)?;
    let rec = run_draw_observed(robot, draw, task, cfg, &mut factory, &mut obs)
        .map_err(|e| PlanError::sim(format!("execution {run} (seed {seed})"), e))?;
    finish(obs, rec, task, opts, run, seed)
}

/// One execution's trace (and the rest of [`One`]) from its observer and its record.
pub(crate) fn finish(
    obs: PlanObserver<'_>,
    rec: EpisodeRecord,
    task: &Task,
    opts: &ExecuteOptions,
    run: usize,
    seed: u64,
) -> Result<One> {
    if let Some(e) = obs.error {
        return Err(e);
    }
    // The last attempt of each action index decides the truth of the task. A recovery pick
    // that truly picked the cube up stands in for the earlier move and pick of that cube
    // (their purpose, the cube in the hand, is achieved); other recovery actions only lead to
    // the re-attempt of the failed action, whose own truth counts.
    let is_recovery = |a: &ActionRecord| obs.recovery_starts.contains(&a.start_step);
    let mut last: BTreeMap<usize, bool> = BTreeMap::new();
    for a in &rec.actions {
        if !is_recovery(a) {
            last.insert(a.index, a.success);
        } else if a.kind == ActionKind::Pick && a.success {
            for o in rec.actions.iter().filter(|o| {
                o.index < a.index
                    && !is_recovery(o)
                    && matches!(o.kind, ActionKind::Move | ActionKind::Pick)
                    && o.targets.cube == a.targets.cube
            }) {
                last.insert(o.index, true);
            }
        }
    }
    let task_completed = rec.invalid.is_none()
        && last.len() == task.actions.len()
        && last.values().all(|s| *s)
        && obs.stop.is_none();
    let stop = if rec.invalid.is_some() {
        StopReason::Invalid
    } else {
        obs.stop.unwrap_or(StopReason::Completed)
    };
    let mut stats = obs.stats;
    stats.physical_failures = obs.physical as u64;
    stats.action_seconds = obs.monitored;
    Ok((
        ExecutionTrace {
            run,
            seed,
            checks: obs.checks,
            stop,
            task_completed,
            retries: obs.retries,
            successful_retries: obs.successful_retries,
            sim_seconds: rec.sim_seconds,
            monitored_seconds: obs.monitored,
            physical_failures: obs.physical,
            invalid: rec.invalid.clone(),
        },
        stats,
        opts.keep_records.then_some(rec),
        obs.online_probability,
        obs.notes,
    ))
}

/// Executes `task` `options.runs` times in worlds drawn from `scenario`, with `controllers`
/// acting and `checker` judging every action; `progress` is called once per finished execution.
pub fn execute(
    robot: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    controllers: &Controllers,
    checker: &dyn ActionChecker,
    options: &ExecuteOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<ExecutionReport> {
    options.validate()?;
    task.validate(scenario)
        .map_err(|e| PlanError::sim("checking the task against the scenario", e))?;
    controllers.check_task(task)?;
    let mut cfg = options.episode.clone();
    cfg.stop_on_failure = false;
    cfg.record_steps = true;
    // Recovery looks for a lost cube with the head camera even when the plan's state has no
    // object perception (the camera is there; the detectors just do not read it). Its own
    // noise stream leaves every other sensor, and so every execution without a failure,
    // exactly as without recovery.
    if options.recover != Recovery::None && !cfg.world.object_perception {
        cfg.world.head_camera = true;
    }
    let results: Vec<Result<One>> = (0..options.runs)
        .into_par_iter()
        .map(|run| {
            let r = execute_one(
                robot,
                scenario,
                task,
                controllers,
                checker,
                options,
                &cfg,
                run,
            );
            progress();
            r
        })
        .collect();
    gather(results, task, options, checker)
}

/// The report of `task`'s executions from each execution's result (in run order): the first
/// error, or every trace summarised into the paper's row.
pub(crate) fn gather(
    results: Vec<Result<One>>,
    task: &Task,
    options: &ExecuteOptions,
    checker: &dyn ActionChecker,
) -> Result<ExecutionReport> {
    let mut traces = Vec::with_capacity(results.len());
    let mut records = Vec::new();
    let mut online = Vec::new();
    let mut notes = Vec::new();
    let mut mon = MonitoringStats::default();
    if let Monitor::Online { period_s, window_s } = options.monitor {
        mon.period_s = period_s;
        mon.window_s = window_s;
    }
    for r in results {
        let (t, s, rec, p, n) = r?;
        records.extend(rec);
        online.push(p);
        notes.push(n);
        mon.physical_failures += s.physical_failures;
        mon.detected_failures += s.detected_failures;
        mon.delays_s.extend(s.delays_s);
        mon.false_alarms += s.false_alarms;
        mon.action_seconds += s.action_seconds;
        traces.push(t);
    }
    let mut report = summarise(task, options, checker, traces, mon);
    report.records = records;
    if matches!(options.recover, Recovery::Retry(_)) {
        report.recovery = notes;
    }
    if matches!(options.monitor, Monitor::Online { .. }) {
        report.online_probability = online;
    }
    Ok(report)
}

fn summarise(
    task: &Task,
    options: &ExecuteOptions,
    checker: &dyn ActionChecker,
    traces: Vec<ExecutionTrace>,
    mon: MonitoringStats,
) -> ExecutionReport {
    let plan_len = task.actions.len();
    let mut row = TableRow::default();
    let mut per_detector: BTreeMap<String, ConfusionCounts> = BTreeMap::new();
    for t in &traces {
        row.add_execution(&t.judgements(), plan_len);
        for c in &t.checks {
            per_detector
                .entry(checker.detector_name(c.kind))
                .or_default()
                .add(c.judgement);
        }
    }
    let names: Vec<(String, Judgement, Option<String>)> = traces
        .iter()
        .flat_map(|t| t.checks.iter())
        .map(|c| {
            (
                c.kind.label().to_string(),
                c.judgement,
                c.truth_reason.clone(),
            )
        })
        .collect();
    let errors = ErrorCount::tally(
        &task.name,
        names.iter().map(|(d, j, r)| (d.as_str(), *j, r.as_deref())),
    );
    ExecutionReport {
        task: task.name.clone(),
        plan_len,
        options: options.clone(),
        task_completed: traces.iter().filter(|t| t.task_completed).count() as u64,
        recovery_attempts: traces.iter().map(|t| t.retries as u64).sum(),
        successful_recoveries: traces.iter().map(|t| t.successful_retries as u64).sum(),
        recovery: Vec::new(),
        monitoring: matches!(options.monitor, Monitor::Online { .. }).then_some(mon),
        row,
        per_detector,
        errors,
        traces,
        records: Vec::new(),
        online_probability: Vec::new(),
    }
}

impl FailureAwarePlan {
    /// Executes the plan's own task in worlds drawn from `scenario`.
    pub fn execute(
        &self,
        robot: &RobotModel,
        scenario: &Scenario,
        options: &ExecuteOptions,
    ) -> Result<ExecutionReport> {
        self.execute_task(robot, scenario, self.task(), options, &|| {})
    }

    /// Executes `task` (which must only use the plan's action kinds) with progress.
    pub fn execute_task(
        &self,
        robot: &RobotModel,
        scenario: &Scenario,
        task: &Task,
        options: &ExecuteOptions,
        progress: &(dyn Fn() + Sync),
    ) -> Result<ExecutionReport> {
        self.check_task(task)?;
        if options.episode.world.object_perception != self.manifest().object_perception {
            return Err(PlanError::FeatureLayout {
                context: "execute".into(),
                message: format!(
                    "the plan's detectors read object perception = {}, the world is set to {}",
                    self.manifest().object_perception,
                    options.episode.world.object_perception
                ),
            });
        }
        // Online windows must span what the monitors were trained on.
        let mut opts = options.clone();
        if let (Monitor::Online { window_s, .. }, Some(w)) =
            (&mut opts.monitor, self.manifest().monitor_window_s)
        {
            *window_s = w;
        }
        execute(
            robot,
            scenario,
            task,
            self.controllers(),
            self.detectors(),
            &opts,
            progress,
        )
    }
}
