//! One table row: its executions run (or reused from `DIR/rows/<id>.json`), its maps and
//! probability traces, and the summaries made from its traces.

use super::{Ctx, RowResult, StageStart};
use crate::cache;
use crate::error::stage;
use crate::error::Result;
use planguard_eval::{
    ActionInterval, FirstFailure, MapFigure, ProbabilityTrace, RecoveryRow, RequestType,
    StageTiming, TableRow,
};
use planguard_plan::{
    execute, judge_recorded, record_executions, ActionChecker, CheckRecord, Controllers,
    ExecuteOptions, ExecutionTrace, Monitor, Recovery,
};
use planguard_sim::{EpisodeRecord, Scenario, Task};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

/// Executions simulated once and judged by every row that runs them
/// ([`planguard_plan::judge_recorded`]), by [`shared_key`].
pub(super) type SharedExecutions = BTreeMap<String, SharedGroup>;

/// One scene's shared executions: their provenance stage (`simulate SCENE TASK (seed S)`,
/// entered at the group's first row, cached or not, so a rerun lists the same stages), and
/// their records once a row that is not cached needed them.
pub(super) struct SharedGroup {
    stage: usize,
    records: Option<Arc<Vec<EpisodeRecord>>>,
}

/// The part of a record [`judge_recorded`] reads when the row keeps no records: the states (the
/// checks' windows) and the outcomes; the commands, times and ground-truth paths are dropped.
fn judged_part(mut r: EpisodeRecord) -> EpisodeRecord {
    r.time = Vec::new();
    r.commands = Vec::new();
    r.action_index = Vec::new();
    r.truth_base = Vec::new();
    r.truth_cubes = Vec::new();
    r.truth_held = Vec::new();
    r
}

/// What makes two rows' executions the same: the scenario, the task, the controllers and the
/// options (whether records are kept aside). Rows with the same key differ only in their
/// checker, which cannot change the executions before they stop.
fn shared_key(
    scenario: &(PathBuf, Scenario),
    task: &Task,
    controllers: &Controllers,
    opts: &ExecuteOptions,
) -> String {
    let controllers = match controllers {
        Controllers::Scripted(p) => serde_json::json!({ "scripted": p }),
        Controllers::Learned(c) => serde_json::json!({ "learned": &**c }),
    };
    serde_json::json!({
        "scenario": scenario.0, "name": scenario.1.name, "task": task,
        "controllers": controllers, "options": opts.clone().keep_records(false),
    })
    .to_string()
}

