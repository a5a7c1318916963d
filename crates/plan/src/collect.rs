//! Random robot executions: the paper's D_M ("trajectory data collected from robot randomness
//! execution", section 3.1), labelled per step with the active action by the supervisor.
//!
//! The robot runs the task's scripted skills with randomly perturbed parameters (base goal,
//! speeds, grasp offset and height, grip force, lift and approach heights, timing), so that every
//! action both succeeds and fails in quantity. Failures come from the physics the perturbations
//! provoke (a slipping cube, a missed grasp, a base parked off its work pose), never from a coin
//! flip, and the supervisor records each action's outcome and reason.
//!
//! This module also holds the conversion every later stage reuses: a simulator
//! [`EpisodeRecord`] becomes a dataset [`Episode`] ([`record_to_episode`]) in a dataset described
//! by [`dataset_info`].

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};

use planguard_data::{
    ActionOutcome as DataOutcome, DataError, Dataset, DatasetInfo, DatasetWriter, Episode,
    EpisodeBuilder, EpisodeKind, EpisodeMeta, Verdict, UNLABELLED,
};
use planguard_sim::{
    derive_seed, episode_seed, run_episode, ActionController, ActionKind, ActionTargets,
    ControllerFactory, EpisodeConfig, EpisodeDraw, EpisodeRecord, FeatureLayout, Rng, RobotCommand,
    RobotModel, Scenario, ScriptedController, SimError, SkillParams, Task,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The robot name written to `meta/info.json` (datasets of different robots never mix).
pub const ROBOT_NAME: &str = "fetch";

/// Everything that can go wrong while collecting random executions or demonstrations. Every
/// variant names the file or the argument and what is wrong, so the CLI prints it as is.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// The simulator refused an input (scenario, task, robot file) or the physics failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The dataset could not be written or read (or `--out` holds a different dataset).
    #[error(transparent)]
    Data(#[from] DataError),
    /// A `--shard` value is not `i/n` with `0 <= i < n`.
    #[error("invalid shard `{spec}`: {problem} (expected i/n with 0 <= i < n, e.g. 0/4)")]
    InvalidShard {
        /// The text given.
        spec: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A numeric setting is out of range (negative perturbation, zero episodes, ...).
    #[error("invalid {what}: {problem}")]
    InvalidArgument {
        /// The setting.
        what: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A record does not match the dataset description (state width, command width).
    #[error(
        "episode {episode}: {what} has {found} values per step but the dataset expects {expected}"
    )]
    Shape {
        /// The episode index.
        episode: u64,
        /// `state` or `command`.
        what: String,
        /// The dataset's width.
        expected: usize,
        /// The record's width.
        found: usize,
    },
    /// `--out` holds episodes of another collection (other seed, perturbation, task, ...):
    /// resuming into it would mix two collections.
    #[error("{path} holds another collection: its {field} is {found}, this run's is {expected} (use another --out)")]
    OtherCollection {
        /// The dataset folder.
        path: PathBuf,
        /// The setting that differs.
        field: String,
        /// This run's value.
        expected: String,
        /// The dataset's value.
        found: String,
    },
    /// The worker pool could not be started.
    #[error("cannot start {jobs} worker threads: {message}")]
    Pool {
        /// Threads asked for.
        jobs: usize,
        /// The OS or rayon message.
        message: String,
    },
}

/// Result alias of the collectors.
pub type Result<T> = std::result::Result<T, CollectError>;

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
                start: a.start_step,
                end: a.end_step,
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
            Verdict::Failure
        } else {
            Verdict::Success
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

/// One of `count` disjoint parts of a collection (`--shard index/count`): global episode `i`
/// belongs to shard `i % count`. Interleaving keeps each shard's episodes the same when the
/// total grows, so shards can be resumed with a larger `--episodes` and merged without overlap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, `0 <= index < count`.
    pub index: u64,
    /// Number of shards.
    pub count: u64,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { index: 0, count: 1 }
    }
}

impl Shard {
    /// Whether global episode `i` belongs to this shard.
    pub fn contains(&self, i: u64) -> bool {
        i % self.count == self.index
    }

    /// This shard's episode indices among `0..episodes`, in order.
    pub fn indices(&self, episodes: u64) -> Vec<u64> {
        (0..episodes).filter(|i| self.contains(*i)).collect()
    }
}

impl FromStr for Shard {
    type Err = CollectError;

