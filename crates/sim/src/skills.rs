//! Nominal scripted controllers for move, pick, transport and place, behind the
//! [`ActionController`] trait that learned (DMP) controllers implement too.
//!
//! Controllers read only the [`Observation`] (localisation, joints, fingers) and the
//! [`ActionTargets`] computed from the map (the episode draw as planned: where the tables and
//! cubes were put, not where they are now).
//!
//! Why one file this long (about 1170 lines of code, 110 of tests): the four scripted skills share
//! their motion helpers (approach, reach, the grasp's phases) and one tuning struct,
//! `SkillParams`, that a scenario and the teleoperator both read.

use crate::math::{add, norm, sub, wrap_angle, Iso3, V3};
use crate::rng::Rng;
use crate::robot::{top_down, RobotModel};
use crate::scenario::{EpisodeDraw, Pose2, Side, TableDraw};
use crate::sensors::Observation;
use crate::task::{ActionKind, Task};
use crate::world::{GripperCommand, RobotCommand, STOW_ARM, WORK_TORSO};
use serde::{Deserialize, Serialize};

/// Parameters of the scripted skills. Perturb them (see [`SkillParams::perturbed`]) for random
/// executions; every field has a physical meaning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillParams {
    /// Cruise speed of the base (m/s).
    pub base_speed: f64,
    /// Top rotation rate of the base (rad/s).
    pub base_turn: f64,
    /// Position tolerance at which the base controller considers itself arrived (m, as
    /// localised).
    pub arrive_tol: f64,
    /// Heading tolerance at arrival (rad).
    pub arrive_yaw_tol: f64,
    /// Distance from the base centre to the object or place point at the work pose (m).
    pub reach: f64,
    /// Offset added to the base goal (x, y in the goal frame, yaw) (m, m, rad).
    pub goal_offset: [f64; 3],
    /// Height above the grasp / place pose where the descent starts (m).
    pub approach_height: f64,
    /// Lift after grasping (m).
    pub lift_height: f64,
    /// Gap kept between the cube's top and the palm when grasping (m): sets how deep the
    /// fingers go (gripper_link ends `size/2 - palm_offset + palm_gap` above the cube centre).
    pub palm_gap: f64,
    /// Extra height of the grasp (m; perturbations).
    pub grasp_dz: f64,
    /// Horizontal offset of the grasp from the cube centre (x, y in the base frame) (m).
    pub grasp_offset: [f64; 2],
    /// Vertical speed of the descent and the lift (m/s).
    pub descend_speed: f64,
    /// Commanded grip force (N, at most 60).
    pub grip_force: f64,
    /// Time given to the fingers to close (s).
    pub close_time: f64,
    /// Gap between the cube's bottom and the table top at release (m).
    pub release_clearance: f64,
    /// Offset of the place point (x, y in the base frame) (m).
    pub place_offset: [f64; 2],
    /// Time waited after opening before retreating (s).
    pub release_time: f64,
    /// Fraction of the joint velocity limits used for arm motions.
    pub arm_speed: f64,
    /// Give up after this many seconds (the action then ends as timed out).
    pub timeout: f64,
}

impl Default for SkillParams {
    fn default() -> Self {
        Self {
            base_speed: 0.5,
            base_turn: 0.8,
            arrive_tol: 0.012,
            arrive_yaw_tol: 0.012,
            reach: 0.62,
            goal_offset: [0.0; 3],
            approach_height: 0.12,
            lift_height: 0.15,
            palm_gap: 0.010,
            grasp_dz: 0.0,
            grasp_offset: [0.0; 2],
            descend_speed: 0.06,
            grip_force: 10.0,
            close_time: 0.8,
            release_clearance: 0.008,
            place_offset: [0.0; 2],
            release_time: 0.6,
            arm_speed: 0.4,
            timeout: 60.0,
        }
    }
}

impl SkillParams {
    /// A randomly perturbed copy for random executions: `scale` = 1 gives deviations that make
    /// each action fail roughly a third to a half of the time (offsets of 1-2 cm, grip force
    /// +-40 %, speeds +-25-40 %); 0 returns the nominal parameters.
    pub fn perturbed(&self, rng: &mut Rng, scale: f64) -> SkillParams {
        let mut p = self.clone();
        let mut g = |s: f64| scale * s * rng.normal();
        p.base_speed = (p.base_speed * (1.0 + g(0.25))).clamp(0.1, 1.0);
        p.goal_offset = [g(0.02), g(0.02), g(0.02)];
        p.grasp_offset = [g(0.015), g(0.015)];
        p.grasp_dz += g(0.01);
        p.grip_force = (p.grip_force * (1.0 + g(0.4))).clamp(1.0, crate::world::MAX_GRIP_FORCE);
        p.lift_height = (p.lift_height + g(0.04)).max(0.0);
        p.descend_speed = (p.descend_speed * (1.0 + g(0.4))).clamp(0.01, 0.3);
        p.release_clearance = (p.release_clearance + g(0.02).abs()).max(0.0);
        p.place_offset = [g(0.02), g(0.02)];
        p.arm_speed = (p.arm_speed * (1.0 + g(0.3))).clamp(0.1, 1.0);
        p
    }
}

/// Where an action should go, computed from the map (the episode draw) and the task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionTargets {
    /// The action kind.
    pub kind: ActionKind,
    /// The action's display name (e.g. `move_2`).
    pub name: String,
    /// The scene object named by the task.
    pub target: String,
    /// The table involved (the target table, or the table the picked cube stands on).
    pub table: String,
    /// Base work pose in front of the table (map).
    pub base_goal: Pose2,
    /// The cube to pick or the cube carried (planned pose: centre).
    pub cube: Option<String>,
    /// Planned cube centre (map) for pick.
    pub cube_pos: Option<V3>,
    /// Planned cube yaw for pick.
    pub cube_yaw: f64,
    /// Cube edge length.
    pub cube_size: f64,
    /// Place point on the table top (map; z = table height) for place.
    pub place_point: Option<V3>,
}

