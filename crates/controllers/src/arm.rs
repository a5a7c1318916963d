//! Arm actions (`pick`, `place`): phases cut at observable events, each a joint-space DMP whose
//! goal is the inverse kinematics of an object-relative gripper pose.

use super::config::{
    base_poses, checked_columns, dmp_err, fit_dmp, learned_grip_force, ControllersConfig,
};
use super::error::{ControllersError, Result};
use super::fragments::ActionFragment;
use super::grip::{closed_past, mean_opening, HOLDING_OPENING};
use planguard_dmp::{wrap_angle, Dmp, DmpConfig, DmpRunner, RolloutSpec, Trajectory};
use planguard_sim::{
    ActionController, ActionTargets, ControlOutput, GripperCommand, Iso3, Mat3, Observation,
    RobotCommand, RobotModel, STOW_ARM,
};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// What the gripper targets of an arm action are relative to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// The planned cube pose (centre; yaw reduced modulo 90 degrees to the one closest to the
    /// base heading, since a cube looks the same every quarter turn).
    Cube,
    /// The place point, raised by half the cube size (where the cube's centre rests), with the
    /// base goal's heading.
    PlacePoint,
}

/// A gripper pose relative to the object frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelativePose {
    /// Position in the object frame (m).
    pub position: [f64; 3],
    /// Rotation in the object frame (rows of the matrix).
    pub rotation: [[f64; 3]; 3],
}

impl RelativePose {
    fn iso(&self) -> Iso3 {
        Iso3::new(Mat3(self.rotation), self.position)
    }
}

/// One phase of an arm action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmPhase {
    /// Phase name (`reach`, `descend`, `grip`, `lift`; `release`, `retreat` for place).
    pub name: String,
    /// Torso + 7 arm joints over the phase.
    pub dmp: Dmp,
    /// Gripper pose at the phase's end, relative to the object (mean over the demos).
    pub target: RelativePose,
    /// Torso height at the phase's end (mean), used for the inverse kinematics.
    pub torso: f64,
    /// Joints at the phase's end (mean), the inverse kinematics' first seed.
    pub seed: [f64; 7],
    /// Whether the gripper is closed during this phase.
    pub gripper_closed: bool,
}

/// A learned arm action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmModel {
    /// What the targets are relative to.
    pub object: ObjectKind,
    /// The phases in order.
    pub phases: Vec<ArmPhase>,
    /// Grip force (N) when closed.
    pub grip_force: f64,
    /// Fragments left out of the fit because their phases differ from the majority's (e.g. a
    /// demo whose gripper closed twice), as "source: phases"; empty when every fragment fitted.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped: Vec<String>,
}

/// The object frame in the map, from the targets and the base heading.
fn object_frame(kind: ObjectKind, t: &ActionTargets, base_yaw: f64) -> Option<Iso3> {
    match kind {
        ObjectKind::Cube => {
            let c = t.cube_pos?;
            let rel = wrap_angle(t.cube_yaw - base_yaw);
            let reduced = rel - FRAC_PI_2 * (rel / FRAC_PI_2).round();
            Some(Iso3::planar(c[0], c[1], base_yaw + reduced, c[2]))
        }
        ObjectKind::PlacePoint => {
            let p = t.place_point?;
            Some(Iso3::planar(
                p[0],
                p[1],
                t.base_goal.yaw,
                p[2] + t.cube_size / 2.0,
            ))
        }
    }
}

/// Orthonormalises a near-rotation matrix (Gram-Schmidt on its columns).
fn orthonormalise(m: Mat3) -> Mat3 {
    let norm = |v: [f64; 3]| {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
        [v[0] / n, v[1] / n, v[2] / n]
    };
    let x = norm(m.col(0));
    let y0 = m.col(1);
    let d = x[0] * y0[0] + x[1] * y0[1] + x[2] * y0[2];
    let y = norm([y0[0] - d * x[0], y0[1] - d * x[1], y0[2] - d * x[2]]);
    let z = [
        x[1] * y[2] - x[2] * y[1],
        x[2] * y[0] - x[0] * y[2],
        x[0] * y[1] - x[1] * y[0],
    ];
    Mat3::from_cols(x, y, z)
}