    fn from_str(s: &str) -> Result<Shard> {
        let bad = |problem: &str| CollectError::InvalidShard {
            spec: s.to_string(),
            problem: problem.to_string(),
        };
        let (a, b) = s.split_once('/').ok_or_else(|| bad("no `/`"))?;
        let index: u64 = a
            .trim()
            .parse()
            .map_err(|_| bad("i is not a whole number"))?;
        let count: u64 = b
            .trim()
            .parse()
            .map_err(|_| bad("n is not a whole number"))?;
        if count == 0 {
            return Err(bad("n must be at least 1"));
        }
        if index >= count {
            return Err(bad("i must be smaller than n"));
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What the random executions do after a failed action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AfterFailure {
    /// Go on with the next action from the broken state (the default: later actions then also
    /// fail in the ways a plan executor must catch, e.g. a transport with an empty gripper).
    #[default]
    Continue,
    /// End the episode at the first failed action.
    Stop,
}

/// How strongly the skill parameters are perturbed: `scale` times a per-action-kind factor
/// (in [`ActionKind::ALL`] order), so that each action fails at a useful rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// Global scale (`--perturb`); 0 = nominal skills.
    pub scale: f64,
    /// Factor per action kind (move, pick, transport, place).
    pub per_kind: [f64; 4],
}

/// The default global perturbation scale of `planguard collect` (tuned, see docs/collect.md).
pub const DEFAULT_PERTURB: f64 = 1.0;

/// Default per-kind factors (tuned so each action fails 15-40% of the time in D_M).
pub const DEFAULT_PER_KIND: [f64; 4] = [0.7, 0.8, 0.7, 0.3];

impl Default for Perturbation {
    fn default() -> Self {
        Perturbation {
            scale: DEFAULT_PERTURB,
            per_kind: DEFAULT_PER_KIND,
        }
    }
}

impl Perturbation {
    /// The effective scale for an action kind.
    pub fn scale_for(&self, kind: ActionKind) -> f64 {
        let i = label_of(kind).max(0) as usize;
        self.scale * self.per_kind.get(i).copied().unwrap_or(1.0)
    }

    fn check(&self) -> Result<()> {
        if !(self.scale.is_finite() && self.scale >= 0.0)
            || self.per_kind.iter().any(|v| !(v.is_finite() && *v >= 0.0))
        {
            return Err(CollectError::InvalidArgument {
                what: "perturbation".into(),
                problem: format!(
                    "scale {} and factors {:?} must be finite numbers >= 0",
                    self.scale, self.per_kind
                ),
            });
        }
        Ok(())
    }
}

/// The random-execution skills: scripted controllers with parameters perturbed per action from
/// a stream seeded by the episode seed: [`SkillParams::perturbed`] (including the base goal
/// offset, which the scripted skill applies itself while the supervisor judges the nominal
/// goal) plus timing (close and release waits) and the approach height. The grip force is drawn
/// once per episode (by the first action that grips) and kept by the later actions.
pub struct RandomExecutionFactory {
    model: RobotModel,
    nominal: SkillParams,
    perturb: Perturbation,
    rng: Rng,
    dt: f64,
    grip_force: Option<f64>,
}

impl RandomExecutionFactory {
    /// The factory of the episode with seed `seed` (its perturbations depend on nothing else).
    pub fn new(
        model: RobotModel,
        nominal: SkillParams,
        perturb: Perturbation,
        seed: u64,
        dt: f64,
    ) -> Self {
        RandomExecutionFactory {
            model,
            nominal,
            perturb,
            rng: Rng::new(derive_seed(seed, "random-execution")),
            dt,
            grip_force: None,
        }
    }
}

impl ControllerFactory for RandomExecutionFactory {
    fn make(
        &mut self,
        _index: usize,
        targets: &ActionTargets,
        draw: &EpisodeDraw,
    ) -> Box<dyn ActionController> {
        let s = self.perturb.scale_for(targets.kind);
        let mut p = self.nominal.perturbed(&mut self.rng, s);
        let mut g = |sd: f64| s * sd * self.rng.normal();
        p.approach_height = (p.approach_height * (1.0 + g(0.25))).clamp(0.04, 0.25);
        p.close_time = (p.close_time * g(0.3).exp()).clamp(0.2, 2.5);
        p.release_time = (p.release_time * g(0.3).exp()).clamp(0.1, 2.5);
        // The gripper's force setting is one per episode: the first action that grips chooses
        // it, later ones (transport, place) keep squeezing with the same force.
        if matches!(
            targets.kind,
            ActionKind::Pick | ActionKind::Transport | ActionKind::Place
        ) {
            p.grip_force = *self.grip_force.get_or_insert(p.grip_force);
        }
        Box::new(ScriptedController::new(
            targets.kind,
            p,
            self.model.clone(),
            draw.clone(),
            self.dt,
        ))
    }
}

/// Settings of a collection run (use `Default` and struct update syntax).
#[derive(Debug, Clone, PartialEq)]
pub struct CollectConfig {
    /// Total episodes of the (unsharded) collection: episode indices `0..episodes`.
    pub episodes: u64,
    /// Base seed: episode `i` uses `episode_seed(seed, i)`.
    pub seed: u64,
    /// The part of the collection to produce.
    pub shard: Shard,
    /// Perturbation of the skills.
    pub perturb: Perturbation,
    /// What happens after a failed action.
    pub after_failure: AfterFailure,
    /// World, skill and supervisor settings (`perturb_scale` and `stop_on_failure` are set from
    /// the fields above).
    pub episode: EpisodeConfig,
    /// Worker threads (0 = all cores).
    pub jobs: usize,
    /// Scenario file, recorded in each episode's `extra`.
    pub scenario_file: Option<PathBuf>,
    /// Task file, recorded in each episode's `extra`.
    pub task_file: Option<PathBuf>,
}

impl Default for CollectConfig {
    fn default() -> Self {
        CollectConfig {
            episodes: 300,
            seed: 0,
            shard: Shard::default(),
            perturb: Perturbation::default(),
            after_failure: AfterFailure::Continue,
            episode: EpisodeConfig::default(),
            jobs: 0,
            scenario_file: None,
            task_file: None,
        }
    }
}

/// Per-action counts of a dataset's supervisor outcomes.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActionCounts {
    /// The action label.
    pub action: String,
    /// Executions.
    pub attempts: u64,
    /// Failed executions.
    pub failures: u64,
    /// Failures by reason (sorted by reason).
    pub reasons: std::collections::BTreeMap<String, u64>,
}

impl ActionCounts {
    /// Failure rate in [0, 1] (0 for no attempts).
    pub fn failure_rate(&self) -> f64 {
        if self.attempts == 0 {
            0.0
        } else {
            self.failures as f64 / self.attempts as f64
        }
    }
}

/// What a collection did, and the outcome counts of the whole dataset afterwards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectReport {
    /// The dataset folder.
    pub out: PathBuf,
    /// Episodes simulated and written by this run.
    pub written: u64,
    /// Episodes of this shard that were already present (resume).
    pub skipped: u64,
    /// Episodes simulated but not written (impossible scenes with no step).
    pub not_written: Vec<NotWritten>,
    /// Episodes in the dataset now.
    pub episodes: u64,
    /// Frames in the dataset now.
    pub frames: u64,
    /// Simulated seconds of the episodes written by this run.
    pub sim_seconds: f64,
    /// Per action label, over the whole dataset.
    pub actions: Vec<ActionCounts>,
    /// Demos with a success verdict (demo datasets; 0 otherwise).
    pub successful_demos: u64,
}

