//! `data import --mcap`: ROS 2 logs resampled onto a fixed-rate state vector.
//!
//! Each mapped value is a time series (the MCAP log time of every message that carries it).
//! An episode starts at the first instant every mapped value has spoken and ticks every
//! `1 / fps` up to the last mapped message; each tick takes the last value logged at or before
//! it (zero-order hold). Labels hold the same way and are unlabelled before their first message.

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::path::{Path, PathBuf};

use super::mapping::{Decoded, McapMapping, Selector};
use super::msgs::MsgType;
use crate::episode::{DemoVerdict, EpisodeKind, EpisodeMeta};
use crate::error::{DataError, Result};
use crate::import::{build_episode, parse_label, write_episodes, ImportReport, ImportRow};
use crate::info::{DatasetInfo, DEFAULT_ACTION_LABELS};

/// Options of [`import_mcap`] besides the mapping. Build with `McapImport::new(fps)` and struct
/// update syntax.
#[derive(Debug, Clone, PartialEq)]
pub struct McapImport {
    /// The rate the topics are resampled at (ticks per second).
    pub fps: f64,
    /// Robot name recorded in `meta/info.json`.
    pub robot: String,
    /// Task name recorded per episode (an episode marker's own metadata wins).
    pub task: String,
    /// Scenario name recorded per episode (an episode marker's own metadata wins).
    pub scenario: String,
    /// Random executions (labels visible) or demonstrations (labels hidden as truth).
    pub kind: EpisodeKind,
    /// Verdict given to every imported episode (demos).
    pub verdict: Option<DemoVerdict>,
    /// The action label set.
    pub action_labels: Vec<String>,
}

impl McapImport {
    /// Options for resampling at `fps`, with the CSV import's defaults for the rest.
    pub fn new(fps: f64) -> Self {
        McapImport {
            fps,
            robot: "imported".into(),
            task: "imported".into(),
            scenario: "imported".into(),
            kind: EpisodeKind::Demo,
            verdict: None,
            action_labels: DEFAULT_ACTION_LABELS.map(String::from).to_vec(),
        }
    }

    /// The dataset description an import with this mapping writes.
    pub fn info(&self, mapping: &McapMapping) -> DatasetInfo {
        let names = |v: &[super::mapping::MappingEntry]| v.iter().map(|e| e.name.clone()).collect();
        DatasetInfo::new(
            self.robot.clone(),
            self.fps,
            names(&mapping.state),
            names(&mapping.command),
        )
        .with_action_labels(self.action_labels.clone())
        .with_truth_labels(self.kind == EpisodeKind::Demo && mapping.label_topic.is_some())
    }
}

/// Imports MCAP files (one episode each, or one per message on the mapping's `[episode]`
/// topic) into the dataset at `out` (created, or appended to if compatible). Every file is
/// read and every episode checked before anything is written.
pub fn import_mcap(
    files: &[PathBuf],
    mapping: &McapMapping,
    opts: &McapImport,
    out: &Path,
) -> Result<ImportReport> {
    if files.is_empty() {
        return Err(DataError::InvalidArgument(
            "import needs at least one MCAP file".into(),
        ));
    }
    if !(opts.fps.is_finite() && opts.fps > 0.0) {
        return Err(DataError::InvalidArgument(format!(
            "--fps must be a positive number, not {}",
            opts.fps
        )));
    }
    let info = opts.info(mapping);
    info.check(Path::new("<import options>"))?;
    let mut episodes = Vec::new();
    for f in files {
        let log = read_log(f, mapping)?;
        for w in log.windows() {
            let (rows, marker) = log.resample(&w, mapping, opts, f)?;
            let meta = episode_meta(marker, rows.len(), opts, f);
            episodes.push(build_episode(&info, &rows, meta, f)?);
        }
    }
    write_episodes(out, info, episodes)
}

/// The mapped time series of one file.
struct Log {
    /// Per entry (states, then commands): (log time ns, value), in time order.
    series: Vec<Vec<(u64, f64)>>,
    /// Label messages: (log time, text).
    labels: Vec<(u64, String)>,
    /// Episode markers: (log time, text).
    markers: Vec<(u64, String)>,
}

/// One episode's span of log time, `[start, end)`, and its marker (if the mapping has an
/// `[episode]` topic).
struct Window {
    start: u64,
    end: u64,
    marker: Option<String>,
}

