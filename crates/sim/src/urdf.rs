//! Reading URDF files, shared by the simulator's Fetch-like [`crate::RobotModel`] and the
//! generic [`crate::KinematicChain`]: parsing with urdf-rs, the tree checks (links exist, one
//! parent per link, no cycle), and a joint's [`JointSpec`] with its limits and axis checked.

use crate::error::{Result, SimError};
use crate::math::{norm, scale, Iso3, Mat3, V3};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Kind of a joint in the chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Rotation about the axis, with limits.
    Revolute,
    /// Rotation about the axis, without limits.
    Continuous,
    /// Translation along the axis.
    Prismatic,
    /// No motion.
    Fixed,
}

/// One joint of the kinematic chain, as in the URDF.
#[derive(Debug, Clone, Serialize)]
pub struct JointSpec {
    /// Joint name.
    pub name: String,
    /// Joint kind.
    pub kind: JointKind,
    /// Parent link.
    pub parent: String,
    /// Child link.
    pub child: String,
    /// Origin of the joint in the parent frame.
    #[serde(skip)]
    pub origin: Iso3,
    /// Origin translation (for printing).
    pub origin_xyz: V3,
    /// Unit axis in the joint frame.
    pub axis: V3,
    /// Lower limit (rad or m; -inf for continuous joints).
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
    /// Effort limit (N m or N).
    pub effort: f64,
    /// Velocity limit (rad/s or m/s).
    pub velocity: f64,
    /// Mass of the child link (kg).
    pub child_mass: f64,
    /// Centre of mass of the child link in the child frame.
    pub child_com: V3,
}

impl JointSpec {
    /// Clamps a joint value into the limits (continuous joints are not clamped).
    pub fn clamp(&self, q: f64) -> f64 {
        match self.kind {
            JointKind::Continuous | JointKind::Fixed => q,
            _ => q.clamp(self.lower, self.upper),
        }
    }

    /// The joint's motion transform for value `q`.
    pub(crate) fn motion(&self, q: f64) -> Iso3 {
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => {
                Iso3::new(Mat3::from_axis_angle(self.axis, q), [0.0; 3])
            }
            JointKind::Prismatic => Iso3::new(Mat3::IDENTITY, scale(self.axis, q)),
            JointKind::Fixed => Iso3::IDENTITY,
        }
    }

    /// Whether a value is outside the limits (a continuous or fixed joint has none).
    pub fn outside_limits(&self, q: f64) -> bool {
        matches!(self.kind, JointKind::Revolute | JointKind::Prismatic)
            && (q < self.lower || q > self.upper)
    }
}

/// A urdf-rs vector as ours.
pub(crate) fn v3(v: &urdf_rs::Vec3) -> V3 {
    [v[0], v[1], v[2]]
}

/// Reads `path` (a shipped asset's relative path falls back to the built-in copy,
/// [`crate::assets`]).
pub(crate) fn read(path: &Path) -> Result<String> {
    crate::assets::read_to_string(path)
        .map(|t| t.into_owned())
        .map_err(|err| SimError::Io {
            path: path.to_path_buf(),
            err,
        })
}

/// Parses URDF text (`path` is only used in messages) and checks that its joints form a tree.
pub(crate) fn parse(text: &str, path: &Path) -> Result<urdf_rs::Robot> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| SimError::Urdf {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    check_tree(&robot).map_err(|m| structure(path, m))?;
    Ok(robot)
}

/// A [`SimError::RobotStructure`] for `path`.
pub(crate) fn structure(path: &Path, message: String) -> SimError {
    SimError::RobotStructure {
        path: path.to_path_buf(),
        message,
    }
}

