//! The observer the simulator's runner calls at every step of an execution: it runs the plan's
//! checks at the end of (and, online, during) each action, decides on recovery and records the
//! trace.

use std::collections::BTreeMap;

use planguard_metrics::Judgement;
use planguard_sim::{
    ActionKind, ActionRecord, ActionTargets, AfterAction, EpisodeDraw, EpisodeObserver,
    EpisodeRecord, FeatureLayout, RobotModel, SkillParams, StepDecision, StepView,
};

use crate::checks::{end_window, with_goal_features, ActionChecker};
use crate::error::PlanError;
use crate::monitor::OnlineWindow;
use crate::options::{ExecuteOptions, Monitor, Recovery, MAX_GRIP_FACTOR};
use crate::recovery;
use crate::recovery::{fmt3, plan_recovery, refresh_pick, regrasp_targets, RecoveryPlan};
use crate::trace::{CheckRecord, MonitoringStats, RecoveryDecision, RecoveryNote, StopReason};

/// The states of an action for its end check: its recorded steps, or (if it recorded none) the
/// last state before it.
fn action_states<'a>(outcome: &ActionRecord, record: &'a EpisodeRecord) -> &'a [Vec<f64>] {
    let end = outcome.end_step.min(record.states.len());
    let start = outcome.start_step.min(end);
    if end > start {
        &record.states[start..end]
    } else if end > 0 {
        &record.states[end - 1..end]
    } else {
        &[]
    }
}

pub(crate) struct PlanObserver<'a> {
    pub(crate) checker: &'a dyn ActionChecker,
    pub(crate) opts: &'a ExecuteOptions,
    pub(crate) robot: &'a RobotModel,
    pub(crate) draw: &'a EpisodeDraw,
    pub(crate) skills: &'a SkillParams,
    /// Recovery actions the runner still has to run (the front one is running), mirrored.
    pub(crate) queue: std::collections::VecDeque<ActionTargets>,
    /// The task action being recovered by fetching the cube.
    pub(crate) fetching: Option<ActionTargets>,
    /// Start steps of the recovery actions' outcomes (not task actions).
    pub(crate) recovery_starts: Vec<usize>,
    /// The grip-force factor the factory applies from now on.
    pub(crate) grip: std::rc::Rc<std::cell::Cell<f64>>,
    pub(crate) notes: Vec<RecoveryNote>,
    /// The head camera's cube estimate at every recorded step, when recovery reads the camera
    /// outside the plan's state (a plan without the object_perception group).
    pub(crate) camera: Option<Vec<[f64; 5]>>,
    /// With [`Monitor::Online`]: the running action's online window.
    pub(crate) online: Option<OnlineWindow>,
    pub(crate) checks: Vec<CheckRecord>,
    pub(crate) attempts: BTreeMap<usize, u32>,
    /// With a checker that reads the goal features: the localisation's indices in the state.
    pub(crate) goal_loc: Option<[usize; 3]>,
    pub(crate) alarm: Option<(f64, f64)>,
    pub(crate) stop: Option<StopReason>,
    pub(crate) error: Option<PlanError>,
    pub(crate) retries: u32,
    pub(crate) successful_retries: u32,
    /// When the first detected failure ended (s), once recovery has begun.
    pub(crate) recovering_since: Option<f64>,
    pub(crate) monitored: f64,
    pub(crate) physical: u32,
    pub(crate) stats: MonitoringStats,
    pub(crate) online_probability: Vec<[f64; 2]>,
}

impl PlanObserver<'_> {
    /// Adds the step's row to the online window and runs the due check; `Some((time, p))`
    /// when it completes an alarm.
    fn online_check(&mut self, view: &StepView, row: &[f32]) -> Option<(f64, f64)> {
        let online = self.online.as_mut()?;
        let w = match online.push(row) {
            Ok(Some(w)) => w,
            Ok(None) => return None,
            Err(e) => {
                self.error = Some(e);
                return None;
            }
        };
        if let Some(kinds) = &self.opts.online_kinds {
            if !kinds.contains(&view.targets.kind) {
                return None;
            }
        }
        match self.checker.check_online(view.targets.kind, &w) {
            Ok(v) => {
                if let Some(v) = &v {
                    self.online_probability.push([view.time, v.probability]);
                }
                let p = v.as_ref().map_or(f64::NAN, |v| v.probability);
                online.record(v.as_ref()).then_some((view.time, p))
            }
            Err(e) => {
                self.error = Some(e);
                None
            }
        }
    }
}