fn approach_yaw(side: Side) -> f64 {
    match side {
        Side::MinusX => 0.0,
        Side::PlusX => std::f64::consts::PI,
        Side::MinusY => std::f64::consts::FRAC_PI_2,
        Side::PlusY => -std::f64::consts::FRAC_PI_2,
    }
}

fn half_depth(t: &TableDraw) -> f64 {
    match t.approach {
        Side::MinusX | Side::PlusX => t.length / 2.0,
        _ => t.width / 2.0,
    }
}

/// The default place point of a table: 0.15 m in from the approach edge, on its centre line,
/// plus the task's offset.
pub fn place_point(t: &TableDraw, offset: [f64; 2]) -> V3 {
    let yaw = approach_yaw(t.approach);
    let (c, s) = (yaw.cos(), yaw.sin());
    let inward = (half_depth(t) - 0.15).max(0.0);
    [
        t.x - c * inward + offset[0],
        t.y - s * inward + offset[1],
        t.height,
    ]
}

/// The base work pose to act on `point` on table `t`: facing the table, `reach` from the point
/// but keeping the footprint clear of the table edge.
pub fn work_pose(t: &TableDraw, point: V3, reach: f64, base_radius: f64) -> Pose2 {
    let yaw = approach_yaw(t.approach);
    let (c, s) = (yaw.cos(), yaw.sin());
    let edge = [t.x - c * half_depth(t), t.y - s * half_depth(t)];
    let along_point = point[0] * c + point[1] * s;
    let along_edge = edge[0] * c + edge[1] * s;
    let along = (along_point - reach).min(along_edge - base_radius - 0.06);
    let lateral = -point[0] * s + point[1] * c;
    Pose2 {
        x: along * c - lateral * s,
        y: along * s + lateral * c,
        yaw,
    }
}

impl ActionTargets {
    /// Targets of action `index` of `task` in the map `draw`. Move targets look ahead to the next
    /// pick (to line up with the cube) and transport targets to the next place.
    pub fn compute(
        task: &Task,
        index: usize,
        draw: &EpisodeDraw,
        model: &RobotModel,
        params: &SkillParams,
    ) -> ActionTargets {
        let a = &task.actions[index];
        let r = model.base_radius;
        let mut t = ActionTargets {
            kind: a.kind,
            name: a.display_name(),
            target: a.target.clone(),
            table: a.target.clone(),
            base_goal: Pose2::default(),
            cube: None,
            cube_pos: None,
            cube_yaw: 0.0,
            cube_size: 0.05,
            place_point: None,
        };
        // The cube involved: the target of a pick, else the last pick before this action.
        let cube_name = if a.kind == ActionKind::Pick {
            Some(a.target.clone())
        } else if a.kind == ActionKind::Move {
            task.actions[index..]
                .iter()
                .find(|b| b.kind == ActionKind::Pick)
                .map(|b| b.target.clone())
        } else {
            task.actions[..index]
                .iter()
                .rev()
                .find(|b| b.kind == ActionKind::Pick)
                .map(|b| b.target.clone())
        };
        if let Some(c) = cube_name.as_ref().and_then(|n| draw.cube(n)) {
            t.cube = Some(c.name.clone());
            t.cube_size = c.size;
            if a.kind == ActionKind::Pick || a.kind == ActionKind::Move {
                t.cube_pos = Some([c.x, c.y, c.z]);
                t.cube_yaw = c.yaw;
            }
            if a.kind == ActionKind::Pick {
                t.table = c.table.clone();
            }
        }
        let Some(table) = draw.table(&t.table) else {
            return t;
        };
        let point = match a.kind {
            ActionKind::Move | ActionKind::Pick => {
                t.cube_pos.unwrap_or([table.x, table.y, table.height])
            }
            ActionKind::Transport | ActionKind::Place => {
                let off = if a.kind == ActionKind::Place {
                    a.offset
                } else {
                    task.actions[index..]
                        .iter()
                        .find(|b| b.kind == ActionKind::Place)
                        .and_then(|b| b.offset)
                };
                place_point(table, off.unwrap_or([0.0; 2]))
            }
        };
        if a.kind == ActionKind::Place {
            t.place_point = Some(point);
        }
        // The nominal work pose: what the supervisor judges against. A controller's own
        // deviations (SkillParams::goal_offset) are applied inside the controller.
        t.base_goal = work_pose(table, point, params.reach, r);
        t
    }
}

/// Names of the goal features ([`ActionTargets::goal_features`]), in order: what a detector
/// that knows the action's goal reads after the state features.
pub const GOAL_FEATURES: [&str; 3] = ["goal_dx", "goal_dy", "goal_dyaw"];

/// The scale of [`ActionTargets::goal_features`]' compression: 1 cm (and 0.01 rad).
pub const GOAL_FEATURE_SCALE: f64 = 0.01;

impl ActionTargets {
    /// The action's goal seen from the robot's own pose estimate `loc` (map x, y, yaw from
    /// localisation): the base work pose from the map (`base_goal`) in the robot's frame
    /// (forward, left) and the heading still to turn (wrapped), each compressed as
    /// `sign(d) ln(1 + |d| / GOAL_FEATURE_SCALE)`.
    ///
    /// Why: a detector that reads only the state cannot tell a move that stopped a few
    /// centimetres short of its work pose from one that arrived, nor a table in another place
    /// from a failure; against the goal both are plain. The compression is there because what
    /// matters is centimetres near the goal (the supervisor's tolerance is 3 cm and 0.04 rad)
    /// but metres on the way: in metres, standardised over whole episodes, a 3 cm miss would be
    /// a hundredth of a standard deviation. Computed from the map and the sensors only (never
    /// the true pose).
    pub fn goal_features(&self, loc: [f64; 3]) -> [f64; 3] {
        let g = self.base_goal;
        let (dx, dy) = (g.x - loc[0], g.y - loc[1]);
        let (c, s) = (loc[2].cos(), loc[2].sin());
        let squash = |d: f64| d.signum() * (d.abs() / GOAL_FEATURE_SCALE).ln_1p();
        [
            squash(c * dx + s * dy),
            squash(-s * dx + c * dy),
            squash(wrap_angle(g.yaw - loc[2])),
        ]
    }
}

