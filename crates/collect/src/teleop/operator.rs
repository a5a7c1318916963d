//! The scripted operator of one action: its script of operations (a plan per action kind),
//! the remote's discrete commands, and the factory that gives each action its operator.

use super::*;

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

    pub(super) fn jitter(&mut self, range: [f64; 2]) -> f64 {
        self.rng.range(range[0], range[1])
    }

    pub(super) fn plan(&mut self, obs: &Observation, t: &ActionTargets) {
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

    pub(super) fn command(&self, v: f64, w: f64) -> RobotCommand {
        RobotCommand {
            base_v: v,
            base_omega: w,
            torso: WORK_TORSO,
            arm: self.setpoint,
            arm_velocity: None,
            gripper: self.gripper,
        }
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
