//! The sensors' output: a fixed, named feature layout (the state vector X_t of the paper) and
//! the typed [`Observation`] controllers read. No ground truth is in either.

use serde::{Deserialize, Serialize};

/// One feature of the state vector.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Feature {
    /// Name (unique).
    pub name: String,
    /// Unit (`m`, `rad`, `m/s`, `N`, ...).
    pub unit: String,
    /// Group (`odometry`, `localization`, `torso`, `arm_position`, ...).
    pub group: String,
}

/// The ordered list of features: index i of a state vector is `features[i]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeatureLayout {
    /// The features in order.
    pub features: Vec<Feature>,
}

/// Arm joint short names used in feature names.
pub const ARM_NAMES: [&str; 7] = [
    "shoulder_pan",
    "shoulder_lift",
    "upperarm_roll",
    "elbow_flex",
    "forearm_roll",
    "wrist_flex",
    "wrist_roll",
];

impl FeatureLayout {
    /// The layout, with or without the optional `object_perception` group.
    pub fn new(object_perception: bool) -> Self {
        let mut f = Vec::new();
        let mut add = |name: String, unit: &str, group: &str| {
            f.push(Feature {
                name,
                unit: unit.into(),
                group: group.into(),
            })
        };
        for (n, u) in [
            ("odom_x", "m"),
            ("odom_y", "m"),
            ("odom_yaw", "rad"),
            ("odom_v", "m/s"),
            ("odom_omega", "rad/s"),
        ] {
            add(n.into(), u, "odometry");
        }
        for (n, u) in [("loc_x", "m"), ("loc_y", "m"), ("loc_yaw", "rad")] {
            add(n.into(), u, "localization");
        }
        add("torso_lift".into(), "m", "torso");
        for j in ARM_NAMES {
            add(format!("{j}_pos"), "rad", "arm_position");
        }
        for j in ARM_NAMES {
            add(format!("{j}_vel"), "rad/s", "arm_velocity");
        }
        for j in ARM_NAMES {
            add(format!("{j}_effort"), "N m", "arm_effort");
        }
        add("finger_r_pos".into(), "m", "gripper");
        add("finger_l_pos".into(), "m", "gripper");
        add("finger_r_effort".into(), "N", "gripper");
        add("finger_l_effort".into(), "N", "gripper");
        for (n, u) in [
            ("wrist_fx", "N"),
            ("wrist_fy", "N"),
            ("wrist_fz", "N"),
            ("wrist_tx", "N m"),
            ("wrist_ty", "N m"),
            ("wrist_tz", "N m"),
        ] {
            add(n.into(), u, "wrist_ft");
        }
        if object_perception {
            for (n, u) in [
                ("obj_rel_x", "m"),
                ("obj_rel_y", "m"),
                ("obj_rel_z", "m"),
                ("obj_rel_yaw", "rad"),
                ("obj_visible", "1"),
            ] {
                add(n.into(), u, "object_perception");
            }
        }
        FeatureLayout { features: f }
    }

    /// Number of features.
    pub fn len(&self) -> usize {
        self.features.len()
    }
    /// Whether the layout is empty (never, for the built-in layouts).
    pub fn is_empty(&self) -> bool {
        self.features.is_empty()
    }
    /// Index of a feature by name.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.features.iter().position(|f| f.name == name)
    }
    /// Indices of `loc_x`, `loc_y`, `loc_yaw` (the localisation estimate), if the layout has
    /// them.
    pub fn localization(&self) -> Option<[usize; 3]> {
        Some([
            self.index("loc_x")?,
            self.index("loc_y")?,
            self.index("loc_yaw")?,
        ])
    }
    /// Names in order.
    pub fn names(&self) -> Vec<String> {
        self.features.iter().map(|f| f.name.clone()).collect()
    }
}

/// One sensor sample (what the robot knows at a control step). Controllers read this; they
/// never see ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Sample time (s).
    pub time: f64,
    /// Wheel odometry pose (x, y, yaw) from the start (drifts).
    pub odom: [f64; 3],
    /// Odometry speed and rotation rate.
    pub odom_twist: [f64; 2],
    /// Localisation estimate in the map frame (x, y, yaw).
    pub loc: [f64; 3],
    /// Torso height (m).
    pub torso: f64,
    /// Arm joint positions (rad).
    pub q: [f64; 7],
    /// Arm joint velocities (rad/s).
    pub dq: [f64; 7],
    /// Arm joint efforts (N m).
    pub effort: [f64; 7],
    /// Finger positions (m; 0 = closed, 0.05 = open).
    pub finger_pos: [f64; 2],
    /// Finger efforts (N).
    pub finger_effort: [f64; 2],
    /// Wrist force (N) and torque (N m) estimate in the gripper frame.
    pub wrist_ft: [f64; 6],
    /// Object perception (x, y, z, yaw relative to the base, visible flag), when enabled.
    pub perception: Option<[f64; 5]>,
}

impl Observation {
    /// The state vector in `layout`'s order (perception zeros if enabled but missing).
    pub fn to_vec(&self, layout: &FeatureLayout) -> Vec<f64> {
        let mut v = Vec::with_capacity(layout.len());
        v.extend_from_slice(&self.odom);
        v.extend_from_slice(&self.odom_twist);
        v.extend_from_slice(&self.loc);
        v.push(self.torso);
        v.extend_from_slice(&self.q);
        v.extend_from_slice(&self.dq);
        v.extend_from_slice(&self.effort);
        v.extend_from_slice(&self.finger_pos);
        v.extend_from_slice(&self.finger_effort);
        v.extend_from_slice(&self.wrist_ft);
        if layout.len() > v.len() {
            v.extend_from_slice(&self.perception.unwrap_or([0.0; 5]));
        }
        v
    }

    /// A feature by its layout name (e.g. `loc_x`, `elbow_flex_pos`).
    pub fn get(&self, layout: &FeatureLayout, name: &str) -> Option<f64> {
        layout.index(name).map(|i| self.to_vec(layout)[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_has_no_ground_truth_fields() {
        for perception in [false, true] {
            let l = FeatureLayout::new(perception);
            for f in &l.features {
                let n = f.name.to_lowercase();
                for bad in [
                    "truth",
                    "true_",
                    "gt_",
                    "held",
                    "contact",
                    "cube_x",
                    "cube_pos",
                    "collision",
                    "success",
                ] {
                    assert!(!n.contains(bad), "feature {} leaks ground truth", f.name);
                }
                assert!(
                    [
                        "odometry",
                        "localization",
                        "torso",
                        "arm_position",
                        "arm_velocity",
                        "arm_effort",
                        "gripper",
                        "wrist_ft",
                        "object_perception"
                    ]
                    .contains(&f.group.as_str()),
                    "unknown group {}",
                    f.group
                );
            }
            let mut names = l.names();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), l.len(), "duplicate feature names");
        }
        assert_eq!(FeatureLayout::new(false).len(), 40);
        assert!(FeatureLayout::new(false).index("obj_rel_x").is_none());
    }
}
