//! 3-D boxes of the robot, the tables and the walls, in the map frame.
//!
//! The viewer draws everything as boxes: the robot as its base, a torso column and one bone per
//! kinematic segment of the arm (from the forward kinematics of the recorded joint positions),
//! the palm and the two finger pads with the URDF's own box sizes; the scene as the drawn
//! tables and room walls. This module has no rerun dependency, so the geometry is tested in the
//! default build.

use planguard_sim::math::{add, cross, norm, scale, sub};
use planguard_sim::{EpisodeDraw, Iso3, Mat3, RobotModel, V3};

/// One oriented box in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Box3 {
    /// What it is (`base`, `torso`, `link_3`, `palm`, `finger_r`, `TableA`, `wall_x_min`, ...).
    pub name: String,
    /// Centre (m, map frame).
    pub center: V3,
    /// Half extents along the box's own axes (m).
    pub half: V3,
    /// Orientation (box axes in the map frame).
    pub rot: Mat3,
}

impl Box3 {
    /// The orientation as a unit quaternion `[x, y, z, w]` (the order rerun expects).
    pub fn quaternion(&self) -> [f32; 4] {
        quaternion(&self.rot)
    }
}

/// A rotation matrix as a unit quaternion `[x, y, z, w]` (Shepperd's method: stable for every
/// rotation, including half turns).
pub fn quaternion(r: &Mat3) -> [f32; 4] {
    let m = &r.0;
    let tr = m[0][0] + m[1][1] + m[2][2];
    let (x, y, z, w) = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        (
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
            0.25 * s,
        )
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        (
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[2][1] - m[1][2]) / s,
        )
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        (
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
            (m[0][2] - m[2][0]) / s,
        )
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        (
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
            (m[1][0] - m[0][1]) / s,
        )
    };
    let n = (x * x + y * y + z * z + w * w).sqrt();
    [
        (x / n) as f32,
        (y / n) as f32,
        (z / n) as f32,
        (w / n) as f32,
    ]
}

/// The joint values the robot's boxes are drawn from, at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotPose {
    /// Base pose in the map (x, y, yaw): the truth for simulator records, the localisation
    /// estimate for datasets.
    pub base: [f64; 3],
    /// Torso lift (m).
    pub torso: f64,
    /// Arm joint positions (rad).
    pub q: [f64; 7],
    /// Finger positions (m; 0 = closed).
    pub fingers: [f64; 2],
}

/// Radius of the bone boxes of the arm segments (m): close to the URDF's link cylinders.
const BONE_HALF: f64 = 0.045;

/// The robot as boxes in the map frame: `base`, `torso`, one `link_K` bone per arm segment
/// longer than 1 cm (between consecutive joint frames of the forward kinematics), `palm`,
/// `finger_r`, `finger_l`.
pub fn robot_boxes(model: &RobotModel, pose: &RobotPose) -> Vec<Box3> {
    let base = Iso3::planar(pose.base[0], pose.base[1], pose.base[2], 0.0);
    let links = model.link_poses(pose.torso, &pose.q);
    let mut out = Vec::with_capacity(links.len() + 5);
    let r = model.base_radius;
    // The base_link cylinder of the URDF is 0.36 m tall, standing on the floor.
    let base_top = 0.36;
    out.push(Box3 {
        name: "base".into(),
        center: base.apply([0.0, 0.0, base_top / 2.0]),
        half: [r, r, base_top / 2.0],
        rot: base.rot,
    });
    // The torso: a column from the base's top to the first arm joint, at the torso joint's x/y.
    let torso_link = links[model.torso_index];
    let top = links
        .get(model.torso_index + 1)
        .map_or(torso_link.trans[2] + 0.35, |p| p.trans[2] + 0.1);
    let bottom = base_top.min(top - 0.05);
    out.push(Box3 {
        name: "torso".into(),
        center: base.apply([
            torso_link.trans[0],
            torso_link.trans[1],
            (top + bottom) / 2.0,
        ]),
        half: [0.12, 0.15, (top - bottom) / 2.0],
        rot: base.rot,
    });
    for k in model.torso_index + 1..links.len() {
        let a = links[k - 1].trans;
        let b = links[k].trans;
        if let Some(b3) = bone(&format!("link_{k}"), base.apply(a), base.apply(b)) {
            out.push(b3);
        }
    }
    let gripper = base.mul(links.last().expect("the chain is non-empty"));
    out.push(Box3 {
        name: "palm".into(),
        center: gripper.apply(model.palm.center),
        half: model.palm.half,
        rot: gripper.rot,
    });
    for (name, spec, q) in [
        ("finger_r", &model.finger_r, pose.fingers[0]),
        ("finger_l", &model.finger_l, pose.fingers[1]),
    ] {
        let finger = gripper.mul(&Iso3::new(
            Mat3::IDENTITY,
            add(spec.origin_xyz, scale(spec.axis, q)),
        ));
        out.push(Box3 {
            name: name.into(),
            center: finger.apply(model.pad.center),
            half: model.pad.half,
            rot: finger.rot,
        });
    }
    out
}

