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
//! Why one file this long (about 1110 lines): the scripted teleoperator is one controller per task
//! action. They share the operator's style (drawn per demo), the remote's discrete commands and
//! the recorder that turns a session into a demo. The keyboard session is in `teleop/keyboard.rs`.

pub mod keyboard;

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

impl TeleopController {
    /// The operator of one action of kind `kind`, with the person's `style` and a seeded stream
    /// for the action's own jitter, in the map `draw`.
    pub fn new(
        kind: ActionKind,
        style: TeleopStyle,
        rng: Rng,
        model: RobotModel,
        draw: EpisodeDraw,
        dt: f64,
    ) -> Self {
        TeleopController {
            kind,
            style,
            rng,
            model,
            draw,
            dt,
            ops: Vec::new(),
            op: 0,
            op_started: false,
            setpoint: STOW_ARM,
            gripper: GripperCommand::Open,
            joint_phase: JointPhase::Out,
            target: STOW_ARM,
            wait_left: 0.0,
            driver: None,
            backup_start: None,
            targets: None,
        }
    }

    fn jitter(&mut self, range: [f64; 2]) -> f64 {
        self.rng.range(range[0], range[1])
    }

    /// The gripper pose (base frame) to act on `center` (map) with the fingers closing at
    /// `finger_yaw` (base frame).
    fn ik(&self, pt: V3, finger_yaw: f64, seed: &[f64; 7]) -> [f64; 7] {
        let rot = top_down(finger_yaw);
        self.model
            .ik(WORK_TORSO, &Iso3::new(rot, pt), seed, &STOW_ARM)
            .0
    }

    /// Whether the gripper (with `hang` metres of held object below it) stays clear of the
    /// tables along the straight joint-space path from `a` to `b`, with the base at `loc`.
    fn clear(&self, loc: [f64; 3], a: &[f64; 7], b: &[f64; 7], hang: f64) -> bool {
        let base = Iso3::planar(loc[0], loc[1], loc[2], 0.0);
        for s in 0..=10 {
            let f = s as f64 / 10.0;
            let mut q = [0.0; 7];
            for k in 0..7 {
                q[k] = a[k] + f * (b[k] - a[k]);
            }
            let p = base.apply(self.model.fk(WORK_TORSO, &q).trans);
            for t in &self.draw.tables {
                let m = 0.08;
                let over = (p[0] - t.x).abs() < t.length / 2.0 + m
                    && (p[1] - t.y).abs() < t.width / 2.0 + m;
                if over && p[2] - hang < t.height + 0.03 {
                    return false;
                }
            }
        }
        true
    }

    /// Joint moves from `from` to `to`, one group at a time in the person's preferred order
    /// (the first order that keeps the gripper clear of the tables), with pauses between.
    fn plan_posture(&mut self, loc: [f64; 3], from: [f64; 7], to: [f64; 7], hang: f64) -> Vec<Op> {
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for g in self.style.group_order {
            if g == 1 && self.style.split_reach {
                groups.push(vec![1]);
                groups.push(vec![3]);
            } else {
                groups.push(GROUPS[g].to_vec());
            }
        }
        // Try rotations of the preferred order, then reversed rotations.
        let n = groups.len();
        let mut orders: Vec<Vec<Vec<usize>>> = Vec::new();
        for r in 0..n {
            let mut o = groups.clone();
            o.rotate_left(r);
            orders.push(o.clone());
            o.reverse();
            orders.push(o);
        }
        let mut chosen: Option<Vec<Vec<usize>>> = None;
        for o in &orders {
            let mut q = from;
            let mut ok = true;
            for g in o {
                let mut next = q;
                for &k in g {
                    next[k] = to[k];
                }
                if !self.clear(loc, &q, &next, hang) {
                    ok = false;
                    break;
                }
                q = next;
            }
            if ok {
                chosen = Some(o.clone());
                break;
            }
        }
        let Some(order) = chosen else {
            // No safe one-group-at-a-time order: move everything together.
            return vec![Op::Joints {
                joints: (0..7).collect(),
                goal: to,
                speed: self.style.group_speed,
                overshoot: 0.0,
            }];
        };
        let mut ops = Vec::new();
        for g in order {
            let moving: Vec<usize> = g
                .into_iter()
                .filter(|&k| (to[k] - from[k]).abs() > 0.01)
                .collect();
            if moving.is_empty() {
                continue;
            }
            let single = moving.len() == 1;
            let speed = if single {
                self.style.joint_speed
            } else {
                self.style.group_speed * 1.5
            } * self.rng.range(0.8, 1.2);
            let overshoot = if single {
                self.style.overshoot * self.rng.uniform()
            } else {
                0.0
            };
            ops.push(Op::Joints {
                joints: moving,
                goal: to,
                speed,
                overshoot,
            });
            let p = self.jitter(self.style.joint_pause);
            ops.push(Op::Pause(p));
        }
        ops
    }

