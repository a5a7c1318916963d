//! Episodes in memory: metadata, per-step arrays, stages and fragments.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::info::DatasetInfo;

/// The `action_label` value of a step whose label is unknown (demos before segmentation).
pub const UNLABELLED: i32 = -1;

pub use planguard_vocab::{label_runs, LabeledSpan, Span, Stage};

/// The `stage` column's value of a step: the stage's index, or -1 for a step without a stage.
pub(crate) fn stage_column(stage: Option<Stage>) -> i32 {
    stage.map_or(-1, |s| s.index() as i32)
}

/// The stage of a `stage` column value; `None` for -1 (unlabelled) or anything else.
pub(crate) fn stage_of_column(value: i32) -> Option<Stage> {
    usize::try_from(value).ok().and_then(Stage::from_index)
}

/// Computes the stage of every step from a label sequence: each contiguous fragment of one label
/// is cut into thirds (start, middle, end); unlabelled steps have no stage.
pub fn compute_stages(labels: &[i32]) -> Vec<Option<Stage>> {
    let mut out = Vec::with_capacity(labels.len());
    for f in label_runs(labels) {
        for k in 0..f.len() {
            out.push((f.label != UNLABELLED).then(|| Stage::of_step(k, f.len())));
        }
    }
    out
}

/// Where an episode came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EpisodeKind {
    /// A random robot execution labelled by the supervisor (the paper's D_M).
    Random,
    /// A user (teleoperated) demonstration: no visible labels, has a verdict.
    Demo,
}

impl EpisodeKind {
    /// The name stored in `meta/episodes.parquet`.
    pub fn name(self) -> &'static str {
        match self {
            EpisodeKind::Random => "random",
            EpisodeKind::Demo => "demo",
        }
    }

    /// Parses a stored name.
    pub fn from_name(s: &str) -> Option<EpisodeKind> {
        match s {
            "random" => Some(EpisodeKind::Random),
            "demo" => Some(EpisodeKind::Demo),
            _ => None,
        }
    }
}

/// The user's verdict on a whole demonstration (the paper's demos "labeled as either success or
/// failure"). Named by who gives it, beside the simulator's `SupervisorVerdict` on each action
/// and a Detector's `DetectorVerdict`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DemoVerdict {
    /// The demonstration achieved the task.
    Success,
    /// It did not (kept: failed demos teach the Detect Model what failure looks like).
    Failure,
}

impl DemoVerdict {
    /// The name stored in `meta/episodes.parquet`.
    pub fn name(self) -> &'static str {
        match self {
            DemoVerdict::Success => "success",
            DemoVerdict::Failure => "failure",
        }
    }

    /// Parses a stored name.
    pub fn from_name(s: &str) -> Option<DemoVerdict> {
        match s {
            "success" => Some(DemoVerdict::Success),
            "failure" => Some(DemoVerdict::Failure),
            _ => None,
        }
    }
}

/// The supervisor's record of one executed action: which frames it spans and whether it worked.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActionOutcome {
    /// The action label name (one of `meta/info.json` `action_labels`).
    pub action: String,
    /// The action's frames (stored flat, as `start` and `end`).
    #[serde(flatten)]
    pub span: Span,
    /// Whether the action achieved its effect.
    pub success: bool,
    /// Why it failed (for example `cube slipped`); `None` on success.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// The episode index of attempt `attempt` of demo `demo` in a demo dataset whose failed demos
/// were redone up to `redo_failed` times with every attempt kept: `demo * (redo_failed + 1) +
/// attempt`. Such datasets have gaps in their indices by design (a demo that needed no redo
/// leaves its other attempts' indices free); the attempt's `extra` holds `demo`,
/// `redo_attempt`, `redo_failed` and `failed_attempts_kept`.
pub fn demo_episode_index(demo: u64, attempt: u32, redo_failed: u32) -> u64 {
    demo * (u64::from(redo_failed) + 1) + u64::from(attempt)
}

/// One row of `meta/episodes.parquet`: everything known about an episode except its steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// The episode's index, unique in its dataset; names its data file.
    pub episode_index: u64,
    /// Number of frames.
    pub length: usize,
    /// Task name or file (for example `pick_place`).
    pub task: String,
    /// Scenario name or file (for example `ser`).
    pub scenario: String,
    /// The concrete draw of the scenario's random variables (table and cube poses, ...).
    pub scenario_draw: serde_json::Value,
    /// The seed that reproduces the episode.
    pub seed: u64,
    /// Random execution or demonstration.
    pub kind: EpisodeKind,
    /// Per-action outcomes from the supervisor, in execution order.
    pub outcomes: Vec<ActionOutcome>,
    /// The user's verdict (demos only).
    pub verdict: Option<DemoVerdict>,
    /// Anything else worth keeping (collector settings, provenance after a merge, ...).
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl Default for EpisodeMeta {
    fn default() -> Self {
        EpisodeMeta {
            episode_index: 0,
            length: 0,
            task: String::new(),
            scenario: String::new(),
            scenario_draw: serde_json::Value::Null,
            seed: 0,
            kind: EpisodeKind::Random,
            outcomes: Vec::new(),
            verdict: None,
            extra: serde_json::Map::new(),
        }
    }
}

