//! The mapping file of `data import --mcap`: which topic and field feeds each state feature
//! (and command), and which topics carry the action labels and the episode starts.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::msgs::{decode_string, JointState, MsgType, Odometry, TfMessage, WrenchStamped};
use crate::error::{DataError, Result};

/// A mapping file as written (TOML). Unknown keys are errors, so a typo is never ignored.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct MappingFile {
    state: Vec<Entry>,
    #[serde(default)]
    command: Vec<Entry>,
    label: Option<TopicEntry>,
    episode: Option<TopicEntry>,
}

/// One state feature or command: its name in the dataset, its topic and what to take from it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappingEntry {
    /// The feature's name in the dataset (`state_names` / `command_names`).
    pub name: String,
    /// The MCAP topic.
    pub topic: String,
    /// What to take: `position`, `velocity` or `effort` of a JointState (default `position`);
    /// `pose.x|y|z|yaw`, `twist.linear.x|y|z`, `twist.angular.x|y|z` of an Odometry;
    /// `force.x|y|z`, `torque.x|y|z` of a WrenchStamped; `x|y|z|yaw` of a TF transform.
    pub field: Option<String>,
    /// JointState: the joint's name (default: `name`).
    pub joint: Option<String>,
    /// TFMessage: the parent frame (`header.frame_id` of the transform).
    pub parent: Option<String>,
    /// TFMessage: the child frame (`child_frame_id`).
    pub child: Option<String>,
}

type Entry = MappingEntry;

/// A topic of `std_msgs/msg/String` messages (`[label]`, `[episode]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct TopicEntry {
    topic: String,
}

/// A checked mapping file: how `data import --mcap` builds state rows from ROS 2 topics.
#[derive(Debug, Clone, PartialEq)]
pub struct McapMapping {
    /// The file it was read from (named in errors).
    pub path: PathBuf,
    /// The state features, in state order.
    pub state: Vec<MappingEntry>,
    /// The commands, in command order (may be empty).
    pub command: Vec<MappingEntry>,
    /// The `std_msgs/msg/String` topic whose last message at or before a tick is its label.
    pub label_topic: Option<String>,
    /// The `std_msgs/msg/String` topic each of whose messages starts a new episode.
    pub episode_topic: Option<String>,
}

impl McapMapping {
    /// Reads and checks a mapping file: TOML syntax, known keys only, at least one state
    /// feature, distinct non-empty names.
    pub fn read(path: &Path) -> Result<McapMapping> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse(&text, path)
    }

    /// Parses the text of a mapping file; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<McapMapping> {
        let err = |problem: String| DataError::Mapping {
            path: path.to_path_buf(),
            problem,
        };
        let f: MappingFile =
            toml::from_str(text).map_err(|e| err(e.to_string().trim_end().to_string()))?;
        if f.state.is_empty() {
            return Err(err("`state` lists no feature; give at least one".into()));
        }
        let mut seen = std::collections::BTreeSet::new();
        for (key, e) in keyed(&f.state, "state").chain(keyed(&f.command, "command")) {
            if e.name.trim().is_empty() || e.topic.trim().is_empty() {
                return Err(err(format!("{key}: `name` and `topic` must not be empty")));
            }
            if !seen.insert(e.name.clone()) {
                return Err(err(format!("{key}: the name {:?} is used twice", e.name)));
            }
        }
        Ok(McapMapping {
            path: path.to_path_buf(),
            state: f.state,
            command: f.command,
            label_topic: f.label.map(|t| t.topic),
            episode_topic: f.episode.map(|t| t.topic),
        })
    }

    /// Every entry with its key in the file (`state[0] ("x")`, `command[2] ("v")`), states
    /// first.
    pub(crate) fn entries(&self) -> impl Iterator<Item = (String, &MappingEntry)> {
        keyed(&self.state, "state").chain(keyed(&self.command, "command"))
    }
}