/// A goal pose shifted by (x, y) in its own frame and turned by yaw.
pub fn offset_goal(g: Pose2, off: [f64; 3]) -> Pose2 {
    let (c, s) = (g.yaw.cos(), g.yaw.sin());
    Pose2 {
        x: g.x + off[0] * c - off[1] * s,
        y: g.y + off[0] * s + off[1] * c,
        yaw: wrap_angle(g.yaw + off[2]),
    }
}

/// Waypoints through the doorway when `from` and `to` are on different sides of the room wall.
pub fn door_route(draw: &EpisodeDraw, from: [f64; 2], to: [f64; 2]) -> Vec<[f64; 2]> {
    let r = &draw.room;
    let inside = |p: [f64; 2]| p[0] > r.x_min && p[0] < r.x_max && p[1] > r.y_min && p[1] < r.y_max;
    if inside(from) == inside(to) {
        return Vec::new();
    }
    let (door, n): ([f64; 2], [f64; 2]) = match r.door_wall.as_str() {
        "x_min" => ([r.x_min, r.door_center], [1.0, 0.0]),
        "x_max" => ([r.x_max, r.door_center], [-1.0, 0.0]),
        "y_min" => ([r.door_center, r.y_min], [0.0, 1.0]),
        _ => ([r.door_center, r.y_max], [0.0, -1.0]),
    };
    let d = 0.7;
    let outside_pt = [door[0] - n[0] * d, door[1] - n[1] * d];
    let inside_pt = [door[0] + n[0] * d, door[1] + n[1] * d];
    if inside(to) {
        vec![outside_pt, inside_pt]
    } else {
        vec![inside_pt, outside_pt]
    }
}

/// What a controller returns each control step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlOutput {
    /// The command to apply.
    pub command: RobotCommand,
    /// The controller considers the action finished.
    pub done: bool,
}

/// A closed-loop controller for one action. `start` is called once with the first observation
/// of the action; `step` once per control step until it reports `done`.
pub trait ActionController: Send {
    /// Starts the action.
    fn start(&mut self, obs: &Observation, targets: &ActionTargets);
    /// One control step.
    fn step(&mut self, obs: &Observation) -> ControlOutput;
}

/// Drives the base along waypoints to a goal pose using the localisation estimate.
#[derive(Debug, Clone)]
struct BaseDriver {
    points: Vec<[f64; 2]>,
    goal: Pose2,
    idx: usize,
    phase: u8,
    settle: usize,
    filt: Option<[f64; 3]>,
    backup: f64,
    backup_from: Option<[f64; 2]>,
}

impl BaseDriver {
    fn new(obs: &Observation, goal: Pose2, draw_route: Vec<[f64; 2]>, backup: f64) -> Self {
        let g = goal;
        let pre = [g.x - 0.4 * g.yaw.cos(), g.y - 0.4 * g.yaw.sin()];
        let mut points = draw_route;
        let here = [obs.loc[0], obs.loc[1]];
        if norm([pre[0] - here[0], pre[1] - here[1], 0.0]) > 0.1 {
            points.push(pre);
        }
        let _ = here;
        Self {
            points,
            goal: g,
            idx: 0,
            phase: 0,
            settle: 0,
            filt: None,
            backup,
            backup_from: None,
        }
    }

    /// Returns (v, omega, arrived).
    fn step(&mut self, obs: &Observation, p: &SkillParams) -> (f64, f64, bool) {
        let f = match self.filt {
            None => obs.loc,
            Some(f) => {
                let a = 0.3;
                [
                    f[0] + a * (obs.loc[0] - f[0]),
                    f[1] + a * (obs.loc[1] - f[1]),
                    wrap_angle(f[2] + a * wrap_angle(obs.loc[2] - f[2])),
                ]
            }
        };
        self.filt = Some(f);
        let [x, y, yaw] = f;
        let turn = |err: f64| (2.0 * err).clamp(-p.base_turn, p.base_turn);
        if self.backup > 0.0 {
            // Back away from the table first (straight, slowly).
            let from = *self.backup_from.get_or_insert([x, y]);
            if dist2(from, [x, y]) < self.backup {
                return (-0.2, 0.0, false);
            }
            self.backup = 0.0;
        }
        if self.idx < self.points.len() {
            let [tx, ty] = self.points[self.idx];
            let (dx, dy) = (tx - x, ty - y);
            let dist = (dx * dx + dy * dy).sqrt();
            if dist < 0.12 {
                self.idx += 1;
                return self.step_again(obs, p);
            }
            let err = wrap_angle(dy.atan2(dx) - yaw);
            if err.abs() > 0.4 {
                return (0.0, turn(err), false);
            }
            let v = p.base_speed.min(0.8 * dist + 0.08) * (1.0 - err.abs() / 0.8);
            return (v, turn(err), false);
        }
        let g = self.goal;
        let (dx, dy) = (g.x - x, g.y - y);
        let along = dx * g.yaw.cos() + dy * g.yaw.sin();
        let dist = (dx * dx + dy * dy).sqrt();
        match self.phase {
            0 => {
                // Final straight approach: steer to the goal point, slow down near it.
                if along < 0.003 || dist < 0.003 {
                    self.phase = 1;
                    return (0.0, 0.0, false);
                }
                let err = if dist > 0.05 {
                    wrap_angle(dy.atan2(dx) - yaw)
                } else {
                    0.0
                };
                if err.abs() > 0.5 {
                    return (0.0, turn(err), false);
                }
                let v = (0.8 * along).clamp(0.03, p.base_speed.min(0.3));
                (v, turn(err), false)
            }
            1 => {
                let err = wrap_angle(g.yaw - yaw);
                if err.abs() < p.arrive_yaw_tol {
                    self.phase = 2;
                    return (0.0, 0.0, false);
                }
                (
                    0.0,
                    (1.5 * err)
                        .clamp(-p.base_turn, p.base_turn)
                        .abs()
                        .max(0.04)
                        .copysign(err),
                    false,
                )
            }
            _ => {
                self.settle += 1;
                (0.0, 0.0, self.settle > 15)
            }
        }
    }