/// A whole episode: metadata plus one entry per step for every column of its data file.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The episode's metadata (`meta.length` equals the number of steps).
    pub meta: EpisodeMeta,
    /// Width of one state (`info.state_names.len()`).
    pub state_dim: usize,
    /// Row-major states: step `t` is `states[t*state_dim..(t+1)*state_dim]`.
    pub states: Vec<f32>,
    /// Width of one command (`info.command_names.len()`).
    pub command_dim: usize,
    /// Row-major commands sent at each step.
    pub commands: Vec<f32>,
    /// Seconds since the episode start, one per step, strictly increasing.
    pub timestamps: Vec<f32>,
    /// Visible action label per step, an index into the label set or [`UNLABELLED`].
    pub labels: Vec<i32>,
    /// Stage per step, computed from `labels` by [`compute_stages`].
    pub stages: Vec<Option<Stage>>,
    /// Hidden ground-truth labels for scoring segmentation (demos); never feed these to a model.
    pub truth_labels: Option<Vec<i32>>,
}

impl Episode {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether the episode has no steps (such episodes are refused by the writer).
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// The state at step `t`.
    pub fn state(&self, t: usize) -> &[f32] {
        &self.states[t * self.state_dim..(t + 1) * self.state_dim]
    }

    /// The command at step `t`.
    pub fn command(&self, t: usize) -> &[f32] {
        &self.commands[t * self.command_dim..(t + 1) * self.command_dim]
    }

    /// The contiguous runs of the visible labels (the action fragments, once labelled).
    pub fn fragments(&self) -> Vec<LabeledSpan<i32>> {
        label_runs(&self.labels)
    }

    /// The supervisor's outcome of `action` that shares the most steps with `span` (of several
    /// equally good, the last); `None` if no outcome of that action overlaps it. This is how a
    /// fragment cut by a segmentation, whose edges need not match the recorded actions', finds
    /// the action it is a fragment of.
    pub fn outcome_of(&self, action: &str, span: Span) -> Option<&ActionOutcome> {
        self.meta
            .outcomes
            .iter()
            .filter(|o| o.action == action)
            .map(|o| (o.span.overlap(&span), o))
            .filter(|(ov, _)| *ov > 0)
            .max_by_key(|(ov, _)| *ov)
            .map(|(_, o)| o)
    }

    /// Whether the fragment of `action` over `span` succeeded: the [`Episode::outcome_of`] it,
    /// else the demo's verdict, else success. The one rule every learner uses to tell a
    /// successful fragment from a failed one.
    pub fn fragment_succeeded(&self, action: &str, span: Span) -> bool {
        match self.outcome_of(action, span) {
            Some(o) => o.success,
            None => self.meta.verdict != Some(DemoVerdict::Failure),
        }
    }

    /// The supervisor's failure reason of the fragment of `action` over `span`, if its
    /// [`Episode::outcome_of`] failed.
    pub fn fragment_reason(&self, action: &str, span: Span) -> Option<&str> {
        self.outcome_of(action, span)
            .and_then(|o| if o.success { None } else { o.reason.as_deref() })
    }

    /// Replaces the visible labels (for example with a segmentation) and recomputes the stages.
    pub fn set_labels(&mut self, labels: Vec<i32>) -> Result<()> {
        if labels.len() != self.len() {
            return Err(self.invalid(
                Path::new("<memory>"),
                None,
                format!("{} labels for {} steps", labels.len(), self.len()),
            ));
        }
        self.stages = compute_stages(&labels);
        self.labels = labels;
        Ok(())
    }

    fn invalid(&self, path: &Path, row: Option<usize>, problem: String) -> DataError {
        DataError::InvalidEpisode {
            path: path.to_path_buf(),
            episode: self.meta.episode_index,
            row,
            problem,
        }
    }

