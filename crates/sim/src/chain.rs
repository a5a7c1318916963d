//! A serial kinematic chain read from any URDF (Franka Panda, KUKA iiwa, UR5, xArm, Fetch): the
//! joints from a base link down to a tip link, mimic joints resolved to the values that drive
//! them, and its forward kinematics. `planguard robot check FILE --tip LINK` prints it. The
//! simulator itself needs more than a chain (a mobile base, a torso, a two-finger gripper with
//! collision boxes), which only the Fetch-like [`crate::RobotModel`] reads.

use crate::error::{Result, SimError};
use crate::math::{Iso3, V3};
use crate::urdf::{check_joint, joint_spec, structure, v3, JointKind, JointSpec};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How a mimic joint follows the joint that drives it: value = `multiplier` x that joint's
/// value + `offset`. A mimic of a mimic is folded into one such rule.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mimic {
    /// The (non-mimic) joint whose value is followed.
    pub joint: String,
    /// Multiplier (URDF default 1).
    pub multiplier: f64,
    /// Offset (URDF default 0), in the mimic joint's unit.
    pub offset: f64,
}

/// One joint of a [`KinematicChain`].
#[derive(Debug, Clone)]
pub struct ChainJoint {
    /// The joint as in the URDF (origin, axis, limits).
    pub spec: JointSpec,
    /// Roll, pitch, yaw of the joint's origin (for printing; `spec.origin` holds the rotation).
    pub origin_rpy: V3,
    /// Index into [`KinematicChain::inputs`] of the value that moves this joint; `None` for a
    /// fixed joint.
    pub input: Option<usize>,
    /// For a mimic joint, how it follows its input.
    pub mimic: Option<Mimic>,
}

/// The serial chain from a base link to a tip link of a URDF, with the joint values it takes.
#[derive(Debug, Clone)]
pub struct KinematicChain {
    /// Robot name from the URDF.
    pub robot: String,
    /// The file it came from (for messages).
    pub path: PathBuf,
    /// The base link: poses are in its frame.
    pub base: String,
    /// The tip link.
    pub tip: String,
    /// Every joint from the base to the tip, in order, fixed ones included.
    pub joints: Vec<ChainJoint>,
    /// The joints whose values drive the chain, in the order [`KinematicChain::fk`] takes them:
    /// the chain's non-mimic movable joints in chain order, then the drivers of mimic joints
    /// that are not in the chain themselves (a Panda's right finger follows the left finger's
    /// joint), in the order of those mimic joints.
    pub inputs: Vec<JointSpec>,
}

/// A URDF's links as a tree: each link's parent joint, its root, its leaves.
struct Tree<'a> {
    robot: &'a urdf_rs::Robot,
    parent: BTreeMap<&'a str, &'a urdf_rs::Joint>,
}

impl<'a> Tree<'a> {
    /// The tree of a robot whose joints passed [`crate::urdf::parse`]'s checks; refuses a URDF
    /// whose links are not all joined into one tree (several roots).
    fn new(robot: &'a urdf_rs::Robot, path: &Path) -> Result<Tree<'a>> {
        let parent = robot
            .joints
            .iter()
            .map(|j| (j.child.link.as_str(), j))
            .collect();
        let tree = Tree { robot, parent };
        let roots = tree.roots();
        if roots.len() != 1 {
            return Err(structure(
                path,
                if roots.is_empty() {
                    "it has no links".into()
                } else {
                    format!(
                        "its links are not one tree: {} links have no parent joint ({}); every link but the root must be the child of a joint",
                        roots.len(),
                        roots.join(", ")
                    )
                },
            ));
        }
        Ok(tree)
    }

    fn roots(&self) -> Vec<&'a str> {
        let robot: &'a urdf_rs::Robot = self.robot;
        robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|l| !self.parent.contains_key(l))
            .collect()
    }

    fn root(&self) -> &'a str {
        self.roots()[0]
    }

    fn has(&self, link: &str) -> bool {
        self.robot.links.iter().any(|l| l.name == link)
    }

    /// The joints from `base` down to `tip`, in order, or `None` when `tip` is not below `base`.
    fn path(&self, base: &str, tip: &str) -> Option<Vec<&'a urdf_rs::Joint>> {
        let mut out = Vec::new();
        let mut cur = tip;
        while cur != base {
            let j = self.parent.get(cur)?;
            out.push(*j);
            cur = &j.parent.link;
        }
        out.reverse();
        Some(out)
    }

    /// Leaf links (no child joint) below `base`, in file order.
    fn leaves_below(&self, base: &str) -> Vec<&'a str> {
        let robot: &'a urdf_rs::Robot = self.robot;
        robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|l| !robot.joints.iter().any(|j| j.parent.link == *l))
            .filter(|l| *l != base && self.path(base, l).is_some())
            .collect()
    }
}