    /// With a cube in the gripper a person moves the whole arm group together (tilting the
    /// gripper one joint at a time would let the cube slide along the pads), in two or three
    /// pieces with a look in between.
    fn careful_move(&mut self, from: [f64; 7], to: [f64; 7]) -> Vec<Op> {
        let pieces = if self.rng.uniform() < 0.5 { 2 } else { 3 };
        let mut ops = Vec::new();
        for i in 1..=pieces {
            let f = i as f64 / pieces as f64;
            let mut q = [0.0; 7];
            for k in 0..7 {
                q[k] = from[k] + f * (to[k] - from[k]);
            }
            ops.push(Op::Joints {
                joints: (0..7).collect(),
                goal: q,
                speed: self.style.group_speed * self.rng.range(0.9, 1.3),
                overshoot: 0.0,
            });
            let p = self.jitter(self.style.joint_pause);
            ops.push(Op::Pause(p));
        }
        ops
    }

    /// The descent (or lift) through IK postures at the given heights above `c` (base frame).
    fn vertical(
        &mut self,
        c: V3,
        finger_yaw: f64,
        heights: &[f64],
        mut seed: [f64; 7],
        slow_last: bool,
    ) -> (Vec<Op>, [f64; 7]) {
        let mut ops = Vec::new();
        for (i, h) in heights.iter().enumerate() {
            let q = self.ik([c[0], c[1], c[2] + h], finger_yaw, &seed);
            let last = i + 1 == heights.len();
            let speed = if last && slow_last { 0.5 } else { 1.0 } * self.style.group_speed;
            ops.push(Op::Joints {
                joints: (0..7).collect(),
                goal: q,
                speed,
                overshoot: 0.0,
            });
            let p = self.jitter(self.style.joint_pause);
            ops.push(Op::Pause(p));
            seed = q;
        }
        (ops, seed)
    }

