//! What an execution leaves behind: one [`ExecutionTrace`] per run, with a [`CheckRecord`] per
//! judged action, recovery notes, and the [`ExecutionReport`] of all runs.

use std::collections::BTreeMap;

use planguard_metrics::{ConfusionCounts, ErrorCount, Judgement, TableRow};
use planguard_sim::{ActionKind, EpisodeRecord};
use serde::{Deserialize, Serialize};

use crate::options::ExecuteOptions;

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