impl Ctx<'_> {
    /// Runs (or reuses) one row: `runs` executions of `task` in `scenario`. Rows without
    /// recovery or online monitoring judge executions simulated once for every row of the same
    /// scenario, task, controllers and options ([`SharedExecutions`]); the results are the ones
    /// a live run gives, bit for bit.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn row(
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
        self.row_with(
            id,
            scenario,
            task,
            controllers,
            checker,
            opts,
            experiment,
            maps,
            true,
        )
    }

    /// [`Ctx::row`], always live unless `may_share` (a row whose executions no other row runs
    /// is better live: a row that stops early costs less than shared executions, which never
    /// stop).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn row_with(
        &mut self,
        id: &str,
        scenario: &(PathBuf, Scenario),
        task: &Task,
        controllers: &Controllers,
        checker: &dyn ActionChecker,
        opts: ExecuteOptions,
        experiment: &str,
        maps: bool,
        may_share: bool,
    ) -> Result<RowResult> {
        // Only rows whose checks cannot change the executions share them; a row with maps
        // keeps its records, which the shared executions do not keep whole.
        let share =
            may_share && opts.recover == Recovery::None && opts.monitor == Monitor::End && !maps;
        let mut t0 = StageStart::now();
        let group = share.then(|| self.shared_group(scenario, task, controllers, &opts));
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
        let rep = if let Some(group) = group {
            let records = self.shared_executions(&group, scenario, task, controllers, &opts)?;
            // The simulation was a stage of its own: this row's time is its judging.
            t0 = StageStart::now();
            judge_recorded(&self.robot, task, checker, &opts, &records)
        } else {
            execute(
                &self.robot,
                &scenario.1,
                task,
                controllers,
                checker,
                &opts,
                &|| {},
            )
        }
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
    /// The key of the shared executions of rows with these scenario, task, controllers and
    /// options; their stage is entered (as cached, until simulated) at the first such row.
    fn shared_group(
        &mut self,
        scenario: &(PathBuf, Scenario),
        task: &Task,
        controllers: &Controllers,
        opts: &ExecuteOptions,
    ) -> String {
        let key = shared_key(scenario, task, controllers, opts);
        if !self.shared.contains_key(&key) {
            self.stages.push(StageTiming {
                name: format!(
                    "simulate {} {} (seed {})",
                    scenario.1.name, task.name, opts.seed
                ),
                wall_seconds: 0.0,
                cached: true,
                cpu_seconds: Some(0.0),
            });
            let stage = self.stages.len() - 1;
            self.shared.insert(
                key.clone(),
                SharedGroup {
                    stage,
                    records: None,
                },
            );
        }
        key
    }

    /// The shared executions of `group` ([`Ctx::shared_group`]), simulated on the first call
    /// with nothing stopping them, and kept for the group's other rows with only what judging
    /// reads (the states and the outcomes: about a third of a record's memory; so a row that
    /// keeps its records runs live).
    fn shared_executions(
        &mut self,
        group: &str,
        scenario: &(PathBuf, Scenario),
        task: &Task,
        controllers: &Controllers,
        opts: &ExecuteOptions,
    ) -> Result<Arc<Vec<EpisodeRecord>>> {
        let Some(g) = self.shared.get(group) else {
            return Err(crate::error::ExperimentError::Stage {
                stage: format!("run {}", scenario.1.name),
                message: "shared executions asked for before their group was entered".into(),
            });
        };
        if let Some(r) = &g.records {
            return Ok(r.clone());
        }
        let index = g.stage;
        let t0 = StageStart::now();
        let name = self.stages[index].name.clone();
        self.say(&format!("[{name}] {} executions ...", opts.runs));
        let records = record_executions(&self.robot, &scenario.1, task, controllers, opts, &|| {})
            .map_err(stage(name.clone()))?;
        let records: Vec<EpisodeRecord> = records.into_iter().map(judged_part).collect();
        let records = Arc::new(records);
        if let Some(g) = self.shared.get_mut(group) {
            g.records = Some(records.clone());
        }
        let s = t0.elapsed().as_secs_f64();
        self.stages[index] = StageTiming {
            name: name.clone(),
            wall_seconds: s,
            cached: false,
            cpu_seconds: t0.cpu_seconds(),
        };
        self.say(&format!(
            "[{name}] {} executions, judged by every row of this scene, task and seed, in {s:.1} s",
            records.len()
        ));
        Ok(records)
    }

    /// Drops the shared executions (their memory) once every row that judges them has run; a
    /// later row with the same key would simulate them again, with the same results.
    pub(super) fn forget_shared_executions(&mut self) {
        self.shared.clear();
    }

    /// Draws the maps of a row's typical executions into `DIR/maps/<id>-<k>.svg`; returns the
    /// figures and, when no execution could serve as the success map, a note saying so.
    pub(super) fn draw_maps(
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

/// Executions drawn per failure reason in a row's maps.
pub(super) const MAPS_PER_REASON: usize = 2;

/// The executions a row's maps show: per supervisor failure reason of the executions' first
/// true failure (most frequent reason first), the first `per_reason` executions; then one
/// execution that completed the task (else one with no true failure, stopped by a false
/// alarm). Returns (trace index, what it shows) and a note when no success could be shown.
pub(super) fn typical_executions(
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

/// The first check of `t` whose action truly failed, with the supervisor's reason (`unknown`
/// when it gave none).
pub(super) fn first_true_failure(t: &ExecutionTrace) -> Option<(&CheckRecord, String)> {
    let c = t.checks.iter().find(|c| !c.truth_success)?;
    Some((
        c,
        c.truth_reason.clone().unwrap_or_else(|| "unknown".into()),
    ))
}

/// The first truly failed action of each execution that did not complete its task, counted by
/// action and reason, most frequent first (ties by action, then reason). An execution that
/// failed no check (its physics became invalid, or it stopped early) counts under `(end)`.
pub(super) fn first_failures(traces: &[ExecutionTrace]) -> Vec<FirstFailure> {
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

pub(super) fn row_summary(r: &TableRow) -> String {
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
pub(super) const COMPLETED: &str = "task completed";

/// Probability traces of the execution with a true failure that has the most checks and of the
/// first completed one
/// (else one without a true failure, stopped by a false alarm): online checks plus the end
/// checks, in time order. `online[i]`: every online check of `traces[i]` (`[time,
/// probability]`; empty or missing without online monitoring). `end_only`: the row has no
/// online checks (the titles say so).
pub(super) fn probability_traces(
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

/// A recovery row: the executions `r` with recovery `policy`, beside the completions of the same
/// executions without it (the Table 1 or Table 3 row).
pub(super) fn recovery_row(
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
    use planguard_sim::ActionKind;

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

    #[test]
    fn rows_share_executions_only_when_everything_but_the_checker_is_the_same() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
        let load = |p: &str| {
            let path = root.join(p);
            (path.clone(), Scenario::load(&path).unwrap())
        };
        let (ser, ver) = (load("scenarios/ser.toml"), load("scenarios/ver.toml"));
        let task = Task::load_for(root.join("tasks/pick_place.toml"), &ser.1).unwrap();
        let scripted = Controllers::Scripted(planguard_sim::SkillParams::default());
        let mut firmer = planguard_sim::SkillParams::default();
        firmer.grip_force *= 2.0;
        let firmer = Controllers::Scripted(firmer);
        let opts = ExecuteOptions::default().runs(3).seed(7);
        let key = shared_key(&ser, &task, &scripted, &opts);
        // Keeping the records aside changes nothing in the executions.
        assert_eq!(
            key,
            shared_key(&ser, &task, &scripted, &opts.clone().keep_records(true))
        );
        for other in [
            shared_key(&ver, &task, &scripted, &opts),
            shared_key(&ser, &task, &firmer, &opts),
            shared_key(&ser, &task, &scripted, &opts.clone().seed(8)),
            shared_key(&ser, &task, &scripted, &opts.clone().runs(4)),
        ] {
            assert_ne!(key, other);
        }
    }
}