    fn plan(&mut self, obs: &Observation, t: &ActionTargets) {
        let loc = obs.loc;
        let q0 = obs.q;
        let to_base = Iso3::planar(loc[0], loc[1], loc[2], 0.0).inverse();
        let force = GripperCommand::Close {
            force: self.style.grip_force,
        };
        let mut ops = Vec::new();
        match self.kind {
            ActionKind::Move | ActionKind::Transport => {
                self.gripper = if self.kind == ActionKind::Move {
                    GripperCommand::Open
                } else {
                    force
                };
                if q0.iter().zip(STOW_ARM).any(|(a, b)| (a - b).abs() > 0.03) {
                    if self.kind == ActionKind::Move {
                        ops.extend(self.plan_posture(loc, q0, STOW_ARM, 0.0));
                    } else {
                        ops.extend(self.careful_move(q0, STOW_ARM));
                    }
                }
                let near_table = self.draw.tables.iter().any(|tb| {
                    let cx = loc[0].clamp(tb.x - tb.length / 2.0, tb.x + tb.length / 2.0);
                    let cy = loc[1].clamp(tb.y - tb.width / 2.0, tb.y + tb.width / 2.0);
                    ((cx - loc[0]).powi(2) + (cy - loc[1]).powi(2)).sqrt()
                        < self.model.base_radius + 0.25
                });
                if near_table {
                    let s = self.style.speed_levels[0];
                    ops.push(Op::Backup(self.rng.range(0.3, 0.45), s));
                    let p = self.jitter(self.style.pause_time);
                    ops.push(Op::Pause(p));
                }
                ops.push(Op::Drive);
            }
            ActionKind::Pick | ActionKind::Place => {
                let pick = self.kind == ActionKind::Pick;
                let (center, yaw_map) = if pick {
                    (t.cube_pos.unwrap_or([0.0; 3]), t.cube_yaw)
                } else {
                    let pp = t.place_point.unwrap_or([0.0; 3]);
                    (
                        [pp[0], pp[1], pp[2] + t.cube_size / 2.0 + 0.008],
                        t.cube_yaw,
                    )
                };
                let mut c = to_base.apply(center);
                c[2] += 0.008;
                let finger_yaw = if pick {
                    let rel = wrap_angle(yaw_map - loc[2]);
                    let mut fy = rel + std::f64::consts::FRAC_PI_2;
                    while fy - std::f64::consts::FRAC_PI_2 > std::f64::consts::FRAC_PI_4 {
                        fy -= std::f64::consts::FRAC_PI_2;
                    }
                    while fy - std::f64::consts::FRAC_PI_2 < -std::f64::consts::FRAC_PI_4 {
                        fy += std::f64::consts::FRAC_PI_2;
                    }
                    fy
                } else {
                    std::f64::consts::FRAC_PI_2
                };
                self.gripper = if pick { GripperCommand::Open } else { force };
                let h = self.style.approach_height;
                let q_high = self.ik([c[0], c[1], c[2] + h], finger_yaw, &q0);
                if pick {
                    ops.extend(self.plan_posture(loc, q0, q_high, 0.0));
                } else {
                    ops.extend(self.careful_move(q0, q_high));
                }
                let look = self.jitter(self.style.pause_time);
                ops.push(Op::Pause(look));
                let (down, q_at) =
                    self.vertical(c, finger_yaw, &[0.5 * h, 0.03, 0.0], q_high, true);
                ops.extend(down);
                let wait = self.style.grip_wait * self.rng.range(0.8, 1.25);
                if pick {
                    ops.push(Op::Gripper(force, wait));
                    let l = self.style.lift_height;
                    let (up, _) = self.vertical(c, finger_yaw, &[0.5 * l, l], q_at, false);
                    ops.extend(up);
                } else {
                    ops.push(Op::Gripper(GripperCommand::Open, wait));
                    let (up, _) = self.vertical(c, finger_yaw, &[0.06, 0.12], q_at, false);
                    ops.extend(up);
                }
            }
        }
        self.ops = ops;
        self.op = 0;
        self.op_started = false;
    }

    fn command(&self, v: f64, w: f64) -> RobotCommand {
        RobotCommand {
            base_v: v,
            base_omega: w,
            torso: WORK_TORSO,
            arm: self.setpoint,
            arm_velocity: None,
            gripper: self.gripper,
        }
    }

    /// Advances the current joint move; returns true when it is finished.
    fn step_joints(
        &mut self,
        obs: &Observation,
        joints: &[usize],
        goal: &[f64; 7],
        speed: f64,
        overshoot: f64,
    ) -> bool {
        let dt = self.dt;
        if !self.op_started {
            self.op_started = true;
            self.target = *goal;
            if overshoot > 0.0 {
                for &k in joints {
                    let d = goal[k] - self.setpoint[k];
                    self.target[k] = goal[k] + overshoot.min(0.3 * d.abs()) * d.signum();
                }
            }
            self.joint_phase = JointPhase::Out;
        }
        let advance = |sp: &mut [f64; 7], target: &[f64; 7], speed: f64| -> bool {
            // Constant rate for the fastest joint; the others in proportion (a group key).
            let far = joints
                .iter()
                .map(|&k| (target[k] - sp[k]).abs())
                .fold(0.0f64, f64::max);
            if far < 1e-9 {
                return true;
            }
            let step = (speed * dt / far).min(1.0);
            for &k in joints {
                sp[k] += (target[k] - sp[k]) * step;
            }
            step >= 1.0
        };
        match self.joint_phase.clone() {
            JointPhase::Out => {
                let target = self.target;
                if advance(&mut self.setpoint, &target, speed) {
                    self.joint_phase = if target != *goal {
                        JointPhase::Wait(self.style.reaction * self.rng.range(0.6, 1.2))
                    } else {
                        JointPhase::Settle(0.0)
                    };
                }
                false
            }
            JointPhase::Wait(left) => {
                self.joint_phase = if left <= dt {
                    JointPhase::Back
                } else {
                    JointPhase::Wait(left - dt)
                };
                false
            }
            JointPhase::Back => {
                if advance(&mut self.setpoint, goal, 0.5 * speed) {
                    self.joint_phase = JointPhase::Settle(0.0);
                }
                false
            }
            JointPhase::Settle(t) => {
                // Wait until the arm has caught up with the setpoint (or give up after 2 s).
                let lag = joints
                    .iter()
                    .map(|&k| (obs.q[k] - goal[k]).abs())
                    .fold(0.0f64, f64::max);
                if lag < 0.01 || t > 2.0 {
                    true
                } else {
                    self.joint_phase = JointPhase::Settle(t + dt);
                    false
                }
            }
        }
    }

