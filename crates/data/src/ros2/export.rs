//! `data export --mcap`: a dataset as a ROS 2 log that Foxglove opens (`ros2` profile,
//! `ros2msg` schemas, CDR messages, zstd chunks).
//!
//! Episodes follow each other on one clock: episode `e`'s frame `k` is logged at its start plus
//! `k / fps`, and the next episode starts one second after the last frame. Topics:
//!
//! - `/planguard/episode` (`std_msgs/msg/String`): at each episode start, its metadata as JSON
//!   (the row of `meta/episodes.parquet`), so an import restores outcomes and seeds;
//! - `/planguard/state` and `/planguard/command` (`sensor_msgs/msg/JointState`): every state
//!   entry (command) by name in `position`, bit for bit (f32 widened to f64);
//! - `/planguard/action_label` (`std_msgs/msg/String`): the label name per frame ("" if
//!   unlabelled): `truth.action_label` in a dataset that has it (demos), else `action_label`,
//!   the label `data import --mcap --kind demo|random` puts back where it came from;
//! - where the state names allow: `/planguard/odom` (`nav_msgs/msg/Odometry`) and `/tf`
//!   (`odom` -> `base_link`) from `P_x, P_y, P_yaw` (twist from `P_v, P_omega`),
//!   `/planguard/joint_states` with every joint `J` that has `J_pos, J_vel, J_effort`, and
//!   `/planguard/wrench` (`geometry_msgs/msg/WrenchStamped`) from `P_fx .. P_tz`.

use std::collections::BTreeMap;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::msgs::{
    encode_string, Header, JointState, MsgType, Odometry, Pose, TfMessage, Transform, WrenchStamped,
};
use crate::dataset::Dataset;
use crate::episode::{Episode, UNLABELLED};
use crate::error::{DataError, Result};
use crate::fsutil;
use crate::info::DatasetInfo;

/// Nanoseconds between the last frame of an episode and the first of the next.
const EPISODE_GAP_NS: u64 = 1_000_000_000;

/// What [`export_mcap`] wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct McapExportReport {
    /// The MCAP file.
    pub out: PathBuf,
    /// Episodes written.
    pub episodes: u64,
    /// Frames written.
    pub frames: u64,
    /// Messages written, all topics.
    pub messages: u64,
    /// The topics, in the order they were added.
    pub topics: Vec<String>,
}

/// Where the state names allow the typed topics: indices into the state vector.
#[derive(Debug, Default)]
struct Layout {
    /// x, y, yaw, and optionally v, omega.
    odom: Option<([usize; 3], Option<usize>, Option<usize>)>,
    /// (joint, [pos, vel, effort]).
    joints: Vec<(String, [usize; 3])>,
    /// (frame, [fx, fy, fz, tx, ty, tz]).
    wrench: Option<(String, [usize; 6])>,
}

impl Layout {
    fn of(names: &[String]) -> Layout {
        let at = |n: &str| names.iter().position(|x| x == n);
        let mut l = Layout::default();
        for n in names {
            if let Some(p) = n.strip_suffix("_x") {
                if let (Some(x), Some(y), Some(yaw)) =
                    (at(n), at(&format!("{p}_y")), at(&format!("{p}_yaw")))
                {
                    if l.odom.is_none() {
                        l.odom = Some((
                            [x, y, yaw],
                            at(&format!("{p}_v")),
                            at(&format!("{p}_omega")),
                        ));
                    }
                }
            }
            if let Some(j) = n.strip_suffix("_pos") {
                if let (Some(a), Some(b), Some(c)) =
                    (at(n), at(&format!("{j}_vel")), at(&format!("{j}_effort")))
                {
                    l.joints.push((j.to_string(), [a, b, c]));
                }
            }
            if let Some(p) = n.strip_suffix("_fx") {
                let idx: Option<Vec<usize>> = ["fx", "fy", "fz", "tx", "ty", "tz"]
                    .iter()
                    .map(|s| at(&format!("{p}_{s}")))
                    .collect();
                if let (Some(idx), None) = (idx, &l.wrench) {
                    l.wrench = Some((p.to_string(), idx.try_into().expect("six")));
                }
            }
        }
        l
    }
}

/// The channels of an export, added once.
struct Channels {
    ids: BTreeMap<&'static str, u16>,
    topics: Vec<String>,
}

/// An MCAP writer's error, with the system's reason for an I/O failure (a full disk says "No
/// space left on device", not only mcap's "I/O error from writing").
fn mcap_err(path: &Path, e: mcap::McapError) -> DataError {
    if let mcap::McapError::Io(io) = e {
        return DataError::io(path, io);
    }
    let mut problem = format!("writing MCAP: {e}");
    let mut cause = std::error::Error::source(&e);
    while let Some(c) = cause {
        problem.push_str(&format!(": {c}"));
        cause = c.source();
    }
    DataError::Mcap {
        path: path.to_path_buf(),
        problem,
    }
}