    fn step_again(&mut self, obs: &Observation, p: &SkillParams) -> (f64, f64, bool) {
        let saved = self.filt;
        self.filt = None;
        let out = self.step(obs, p);
        if self.filt.is_none() {
            self.filt = saved;
        }
        out
    }
}

/// A timed joint-space segment with a settle check.
#[derive(Debug, Clone)]
struct Segment {
    from: [f64; 7],
    to: [f64; 7],
    duration: f64,
    t: f64,
}

impl Segment {
    fn new(
        model: &RobotModel,
        from: [f64; 7],
        to: [f64; 7],
        speed_frac: f64,
        min_duration: f64,
    ) -> Self {
        let mut d: f64 = min_duration;
        for (k, j) in model.arm_joints().iter().enumerate() {
            d = d.max((to[k] - from[k]).abs() / (j.velocity * speed_frac));
        }
        Self {
            from,
            to,
            duration: d,
            t: 0.0,
        }
    }
    fn target(&mut self, dt: f64) -> ([f64; 7], bool) {
        self.t += dt;
        let s = (self.t / self.duration).min(1.0);
        let s = s * s * (3.0 - 2.0 * s);
        let mut q = [0.0; 7];
        for k in 0..7 {
            q[k] = self.from[k] + s * (self.to[k] - self.from[k]);
        }
        (q, self.t >= self.duration)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Drive,
    Arm(usize),
    Wait(f64),
    Done,
}

/// The nominal scripted controller of one action kind.
pub struct ScriptedController {
    kind: ActionKind,
    params: SkillParams,
    model: RobotModel,
    draw: EpisodeDraw,
    driver: Option<BaseDriver>,
    segments: Vec<(Segment, GripperCommand, f64)>,
    seg: usize,
    phase: Phase,
    gripper: GripperCommand,
    hold: [f64; 7],
    elapsed: f64,
    dt: f64,
}

impl ScriptedController {
    /// A controller for `kind` with `params`, for a robot `model` in the map `draw`, at control
    /// period `dt` (s).
    pub fn new(
        kind: ActionKind,
        params: SkillParams,
        model: RobotModel,
        draw: EpisodeDraw,
        dt: f64,
    ) -> Self {
        Self {
            kind,
            params,
            model,
            draw,
            driver: None,
            segments: Vec::new(),
            seg: 0,
            phase: Phase::Done,
            gripper: GripperCommand::Open,
            hold: STOW_ARM,
            elapsed: 0.0,
            dt,
        }
    }

    fn plan_arm(&mut self, obs: &Observation, t: &ActionTargets) {
        let p = &self.params;
        let loc = Iso3::planar(obs.loc[0], obs.loc[1], obs.loc[2], 0.0).inverse();
        let torso = WORK_TORSO;
        let force = GripperCommand::Close {
            force: p.grip_force,
        };
        let (center, yaw_map, open_first) = match self.kind {
            ActionKind::Pick => (t.cube_pos.unwrap_or([0.0; 3]), t.cube_yaw, true),
            _ => {
                let pp = t.place_point.unwrap_or([0.0; 3]);
                let z = pp[2] + t.cube_size / 2.0 + p.release_clearance;
                ([pp[0], pp[1], z], t.cube_yaw, false)
            }
        };
        let mut c = loc.apply(center);
        let off = if self.kind == ActionKind::Pick {
            p.grasp_offset
        } else {
            p.place_offset
        };
        c[0] += off[0];
        c[1] += off[1];
        c[2] += grasp_height(&self.model, t.cube_size, p);
        // Close the fingers across the cube face closest to the base's y axis.
        let rel_yaw = wrap_angle(yaw_map - obs.loc[2]);
        let mut finger_yaw = rel_yaw + std::f64::consts::FRAC_PI_2;
        while finger_yaw - std::f64::consts::FRAC_PI_2 > std::f64::consts::FRAC_PI_4 {
            finger_yaw -= std::f64::consts::FRAC_PI_2;
        }
        while finger_yaw - std::f64::consts::FRAC_PI_2 < -std::f64::consts::FRAC_PI_4 {
            finger_yaw += std::f64::consts::FRAC_PI_2;
        }
        if self.kind != ActionKind::Pick {
            finger_yaw = std::f64::consts::FRAC_PI_2;
        }
        let rot = top_down(finger_yaw);
        let ik =
            |pt: V3, seed: &[f64; 7]| self.model.ik(torso, &Iso3::new(rot, pt), seed, &STOW_ARM).0;
        let above = add(c, [0.0, 0.0, p.approach_height]);
        let q_above = ik(above, &obs.q);
        // Descent in 1 cm steps, solved from the previous solution (a straight vertical line).
        let steps = (p.approach_height / 0.01).ceil().max(1.0) as usize;
        let mut path = vec![q_above];
        for i in 1..=steps {
            let z = above[2] - p.approach_height * i as f64 / steps as f64;
            let q = ik([c[0], c[1], z], path.last().expect("non-empty"));
            path.push(q);
        }
        let q_at = *path.last().expect("non-empty");
        let seg_time = 0.01 / p.descend_speed.max(1e-3);
        let mut segs = Vec::new();
        let pre_grip = if open_first {
            GripperCommand::Open
        } else {
            force
        };
        segs.push((
            Segment::new(&self.model, obs.q, q_above, p.arm_speed, 0.5),
            pre_grip,
            0.0,
        ));
        for w in path.windows(2) {
            segs.push((
                Segment::new(&self.model, w[0], w[1], 1.0, seg_time),
                pre_grip,
                0.0,
            ));
        }
        let post_grip = if open_first {
            force
        } else {
            GripperCommand::Open
        };
        let wait = if open_first {
            p.close_time
        } else {
            p.release_time
        };
        segs.push((
            Segment::new(&self.model, q_at, q_at, 1.0, 0.0),
            post_grip,
            wait,
        ));
        let lift = if open_first {
            p.lift_height
        } else {
            p.approach_height
        };
        let lsteps = (lift / 0.01).ceil().max(1.0) as usize;
        let mut prev = q_at;
        for i in 1..=lsteps {
            let z = c[2] + lift * i as f64 / lsteps as f64;
            let q = ik([c[0], c[1], z], &prev);
            segs.push((
                Segment::new(&self.model, prev, q, 1.0, seg_time),
                post_grip,
                0.0,
            ));
            prev = q;
        }
        segs.push((
            Segment::new(&self.model, prev, prev, 1.0, 0.0),
            post_grip,
            0.3,
        ));
        self.segments = segs;
        self.seg = 0;
        self.phase = Phase::Arm(0);
    }
}

impl ActionController for ScriptedController {
    fn start(&mut self, obs: &Observation, t: &ActionTargets) {
        self.elapsed = 0.0;
        self.hold = obs.q;
        match self.kind {
            ActionKind::Move | ActionKind::Transport => {
                let g = offset_goal(t.base_goal, self.params.goal_offset);
                let pre = [g.x - 0.4 * g.yaw.cos(), g.y - 0.4 * g.yaw.sin()];
                // Back up first when starting at a table (after a pick or a place).
                let near_table = self.draw.tables.iter().any(|tb| {
                    let cx = obs.loc[0].clamp(tb.x - tb.length / 2.0, tb.x + tb.length / 2.0);
                    let cy = obs.loc[1].clamp(tb.y - tb.width / 2.0, tb.y + tb.width / 2.0);
                    dist2([cx, cy], [obs.loc[0], obs.loc[1]]) < self.model.base_radius + 0.25
                });
                let backup = if near_table { 0.35 } else { 0.0 };
                // Plan from where the robot will be after backing up.
                let c = obs.loc[2].cos();
                let s = obs.loc[2].sin();
                let start = [obs.loc[0] - backup * c, obs.loc[1] - backup * s];
                let mut route = plan_path(&self.draw, start, pre, self.model.base_radius, 0.12);
                route.pop(); // the pre-goal itself is added by the driver
                self.driver = Some(BaseDriver::new(obs, g, route, backup));
                self.gripper = if self.kind == ActionKind::Move {
                    GripperCommand::Open
                } else {
                    GripperCommand::Close {
                        force: self.params.grip_force,
                    }
                };
                // Stow the arm first, then drive.
                let seg = Segment::new(&self.model, obs.q, STOW_ARM, self.params.arm_speed, 0.3);
                self.segments = vec![(seg, self.gripper, 0.0)];
                self.seg = 0;
                self.phase = Phase::Arm(0);
            }
            ActionKind::Pick | ActionKind::Place => self.plan_arm(obs, t),
        }
    }