/// Per-action outcome counts of the episodes of a dataset (from `meta/episodes.parquet`).
pub fn outcome_counts(dataset: &Dataset) -> Vec<ActionCounts> {
    let mut out: Vec<ActionCounts> = dataset
        .info()
        .action_labels
        .iter()
        .map(|l| ActionCounts {
            action: l.clone(),
            ..Default::default()
        })
        .collect();
    for m in dataset.episodes() {
        for o in &m.outcomes {
            if let Some(c) = out.iter_mut().find(|c| c.action == o.action) {
                c.attempts += 1;
                if !o.success {
                    c.failures += 1;
                    let r = o.reason.clone().unwrap_or_else(|| "unknown".into());
                    *c.reasons.entry(r).or_insert(0) += 1;
                }
            }
        }
    }
    out
}

/// An episode that was simulated but not written: the scene made the task impossible before the
/// first step (the sim marks it invalid, e.g. a cube out of the arm's reach), so there is no step
/// to record. Rerunning simulates it again (instantly) and skips it again.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NotWritten {
    /// The episode index.
    pub episode: u64,
    /// Why (the sim's message).
    pub reason: String,
}

/// What `make` returns for one index: the episode and its simulated seconds, or why none.
pub(crate) type Made = std::result::Result<(Episode, f64), NotWritten>;