    fn new_driver(&mut self, obs: &Observation, t: &ActionTargets) -> Driver {
        let g = t.base_goal;
        let pre = [g.x - 0.45 * g.yaw.cos(), g.y - 0.45 * g.yaw.sin()];
        let here = [obs.loc[0], obs.loc[1]];
        let points = plan_path(&self.draw, here, pre, self.model.base_radius, 0.15);
        Driver {
            points,
            idx: 0,
            goal: g,
            hold: (0.0, 0.0),
            hold_left: 0.0,
            look_left: 0.0,
            filt: None,
            settled: 0.0,
            retries: 0,
            backup_from: None,
            final_phase: false,
        }
    }

    /// One control step of the base driver; returns (v, w, arrived).
    fn drive(&mut self, obs: &Observation) -> (f64, f64, bool) {
        let dt = self.dt;
        let st = self.style.clone();
        let Some(mut d) = self.driver.take() else {
            return (0.0, 0.0, true);
        };
        let out = (|| {
            // A person watching the robot averages the jitter of what they see.
            let f = match d.filt {
                None => obs.loc,
                Some(f) => {
                    let a = 0.25;
                    [
                        f[0] + a * (obs.loc[0] - f[0]),
                        f[1] + a * (obs.loc[1] - f[1]),
                        wrap_angle(f[2] + a * wrap_angle(obs.loc[2] - f[2])),
                    ]
                }
            };
            d.filt = Some(f);
            let [x, y, yaw] = f;
            if let Some(from) = d.backup_from {
                // Backing away to retry the final approach.
                if ((x - from[0]).powi(2) + (y - from[1]).powi(2)).sqrt() < 0.4 {
                    return (-st.speed_levels[0], 0.0, false);
                }
                d.backup_from = None;
                d.final_phase = false;
                d.hold_left = 0.0;
                let g = d.goal;
                d.points = vec![[g.x - 0.45 * g.yaw.cos(), g.y - 0.45 * g.yaw.sin()]];
                d.idx = 0;
                return (0.0, 0.0, false);
            }
            if d.hold_left > 0.0 {
                d.hold_left -= dt;
                return (d.hold.0, d.hold.1, false);
            }
            if d.look_left > 0.0 {
                d.look_left -= dt;
                return (0.0, 0.0, false);
            }
            let react = st.reaction * self.rng.range(0.7, 1.3);
            let set = |d: &mut Driver, v: f64, w: f64, hold: f64, look: f64| {
                d.hold = (v, w);
                d.hold_left = hold;
                d.look_left = look;
                (v, w, false)
            };
            if !d.final_phase {
                if d.idx >= d.points.len() {
                    d.final_phase = true;
                    let look = self.rng.range(st.pause_time[0], st.pause_time[1]);
                    return set(&mut d, 0.0, 0.0, 0.0, look);
                }
                let [tx, ty] = d.points[d.idx];
                let (dx, dy) = (tx - x, ty - y);
                let dist = (dx * dx + dy * dy).sqrt();
                let last = d.idx + 1 == d.points.len();
                if dist < if last { 0.08 } else { 0.18 } {
                    d.idx += 1;
                    let look = if self.rng.uniform() < 0.3 {
                        self.rng.range(st.pause_time[0], st.pause_time[1])
                    } else {
                        0.0
                    };
                    return set(&mut d, 0.0, 0.0, 0.0, look);
                }
                if self.rng.uniform() < st.pause_prob {
                    let look = self.rng.range(st.pause_time[0], st.pause_time[1]);
                    return set(&mut d, 0.0, 0.0, 0.0, look);
                }
                let err = wrap_angle(dy.atan2(dx) - yaw);
                if err.abs() > 0.35 {
                    // Far off: turn in place; moderately off and with room ahead: turn while
                    // creeping forward, as people do.
                    let w = st.turn_levels[1];
                    let hold = (err.abs() / w * 0.6).clamp(0.1, react);
                    let v = if err.abs() < 0.9 && dist > 0.6 {
                        st.speed_levels[0]
                    } else {
                        0.0
                    };
                    return set(&mut d, v, w.copysign(err), hold, 0.0);
                }
                let v = if dist > 1.2 && err.abs() < 0.15 {
                    st.speed_levels[2]
                } else if dist > 0.5 {
                    st.speed_levels[1]
                } else {
                    st.speed_levels[0]
                };
                let w = if err.abs() < 0.06 {
                    0.0
                } else if err.abs() < 0.2 {
                    (0.5 * st.turn_levels[0]).copysign(err)
                } else {
                    st.turn_levels[0].copysign(err)
                };
                let hold = react.min((dist / v) * 0.5).max(0.1);
                return set(&mut d, v, w, hold, 0.0);
            }
            // The final approach: aim at the goal point, align, creep in with taps.
            let g = d.goal;
            let (c, s) = (g.yaw.cos(), g.yaw.sin());
            let (dx, dy) = (g.x - x, g.y - y);
            let along = dx * c + dy * s;
            let lateral = -dx * s + dy * c;
            let yaw_err = wrap_angle(g.yaw - yaw);
            let look = self.rng.range(0.2, 0.35);
            if along > 0.06 {
                let aim = wrap_angle(dy.atan2(dx) - yaw);
                if aim.abs() > 0.05 {
                    let w = 0.15;
                    let hold = (aim.abs() / w * 0.6).clamp(0.06, 0.4);
                    return set(&mut d, 0.0, w.copysign(aim), hold, look);
                }
                let v = if along > 0.2 { 0.12 } else { 0.05 };
                let hold = (along / v * 0.5).clamp(0.1, react);
                return set(&mut d, v, 0.0, hold, 0.0);
            }
            if lateral.abs() > 0.02 && d.retries < 2 {
                d.retries += 1;
                d.backup_from = Some([x, y]);
                return (0.0, 0.0, false);
            }
            if yaw_err.abs() > 0.012 {
                let w = 0.12;
                let hold = (yaw_err.abs() / w * 0.6).clamp(0.06, 0.3);
                d.settled = 0.0;
                return set(&mut d, 0.0, w.copysign(yaw_err), hold, look);
            }
            if along.abs() > 0.01 {
                let v = 0.04;
                let hold = (along.abs() / v * 0.6).clamp(0.06, 0.5);
                d.settled = 0.0;
                return set(&mut d, v.copysign(along), 0.0, hold, look);
            }
            d.settled += dt;
            (0.0, 0.0, d.settled > 0.4)
        })();
        self.driver = Some(d);
        out
    }
}