/// The leaf links of a URDF (links no joint hangs from), in file order: where a chain can end.
/// For messages such as "give --tip, one of: ...".
pub fn leaf_links(path: impl AsRef<Path>) -> Result<Vec<String>> {
    let path = path.as_ref();
    let robot = crate::urdf::parse(&crate::urdf::read(path)?, path)?;
    let tree = Tree::new(&robot, path)?;
    Ok(tree
        .leaves_below(tree.root())
        .into_iter()
        .map(String::from)
        .collect())
}

/// The joint driving `j` when `j` is a mimic joint, with the folded rule.
fn resolve_mimic<'a>(
    robot: &'a urdf_rs::Robot,
    j: &'a urdf_rs::Joint,
) -> std::result::Result<Option<(&'a urdf_rs::Joint, Mimic)>, String> {
    let (mut multiplier, mut offset) = (1.0, 0.0);
    let mut cur = j;
    let mut steps = 0;
    while let Some(m) = &cur.mimic {
        let master = robot
            .joints
            .iter()
            .find(|x| x.name == m.joint)
            .ok_or_else(|| {
                format!(
                    "joint `{}` mimics `{}`, which does not exist",
                    cur.name, m.joint
                )
            })?;
        if master.joint_type == urdf_rs::JointType::Fixed {
            return Err(format!(
                "joint `{}` mimics `{}`, which is fixed",
                cur.name, master.name
            ));
        }
        let (a, b) = (m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0));
        if !(a.is_finite() && b.is_finite()) {
            return Err(format!(
                "joint `{}` has a mimic multiplier {a} or offset {b} that is not a finite number",
                cur.name
            ));
        }
        // value(j) = multiplier * value(cur) + offset, value(cur) = a * value(master) + b.
        offset += multiplier * b;
        multiplier *= a;
        cur = master;
        steps += 1;
        if steps > robot.joints.len() {
            return Err(format!("the mimic joints from `{}` form a cycle", j.name));
        }
    }
    Ok((steps > 0).then(|| {
        (
            cur,
            Mimic {
                joint: cur.name.clone(),
                multiplier,
                offset,
            },
        )
    }))
}

impl KinematicChain {
    /// Reads the chain from `base` (default: the URDF's root link) to `tip` in a URDF file.
    /// Errors name the file and what is wrong: an unknown link (listing the leaf links), a tip
    /// not below the base, a URDF that is not one tree, a zero axis, a NaN or inverted limit, a
    /// mimic joint whose driver is missing.
    pub fn load(path: impl AsRef<Path>, base: Option<&str>, tip: &str) -> Result<KinematicChain> {
        let path = path.as_ref();
        Self::from_urdf_str(&crate::urdf::read(path)?, path, base, tip)
    }

