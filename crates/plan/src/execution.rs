//! [`FailureAwarePlan::executor`]: a plan's executions set up from the plan itself, so a caller
//! states only what it chooses (runs, seed, recovery, monitoring) and never copies the plan's
//! own settings into the options by hand.

use planguard_sim::{ActionKind, EpisodeConfig, RobotModel, Scenario, Task};

use crate::bundle::FailureAwarePlan;
use crate::error::Result;
use crate::options::{ExecuteOptions, Monitor, Recovery};
use crate::trace::ExecutionReport;

/// Executions of one plan, built step by step and run by [`PlanExecutor::run`].
///
/// It starts from [`ExecuteOptions::default`] with the world as the plan's detectors read it
/// (object perception from the manifest), and the online window is the monitors' own, so
/// nothing the plan decides is left for the caller to copy.
///
/// ```no_run
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// use planguard_plan::{FailureAwarePlan, Recovery};
/// use planguard_sim::{RobotModel, Scenario, DEFAULT_ROBOT};
///
/// let plan = FailureAwarePlan::load("runs/plan4")?;
/// let robot = RobotModel::load(DEFAULT_ROBOT)?;
/// let scenario = Scenario::load("assets/scenarios/ser.toml")?;
/// let report = plan
///     .executor()
///     .runs(50)
///     .seed(0)
///     .recover(Recovery::Retry(2))
///     .run(&robot, &scenario)?;
/// println!("{} of 50 completed", report.task_completed);
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone)]
#[must_use = "an executor does nothing until `run`"]
pub struct PlanExecutor<'p> {
    plan: &'p FailureAwarePlan,
    task: Option<Task>,
    options: ExecuteOptions,
}

impl FailureAwarePlan {
    /// The plan's executions: its own task, 50 runs from seed 0, no recovery, each action
    /// judged when it ends, in a world set as the plan's detectors need. Change what you choose
    /// with the builder's methods, then [`PlanExecutor::run`].
    pub fn executor(&self) -> PlanExecutor<'_> {
        let mut options = ExecuteOptions::default();
        options.episode.world.object_perception = self.manifest().object_perception;
        PlanExecutor {
            plan: self,
            task: None,
            options,
        }
    }
}

impl<'p> PlanExecutor<'p> {
    /// Number of executions.
    pub fn runs(mut self, runs: usize) -> Self {
        self.options.runs = runs;
        self
    }
    /// Base seed ([`ExecuteOptions::seed`]).
    pub fn seed(mut self, seed: u64) -> Self {
        self.options.seed = seed;
        self
    }
    /// Recovery after a detected failure.
    pub fn recover(mut self, recover: Recovery) -> Self {
        self.options.recover = recover;
        self
    }
    /// When the detectors judge.
    pub fn monitor(mut self, monitor: Monitor) -> Self {
        self.options.monitor = monitor;
        self
    }
    /// Consecutive failing online checks that raise an alarm ([`ExecuteOptions::online_confirm`]).
    pub fn online_confirm(mut self, n: u32) -> Self {
        self.options.online_confirm = n;
        self
    }
    /// Monitors only these kinds online.
    pub fn online_kinds(mut self, kinds: Vec<ActionKind>) -> Self {
        self.options.online_kinds = Some(kinds);
        self
    }
    /// The kinds recovery re-attempts ([`ExecuteOptions::retryable`]).
    pub fn retryable(mut self, kinds: Vec<ActionKind>) -> Self {
        self.options.retryable = kinds;
        self
    }
    /// Bounds the time recovery may take ([`ExecuteOptions::recovery_time_limit`], seconds).
    pub fn recovery_time_limit(mut self, seconds: f64) -> Self {
        self.options.recovery_time_limit = Some(seconds);
        self
    }
    /// The grip-force factor after a re-grasp ([`ExecuteOptions::recovery_grip`]).
    pub fn recovery_grip(mut self, factor: f64) -> Self {
        self.options.recovery_grip = factor;
        self
    }
    /// Keeps every execution's simulator record ([`ExecuteOptions::keep_records`]).
    pub fn keep_records(mut self, keep: bool) -> Self {
        self.options.keep_records = keep;
        self
    }
    /// Changes the world, skill and supervisor settings in place (they start as the plan
    /// needs them; setting the world's object perception against the plan's is an error at
    /// [`PlanExecutor::run`]).
    pub fn episode(mut self, change: impl FnOnce(&mut EpisodeConfig)) -> Self {
        change(&mut self.options.episode);
        self
    }
    /// Runs `task` (of the plan's action kinds, e.g. a longer task composed of them) instead of
    /// the plan's own.
    pub fn task(mut self, task: Task) -> Self {
        self.task = Some(task);
        self
    }
    /// The options the executions will run with.
    pub fn options(&self) -> &ExecuteOptions {
        &self.options
    }
    /// Runs the executions in worlds drawn from `scenario`.
    pub fn run(&self, robot: &RobotModel, scenario: &Scenario) -> Result<ExecutionReport> {
        self.run_with_progress(robot, scenario, &|| {})
    }
    /// [`PlanExecutor::run`], calling `progress` after each execution (from any thread).
    pub fn run_with_progress(
        &self,
        robot: &RobotModel,
        scenario: &Scenario,
        progress: &(dyn Fn() + Sync),
    ) -> Result<ExecutionReport> {
        let task = self.task.as_ref().unwrap_or(self.plan.task());
        self.plan
            .execute_task(robot, scenario, task, &self.options, progress)
    }
}