impl Channels {
    fn add<W: std::io::Write + std::io::Seek>(
        &mut self,
        w: &mut mcap::Writer<W>,
        path: &Path,
        topic: &'static str,
        ty: MsgType,
    ) -> Result<()> {
        let schema = w
            .add_schema(ty.name(), "ros2msg", ty.definition().as_bytes())
            .map_err(|e| mcap_err(path, e))?;
        let id = w
            .add_channel(schema, topic, "cdr", &BTreeMap::new())
            .map_err(|e| mcap_err(path, e))?;
        self.ids.insert(topic, id);
        self.topics.push(topic.to_string());
        Ok(())
    }
}

/// Writes every episode of `dataset` to one MCAP file at `out`, atomically (temp + rename).
/// The same dataset gives the same bytes.
pub fn export_mcap(dataset: &Dataset, out: &Path) -> Result<McapExportReport> {
    let info = dataset.info();
    if dataset.episodes().is_empty() {
        return Err(DataError::EmptyDataset {
            path: dataset.dir().to_path_buf(),
            detail: "no episodes to export".into(),
        });
    }
    let layout = Layout::of(&info.state_names);
    let mut report = McapExportReport {
        out: out.to_path_buf(),
        episodes: 0,
        frames: 0,
        messages: 0,
        topics: Vec::new(),
    };
    fsutil::write_with(out, |file, tmp| {
        let opts = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("planguard {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0);
        let mut w = opts
            .create(BufWriter::new(file))
            .map_err(|e| mcap_err(tmp, e))?;
        let channels = add_channels(&mut w, tmp, info, &layout)?;
        let info_json = serde_json::to_string(info).map_err(|e| DataError::Json {
            path: tmp.to_path_buf(),
            row: None,
            message: e.to_string(),
        })?;
        w.write_metadata(&mcap::records::Metadata {
            name: "planguard.dataset".into(),
            metadata: BTreeMap::from([("info.json".to_string(), info_json)]),
        })
        .map_err(|e| mcap_err(tmp, e))?;
        let mut start = 0u64;
        let mut writer = FrameWriter {
            w: &mut w,
            path: tmp,
            channels: &channels,
            sequence: 0,
        };
        for m in dataset.episodes() {
            let ep = dataset.read_episode(m.episode_index)?;
            let last = writer.episode(&ep, info, &layout, start)?;
            report.episodes += 1;
            report.frames += ep.len() as u64;
            start = last + EPISODE_GAP_NS;
        }
        report.messages = u64::from(writer.sequence);
        report.topics = channels.topics.clone();
        w.finish().map_err(|e| mcap_err(tmp, e))?;
        let mut buf = w.into_inner();
        buf.flush().map_err(|e| DataError::io(tmp, e))?;
        let file = buf
            .into_inner()
            .map_err(|e| DataError::io(tmp, e.into_error()))?;
        file.sync_all().map_err(|e| DataError::io(tmp, e))
    })?;
    Ok(report)
}

fn add_channels<W: std::io::Write + std::io::Seek>(
    w: &mut mcap::Writer<W>,
    path: &Path,
    info: &DatasetInfo,
    layout: &Layout,
) -> Result<Channels> {
    let mut c = Channels {
        ids: BTreeMap::new(),
        topics: Vec::new(),
    };
    c.add(w, path, "/planguard/episode", MsgType::String)?;
    c.add(w, path, "/planguard/state", MsgType::JointState)?;
    if !info.command_names.is_empty() {
        c.add(w, path, "/planguard/command", MsgType::JointState)?;
    }
    c.add(w, path, "/planguard/action_label", MsgType::String)?;
    if layout.odom.is_some() {
        c.add(w, path, "/planguard/odom", MsgType::Odometry)?;
        c.add(w, path, "/tf", MsgType::TfMessage)?;
    }
    if !layout.joints.is_empty() {
        c.add(w, path, "/planguard/joint_states", MsgType::JointState)?;
    }
    if layout.wrench.is_some() {
        c.add(w, path, "/planguard/wrench", MsgType::WrenchStamped)?;
    }
    Ok(c)
}

/// Writes the messages of frames, numbering them.
struct FrameWriter<'a, W: std::io::Write + std::io::Seek> {
    w: &'a mut mcap::Writer<W>,
    path: &'a Path,
    channels: &'a Channels,
    sequence: u32,
}