    /// [`KinematicChain::load`] from a string (`path` is only used in messages).
    pub fn from_urdf_str(
        text: &str,
        path: &Path,
        base: Option<&str>,
        tip: &str,
    ) -> Result<KinematicChain> {
        let robot = crate::urdf::parse(text, path)?;
        let tree = Tree::new(&robot, path)?;
        let root = tree.root();
        let base = base.unwrap_or(root);
        for (role, name) in [("base link", base), ("tip link", tip)] {
            if !tree.has(name) {
                return Err(SimError::UnknownLink {
                    path: path.to_path_buf(),
                    role,
                    name: name.to_string(),
                    root: root.to_string(),
                    candidates: tree.leaves_below(root).join(", "),
                });
            }
        }
        let path_joints = tree
            .path(base, tip)
            .filter(|p| !p.is_empty())
            .ok_or_else(|| SimError::NotBelow {
                path: path.to_path_buf(),
                base: base.to_string(),
                tip: tip.to_string(),
                candidates: tree.leaves_below(base).join(", "),
            })?;
        let serr = |m: String| structure(path, m);
        let mut joints = Vec::with_capacity(path_joints.len());
        let mut drivers = Vec::new();
        for j in path_joints {
            let spec = joint_spec(&robot, j).map_err(serr)?;
            let mimic = if spec.kind == JointKind::Fixed {
                None
            } else {
                check_joint(&spec).map_err(|m| serr(format!("joint `{}` {m}", j.name)))?;
                resolve_mimic(&robot, j).map_err(serr)?
            };
            if let Some((master, _)) = &mimic {
                drivers.push(*master);
            }
            joints.push(ChainJoint {
                spec,
                origin_rpy: v3(&j.origin.rpy),
                input: None,
                mimic: mimic.map(|(_, m)| m),
            });
        }
        let mut inputs: Vec<JointSpec> = joints
            .iter()
            .filter(|j| j.spec.kind != JointKind::Fixed && j.mimic.is_none())
            .map(|j| j.spec.clone())
            .collect();
        for master in drivers {
            if !inputs.iter().any(|i| i.name == master.name) {
                let spec = joint_spec(&robot, master).map_err(serr)?;
                check_joint(&spec).map_err(|m| serr(format!("joint `{}` {m}", master.name)))?;
                inputs.push(spec);
            }
        }
        for j in joints
            .iter_mut()
            .filter(|j| j.spec.kind != JointKind::Fixed)
        {
            let driver = j.mimic.as_ref().map_or(&j.spec.name, |m| &m.joint);
            j.input = inputs.iter().position(|i| &i.name == driver);
        }
        Ok(KinematicChain {
            robot: robot.name.clone(),
            path: path.to_path_buf(),
            base: base.to_string(),
            tip: tip.to_string(),
            joints,
            inputs,
        })
    }

    /// The names of [`KinematicChain::inputs`], in order.
    pub fn input_names(&self) -> Vec<&str> {
        self.inputs.iter().map(|j| j.name.as_str()).collect()
    }

    /// Checks input values: one finite value per input joint.
    fn check_inputs(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.inputs.len() {
            return Err(SimError::JointValues {
                path: self.path.clone(),
                expected: self.inputs.len(),
                got: q.len(),
                joints: self.input_names().join(", "),
            });
        }
        if let Some((j, x)) = self.inputs.iter().zip(q).find(|(_, x)| !x.is_finite()) {
            return Err(SimError::Invalid {
                path: self.path.clone(),
                field: j.name.clone(),
                message: format!("joint value {x} is not a finite number"),
            });
        }
        Ok(())
    }

    /// The value of every chain joint (0 for fixed ones) for input values `q`: its input, or
    /// for a mimic joint multiplier x input + offset.
    pub fn joint_values(&self, q: &[f64]) -> Result<Vec<f64>> {
        self.check_inputs(q)?;
        Ok(self
            .joints
            .iter()
            .map(|j| match (j.input, &j.mimic) {
                (None, _) => 0.0,
                (Some(k), None) => q[k],
                (Some(k), Some(m)) => m.multiplier * q[k] + m.offset,
            })
            .collect())
    }

    /// Forward kinematics: the pose in the base frame of every chain joint's child link; the
    /// last one is the tip.
    pub fn link_poses(&self, q: &[f64]) -> Result<Vec<Iso3>> {
        let values = self.joint_values(q)?;
        let mut t = Iso3::IDENTITY;
        Ok(self
            .joints
            .iter()
            .zip(values)
            .map(|(j, v)| {
                t = t.mul(&j.spec.origin).mul(&j.spec.motion(v));
                t
            })
            .collect())
    }

    /// Pose of the tip link in the base frame for input values `q`.
    pub fn fk(&self, q: &[f64]) -> Result<Iso3> {
        Ok(*self
            .link_poses(q)?
            .last()
            .expect("a chain has at least one joint"))
    }