    fn step(&mut self, obs: &Observation) -> ControlOutput {
        self.elapsed += self.dt;
        let p = self.params.clone();
        let mut cmd = RobotCommand::hold(WORK_TORSO, self.hold);
        cmd.gripper = self.gripper;
        if self.elapsed > p.timeout {
            self.phase = Phase::Done;
        }
        match self.phase {
            Phase::Arm(i) => {
                let (seg, grip, wait) = &mut self.segments[i];
                let (q, finished) = seg.target(self.dt);
                self.hold = q;
                self.gripper = *grip;
                cmd.arm = q;
                cmd.gripper = *grip;
                if finished {
                    let wait = *wait;
                    self.phase = if wait > 0.0 {
                        Phase::Wait(wait)
                    } else {
                        self.next_phase(i)
                    };
                    if let Phase::Wait(_) = self.phase {
                        self.seg = i;
                    }
                }
            }
            Phase::Wait(left) => {
                let left = left - self.dt;
                self.phase = if left <= 0.0 {
                    self.next_phase(self.seg)
                } else {
                    Phase::Wait(left)
                };
            }
            Phase::Drive => {
                if let Some(d) = self.driver.as_mut() {
                    let (v, w, arrived) = d.step(obs, &p);
                    cmd.base_v = v;
                    cmd.base_omega = w;
                    if arrived {
                        self.phase = Phase::Done;
                    }
                } else {
                    self.phase = Phase::Done;
                }
            }
            Phase::Done => {}
        }
        ControlOutput {
            command: cmd,
            done: self.phase == Phase::Done,
        }
    }
}

impl ScriptedController {
    fn next_phase(&mut self, i: usize) -> Phase {
        if i + 1 < self.segments.len() {
            Phase::Arm(i + 1)
        } else if self.driver.is_some() {
            Phase::Drive
        } else {
            Phase::Done
        }
    }

    /// Whether the controller gave up (its timeout elapsed).
    pub fn timed_out(&self) -> bool {
        self.elapsed > self.params.timeout
    }
}

/// Euclidean distance in the plane.
pub fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    norm(sub([a[0], a[1], 0.0], [b[0], b[1], 0.0]))
}

/// A rectangle obstacle for the base planner: [xmin, ymin, xmax, ymax].
type Rect = [f64; 4];

/// `r` grown by `by` on every side.
fn grown(r: &Rect, by: f64) -> Rect {
    [r[0] - by, r[1] - by, r[2] + by, r[3] + by]
}

