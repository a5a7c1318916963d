//! Record -> episode conversion, which every later stage reuses: a simulator [`EpisodeRecord`]
//! becomes a dataset [`Episode`] ([`record_to_episode`]) in a dataset described by
//! [`dataset_info`].

use planguard_data::{
    ActionOutcome as DataOutcome, DatasetInfo, DemoVerdict, Episode, EpisodeBuilder, EpisodeKind,
    EpisodeMeta, Span, UNLABELLED,
};
use planguard_sim::{ActionKind, EpisodeRecord, FeatureLayout, RobotCommand, Task};

use crate::error::{CollectError, Result};

/// The robot name written to `meta/info.json` (datasets of different robots never mix).
pub const ROBOT_NAME: &str = "fetch";

/// The dataset label of an action kind: its index in the paper's label set
/// (`move, pick, transport, place`), so tasks with repeated actions (`move_2`) share labels.
pub fn label_of(kind: ActionKind) -> i32 {
    ActionKind::ALL
        .iter()
        .position(|k| *k == kind)
        .map_or(UNLABELLED, |i| i as i32)
}

/// The description of a dataset of simulator episodes: the sensor layout as state names (never
/// ground truth), [`RobotCommand::NAMES`] as command names, the four action kinds as labels, and
/// `fps` = the control rate. `truth_labels` is set for demonstration datasets.
pub fn dataset_info(layout: &FeatureLayout, fps: f64, truth_labels: bool) -> DatasetInfo {
    DatasetInfo::new(
        ROBOT_NAME,
        fps,
        layout.names(),
        RobotCommand::NAMES.iter().map(|s| s.to_string()).collect(),
    )
    .with_action_labels(
        ActionKind::ALL
            .iter()
            .map(|k| k.label().to_string())
            .collect(),
    )
    .with_truth_labels(truth_labels)
}

/// Where an episode comes from and how to label it, for [`record_to_episode`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSource {
    /// Index of the episode in its dataset.
    pub episode_index: u64,
    /// Random execution (visible supervisor labels) or demo (hidden truth labels, a verdict).
    pub kind: EpisodeKind,
    /// Scenario name written to `meta/episodes.parquet` (e.g. `SeR`).
    pub scenario: String,
    /// Anything else to keep in the episode's `extra` (collector settings, files).
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// Converts a simulator record into a dataset episode.
///
/// States are the sensor state vector only; commands are the [`RobotCommand::to_vec`] layout.
/// Every step is labelled with the kind of its active action (the runner's `action_index`):
/// visibly for random executions, in `truth.action_label` only for demos (whose visible label is
/// [`UNLABELLED`]). The metadata carries the supervisor's per-action outcomes and reasons, the
/// scene draw as JSON, the seed and, for demos, the supervisor's verdict standing in for the
/// user's. Actions that recorded no step are listed in `extra.empty_actions` (an outcome must
/// span at least one frame); an invalid record (exploded physics) keeps its reason in
/// `extra.invalid`.
pub fn record_to_episode(
    rec: &EpisodeRecord,
    task: &Task,
    info: &DatasetInfo,
    source: RecordSource,
) -> Result<Episode> {
    let index = source.episode_index;
    let labels: Vec<i32> = task.actions.iter().map(|a| label_of(a.kind)).collect();
    let mut b = EpisodeBuilder::for_info(info);
    let demo = source.kind == EpisodeKind::Demo;
    for (t, state) in rec.states.iter().enumerate() {
        if state.len() != info.state_dim() {
            return Err(CollectError::Shape {
                episode: index,
                what: "state".into(),
                expected: info.state_dim(),
                found: state.len(),
            });
        }
        let cmd = &rec.commands[t];
        if cmd.len() != info.command_dim() {
            return Err(CollectError::Shape {
                episode: index,
                what: "command".into(),
                expected: info.command_dim(),
                found: cmd.len(),
            });
        }
        let s: Vec<f32> = state.iter().map(|v| *v as f32).collect();
        let c: Vec<f32> = cmd.iter().map(|v| *v as f32).collect();
        let label = labels
            .get(rec.action_index[t])
            .copied()
            .unwrap_or(UNLABELLED);
        if demo {
            b.push_with_truth(&s, &c, UNLABELLED, label)?;
        } else {
            b.push(&s, &c, label)?;
        }
    }
    let mut outcomes = Vec::new();
    let mut empty = Vec::new();
    for a in &rec.actions {
        if a.end_step > a.start_step {
            outcomes.push(DataOutcome {
                action: a.kind.label().to_string(),
                span: Span::new(a.start_step, a.end_step),
                success: a.success,
                reason: a.reason.map(|r| r.label().to_string()),
            });
        } else {
            empty.push(serde_json::json!({
                "action": a.name,
                "success": a.success,
                "reason": a.reason.map(|r| r.label()),
            }));
        }
    }
    let mut extra = source.extra;
    extra.insert(
        "action_names".into(),
        serde_json::json!(rec
            .actions
            .iter()
            .map(|a| a.name.clone())
            .collect::<Vec<_>>()),
    );
    extra.insert("sim_seconds".into(), serde_json::json!(rec.sim_seconds));
    if !empty.is_empty() {
        extra.insert("empty_actions".into(), serde_json::Value::Array(empty));
    }
    if let Some(why) = &rec.invalid {
        extra.insert("invalid".into(), serde_json::json!(why));
    }
    let verdict = demo.then(|| {
        if rec.any_failure() || rec.actions.len() < task.actions.len() {
            DemoVerdict::Failure
        } else {
            DemoVerdict::Success
        }
    });
    let draw = serde_json::to_value(&rec.draw).map_err(|e| CollectError::InvalidArgument {
        what: "scenario draw".into(),
        problem: e.to_string(),
    })?;
    let meta = EpisodeMeta {
        episode_index: index,
        length: 0,
        task: task.name.clone(),
        scenario: source.scenario,
        scenario_draw: draw,
        seed: rec.seed,
        kind: source.kind,
        outcomes,
        verdict,
        extra,
    };
    Ok(b.finish(meta, info.fps))
}