impl<W: std::io::Write + std::io::Seek> FrameWriter<'_, W> {
    fn put(&mut self, topic: &str, time: u64, data: &[u8]) -> Result<()> {
        let header = mcap::records::MessageHeader {
            channel_id: self.channels.ids[topic],
            sequence: self.sequence,
            log_time: time,
            publish_time: time,
        };
        self.sequence += 1;
        self.w
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_err(self.path, e))
    }

    /// Writes one episode from log time `start`; returns the log time of its last frame.
    fn episode(
        &mut self,
        ep: &Episode,
        info: &DatasetInfo,
        layout: &Layout,
        start: u64,
    ) -> Result<u64> {
        let meta = serde_json::to_string(&ep.meta).map_err(|e| DataError::Json {
            path: self.path.to_path_buf(),
            row: None,
            message: e.to_string(),
        })?;
        self.put("/planguard/episode", start, &encode_string(&meta))?;
        let labels = ep.truth_labels.as_ref().unwrap_or(&ep.labels);
        let mut time = start;
        for (t, &label) in labels.iter().enumerate() {
            time = start + (t as f64 * 1e9 / info.fps).round() as u64;
            let header = Header {
                stamp_ns: time as i64,
                frame_id: String::new(),
            };
            let state: Vec<f64> = ep.state(t).iter().map(|&v| f64::from(v)).collect();
            self.put(
                "/planguard/state",
                time,
                &named(&header, &info.state_names, &state),
            )?;
            if !info.command_names.is_empty() {
                let cmd: Vec<f64> = ep.command(t).iter().map(|&v| f64::from(v)).collect();
                self.put(
                    "/planguard/command",
                    time,
                    &named(&header, &info.command_names, &cmd),
                )?;
            }
            let label = match label {
                UNLABELLED => "",
                l => info.label_name(l).unwrap_or(""),
            };
            self.put("/planguard/action_label", time, &encode_string(label))?;
            self.typed(layout, &state, time)?;
        }
        Ok(time)
    }

    /// The typed topics of one frame.
    fn typed(&mut self, layout: &Layout, s: &[f64], time: u64) -> Result<()> {
        let header = |frame: &str| Header {
            stamp_ns: time as i64,
            frame_id: frame.to_string(),
        };
        if let Some(([x, y, yaw], v, omega)) = layout.odom {
            let pose = Pose::planar(s[x], s[y], 0.0, s[yaw]);
            let od = Odometry {
                header: header("odom"),
                child_frame_id: "base_link".into(),
                pose,
                linear: [v.map_or(0.0, |i| s[i]), 0.0, 0.0],
                angular: [0.0, 0.0, omega.map_or(0.0, |i| s[i])],
            };
            self.put("/planguard/odom", time, &od.encode())?;
            let tf = TfMessage {
                transforms: vec![Transform {
                    header: header("odom"),
                    child_frame_id: "base_link".into(),
                    pose,
                }],
            };
            self.put("/tf", time, &tf.encode())?;
        }
        if !layout.joints.is_empty() {
            let pick = |k: usize| layout.joints.iter().map(|(_, i)| s[i[k]]).collect();
            let js = JointState {
                header: header(""),
                name: layout.joints.iter().map(|(j, _)| j.clone()).collect(),
                position: pick(0),
                velocity: pick(1),
                effort: pick(2),
            };
            self.put("/planguard/joint_states", time, &js.encode())?;
        }
        if let Some((frame, i)) = &layout.wrench {
            let ws = WrenchStamped {
                header: header(frame),
                force: [s[i[0]], s[i[1]], s[i[2]]],
                torque: [s[i[3]], s[i[4]], s[i[5]]],
            };
            self.put("/planguard/wrench", time, &ws.encode())?;
        }
        Ok(())
    }
}

/// A JointState holding a whole vector by name in `position`.
fn named(header: &Header, names: &[String], values: &[f64]) -> Vec<u8> {
    JointState {
        header: header.clone(),
        name: names.to_vec(),
        position: values.to_vec(),
        velocity: Vec::new(),
        effort: Vec::new(),
    }
    .encode()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_topics_follow_the_names() {
        let names: Vec<String> = [
            "odom_x", "odom_y", "odom_yaw", "odom_v", "a_pos", "a_vel", "a_effort", "b_pos",
            "w_fx", "w_fy", "w_fz", "w_tx", "w_ty", "w_tz",
        ]
        .map(String::from)
        .to_vec();
        let l = Layout::of(&names);
        assert_eq!(l.odom, Some(([0, 1, 2], Some(3), None)));
        assert_eq!(l.joints, vec![("a".to_string(), [4, 5, 6])]);
        assert_eq!(l.wrench, Some(("w".to_string(), [8, 9, 10, 11, 12, 13])));
        let none = Layout::of(&["q".to_string()]);
        assert!(none.odom.is_none() && none.joints.is_empty() && none.wrench.is_none());
    }
}
