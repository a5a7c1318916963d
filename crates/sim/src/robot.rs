//! The robot description: a URDF read with urdf-rs, reduced to what the simulator needs (the
//! torso + 7-joint arm chain to `gripper_link`, two prismatic fingers, link masses), plus exact
//! forward kinematics and a damped-least-squares inverse kinematics.

use crate::error::Result;
use crate::math::{add, cross, dot, norm, scale, sub, Iso3, Mat3, V3};
use crate::urdf::{check_joint, joint_spec, structure, v3};
pub use crate::urdf::{JointKind, JointSpec};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Default robot description shipped with the repository.
pub const DEFAULT_ROBOT: &str = "assets/robots/fetch.urdf";

/// A box collision shape of the gripper (palm or finger pad), in its link frame.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BoxShape {
    /// Centre of the box in the link frame.
    pub center: V3,
    /// Half extents.
    pub half: V3,
}

/// The robot: the chain base_link -> torso (prismatic) -> 7 arm joints -> fixed joints ->
/// gripper_link, and the two finger joints.
#[derive(Debug, Clone, Serialize)]
pub struct RobotModel {
    /// Robot name from the URDF.
    pub name: String,
    /// The file it came from.
    pub path: PathBuf,
    /// All joints from base_link to gripper_link, in order (including fixed ones).
    pub chain: Vec<JointSpec>,
    /// Index in `chain` of the torso joint.
    pub torso_index: usize,
    /// Indices in `chain` of the seven arm joints.
    pub arm_indices: [usize; 7],
    /// The first ("right") finger joint; the second mirrors it.
    pub finger_r: JointSpec,
    /// The second ("left") finger joint.
    pub finger_l: JointSpec,
    /// Palm collision box in the gripper_link frame.
    pub palm: BoxShape,
    /// Finger pad box in the finger link frame.
    pub pad: BoxShape,
    /// Base footprint radius (m), from the base_link cylinder.
    pub base_radius: f64,
    /// Mass of the gripper link (kg) with its COM in the gripper frame.
    pub gripper_mass: f64,
    /// COM of the gripper link in its frame.
    pub gripper_com: V3,
}