/// A fragment's (torso, arm joints) per step, the gripper pose in the base frame (forward
/// kinematics) and the mean finger position: what the phases are cut from.
type GripTrack = (Vec<(f64, [f64; 7])>, Vec<Iso3>, Vec<f64>);

fn grip_track(
    f: &ActionFragment,
    acols: &[usize],
    fcols: &[usize],
    model: &RobotModel,
) -> GripTrack {
    let joints: Vec<(f64, [f64; 7])> = f
        .rows
        .iter()
        .map(|r| {
            let mut q = [0.0; 7];
            for k in 0..7 {
                q[k] = r[acols[k + 1]];
            }
            (r[acols[0]], q)
        })
        .collect();
    let grip_base = joints.iter().map(|(t, q)| model.fk(*t, q)).collect();
    let fingers = f
        .rows
        .iter()
        .map(|r| 0.5 * (r[fcols[0]] + r[fcols[1]]))
        .collect();
    (joints, grip_base, fingers)
}

/// Phase boundaries (sample indices, first 0, last n-1) and names of one demo.
fn phase_bounds(
    action: &str,
    f: &ActionFragment,
    grip_pos: &[[f64; 3]],
    fingers: &[f64],
    cfg: &ControllersConfig,
) -> Result<(Vec<usize>, Vec<&'static str>, bool)> {
    let n = fingers.len();
    let f0 = fingers[0];
    let e = (1..n)
        .find(|&i| (fingers[i] - f0).abs() > cfg.gripper_event)
        .ok_or_else(|| ControllersError::MissingEvent {
            action: action.to_string(),
            source_name: f.source.clone(),
            problem: format!(
                "the fingers never move by more than {} m (no grasp or release)",
                cfg.gripper_event
            ),
        })?;
    let closing = fingers[e] < f0;
    // Descent start: the earliest sample from which the gripper stays on a vertical line above
    // its position at the event.
    let ge = grip_pos[e];
    let mut p = e;
    while p > 0 {
        let g = grip_pos[p - 1];
        if (g[0] - ge[0]).hypot(g[1] - ge[1]) < cfg.descent_radius {
            p -= 1;
        } else {
            break;
        }
    }
    let has_descent = grip_pos[p][2] - ge[2] > cfg.min_descent && p >= 2;
    // Lift start: the first sample after the event where the gripper has risen.
    let l = (e + 1..n).find(|&i| grip_pos[i][2] > ge[2] + cfg.lift_threshold);
    let mut bounds = vec![0];
    let mut names = Vec::new();
    let (n1, n2, n3, n4) = if closing {
        ("reach", "descend", "grip", "lift")
    } else {
        ("reach", "descend", "release", "retreat")
    };
    if has_descent {
        bounds.push(p);
        names.push(n1);
        names.push(n2);
    } else {
        names.push(n1);
    }
    bounds.push(e);
    match l {
        Some(l) if l >= e + 2 && l + 2 < n => {
            bounds.push(l);
            names.push(n3);
            names.push(n4);
        }
        _ => names.push(n3),
    }
    bounds.push(n - 1);
    for w in bounds.windows(2) {
        if w[1] < w[0] + 2 {
            return Err(ControllersError::BadFragment {
                source_name: f.source.clone(),
                problem: format!("a phase between steps {} and {} is too short", w[0], w[1]),
            });
        }
    }
    Ok((bounds, names, closing))
}

/// One phase's sums over the kept demos: its trajectories, and the gripper's end pose relative
/// to the object, torso height and joint seed (summed, averaged in [`fit_phases`]).
struct PhaseAcc {
    name: &'static str,
    demos: Vec<Trajectory>,
    pos: [f64; 3],
    rot: [[f64; 3]; 3],
    torso: f64,
    seed: [f64; 7],
    closed: bool,
}