impl ActionController for TeleopController {
    fn start(&mut self, obs: &Observation, targets: &ActionTargets) {
        self.setpoint = obs.q;
        self.plan(obs, targets);
        if self.ops.iter().any(|o| matches!(o, Op::Drive)) {
            // The route is planned when driving starts (after stowing and backing up).
            self.driver = None;
        }
        self.targets = Some(targets.clone());
    }

    fn step(&mut self, obs: &Observation) -> ControlOutput {
        loop {
            let Some(op) = self.ops.get(self.op).cloned() else {
                return ControlOutput {
                    command: self.command(0.0, 0.0),
                    done: true,
                };
            };
            let (v, w, finished) = match op {
                Op::Pause(t) | Op::Gripper(_, t) => {
                    if !self.op_started {
                        self.op_started = true;
                        self.wait_left = t;
                        if let Op::Gripper(g, _) = op {
                            self.gripper = g;
                        }
                    }
                    self.wait_left -= self.dt;
                    (0.0, 0.0, self.wait_left <= 0.0)
                }
                Op::Joints {
                    ref joints,
                    goal,
                    speed,
                    overshoot,
                } => {
                    let done = self.step_joints(obs, joints, &goal, speed, overshoot);
                    (0.0, 0.0, done)
                }
                Op::Backup(dist, speed) => {
                    let here = [obs.odom[0], obs.odom[1]];
                    let from = *self.backup_start.get_or_insert(here);
                    let gone = ((here[0] - from[0]).powi(2) + (here[1] - from[1]).powi(2)).sqrt();
                    if gone >= dist {
                        self.backup_start = None;
                        (0.0, 0.0, true)
                    } else {
                        (-speed, 0.0, false)
                    }
                }
                Op::Drive => {
                    if self.driver.is_none() {
                        let t = self.targets.clone().expect("started");
                        self.driver = Some(self.new_driver(obs, &t));
                    }
                    self.drive(obs)
                }
            };
            if finished {
                self.op += 1;
                self.op_started = false;
                if matches!(op, Op::Pause(_) | Op::Joints { .. } | Op::Gripper(..)) {
                    // Zero-length bookkeeping: go straight on to the next op this step.
                    continue;
                }
            }
            return ControlOutput {
                command: self.command(v, w),
                done: false,
            };
        }
    }
}

