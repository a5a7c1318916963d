//! The rerun recording (`.rrd`) of a [`Replay`], and a reader that summarises one.
//!
//! Everything is logged column-wise (`send_columns`) on two timelines, `step` (control step)
//! and `time` (simulated seconds), so the same replay gives the same chunks. Entity paths:
//!
//! | path | what |
//! | --- | --- |
//! | `world` | view coordinates (right-handed, z up), static |
//! | `world/scene/tables`, `world/scene/walls` | the drawn scene as boxes, static |
//! | `world/robot` | the robot's boxes at every step |
//! | `world/cubes/NAME` | each cube at every step (green while held) |
//! | `state/GROUP/FEATURE` | every state feature as a time series |
//! | `segments/TRACK` | the action segments as state lanes (`pick`, `pick: FAILED (missed)`, ...) |
//! | `events/TRACK` | a log line at every action start and end, failures as warnings |
//! | `detector/KIND/running` | the detector's success probability of the action so far, while it runs |
//! | `detector/KIND/verdict`, `detector/KIND/threshold` | the probability of each verdict, and the threshold |
//! | `detector/KIND/online` | the executor's online checks (`--monitor online`) |
//! | `events/checks` | every detector verdict beside the truth |
//! | `notes` | title and remarks (what is estimated, what is missing), static |
//!
//! A blueprint lays the viewer out: the 3-D world, the segment lanes and the event log on the
//! left; the detector probabilities and one tab per state group on the right; the `time`
//! timeline selected, the cursor at the end (where an execution stopped).
//!
//! The rerun SDK stamps every row with a time-based id, so two writes of the same replay have
//! the same entities, rows and values but not the same bytes.

use crate::error::{ReplayError, Result};
use crate::replay::Replay;
use std::path::Path;

/// What a recording holds, read back from its bytes.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RrdSummary {
    /// Size of the file (bytes).
    pub bytes: u64,
    /// Log messages of the recording (store info and data chunks; the blueprint's are not
    /// counted).
    pub messages: usize,
    /// Log messages of the viewer layout (the blueprint).
    pub blueprint_messages: usize,
    /// Data chunks.
    pub chunks: usize,
    /// Rows over all chunks.
    pub rows: usize,
    /// Every entity path with data, sorted.
    pub entity_paths: Vec<String>,
    /// Every timeline used, sorted.
    pub timelines: Vec<String>,
    /// Null values inside component lists over all chunks: 0 in a good recording (the
    /// viewer's verifier refuses null values of non-nullable components).
    pub null_values: usize,
}

/// The text of a segment's state lane: the action, and the verdict where the track has one.
pub fn segment_label(s: &crate::replay::TrackSpan) -> String {
    match (s.success, &s.reason) {
        (Some(true), _) => format!("{}: ok", s.action),
        (Some(false), Some(r)) => format!("{}: FAILED ({r})", s.action),
        (Some(false), None) => format!("{}: FAILED", s.action),
        (None, _) => s.action.clone(),
    }
}

#[cfg(feature = "rerun")]
mod imp {
    use super::*;
    use crate::error::io;
    use re_sdk::blueprint::{
        Blueprint, Horizontal, Spatial3DView, StateTimelineView, Tabs, TextDocumentView,
        TextLogView, TimePanel, TimeSeriesView, Vertical,
    };
    use re_sdk::log::TimeColumn;
    use re_sdk::RecordingStreamBuilder;
    use re_sdk_types::archetypes::{
        Boxes3D, Scalars, SeriesLines, SeriesPoints, StateChange, TextDocument, TextLog,
        ViewCoordinates,
    };
    use re_sdk_types::components::{Color, FillMode, MarkerShape};
    use std::collections::BTreeSet;

