//! The executor of a failure-aware plan (paper, sections 3.1 and 4.2): the actions run in order
//! with their controllers; after each action the Detector of its kind judges the end-stage
//! window of the action's *sensor* states, and on "failure" the execution stops.
//!
//! The supervisor's ground truth (the simulator's [`ActionOutcome`]) is recorded beside every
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
use std::sync::Arc;

use planguard_eval::{ConfusionCounts, ErrorCount, IntervalPostcondition, Judgement, TableRow};
use planguard_nn::{stage_window, Detector, Sequence, Stage, Verdict, Window};
use planguard_sim::{
    episode_seed, run_draw_observed, ActionKind, ActionOutcome, ActionTargets, AfterAction,
    ControllerFactory, EpisodeConfig, EpisodeDraw, EpisodeObserver, EpisodeRecord, FeatureLayout,
    RobotModel, Scenario, ScriptedFactory, SkillParams, StepDecision, StepView, Task,
    GOAL_FEATURES,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::bundle::{PlanError, Result};
use crate::controllers::{LearnedControllers, LearnedFactory};
use crate::monitor::OnlineWindow;

#[path = "recovery/mod.rs"]
mod recovery;
use recovery::{fmt3, plan_recovery, refresh_pick, regrasp_targets, RecoveryPlan};

/// What happens after a detected failure.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Recovery {
    /// Stop the execution (the paper's behaviour).
    #[default]
    None,
    /// Re-attempt a failed retryable action up to this many times, then stop.
    Retry(u32),
}

impl std::str::FromStr for Recovery {
    type Err = PlanError;
    /// `none` or `retry:N`.
    fn from_str(s: &str) -> Result<Self> {
        let bad = || PlanError::InvalidArgument {
            what: "recovery".into(),
            problem: format!("`{s}`: expected `none` or `retry:N` (N >= 1)"),
        };
        if s == "none" {
            return Ok(Recovery::None);
        }
        let n = s.strip_prefix("retry:").ok_or_else(bad)?;
        match n.parse::<u32>() {
            Ok(n) if n >= 1 => Ok(Recovery::Retry(n)),
            _ => Err(bad()),
        }
    }
}

impl std::fmt::Display for Recovery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Recovery::None => f.write_str("none"),
            Recovery::Retry(n) => write!(f, "retry:{n}"),
        }
    }
}

/// When the detectors judge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Monitor {
    /// Once, at the end of each action (the paper).
    #[default]
    End,
    /// Also during each action: every `period_s`, on the last `window_s` seconds of states.
    Online {
        /// Seconds between two online checks.
        period_s: f64,
        /// Seconds of states in each online window.
        window_s: f64,
    },
}

impl std::str::FromStr for Monitor {
    type Err = PlanError;
    /// `end`, `online` (every 0.1 s on the last 1 s) or `online:SECONDS`.
    fn from_str(s: &str) -> Result<Self> {
        let bad = || PlanError::InvalidArgument {
            what: "monitor".into(),
            problem: format!("`{s}`: expected `end`, `online` or `online:SECONDS` (> 0)"),
        };
        match s {
            "end" => Ok(Monitor::End),
            "online" => Ok(Monitor::Online {
                period_s: 0.1,
                window_s: 1.0,
            }),
            _ => {
                let p = s.strip_prefix("online:").ok_or_else(bad)?;
                match p.parse::<f64>() {
                    Ok(p) if p.is_finite() && p > 0.0 => Ok(Monitor::Online {
                        period_s: p,
                        window_s: 1.0,
                    }),
                    _ => Err(bad()),
                }
            }
        }
    }
}

