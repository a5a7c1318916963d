//! Episodes in memory: metadata, per-step arrays, stages and fragments.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::info::DatasetInfo;

/// The `action_label` value of a step whose label is unknown (demos before segmentation).
pub const UNLABELLED: i32 = -1;

/// Where a step lies inside its action fragment: the paper's Detect Model learns "the state
/// features of various actions at different stages", and the stage is that position in thirds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// First third of the fragment.
    Start,
    /// Second third.
    Middle,
    /// Last third.
    End,
}

impl Stage {
    /// All stages in index order (the order of `meta/info.json` `stages`).
    pub const ALL: [Stage; 3] = [Stage::Start, Stage::Middle, Stage::End];

    /// The integer stored in the `stage` column.
    pub fn index(self) -> i32 {
        match self {
            Stage::Start => 0,
            Stage::Middle => 1,
            Stage::End => 2,
        }
    }

    /// The stage of a `stage` column value; `None` for -1 (unlabelled) or anything else.
    pub fn from_index(i: i32) -> Option<Stage> {
        match i {
            0 => Some(Stage::Start),
            1 => Some(Stage::Middle),
            2 => Some(Stage::End),
            _ => None,
        }
    }

    /// The stage name, as in `meta/info.json`.
    pub fn name(self) -> &'static str {
        crate::info::STAGE_NAMES[self.index() as usize]
    }

    /// The stage of a name (`start`, `middle`, `end`).
    pub fn from_name(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The stage of step `k` (0-based) of a fragment of `len` steps: `floor(3k/len)`.
    pub fn of_step(k: usize, len: usize) -> Stage {
        let third = (3 * k) / len.max(1);
        Stage::ALL[third.min(2)]
    }
}

/// One contiguous run of equal labels in a label sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fragment {
    /// The label of the run (may be [`UNLABELLED`]).
    pub label: i32,
    /// First frame of the run.
    pub start: usize,
    /// One past the last frame of the run.
    pub end: usize,
}

impl Fragment {
    /// Number of steps in the fragment.
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// Whether the fragment has no steps (never true for fragments from [`fragments`]).
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// Splits a label sequence into its contiguous runs, in order.
pub fn fragments(labels: &[i32]) -> Vec<Fragment> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=labels.len() {
        if i == labels.len() || labels[i] != labels[start] {
            out.push(Fragment {
                label: labels[start],
                start,
                end: i,
            });
            start = i;
        }
    }
    out
}

/// Computes the stage of every step from a label sequence: each contiguous fragment of one label
/// is cut into thirds (start, middle, end); unlabelled steps have no stage.
pub fn compute_stages(labels: &[i32]) -> Vec<Option<Stage>> {
    let mut out = Vec::with_capacity(labels.len());
    for f in fragments(labels) {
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

/// The user's verdict on a whole demonstration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// The demonstration achieved the task.
    Success,
    /// It did not (kept: failed demos teach the Detect Model what failure looks like).
    Failure,
}

impl Verdict {
    /// The name stored in `meta/episodes.parquet`.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Success => "success",
            Verdict::Failure => "failure",
        }
    }

    /// Parses a stored name.
    pub fn from_name(s: &str) -> Option<Verdict> {
        match s {
            "success" => Some(Verdict::Success),
            "failure" => Some(Verdict::Failure),
            _ => None,
        }
    }
}

/// The supervisor's record of one executed action: which frames it spans and whether it worked.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActionOutcome {
    /// The action label name (one of `meta/info.json` `action_labels`).
    pub action: String,
    /// First frame of the action.
    pub start: usize,
    /// One past its last frame.
    pub end: usize,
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
    pub verdict: Option<Verdict>,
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
    pub fn fragments(&self) -> Vec<Fragment> {
        fragments(&self.labels)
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
            if o.start >= o.end || o.end > n {
                return Err(self.invalid(
                    path,
                    None,
                    format!(
                        "outcome of {} spans frames {}..{} outside 0..{n}",
                        o.action, o.start, o.end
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
        let s: Vec<Option<i32>> = compute_stages(&labels)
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
        let f = fragments(&[3, 3, 1, 1, 1, 3]);
        assert_eq!(f.len(), 3);
        assert_eq!((f[1].label, f[1].start, f[1].end), (1, 2, 5));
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
