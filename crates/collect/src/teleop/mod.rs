//! User demonstrations: a scripted teleoperator that drives the robot the way a person with a
//! remote controller does (the paper's section 4.1; Fetch's handheld controller), and a
//! keyboard session ([`keyboard`]) for a real person.
//!
//! The scripted teleoperator only sends what a remote can send: a few discrete base speeds and
//! turn rates (turning in place or while driving, with stop-and-look pauses), one arm joint or a
//! joint group at a time moved at a constant rate towards a goal posture (aimed with the
//! simulator's inverse kinematics from the scene, as a person aims by eye), small overshoots that
//! it then corrects, and gripper open/close key presses. Its timing differs in every demo (a
//! per-demo style drawn from the seed). It is implemented as one [`ActionController`] per task
//! action, so the runner knows which action every step belongs to: that becomes the hidden
//! `truth.action_label` of the demo, while its visible labels stay unlabelled.
//!
//! Here: the operator's style (drawn per demo) and the controller's state. Its parts: the
//! action scripts and the remote's commands (`operator`), arm postures aimed by inverse
//! kinematics and moved a joint group at a time (`posture`), base driving with discrete
//! commands (`drive`), and recording demos (`record`). The keyboard session is `keyboard`.

mod drive;
pub mod keyboard;
mod operator;
mod posture;
mod record;

use std::path::{Path, PathBuf};

use planguard_data::{DatasetWriter, EpisodeKind};
use planguard_sim::math::{wrap_angle, Iso3, V3};
use planguard_sim::robot::top_down;
use planguard_sim::{
    derive_seed, episode_seed, plan_path, run_episode, ActionController, ActionKind, ActionTargets,
    ControlOutput, ControllerFactory, EpisodeConfig, EpisodeDraw, FeatureLayout, GripperCommand,
    Observation, Pose2, Rng, RobotCommand, RobotModel, Scenario, Task, STOW_ARM, WORK_TORSO,
};
use serde::{Deserialize, Serialize};

use crate::batch::{
    check_count, check_same_collection, file_extra, made, report, run_parallel, CollectReport,
};
use crate::episode::{dataset_info, record_to_episode, RecordSource};
use crate::error::{CollectError, Result};
use planguard_sim::MAX_GRIP_FORCE;

pub use operator::TeleopFactory;
pub use record::{
    demo_attempt_seed, demo_episode_config, demo_episode_index, record_demos, DemoConfig,
    DEMO_ACTION_TIMEOUT,
};

/// How one simulated person operates the remote in one demo: drawn from the demo's seed, so
/// every demo has its own timing and habits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeleopStyle {
    /// Seconds between base-command decisions (a person's reaction time).
    pub reaction: f64,
    /// The base speed levels the person uses: slow, cruise, fast (m/s).
    pub speed_levels: [f64; 3],
    /// The turn rates: fine, coarse (rad/s).
    pub turn_levels: [f64; 2],
    /// Chance per driving decision of a stop-and-look pause.
    pub pause_prob: f64,
    /// Length of a pause (s): lower and upper bound.
    pub pause_time: [f64; 2],
    /// Rate of a single-joint arm move (rad/s).
    pub joint_speed: f64,
    /// Rate of the fastest joint in a group move (rad/s).
    pub group_speed: f64,
    /// Largest overshoot past a joint goal before correcting (rad).
    pub overshoot: f64,
    /// Pause between two arm moves (s): lower and upper bound.
    pub joint_pause: [f64; 2],
    /// Grip force of the close key (N).
    pub grip_force: f64,
    /// Time waited after pressing close or open (s).
    pub grip_wait: f64,
    /// Height above the grasp where the descent starts (m).
    pub approach_height: f64,
    /// Lift after grasping (m).
    pub lift_height: f64,
    /// Preferred order of the joint groups (pan, shoulder+elbow, wrist, rolls) when moving to a
    /// posture one group at a time.
    pub group_order: [usize; 4],
    /// Moves shoulder and elbow one after the other rather than together.
    pub split_reach: bool,
}

/// The grip force the operators press the close key with (N), lower and upper bound, unless a
/// recording asks for another ([`DemoConfig::grip_force`]): a light grip, about a third of the
/// fingers' 60 N. The learned controllers grip as the demos did, and the detectors learn what
/// that grip looks like (docs/controllers.md, "A firmer grip").
pub const DEFAULT_GRIP_RANGE: [f64; 2] = [14.0, 22.0];