/// How to execute a plan. `Default`: 50 runs, seed 0, no recovery, end-of-action checks, the
/// default world and skills, every kind retryable (`move`, `pick`, `transport`, `place`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecuteOptions {
    /// Number of executions.
    pub runs: usize,
    /// Base seed: execution `i` draws its world and controller noise from `episode_seed(seed, i)`.
    pub seed: u64,
    /// Recovery policy.
    pub recover: Recovery,
    /// When the detectors judge.
    pub monitor: Monitor,
    /// World, skills and supervisor settings (`stop_on_failure` is forced off: the detector
    /// decides, not the truth).
    pub episode: EpisodeConfig,
    /// Action kinds that [`Recovery::Retry`] re-attempts (a detected failure of another kind
    /// stops with [`StopReason::CannotRecover`]).
    pub retryable: Vec<ActionKind>,
    /// Online monitoring raises an alarm after this many consecutive failing checks (>= 1):
    /// a debounce against single noisy windows, at the cost of `(n - 1) * period_s` delay.
    #[serde(default = "default_confirm")]
    pub online_confirm: u32,
    /// Monitor only these kinds online (`None`: every kind the checker monitors).
    #[serde(default)]
    pub online_kinds: Option<Vec<ActionKind>>,
    /// Recovery: once a pick is re-attempted or a lost cube is fetched, every later action of
    /// the execution closes the gripper with this factor on its controller's force (at most
    /// 60 N), the one change recovery makes to the plan's controllers: a cube that
    /// slipped out once slips again at the same force (measured in docs/plan.md: with 1, 0 of
    /// 23 SeR recovery attempts succeeded). Each further re-grasp multiplies it again (2, 4,
    /// ... of the plan's force): with a fixed factor a cube too heavy for twice the force slipped
    /// on every attempt (4 of 11 failed SeR recoveries, docs/plan.md). Default 2; 1 keeps the
    /// plan's own force. Without recovery it has no effect.
    #[serde(default = "default_grip", skip_serializing_if = "is_default_grip")]
    pub recovery_grip: f64,
    /// Recovery: the longest an execution may go on after its first detected failure (s of
    /// execution time; `None`: no bound). Checked at each recovery decision: a detected
    /// failure later than this stops with [`StopReason::RecoveryTimeUp`] rather than trying
    /// again, so a robot that cannot fix its task stops in bounded time, saying why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recovery_time_limit: Option<f64>,
    /// Keep the simulator's record of every execution in [`ExecutionReport::records`], so a
    /// caller can draw maps of chosen executions (`planguard_sim::render_map`) without running
    /// them again. Off by default: a record holds every step's state (about 1-2 MB each).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_records: bool,
}

fn default_confirm() -> u32 {
    3
}

/// Largest grip-force factor repeated re-grasps reach ([`ExecuteOptions::recovery_grip`]
/// compounds): past it the fingers' 60 N cap holds anyway for any learned force of 6 N or more.
const MAX_GRIP_FACTOR: f64 = 10.0;

fn default_grip() -> f64 {
    2.0
}

fn is_default_grip(k: &f64) -> bool {
    *k == default_grip()
}

impl Default for ExecuteOptions {
    fn default() -> Self {
        Self {
            runs: 50,
            seed: 0,
            recover: Recovery::None,
            monitor: Monitor::End,
            episode: EpisodeConfig::default(),
            retryable: vec![
                ActionKind::Move,
                ActionKind::Pick,
                ActionKind::Transport,
                ActionKind::Place,
            ],
            online_confirm: default_confirm(),
            online_kinds: None,
            recovery_grip: default_grip(),
            recovery_time_limit: None,
            keep_records: false,
        }
    }
}

impl ExecuteOptions {
    /// Sets the number of executions.
    pub fn runs(mut self, runs: usize) -> Self {
        self.runs = runs;
        self
    }
    /// Sets the base seed.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Sets the recovery policy.
    pub fn recover(mut self, recover: Recovery) -> Self {
        self.recover = recover;
        self
    }
    /// Sets the monitoring mode.
    pub fn monitor(mut self, monitor: Monitor) -> Self {
        self.monitor = monitor;
        self
    }
    /// Sets how many consecutive failing online checks raise an alarm.
    pub fn online_confirm(mut self, n: u32) -> Self {
        self.online_confirm = n;
        self
    }
    /// Sets the world and skill settings.
    pub fn episode(mut self, episode: EpisodeConfig) -> Self {
        self.episode = episode;
        self
    }
    /// Bounds the time recovery may take ([`ExecuteOptions::recovery_time_limit`], seconds).
    pub fn recovery_time_limit(mut self, seconds: f64) -> Self {
        self.recovery_time_limit = Some(seconds);
        self
    }

    /// Sets the grip-force factor after a lost cube is fetched ([`ExecuteOptions::recovery_grip`]).
    pub fn recovery_grip(mut self, factor: f64) -> Self {
        self.recovery_grip = factor;
        self
    }
    /// Keeps (or not) every execution's simulator record in [`ExecutionReport::records`].
    pub fn keep_records(mut self, keep: bool) -> Self {
        self.keep_records = keep;
        self
    }