/// How a mapped topic is read: its type and the entries (index into `Log::series`) it feeds.
struct TopicPlan {
    ty: MsgType,
    entries: Vec<(usize, Selector)>,
    offered: BTreeSet<String>,
}

fn mcap_err(path: &Path, problem: impl Into<String>) -> DataError {
    DataError::Mcap {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

/// Says what an MCAP read error means for the user.
fn explain(path: &Path, e: mcap::McapError) -> DataError {
    match e {
        mcap::McapError::BadMagic => mcap_err(
            path,
            "not an MCAP file (it does not start with the MCAP magic bytes)",
        ),
        mcap::McapError::UnsupportedCompression(c) => mcap_err(
            path,
            format!(
                "its chunks are compressed with `{c}`, which planguard does not read (it reads zstd, \
                 the official Python writers' default, and uncompressed chunks); rewrite it with \
                 zstd chunks"
            ),
        ),
        mcap::McapError::Io(io) => DataError::io(path, io),
        other => mcap_err(path, format!("damaged or truncated MCAP file: {other}")),
    }
}

/// Checks a channel before its first message is used: CDR messages of a supported ROS 2 type.
fn check_channel(path: &Path, ch: &mcap::Channel) -> Result<MsgType> {
    let topic = &ch.topic;
    if ch.message_encoding != "cdr" {
        return Err(mcap_err(
            path,
            format!(
                "topic {topic} has message encoding {:?}; only ROS 2's \"cdr\" is read",
                ch.message_encoding
            ),
        ));
    }
    let schema = ch.schema.as_ref().ok_or_else(|| {
        mcap_err(
            path,
            format!("topic {topic} has no schema, so its type is unknown"),
        )
    })?;
    if schema.encoding != "ros2msg" && schema.encoding != "ros2idl" {
        return Err(mcap_err(
            path,
            format!(
                "topic {topic} has schema encoding {:?}; only ROS 2's \"ros2msg\" and \"ros2idl\" are read",
                schema.encoding
            ),
        ));
    }
    MsgType::from_schema_name(&schema.name).ok_or_else(|| {
        let known: Vec<&str> = MsgType::ALL.iter().map(|t| t.name()).collect();
        mcap_err(
            path,
            format!(
                "topic {topic} has type {}, which planguard does not read (it reads {})",
                schema.name,
                known.join(", ")
            ),
        )
    })
}

/// Reads every message of the mapped topics of `path`, decoding each once.
fn read_log(path: &Path, mapping: &McapMapping) -> Result<Log> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let n = mapping.state.len() + mapping.command.len();
    let mut log = Log {
        series: vec![Vec::new(); n],
        labels: Vec::new(),
        markers: Vec::new(),
    };
    let mut plans: BTreeMap<String, TopicPlan> = BTreeMap::new();
    let mut topics_seen = BTreeSet::new();
    let mapped: BTreeSet<&str> = mapping
        .entries()
        .map(|(_, e)| e.topic.as_str())
        .chain(mapping.label_topic.as_deref())
        .chain(mapping.episode_topic.as_deref())
        .collect();
    for msg in mcap::io::MessageReader::new(BufReader::new(file)) {
        let msg = msg.map_err(|e| explain(path, e))?;
        let topic = &msg.channel.topic;
        topics_seen.insert(topic.clone());
        if !mapped.contains(topic.as_str()) {
            continue;
        }
        if !plans.contains_key(topic) {
            plans.insert(topic.clone(), plan_topic(path, &msg.channel, mapping)?);
        }
        let plan = plans.get_mut(topic).expect("inserted above");
        let decoded = Decoded::decode(plan.ty, &msg.data).map_err(|p| {
            mcap_err(
                path,
                format!(
                    "topic {topic}, message at log time {} ns: {p}",
                    msg.log_time
                ),
            )
        })?;
        for (slot, sel) in &plan.entries {
            if let Some(v) = decoded.value(sel) {
                log.series[*slot].push((msg.log_time, v));
            }
        }
        if plan.entries.iter().any(|(s, _)| log.series[*s].is_empty()) {
            plan.offered.extend(decoded.offered());
        }
        if let Decoded::Text(text) = decoded {
            if mapping.label_topic.as_deref() == Some(topic.as_str()) {
                log.labels.push((msg.log_time, text.clone()));
            }
            if mapping.episode_topic.as_deref() == Some(topic.as_str()) {
                log.markers.push((msg.log_time, text));
            }
        }
    }
    check_all_mapped(path, mapping, &log, &plans, &topics_seen)?;
    // Chunks are usually in log-time order, but the format does not promise it.
    for s in &mut log.series {
        s.sort_by_key(|&(t, _)| t);
    }
    log.labels.sort_by_key(|(t, _)| *t);
    log.markers.sort_by_key(|(t, _)| *t);
    Ok(log)
}

/// How `channel`'s messages feed the mapping; errors name the mapping file and key.
fn plan_topic(path: &Path, channel: &mcap::Channel, mapping: &McapMapping) -> Result<TopicPlan> {
    let ty = check_channel(path, channel)?;
    let topic = &channel.topic;
    let mut entries = Vec::new();
    for (slot, (key, e)) in mapping.entries().enumerate() {
        if e.topic == *topic {
            let sel = Selector::resolve(e, ty).map_err(|p| DataError::Mapping {
                path: mapping.path.clone(),
                problem: format!("{key}: topic {topic} ({}): {p}", ty.name()),
            })?;
            entries.push((slot, sel));
        }
    }
    let text_topic = [&mapping.label_topic, &mapping.episode_topic]
        .iter()
        .any(|t| t.as_deref() == Some(topic.as_str()));
    if text_topic && ty != MsgType::String {
        return Err(DataError::Mapping {
            path: mapping.path.clone(),
            problem: format!(
                "[label] / [episode] topic {topic} is {}, not {}",
                ty.name(),
                MsgType::String.name()
            ),
        });
    }
    Ok(TopicPlan {
        ty,
        entries,
        offered: BTreeSet::new(),
    })
}

/// Every mapped topic must be in the file and every entry must have found its value.
fn check_all_mapped(
    path: &Path,
    mapping: &McapMapping,
    log: &Log,
    plans: &BTreeMap<String, TopicPlan>,
    topics_seen: &BTreeSet<String>,
) -> Result<()> {
    let topic_list = || topics_seen.iter().cloned().collect::<Vec<_>>().join(", ");
    let label_topics = mapping.label_topic.iter().chain(&mapping.episode_topic);
    for topic in mapping.entries().map(|(_, e)| &e.topic).chain(label_topics) {
        if !plans.contains_key(topic) {
            return Err(mcap_err(
                path,
                format!(
                    "no message on topic {topic}, which {} maps (topics with messages: {})",
                    mapping.path.display(),
                    topic_list()
                ),
            ));
        }
    }
    for (slot, (key, e)) in mapping.entries().enumerate() {
        if log.series[slot].is_empty() {
            let offered = &plans[&e.topic].offered;
            let what = match (&e.joint, &e.parent) {
                (_, Some(p)) => format!(
                    "no transform {p} -> {} on {} (transforms there: {})",
                    e.child.as_deref().unwrap_or("?"),
                    e.topic,
                    offered.iter().cloned().collect::<Vec<_>>().join(", ")
                ),
                _ if plans[&e.topic].ty == MsgType::JointState => format!(
                    "joint {:?} has no {} in any message on {} (joints there: {})",
                    e.joint.as_deref().unwrap_or(&e.name),
                    e.field.as_deref().unwrap_or("position"),
                    e.topic,
                    offered.iter().cloned().collect::<Vec<_>>().join(", ")
                ),
                _ => format!("no value on {}", e.topic),
            };
            return Err(mcap_err(
                path,
                format!("{key} of {}: {what}", mapping.path.display()),
            ));
        }
    }
    Ok(())
}

impl Log {
    /// The episodes of the file: one per marker, or the whole file.
    fn windows(&self) -> Vec<Window> {
        if self.markers.is_empty() {
            return vec![Window {
                start: 0,
                end: u64::MAX,
                marker: None,
            }];
        }
        self.markers
            .iter()
            .enumerate()
            .map(|(i, (t, text))| Window {
                start: *t,
                end: self.markers.get(i + 1).map_or(u64::MAX, |m| m.0),
                marker: Some(text.clone()),
            })
            .collect()
    }

    /// The rows of one episode, resampled at `opts.fps` by zero-order hold.
    fn resample(
        &self,
        w: &Window,
        mapping: &McapMapping,
        opts: &McapImport,
        path: &Path,
    ) -> Result<(Vec<ImportRow>, Option<String>)> {
        let inside: Vec<&[(u64, f64)]> = self
            .series
            .iter()
            .map(|s| in_window(s, w.start, w.end, |p| p.0))
            .collect();
        let at = || match w.start {
            0 => String::new(),
            t => format!(" (episode starting at log time {t} ns)"),
        };
        if let Some(slot) = inside.iter().position(|s| s.is_empty()) {
            let (key, e) = mapping.entries().nth(slot).expect("one entry per series");
            return Err(mcap_err(
                path,
                format!("{key} has no message on {} in an episode{}", e.topic, at()),
            ));
        }
        let first = inside
            .iter()
            .map(|s| s[0].0)
            .max()
            .expect("at least one entry");
        let last = inside
            .iter()
            .map(|s| s[s.len() - 1].0)
            .max()
            .expect("at least one entry");
        let labels = in_window(&self.labels, w.start, w.end, |p| p.0);
        let n_state = mapping.state.len();
        let mut cursors = vec![0usize; inside.len()];
        let mut label_cursor = 0usize;
        let mut rows = Vec::new();
        for k in 0u64.. {
            let tick = first + (k as f64 * 1e9 / opts.fps).round() as u64;
            if tick > last {
                break;
            }
            let values: Vec<f32> = inside
                .iter()
                .zip(&mut cursors)
                .map(|(s, c)| hold(s, c, tick, |p| p.0).map_or(f32::NAN, |p| p.1 as f32))
                .collect();
            let label = match hold(labels, &mut label_cursor, tick, |p| p.0) {
                Some((_, text)) => parse_label(text, &opts.action_labels, path, rows.len())?,
                None => crate::episode::UNLABELLED,
            };
            rows.push(ImportRow {
                state: values[..n_state].to_vec(),
                command: values[n_state..].to_vec(),
                label,
                timestamp: None,
            });
        }
        Ok((rows, w.marker.clone()))
    }
}

/// The part of a time-sorted series inside `[start, end)`.
fn in_window<T>(s: &[T], start: u64, end: u64, t: impl Fn(&T) -> u64) -> &[T] {
    let a = s.partition_point(|p| t(p) < start);
    let b = s.partition_point(|p| t(p) < end);
    &s[a..b]
}

/// The last element logged at or before `tick`; `cursor` only moves forward (ticks increase).
fn hold<'a, T>(s: &'a [T], cursor: &mut usize, tick: u64, t: impl Fn(&T) -> u64) -> Option<&'a T> {
    while *cursor < s.len() && t(&s[*cursor]) <= tick {
        *cursor += 1;
    }
    cursor.checked_sub(1).map(|i| &s[i])
}