/// The phase structure of every fragment first: the majority's structure is fitted and a
/// fragment with another one (a segmentation that cut the action elsewhere, a demo whose
/// gripper closed twice) is left out and named in the second list, rather than failing the
/// whole plan on one odd demo.
fn majority_structure<'f>(
    action: &str,
    frags: &'f [ActionFragment],
    model: &RobotModel,
    cfg: &ControllersConfig,
) -> Result<(Vec<&'f ActionFragment>, Vec<String>)> {
    let mut structures: Vec<Vec<&'static str>> = Vec::with_capacity(frags.len());
    for f in frags {
        let acols = f.columns(&cfg.arm_features)?;
        let fcols = f.columns(&cfg.finger_features)?;
        let mut used = acols.clone();
        used.extend(&fcols);
        f.check(&used, 6)?;
        let (_, grip_base, fingers) = grip_track(f, &acols, &fcols, model);
        let grip_pos: Vec<[f64; 3]> = grip_base.iter().map(|g| g.trans).collect();
        structures.push(phase_bounds(action, f, &grip_pos, &fingers, cfg)?.1);
    }
    // The most common structure; on a tie the one that appears first.
    let majority = structures
        .iter()
        .max_by_key(|s| {
            let count = structures.iter().filter(|o| o == s).count();
            let first = structures.iter().position(|o| o == *s).unwrap_or(0);
            (count, std::cmp::Reverse(first))
        })
        .cloned()
        .unwrap_or_default();
    let mut skipped = Vec::new();
    let mut kept: Vec<&ActionFragment> = Vec::with_capacity(frags.len());
    for (f, st) in frags.iter().zip(&structures) {
        if *st == majority {
            kept.push(f);
        } else {
            skipped.push(format!("{}: phases {}", f.source, st.join(",")));
        }
    }
    Ok((kept, skipped))
}

/// Each kept demo cut into the majority's phases, summed per phase.
fn accumulate_phases(
    action: &str,
    object: ObjectKind,
    kept: &[&ActionFragment],
    model: &RobotModel,
    cfg: &ControllersConfig,
) -> Result<Vec<PhaseAcc>> {
    let mut acc: Vec<PhaseAcc> = Vec::new();
    for &f in kept {
        let (bcols, acols, fcols) = checked_columns(f, cfg, 6)?;
        let poses = base_poses(f, &bcols);
        let n = poses.len();
        // The base stands still during an arm action: average its localisation.
        let mean = |k: usize| poses.iter().map(|p| p[k]).sum::<f64>() / n as f64;
        let base = [mean(0), mean(1), mean(2)];
        let base_iso = Iso3::planar(base[0], base[1], base[2], 0.0);
        let obj = object_frame(object, &f.targets, base[2]).ok_or_else(|| {
            ControllersError::MissingEvent {
                action: action.to_string(),
                source_name: f.source.clone(),
                problem: "the demo's targets have no object pose (cube or place point)".into(),
            }
        })?;
        let obj_inv = obj.inverse();
        let (joints, grip_base, fingers) = grip_track(f, &acols, &fcols, model);
        let grip_pos: Vec<[f64; 3]> = grip_base.iter().map(|g| g.trans).collect();
        let (bounds, names, _closing) = phase_bounds(action, f, &grip_pos, &fingers, cfg)?;
        let closed0 = fingers[0] < cfg.open_finger;
        if acc.is_empty() {
            acc = names
                .iter()
                .map(|nm| PhaseAcc {
                    name: nm,
                    demos: Vec::new(),
                    pos: [0.0; 3],
                    rot: [[0.0; 3]; 3],
                    torso: 0.0,
                    seed: [0.0; 7],
                    closed: false,
                })
                .collect();
        } else if acc.len() != names.len() || acc.iter().zip(&names).any(|(a, b)| a.name != *b) {
            return Err(ControllersError::StructureMismatch {
                action: action.to_string(),
                source_name: f.source.clone(),
                what: "phases",
                expected: acc.len(),
                found: names.len(),
            });
        }
        // The gripper event is at the start of the grip/release phase.
        let event_phase = names
            .iter()
            .position(|n| *n == "grip" || *n == "release")
            .unwrap_or(names.len());
        for (k, a) in acc.iter_mut().enumerate() {
            let (s, e) = (bounds[k], bounds[k + 1]);
            let rows: Vec<Vec<f64>> = f.rows[s..=e]
                .iter()
                .map(|r| acols.iter().map(|&c| r[c]).collect())
                .collect();
            a.demos.push(
                Trajectory::with_source(
                    cfg.arm_features.clone(),
                    f.times[s..=e].to_vec(),
                    rows,
                    format!("{} phase {}", f.source, a.name),
                )
                .map_err(|err| dmp_err(action, format!("phase {}", a.name), err))?,
            );
            let rel = obj_inv.mul(&base_iso.mul(&grip_base[e]));
            for i in 0..3 {
                a.pos[i] += rel.trans[i];
                for j in 0..3 {
                    a.rot[i][j] += rel.rot.0[i][j];
                }
            }
            a.torso += joints[e].0;
            for i in 0..7 {
                a.seed[i] += joints[e].1[i];
            }
            a.closed = if k >= event_phase { !closed0 } else { closed0 };
        }
    }
    Ok(acc)
}