    fn validate(&self) -> Result<()> {
        if self.online_confirm == 0 {
            return Err(PlanError::InvalidArgument {
                what: "online_confirm".into(),
                problem: "must be at least 1".into(),
            });
        }
        if !(self.recovery_grip.is_finite() && (0.1..=10.0).contains(&self.recovery_grip)) {
            return Err(PlanError::InvalidArgument {
                what: "recovery_grip".into(),
                problem: format!("{} is not a factor in 0.1..=10", self.recovery_grip),
            });
        }
        if let Some(t) = self.recovery_time_limit {
            if !(t.is_finite() && t > 0.0) {
                return Err(PlanError::InvalidArgument {
                    what: "recovery_time_limit".into(),
                    problem: format!("{t} is not a time > 0 s"),
                });
            }
        }
        if self.runs == 0 {
            return Err(PlanError::InvalidArgument {
                what: "runs".into(),
                problem: "must be at least 1".into(),
            });
        }
        if self.online_kinds.is_some() && !matches!(self.monitor, Monitor::Online { .. }) {
            return Err(PlanError::InvalidArgument {
                what: "online_kinds".into(),
                problem: "chooses the kinds monitored online, but the monitoring is at the end \
                          of each action only (use the online monitor, `--monitor online`)"
                    .into(),
            });
        }
        if let Monitor::Online { period_s, window_s } = self.monitor {
            if !(period_s.is_finite() && period_s > 0.0 && window_s.is_finite() && window_s > 0.0) {
                return Err(PlanError::InvalidArgument {
                    what: "monitor".into(),
                    problem: format!(
                        "period {period_s} s and window {window_s} s must be positive"
                    ),
                });
            }
        }
        Ok(())
    }
}

/// Judges an action from a window of its sensor states: the plan's Detectors, or a baseline.
///
/// This is the seam where the paper's detectors, the rule-based baseline and debugging checkers
/// plug into the same executor.
pub trait ActionChecker: Send + Sync {
    /// The steps per window this checker expects.
    fn window_len(&self) -> usize;
    /// Judges a window of an action of `kind`.
    fn check(&self, kind: ActionKind, window: &Window) -> Result<Verdict>;
    /// Judges a window taken *during* an action of `kind` (online monitoring); `None` when
    /// this checker does not monitor `kind` online. Defaults to [`ActionChecker::check`].
    fn check_online(&self, kind: ActionKind, window: &Window) -> Result<Option<Verdict>> {
        self.check(kind, window).map(Some)
    }
    /// The name of the detector that judges `kind` (for the per-detector breakdown).
    fn detector_name(&self, kind: ActionKind) -> String {
        kind.label().to_string()
    }
    /// Whether the windows this checker judges carry the action's goal after the state
    /// ([`planguard_sim::GOAL_FEATURES`], computed by the executor from the action's targets
    /// and each row's localisation). Default: no, the state alone.
    fn goal_features(&self) -> bool {
        false
    }
}

/// The rows of `states` (the world's feature layout) with the goal features of `targets`
/// appended to each, from that row's localisation (see [`ActionChecker::goal_features`]).
pub fn with_goal_features(states: &[Vec<f64>], targets: &ActionTargets) -> Result<Vec<Vec<f64>>> {
    let loc = loc_indices()?;
    Ok(states
        .iter()
        .map(|r| {
            let mut row = r.clone();
            row.extend(targets.goal_features(loc.map(|i| r[i])));
            row
        })
        .collect())
}

/// The localisation features' indices in the world's layout (the same with or without object
/// perception, which comes last).
fn loc_indices() -> Result<[usize; 3]> {
    FeatureLayout::new(false)
        .localization()
        .ok_or_else(|| PlanError::FeatureLayout {
            context: "goal features".into(),
            message: "the world's layout has no loc_x, loc_y, loc_yaw".into(),
        })
}

/// The paper's checker: one fine-tuned [`Detector`] per action kind (`Detector_move` serves
/// every move action of the plan, and so on).
#[derive(Debug, Clone)]
pub struct DetectorSet {
    detectors: BTreeMap<ActionKind, Detector>,
    monitors: BTreeMap<ActionKind, Detector>,
    window_len: usize,
    /// The detectors read the goal features after the state.
    goal: bool,
}

