//! planguard-plan: the failure-aware plan and how it runs.
//!
//! - The failure-aware plan as a folder a user keeps, inspects and ships ([`FailureAwarePlan`]).
//! - The checks it runs after every action: the [`ActionChecker`] seam, the plan's Detectors
//!   ([`DetectorSet`]) and the rule-based baseline ([`IntervalChecker`], with postconditions
//!   learned as boxes around the demos' end states by [`IntervalPostcondition`]).
//! - The executor: runs a plan with a check after every action (`plan.executor().runs(50).run(..)`,
//!   [`PlanExecutor`]; underneath, [`execute`] with [`ExecuteOptions`]), with recovery after a
//!   detected failure ([`Recovery`]) and online monitoring ([`Monitor`]).
//! - Many checkers judging the same executions at the cost of one simulation each
//!   ([`record_executions`], then [`judge_recorded`]), bit for bit as [`execute`] judges live.
//! - The same checks on a stream of states from a robot outside the simulator
//!   ([`StreamMonitor`]).
//!
//! Learning a plan is `planguard-learn`'s job; its controllers are `planguard-controllers`'.

mod baseline;
mod bundle;
mod checks;
mod controllers;
mod error;
mod execution;
mod executor;
mod monitor;
mod observer;
mod options;
mod recorded;
mod recovery;
mod trace;

pub use baseline::{BaselineError, IntervalOptions, IntervalPostcondition};
pub use bundle::{
    check_plan_out, fnv1a64, manifest_checksum, ControllerRef, DetectorViewSpec, FailureAwarePlan,
    PlanAction, PlanManifest, PlanProvenance, CONTROLLERS_FILE, DETECTORS_DIR, MONITORS_DIR,
    PLAN_FILE, PLAN_FORMAT, PLAN_VERSION,
};
pub use checks::{
    end_window, kinds_list, with_goal_features, ActionChecker, AlwaysSuccess, DetectorSet,
    IntervalChecker,
};
pub use controllers::Controllers;
pub use error::{PlanError, Result};
pub use execution::PlanExecutor;
pub use executor::execute;
pub use monitor::{EndCheck, OnlineAlarm, OnlineWindow, StreamMonitor, StreamSettings};
pub use options::{ExecuteOptions, Monitor, Recovery};
pub use recorded::{judge_recorded, record_executions};
pub use trace::{
    CheckRecord, ExecutionReport, ExecutionTrace, MonitoringStats, RecoveryDecision, RecoveryNote,
    StopReason,
};