impl PlanObserver<'_> {
    /// Multiplies the grip-force factor by [`ExecuteOptions::recovery_grip`] (at most
    /// [`MAX_GRIP_FACTOR`]): every further re-grasp squeezes harder than the one that lost the
    /// cube, up to the fingers' 60 N ([`crate::recovery`] caps the force).
    fn squeeze_harder(&mut self) {
        let k = (self.grip.get() * self.opts.recovery_grip).min(MAX_GRIP_FACTOR);
        self.grip.set(k);
    }

    /// Recovery after a detected failure of `outcome` (attempt `attempt` of its index, a
    /// recovery action if `is_recovery`), with at most `n` attempts.
    fn recover(
        &mut self,
        outcome: &ActionRecord,
        record: &EpisodeRecord,
        attempt: u32,
        n: u32,
        is_recovery: bool,
    ) -> AfterAction {
        // What is being recovered: the task action whose cube is being fetched, or this one.
        let target = match (&self.fetching, is_recovery) {
            (Some(t), true) => t.clone(),
            _ => outcome.targets.clone(),
        };
        if !is_recovery {
            self.fetching = None;
        }
        let note = |s: &mut Self, attempt: u32, decision: RecoveryDecision, detail: String| {
            s.notes.push(RecoveryNote {
                index: outcome.index,
                action: outcome.name.clone(),
                attempt,
                decision,
                detail,
            })
        };
        if !self.opts.retryable.contains(&target.kind) {
            self.stop = Some(StopReason::CannotRecover);
            return AfterAction::StopEpisode;
        }
        // Stops the execution: the decision noted, the recovery queue dropped.
        let give_up =
            |s: &mut Self, decision: RecoveryDecision, stop: StopReason, detail: String| {
                note(s, attempt, decision, detail);
                s.stop = Some(stop);
                s.queue.clear();
                AfterAction::StopEpisode
            };
        let since = *self.recovering_since.get_or_insert(outcome.end_time);
        if let Some(limit) = self.opts.recovery_time_limit {
            let spent = outcome.end_time - since;
            if spent > limit {
                return give_up(
                    self,
                    RecoveryDecision::TimeUp,
                    StopReason::RecoveryTimeUp,
                    format!("{spent:.1} s since the first detected failure (limit {limit} s)"),
                );
            }
        }
        if attempt >= n {
            return give_up(
                self,
                RecoveryDecision::Exhausted,
                StopReason::RetriesExhausted,
                format!("{attempt} of {n} attempts used"),
            );
        }
        let next = attempt + 1;
        if matches!(target.kind, ActionKind::Move | ActionKind::Pick) {
            if target.kind == ActionKind::Pick {
                // The cube slipped or was missed: the next grasps squeeze harder.
                self.squeeze_harder();
            }
            self.attempts.insert(outcome.index, next);
            self.retries += 1;
            if target.kind == ActionKind::Pick && !is_recovery {
                let (rows, names) = self.recovery_view(outcome, record);
                if let Some((aimed, seen)) = regrasp_targets(&target, &rows, &names) {
                    note(
                        self,
                        next,
                        RecoveryDecision::Retry,
                        format!(
                            "`{}` again, at the cube seen at rest at {} ({} samples)",
                            target.name,
                            fmt3(seen.pos),
                            seen.samples
                        ),
                    );
                    return AfterAction::RetryWith(aimed);
                }
            }
            note(
                self,
                next,
                RecoveryDecision::Retry,
                format!("`{}` again from here", target.name),
            );
            return AfterAction::Retry;
        }
        self.replan(target, outcome, record, attempt, is_recovery, true)
    }

    /// After the search for a lost cube ([`recovery::SEARCH`]): decides again from what the
    /// camera saw during it, without another search.
    fn after_search(&mut self, outcome: &ActionRecord, record: &EpisodeRecord) -> AfterAction {
        let Some(target) = self.fetching.clone() else {
            return AfterAction::Continue;
        };
        let attempt = *self.attempts.get(&outcome.index).unwrap_or(&0);
        self.replan(target, outcome, record, attempt, true, false)
    }

    /// Decides from `outcome`'s sensor rows how to recover `target` ([`plan_recovery`], with
    /// or without a search), and carries the decision out.
    fn replan(
        &mut self,
        target: ActionTargets,
        outcome: &ActionRecord,
        record: &EpisodeRecord,
        attempt: u32,
        is_recovery: bool,
        may_search: bool,
    ) -> AfterAction {
        let (rows, names) = self.recovery_view(outcome, record);
        let plan = plan_recovery(
            &target,
            &rows,
            &names,
            self.draw,
            self.robot,
            self.skills,
            may_search,
        );
        self.follow(plan, target, outcome, attempt, is_recovery)
    }

    /// Notes a recovery decision about `outcome`'s action.
    fn note(
        &mut self,
        outcome: &ActionRecord,
        attempt: u32,
        decision: RecoveryDecision,
        detail: String,
    ) {
        self.notes.push(RecoveryNote {
            index: outcome.index,
            action: outcome.name.clone(),
            attempt,
            decision,
            detail,
        });
    }

    /// Carries out recovery plan `plan` for `target` after `outcome` (attempt `attempt`).
    fn follow(
        &mut self,
        plan: RecoveryPlan,
        target: ActionTargets,
        outcome: &ActionRecord,
        attempt: u32,
        is_recovery: bool,
    ) -> AfterAction {
        let next = attempt + 1;
        self.queue.clear();
        let stop = |s: &mut Self, decision: RecoveryDecision, reason: StopReason, why: String| {
            s.note(outcome, attempt, decision, why);
            s.stop = Some(reason);
            AfterAction::StopEpisode
        };
        match plan {
            RecoveryPlan::Again => {
                self.attempts.insert(outcome.index, next);
                self.retries += 1;
                self.note(
                    outcome,
                    next,
                    RecoveryDecision::Again,
                    format!("the cube is still in the hand: `{}` again", target.name),
                );
                if is_recovery {
                    // A recovery action failed with the cube in the hand (e.g. a return
                    // move): the task action itself runs next.
                    self.fetching = None;
                    AfterAction::Recover(Vec::new())
                } else {
                    AfterAction::Retry
                }
            }
            RecoveryPlan::Fetch(actions, detail) => {
                self.attempts.insert(outcome.index, next);
                self.retries += 1;
                self.note(outcome, next, RecoveryDecision::Fetch, detail);
                self.squeeze_harder();
                self.fetching = Some(target);
                self.queue = actions.iter().cloned().collect();
                AfterAction::Recover(actions)
            }
            RecoveryPlan::Search(actions, detail) => {
                // A look, not an attempt: the fetch it leads to is the attempt.
                self.note(outcome, attempt, RecoveryDecision::Search, detail);
                self.fetching = Some(target);
                self.queue = actions.iter().cloned().collect();
                AfterAction::Recover(actions)
            }
            RecoveryPlan::Impossible(why) => stop(
                self,
                RecoveryDecision::CannotRecover,
                StopReason::CannotRecover,
                why,
            ),
            RecoveryPlan::NotPerceived(why) => stop(
                self,
                RecoveryDecision::NotPerceived,
                StopReason::NotPerceived,
                why,
            ),
            RecoveryPlan::OutOfReach(why) => stop(
                self,
                RecoveryDecision::OutOfReach,
                StopReason::OutOfReach,
                why,
            ),
        }
    }
}

