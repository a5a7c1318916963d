//! Learning input: per action label, the demonstration fragments of that action.

use super::error::{ControllersError, Result};
use planguard_data::{Dataset, DatasetInfo, Episode, UNLABELLED};
use planguard_sim::{
    ActionTargets, EpisodeDraw, EpisodeRecord, RobotCommand, RobotModel, SkillParams, Task,
};
use std::collections::BTreeMap;
use std::path::Path;

/// One action fragment of a demonstration: the state rows of the steps labelled with that
/// action, plus where the action was aimed in that demo (so that object-relative targets can
/// be learned) and the map (for the doorway waypoints).
#[derive(Debug, Clone, PartialEq)]
pub struct ActionFragment {
    /// The action label (`move`, `pick`, ...).
    pub label: String,
    /// Where it came from (dataset folder, episode, steps), for error messages.
    pub source: String,
    /// Column names of `rows`: the state features (the dataset's `state_names`, the record's
    /// `feature_names`), then the command names if the demo recorded its commands (the
    /// teleoperator's remote: gripper close and grip force are learned from them).
    pub names: Vec<String>,
    /// Time of each row (s; any offset).
    pub times: Vec<f64>,
    /// One row per step: the state vector, then the command vector.
    pub rows: Vec<Vec<f64>>,
    /// The action's targets in that demo (planned object poses, base goal).
    pub targets: ActionTargets,
    /// The demo's map.
    pub draw: EpisodeDraw,
}

impl ActionFragment {
    /// Index of feature `name`, or an error naming the fragment.
    pub fn column(&self, name: &str) -> Result<usize> {
        self.names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| ControllersError::UnknownFeature {
                name: name.to_string(),
                source_name: self.source.clone(),
                available: self.names.len(),
                sample: self
                    .names
                    .iter()
                    .take(6)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Indices of several features.
    pub fn columns<S: AsRef<str>>(&self, names: &[S]) -> Result<Vec<usize>> {
        names.iter().map(|n| self.column(n.as_ref())).collect()
    }

    /// Checks the shape (rows as wide as `names`, one time per row, at least `min_rows` rows,
    /// increasing time) and that the `used` columns are finite.
    pub fn check(&self, used: &[usize], min_rows: usize) -> Result<()> {
        let bad = |problem: String| ControllersError::BadFragment {
            source_name: self.source.clone(),
            problem,
        };
        if self.rows.len() != self.times.len() {
            return Err(bad(format!(
                "{} rows but {} times",
                self.rows.len(),
                self.times.len()
            )));
        }
        if self.rows.len() < min_rows {
            return Err(bad(format!(
                "{} steps, at least {min_rows} needed",
                self.rows.len()
            )));
        }
        for (i, r) in self.rows.iter().enumerate() {
            if r.len() != self.names.len() {
                return Err(bad(format!(
                    "row {i} has {} values for {} feature names",
                    r.len(),
                    self.names.len()
                )));
            }
            for &c in used {
                if !r[c].is_finite() {
                    return Err(ControllersError::NonFinite {
                        source_name: self.source.clone(),
                        row: i,
                        column: self.names[c].clone(),
                        value: r[c],
                    });
                }
            }
        }
        for (i, w) in self.times.windows(2).enumerate() {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return Err(bad(format!(
                    "time not increasing at row {}: {} then {}",
                    i + 1,
                    w[0],
                    w[1]
                )));
            }
        }
        Ok(())
    }
}

/// Fragments grouped by action label (sorted by label, so iteration order is fixed).
pub type FragmentSet = BTreeMap<String, Vec<ActionFragment>>;

/// Which per-step labels cut a dataset episode into fragments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelSource {
    /// The hidden ground truth `truth.action_label` (demos recorded by the teleoperator).
    Truth,
    /// The visible `action_label` column (e.g. after segmentation by the Action Model).
    Visible,
}

/// Fragments of simulator episode records (e.g. scripted-skill runs), one per action that ran;
/// with `only_successful`, actions the supervisor judged failed are left out (a user would not
/// teach with a failed demo).
pub fn fragments_from_records(records: &[EpisodeRecord], only_successful: bool) -> FragmentSet {
    let mut out = FragmentSet::new();
    for r in records {
        for a in &r.actions {
            if (only_successful && !a.success) || a.end_step <= a.start_step {
                continue;
            }
            let range = a.start_step..a.end_step.min(r.states.len()).min(r.commands.len());
            let mut names = r.feature_names.clone();
            names.extend(RobotCommand::NAMES.iter().map(|n| n.to_string()));
            let rows = range
                .clone()
                .map(|k| {
                    let mut row = r.states[k].clone();
                    row.extend_from_slice(&r.commands[k]);
                    row
                })
                .collect();
            out.entry(a.kind.label().to_string())
                .or_default()
                .push(ActionFragment {
                    label: a.kind.label().to_string(),
                    source: format!(
                        "episode seed {} action {} (steps {}..{})",
                        r.seed, a.name, range.start, range.end
                    ),
                    names,
                    times: r.time[range].to_vec(),
                    rows,
                    targets: a.targets.clone(),
                    draw: r.draw.clone(),
                });
        }
    }
    out
}

/// Fragments shorter than this many steps are dropped from segmented labels (a segmentation
/// may leave a few stray steps of another label inside an action).
const MIN_SEGMENT_STEPS: usize = 10;