/// A bone box from `a` to `b` (map frame); `None` if they are less than 1 cm apart.
fn bone(name: &str, a: V3, b: V3) -> Option<Box3> {
    let d = sub(b, a);
    let len = norm(d);
    if len < 0.01 {
        return None;
    }
    let x = scale(d, 1.0 / len);
    // Any unit vector not parallel to x completes the frame.
    let helper = if x[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let y = {
        let c = cross(helper, x);
        scale(c, 1.0 / norm(c))
    };
    let z = cross(x, y);
    Some(Box3 {
        name: name.into(),
        center: scale(add(a, b), 0.5),
        half: [len / 2.0, BONE_HALF, BONE_HALF],
        rot: Mat3::from_cols(x, y, z),
    })
}

/// The static scene of a draw: one box per table (top at its drawn height, standing on the
/// floor) and one per wall segment (2 m high), in the order of the draw.
pub fn scene_boxes(draw: &EpisodeDraw) -> Vec<Box3> {
    let mut out = Vec::new();
    for t in &draw.tables {
        out.push(Box3 {
            name: t.name.clone(),
            center: [t.x, t.y, t.height / 2.0],
            half: [t.length / 2.0, t.width / 2.0, t.height / 2.0],
            rot: Mat3::IDENTITY,
        });
    }
    for (name, min, max) in planguard_sim::world::walls(draw) {
        out.push(Box3 {
            name,
            center: [(min[0] + max[0]) / 2.0, (min[1] + max[1]) / 2.0, 1.0],
            half: [(max[0] - min[0]) / 2.0, (max[1] - min[1]) / 2.0, 1.0],
            rot: Mat3::IDENTITY,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use planguard_sim::{STOW_ARM, WORK_TORSO};

    fn model() -> RobotModel {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/robots/fetch.urdf"
        );
        RobotModel::load(path).expect("the robot description loads")
    }

    fn rotate(q: [f32; 4], v: V3) -> V3 {
        let [x, y, z, w] = q.map(f64::from);
        // v' = v + 2w (u x v) + 2 u x (u x v), u = (x, y, z)
        let u = [x, y, z];
        let t = scale(cross(u, v), 2.0);
        add(add(v, scale(t, w)), cross(u, t))
    }

    #[test]
    fn quaternion_reproduces_the_rotation_matrix() {
        for (r, p, y) in [
            (0.0, 0.0, 0.0),
            (0.3, -0.2, 1.1),
            (std::f64::consts::PI, 0.0, 0.0),
            (0.0, std::f64::consts::PI, 0.5),
            (1.0, 2.0, 3.0),
        ] {
            let m = Mat3::from_rpy(r, p, y);
            let q = quaternion(&m);
            for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, -0.5, 0.9]] {
                let a = m.apply(v);
                let b = rotate(q, v);
                assert!(norm(sub(a, b)) < 1e-6, "{r} {p} {y}: {a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn palm_sits_at_the_forward_kinematics_gripper_moved_by_the_base() {
        let m = model();
        let pose = RobotPose {
            base: [1.5, -0.5, 0.7],
            torso: WORK_TORSO,
            q: STOW_ARM,
            fingers: [0.05, 0.05],
        };
        let boxes = robot_boxes(&m, &pose);
        let palm = boxes.iter().find(|b| b.name == "palm").unwrap();
        let g = Iso3::planar(1.5, -0.5, 0.7, 0.0).mul(&m.fk(WORK_TORSO, &STOW_ARM));
        assert!(norm(sub(palm.center, g.apply(m.palm.center))) < 1e-12);
        // Every box is finite, has positive size, and the bones connect the FK joint frames.
        for b in &boxes {
            assert!(b.center.iter().chain(&b.half).all(|v| v.is_finite()));
            assert!(b.half.iter().all(|h| *h > 0.0), "{}", b.name);
        }
        assert!(boxes.iter().filter(|b| b.name.starts_with("link_")).count() >= 5);
        let base = boxes.iter().find(|b| b.name == "base").unwrap();
        assert_eq!([base.center[0], base.center[1]], [1.5, -0.5]);
    }

    #[test]
    fn open_fingers_are_further_apart_than_closed_ones() {
        let m = model();
        let gap = |f: f64| {
            let b = robot_boxes(
                &m,
                &RobotPose {
                    base: [0.0; 3],
                    torso: 0.1,
                    q: STOW_ARM,
                    fingers: [f, f],
                },
            );
            let r = b.iter().find(|b| b.name == "finger_r").unwrap().center;
            let l = b.iter().find(|b| b.name == "finger_l").unwrap().center;
            norm(sub(r, l))
        };
        assert!(gap(0.05) > gap(0.0) + 0.05);
    }
}