    /// Checks the episode against the dataset description: shapes, finite values, label ranges,
    /// stage consistency, timestamp order and outcome ranges. `path` names the file in errors.
    pub fn check(&self, info: &DatasetInfo, path: &Path) -> Result<()> {
        let n = self.len();
        let ep = self.meta.episode_index;
        if n == 0 {
            return Err(self.invalid(path, None, "episode has no steps".into()));
        }
        if self.meta.length != n {
            return Err(self.invalid(
                path,
                None,
                format!("meta length {} but {} steps", self.meta.length, n),
            ));
        }
        for (column, dim, expected, values) in [
            (
                "observation.state",
                self.state_dim,
                info.state_dim(),
                &self.states,
            ),
            (
                "action",
                self.command_dim,
                info.command_dim(),
                &self.commands,
            ),
        ] {
            if dim != expected {
                return Err(DataError::FeatureCount {
                    path: path.to_path_buf(),
                    column: column.into(),
                    expected,
                    found: dim,
                });
            }
            if values.len() != n * dim {
                return Err(self.invalid(
                    path,
                    None,
                    format!(
                        "{column} holds {} values, expected {n} x {dim}",
                        values.len()
                    ),
                ));
            }
            let names = if column == "action" {
                &info.command_names
            } else {
                &info.state_names
            };
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(DataError::NonFinite {
                    path: path.to_path_buf(),
                    episode: ep,
                    frame: i / dim,
                    column: column.into(),
                    feature: names[i % dim].clone(),
                    value: values[i].to_string(),
                });
            }
        }
        if self.timestamps.len() != n || self.stages.len() != n {
            return Err(self.invalid(
                path,
                None,
                format!(
                    "{} timestamps and {} stages for {n} steps",
                    self.timestamps.len(),
                    self.stages.len()
                ),
            ));
        }
        for (t, w) in self.timestamps.windows(2).enumerate() {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return Err(self.invalid(
                    path,
                    Some(t + 1),
                    format!("timestamp {} does not follow {}", w[1], w[0]),
                ));
            }
        }
        if let Some(t) = self.timestamps.iter().position(|v| !v.is_finite()) {
            return Err(self.invalid(path, Some(t), "timestamp is not finite".into()));
        }
        let check_labels = |labels: &[i32], what: &str| -> Result<()> {
            if labels.len() != n {
                return Err(self.invalid(
                    path,
                    None,
                    format!("{} {what} for {n} steps", labels.len()),
                ));
            }
            let k = info.action_labels.len() as i32;
            if let Some(t) = labels
                .iter()
                .position(|&l| l != UNLABELLED && !(0..k).contains(&l))
            {
                return Err(DataError::UnknownLabel {
                    path: path.to_path_buf(),
                    episode: Some(ep),
                    row: Some(t),
                    label: labels[t].to_string(),
                    known: info.action_labels.join(","),
                });
            }
            Ok(())
        };
        check_labels(&self.labels, "action labels")?;
        if let Some(truth) = &self.truth_labels {
            check_labels(truth, "truth labels")?;
        }
        let expected = compute_stages(&self.labels);
        if let Some(t) = (0..n).find(|&t| expected[t] != self.stages[t]) {
            return Err(self.invalid(
                path,
                Some(t),
                format!(
                    "stage {:?} disagrees with the thirds of its label fragment ({:?})",
                    self.stages[t].map(Stage::name),
                    expected[t].map(Stage::name)
                ),
            ));
        }
        for o in &self.meta.outcomes {
            if info.label_index(&o.action).is_none() {
                return Err(DataError::UnknownLabel {
                    path: path.to_path_buf(),
                    episode: Some(ep),
                    row: None,
                    label: o.action.clone(),
                    known: info.action_labels.join(","),
                });
            }
            if o.span.is_empty() || o.span.end > n {
                return Err(self.invalid(
                    path,
                    None,
                    format!(
                        "outcome of {} spans frames {}..{} outside 0..{n}",
                        o.action, o.span.start, o.span.end
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Accumulates an episode step by step (the natural shape of a simulator loop), then computes
/// timestamps and stages once at the end.
#[derive(Debug, Clone)]
pub struct EpisodeBuilder {
    state_dim: usize,
    command_dim: usize,
    states: Vec<f32>,
    commands: Vec<f32>,
    labels: Vec<i32>,
    truth: Vec<i32>,
    with_truth: Option<bool>,
}

impl EpisodeBuilder {
    /// Starts an empty episode with the given state and command widths.
    pub fn new(state_dim: usize, command_dim: usize) -> Self {
        EpisodeBuilder {
            state_dim,
            command_dim,
            states: Vec::new(),
            commands: Vec::new(),
            labels: Vec::new(),
            truth: Vec::new(),
            with_truth: None,
        }
    }

    /// Starts an empty episode sized for `info`.
    pub fn for_info(info: &DatasetInfo) -> Self {
        Self::new(info.state_dim(), info.command_dim())
    }

    /// Number of steps pushed so far.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether no step was pushed yet.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    fn push_inner(
        &mut self,
        state: &[f32],
        command: &[f32],
        label: i32,
        truth: Option<i32>,
    ) -> Result<()> {
        if state.len() != self.state_dim || command.len() != self.command_dim {
            return Err(DataError::InvalidArgument(format!(
                "step {}: state has {} values (expected {}), command has {} (expected {})",
                self.len(),
                state.len(),
                self.state_dim,
                command.len(),
                self.command_dim
            )));
        }
        let has = truth.is_some();
        if *self.with_truth.get_or_insert(has) != has {
            return Err(DataError::InvalidArgument(format!(
                "step {}: mixing steps with and without truth labels",
                self.len()
            )));
        }
        self.states.extend_from_slice(state);
        self.commands.extend_from_slice(command);
        self.labels.push(label);
        if let Some(t) = truth {
            self.truth.push(t);
        }
        Ok(())
    }

    /// Appends a step with its visible label ([`UNLABELLED`] if unknown).
    pub fn push(&mut self, state: &[f32], command: &[f32], label: i32) -> Result<()> {
        self.push_inner(state, command, label, None)
    }

    /// Appends a demo step: its visible label (usually [`UNLABELLED`]) and its hidden true label.
    pub fn push_with_truth(
        &mut self,
        state: &[f32],
        command: &[f32],
        label: i32,
        truth: i32,
    ) -> Result<()> {
        self.push_inner(state, command, label, Some(truth))
    }

    /// Finishes the episode: sets `meta.length`, timestamps `t / fps` and stages.
    pub fn finish(self, mut meta: EpisodeMeta, fps: f64) -> Episode {
        let n = self.labels.len();
        meta.length = n;
        Episode {
            meta,
            state_dim: self.state_dim,
            states: self.states,
            command_dim: self.command_dim,
            commands: self.commands,
            timestamps: (0..n).map(|t| (t as f64 / fps) as f32).collect(),
            stages: compute_stages(&self.labels),
            labels: self.labels,
            truth_labels: self.with_truth.unwrap_or(false).then_some(self.truth),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_are_thirds_of_each_fragment() {
        let labels = [0, 0, 0, 0, 0, 0, 1, 1, 1, -1, -1, 2];
        let s: Vec<Option<usize>> = compute_stages(&labels)
            .iter()
            .map(|s| s.map(Stage::index))
            .collect();
        assert_eq!(
            s,
            vec![
                Some(0),
                Some(0),
                Some(1),
                Some(1),
                Some(2),
                Some(2),
                Some(0),
                Some(1),
                Some(2),
                None,
                None,
                Some(0)
            ]
        );
    }

    #[test]
    fn stages_of_a_returning_label_restart() {
        // move, pick, move again: the second move fragment has its own thirds.
        let s = compute_stages(&[0, 0, 0, 1, 0, 0, 0]);
        assert_eq!(s[0], Some(Stage::Start));
        assert_eq!(s[2], Some(Stage::End));
        assert_eq!(s[4], Some(Stage::Start));
        assert_eq!(s[6], Some(Stage::End));
    }

    #[test]
    fn stages_of_awkward_lengths_cover_all_thirds() {
        for len in 1..40 {
            let s: Vec<Stage> = (0..len).map(|k| Stage::of_step(k, len)).collect();
            assert!(s.windows(2).all(|w| w[0] <= w[1]), "monotone for len {len}");
            if len >= 3 {
                assert_eq!(s[0], Stage::Start);
                assert_eq!(s[len - 1], Stage::End);
                assert!(s.contains(&Stage::Middle));
            }
        }
        assert!(compute_stages(&[]).is_empty());
    }

    #[test]
    fn fragments_split_runs() {
        let f = label_runs(&[3, 3, 1, 1, 1, 3]);
        assert_eq!(f.len(), 3);
        assert_eq!((f[1].label, f[1].start(), f[1].end()), (1, 2, 5));
    }

    #[test]
    fn builder_refuses_wrong_width_and_mixed_truth() {
        let mut b = EpisodeBuilder::new(2, 1);
        assert!(b.push(&[1.0], &[0.0], 0).is_err());
        b.push(&[1.0, 2.0], &[0.0], 0).unwrap();
        assert!(b.push_with_truth(&[1.0, 2.0], &[0.0], -1, 0).is_err());
        let ep = b.finish(EpisodeMeta::default(), 4.0);
        assert_eq!(ep.meta.length, 1);
        assert_eq!(ep.truth_labels, None);
    }
}