impl EpisodeObserver for PlanObserver<'_> {
    fn on_step(&mut self, view: &StepView) -> StepDecision {
        if let Some(c) = &mut self.camera {
            // One entry per recorded step (`view.step` is the step's index in the record).
            c.resize(view.step, [0.0; 5]);
            c.push(view.observation.perception.unwrap_or([0.0; 5]));
        }
        if self.error.is_some() {
            return StepDecision::StopEpisode;
        }
        if self.online.is_some() && view.targets.name != recovery::SEARCH {
            let mut row: Vec<f32> = view.state.iter().map(|v| *v as f32).collect();
            if let Some(loc) = self.goal_loc {
                let g = view.targets.goal_features(loc.map(|i| view.state[i]));
                row.extend(g.iter().map(|v| *v as f32));
            }
            if let Some(alarm) = self.online_check(view, &row) {
                self.alarm = Some(alarm);
                return StepDecision::EndAction;
            }
        }
        StepDecision::Continue
    }

    fn on_action_end(&mut self, outcome: &ActionRecord, record: &EpisodeRecord) -> AfterAction {
        if let Some(o) = &mut self.online {
            o.reset();
        }
        let attempt = *self.attempts.get(&outcome.index).unwrap_or(&0);
        let is_recovery = self.queue.pop_front().is_some();
        if is_recovery {
            self.recovery_starts.push(outcome.start_step);
            if outcome.name == recovery::SEARCH {
                // A look, not a plan action: nothing for a detector to judge.
                return self.after_search(outcome, record);
            }
        } else if attempt > 0 && outcome.success {
            self.successful_retries += 1;
        }
        let physical_at = match (outcome.lost_at, outcome.collision_at) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        if physical_at.is_some() {
            self.physical += 1;
        }
        let online = matches!(self.opts.monitor, Monitor::Online { .. });
        if online {
            self.monitored += (outcome.end_time - outcome.start_time).max(0.0);
        }
        let (verdict, probability, truth_success, is_online, time) =
            if let Some((t, p)) = self.alarm.take() {
                // An alarm: true if a physical failure had happened by now, else a false alarm.
                let failed = physical_at.is_some_and(|f| f <= t + 1e-9);
                if failed {
                    self.stats.detected_failures += 1;
                    self.stats
                        .delays_s
                        .push(t - physical_at.expect("checked above"));
                } else {
                    self.stats.false_alarms += 1;
                }
                (false, p, !failed, true, t)
            } else {
                let states = action_states(outcome, record);
                if states.is_empty() {
                    self.error = Some(PlanError::Stage {
                        stage: "execute".into(),
                        message: format!("action `{}` ended before any state", outcome.name),
                    });
                    return AfterAction::StopEpisode;
                }
                let v = if self.checker.goal_features() {
                    with_goal_features(states, &outcome.targets)
                        .and_then(|rows| end_window(&rows, self.checker.window_len()))
                } else {
                    end_window(states, self.checker.window_len())
                }
                .and_then(|w| self.checker.check(outcome.kind, &w));
                match v {
                    Ok(v) => (
                        v.success,
                        v.probability,
                        outcome.success,
                        false,
                        outcome.end_time,
                    ),
                    Err(e) => {
                        self.error = Some(e);
                        return AfterAction::StopEpisode;
                    }
                }
            };
        let truth_reason = if truth_success {
            None
        } else {
            outcome.reason.map(|r| r.label().to_string()).or_else(|| {
                Some(if physical_at.is_some() {
                    "physical".to_string()
                } else {
                    "unknown".to_string()
                })
            })
        };
        self.checks.push(CheckRecord {
            action: outcome.name.clone(),
            index: outcome.index,
            attempt,
            kind: outcome.kind,
            verdict,
            probability,
            truth_success,
            truth_reason,
            judgement: Judgement::classify(verdict, truth_success),
            online: is_online,
            time,
            physical_failure_at: physical_at,
            steps: (outcome.start_step, outcome.end_step),
        });
        if verdict {
            if !is_recovery {
                self.fetching = None;
                return AfterAction::Continue;
            }
            if self.queue.is_empty() {
                return AfterAction::Continue;
            }
            // Closer to the cube after a recovery move: the camera's estimate is refreshed.
            let mut rest: Vec<ActionTargets> = self.queue.iter().cloned().collect();
            let (rows, names) = self.recovery_view(outcome, record);
            refresh_pick(&mut rest, &rows, &names);
            self.queue = rest.iter().cloned().collect();
            return AfterAction::Recover(rest);
        }
        match self.opts.recover {
            Recovery::None => {
                self.stop = Some(StopReason::DetectedFailure);
                AfterAction::StopEpisode
            }
            Recovery::Retry(n) => self.recover(outcome, record, attempt, n, is_recovery),
        }
    }
}

impl PlanObserver<'_> {
    /// The action's sensor rows and feature names as recovery reads them: the recorded states,
    /// plus the head camera's estimate when it was read outside the state.
    fn recovery_view(
        &self,
        outcome: &ActionRecord,
        record: &EpisodeRecord,
    ) -> (Vec<Vec<f64>>, Vec<String>) {
        let rows = action_states(outcome, record);
        let Some(cam) = &self.camera else {
            return (rows.to_vec(), record.feature_names.clone());
        };
        let end = outcome.end_step.min(record.states.len());
        let start = end - rows.len();
        let rows = rows
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let mut r = r.clone();
                r.extend_from_slice(&cam.get(start + k).copied().unwrap_or([0.0; 5]));
                r
            })
            .collect();
        let mut names = record.feature_names.clone();
        let all = FeatureLayout::new(true).names();
        names.extend(all[FeatureLayout::new(false).len()..].iter().cloned());
        (rows, names)
    }
}