/// Whether all `detectors` append the goal features (they must agree, and append nothing else:
/// the goal is the only column the executor knows how to add).
fn common_appended<'a>(
    detectors: impl Iterator<Item = (&'a ActionKind, &'a Detector)>,
) -> Result<bool> {
    let goal: Vec<String> = GOAL_FEATURES.iter().map(|s| s.to_string()).collect();
    let mut first: Option<(ActionKind, bool)> = None;
    for (k, d) in detectors {
        let a = &d.view().appended;
        if !a.is_empty() && *a != goal {
            return Err(PlanError::FeatureLayout {
                context: format!("detector `{k}`"),
                message: format!(
                    "it reads the appended columns {}; the executor can append only the goal ({})",
                    a.join(", "),
                    goal.join(", ")
                ),
            });
        }
        let has = !a.is_empty();
        match first {
            None => first = Some((*k, has)),
            Some((k0, h0)) if h0 != has => {
                return Err(PlanError::FeatureLayout {
                    context: format!("detector `{k}`"),
                    message: format!(
                        "it {} the goal features, detector `{k0}` {}",
                        if has { "reads" } else { "does not read" },
                        if h0 { "does" } else { "does not" }
                    ),
                })
            }
            _ => {}
        }
    }
    Ok(first.is_some_and(|(_, h)| h))
}

impl DetectorSet {
    /// A set from detectors by kind; all must share one window length and input size.
    pub fn new(detectors: BTreeMap<ActionKind, Detector>) -> Result<Self> {
        let mut shape = None;
        for (k, d) in &detectors {
            let c = &d.model().config;
            let s = (c.window_len, c.input_dim);
            match shape {
                None => shape = Some(s),
                Some(s0) if s0 != s => {
                    return Err(PlanError::FeatureLayout {
                        context: format!("detector `{k}`"),
                        message: format!(
                            "window {} x {} features, other detectors use {} x {}",
                            s.0, s.1, s0.0, s0.1
                        ),
                    })
                }
                _ => {}
            }
        }
        let (window_len, _) = shape.ok_or_else(|| PlanError::InvalidArgument {
            what: "detectors".into(),
            problem: "a plan needs at least one detector".into(),
        })?;
        let goal = common_appended(detectors.iter())?;
        Ok(Self {
            detectors,
            monitors: BTreeMap::new(),
            window_len,
            goal,
        })
    }

    /// Adds online monitors: per kind, a Detector fine-tuned to tell a healthy running action
    /// from one that has physically failed (see `learn`). With monitors, online checks use them
    /// (kinds without a monitor are not checked online); without, online checks use the
    /// end-stage detectors, which also flag an action that is simply not finished yet.
    pub fn with_monitors(mut self, monitors: BTreeMap<ActionKind, Detector>) -> Result<Self> {
        let dim = self.input_dim();
        if !monitors.is_empty() && common_appended(monitors.iter())? != self.goal {
            return Err(PlanError::FeatureLayout {
                context: "online monitors".into(),
                message: format!(
                    "they {} the goal features, the detectors {}",
                    if self.goal { "do not read" } else { "read" },
                    if self.goal { "do" } else { "do not" }
                ),
            });
        }
        for (k, d) in &monitors {
            let c = &d.model().config;
            if c.window_len != self.window_len || c.input_dim != dim {
                return Err(PlanError::FeatureLayout {
                    context: format!("online monitor `{k}`"),
                    message: format!(
                        "window {} x {} features, the detectors use {} x {}",
                        c.window_len, c.input_dim, self.window_len, dim
                    ),
                });
            }
        }
        self.monitors = monitors;
        Ok(self)
    }

    /// The online monitors by kind.
    pub fn monitors(&self) -> &BTreeMap<ActionKind, Detector> {
        &self.monitors
    }

    /// The detector of `kind`.
    pub fn get(&self, kind: ActionKind) -> Option<&Detector> {
        self.detectors.get(&kind)
    }

    /// All detectors by kind.
    pub fn detectors(&self) -> &BTreeMap<ActionKind, Detector> {
        &self.detectors
    }

    /// Sets the decision threshold of the detector of `kind` (a probability in [0, 1]);
    /// `false` when the set has no detector of that kind.
    pub fn set_threshold(&mut self, kind: ActionKind, threshold: f64) -> bool {
        match self.detectors.get_mut(&kind) {
            Some(d) => {
                d.threshold = threshold;
                true
            }
            None => false,
        }
    }

    /// The number of state features the detectors read.
    pub fn input_dim(&self) -> usize {
        self.detectors
            .values()
            .next()
            .map_or(0, |d| d.model().config.input_dim)
    }
}