/// Makes the scripted teleoperator of each action of one demo.
pub struct TeleopFactory {
    model: RobotModel,
    style: TeleopStyle,
    rng: Rng,
    dt: f64,
}

impl TeleopFactory {
    /// The operator of the demo with seed `seed` (style and timing depend on nothing else).
    pub fn new(model: RobotModel, seed: u64, dt: f64) -> Self {
        TeleopFactory::with_grip(model, seed, dt, DEFAULT_GRIP_RANGE)
    }

    /// The operator of the demo with seed `seed`, gripping with a force drawn from `grip` (N,
    /// lower and upper bound); the same person as [`TeleopFactory::new`] otherwise.
    pub fn with_grip(model: RobotModel, seed: u64, dt: f64, grip: [f64; 2]) -> Self {
        let mut s = Rng::new(derive_seed(seed, "teleop-style"));
        TeleopFactory {
            model,
            style: TeleopStyle::draw_with_grip(&mut s, grip),
            rng: Rng::new(derive_seed(seed, "teleop-actions")),
            dt,
        }
    }

    /// The person's style in this demo.
    pub fn style(&self) -> &TeleopStyle {
        &self.style
    }
}

impl ControllerFactory for TeleopFactory {
    fn make(
        &mut self,
        index: usize,
        targets: &ActionTargets,
        draw: &EpisodeDraw,
    ) -> Box<dyn ActionController> {
        let rng = Rng::new(derive_seed(self.rng.next_u64(), &format!("action-{index}")));
        Box::new(TeleopController::new(
            targets.kind,
            self.style.clone(),
            rng,
            self.model.clone(),
            draw.clone(),
            self.dt,
        ))
    }
}

/// The time limit of one teleoperated action (s): people are slower than scripts.
pub const DEMO_ACTION_TIMEOUT: f64 = 150.0;

/// Settings of `planguard demo` (use `Default` and struct update syntax).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoConfig {
    /// Number of demos (indices `0..count`).
    pub count: u64,
    /// Base seed: demo `i` uses `episode_seed(seed, i)` for its scene and its operator.
    pub seed: u64,
    /// World and supervisor settings (the skill timeout is raised to [`DEMO_ACTION_TIMEOUT`]).
    pub episode: EpisodeConfig,
    /// Worker threads (0 = all cores).
    pub jobs: usize,
    /// Scenario file, recorded in each demo's `extra`.
    pub scenario_file: Option<PathBuf>,
    /// Task file, recorded in each demo's `extra`.
    pub task_file: Option<PathBuf>,
    /// How many times the operator redoes a failed demo (0: every demo is kept as it came out,
    /// the default). A person recording demonstrations watches the robot and does a failed one
    /// again; attempt `k > 0` of demo `i` draws its physics and its operator from
    /// `derive_seed(episode_seed(seed, i), "redo-k")`, so demo `i` still depends only on
    /// `(seed, i, redo_failed)`. Every attempt is kept (unless `drop_failed_attempts`): the
    /// failed ones are data too, labelled *failure* with the action that failed (the paper's
    /// demos are "labeled as either success or failure"), and the attempt that ended the demo
    /// follows them. With redos and failed attempts kept, attempt `k` of demo `i` is episode
    /// `i * (redo_failed + 1) + k` ([`demo_episode_index`]); otherwise demo `i` is episode `i`.
    pub redo_failed: u32,
    /// Keep only the attempt that ended each demo (the behaviour before failed attempts were
    /// kept; an ablation).
    pub drop_failed_attempts: bool,
    /// The range the operators' grip force is drawn from (N, lower and upper bound, within
    /// the fingers' 60 N); `None` is [`DEFAULT_GRIP_RANGE`]. The learned controllers grip as
    /// the demos did, so this is how a plan is taught a firmer grip (see [`FIRM_GRIP_RANGE`]).
    pub grip_force: Option<[f64; 2]>,
}

