//! Arm postures as a person aims them: goal postures by inverse kinematics from the scene,
//! checked clear of the table, moved a joint group at a time at a constant rate with small
//! overshoots that are then corrected.

use super::*;

impl TeleopController {
    /// The gripper pose (base frame) to act on `center` (map) with the fingers closing at
    /// `finger_yaw` (base frame).
    pub(super) fn ik(&self, pt: V3, finger_yaw: f64, seed: &[f64; 7]) -> [f64; 7] {
        let rot = top_down(finger_yaw);
        self.model
            .ik(WORK_TORSO, &Iso3::new(rot, pt), seed, &STOW_ARM)
            .0
    }

    /// Whether the gripper (with `hang` metres of held object below it) stays clear of the
    /// tables along the straight joint-space path from `a` to `b`, with the base at `loc`.
    pub(super) fn clear(&self, loc: [f64; 3], a: &[f64; 7], b: &[f64; 7], hang: f64) -> bool {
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
    pub(super) fn plan_posture(
        &mut self,
        loc: [f64; 3],
        from: [f64; 7],
        to: [f64; 7],
        hang: f64,
    ) -> Vec<Op> {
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
    pub(super) fn careful_move(&mut self, from: [f64; 7], to: [f64; 7]) -> Vec<Op> {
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
    pub(super) fn vertical(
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

    /// Advances the current joint move; returns true when it is finished.
    pub(super) fn step_joints(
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
}
