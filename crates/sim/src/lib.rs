//! planguard-sim: the simulated world of the paper's experiments (section 4.1): a Fetch-like
//! mobile manipulator that moves to TableA, picks a cube, carries it through a doorway to
//! TableB and places it, in an embedded rapier3d physics simulation.
//!
//! Failures come from physics (slip, miss, drop, topple, collision, localisation drift), never
//! from a coin flip: randomness enters only through per-episode parameters (friction, mass,
//! grip-force gain, slip, noise) drawn from a seeded generator written in this crate.
//!
//! The flat API:
//! - files: [`Scenario::load`], [`Task::load`] / [`Task::load_for`], [`RobotModel::load`];
//! - any URDF's serial chain and its forward kinematics: [`KinematicChain::load`];
//! - one episode: [`Scenario::draw`] -> [`EpisodeDraw`] -> [`World::new`], [`World::step`] with a
//!   [`RobotCommand`], [`World::observe`] -> [`Observation`] (layout [`FeatureLayout`]),
//!   [`World::truth`] -> [`Truth`] (supervisor only);
//! - skills: [`ActionController`], [`ScriptedController`], [`SkillParams`], [`ActionTargets`];
//! - supervisor: [`ActionMonitor`], [`SupervisorVerdict`], [`FailureReason`];
//! - episodes: [`run_episode`], [`run_batch`], [`EpisodeRecord`], [`RunSummary`], [`write_map`].

// Index loops over small fixed-size arrays read like the maths they implement.
#![allow(clippy::needless_range_loop)]

pub mod assets;
pub mod chain;
pub mod error;
pub mod map;
pub mod math;
pub mod rng;
pub mod robot;
pub mod runner;
pub mod scenario;
pub mod sensors;
pub mod skills;
pub mod supervisor;
pub mod task;
pub mod urdf;
pub mod world;

pub use chain::{leaf_links, ChainJoint, KinematicChain, Mimic};
pub use error::{Result, SimError};
pub use map::{render_map, write_map};
pub use math::{wrap_angle, Iso3, Mat3, V3};
pub use rng::{derive_seed, Rng};
pub use robot::{JointKind, JointSpec, RobotModel, DEFAULT_ROBOT};
pub use runner::{
    episode_seed, run_batch, run_draw, run_draw_observed, run_episode, ActionRecord, ActionStats,
    AfterAction, ControllerFactory, EpisodeConfig, EpisodeObserver, EpisodeRecord, RunSummary,
    ScriptedFactory, StepDecision, StepView,
};
pub use scenario::{
    CubeDraw, Dist, DistKind, EpisodeDraw, PhysicsDraw, Pose2, Room, Scenario, Side, TableDraw,
};
pub use sensors::{Feature, FeatureLayout, Observation, ARM_NAMES};
pub use skills::{
    base_obstacles, door_route, offset_goal, plan_path, unreachable_target, via_points,
    ActionController, ActionTargets, BaseObstacle, ControlOutput, ScriptedController, SkillParams,
    GOAL_FEATURES, GOAL_FEATURE_SCALE,
};
pub use supervisor::{ActionMonitor, FailureReason, SupervisorVerdict, Tolerances};
pub use task::{ActionKind, ActionSpec, Task};
pub use world::{
    BaseCollision, CubeTruth, GripperCommand, RobotCommand, Support, Truth, World, WorldConfig,
    MAX_GRIP_FORCE, STOW_ARM, WORK_TORSO,
};