    /// Joint values outside their limits, as warnings (`panda_joint4 = 0.5 outside [-3.1416,
    /// 0]`), mimic joints included (their value is what is checked).
    pub fn limit_warnings(&self, q: &[f64]) -> Result<Vec<String>> {
        let values = self.joint_values(q)?;
        let mut out: Vec<String> = self
            .inputs
            .iter()
            .zip(q)
            .filter(|(j, v)| j.outside_limits(**v))
            .map(|(j, v)| format!("{} = {v} outside [{}, {}]", j.name, j.lower, j.upper))
            .collect();
        for (j, v) in self.joints.iter().zip(values) {
            if j.mimic.is_some() && j.spec.outside_limits(v) {
                out.push(format!(
                    "{} = {v} (mimic) outside [{}, {}]",
                    j.spec.name, j.spec.lower, j.spec.upper
                ));
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two revolute joints about z, 1 m apart, a fixed 90-degree tool flange and a mimic finger.
    const ARM: &str = r#"<robot name="arm">
      <link name="base"/><link name="l1"/><link name="l2"/><link name="tool"/>
      <link name="finger"/><link name="other"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <origin xyz="0 0 0.5"/><axis xyz="0 0 2"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
        <origin xyz="1 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="flange" type="fixed"><parent link="l2"/><child link="tool"/>
        <origin xyz="1 0 0" rpy="0 1.5707963267948966 0"/></joint>
      <joint name="grip" type="prismatic"><parent link="tool"/><child link="other"/>
        <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/></joint>
      <joint name="follow" type="prismatic"><parent link="tool"/><child link="finger"/>
        <axis xyz="0 1 0"/><limit lower="-0.1" upper="0.1" effort="1" velocity="1"/>
        <mimic joint="grip" multiplier="-2" offset="0.01"/></joint>
    </robot>"#;

    fn arm(tip: &str) -> Result<KinematicChain> {
        KinematicChain::from_urdf_str(ARM, Path::new("arm.urdf"), None, tip)
    }

    fn close(a: V3, b: V3) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-12)
    }

    #[test]
    fn planar_arm_by_hand() {
        let c = arm("tool").unwrap();
        assert_eq!(c.base, "base");
        assert_eq!(c.input_names(), ["j1", "j2"]);
        let t = c.fk(&[0.0, 0.0]).unwrap();
        assert!(close(t.trans, [2.0, 0.0, 0.5]));
        // The flange's pitch of 90 degrees turns the tool's z axis onto the base's x axis.
        assert!(close(t.rot.col(2), [1.0, 0.0, 0.0]));
        let h = std::f64::consts::FRAC_PI_2;
        let t = c.fk(&[h, -h]).unwrap();
        assert!(close(t.trans, [1.0, 1.0, 0.5]), "{:?}", t.trans);
        // A different configuration is a different pose (the check can fail).
        assert!(!close(c.fk(&[h, 0.0]).unwrap().trans, t.trans));
    }

    #[test]
    fn a_mimic_joint_follows_its_driver_even_outside_the_chain() {
        let c = arm("finger").unwrap();
        // `grip` is not on the way to `finger`, but drives it: it becomes the last input.
        assert_eq!(c.input_names(), ["j1", "j2", "grip"]);
        let follow = c.joints.last().unwrap();
        assert_eq!(follow.input, Some(2));
        assert_eq!(
            follow.mimic,
            Some(Mimic {
                joint: "grip".into(),
                multiplier: -2.0,
                offset: 0.01
            })
        );
        let v = c.joint_values(&[0.0, 0.0, 0.03]).unwrap();
        assert!((v.last().unwrap() - (-0.05)).abs() < 1e-15);
        // The finger slides along the tool's y axis, which is the base's y axis here.
        let t = c.fk(&[0.0, 0.0, 0.03]).unwrap();
        assert!(close(t.trans, [2.0, -0.05, 0.5]), "{:?}", t.trans);
        assert!(c.limit_warnings(&[0.0, 0.0, 0.03]).unwrap().is_empty());
        let w = c.limit_warnings(&[0.0, 4.0, 0.06]).unwrap();
        assert_eq!(w.len(), 3, "{w:?}");
        assert!(w[2].contains("follow") && w[2].contains("mimic"), "{w:?}");
    }

    #[test]
    fn wrong_links_are_named_with_the_candidates() {
        let e = arm("nowhere").unwrap_err().to_string();
        assert!(
            e.contains("arm.urdf") && e.contains("`nowhere`") && e.contains("tip link"),
            "{e}"
        );
        assert!(
            e.contains("root link is `base`") && e.contains("finger, other"),
            "{e}"
        );
        let e = KinematicChain::from_urdf_str(ARM, Path::new("arm.urdf"), Some("finger"), "l1")
            .unwrap_err();
        assert!(matches!(e, SimError::NotBelow { .. }), "{e}");
        let e = e.to_string();
        assert!(e.contains("`l1` is not below `finger`"), "{e}");
        let e = KinematicChain::from_urdf_str(ARM, Path::new("arm.urdf"), Some("l1"), "l1")
            .unwrap_err();
        assert!(matches!(e, SimError::NotBelow { .. }), "{e}");
        let c =
            KinematicChain::from_urdf_str(ARM, Path::new("arm.urdf"), Some("l1"), "tool").unwrap();
        assert_eq!(c.input_names(), ["j2"]);
        assert!(close(c.fk(&[0.0]).unwrap().trans, [2.0, 0.0, 0.0]));
    }

    #[test]
    fn wrong_joint_values_are_refused_naming_the_joints() {
        let c = arm("finger").unwrap();
        let e = c.fk(&[0.0, 0.0]).unwrap_err();
        assert!(matches!(
            e,
            SimError::JointValues {
                expected: 3,
                got: 2,
                ..
            }
        ));
        assert!(e.to_string().contains("j1, j2, grip"), "{e}");
        let e = c.fk(&[0.0, f64::NAN, 0.0]).unwrap_err().to_string();
        assert!(e.contains("j2") && e.contains("not a finite"), "{e}");
    }

    #[test]
    fn bad_trees_axes_limits_and_mimics_are_refused() {
        let cases = [
            (
                ARM.replace(r#"<axis xyz="0 0 2"/>"#, r#"<axis xyz="0 0 0"/>"#),
                "joint `j1` has a zero axis",
            ),
            (
                ARM.replacen(r#"lower="-3" upper="3""#, r#"lower="NaN" upper="3""#, 1),
                "not finite",
            ),
            (
                ARM.replacen(r#"lower="-3" upper="3""#, r#"lower="3" upper="-3""#, 1),
                "above its upper",
            ),
            (
                ARM.replace(r#"<mimic joint="grip""#, r#"<mimic joint="ghost""#),
                "mimics `ghost`, which does not exist",
            ),
            (
                ARM.replace(r#"<mimic joint="grip""#, r#"<mimic joint="flange""#),
                "which is fixed",
            ),
            (
                ARM.replace(
                    r#"<limit lower="0" upper="0.04" effort="1" velocity="1"/>"#,
                    r#"<limit lower="0" upper="0.04" effort="1" velocity="1"/><mimic joint="follow"/>"#,
                ),
                "form a cycle",
            ),
            (
                ARM.replace("</robot>", r#"<link name="stray"/></robot>"#),
                "not one tree: 2 links have no parent joint (base, stray)",
            ),
            (
                ARM.replace("</robot>", r#"<joint name="loop" type="fixed"><parent link="finger"/><child link="base"/></joint></robot>"#),
                "cycle",
            ),
            (
                ARM.replace(r#"name="flange" type="fixed""#, r#"name="flange" type="floating""#),
                "joint `flange` is floating",
            ),
        ];
        for (text, expect) in cases {
            let e = KinematicChain::from_urdf_str(&text, Path::new("bad.urdf"), None, "finger")
                .expect_err(expect)
                .to_string();
            assert!(
                e.contains("bad.urdf") && e.contains(expect),
                "{expect}: {e}"
            );
        }
    }

    #[test]
    fn fetch_through_the_generic_chain_matches_the_simulators_model() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/fetch.urdf");
        let m = crate::RobotModel::load(&p).unwrap();
        let c = KinematicChain::load(&p, None, "gripper_link").unwrap();
        assert_eq!(c.base, "base_link");
        assert_eq!(c.inputs.len(), 8);
        assert_eq!(c.inputs[0].name, m.torso_joint().name);
        let arm = [0.3, -0.6, 0.2, 1.6, -0.4, 0.6, 1.0];
        let t = c
            .fk(&[0.25, arm[0], arm[1], arm[2], arm[3], arm[4], arm[5], arm[6]])
            .unwrap();
        let f = m.fk(0.25, &arm);
        assert!(close(t.trans, f.trans));
        assert!(t.rot.angle_to(&f.rot) < 1e-12);
        assert_eq!(
            leaf_links(&p)
                .unwrap()
                .iter()
                .filter(|l| l.contains("finger"))
                .count(),
            2
        );
    }
}
