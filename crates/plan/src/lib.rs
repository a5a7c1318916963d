//! planguard-plan: from the world and the data to a failure-aware plan.
//!
//! - [`collect`]: random robot executions (the paper's D_M), labelled per step by the supervisor.
//! - [`teleop`]: user demonstrations, by a scripted teleoperator (like a person with a remote).
//! - [`controllers`]: one Dynamic Movement Primitive controller per action, learned from D_N.
//! - [`learn`]: the learning pipeline, from D_M and a few demonstrations to a plan.
//! - [`bundle`]: the failure-aware plan as a folder a user keeps, inspects and ships.
//! - [`executor`]: runs a plan with a check after every action.
//! - [`monitor`]: the same checks on a stream of states from a robot outside the simulator.

pub mod bundle;
pub mod collect;
pub mod controllers;
pub mod executor;
pub mod learn;
pub mod monitor;
pub mod teleop;

// The names a user reaches for first, flat at the crate root (the paper's vocabulary).
pub use bundle::{DetectorViewSpec, FailureAwarePlan, PlanError};
pub use collect::{collect, CollectConfig, CollectError, CollectReport};
pub use controllers::{ControllersError, LearnedControllers, LearnedFactory};
pub use executor::{
    execute, ActionChecker, Controllers, DetectorSet, ExecuteOptions, ExecutionReport, Monitor,
    Recovery, RecoveryDecision, RecoveryNote, StopReason,
};
pub use learn::{learn, DetectorView, FineTuneSettings, LearnConfig, LearnReport};
pub use monitor::{EndCheck, OnlineAlarm, OnlineWindow, StreamMonitor, StreamSettings};
pub use teleop::{demo_attempt_seed, record_demos, DemoConfig, TeleopFactory};
