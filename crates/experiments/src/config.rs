//! The settings of a reproduction: the full run (the paper's protocol), `--quick`, and a tiny
//! configuration for tests.

use std::path::{Path, PathBuf};

use planguard_learn::{ActionModelSettings, DetectModelSettings, DetectorView, FineTuneSettings};
use planguard_nn::FailedEnds;
use serde::Serialize;

use crate::error::{ExperimentError, Result};

/// Where the scenario, task and robot files are. `Default`: the repository's `assets/`
/// relative to the current directory (run from the repository root).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AssetPaths {
    /// The stationary-environmental request (SeR) scenario.
    pub ser: PathBuf,
    /// The variable-environmental request (VeR) scenario.
    pub ver: PathBuf,
    /// The randomised world the random executions (D_M) are collected in
    /// ([`ReproduceConfig::dm_random_world`]).
    pub random: PathBuf,
    /// Held-out scenes: never used to learn or to choose an option; one report row per file
    /// and approach.
    pub heldout: Vec<PathBuf>,
    /// The 4-step pick-and-place task the plans are learned for.
    pub task: PathBuf,
    /// The 8-step two-cube task of Table 3.
    pub task8: PathBuf,
    /// Beyond the paper: a longer task of our own and the scene it runs in (the 12-step
    /// three-cube task in SeR with a third cube); `None` runs none. Not part of the upstream
    /// cache key, which the plans and every other row share: it feeds only its own rows, whose
    /// keys hold its scenario file and task.
    #[serde(skip_serializing)]
    pub long_task: Option<LongTask>,
    /// The robot description.
    pub robot: PathBuf,
}

/// A task file and the scenario it runs in.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LongTask {
    /// The scenario file.
    pub scenario: PathBuf,
    /// The task file.
    pub task: PathBuf,
}

impl AssetPaths {
    /// The asset files under `root` (a repository root).
    pub fn under(root: &Path) -> Self {
        AssetPaths {
            ser: root.join("assets/scenarios/ser.toml"),
            ver: root.join("assets/scenarios/ver.toml"),
            random: root.join("assets/scenarios/random.toml"),
            heldout: [
                "layout",
                "layout_south_door",
                "layout_north_door",
                "layout_wide_room",
                "layout_long_room",
                "layout_corner_door",
                "layout_south_corner_door",
                "sizes",
                "noise",
            ]
            .iter()
            .map(|n| root.join(format!("assets/scenarios/heldout/{n}.toml")))
            .collect(),
            task: root.join("assets/tasks/pick_place.toml"),
            task8: root.join("assets/tasks/two_cubes.toml"),
            long_task: Some(LongTask {
                scenario: root.join("assets/scenarios/three_cubes.toml"),
                task: root.join("assets/tasks/three_cubes.toml"),
            }),
            robot: root.join(planguard_sim::DEFAULT_ROBOT),
        }
    }
}

impl Default for AssetPaths {
    fn default() -> Self {
        Self::under(Path::new(""))
    }
}