    fn rr(path: &Path) -> impl Fn(String) -> ReplayError + '_ {
        move |message| ReplayError::Rerun {
            path: path.to_path_buf(),
            message,
        }
    }

    fn colour_of(name: &str) -> Color {
        match name {
            "base" => Color::from_rgb(90, 90, 110),
            "torso" => Color::from_rgb(140, 140, 160),
            "palm" | "finger_r" | "finger_l" => Color::from_rgb(230, 160, 40),
            _ if name.starts_with("wall") => Color::from_unmultiplied_rgba(160, 160, 160, 120),
            _ if name.starts_with("link_") => Color::from_rgb(190, 190, 205),
            _ => Color::from_rgb(150, 110, 70),
        }
    }

    /// The viewer layout: world, segment lanes and events on the left; detector probabilities
    /// and one tab per state group on the right.
    fn blueprint(replay: &Replay) -> Blueprint {
        let groups: BTreeSet<&str> = replay.state_groups.iter().map(String::as_str).collect();
        let mut tabs: Vec<re_sdk::blueprint::ContainerLike> = groups
            .into_iter()
            .map(|g| {
                TimeSeriesView::new(g)
                    .with_origin(format!("/state/{g}"))
                    .into()
            })
            .collect();
        tabs.push(TextDocumentView::new("notes").with_origin("/notes").into());
        let left = Vertical::new([
            Spatial3DView::new("world").with_origin("/world").into(),
            StateTimelineView::new("action segments")
                .with_origin("/segments")
                .into(),
            TextLogView::new("events").with_origin("/events").into(),
        ])
        .with_row_shares([3.0, 1.2, 1.5]);
        let right = Vertical::new([
            TimeSeriesView::new("detector success probability")
                .with_origin("/detector")
                .into(),
            Tabs::new(tabs).into(),
        ]);
        Blueprint::new(Horizontal::new([left.into(), right.into()])).with_time_panel(
            // Open at the end, where an execution stopped (a failure); scrub back from there.
            TimePanel::new()
                .with_timeline("time")
                .with_play_state(re_sdk::blueprint::components::PlayState::Following),
        )
    }

    /// Writes `replay` to `path` (through a temp file and a rename, after decoding the bytes
    /// back) and returns what the file holds.
    pub fn write_rrd(replay: &Replay, path: &Path) -> Result<RrdSummary> {
        let bytes = encode(replay, path)?;
        let summary = summarize_bytes(&bytes, path)?;
        // A failed write names the file asked for (the temp file is an implementation detail).
        planguard_util::write_atomic(path, &bytes)?;
        Ok(summary)
    }

    /// What every part of a recording is written through: the stream, the replay and its
    /// steps (`all` = every step, the time axis of per-step columns).
    struct Encoder<'a> {
        rec: &'a re_sdk::RecordingStream,
        replay: &'a Replay,
        path: &'a Path,
        n: usize,
        all: Vec<usize>,
    }

    impl Encoder<'_> {
        /// Sends `cols` at steps `idx` on both timelines (step and time).
        fn send(
            &self,
            entity: &str,
            idx: &[usize],
            cols: Vec<re_sdk::SerializedComponentColumn>,
        ) -> Result<()> {
            let steps = TimeColumn::new_sequence("step", idx.iter().map(|&i| i as i64));
            let secs =
                TimeColumn::new_duration_secs("time", idx.iter().map(|&i| self.replay.times[i]));
            self.rec
                .send_columns(entity, [steps, secs], cols)
                .map_err(|e| self.err(format!("{entity}: {e}")))
        }

        /// An error of the rerun SDK, naming the recording's file.
        fn err(&self, message: String) -> ReplayError {
            rr(self.path)(message)
        }

        /// A serialisation error of `what`'s columns.
        fn ser(&self, what: &str, e: re_sdk::SerializationError) -> ReplayError {
            self.err(format!("{what}: {e}"))
        }

        /// The step of a time (the first at or after it, within the episode).
        fn step_of(&self, time: f64) -> usize {
            self.replay
                .times
                .partition_point(|t| *t < time - 1e-9)
                .min(self.n.saturating_sub(1))
        }
    }

    fn encode(replay: &Replay, path: &Path) -> Result<Vec<u8>> {
        let err = rr(path);
        let (rec, storage) = RecordingStreamBuilder::new("planguard")
            .recording_id(replay.recording_id.clone())
            .recording_name(replay.title.clone())
            .with_blueprint(blueprint(replay))
            .memory()
            .map_err(|e| err(e.to_string()))?;
        let n = replay.times.len();

        rec.log_static("world", &ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(|e| err(e.to_string()))?;
        let mut md = format!("# {}\n\n", replay.title);
        for note in &replay.notes {
            md.push_str(&format!("- {note}\n"));
        }
        rec.log_static("notes", &TextDocument::from_markdown(md))
            .map_err(|e| err(e.to_string()))?;

        let enc = Encoder {
            rec: &rec,
            replay,
            path,
            n,
            all: (0..n).collect(),
        };
        log_scene(&enc)?;
        log_robot(&enc)?;
        log_cubes(&enc)?;
        log_states(&enc)?;
        log_segments(&enc)?;
        log_detectors(&enc)?;
        log_checks(&enc)?;
        rec.flush_blocking().map_err(|e| err(e.to_string()))?;
        let bytes = storage.drain_as_bytes().map_err(|e| err(e.to_string()))?;
        drop(rec);
        Ok(bytes)
    }

    /// The scene: tables (labelled) and walls, static.
    fn log_scene(enc: &Encoder<'_>) -> Result<()> {
        let (rec, replay) = (enc.rec, enc.replay);
        // The scene.
        for (entity, walls) in [("world/scene/tables", false), ("world/scene/walls", true)] {
            let boxes: Vec<_> = replay
                .scene
                .iter()
                .filter(|b| b.name.starts_with("wall") == walls)
                .collect();
            if boxes.is_empty() {
                continue;
            }
            let arch = Boxes3D::from_centers_and_half_sizes(
                boxes.iter().map(|b| b.center.map(|v| v as f32)),
                boxes.iter().map(|b| b.half.map(|v| v as f32)),
            )
            .with_quaternions(boxes.iter().map(|b| b.quaternion()))
            .with_colors(boxes.iter().map(|b| colour_of(&b.name)))
            .with_labels(boxes.iter().map(|b| b.name.clone()))
            .with_show_labels(!walls)
            .with_fill_mode(FillMode::Solid);
            rec.log_static(entity, &arch)
                .map_err(|e| enc.err(e.to_string()))?;
        }
        Ok(())
    }

    /// The robot: its boxes per step; names and colours are static.
    fn log_robot(enc: &Encoder<'_>) -> Result<()> {
        let (rec, replay, path, n) = (enc.rec, enc.replay, enc.path, enc.n);
        let all: &[usize] = &enc.all;
        // The robot: boxes per step; names and colours are static.
        if let Some(first) = replay.robot.first().filter(|b| !b.is_empty()) {
            let k = first.len();
            if replay.robot.len() != n || replay.robot.iter().any(|b| b.len() != k) {
                return Err(crate::error::invalid(
                    path,
                    "the robot's box count changes between steps",
                ));
            }
            rec.log_static(
                "world/robot",
                &Boxes3D::update_fields()
                    .with_labels(first.iter().map(|b| b.name.clone()))
                    .with_show_labels(false)
                    .with_colors(first.iter().map(|b| colour_of(&b.name)))
                    .with_fill_mode(FillMode::Solid),
            )
            .map_err(|e| enc.err(e.to_string()))?;
            let flat = replay.robot.iter().flatten();
            let cols = Boxes3D::update_fields()
                .with_centers(flat.clone().map(|b| b.center.map(|v| v as f32)))
                .with_half_sizes(flat.clone().map(|b| b.half.map(|v| v as f32)))
                .with_quaternions(flat.map(|b| b.quaternion()))
                .columns(std::iter::repeat_n(k, n))
                .map_err(|e| enc.ser("world/robot", e))?;
            enc.send("world/robot", all, cols.collect())?;
        }
        Ok(())
    }

    /// Each cube: its path, green while held.
    fn log_cubes(enc: &Encoder<'_>) -> Result<()> {
        let (rec, replay, path, n) = (enc.rec, enc.replay, enc.path, enc.n);
        let all: &[usize] = &enc.all;
        // The cubes.
        for c in &replay.cubes {
            if c.positions.len() != n {
                return Err(crate::error::invalid(
                    path,
                    format!(
                        "cube `{}`: {} positions for {n} steps",
                        c.name,
                        c.positions.len()
                    ),
                ));
            }
            let entity = format!("world/cubes/{}", c.name);
            let h = (c.size / 2.0) as f32;
            let yaw = planguard_sim::Mat3::rot_z(c.yaw);
            rec.log_static(
                entity.as_str(),
                &Boxes3D::update_fields()
                    .with_half_sizes([[h, h, h]])
                    .with_quaternions([crate::scene::quaternion(&yaw)])
                    .with_labels([c.name.clone()])
                    .with_fill_mode(FillMode::Solid),
            )
            .map_err(|e| enc.err(e.to_string()))?;
            let ci = replay.cubes.iter().position(|x| x.name == c.name);
            let colours = (0..n).map(|t| {
                let held = replay
                    .held
                    .as_ref()
                    .is_some_and(|h| h[t].is_some() && h[t] == ci);
                if held {
                    Color::from_rgb(40, 200, 80)
                } else {
                    Color::from_rgb(220, 60, 50)
                }
            });
            let cols = Boxes3D::update_fields()
                .with_centers(c.positions.iter().map(|p| p.map(|v| v as f32)))
                .with_colors(colours)
                .columns_of_unit_batches()
                .map_err(|e| enc.ser(&entity, e))?;
            enc.send(&entity, all, cols.collect())?;
        }
        Ok(())
    }

    /// Every state feature as a scalar series under its group.
    fn log_states(enc: &Encoder<'_>) -> Result<()> {
        let replay = enc.replay;
        let all: &[usize] = &enc.all;
        // State features.
        for (j, name) in replay.state_names.iter().enumerate() {
            let entity = format!("state/{}/{}", replay.state_groups[j], name);
            let cols = Scalars::new(replay.states.iter().map(|s| s[j]))
                .columns_of_unit_batches()
                .map_err(|e| enc.ser(&entity, e))?;
            enc.send(&entity, all, cols.collect())?;
        }
        Ok(())
    }

    /// Segments per track: state lanes, and a log line at every start and end.
    fn log_segments(enc: &Encoder<'_>) -> Result<()> {
        let (replay, n) = (enc.replay, enc.n);
        // Segments per track: state lanes, and a log line at every start and end.
        let tracks: BTreeSet<&str> = replay.segments.iter().map(|s| s.track.as_str()).collect();
        for track in tracks {
            let key = track.split(' ').next().unwrap_or(track);
            let mut segs: Vec<_> = replay
                .segments
                .iter()
                .filter(|s| s.track == track)
                .collect();
            segs.sort_by_key(|s| (s.span.start, s.span.end));
            // The lane: the segment's label from its start, a reset where nothing follows.
            // (An empty state is a reset; rerun's verifier refuses null states.)
            let mut lane: Vec<(usize, String)> = Vec::new();
            let mut events: Vec<(usize, String, &str)> = Vec::new();
            for (i, s) in segs.iter().enumerate() {
                if s.span.start >= n {
                    continue;
                }
                if lane.last().is_some_and(|(t, _)| *t == s.span.start) {
                    lane.pop();
                }
                lane.push((s.span.start, segment_label(s)));
                let next_starts_here = segs.get(i + 1).is_some_and(|x| x.span.start == s.span.end);
                if s.span.end < n && !next_starts_here {
                    lane.push((s.span.end, String::new()));
                }
                events.push((
                    s.span.start,
                    format!("{track}: {} starts", s.action),
                    "INFO",
                ));
                let last = s.span.end.clamp(s.span.start + 1, n) - 1;
                let level = if s.success == Some(false) {
                    "WARN"
                } else {
                    "INFO"
                };
                events.push((last, format!("{track}: {}", segment_label(s)), level));
            }
            if lane.is_empty() {
                continue;
            }
            let entity = format!("segments/{key}");
            let idx: Vec<usize> = lane.iter().map(|l| l.0).collect();
            let cols = StateChange::new()
                .with_state(lane.iter().map(|l| l.1.clone()))
                .columns_of_unit_batches()
                .map_err(|e| enc.ser(&entity, e))?;
            enc.send(&entity, &idx, cols.collect())?;
            events.sort_by_key(|e| e.0);
            let entity = format!("events/{key}");
            let idx: Vec<usize> = events.iter().map(|e| e.0).collect();
            let cols = TextLog::update_fields()
                .with_many_text(events.iter().map(|e| e.1.clone()))
                .with_many_level(events.iter().map(|e| e.2))
                .columns_of_unit_batches()
                .map_err(|e| enc.ser(&entity, e))?;
            enc.send(&entity, &idx, cols.collect())?;
        }
        Ok(())
    }

    /// Detector probabilities (running and online), verdicts and thresholds.
    fn log_detectors(enc: &Encoder<'_>) -> Result<()> {
        let (rec, replay, n) = (enc.rec, enc.replay, enc.n);
        // Detector probabilities and verdicts.
        let step_of = |time: f64| enc.step_of(time);
        let detectors: BTreeSet<&str> = replay
            .probabilities
            .iter()
            .map(|p| p.detector.as_str())
            .chain(replay.checks.iter().map(|c| c.detector.as_str()))
            .chain(replay.online.iter().map(|p| p.detector.as_str()))
            .collect();
        for d in detectors {
            let mut pts: Vec<_> = replay
                .probabilities
                .iter()
                .filter(|p| p.detector == d)
                .collect();
            pts.sort_by(|a, b| a.time.total_cmp(&b.time));
            if !pts.is_empty() {
                let entity = format!("detector/{d}/running");
                rec.log_static(
                    entity.as_str(),
                    &SeriesLines::new().with_names([format!("Detector_{d}, action so far")]),
                )
                .map_err(|e| enc.err(e.to_string()))?;
                let idx: Vec<usize> = pts.iter().map(|p| step_of(p.time)).collect();
                let cols = Scalars::new(pts.iter().map(|p| p.probability))
                    .columns_of_unit_batches()
                    .map_err(|e| enc.ser(&entity, e))?;
                enc.send(&entity, &idx, cols.collect())?;
            }
            let mut online: Vec<_> = replay.online.iter().filter(|p| p.detector == d).collect();
            online.sort_by(|a, b| a.time.total_cmp(&b.time));
            if !online.is_empty() {
                let entity = format!("detector/{d}/online");
                rec.log_static(
                    entity.as_str(),
                    &SeriesPoints::new()
                        .with_names([format!("{d}: the executor's online checks")])
                        .with_markers([MarkerShape::Plus])
                        .with_marker_sizes([2.0]),
                )
                .map_err(|e| enc.err(e.to_string()))?;
                let idx: Vec<usize> = online.iter().map(|p| step_of(p.time)).collect();
                let cols = Scalars::new(online.iter().map(|p| p.probability))
                    .columns_of_unit_batches()
                    .map_err(|e| enc.ser(&entity, e))?;
                enc.send(&entity, &idx, cols.collect())?;
            }
            let mut checks: Vec<_> = replay.checks.iter().filter(|c| c.detector == d).collect();
            checks.sort_by(|a, b| a.time.total_cmp(&b.time));
            if let Some(th) = checks.first().map(|c| c.threshold) {
                let entity = format!("detector/{d}/verdict");
                rec.log_static(
                    entity.as_str(),
                    &SeriesPoints::new()
                        .with_names([format!("Detector_{d} verdict")])
                        .with_markers([MarkerShape::Circle])
                        .with_marker_sizes([5.0]),
                )
                .map_err(|e| enc.err(e.to_string()))?;
                let idx: Vec<usize> = checks.iter().map(|c| step_of(c.time)).collect();
                let cols = Scalars::new(checks.iter().map(|c| c.probability))
                    .columns_of_unit_batches()
                    .map_err(|e| enc.ser(&entity, e))?;
                enc.send(&entity, &idx, cols.collect())?;
                // The threshold as a line across the whole episode.
                let entity = format!("detector/{d}/threshold");
                let idx = [0, n.saturating_sub(1)];
                let cols = Scalars::new([th, th])
                    .columns_of_unit_batches()
                    .map_err(|e| enc.ser(&entity, e))?;
                enc.send(&entity, &idx, cols.collect())?;
            }
        }
        Ok(())
    }

    /// Every check as a log line, an error where the verdict is wrong.
    fn log_checks(enc: &Encoder<'_>) -> Result<()> {
        let replay = enc.replay;
        let step_of = |time: f64| enc.step_of(time);
        if !replay.checks.is_empty() {
            let mut checks: Vec<_> = replay.checks.iter().collect();
            checks.sort_by(|a, b| a.time.total_cmp(&b.time));
            let idx: Vec<usize> = checks.iter().map(|c| step_of(c.time)).collect();
            let text = checks.iter().map(|c| {
                let truth = match c.truth_success {
                    Some(true) => "truly succeeded",
                    Some(false) => "truly failed",
                    None => "truth unknown",
                };
                format!(
                    "{}{}: Detector_{} says {} (p = {:.3}, threshold {}); {truth}",
                    c.action,
                    if c.online { " (online alarm)" } else { "" },
                    c.detector,
                    if c.verdict { "success" } else { "FAILURE" },
                    c.probability,
                    c.threshold
                )
            });
            let level = checks.iter().map(|c| {
                if Some(c.verdict) != c.truth_success && c.truth_success.is_some() {
                    "ERROR"
                } else if !c.verdict {
                    "WARN"
                } else {
                    "INFO"
                }
            });
            let cols = TextLog::update_fields()
                .with_many_text(text)
                .with_many_level(level)
                .columns_of_unit_batches()
                .map_err(|e| enc.ser("events/checks", e))?;
            enc.send("events/checks", &idx, cols.collect())?;
        }
        Ok(())
    }

    /// Decodes a recording's bytes and summarises them.
    pub fn summarize_bytes(bytes: &[u8], path: &Path) -> Result<RrdSummary> {
        use re_log_encoding::DecoderApp;
        use re_sdk::log::{Chunk, LogMsg};
        let err = rr(path);
        let mut s = RrdSummary {
            bytes: bytes.len() as u64,
            ..Default::default()
        };
        let mut entities = BTreeSet::new();
        let mut timelines = BTreeSet::new();
        for msg in DecoderApp::decode_lazy(std::io::BufReader::new(bytes)) {
            let msg = msg.map_err(|e| err(format!("decoding: {e}")))?;
            if msg.store_id().kind() == re_sdk::StoreKind::Blueprint {
                s.blueprint_messages += 1;
                continue;
            }
            s.messages += 1;
            if let LogMsg::ArrowMsg(_, arrow) = &msg {
                let chunk = Chunk::from_arrow_msg(arrow).map_err(|e| err(format!("chunk: {e}")))?;
                s.chunks += 1;
                s.rows += chunk.num_rows();
                {
                    use re_sdk::external::arrow::array::Array as _;
                    s.null_values += chunk
                        .components()
                        .list_arrays()
                        .map(|a| a.values().null_count())
                        .sum::<usize>();
                }
                entities.insert(chunk.entity_path().to_string());
                for t in chunk.timelines().keys() {
                    timelines.insert(t.to_string());
                }
            }
        }
        if s.messages == 0 {
            return Err(err("no rerun messages (not an .rrd file?)".into()));
        }
        s.entity_paths = entities.into_iter().collect();
        s.timelines = timelines.into_iter().collect();
        Ok(s)
    }

    /// Reads a recording and summarises it.
    pub fn read_rrd_summary(path: &Path) -> Result<RrdSummary> {
        let bytes = std::fs::read(path).map_err(io(path))?;
        summarize_bytes(&bytes, path)
    }
}

#[cfg(feature = "rerun")]
pub use imp::{read_rrd_summary, write_rrd};

/// Whether this build can write rerun recordings (the `rerun` feature).
pub const RERUN_ENABLED: bool = cfg!(feature = "rerun");

/// `Ok` if this build can write `path` ([`RERUN_ENABLED`]), else
/// [`ReplayError::RerunDisabled`], which says how to enable the feature: for a caller to fail
/// before any expensive work.
pub fn require_rerun(path: &Path) -> Result<()> {
    if RERUN_ENABLED {
        Ok(())
    } else {
        Err(ReplayError::RerunDisabled {
            path: path.to_path_buf(),
        })
    }
}

/// Without the `rerun` feature: says how to enable it.
#[cfg(not(feature = "rerun"))]
pub fn write_rrd(_replay: &Replay, path: &Path) -> Result<RrdSummary> {
    Err(ReplayError::RerunDisabled {
        path: path.to_path_buf(),
    })
}

/// Without the `rerun` feature: says how to enable it.
#[cfg(not(feature = "rerun"))]
pub fn read_rrd_summary(path: &Path) -> Result<RrdSummary> {
    Err(ReplayError::RerunDisabled {
        path: path.to_path_buf(),
    })
}