/// One DMP per phase from its demos, and its averaged targets over the `kept` demos.
fn fit_phases(
    action: &str,
    acc: Vec<PhaseAcc>,
    kept: usize,
    cfg: &ControllersConfig,
) -> Result<Vec<ArmPhase>> {
    let m = kept as f64;
    let dcfg = DmpConfig::arm_torso()
        .with_basis(cfg.n_basis)
        .with_regression(cfg.regression)
        .with_smoothing_window(cfg.arm_smoothing);
    let mut phases = Vec::with_capacity(acc.len());
    for a in acc {
        let dmp = fit_dmp(action, &format!("phase {}", a.name), &dcfg, &a.demos)?;
        let mut rot = Mat3(a.rot);
        for row in rot.0.iter_mut() {
            for v in row.iter_mut() {
                *v /= m;
            }
        }
        let rot = orthonormalise(rot);
        let mut seed = a.seed;
        for v in seed.iter_mut() {
            *v /= m;
        }
        phases.push(ArmPhase {
            name: a.name.to_string(),
            dmp,
            target: RelativePose {
                position: [a.pos[0] / m, a.pos[1] / m, a.pos[2] / m],
                rotation: rot.0,
            },
            torso: a.torso / m,
            seed,
            gripper_closed: a.closed,
        });
    }
    Ok(phases)
}

impl ArmModel {
    /// Fits an arm action of kind `object` from its fragments, with the robot `model` for the
    /// forward kinematics of the demos' joints.
    pub fn fit(
        action: &str,
        object: ObjectKind,
        frags: &[ActionFragment],
        model: &RobotModel,
        cfg: &ControllersConfig,
    ) -> Result<Self> {
        if frags.is_empty() {
            return Err(ControllersError::NoFragments {
                action: action.to_string(),
            });
        }
        let (kept, skipped) = majority_structure(action, frags, model, cfg)?;
        let acc = accumulate_phases(action, object, &kept, model, cfg)?;
        let phases = fit_phases(action, acc, kept.len(), cfg)?;
        let grip_force = cfg.grip_force_from(|| learned_grip_force(frags, cfg));
        Ok(ArmModel {
            object,
            phases,
            grip_force,
            skipped,
        })
    }

    /// Joint goals `[torso, q1..q7]` of every phase for a base at `base` (map pose) and the
    /// action's targets, with the remaining inverse-kinematics error of each (m + 0.05 rad).
    pub fn joint_goals(
        &self,
        model: &RobotModel,
        base: [f64; 3],
        targets: &ActionTargets,
    ) -> Option<Vec<(Vec<f64>, f64)>> {
        let obj = object_frame(self.object, targets, base[2])?;
        let to_base = Iso3::planar(base[0], base[1], base[2], 0.0).inverse();
        let mut prev: Option<[f64; 7]> = None;
        let mut out = Vec::with_capacity(self.phases.len());
        for ph in &self.phases {
            let target = to_base.mul(&obj.mul(&ph.target.iso()));
            let mut best = model.ik(ph.torso, &target, &ph.seed, &STOW_ARM);
            if let Some(p) = prev {
                if best.1 > 1e-3 {
                    let alt = model.ik(ph.torso, &target, &p, &STOW_ARM);
                    if alt.1 < best.1 {
                        best = alt;
                    }
                }
            }
            prev = Some(best.0);
            let mut g = vec![ph.torso];
            g.extend_from_slice(&best.0);
            out.push((g, best.1));
        }
        Some(out)
    }
}