impl ActionChecker for DetectorSet {
    fn window_len(&self) -> usize {
        self.window_len
    }
    fn check(&self, kind: ActionKind, window: &Window) -> Result<Verdict> {
        let d = self
            .detectors
            .get(&kind)
            .ok_or_else(|| PlanError::UnknownKind {
                context: "plan".into(),
                what: "detector".into(),
                kind: kind.label().into(),
                available: kinds_list(self.detectors.keys()),
            })?;
        d.check(window)
            .map_err(|e| PlanError::nn(format!("detector `{kind}`"), e))
    }
    fn check_online(&self, kind: ActionKind, window: &Window) -> Result<Option<Verdict>> {
        if self.monitors.is_empty() {
            return self.check(kind, window).map(Some);
        }
        match self.monitors.get(&kind) {
            Some(m) => m
                .check(window)
                .map(Some)
                .map_err(|e| PlanError::nn(format!("online monitor `{kind}`"), e)),
            None => Ok(None),
        }
    }
    fn goal_features(&self) -> bool {
        self.goal
    }
}

/// The rule-based baseline (after Konidaris et al. 2018): per kind, an interval postcondition on
/// the last state of the action.
#[derive(Debug, Clone)]
pub struct IntervalChecker {
    /// The postcondition of each kind.
    pub rules: BTreeMap<ActionKind, IntervalPostcondition>,
    /// Window length used to build the windows (only the last row is read).
    pub window_len: usize,
}

impl ActionChecker for IntervalChecker {
    fn window_len(&self) -> usize {
        self.window_len
    }
    fn check(&self, kind: ActionKind, window: &Window) -> Result<Verdict> {
        let rule = self
            .rules
            .get(&kind)
            .ok_or_else(|| PlanError::UnknownKind {
                context: "interval baseline".into(),
                what: "postcondition".into(),
                kind: kind.label().into(),
                available: kinds_list(self.rules.keys()),
            })?;
        let last = &window.data[(window.len - 1) * window.dim..window.len * window.dim];
        let ok = rule.holds(last);
        Ok(Verdict {
            success: ok,
            probability: if ok { 1.0 } else { 0.0 },
        })
    }
    fn detector_name(&self, kind: ActionKind) -> String {
        format!("{kind} (interval)")
    }
}

/// Says "success" to everything: for debugging the executor and for measuring what the plan
/// does without any failure detection.
#[derive(Debug, Clone, Copy)]
pub struct AlwaysSuccess {
    /// Window length to build.
    pub window_len: usize,
}

impl ActionChecker for AlwaysSuccess {
    fn window_len(&self) -> usize {
        self.window_len
    }
    fn check(&self, _kind: ActionKind, _window: &Window) -> Result<Verdict> {
        Ok(Verdict {
            success: true,
            probability: 1.0,
        })
    }
    fn detector_name(&self, kind: ActionKind) -> String {
        format!("{kind} (always success)")
    }
}

/// The labels of `k`, comma-separated ("none" when empty): the `available` list of a
/// [`PlanError::UnknownKind`] raised by a checker.
pub fn kinds_list<'a>(k: impl Iterator<Item = &'a ActionKind>) -> String {
    let v: Vec<&str> = k.map(|k| k.label()).collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// The controllers of a plan: the learned DMPs, or the scripted skills (debugging, and plans
/// learned before the controllers existed; the bundle says which).
#[derive(Debug, Clone)]
pub enum Controllers {
    /// The simulator's scripted skills with these parameters, unperturbed.
    Scripted(SkillParams),
    /// One learned DMP controller per action kind.
    Learned(Arc<LearnedControllers>),
}

impl Controllers {
    /// The controller factory of one execution.
    pub fn factory(&self, robot: &RobotModel, seed: u64, dt: f64) -> Box<dyn ControllerFactory> {
        match self {
            Controllers::Scripted(p) => Box::new(ScriptedFactory::new(
                robot.clone(),
                p.clone(),
                0.0,
                seed,
                dt,
            )),
            Controllers::Learned(c) => Box::new(LearnedFactory::new(c.clone(), robot.clone(), dt)),
        }
    }

    /// Errors unless every action kind of `task` has a controller.
    pub fn check_task(&self, task: &Task) -> Result<()> {
        match self {
            Controllers::Scripted(_) => Ok(()),
            Controllers::Learned(c) => {
                for a in &task.actions {
                    if !c.actions.contains_key(a.kind.label()) {
                        return Err(PlanError::UnknownKind {
                            context: format!("task `{}`", task.name),
                            what: "controller".into(),
                            kind: a.kind.label().into(),
                            available: c.actions.keys().cloned().collect::<Vec<_>>().join(", "),
                        });
                    }
                }
                Ok(())
            }
        }
    }
}

/// One verdict beside the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckRecord {
    /// The action's name in the plan (`move`, `pick_2`, ...).
    pub action: String,
    /// Its index in the plan.
    pub index: usize,
    /// 0 for the first attempt, 1.. for recovery attempts.
    pub attempt: u32,
    /// Its kind (which detector judged).
    pub kind: ActionKind,
    /// The detector's verdict: true = success.
    pub verdict: bool,
    /// The detector's success probability.
    pub probability: f64,
    /// The supervisor's truth: did the action succeed? (For an online alarm: had no physical
    /// failure happened yet.)
    pub truth_success: bool,
    /// The supervisor's failure reason, if it failed.
    pub truth_reason: Option<String>,
    /// The paper's class of this check.
    pub judgement: Judgement,
    /// Whether the verdict came from an online check during the action (an alarm).
    pub online: bool,
    /// Simulated time of the verdict (s).
    pub time: f64,
    /// Simulated time of the physical failure the supervisor saw in this action, if any.
    pub physical_failure_at: Option<f64>,
    /// The action's steps in the record (`start..end`).
    pub steps: (usize, usize),
}

