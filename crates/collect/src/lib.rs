//! planguard-collect: the data a plan is learned from (the paper's section 3.1 and 4.1).
//!
//! - Random robot executions, the paper's D_M: the task's scripted skills with randomly
//!   perturbed parameters, labelled per step with the active action by the supervisor
//!   ([`collect`], [`CollectConfig`], [`RandomExecutionFactory`]).
//! - User demonstrations, D_N: a scripted teleoperator that drives the robot the way a person
//!   with a remote does ([`record_demos`], [`DemoConfig`], [`TeleopFactory`]), and a keyboard
//!   session for a real person ([`KeyboardSession`], [`run_keyboard`]).
//! - The conversion both reuse, and every later stage reads: a simulator record becomes a
//!   dataset episode ([`record_to_episode`]) in a dataset described by [`dataset_info`].
//!
//! Its own crate because collecting is the first stage of the pipeline: it needs the simulator
//! and the dataset format, and nothing learned (only the fingers' force limit,
//! [`planguard_sim::MAX_GRIP_FORCE`]).

mod batch;
mod episode;
mod error;
mod random;
mod teleop;

pub use batch::{outcome_counts, ActionCounts, CollectReport, NotWritten};
pub use episode::{dataset_info, label_of, record_to_episode, RecordSource, ROBOT_NAME};
pub use error::{CollectError, Result};
pub use random::{
    collect, AfterFailure, CollectConfig, Perturbation, RandomExecutionFactory, Shard,
    DEFAULT_PERTURB, DEFAULT_PER_KIND,
};
pub use teleop::keyboard::{
    draw_status, map_key, run_keyboard, Input, Key, KeySource, KeyboardSession, ScriptedKeys,
    SessionPhase, JOINT_STEP, KEY_GRIP_FORCE, SPEED_LEVELS, TORSO_STEP, TURN_LEVELS,
};
pub use teleop::{
    demo_attempt_seed, demo_episode_config, demo_episode_index, record_demos, DemoConfig,
    TeleopController, TeleopFactory, TeleopStyle, DEFAULT_GRIP_RANGE, DEMO_ACTION_TIMEOUT,
    FIRM_GRIP_RANGE,
};