impl Default for DemoConfig {
    fn default() -> Self {
        DemoConfig {
            count: 10,
            seed: 0,
            episode: EpisodeConfig::default(),
            jobs: 0,
            scenario_file: None,
            task_file: None,
            redo_failed: 0,
            drop_failed_attempts: false,
            grip_force: None,
        }
    }
}

pub use planguard_data::demo_episode_index;

/// The seed of attempt `attempt` of the demo whose first attempt has seed `seed`
/// ([`DemoConfig::redo_failed`]).
pub fn demo_attempt_seed(seed: u64, attempt: u32) -> u64 {
    if attempt == 0 {
        seed
    } else {
        derive_seed(seed, &format!("redo-{attempt}"))
    }
}

/// The episode configuration of a demo.
pub fn demo_episode_config(base: &EpisodeConfig) -> EpisodeConfig {
    let mut e = base.clone();
    e.record_steps = true;
    e.perturb_scale = 0.0;
    e.stop_on_failure = false;
    e.skills.timeout = e.skills.timeout.max(DEMO_ACTION_TIMEOUT);
    e
}

/// The grip range of a recording: `grip` checked (finite, `0 < lower <= upper <= 60` N, the
/// fingers' limit), or [`DEFAULT_GRIP_RANGE`].
fn check_grip_range(grip: Option<[f64; 2]>) -> Result<[f64; 2]> {
    let Some([lo, hi]) = grip else {
        return Ok(DEFAULT_GRIP_RANGE);
    };
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= MAX_GRIP_FORCE) {
        return Err(CollectError::InvalidArgument {
            what: "--grip-force".into(),
            problem: format!(
                "must be two forces LOW,HIGH in newtons with 0 < LOW <= HIGH <= \
                 {MAX_GRIP_FORCE} (the fingers' limit), got {lo},{hi}"
            ),
        });
    }
    Ok([lo, hi])
}