/// How one execution ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// Every action ran and was judged a success.
    Completed,
    /// A detector said "failure" and the execution stopped.
    DetectedFailure,
    /// A detector said "failure" on an action that cannot be recovered: its kind is not
    /// in [`ExecuteOptions::retryable`], or its cube is not in the hand and the robot has no
    /// sensor to find it (no object perception).
    CannotRecover,
    /// The recovery attempts were used up.
    RetriesExhausted,
    /// Recovery of a transport or place found the cube neither in the hand nor at rest in
    /// the camera's view.
    NotPerceived,
    /// Recovery found the cube where no work pose lets the arm reach it (e.g. the floor).
    OutOfReach,
    /// A failure was detected after the recovery time limit had passed
    /// ([`ExecuteOptions::recovery_time_limit`]).
    RecoveryTimeUp,
    /// The physics became invalid (the episode could not continue).
    Invalid,
}

/// The trace of one execution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecutionTrace {
    /// Run index.
    pub run: usize,
    /// Episode seed (world draw and controller noise).
    pub seed: u64,
    /// Every check in order.
    pub checks: Vec<CheckRecord>,
    /// How it ended.
    pub stop: StopReason,
    /// The task truly completed: every action ran and its last attempt truly succeeded.
    pub task_completed: bool,
    /// Recovery attempts made.
    pub retries: u32,
    /// Of those, attempts after which the action truly succeeded.
    pub successful_retries: u32,
    /// Simulated seconds.
    pub sim_seconds: f64,
    /// Seconds of action time under online monitoring.
    pub monitored_seconds: f64,
    /// Physical failures (cube lost, collision) the supervisor saw.
    pub physical_failures: u32,
    /// Set when the physics became invalid.
    pub invalid: Option<String>,
}

impl ExecutionTrace {
    /// The judgements in order.
    pub fn judgements(&self) -> Vec<Judgement> {
        self.checks.iter().map(|c| c.judgement).collect()
    }
}

/// What recovery decided after a detected failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecoveryDecision {
    /// A `move` or `pick` started again from the current state.
    Retry,
    /// The cube was still in the hand: the transport or place ran again.
    Again,
    /// The cube was found at rest: fetched with the plan's `move` / `pick`, then the action again.
    Fetch,
    /// The cube was not seen at rest: the base turned towards where it was last seen and
    /// looked again (no attempt of its own; the decision after it follows).
    Search,
    /// The cube was not found by the sensors: stopped.
    NotPerceived,
    /// The cube is not in the hand and no sensor could find it (the plan's world has no
    /// object perception, or the camera does not track that cube): stopped as
    /// [`StopReason::CannotRecover`].
    CannotRecover,
    /// The cube was found out of the arm's reach: stopped.
    OutOfReach,
    /// No attempts left: stopped.
    Exhausted,
    /// The recovery time limit had passed ([`ExecuteOptions::recovery_time_limit`]): stopped.
    TimeUp,
}

/// One recovery decision of an execution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecoveryNote {
    /// The plan index of the action being recovered.
    pub index: usize,
    /// The action whose detected failure led here (`transport`, or `recover_pick`, ...).
    pub action: String,
    /// The recovery attempt this decision starts (1..N), or the last one made when stopping.
    pub attempt: u32,
    /// What was decided.
    pub decision: RecoveryDecision,
    /// What the sensors said and what is done, in words.
    pub detail: String,
}