fn keyed<'a>(v: &'a [Entry], table: &'a str) -> impl Iterator<Item = (String, &'a Entry)> {
    v.iter()
        .enumerate()
        .map(move |(i, e)| (format!("{table}[{i}] ({:?})", e.name), e))
}

/// What one entry takes from a decoded message.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Selector {
    /// A joint's position (0), velocity (1) or effort (2).
    Joint { joint: String, array: usize },
    /// Odometry: 0..3 position x y z, 3 yaw, 4..7 linear twist, 7..10 angular twist.
    Odom(usize),
    /// Wrench: 0..3 force, 3..6 torque.
    Wrench(usize),
    /// A transform's translation x y z (0..3) or yaw (3).
    Tf {
        parent: String,
        child: String,
        part: usize,
    },
}

const JOINT_FIELDS: [&str; 3] = ["position", "velocity", "effort"];
const ODOM_FIELDS: [&str; 10] = [
    "pose.x",
    "pose.y",
    "pose.z",
    "pose.yaw",
    "twist.linear.x",
    "twist.linear.y",
    "twist.linear.z",
    "twist.angular.x",
    "twist.angular.y",
    "twist.angular.z",
];
const WRENCH_FIELDS: [&str; 6] = [
    "force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z",
];
const TF_FIELDS: [&str; 4] = ["x", "y", "z", "yaw"];

impl Selector {
    /// The selector of `e` for a topic of type `ty`; `Err` says what is wrong with the entry.
    pub(crate) fn resolve(e: &MappingEntry, ty: MsgType) -> std::result::Result<Selector, String> {
        let pick = |fields: &[&str], default: Option<&str>| -> std::result::Result<usize, String> {
            let f = e.field.as_deref().or(default).ok_or_else(|| {
                format!(
                    "needs `field`, one of {} ({})",
                    fields.join(", "),
                    ty.name()
                )
            })?;
            fields.iter().position(|x| *x == f).ok_or_else(|| {
                format!(
                    "field {f:?} is not one of {}'s: {}",
                    ty.name(),
                    fields.join(", ")
                )
            })
        };
        let only = |allowed: &[&str]| -> std::result::Result<(), String> {
            for (k, v) in [
                ("joint", &e.joint),
                ("parent", &e.parent),
                ("child", &e.child),
            ] {
                if v.is_some() && !allowed.contains(&k) {
                    return Err(format!("`{k}` does not apply to {}", ty.name()));
                }
            }
            Ok(())
        };
        match ty {
            MsgType::JointState => {
                only(&["joint"])?;
                Ok(Selector::Joint {
                    joint: e.joint.clone().unwrap_or_else(|| e.name.clone()),
                    array: pick(&JOINT_FIELDS, Some("position"))?,
                })
            }
            MsgType::Odometry => {
                only(&[])?;
                Ok(Selector::Odom(pick(&ODOM_FIELDS, None)?))
            }
            MsgType::WrenchStamped => {
                only(&[])?;
                Ok(Selector::Wrench(pick(&WRENCH_FIELDS, None)?))
            }
            MsgType::TfMessage => {
                only(&["parent", "child"])?;
                let (Some(parent), Some(child)) = (e.parent.clone(), e.child.clone()) else {
                    return Err("a TF entry needs `parent` and `child` frames".into());
                };
                Ok(Selector::Tf {
                    parent,
                    child,
                    part: pick(&TF_FIELDS, None)?,
                })
            }
            MsgType::String => Err(format!(
                "{} carries text, not a number (use it as [label] or [episode])",
                ty.name()
            )),
        }
    }
}

/// A message decoded once for all the entries that read its topic.
pub(crate) enum Decoded {
    Joint(JointState),
    Odom(Odometry),
    Wrench(WrenchStamped),
    Tf(TfMessage),
    Text(String),
}