/// Everything `planguard reproduce` does, as data. Build with [`ReproduceConfig::full`],
/// [`ReproduceConfig::quick`] or [`ReproduceConfig::tiny`] and adjust with struct update.
///
/// Every field except `out` and `jobs` is part of the cache key: changing one recomputes what
/// depends on it (and nothing else is reused).
#[derive(Debug, Clone, Serialize)]
pub struct ReproduceConfig {
    /// Output folder: caches, results.json, report.
    #[serde(skip)]
    pub out: PathBuf,
    /// Base seed of every stage (collection, demos, learning, executions).
    pub seed: u64,
    /// Reduced counts: the report says so on every table.
    pub quick: bool,
    /// Worker threads for simulation and fine-tuning (0 = all cores). Not part of the key:
    /// results do not depend on it.
    #[serde(skip)]
    pub jobs: usize,
    /// Scenario, task and robot files.
    pub assets: AssetPaths,
    /// Random executions in D_M.
    pub random_episodes: u64,
    /// Collect D_M in the randomised world (`assets.random`) rather than in SeR. D_M is
    /// task-agnostic: a world wider than VeR keeps the pre-trained Detect Model and the Action
    /// Model from learning SeR's geometry by heart.
    pub dm_random_world: bool,
    /// Beyond the paper: ablation rows of Table 1 for the main plan's learning choices:
    /// "successful demos only" (the failed demo attempts dropped) and, when D_M is collected in
    /// the randomised world, "D_M in SeR only" (a D_M collected in SeR, everything learned
    /// again from it).
    pub learning_ablations: bool,
    /// The demo count of the paper's main plan, "Ours (5)" (Tables 1 and 3, recovery,
    /// monitoring).
    pub main_demos: usize,
    /// Table 2's demo counts (must contain `main_demos`).
    pub demo_counts: Vec<usize>,
    /// Demonstrations recorded beyond the largest demo count, held out to score fine-tuning
    /// (Figure 3).
    pub heldout_demos: usize,
    /// How many times the scripted operator redoes a failed demonstration before keeping it
    /// as a failure ([`planguard_collect::DemoConfig::redo_failed`]): the paper's users give
    /// demonstrations of the task done, and SeR's physics makes some first attempts slip.
    pub demo_redos: u32,
    /// Demo counts of the baselines ("baseline (5)", "baseline (100)").
    pub baseline_demos: Vec<usize>,
    /// Executions per table row (the paper: 50).
    pub executions: usize,
    /// Seeds per Figure 3 curve (the paper: 10).
    pub figure3_seeds: u64,
    /// Random crops per stage when fine-tuning for Figure 3.
    pub figure3_crops: usize,
    /// Action Model settings.
    pub action: ActionModelSettings,
    /// Detect Model (MAML) settings.
    pub detect: DetectModelSettings,
    /// Fine-tuning settings of the plans' Detectors.
    pub fine_tune: FineTuneSettings,
    /// Full-batch SGD steps of the baseline network trained from scratch.
    pub baseline_steps: usize,
    /// Its learning rate.
    pub baseline_lr: f64,
    /// Beyond the paper: `retry:N` recovery row (None: not run).
    pub recovery_retries: Option<u32>,
    /// Beyond the paper: online monitoring period in seconds (None: not run).
    pub monitor_period_s: Option<f64>,
    /// Beyond the paper: the feature-group ablation. Ours (`main_demos`) learned again, from
    /// a D_M and demos recorded with the other feature layout (with object perception when the
    /// main plans read proprioception only), and run on the Table 1 executions of SeR and VeR.
    pub feature_ablation: bool,
    /// Beyond the paper: the "Ours+ (`main_demos`)" rows of Table 1: the main plan's Action
    /// Model and demos with these detector fine-tuning settings (a Detect Model pre-trained
    /// again through their view), judging the same executions as Ours (None: not run). Set
    /// by [`ours_plus_settings`].
    pub ours_plus: Option<FineTuneSettings>,
    /// Beyond the paper: also learn Ours (`main_demos`) and Ours+ with conformal thresholds at
    /// this false-alarm rate ([`FineTuneSettings::alpha`]; the same weights, other thresholds),
    /// as Table 1 rows `Ours (5), alpha A` and `Ours+ (5), alpha A`, and report what the
    /// calibration achieved against alpha (None: not run). Not part of the key: it only adds
    /// rows, each cached under its own key.
    #[serde(skip)]
    pub alpha: Option<f64>,
    /// Beyond the paper (issue 13): also learn the main plan from its demos recorded again with
    /// the operators' grip force drawn from this range (N, lower and upper bound), and report
    /// its completion, detection and recovery beside the main plan's (None: not run). Not part
    /// of the key: it only adds rows, each cached under its own key (the range is in their
    /// names).
    #[serde(skip)]
    pub firm_grip: Option<[f64; 2]>,
}

/// The detector options of "Ours+" (beyond the paper), the best measured in docs/plan.md
/// ("Detector accuracy (measured)"): the no-pose view, D_M fragments in fine-tuning, half the
/// negatives' loss on failed ends, calibrated thresholds. `dm_fragments` and `calibrate` were
/// 50 each on a 200-episode D_M; they are scaled to `random_episodes` (a quarter of the
/// episodes each, at least 1) so fine-tuning does not take every failure and calibration
/// still has some.
pub fn ours_plus_settings(base: &FineTuneSettings, random_episodes: u64) -> FineTuneSettings {
    let n = ((random_episodes / 4) as usize).max(1);
    FineTuneSettings {
        view: DetectorView::NoPose,
        dm_fragments: n,
        failed_share: 0.5,
        calibrate: n,
        ..base.clone()
    }
}

impl ReproduceConfig {
    /// The paper's protocol: 50 executions per row, demo counts 1/5/10/20, baselines on 5 and
    /// 100 demos, 10 seeds per Figure 3 curve; model sizes and D_M chosen to fit 30 minutes
    /// on 2 cores (see docs/reproduce.md for the measurements).
    pub fn full(out: impl Into<PathBuf>) -> Self {
        ReproduceConfig {
            out: out.into(),
            seed: 0,
            quick: false,
            jobs: 0,
            assets: AssetPaths::default(),
            random_episodes: 120,
            dm_random_world: true,
            learning_ablations: true,
            main_demos: 5,
            demo_counts: vec![1, 5, 10, 20],
            heldout_demos: 10,
            demo_redos: 3,
            baseline_demos: vec![5, 100],
            executions: 50,
            figure3_seeds: 10,
            figure3_crops: 0,
            action: ActionModelSettings {
                hidden: 32,
                window: 30,
                stride: 10,
                epochs: 6,
                batch_size: 32,
                lr: 3e-3,
                val_fraction: 0.2,
                patience: 3,
            },
            detect: DetectModelSettings {
                window: 40,
                d_model: 32,
                heads: 4,
                layers: 2,
                ff: 64,
                iterations: 400,
                val_tasks: 20,
                val_every: 100,
                failed_ends: FailedEnds::OwnCategory,
                ..DetectModelSettings::default()
            },
            fine_tune: FineTuneSettings {
                steps: 15,
                crops: 4,
                failed_share: 0.5,
                ..FineTuneSettings::default()
            },
            baseline_steps: 50,
            baseline_lr: 0.05,
            recovery_retries: Some(2),
            monitor_period_s: Some(0.1),
            feature_ablation: true,
            ours_plus: None,
            alpha: Some(0.1),
            firm_grip: Some(planguard_collect::FIRM_GRIP_RANGE),
        }
        .with_ours_plus()
    }