/// Runs an [`ArmModel`] in the world: averages the localisation for a few steps while holding
/// still, solves the phase goals, then runs the phases one after the other.
pub struct ArmController {
    model: ArmModel,
    robot: RobotModel,
    cfg: ControllersConfig,
    dt: f64,
    targets: Option<ActionTargets>,
    loc_sum: [f64; 3],
    loc_n: usize,
    yaw_ref: f64,
    goals: Vec<Vec<f64>>,
    phase: usize,
    runner: Option<DmpRunner>,
    hold: (f64, [f64; 7]),
    done: bool,
    failed: bool,
    ik_error: f64,
    /// Whether the fingers held the cube in this grasp's lift.
    held: bool,
    /// Grasps started again after a slip.
    regrasps: usize,
}

impl ArmController {
    /// A controller for `model` with the robot `robot` at control period `dt`.
    pub fn new(model: ArmModel, robot: RobotModel, cfg: ControllersConfig, dt: f64) -> Self {
        Self {
            model,
            robot,
            cfg,
            dt,
            targets: None,
            loc_sum: [0.0; 3],
            loc_n: 0,
            yaw_ref: 0.0,
            goals: Vec::new(),
            phase: 0,
            runner: None,
            hold: (0.0, [0.0; 7]),
            done: false,
            failed: false,
            ik_error: 0.0,
            held: false,
            regrasps: 0,
        }
    }

    /// Grasps started again after the cube slid out of the fingers.
    pub fn regrasps(&self) -> usize {
        self.regrasps
    }

    /// Whether the cube just slid out of the fingers during a pick's lift (they rested on it
    /// in the grip, and now closed past it), with a re-grasp left: then the phases start over.
    fn slipped(&mut self, obs: &Observation) -> bool {
        let k = self.phase;
        let ph = &self.model.phases;
        if self.model.object != ObjectKind::Cube || !ph[k].gripper_closed || ph[0].gripper_closed {
            return false;
        }
        if !(k > 0 && ph[k - 1].gripper_closed) {
            return false; // not after the grip phase
        }
        let opening = mean_opening(obs.finger_pos);
        if opening > HOLDING_OPENING {
            self.held = true;
        }
        self.held && closed_past(opening) && self.regrasps < self.cfg.regrasps
    }

    /// Whether the controller could not plan (no object pose, or a DMP refused its goal).
    pub fn failed(&self) -> bool {
        self.failed
    }

    /// The largest inverse-kinematics error of the phase goals (m + 0.05 rad), once planned.
    pub fn ik_error(&self) -> f64 {
        self.ik_error
    }

    fn gripper(&self, closed: bool) -> GripperCommand {
        if closed {
            GripperCommand::Close {
                force: self.model.grip_force,
            }
        } else {
            GripperCommand::Open
        }
    }

    fn plan(&mut self) -> Result<()> {
        let n = self.loc_n.max(1) as f64;
        let base = [
            self.loc_sum[0] / n,
            self.loc_sum[1] / n,
            self.yaw_ref + self.loc_sum[2] / n,
        ];
        let targets = self.targets.as_ref().expect("started");
        let goals = self
            .model
            .joint_goals(&self.robot, base, targets)
            .ok_or_else(|| ControllersError::MissingEvent {
                action: targets.name.clone(),
                source_name: "run time".into(),
                problem: "the targets have no object pose".into(),
            })?;
        self.ik_error = goals.iter().map(|g| g.1).fold(0.0, f64::max);
        self.goals = goals.into_iter().map(|g| g.0).collect();
        let mut start = vec![self.hold.0];
        start.extend_from_slice(&self.hold.1);
        self.start_phase(0, start, None)
    }

    fn start_phase(&mut self, k: usize, start: Vec<f64>, vel: Option<Vec<f64>>) -> Result<()> {
        let ph = &self.model.phases[k];
        let mut spec = RolloutSpec::new()
            .with_start(start)
            .with_goal(self.goals[k].clone())
            .with_dt(self.dt);
        if let Some(v) = vel {
            spec = spec.with_start_velocity(v);
        }
        self.runner = Some(
            ph.dmp
                .runner(&spec)
                .map_err(|e| dmp_err("arm", format!("phase {}", ph.name), e))?,
        );
        self.phase = k;
        Ok(())
    }
}