/// Online-monitoring figures over all executions.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MonitoringStats {
    /// Seconds between online checks.
    pub period_s: f64,
    /// Seconds per online window.
    pub window_s: f64,
    /// Physical failures during actions.
    pub physical_failures: u64,
    /// Of those, raised an online alarm.
    pub detected_failures: u64,
    /// Delay from physical failure to alarm per detected failure (s).
    pub delays_s: Vec<f64>,
    /// Alarms while no physical failure had happened.
    pub false_alarms: u64,
    /// Action-seconds monitored.
    pub action_seconds: f64,
}

impl MonitoringStats {
    /// False alarms per action-second.
    pub fn false_alarms_per_action_second(&self) -> Option<f64> {
        (self.action_seconds > 0.0).then(|| self.false_alarms as f64 / self.action_seconds)
    }
}

/// Everything measured over the executions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecutionReport {
    /// The task executed.
    pub task: String,
    /// Plan length.
    pub plan_len: usize,
    /// The options (minus nothing: enough to reproduce).
    pub options: ExecuteOptions,
    /// The paper's table row.
    pub row: TableRow,
    /// Counts per detector (by detector name).
    pub per_detector: BTreeMap<String, ConfusionCounts>,
    /// Errors per detector and truth reason (FP, FN).
    pub errors: Vec<ErrorCount>,
    /// Executions whose task truly completed.
    pub task_completed: u64,
    /// Recovery attempts over all executions.
    pub recovery_attempts: u64,
    /// Of those, the ones after which the action truly succeeded.
    pub successful_recoveries: u64,
    /// With [`Recovery::Retry`]: per execution (`recovery[i]` belongs to `traces[i]`), every
    /// recovery decision in order (what the sensors said, what was done or why it stopped).
    /// Empty without recovery.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub recovery: Vec<Vec<RecoveryNote>>,
    /// Online-monitoring figures (with [`Monitor::Online`]).
    pub monitoring: Option<MonitoringStats>,
    /// One trace per execution, in run order.
    pub traces: Vec<ExecutionTrace>,
    /// With [`ExecuteOptions::keep_records`]: the simulator's record of each execution, in run
    /// order (`records[i]` belongs to `traces[i]`); empty otherwise. Ground truth (true base and
    /// cube paths, the drawn scene), for maps and debugging only. Not serialised.
    #[serde(skip)]
    pub records: Vec<EpisodeRecord>,
    /// With [`Monitor::Online`]: per execution (`online_probability[i]` belongs to
    /// `traces[i]`), every online check's `[time (s), success probability]` in time order; the
    /// alarms among them are also [`CheckRecord`]s. What a probability trace draws between
    /// the end-of-action checks. Empty without online monitoring.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub online_probability: Vec<Vec<[f64; 2]>>,
}

/// Converts recorded sensor rows to a sequence.
fn sequence_of(rows: &[Vec<f64>]) -> Result<Sequence> {
    let dim = rows.first().map_or(0, |r| r.len());
    let data: Vec<f32> = rows
        .iter()
        .flat_map(|r| r.iter().map(|v| *v as f32))
        .collect();
    Sequence::new(data, dim).map_err(|e| PlanError::nn("action states", e))
}

/// The end-stage window of an action's states, exactly as in fine-tuning
/// ([`planguard_nn::stage_window`] of the fragment with [`Stage::End`]).
pub fn end_window(states: &[Vec<f64>], window_len: usize) -> Result<Window> {
    let seq = sequence_of(states)?;
    stage_window(&seq, Stage::End, window_len).map_err(|e| PlanError::nn("end-stage window", e))
}

/// The states of an action for its end check: its recorded steps, or (if it recorded none) the
/// last state before it.
fn action_states<'a>(outcome: &ActionOutcome, record: &'a EpisodeRecord) -> &'a [Vec<f64>] {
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