/// Records `cfg.count` scripted-teleoperator demos into the demo dataset at `out` (created or
/// resumed). Visible labels are unlabelled, truth labels come from the runner's action index,
/// and each demo carries the supervisor's verdict as the user's. A failed demo is redone up to
/// [`DemoConfig::redo_failed`] times, and each failed attempt is kept before the attempt that
/// ended the demo (labelled *failure*, with `failed_action` in its `extra`); one still failed
/// after the last redo is kept as a failure.
pub fn record_demos(
    model: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    out: &Path,
    cfg: &DemoConfig,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<CollectReport> {
    check_count("--count", cfg.count)?;
    let grip = check_grip_range(cfg.grip_force)?;
    task.validate(scenario)?;
    let ecfg = demo_episode_config(&cfg.episode);
    let layout = FeatureLayout::new(ecfg.world.object_perception);
    let info = dataset_info(&layout, ecfg.world.control_hz, true);
    let writer = DatasetWriter::open_or_create(out, info.clone())?;
    let keep_failed = cfg.redo_failed > 0 && !cfg.drop_failed_attempts;
    check_same_collection(
        out,
        &writer,
        &task.name,
        &scenario.name,
        &[
            ("collector", serde_json::json!("scripted_teleoperator")),
            ("base_seed", serde_json::json!(cfg.seed)),
            // Absent (null) in demos recorded without redos, as before this setting existed.
            (
                "redo_failed",
                if cfg.redo_failed > 0 {
                    serde_json::json!(cfg.redo_failed)
                } else {
                    serde_json::Value::Null
                },
            ),
            // Absent (null) at the default grip, as before this setting existed.
            (
                "grip_force",
                cfg.grip_force
                    .map_or(serde_json::Value::Null, |g| serde_json::json!(g)),
            ),
            (
                "failed_attempts_kept",
                if cfg.redo_failed > 0 {
                    serde_json::json!(keep_failed)
                } else {
                    serde_json::Value::Null
                },
            ),
        ],
    )?;
    let index_of = |i: u64, k: u32| {
        if keep_failed {
            demo_episode_index(i, k, cfg.redo_failed)
        } else {
            i
        }
    };
    // A demo is done when the attempt that ended it is written: a successful one, or the last.
    let ended = |i: u64| {
        if !keep_failed {
            return writer.contains(i);
        }
        (0..=cfg.redo_failed).any(|k| {
            writer.episode_meta(index_of(i, k)).is_some_and(|m| {
                m.verdict == Some(planguard_data::DemoVerdict::Success) || k == cfg.redo_failed
            })
        })
    };
    let todo: Vec<u64> = (0..cfg.count).filter(|&i| !ended(i)).collect();
    let total = todo.len() as u64;
    let (sim, not_written) =
        run_parallel(&writer, &todo, cfg.jobs, &|n| progress(n, total), &|i| {
            let first = episode_seed(cfg.seed, i as usize);
            let mut made_all = Vec::new();
            for attempt in 0..=cfg.redo_failed {
                let seed = demo_attempt_seed(first, attempt);
                let mut f =
                    TeleopFactory::with_grip(model.clone(), seed, ecfg.world.control_dt(), grip);
                let style = serde_json::to_value(f.style()).unwrap_or_default();
                let rec = run_episode(model, scenario, task, seed, &ecfg, &mut f, None)?;
                let failed = rec.any_failure() || rec.actions.len() < task.actions.len();
                let last = !failed || attempt >= cfg.redo_failed;
                let index = index_of(i, attempt);
                if (last || keep_failed) && !writer.contains(index) {
                    made_all.push(made(&rec, index, || {
                        demo_episode(&rec, task, &info, cfg, scenario, i, index, attempt, style)
                    })?);
                }
                if last {
                    break;
                }
            }
            Ok(made_all)
        })?;
    writer.finish()?;
    report(out, total, cfg.count - total, sim, not_written)
}

/// The episode of one attempt of demo `demo` (see [`record_demos`]).
#[allow(clippy::too_many_arguments)]
fn demo_episode(
    rec: &planguard_sim::EpisodeRecord,
    task: &Task,
    info: &planguard_data::DatasetInfo,
    cfg: &DemoConfig,
    scenario: &Scenario,
    demo: u64,
    index: u64,
    attempt: u32,
    style: serde_json::Value,
) -> Result<planguard_data::Episode> {
    let mut extra = serde_json::Map::new();
    extra.insert(
        "collector".into(),
        serde_json::json!("scripted_teleoperator"),
    );
    extra.insert("base_seed".into(), serde_json::json!(cfg.seed));
    extra.insert("teleop_style".into(), style);
    extra.insert("verdict_source".into(), serde_json::json!("supervisor"));
    if let Some(g) = cfg.grip_force {
        extra.insert("grip_force".into(), serde_json::json!(g));
    }
    if cfg.redo_failed > 0 {
        extra.insert("redo_failed".into(), serde_json::json!(cfg.redo_failed));
        extra.insert("redo_attempt".into(), serde_json::json!(attempt));
        extra.insert("demo".into(), serde_json::json!(demo));
        extra.insert(
            "failed_attempts_kept".into(),
            serde_json::json!(!cfg.drop_failed_attempts),
        );
    }
    // What a person watching would say failed: the first action that did not work.
    if let Some(a) = rec.actions.iter().find(|a| !a.success) {
        extra.insert("failed_action".into(), serde_json::json!(a.name));
    }
    file_extra(&mut extra, &cfg.scenario_file, &cfg.task_file);
    record_to_episode(
        rec,
        task,
        info,
        RecordSource {
            episode_index: index,
            kind: EpisodeKind::Demo,
            scenario: scenario.name.clone(),
            extra,
        },
    )
}