fn segment_hits_rect(a: [f64; 2], b: [f64; 2], r: &Rect) -> bool {
    // Liang-Barsky clipping of the segment against the open rectangle.
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let d = [b[0] - a[0], b[1] - a[1]];
    let checks = [
        (-d[0], a[0] - r[0]),
        (d[0], r[2] - a[0]),
        (-d[1], a[1] - r[1]),
        (d[1], r[3] - a[1]),
    ];
    for (p, q) in checks {
        if p.abs() < 1e-12 {
            if q <= 0.0 {
                return false;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            if t0 >= t1 {
                return false;
            }
        }
    }
    t1 - t0 > 1e-9
}

/// Plans a collision-free polyline for the base footprint (radius `radius` plus `margin`)
/// from `from` to `to` around the tables and walls of the map, through the doorway when needed:
/// a visibility graph over the inflated obstacle corners, searched with Dijkstra. Returns the
/// intermediate waypoints (not `from`, including `to`). Falls back to the straight line if no
/// path exists.
pub fn plan_path(
    draw: &EpisodeDraw,
    from: [f64; 2],
    to: [f64; 2],
    radius: f64,
    margin: f64,
) -> Vec<[f64; 2]> {
    let inflate = radius + margin;
    let rects: Vec<Rect> = base_obstacles(draw)
        .iter()
        .map(|o| grown(&o.footprint, inflate))
        .collect();
    // Rectangles that contain an endpoint are ignored (the robot starts or ends at a table).
    let free: Vec<Rect> = rects
        .iter()
        .filter(|r| {
            let inside = |p: [f64; 2]| p[0] > r[0] && p[0] < r[2] && p[1] > r[1] && p[1] < r[3];
            !inside(from) && !inside(to)
        })
        .copied()
        .collect();
    let visible = |a: [f64; 2], b: [f64; 2]| !free.iter().any(|r| segment_hits_rect(a, b, r));
    let mut nodes = vec![from, to];
    nodes.extend(corner_nodes(&free, 0.05, |_| true));
    // Doorway: the two door waypoints are always nodes.
    for p in door_route(draw, from, to) {
        nodes.push(p);
    }
    match shortest_visible_path(&nodes, visible) {
        Some(path) => path[1..].to_vec(),
        None => vec![to],
    }
}

/// The corners of `rects`, each pushed `margin` further out diagonally, that lie inside no
/// rectangle and pass `keep`: the visibility graph's nodes besides start and goal.
fn corner_nodes(rects: &[Rect], margin: f64, keep: impl Fn([f64; 2]) -> bool) -> Vec<[f64; 2]> {
    let e = margin;
    rects
        .iter()
        .flat_map(|r| {
            [
                [r[0] - e, r[1] - e],
                [r[2] + e, r[1] - e],
                [r[0] - e, r[3] + e],
                [r[2] + e, r[3] + e],
            ]
        })
        .filter(|c| {
            !rects
                .iter()
                .any(|o| c[0] > o[0] && c[0] < o[2] && c[1] > o[1] && c[1] < o[3])
                && keep(*c)
        })
        .collect()
}

/// Dijkstra over the visibility graph of `nodes` (0 = start, 1 = goal; `visible` says whether a
/// straight leg between two nodes is free): the node sequence from start to goal, both
/// included, or `None` when the goal cannot be reached.
fn shortest_visible_path(
    nodes: &[[f64; 2]],
    visible: impl Fn([f64; 2], [f64; 2]) -> bool,
) -> Option<Vec<[f64; 2]>> {
    let n = nodes.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut done = vec![false; n];
    dist[0] = 0.0;
    for _ in 0..n {
        let mut u = usize::MAX;
        for i in 0..n {
            if !done[i] && dist[i].is_finite() && (u == usize::MAX || dist[i] < dist[u]) {
                u = i;
            }
        }
        if u == usize::MAX || u == 1 {
            break;
        }
        done[u] = true;
        for v in 0..n {
            if !done[v] && visible(nodes[u], nodes[v]) {
                let d = dist[u] + dist2(nodes[u], nodes[v]);
                if d < dist[v] {
                    dist[v] = d;
                    prev[v] = u;
                }
            }
        }
    }
    if !dist[1].is_finite() {
        return None;
    }
    let mut path = vec![];
    let mut cur = 1;
    while cur != 0 {
        path.push(nodes[cur]);
        cur = prev[cur];
    }
    path.push(nodes[0]);
    path.reverse();
    Some(path)
}

/// Via-points (not `from` or `to`) of the shortest way from `from` to `to`, two points on the
/// same side of the room wall, that keeps `clearance` from every table and piece of wall
/// ([`base_obstacles`]): a visibility graph over the corners of the inflated footprints, with
/// corners only on that side of the wall. Empty when the straight line keeps `trigger` (at
/// most `clearance`) from every footprint, or when no such way exists (the caller then goes
/// straight). Why two distances: a leg that passes an obstacle closer than `clearance` but
/// not closer than `trigger` is left to the caller's obstacle avoidance; one that would hit it
/// is split with room to spare.
///
/// Unlike [`plan_path`], which ignores an obstacle an endpoint stands beside, an obstacle that
/// `from` or `to` is closer to than `clearance` (a work pose beside a table, a doorway
/// waypoint beside the door's jambs) is kept at that smaller distance: the way out may not cut
/// closer to it than the robot already stands. Why: a learned base motion replays its demos'
/// shape from start to goal; in a layout where a table stands between them, the shape cut the
/// corner of the table the robot was leaving, and where the doorway is in another wall, the
/// corner of the room.
pub fn via_points(
    draw: &EpisodeDraw,
    from: [f64; 2],
    to: [f64; 2],
    clearance: f64,
    trigger: f64,
) -> Vec<[f64; 2]> {
    let obstacles = base_obstacles(draw);
    let inflated = |by: f64| -> Vec<Rect> {
        obstacles
            .iter()
            .map(|o| {
                let keep = by
                    .min(o.distance_to(from) - 1e-3)
                    .min(o.distance_to(to) - 1e-3)
                    .max(0.0);
                grown(&o.footprint, keep)
            })
            .collect()
    };
    let near = inflated(trigger.min(clearance));
    if !near.iter().any(|r| segment_hits_rect(from, to, r)) {
        return Vec::new();
    }
    let rects = inflated(clearance);
    let visible = |a: [f64; 2], b: [f64; 2]| !rects.iter().any(|r| segment_hits_rect(a, b, r));
    let r = &draw.room;
    let inside = |p: [f64; 2]| p[0] > r.x_min && p[0] < r.x_max && p[1] > r.y_min && p[1] < r.y_max;
    let mut nodes = vec![from, to];
    nodes.extend(corner_nodes(&rects, 0.02, |c| inside(c) == inside(from)));
    shortest_visible_path(&nodes, visible)
        .map(|p| p[1..p.len() - 1].to_vec())
        .unwrap_or_default()
}

/// Something on the floor a base route keeps clear of: a table or a piece of the room's wall.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseObstacle {
    /// The table's name, or the wall's (`wall_x_min`, `wall_y_min_a`, ...; as a collision
    /// with it is reported).
    pub name: String,
    /// Whether it is a piece of wall (not a table).
    pub wall: bool,
    /// The footprint on the floor, `[x_min, y_min, x_max, y_max]`.
    pub footprint: [f64; 4],
}