/// Runs `make(i)` for every index in parallel on a pool of `jobs` threads and writes the
/// episodes it makes (in the order given: a demo's failed attempts before the attempt kept) as
/// soon as they are made; `progress` is called with the count of indices done.
/// Returns the simulated seconds of the episodes written and the ones not written.
pub(crate) fn run_parallel(
    writer: &DatasetWriter,
    indices: &[u64],
    jobs: usize,
    progress: &(dyn Fn(u64) + Sync),
    make: &(dyn Fn(u64) -> Result<Vec<Made>> + Sync),
) -> Result<(f64, Vec<NotWritten>)> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| CollectError::Pool {
            jobs,
            message: e.to_string(),
        })?;
    let done = AtomicU64::new(0);
    let sim_ms = AtomicU64::new(0);
    let skipped = std::sync::Mutex::new(Vec::new());
    pool.install(|| {
        indices.par_iter().with_max_len(1).try_for_each(|&i| {
            for made in make(i)? {
                match made {
                    Ok((ep, sim)) => {
                        writer.write_episode(&ep)?;
                        sim_ms.fetch_add((sim * 1000.0).round() as u64, Ordering::Relaxed);
                    }
                    Err(nw) => skipped.lock().unwrap_or_else(|p| p.into_inner()).push(nw),
                }
            }
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            progress(n);
            Ok::<(), CollectError>(())
        })
    })?;
    let mut skipped = skipped.into_inner().unwrap_or_else(|p| p.into_inner());
    skipped.sort_by_key(|n| n.episode);
    Ok((sim_ms.load(Ordering::Relaxed) as f64 / 1000.0, skipped))
}

/// The episode of a record, or why it cannot be one (no step recorded).
pub(crate) fn made(
    rec: &EpisodeRecord,
    index: u64,
    convert: impl FnOnce() -> Result<Episode>,
) -> Result<Made> {
    if rec.states.is_empty() {
        return Ok(Err(NotWritten {
            episode: index,
            reason: rec
                .invalid
                .clone()
                .unwrap_or_else(|| "no step was recorded".into()),
        }));
    }
    Ok(Ok((convert()?, rec.sim_seconds)))
}

/// Refuses to resume into a dataset whose episodes were made with other settings: `settings` are
/// `(field, value)` pairs compared with the first episode's `extra` (and `task`, `scenario`).
pub(crate) fn check_same_collection(
    out: &Path,
    writer: &DatasetWriter,
    task: &str,
    scenario: &str,
    settings: &[(&str, serde_json::Value)],
) -> Result<()> {
    let Some(&first) = writer.existing_indices().first() else {
        return Ok(());
    };
    let ds = Dataset::open(out)?;
    let Some(m) = ds.episode_meta(first) else {
        return Ok(());
    };
    let differ = |field: &str, expected: String, found: String| CollectError::OtherCollection {
        path: out.to_path_buf(),
        field: field.to_string(),
        expected,
        found,
    };
    if m.task != task {
        return Err(differ("task", task.into(), m.task.clone()));
    }
    if m.scenario != scenario {
        return Err(differ("scenario", scenario.into(), m.scenario.clone()));
    }
    for (field, value) in settings {
        let found = m
            .extra
            .get(*field)
            .cloned()
            .unwrap_or(serde_json::Value::Null);
        if &found != value {
            return Err(differ(field, value.to_string(), found.to_string()));
        }
    }
    Ok(())
}

pub(crate) fn check_count(what: &str, n: u64) -> Result<()> {
    if n == 0 {
        return Err(CollectError::InvalidArgument {
            what: what.into(),
            problem: "must be at least 1".into(),
        });
    }
    Ok(())
}

pub(crate) fn file_extra(
    extra: &mut serde_json::Map<String, serde_json::Value>,
    scenario: &Option<PathBuf>,
    task: &Option<PathBuf>,
) {
    if let Some(p) = scenario {
        extra.insert(
            "scenario_file".into(),
            serde_json::json!(p.display().to_string()),
        );
    }
    if let Some(p) = task {
        extra.insert(
            "task_file".into(),
            serde_json::json!(p.display().to_string()),
        );
    }
}

/// Simulates and converts random episode `i` of a collection.
fn random_episode(
    model: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    info: &DatasetInfo,
    cfg: &CollectConfig,
    ecfg: &EpisodeConfig,
    i: u64,
) -> Result<Made> {
    let seed = episode_seed(cfg.seed, i as usize);
    let mut factory = RandomExecutionFactory::new(
        model.clone(),
        ecfg.skills.clone(),
        cfg.perturb.clone(),
        seed,
        ecfg.world.control_dt(),
    );
    let rec = run_episode(model, scenario, task, seed, ecfg, &mut factory, None)?;
    made(&rec, i, || {
        let mut extra = serde_json::Map::new();
        extra.insert("collector".into(), serde_json::json!("random"));
        extra.insert("base_seed".into(), serde_json::json!(cfg.seed));
        extra.insert("perturbation".into(), serde_json::json!(cfg.perturb));
        extra.insert("after_failure".into(), serde_json::json!(cfg.after_failure));
        file_extra(&mut extra, &cfg.scenario_file, &cfg.task_file);
        record_to_episode(
            &rec,
            task,
            info,
            RecordSource {
                episode_index: i,
                kind: EpisodeKind::Random,
                scenario: scenario.name.clone(),
                extra,
            },
        )
    })
}