struct PlanObserver<'a> {
    checker: &'a dyn ActionChecker,
    opts: &'a ExecuteOptions,
    robot: &'a RobotModel,
    draw: &'a EpisodeDraw,
    skills: &'a SkillParams,
    /// Recovery actions the runner still has to run (the front one is running), mirrored.
    queue: std::collections::VecDeque<ActionTargets>,
    /// The task action being recovered by fetching the cube.
    fetching: Option<ActionTargets>,
    /// Start steps of the recovery actions' outcomes (not task actions).
    recovery_starts: Vec<usize>,
    /// The grip-force factor the factory applies from now on.
    grip: std::rc::Rc<std::cell::Cell<f64>>,
    notes: Vec<RecoveryNote>,
    /// The head camera's cube estimate at every recorded step, when recovery reads the camera
    /// outside the plan's state (a plan without the object_perception group).
    camera: Option<Vec<[f64; 5]>>,
    /// With [`Monitor::Online`]: the running action's online window.
    online: Option<OnlineWindow>,
    checks: Vec<CheckRecord>,
    attempts: BTreeMap<usize, u32>,
    /// With a checker that reads the goal features: the localisation's indices in the state.
    goal_loc: Option<[usize; 3]>,
    alarm: Option<(f64, f64)>,
    stop: Option<StopReason>,
    error: Option<PlanError>,
    retries: u32,
    successful_retries: u32,
    /// When the first detected failure ended (s), once recovery has begun.
    recovering_since: Option<f64>,
    monitored: f64,
    physical: u32,
    stats: MonitoringStats,
    online_probability: Vec<[f64; 2]>,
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
        outcome: &ActionOutcome,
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
    fn after_search(&mut self, outcome: &ActionOutcome, record: &EpisodeRecord) -> AfterAction {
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
        outcome: &ActionOutcome,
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
        outcome: &ActionOutcome,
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
        outcome: &ActionOutcome,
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

    fn on_action_end(&mut self, outcome: &ActionOutcome, record: &EpisodeRecord) -> AfterAction {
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
        outcome: &ActionOutcome,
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

/// One execution's trace, monitoring figures, record (if kept) and online probabilities.
type One = (
    ExecutionTrace,
    MonitoringStats,
    Option<EpisodeRecord>,
    Vec<[f64; 2]>,
    Vec<RecoveryNote>,
);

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
    let mut obs = PlanObserver {
        checker,
        opts,
        robot,
        draw: &map,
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
    };
    let rec = run_draw_observed(robot, draw, task, cfg, &mut factory, &mut obs)
        .map_err(|e| PlanError::sim(format!("execution {run} (seed {seed})"), e))?;
    if let Some(e) = obs.error {
        return Err(e);
    }
    // The last attempt of each action index decides the truth of the task. A recovery pick
    // that truly picked the cube up stands in for the earlier move and pick of that cube
    // (their purpose, the cube in the hand, is achieved); other recovery actions only lead to
    // the re-attempt of the failed action, whose own truth counts.
    let is_recovery = |a: &ActionOutcome| obs.recovery_starts.contains(&a.start_step);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovery_and_monitor_parse() {
        assert_eq!("none".parse::<Recovery>().unwrap(), Recovery::None);
        assert_eq!("retry:2".parse::<Recovery>().unwrap(), Recovery::Retry(2));
        assert!("retry:0".parse::<Recovery>().is_err());
        assert!("again".parse::<Recovery>().is_err());
        assert_eq!("end".parse::<Monitor>().unwrap(), Monitor::End);
        assert_eq!(
            "online:0.2".parse::<Monitor>().unwrap(),
            Monitor::Online {
                period_s: 0.2,
                window_s: 1.0
            }
        );
        assert!("online:-1".parse::<Monitor>().is_err());
        assert!("online:nan".parse::<Monitor>().is_err());
    }

    #[test]
    fn end_window_uses_the_last_third() {
        // 9 steps of a 1-feature signal 0..9: the end stage is steps 6..9.
        let states: Vec<Vec<f64>> = (0..9).map(|i| vec![i as f64]).collect();
        let w = end_window(&states, 3).unwrap();
        assert_eq!(w.data, vec![6.0, 7.0, 8.0]);
    }

    #[test]
    fn interval_checker_reads_the_last_row() {
        let rule = IntervalPostcondition {
            features: vec![0],
            lo: vec![0.0],
            hi: vec![1.0],
        };
        let c = IntervalChecker {
            rules: [(ActionKind::Pick, rule)].into_iter().collect(),
            window_len: 2,
        };
        let inside = Window::new(vec![5.0, 0.5], 2, 1).unwrap();
        let outside = Window::new(vec![0.5, 5.0], 2, 1).unwrap();
        assert!(c.check(ActionKind::Pick, &inside).unwrap().success);
        assert!(!c.check(ActionKind::Pick, &outside).unwrap().success);
        let e = c.check(ActionKind::Move, &inside).unwrap_err().to_string();
        assert!(e.contains("move") && e.contains("pick"), "{e}");
    }
}