    /// Sets `ours_plus` from this configuration's fine-tuning settings and D_M size.
    pub fn with_ours_plus(self) -> Self {
        let ours_plus = Some(ours_plus_settings(&self.fine_tune, self.random_episodes));
        ReproduceConfig { ours_plus, ..self }
    }

    /// The same pipeline with reduced counts (under 5 minutes on 2 cores): 10 executions per
    /// row, demo counts 1/5, baselines on 5 and 20 demos, 2 seeds per curve, small models.
    pub fn quick(out: impl Into<PathBuf>) -> Self {
        let f = Self::full(out);
        ReproduceConfig {
            quick: true,
            random_episodes: 40,
            demo_counts: vec![1, 5],
            heldout_demos: 3,
            demo_redos: 3,
            baseline_demos: vec![5, 20],
            executions: 10,
            figure3_seeds: 2,
            action: ActionModelSettings {
                hidden: 16,
                stride: 15,
                epochs: 2,
                ..f.action.clone()
            },
            detect: DetectModelSettings {
                d_model: 16,
                heads: 2,
                ff: 32,
                iterations: 60,
                val_tasks: 8,
                val_every: 30,
                ..f.detect.clone()
            },
            fine_tune: FineTuneSettings {
                steps: 10,
                crops: 2,
                ..f.fine_tune.clone()
            },
            baseline_steps: 40,
            ..f
        }
        .with_ours_plus()
    }

    /// A configuration for tests: a dozen episodes, tiny models, 2 executions per row (well
    /// under a minute in release). Marked quick.
    pub fn tiny(out: impl Into<PathBuf>, assets: AssetPaths) -> Self {
        let q = Self::quick(out);
        ReproduceConfig {
            assets,
            random_episodes: 10,
            main_demos: 2,
            demo_counts: vec![1, 2],
            heldout_demos: 1,
            demo_redos: 3,
            baseline_demos: vec![2, 3],
            executions: 2,
            figure3_seeds: 1,
            action: ActionModelSettings {
                hidden: 8,
                stride: 30,
                epochs: 1,
                ..q.action.clone()
            },
            detect: DetectModelSettings {
                window: 12,
                d_model: 8,
                heads: 2,
                layers: 1,
                ff: 16,
                iterations: 4,
                val_tasks: 4,
                val_every: 2,
                ..q.detect.clone()
            },
            fine_tune: FineTuneSettings {
                steps: 2,
                crops: 1,
                ..q.fine_tune.clone()
            },
            baseline_steps: 3,
            recovery_retries: Some(1),
            monitor_period_s: Some(0.5),
            ..q
        }
        .with_ours_plus()
    }

    /// Demos recorded for the plans: the largest demo count plus the held-out ones.
    pub fn plan_demo_pool(&self) -> usize {
        self.demo_counts.iter().copied().max().unwrap_or(0)
    }

    /// Checks the settings before anything runs.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, problem: &str| {
            Err(ExperimentError::Config {
                field,
                problem: problem.to_string(),
            })
        };
        if self.random_episodes == 0 {
            return bad("random_episodes", "must be at least 1");
        }
        if self.executions == 0 {
            return bad("executions", "must be at least 1");
        }
        if self.demo_counts.is_empty() || self.demo_counts.contains(&0) {
            return bad("demo_counts", "must be non-empty and >= 1");
        }
        if !self.demo_counts.contains(&self.main_demos) {
            return bad("demo_counts", "must contain main_demos");
        }
        if self.baseline_demos.contains(&0) {
            return bad("baseline_demos", "must be >= 1");
        }
        if self.heldout_demos == 0 {
            return bad("heldout_demos", "must be at least 1");
        }
        if let Some(p) = self.monitor_period_s {
            if !(p.is_finite() && p > 0.0) {
                return bad("monitor_period_s", "must be finite and > 0");
            }
        }
        if !(self.baseline_lr.is_finite() && self.baseline_lr > 0.0) {
            return bad("baseline_lr", "must be finite and > 0");
        }
        Ok(())
    }
}