/// Fragments of dataset episodes cut by `labels` (truth or visible). Each fragment is matched
/// to the task action of the same kind in order of appearance (the k-th `pick` fragment is the
/// task's k-th pick), whose targets are computed from the episode's recorded map
/// (`scenario_draw`). `info` is the dataset's (its state, command and action-label names);
/// `source` names it. With `only_successful` a fragment whose action failed is left out, by the
/// one rule every learner uses ([`Episode::fragment_succeeded`]: the supervisor's outcome of
/// that action overlapping the fragment most, else the demo's verdict). The paper's
/// demonstrations are labelled success or failure, and a failed place is no example of placing.
/// Without it every fragment is kept, failed actions included.
pub fn fragments_from_episodes(
    episodes: &[Episode],
    info: &DatasetInfo,
    labels: LabelSource,
    task: &Task,
    model: &RobotModel,
    source: &str,
    only_successful: bool,
) -> Result<FragmentSet> {
    let (state_names, command_names, label_names) =
        (&info.state_names, &info.command_names, &info.action_labels);
    let mut out = FragmentSet::new();
    let params = SkillParams::default();
    let mut names = state_names.to_vec();
    names.extend(command_names.iter().cloned());
    for ep in episodes {
        let name = format!("{source}: episode {}", ep.meta.episode_index);
        let lab: &[i32] = match labels {
            LabelSource::Truth => {
                ep.truth_labels
                    .as_deref()
                    .ok_or_else(|| ControllersError::LabelMismatch {
                        source_name: name.clone(),
                        problem: "no truth.action_label column (use the visible labels)".into(),
                    })?
            }
            LabelSource::Visible => &ep.labels,
        };
        let draw = recorded_draw(ep).map_err(|problem| ControllersError::LabelMismatch {
            source_name: name.clone(),
            problem: format!("{problem}: the targets are unknown"),
        })?;
        let mut seen: BTreeMap<String, usize> = BTreeMap::new();
        for f in planguard_data::label_runs(lab) {
            if f.label == UNLABELLED {
                continue;
            }
            if labels == LabelSource::Visible && f.len() < MIN_SEGMENT_STEPS {
                continue;
            }
            let label = usize::try_from(f.label)
                .ok()
                .and_then(|i| label_names.get(i))
                .ok_or_else(|| ControllersError::LabelMismatch {
                    source_name: name.clone(),
                    problem: format!("label index {} is not in the label set", f.label),
                })?
                .clone();
            let k = seen.entry(label.clone()).or_insert(0);
            let index = task
                .actions
                .iter()
                .enumerate()
                .filter(|(_, a)| a.kind.label() == label)
                .map(|(i, _)| i)
                .nth(*k)
                .ok_or_else(|| ControllersError::LabelMismatch {
                    source_name: name.clone(),
                    problem: format!(
                        "fragment {} of `{label}` (steps {}..{}) but task `{}` has only {} such action(s)",
                        *k + 1,
                        f.start(),
                        f.end(),
                        task.name,
                        *k
                    ),
                })?;
            *k += 1;
            let failed = !ep.fragment_succeeded(&label, f.span);
            if only_successful && failed {
                continue;
            }
            let targets = ActionTargets::compute(task, index, &draw, model, &params);
            let rows = (f.start()..f.end())
                .map(|t| {
                    let cmd: &[f32] = if ep.command_dim > 0 {
                        ep.command(t)
                    } else {
                        &[]
                    };
                    ep.state(t)
                        .iter()
                        .chain(cmd)
                        .map(|&v| f64::from(v))
                        .collect()
                })
                .collect();
            let times = ep.timestamps[f.start()..f.end()]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            out.entry(label.clone()).or_default().push(ActionFragment {
                label,
                source: format!("{name} steps {}..{}", f.start(), f.end()),
                names: names.clone(),
                times,
                rows,
                targets,
                draw: draw.clone(),
            });
        }
    }
    Ok(out)
}

/// The map an episode was recorded in (its `scenario_draw`), or what is wrong with it. Public
/// because the learning pipeline reads the goals of a demo from the same map.
pub fn recorded_draw(ep: &Episode) -> std::result::Result<EpisodeDraw, String> {
    if ep.meta.scenario_draw.is_null() {
        return Err("no scenario_draw in the episode metadata".into());
    }
    serde_json::from_value(ep.meta.scenario_draw.clone())
        .map_err(|e| format!("scenario_draw is not a map of this simulator: {e}"))
}

/// [`fragments_from_episodes`] for the first `max_episodes` (all if `None`) episodes of the
/// dataset folder `dir`; asking for none, or for more than the dataset has, is an error
/// ([`ControllersError::EpisodesUsed`]) rather than quietly fitting on what there is.
pub fn fragments_from_dataset(
    dir: &Path,
    labels: LabelSource,
    task: &Task,
    model: &RobotModel,
    max_episodes: Option<usize>,
    only_successful: bool,
) -> Result<FragmentSet> {
    let ds = Dataset::open(dir)?;
    let n = max_episodes.unwrap_or(ds.len());
    if n == 0 || n > ds.len() {
        return Err(ControllersError::EpisodesUsed {
            path: dir.to_path_buf(),
            asked: n,
            available: ds.len(),
        });
    }
    let mut episodes = Vec::with_capacity(n);
    for meta in ds.episodes().iter().take(n) {
        episodes.push(ds.read_episode(meta.episode_index)?);
    }
    fragments_from_episodes(
        &episodes,
        ds.info(),
        labels,
        task,
        model,
        &dir.display().to_string(),
        only_successful,
    )
}