/// Collects the random executions of `cfg.shard` among episodes `0..cfg.episodes` into the
/// dataset at `out` (created, or resumed: episodes already there are skipped). Episode `i`
/// depends only on `(cfg.seed, i)` and the settings, never on the total, the shard or the
/// thread count. `progress(done, todo)` is called after every episode written.
pub fn collect(
    model: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    out: &Path,
    cfg: &CollectConfig,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<CollectReport> {
    check_count("--episodes", cfg.episodes)?;
    cfg.perturb.check()?;
    task.validate(scenario)?;
    let mut ecfg = cfg.episode.clone();
    ecfg.record_steps = true;
    ecfg.perturb_scale = 0.0;
    ecfg.stop_on_failure = cfg.after_failure == AfterFailure::Stop;
    let layout = FeatureLayout::new(ecfg.world.object_perception);
    let info = dataset_info(&layout, ecfg.world.control_hz, false);
    let writer = DatasetWriter::open_or_create(out, info.clone())?;
    check_same_collection(
        out,
        &writer,
        &task.name,
        &scenario.name,
        &[
            ("collector", serde_json::json!("random")),
            ("base_seed", serde_json::json!(cfg.seed)),
            ("perturbation", serde_json::json!(cfg.perturb)),
            ("after_failure", serde_json::json!(cfg.after_failure)),
        ],
    )?;
    let mine = cfg.shard.indices(cfg.episodes);
    let todo: Vec<u64> = mine
        .iter()
        .copied()
        .filter(|i| !writer.contains(*i))
        .collect();
    let total = todo.len() as u64;
    let (sim, not_written) =
        run_parallel(&writer, &todo, cfg.jobs, &|n| progress(n, total), &|i| {
            random_episode(model, scenario, task, &info, cfg, &ecfg, i).map(|m| vec![m])
        })?;
    writer.finish()?;
    report(out, total, mine.len() as u64 - total, sim, not_written)
}

pub(crate) fn report(
    out: &Path,
    simulated: u64,
    skipped: u64,
    sim: f64,
    not_written: Vec<NotWritten>,
) -> Result<CollectReport> {
    let ds = Dataset::open(out)?;
    let successful_demos = ds
        .episodes()
        .iter()
        .filter(|m| m.kind == EpisodeKind::Demo && m.verdict == Some(Verdict::Success))
        .count() as u64;
    Ok(CollectReport {
        out: out.to_path_buf(),
        written: simulated - not_written.len() as u64,
        skipped,
        not_written,
        episodes: ds.len() as u64,
        frames: ds.total_frames(),
        sim_seconds: sim,
        actions: outcome_counts(&ds),
        successful_demos,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_parsing_and_membership() {
        let s: Shard = "1/3".parse().unwrap();
        assert_eq!(s.indices(8), vec![1, 4, 7]);
        assert_eq!(s.to_string(), "1/3");
        for bad in ["3/3", "1", "a/2", "0/0", "-1/2", ""] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains("invalid shard"), "{bad}: {e}");
        }
        // The shards of a collection partition it.
        let n = 3;
        let mut all: Vec<u64> = (0..n)
            .flat_map(|i| Shard { index: i, count: n }.indices(10))
            .collect();
        all.sort();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn labels_follow_the_paper_order() {
        assert_eq!(label_of(ActionKind::Move), 0);
        assert_eq!(label_of(ActionKind::Place), 3);
        let info = dataset_info(&FeatureLayout::new(false), 50.0, false);
        assert_eq!(info.action_labels, ["move", "pick", "transport", "place"]);
        assert_eq!(info.state_dim(), 40);
        assert_eq!(info.command_dim(), RobotCommand::NAMES.len());
        assert!(info.check(Path::new("x")).is_ok());
    }

    #[test]
    fn negative_perturbation_is_refused() {
        let p = Perturbation {
            scale: -1.0,
            ..Default::default()
        };
        assert!(p.check().unwrap_err().to_string().contains("perturbation"));
        let p = Perturbation {
            per_kind: [1.0, f64::NAN, 1.0, 1.0],
            ..Default::default()
        };
        assert!(p.check().is_err());
    }
}