/// The firm grip of the report's firm-grip demos (`reproduce`, and `planguard demo --grip-force
/// 32,44`): about twice the default, so the controllers learned from such demos hold a heavy,
/// slippery cube, and their detectors learn the same grip.
pub const FIRM_GRIP_RANGE: [f64; 2] = [32.0, 44.0];

impl TeleopStyle {
    /// Draws a person's style, with a grip force in [`DEFAULT_GRIP_RANGE`].
    pub fn draw(rng: &mut Rng) -> TeleopStyle {
        TeleopStyle::draw_with_grip(rng, DEFAULT_GRIP_RANGE)
    }

    /// Draws a person's style with a grip force in `grip` (N, lower and upper bound). Every
    /// other habit is drawn as by [`TeleopStyle::draw`] from the same numbers, so one seed's
    /// operator differs only in the grip.
    pub fn draw_with_grip(rng: &mut Rng, grip: [f64; 2]) -> TeleopStyle {
        let top = rng.range(0.35, 0.6);
        let mut order = [0usize, 1, 2, 3];
        // A seeded shuffle of the preferred group order.
        for i in (1..4).rev() {
            let j = (rng.uniform() * (i + 1) as f64) as usize;
            order.swap(i, j.min(i));
        }
        TeleopStyle {
            reaction: rng.range(0.25, 0.55),
            speed_levels: [rng.range(0.1, 0.16), rng.range(0.22, 0.32), top],
            turn_levels: [rng.range(0.15, 0.25), rng.range(0.4, 0.7)],
            pause_prob: rng.range(0.01, 0.05),
            pause_time: [rng.range(0.3, 0.6), rng.range(0.8, 1.6)],
            joint_speed: rng.range(0.25, 0.5),
            group_speed: rng.range(0.12, 0.25),
            overshoot: rng.range(0.0, 0.1),
            joint_pause: [rng.range(0.1, 0.3), rng.range(0.4, 0.9)],
            grip_force: rng.range(grip[0], grip[1]),
            grip_wait: rng.range(0.8, 1.4),
            approach_height: rng.range(0.14, 0.22),
            lift_height: rng.range(0.12, 0.18),
            group_order: order,
            split_reach: rng.uniform() < 0.4,
        }
    }
}

/// The joint groups of the remote: pan; shoulder lift with elbow (reach); wrist flex; the three
/// roll joints.
const GROUPS: [&[usize]; 4] = [&[0], &[1, 3], &[5], &[2, 4, 6]];

/// One thing the operator does, in order.
#[derive(Debug, Clone)]
enum Op {
    /// Hold everything still (look).
    Pause(f64),
    /// Press a gripper key, then wait.
    Gripper(GripperCommand, f64),
    /// Move some joints at a constant rate towards `goal` (plus an overshoot, then corrected).
    Joints {
        joints: Vec<usize>,
        goal: [f64; 7],
        speed: f64,
        overshoot: f64,
    },
    /// Drive backwards this far (m) at this speed.
    Backup(f64, f64),
    /// Drive to the base goal with discrete commands.
    Drive,
}

#[derive(Debug, Clone)]
enum JointPhase {
    Out,
    Wait(f64),
    Back,
    Settle(f64),
}

/// The base-driving state of a teleoperated move.
#[derive(Debug, Clone)]
struct Driver {
    points: Vec<[f64; 2]>,
    idx: usize,
    goal: Pose2,
    hold: (f64, f64),
    hold_left: f64,
    look_left: f64,
    filt: Option<[f64; 3]>,
    settled: f64,
    retries: usize,
    backup_from: Option<[f64; 2]>,
    final_phase: bool,
}

/// The scripted teleoperator of one action.
pub struct TeleopController {
    kind: ActionKind,
    style: TeleopStyle,
    rng: Rng,
    model: RobotModel,
    draw: EpisodeDraw,
    dt: f64,
    ops: Vec<Op>,
    op: usize,
    op_started: bool,
    setpoint: [f64; 7],
    gripper: GripperCommand,
    joint_phase: JointPhase,
    target: [f64; 7],
    wait_left: f64,
    driver: Option<Driver>,
    backup_start: Option<[f64; 2]>,
    targets: Option<ActionTargets>,
}