impl ActionController for ArmController {
    fn start(&mut self, obs: &Observation, targets: &ActionTargets) {
        self.targets = Some(targets.clone());
        self.loc_sum = [0.0; 3];
        self.loc_n = 0;
        self.yaw_ref = obs.loc[2];
        self.hold = (obs.torso, obs.q);
        self.runner = None;
        self.done = false;
        self.failed = false;
        self.held = false;
        self.regrasps = 0;
    }

    fn step(&mut self, obs: &Observation) -> ControlOutput {
        let first_closed = self.model.phases.first().is_some_and(|p| p.gripper_closed);
        let mut cmd = RobotCommand::hold(self.hold.0, self.hold.1);
        cmd.gripper = self.gripper(first_closed);
        if self.done || self.failed {
            if let Some(p) = self.model.phases.last() {
                cmd.gripper = self.gripper(p.gripper_closed);
            }
            return ControlOutput {
                command: cmd,
                done: true,
            };
        }
        if self.runner.is_none() {
            // Average the localisation while holding still, then plan.
            self.loc_sum[0] += obs.loc[0];
            self.loc_sum[1] += obs.loc[1];
            self.loc_sum[2] += wrap_angle(obs.loc[2] - self.yaw_ref);
            self.loc_n += 1;
            if self.loc_n >= self.cfg.loc_average_steps.max(1) && self.plan().is_err() {
                self.failed = true;
            }
            return ControlOutput {
                command: cmd,
                done: self.failed,
            };
        }
        if self.slipped(obs) {
            // Grasp again from the reach, the gripper open (the cube is still below).
            self.regrasps += 1;
            self.held = false;
            let mut start = vec![self.hold.0];
            start.extend_from_slice(&self.hold.1);
            if self.start_phase(0, start, None).is_err() {
                self.failed = true;
            }
        }
        let k = self.phase;
        let closed = self.model.phases[k].gripper_closed;
        cmd.gripper = self.gripper(closed);
        let r = self.runner.as_mut().expect("checked");
        let (pos, vel, finished) = match r.step(self.dt) {
            Ok(s) => (s.position.clone(), s.velocity.clone(), s.t >= r.duration()),
            Err(_) => {
                self.failed = true;
                return ControlOutput {
                    command: cmd,
                    done: true,
                };
            }
        };
        cmd.torso = pos[0];
        cmd.arm.copy_from_slice(&pos[1..8]);
        self.hold = (cmd.torso, cmd.arm);
        if finished {
            if k + 1 < self.model.phases.len() {
                if self.start_phase(k + 1, pos, Some(vel)).is_err() {
                    self.failed = true;
                }
            } else {
                self.done = true;
            }
        }
        ControlOutput {
            command: cmd,
            done: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_frame_yaw_is_reduced_to_the_face_nearest_the_base_heading() {
        let mut t = ActionTargets {
            kind: planguard_sim::ActionKind::Pick,
            name: "pick".into(),
            target: "cube1".into(),
            table: "TableA".into(),
            base_goal: planguard_sim::Pose2::default(),
            cube: Some("cube1".into()),
            cube_pos: Some([1.0, 0.0, 0.745]),
            cube_yaw: 1.4,
            cube_size: 0.05,
            place_point: None,
        };
        let f = object_frame(ObjectKind::Cube, &t, 0.0).expect("frame");
        // 1.4 rad is 1.4 - pi/2 = -0.17 rad from a face.
        assert!((f.rot.yaw() - (1.4 - FRAC_PI_2)).abs() < 1e-9);
        t.cube_pos = None;
        assert!(object_frame(ObjectKind::Cube, &t, 0.0).is_none());
        assert!(object_frame(ObjectKind::PlacePoint, &t, 0.0).is_none());
    }

    #[test]
    fn orthonormalise_restores_a_rotation() {
        let r = Mat3::rot_z(0.3);
        let mut m = r;
        m.0[0][1] += 0.01;
        let o = orthonormalise(m);
        let i = o.mul(&o.transpose());
        for a in 0..3 {
            for b in 0..3 {
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((i.0[a][b] - want).abs() < 1e-12);
            }
        }
        assert!((o.yaw() - 0.3).abs() < 0.01);
    }
}
