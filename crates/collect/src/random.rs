//! Random robot executions: the paper's D_M ("trajectory data collected from robot randomness
//! execution", section 3.1), labelled per step with the active action by the supervisor.
//!
//! The robot runs the task's scripted skills with randomly perturbed parameters (base goal,
//! speeds, grasp offset and height, grip force, lift and approach heights, timing), so that every
//! action both succeeds and fails in quantity. Failures come from the physics the perturbations
//! provoke (a slipping cube, a missed grasp, a base parked off its work pose), never from a coin
//! flip, and the supervisor records each action's outcome and reason.

use crate::batch::{
    check_count, check_same_collection, file_extra, made, report, run_parallel, CollectReport, Made,
};
use crate::episode::{dataset_info, label_of, record_to_episode, RecordSource};
use crate::error::{CollectError, Result};

use std::path::{Path, PathBuf};
use std::str::FromStr;

use planguard_data::{DatasetInfo, DatasetWriter, EpisodeKind};
use planguard_sim::{
    derive_seed, episode_seed, run_episode, ActionController, ActionKind, ActionTargets,
    ControllerFactory, EpisodeConfig, EpisodeDraw, FeatureLayout, Rng, RobotModel, Scenario,
    ScriptedController, SkillParams, Task,
};
use serde::{Deserialize, Serialize};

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

#[cfg(test)]
mod tests {
    use super::*;
    use planguard_sim::RobotCommand;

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