/// The [`JointSpec`] of a URDF joint, with its child link's mass. Floating, planar and spherical
/// joints are refused: they are not one-degree-of-freedom joints.
pub(crate) fn joint_spec(
    robot: &urdf_rs::Robot,
    j: &urdf_rs::Joint,
) -> std::result::Result<JointSpec, String> {
    let kind = match j.joint_type {
        urdf_rs::JointType::Revolute => JointKind::Revolute,
        urdf_rs::JointType::Continuous => JointKind::Continuous,
        urdf_rs::JointType::Prismatic => JointKind::Prismatic,
        urdf_rs::JointType::Fixed => JointKind::Fixed,
        urdf_rs::JointType::Floating => return Err(unsupported(j, "floating")),
        urdf_rs::JointType::Planar => return Err(unsupported(j, "planar")),
        urdf_rs::JointType::Spherical => return Err(unsupported(j, "spherical")),
    };
    let o = &j.origin;
    let origin = Iso3::new(Mat3::from_rpy(o.rpy[0], o.rpy[1], o.rpy[2]), v3(&o.xyz));
    let mut axis = v3(&j.axis.xyz);
    let n = norm(axis);
    if n > 1e-12 {
        axis = scale(axis, 1.0 / n);
    }
    let (lower, upper) = if kind == JointKind::Continuous {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        (j.limit.lower, j.limit.upper)
    };
    let child = robot.links.iter().find(|l| l.name == j.child.link);
    Ok(JointSpec {
        name: j.name.clone(),
        kind,
        parent: j.parent.link.clone(),
        child: j.child.link.clone(),
        origin,
        origin_xyz: v3(&o.xyz),
        axis,
        lower,
        upper,
        effort: j.limit.effort,
        velocity: j.limit.velocity,
        child_mass: child.map_or(0.0, |l| l.inertial.mass.value),
        child_com: child.map_or([0.0; 3], |l| v3(&l.inertial.origin.xyz)),
    })
}

fn unsupported(j: &urdf_rs::Joint, kind: &str) -> String {
    format!(
        "joint `{}` is {kind}; only revolute, continuous, prismatic and fixed joints are supported",
        j.name
    )
}

/// The joints form a tree: each names links that exist, no link is the child of two joints,
/// and following parents from any link ends (no cycle).
pub(crate) fn check_tree(robot: &urdf_rs::Robot) -> std::result::Result<(), String> {
    let known = |name: &str| robot.links.iter().any(|l| l.name == name);
    let mut parent_of: BTreeMap<&str, (&str, &str)> = Default::default();
    for j in &robot.joints {
        for (role, l) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !known(l) {
                return Err(format!(
                    "joint `{}` names {role} link `{l}`, which does not exist",
                    j.name
                ));
            }
        }
        if let Some((other, _)) = parent_of.insert(&j.child.link, (&j.name, &j.parent.link)) {
            return Err(format!(
                "link `{}` is the child of two joints (`{other}` and `{}`): the joints must form a tree",
                j.child.link, j.name
            ));
        }
    }
    for start in parent_of.keys() {
        let mut cur: &str = start;
        for _ in 0..=robot.joints.len() {
            match parent_of.get(cur) {
                Some((_, p)) => cur = p,
                None => break,
            }
        }
        if parent_of.contains_key(cur) {
            return Err(format!(
                "the joints above link `{start}` form a cycle: the joints must form a tree"
            ));
        }
    }
    Ok(())
}

/// What is wrong with a movable joint's limits or axis for the kinematics, if anything: a
/// revolute or prismatic joint needs finite limits with lower <= upper (a continuous one has
/// none), and every movable joint a non-zero axis.
pub(crate) fn check_joint(j: &JointSpec) -> std::result::Result<(), String> {
    if norm(j.axis) < 1e-9 {
        return Err("has a zero axis".into());
    }
    if j.kind != JointKind::Continuous {
        if !(j.lower.is_finite() && j.upper.is_finite()) {
            return Err(format!(
                "has limits {}..{} that are not finite numbers",
                j.lower, j.upper
            ));
        }
        if j.lower > j.upper {
            return Err(format!(
                "has its lower limit {} above its upper limit {}",
                j.lower, j.upper
            ));
        }
    }
    Ok(())
}