impl BaseObstacle {
    /// Distance in the plane from `p` to the footprint (0 over it).
    pub fn distance_to(&self, p: [f64; 2]) -> f64 {
        crate::scenario::rect_distance(&self.footprint, p)
    }
}

/// The tables, then the walls, of the map: what [`via_points`] goes round.
pub fn base_obstacles(draw: &EpisodeDraw) -> Vec<BaseObstacle> {
    let tables = draw.tables.iter().map(|t| BaseObstacle {
        name: t.name.clone(),
        wall: false,
        footprint: t.footprint(),
    });
    let walls = crate::world::walls(draw)
        .into_iter()
        .map(|(name, lo, hi)| BaseObstacle {
            name,
            wall: true,
            footprint: [lo[0], lo[1], hi[0], hi[1]],
        });
    tables.chain(walls).collect()
}

/// Height of gripper_link above the cube centre for a grasp: the palm's front face (distance
/// from gripper_link along the approach axis, from the robot description) stays `palm_gap`
/// above the cube's top.
pub fn grasp_height(model: &RobotModel, cube_size: f64, p: &SkillParams) -> f64 {
    let palm_face = -(model.palm.center[0] + model.palm.half[0]);
    cube_size / 2.0 - palm_face + p.palm_gap + p.grasp_dz
}

/// The inverse-kinematics errors (m + rad, as [`RobotModel::ik`]) of a top-down grasp of a
/// cube of edge `cube_size` centred at `point` (map) from a base at `base` with the torso at
/// `torso`: at the grasp height and at the approach height above it. Both below 0.01 means
/// the scripted pick (and a learned pick at that torso height) can reach the cube from there.
/// Recovery uses it to decide, before driving anywhere, whether a cube perceived where it
/// fell (a table, the floor) can be picked up at all.
pub fn top_down_reach_errors(
    model: &RobotModel,
    base: Pose2,
    point: V3,
    cube_size: f64,
    torso: f64,
    params: &SkillParams,
) -> [f64; 2] {
    let to_base = Iso3::planar(base.x, base.y, base.yaw, 0.0).inverse();
    let mut rel = to_base.apply(point);
    rel[2] += grasp_height(model, cube_size, params);
    let mut out = [0.0; 2];
    for (k, dz) in [0.0, params.approach_height].into_iter().enumerate() {
        let target = Iso3::new(
            top_down(std::f64::consts::FRAC_PI_2),
            [rel[0], rel[1], rel[2] + dz],
        );
        out[k] = model.ik(torso, &target, &STOW_ARM, &STOW_ARM).1;
    }
    out
}

/// A base pose `reach` from `point` on the straight line towards `from`, facing `point`: where
/// to stand to pick up an object that lies off the tables' work poses (e.g. on the floor).
pub fn standoff_pose(point: V3, from: [f64; 2], reach: f64) -> Pose2 {
    let (dx, dy) = (from[0] - point[0], from[1] - point[1]);
    let d = (dx * dx + dy * dy).sqrt();
    let (ux, uy) = if d > 1e-6 {
        (dx / d, dy / d)
    } else {
        (-1.0, 0.0)
    };
    Pose2 {
        x: point[0] + reach * ux,
        y: point[1] + reach * uy,
        yaw: (-uy).atan2(-ux),
    }
}

/// Whether a round base footprint of `radius` centred at `p` stays `margin` clear of every
/// table and wall of the map (the planner's obstacles).
pub fn footprint_clear(draw: &EpisodeDraw, p: [f64; 2], radius: f64, margin: f64) -> bool {
    let r = radius + margin;
    let hits = |f: [f64; 4]| {
        let cx = p[0].clamp(f[0], f[2]);
        let cy = p[1].clamp(f[1], f[3]);
        dist2([cx, cy], p) < r
    };
    !base_obstacles(draw).iter().any(|o| hits(o.footprint))
}

/// A standoff `reach` from `point` facing it, whose footprint (`radius`, `margin`) is clear of
/// the map's tables and walls: of 16 headings around the point, the clear one closest to
/// `from` (the robot). `None` when every heading is blocked (e.g. a cube under a table).
pub fn clear_standoff(
    draw: &EpisodeDraw,
    point: V3,
    from: [f64; 2],
    reach: f64,
    radius: f64,
    margin: f64,
) -> Option<Pose2> {
    (0..16)
        .map(|k| {
            let a = k as f64 * std::f64::consts::PI / 8.0;
            standoff_pose(point, [point[0] + a.cos(), point[1] + a.sin()], reach)
        })
        .filter(|p| footprint_clear(draw, [p.x, p.y], radius, margin))
        .min_by(|a, b| dist2([a.x, a.y], from).total_cmp(&dist2([b.x, b.y], from)))
}

/// The table of the map whose top holds a cube perceived at `point` (its centre, map frame):
/// over the table's footprint and with its centre `cube_size / 2` above the top within `tol`.
/// `None` for a cube on the floor or anywhere else.
pub fn table_under(draw: &EpisodeDraw, point: V3, cube_size: f64, tol: f64) -> Option<&TableDraw> {
    draw.tables.iter().find(|t| {
        t.contains(point[0], point[1], -tol) && (point[2] - t.height - cube_size / 2.0).abs() < tol
    })
}