fn first_box(link: &urdf_rs::Link) -> Option<BoxShape> {
    link.collision.iter().find_map(|c| match &c.geometry {
        urdf_rs::Geometry::Box { size } => Some(BoxShape {
            center: v3(&c.origin.xyz),
            half: [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
        }),
        _ => None,
    })
}

impl RobotModel {
    /// Loads and checks a URDF. Errors name the file and what is missing (no gripper_link, not
    /// exactly one prismatic torso plus seven revolute joints, missing finger joints, ...).
    pub fn load(path: impl AsRef<Path>) -> Result<RobotModel> {
        let path = path.as_ref();
        Self::from_urdf_str(&crate::urdf::read(path)?, path)
    }

    /// Parses a URDF from a string (`path` is only used in messages).
    pub fn from_urdf_str(text: &str, path: &Path) -> Result<RobotModel> {
        let robot = crate::urdf::parse(text, path)?;
        let serr = |m: String| structure(path, m);
        let link = |name: &str| robot.links.iter().find(|l| l.name == name);
        if link("base_link").is_none() {
            return Err(serr("no link named `base_link`".into()));
        }
        if link("gripper_link").is_none() {
            return Err(serr("no link named `gripper_link`".into()));
        }
        let to_spec = |j: &urdf_rs::Joint| joint_spec(&robot, j).map_err(serr);
        // Walk back from gripper_link to base_link.
        let mut chain = Vec::new();
        let mut cur = "gripper_link".to_string();
        while cur != "base_link" {
            let j = robot
                .joints
                .iter()
                .find(|j| j.child.link == cur)
                .ok_or_else(|| {
                    serr(format!(
                        "link `{cur}` has no parent joint; gripper_link must connect to base_link"
                    ))
                })?;
            chain.push(to_spec(j)?);
            cur = j.parent.link.clone();
            if chain.len() > 64 {
                return Err(serr("joint chain has a loop".into()));
            }
        }
        chain.reverse();
        let movable: Vec<usize> = (0..chain.len())
            .filter(|&i| chain[i].kind != JointKind::Fixed)
            .collect();
        if movable.len() != 8 || chain[movable[0]].kind != JointKind::Prismatic {
            return Err(serr(format!(
                "expected a prismatic torso joint then 7 revolute/continuous arm joints between base_link and gripper_link, found {} movable joints ({})",
                movable.len(),
                movable.iter().map(|&i| chain[i].name.as_str()).collect::<Vec<_>>().join(", ")
            )));
        }
        for &i in &movable[1..] {
            if chain[i].kind == JointKind::Prismatic {
                return Err(serr(format!(
                    "arm joint `{}` is prismatic; expected revolute or continuous",
                    chain[i].name
                )));
            }
        }
        for j in &chain {
            if j.kind != JointKind::Fixed && (!j.velocity.is_finite() || j.velocity <= 0.0) {
                return Err(serr(format!(
                    "joint `{}` has no positive velocity limit",
                    j.name
                )));
            }
        }
        // Limits and axes the kinematics can use: a NaN or inverted limit made the inverse
        // kinematics panic (`sim run`, `collect`), and `robot check` printed NaN.
        for j in chain.iter().filter(|j| j.kind != JointKind::Fixed) {
            check_joint(j).map_err(|m| serr(format!("joint `{}` {m}", j.name)))?;
        }
        let fingers: Vec<JointSpec> = robot
            .joints
            .iter()
            .filter(|j| {
                j.parent.link == "gripper_link"
                    && matches!(j.joint_type, urdf_rs::JointType::Prismatic)
            })
            .map(to_spec)
            .collect::<Result<_>>()?;
        for j in &fingers {
            check_joint(j).map_err(|m| serr(format!("finger joint `{}` {m}", j.name)))?;
        }
        if fingers.len() != 2 {
            return Err(serr(format!(
                "expected 2 prismatic finger joints with parent gripper_link, found {}",
                fingers.len()
            )));
        }
        let pad_link = link(&fingers[0].child).expect("child exists");
        let pad = first_box(pad_link).ok_or_else(|| {
            serr(format!(
                "finger link `{}` needs a box collision shape (the pad)",
                pad_link.name
            ))
        })?;
        let glink = link("gripper_link").expect("checked");
        let palm = first_box(glink)
            .ok_or_else(|| serr("gripper_link needs a box collision shape (the palm)".into()))?;
        let base = link("base_link").expect("checked");
        let base_radius = base
            .collision
            .iter()
            .find_map(|c| match &c.geometry {
                urdf_rs::Geometry::Cylinder { radius, .. } => Some(*radius),
                _ => None,
            })
            .unwrap_or(0.28);
        let torso_index = movable[0];
        let mut arm_indices = [0usize; 7];
        arm_indices.copy_from_slice(&movable[1..]);
        Ok(RobotModel {
            name: robot.name.clone(),
            path: path.to_path_buf(),
            chain,
            torso_index,
            arm_indices,
            finger_r: fingers[0].clone(),
            finger_l: fingers[1].clone(),
            palm,
            pad,
            base_radius,
            gripper_mass: glink.inertial.mass.value,
            gripper_com: v3(&glink.inertial.origin.xyz),
        })
    }

    /// The seven arm joints, in chain order.
    pub fn arm_joints(&self) -> Vec<&JointSpec> {
        self.arm_indices.iter().map(|&i| &self.chain[i]).collect()
    }

    /// The torso joint.
    pub fn torso_joint(&self) -> &JointSpec {
        &self.chain[self.torso_index]
    }

    /// Forward kinematics: the pose of every chain joint's child link in base_link, for torso
    /// height `torso` and arm joint values `q`. The last entry is gripper_link.
    pub fn link_poses(&self, torso: f64, q: &[f64; 7]) -> Vec<Iso3> {
        let mut out = Vec::with_capacity(self.chain.len());
        let mut t = Iso3::IDENTITY;
        let mut k = 0;
        for (i, j) in self.chain.iter().enumerate() {
            let v = if i == self.torso_index {
                torso
            } else if j.kind != JointKind::Fixed {
                let v = q[k];
                k += 1;
                v
            } else {
                0.0
            };
            t = t.mul(&j.origin).mul(&j.motion(v));
            out.push(t);
        }
        out
    }

    /// Pose of gripper_link in base_link.
    pub fn fk(&self, torso: f64, q: &[f64; 7]) -> Iso3 {
        *self
            .link_poses(torso, q)
            .last()
            .expect("chain is non-empty")
    }

    /// Joint axes (world direction) and positions in base_link for the movable arm joints, used
    /// for gravity torques and the Jacobian.
    pub fn arm_axes(&self, torso: f64, q: &[f64; 7]) -> Vec<(V3, V3)> {
        let mut out = Vec::with_capacity(7);
        let mut t = Iso3::IDENTITY;
        let mut k = 0;
        for (i, j) in self.chain.iter().enumerate() {
            let frame = t.mul(&j.origin);
            let v = if i == self.torso_index {
                torso
            } else if j.kind != JointKind::Fixed {
                out.push((frame.rot.apply(j.axis), frame.trans));
                let v = q[k];
                k += 1;
                v
            } else {
                0.0
            };
            t = frame.mul(&j.motion(v));
        }
        out
    }

    /// Gravity torques (N m) each arm joint must supply to hold the arm still, plus a load force
    /// `load` (N, base frame) acting at `load_point` (base frame). `gravity_dir` is gravity in
    /// the base frame (normally (0, 0, -9.81)).
    pub fn gravity_efforts(
        &self,
        torso: f64,
        q: &[f64; 7],
        gravity: V3,
        load: V3,
        load_point: V3,
    ) -> [f64; 7] {
        let poses = self.link_poses(torso, q);
        let axes = self.arm_axes(torso, q);
        // Mass points of all links after each joint.
        let mut masses: Vec<(usize, f64, V3)> = Vec::new();
        for (i, j) in self.chain.iter().enumerate() {
            if j.child_mass > 0.0 {
                masses.push((i, j.child_mass, poses[i].apply(j.child_com)));
            }
        }
        let g_pose = *poses.last().expect("non-empty");
        // Fingers ride on the gripper.
        let fm = self.finger_r.child_mass + self.finger_l.child_mass;
        let mut out = [0.0; 7];
        for (k, (axis, p)) in axes.iter().enumerate() {
            let ci = self.arm_indices[k];
            let mut tau = 0.0;
            for &(i, m, c) in &masses {
                if i >= ci {
                    tau += dot(cross(sub(c, *p), scale(gravity, m)), *axis);
                }
            }
            tau += dot(cross(sub(g_pose.trans, *p), scale(gravity, fm)), *axis);
            tau += dot(cross(sub(load_point, *p), load), *axis);
            out[k] = -tau;
        }
        out
    }

    /// Inverse kinematics for gripper_link: damped least squares on position and orientation,
    /// starting from `seed` (then a few fixed restarts), respecting joint limits. Returns the
    /// joints and the remaining error (position m + 0.05 x orientation rad); the caller decides
    /// whether the error is acceptable.
    pub fn ik(
        &self,
        torso: f64,
        target: &Iso3,
        seed: &[f64; 7],
        rest: &[f64; 7],
    ) -> ([f64; 7], f64) {
        let first = self.ik_from(torso, target, seed, rest);
        if first.1 < 1e-4 {
            return first;
        }
        // Deterministic restarts: the rest posture and an elbow-up posture facing the target.
        let pan =
            target.trans[1].atan2(target.trans[0] - self.chain[self.arm_indices[0]].origin_xyz[0]);
        let seeds = [
            *rest,
            [pan, -0.6, 0.0, 1.6, 0.0, 0.6, 0.0],
            [pan, 0.0, 0.0, 1.0, 0.0, 0.5, 0.0],
        ];
        let mut best = first;
        for s in seeds.iter() {
            let r = self.ik_from(torso, target, s, rest);
            if r.1 < best.1 {
                best = r;
            }
            if best.1 < 1e-4 {
                break;
            }
        }
        best
    }

    fn ik_from(
        &self,
        torso: f64,
        target: &Iso3,
        seed: &[f64; 7],
        rest: &[f64; 7],
    ) -> ([f64; 7], f64) {
        let joints = self.arm_joints();
        let mut q = *seed;
        let mut best = (q, f64::INFINITY);
        for _ in 0..200 {
            let t = self.fk(torso, &q);
            let ep = sub(target.trans, t.trans);
            let er = target.rot.mul(&t.rot.transpose()).log();
            let pe = norm(ep);
            let score = pe + 0.05 * norm(er);
            if score < best.1 {
                best = (q, score);
            }
            if pe < 1e-5 && norm(er) < 1e-4 {
                return (q, score);
            }
            let e = [ep[0], ep[1], ep[2], er[0] * 0.5, er[1] * 0.5, er[2] * 0.5];
            // Geometric Jacobian.
            let axes = self.arm_axes(torso, &q);
            let mut jac = [[0.0f64; 7]; 6];
            for (k, (a, p)) in axes.iter().enumerate() {
                let lin = cross(*a, sub(t.trans, *p));
                for r in 0..3 {
                    jac[r][k] = lin[r];
                    jac[r + 3][k] = a[r] * 0.5;
                }
            }
            // dq = J^T (J J^T + l^2 I)^-1 e  + null-space pull to rest.
            let lambda2 = 1e-4;
            let mut a = [[0.0f64; 6]; 6];
            for (r, row) in a.iter_mut().enumerate() {
                for (c, v) in row.iter_mut().enumerate() {
                    *v = (0..7).map(|k| jac[r][k] * jac[c][k]).sum::<f64>()
                        + if r == c { lambda2 } else { 0.0 };
                }
            }
            let y = solve6(a, e);
            let mut dq = [0.0; 7];
            for (k, d) in dq.iter_mut().enumerate() {
                *d = (0..6).map(|r| jac[r][k] * y[r]).sum();
            }
            // Null-space pull toward the rest posture (small, keeps solutions tidy).
            let mut pull = [0.0; 7];
            for k in 0..7 {
                pull[k] = 0.05 * (rest[k] - q[k]);
            }
            // Project pull: pull - J^T (JJ^T)^-1 J pull.
            let jp: Vec<f64> = (0..6)
                .map(|r| (0..7).map(|k| jac[r][k] * pull[k]).sum())
                .collect();
            let yp = solve6(a, [jp[0], jp[1], jp[2], jp[3], jp[4], jp[5]]);
            for k in 0..7 {
                let proj: f64 = (0..6).map(|r| jac[r][k] * yp[r]).sum();
                dq[k] += pull[k] - proj;
            }
            let step = dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let s = if step > 0.3 { 0.3 / step } else { 1.0 };
            for k in 0..7 {
                q[k] = joints[k].clamp(q[k] + dq[k] * s);
            }
        }
        (best.0, best.1)
    }
}

/// Solves a 6x6 symmetric positive system by Gaussian elimination with partial pivoting.
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> [f64; 6] {
    for c in 0..6 {
        let mut p = c;
        for r in c + 1..6 {
            if a[r][c].abs() > a[p][c].abs() {
                p = r;
            }
        }
        a.swap(c, p);
        b.swap(c, p);
        let d = a[c][c];
        if d.abs() < 1e-15 {
            continue;
        }
        for r in c + 1..6 {
            let f = a[r][c] / d;
            for k in c..6 {
                a[r][k] -= f * a[c][k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 6];
    for c in (0..6).rev() {
        let s: f64 = (c + 1..6).map(|k| a[c][k] * x[k]).sum();
        x[c] = if a[c][c].abs() < 1e-15 {
            0.0
        } else {
            (b[c] - s) / a[c][c]
        };
    }
    x
}

/// Top-down gripper orientation in the base frame: approach axis (gripper x) pointing down,
/// fingers closing along the horizontal direction at angle `finger_yaw`.
pub fn top_down(finger_yaw: f64) -> Mat3 {
    let x = [0.0, 0.0, -1.0];
    let y = [finger_yaw.cos(), finger_yaw.sin(), 0.0];
    let z = cross(x, y);
    Mat3::from_cols(x, y, z)
}

/// Convenience: gripper position in base frame.
pub fn gripper_position(model: &RobotModel, torso: f64, q: &[f64; 7]) -> V3 {
    model.fk(torso, q).trans
}

#[allow(dead_code)]
fn _unused(a: V3, b: V3) -> V3 {
    add(a, b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> RobotModel {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/fetch.urdf");
        RobotModel::load(p).expect("fetch.urdf loads")
    }

    #[test]
    fn fk_at_zero_matches_fetch() {
        let m = model();
        let t = m.fk(0.0, &[0.0; 7]);
        assert!((t.trans[0] - 1.128).abs() < 5e-4, "x {}", t.trans[0]);
        assert!(t.trans[1].abs() < 1e-12);
        assert!((t.trans[2] - 0.786).abs() < 5e-4, "z {}", t.trans[2]);
    }

    #[test]
    fn fk_hand_computed_configurations() {
        let m = model();
        // Torso up 0.3, shoulder pan 90 deg: the arm points along +y.
        let t = m.fk(
            0.3,
            &[std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        let reach = 0.117 + 0.219 + 0.133 + 0.197 + 0.1245 + 0.1385 + 0.16645;
        assert!((t.trans[0] - (-0.086875 + 0.119525)).abs() < 1e-9);
        assert!((t.trans[1] - reach).abs() < 1e-9);
        assert!((t.trans[2] - (0.37743 + 0.3 + 0.34858 + 0.06)).abs() < 1e-9);
        // Shoulder lift +90 deg: everything after the shoulder points straight down.
        let t = m.fk(
            0.0,
            &[0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        let down = reach - 0.117;
        assert!((t.trans[0] - (-0.086875 + 0.119525 + 0.117)).abs() < 1e-9);
        assert!((t.trans[2] - (0.37743 + 0.34858 + 0.06 - down)).abs() < 1e-9);
        // Elbow +90 deg: upper arm forward, forearm down.
        let t = m.fk(
            0.0,
            &[0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0],
        );
        let x = -0.086875 + 0.119525 + 0.117 + 0.219 + 0.133;
        assert!((t.trans[0] - x).abs() < 1e-9);
        assert!((t.trans[2] - (0.786 - (0.197 + 0.1245 + 0.1385 + 0.16645))).abs() < 1e-3);
    }

    #[test]
    fn ik_reaches_a_top_down_pose() {
        let m = model();
        let rest = [0.0, -0.6, 0.0, 1.6, 0.0, 0.6, 0.0];
        let target = Iso3::new(top_down(std::f64::consts::FRAC_PI_2), [0.65, 0.05, 0.8]);
        let (q, err) = m.ik(0.3, &target, &rest, &rest);
        assert!(err < 1e-3, "ik error {err}");
        let t = m.fk(0.3, &q);
        assert!(norm(sub(t.trans, target.trans)) < 1e-3);
    }

    #[test]
    fn regression_a_nan_or_inverted_joint_limit_panicked_the_inverse_kinematics() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/fetch.urdf");
        let fetch = std::fs::read_to_string(path).unwrap();
        let good = r#"<axis xyz="0 1 0"/><limit lower="-1.221" upper="1.518""#;
        assert!(fetch.contains(good));
        for (bad, expect) in [
            (
                r#"<axis xyz="0 1 0"/><limit lower="NaN" upper="1.518""#,
                "not finite",
            ),
            (
                r#"<axis xyz="0 1 0"/><limit lower="1.6" upper="1.518""#,
                "above its upper",
            ),
            (
                r#"<axis xyz="0 0 0"/><limit lower="-1.221" upper="1.518""#,
                "zero axis",
            ),
        ] {
            let text = fetch.replacen(good, bad, 1);
            let e = RobotModel::from_urdf_str(&text, Path::new("bad.urdf"))
                .expect_err(expect)
                .to_string();
            assert!(
                e.contains("bad.urdf") && e.contains("shoulder_lift_joint") && e.contains(expect),
                "{e}"
            );
        }
    }

    /// Issue 16: a cyclic joint tree (and a link with two parents) was accepted.
    #[test]
    fn a_joint_cycle_or_a_link_with_two_parents_is_refused() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/fetch.urdf");
        let fetch = std::fs::read_to_string(path).unwrap();
        let extra = |joints: &str| fetch.replacen("</robot>", &format!("{joints}</robot>"), 1);
        let cycle = extra(
            r#"<link name="a"/><link name="b"/>
            <joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>
            <joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint>"#,
        );
        let e = RobotModel::from_urdf_str(&cycle, Path::new("bad.urdf"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.urdf") && e.contains("cycle"), "{e}");
        let two = extra(
            r#"<joint name="again" type="fixed"><parent link="base_link"/><child link="gripper_link"/></joint>"#,
        );
        let e = RobotModel::from_urdf_str(&two, Path::new("bad.urdf"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("child of two joints") && e.contains("gripper_link"),
            "{e}"
        );
        let dangling = extra(
            r#"<joint name="nowhere" type="fixed"><parent link="base_link"/><child link="ghost"/></joint>"#,
        );
        let e = RobotModel::from_urdf_str(&dangling, Path::new("bad.urdf"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("ghost") && e.contains("does not exist"), "{e}");
    }

    #[test]
    fn urdf_without_gripper_link_is_an_error() {
        let text = r#"<robot name="x"><link name="base_link"/></robot>"#;
        let e = RobotModel::from_urdf_str(text, Path::new("bad.urdf")).unwrap_err();
        let s = e.to_string();
        assert!(s.contains("bad.urdf") && s.contains("gripper_link"), "{s}");
    }
}