impl Decoded {
    /// Decodes CDR bytes of type `ty`.
    pub(crate) fn decode(ty: MsgType, bytes: &[u8]) -> std::result::Result<Decoded, String> {
        Ok(match ty {
            MsgType::JointState => Decoded::Joint(JointState::decode(bytes)?),
            MsgType::Odometry => Decoded::Odom(Odometry::decode(bytes)?),
            MsgType::WrenchStamped => Decoded::Wrench(WrenchStamped::decode(bytes)?),
            MsgType::TfMessage => Decoded::Tf(TfMessage::decode(bytes)?),
            MsgType::String => Decoded::Text(decode_string(bytes)?),
        })
    }

    /// What `s` takes from this message, if the message has it (a JointState without the
    /// joint, a TFMessage without the transform: `None`).
    pub(crate) fn value(&self, s: &Selector) -> Option<f64> {
        match (self, s) {
            (Decoded::Joint(m), Selector::Joint { joint, array }) => {
                let i = m.name.iter().position(|n| n == joint)?;
                [&m.position, &m.velocity, &m.effort][*array]
                    .get(i)
                    .copied()
            }
            (Decoded::Odom(m), Selector::Odom(k)) => Some(match k {
                0..=2 => m.pose.position[*k],
                3 => m.pose.yaw(),
                4..=6 => m.linear[k - 4],
                _ => m.angular[k - 7],
            }),
            (Decoded::Wrench(m), Selector::Wrench(k)) => {
                Some(if *k < 3 { m.force[*k] } else { m.torque[k - 3] })
            }
            (
                Decoded::Tf(m),
                Selector::Tf {
                    parent,
                    child,
                    part,
                },
            ) => {
                let t = m
                    .transforms
                    .iter()
                    .rev()
                    .find(|t| t.header.frame_id == *parent && t.child_frame_id == *child)?;
                Some(if *part < 3 {
                    t.pose.position[*part]
                } else {
                    t.pose.yaw()
                })
            }
            _ => None,
        }
    }

    /// The names a topic offers, for an error that says what is there instead: the joints of
    /// a JointState, the `parent -> child` pairs of a TFMessage.
    pub(crate) fn offered(&self) -> Vec<String> {
        match self {
            Decoded::Joint(m) => m.name.clone(),
            Decoded::Tf(m) => m
                .transforms
                .iter()
                .map(|t| format!("{} -> {}", t.header.frame_id, t.child_frame_id))
                .collect(),
            _ => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<McapMapping> {
        McapMapping::parse(text, Path::new("map.toml"))
    }

    #[test]
    fn unknown_keys_and_duplicates_are_refused_by_name() {
        let e = parse("state = [{ name = \"a\", topic = \"/j\", feild = \"x\" }]")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("map.toml: ") && e.contains("feild"), "{e}");
        let e = parse("state = [{ name = \"a\", topic = \"/j\" }]\n[labels]\ntopic = \"/x\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("labels"), "{e}");
        let e =
            parse("state = [{ name = \"a\", topic = \"/j\" }, { name = \"a\", topic = \"/k\" }]")
                .unwrap_err()
                .to_string();
        assert!(e.contains("state[1] (\"a\")") && e.contains("twice"), "{e}");
        assert!(parse("state = []")
            .unwrap_err()
            .to_string()
            .contains("at least one"));
    }

    #[test]
    fn selectors_check_fields_against_the_type() {
        let m = parse(
            "state = [{ name = \"a\", topic = \"/j\" }, { name = \"b\", topic = \"/o\", field = \"pose.q\" }]\n[label]\ntopic = \"/l\"",
        )
        .unwrap();
        assert_eq!(m.label_topic.as_deref(), Some("/l"));
        assert_eq!(
            Selector::resolve(&m.state[0], MsgType::JointState).unwrap(),
            Selector::Joint {
                joint: "a".into(),
                array: 0
            }
        );
        let e = Selector::resolve(&m.state[1], MsgType::Odometry).unwrap_err();
        assert!(e.contains("pose.q") && e.contains("pose.yaw"), "{e}");
        assert!(Selector::resolve(&m.state[0], MsgType::TfMessage)
            .unwrap_err()
            .contains("parent"));
        assert!(Selector::resolve(&m.state[0], MsgType::String).is_err());
    }
}