/// Checks that every pick and place target of `task` can be reached top-down from its nominal
/// work pose (inverse kinematics within 1 cm, from the grasp height up to the approach height).
/// Returns a message naming the action and the point when not, so the episode can be marked
/// invalid instead of producing a meaningless failure.
pub fn unreachable_target(
    task: &Task,
    draw: &EpisodeDraw,
    model: &RobotModel,
    params: &SkillParams,
) -> Option<String> {
    for i in 0..task.actions.len() {
        let t = ActionTargets::compute(task, i, draw, model, params);
        let point = match t.kind {
            ActionKind::Pick => t.cube_pos,
            ActionKind::Place => t.place_point.map(|p| {
                [
                    p[0],
                    p[1],
                    p[2] + t.cube_size / 2.0 + params.release_clearance,
                ]
            }),
            _ => None,
        };
        let Some(p) = point else { continue };
        let g = t.base_goal;
        let base = Iso3::planar(g.x, g.y, g.yaw, 0.0).inverse();
        let mut rel = base.apply(p);
        rel[2] += grasp_height(model, t.cube_size, params);
        for dz in [0.0, params.approach_height] {
            let target = Iso3::new(
                top_down(std::f64::consts::FRAC_PI_2),
                [rel[0], rel[1], rel[2] + dz],
            );
            let (_, err) = model.ik(WORK_TORSO, &target, &STOW_ARM, &STOW_ARM);
            if err > 0.01 {
                return Some(format!(
                    "action {i} (`{}`): target ({:.3}, {:.3}, {:.3}) in the map is out of reach from the work pose ({:.3}, {:.3}) (IK error {err:.3})",
                    t.name, p[0], p[1], p[2] + dz, g.x, g.y
                ));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn fetch() -> RobotModel {
        RobotModel::load(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/fetch.urdf"),
        )
        .unwrap()
    }

    #[test]
    fn goal_features_are_the_goal_in_the_robots_frame() {
        let d = crate::scenario::Scenario::load(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/scenarios/ser.toml"),
        )
        .unwrap()
        .draw(0);
        let task = Task::load_for(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/tasks/pick_place.toml"),
            &crate::scenario::Scenario::load(
                Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/scenarios/ser.toml"),
            )
            .unwrap(),
        )
        .unwrap();
        let t = ActionTargets::compute(&task, 0, &d, &fetch(), &SkillParams::default());
        let g = t.base_goal;
        // At the goal: nothing left to go.
        let at = t.goal_features([g.x, g.y, g.yaw]);
        assert!(at.iter().all(|v| v.abs() < 1e-12), "{at:?}");
        // 1 m behind the goal, facing it: 1 m ahead (compressed: ln(1 + 100)), nothing sideways
        // or to turn.
        let m1 = (1.0 / GOAL_FEATURE_SCALE).ln_1p();
        let (c, s) = (g.yaw.cos(), g.yaw.sin());
        let behind = t.goal_features([g.x - c, g.y - s, g.yaw]);
        assert!(
            (behind[0] - m1).abs() < 1e-9 && behind[1].abs() < 1e-9,
            "{behind:?}"
        );
        // Turned a quarter to the right of the goal heading: the goal is to the left, and a
        // quarter turn left remains.
        let q = std::f64::consts::FRAC_PI_2;
        let turned = t.goal_features([g.x - c, g.y - s, g.yaw - q]);
        assert!(
            turned[0].abs() < 1e-9 && (turned[1] - m1).abs() < 1e-9,
            "{turned:?}"
        );
        assert!((turned[2] - (q / GOAL_FEATURE_SCALE).ln_1p()).abs() < 1e-9);
        // 3 cm short (the supervisor's tolerance) is a quarter of the way to 1 m, not 3%.
        let short = t.goal_features([g.x - 0.03 * c, g.y - 0.03 * s, g.yaw]);
        assert!(short[0] > 0.25 * m1, "{short:?}");
        assert_eq!(GOAL_FEATURES.len(), at.len());
    }

    #[test]
    fn standoff_faces_the_point_from_the_robots_side() {
        let p = standoff_pose([1.0, 1.0, 0.025], [1.0, 3.0], 0.5);
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 1.5).abs() < 1e-12);
        assert!(
            (p.yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-12,
            "{}",
            p.yaw
        );
    }

    #[test]
    fn a_floor_standoff_keeps_clear_of_the_tables() {
        let s = crate::scenario::Scenario::load(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/scenarios/ser.toml"),
        )
        .unwrap();
        let d = s.draw(0);
        let t = &d.tables[0];
        // A cube on the floor 0.1 m off the table's -x edge; the robot on the far (+x) side.
        let p = [t.x - t.length / 2.0 - 0.1, t.y, 0.025];
        let from = [t.x + t.length, t.y];
        assert!(!footprint_clear(&d, [t.x, t.y], 0.3, 0.0));
        let st = clear_standoff(&d, p, from, 0.5, 0.3, 0.08).unwrap();
        assert!(footprint_clear(&d, [st.x, st.y], 0.3, 0.08), "{st:?}");
        assert!(((st.x - p[0]).hypot(st.y - p[1]) - 0.5).abs() < 1e-9);
        // Facing the cube.
        let bearing = (p[1] - st.y).atan2(p[0] - st.x);
        assert!(wrap_angle(bearing - st.yaw).abs() < 1e-9);
    }

    #[test]
    fn a_table_cube_is_in_reach_a_floor_cube_only_with_the_torso_down() {
        let m = fetch();
        let params = SkillParams::default();
        let base = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        // A cube on a 0.75 m table at the nominal reach.
        let e = top_down_reach_errors(&m, base, [0.62, 0.0, 0.775], 0.05, WORK_TORSO, &params);
        assert!(e[0] < 0.01 && e[1] < 0.01, "{e:?}");
        // On the floor: out of reach at every standoff with the torso at its work height.
        for d in [0.35, 0.45, 0.55, 0.65, 0.75] {
            let e = top_down_reach_errors(&m, base, [d, 0.0, 0.025], 0.05, WORK_TORSO, &params);
            assert!(e[0] > 0.01, "floor cube at {d} m reachable? {e:?}");
            let e0 = top_down_reach_errors(&m, base, [d, 0.0, 0.025], 0.05, 0.0, &params);
            if d <= 0.65 {
                assert!(
                    e0[0] < 0.01 && e0[1] < 0.01,
                    "torso 0, floor at {d} m: {e0:?}"
                );
            }
        }
    }
}