/// An imported episode's metadata. A marker written by `data export --mcap` carries the
/// episode's own metadata as JSON (task, scenario, seed, draw, outcomes, verdict); any other
/// marker text is kept as `extra.source_episode`. Outcomes are kept only when the episode was
/// resampled to its original length, since they index frames.
fn episode_meta(marker: Option<String>, len: usize, opts: &McapImport, path: &Path) -> EpisodeMeta {
    let mut meta = EpisodeMeta {
        task: opts.task.clone(),
        scenario: opts.scenario.clone(),
        ..Default::default()
    };
    let source = serde_json::Value::from(path.display().to_string());
    match marker.as_deref().map(serde_json::from_str::<EpisodeMeta>) {
        Some(Ok(m)) => {
            let original = m.length;
            meta = m;
            if original != len {
                meta.outcomes.clear();
                meta.extra.insert(
                    "outcomes_dropped".into(),
                    format!("resampled to {len} frames from {original}").into(),
                );
            }
            meta.extra
                .insert("source_episode".into(), meta.episode_index.into());
        }
        Some(Err(_)) => {
            let text = marker.unwrap_or_default();
            meta.extra.insert("source_episode".into(), text.into());
        }
        None => {}
    }
    meta.extra.insert("source".into(), source);
    meta.kind = opts.kind;
    if opts.verdict.is_some() {
        meta.verdict = opts.verdict;
    }
    meta
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_takes_the_last_value_at_or_before_the_tick() {
        let s = [(10u64, 1.0), (20, 2.0), (20, 3.0), (35, 4.0)];
        let mut c = 0;
        let got: Vec<Option<f64>> = [5, 10, 19, 20, 34, 35, 99]
            .into_iter()
            .map(|t| hold(&s, &mut c, t, |p| p.0).map(|p| p.1))
            .collect();
        assert_eq!(
            got,
            [
                None,
                Some(1.0),
                Some(1.0),
                Some(3.0),
                Some(3.0),
                Some(4.0),
                Some(4.0)
            ]
        );
        assert_eq!(in_window(&s, 15, 35, |p| p.0), &s[1..3]);
    }
}
