//! The learning pipeline (paper, Figure 1): from random executions (D_M) and a few
//! demonstrations to a [`FailureAwarePlan`].
//!
//! Stages, each cached under the cache folder (default `<out>.cache`, next to the bundle so the
//! bundle itself stays a clean, atomically replaced folder) with a key file recording the
//! settings and inputs it was made from; a rerun with the same key reuses the stage, an
//! interrupted training resumes from its last checkpoint:
//!
//! 1. `action-model`: train (or load `--action-model`) the BiLSTM Action Model on D_M;
//! 2. `segment`: label every step of the demos by the Action Model's vote (D_N), scored against
//!    `truth.action_label` where the demos have it (the truth is never used otherwise);
//! 3. `controllers`: fit one DMP controller per action kind from the segmented fragments of the
//!    successful demos (or the scripted skills, when asked, said so in plan.json);
//! 4. `detect-model`: pre-train (or load `--detect-model`) the Detect Model with MAML on the
//!    C x 3 stage categories of D_M;
//! 5. `detectors`: fine-tune one Detector per action kind of the task from D_N (positives: end
//!    stages of successful fragments of the kind; negatives: its start and middle stages, every
//!    stage of the other kinds, end stages of failed fragments);
//! 6. `bundle`: write the plan.
//!
//! The dataset -> sequence glue ([`open_dataset`], [`episode_sequence`], [`episode_labels`],
//! [`episode_fragments`], [`segment_episodes`]) is public so the CLI's `train`/`segment`
//! commands can share it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use planguard_data::{Dataset, DemoVerdict, Episode, EpisodeKind, UNLABELLED};
use planguard_nn as nn;
/// The conformal rule `--alpha` applies (re-exported: it lives in planguard-nn beside the
/// anomaly models' twin).
pub use planguard_nn::conformal_threshold;
use planguard_sim::{
    ActionKind, ActionTargets, FeatureLayout, RobotModel, SkillParams, Task, GOAL_FEATURES,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use planguard_controllers::{
    fragments_from_episodes, recorded_draw, ControllersConfig, LabelSource, LearnedControllers,
};
mod cache;
mod episodes;
mod error;
mod settings;
mod stages;
mod thresholds;
mod windows;

use cache::{canon, json, Cache};
use episodes::perception_of;
pub use episodes::{
    align_to_task, demo_groups, episode_fragments, episode_labels, episode_sequence,
    fit_interval_checker, goal_sequence, open_dataset, score_segmentation, segment_episodes,
    segment_episodes_with, select_demos, split_validation, GoalContext,
};
pub use error::{LearnError, Result};
pub use settings::{
    ActionModelSettings, ControllerChoice, DetectModelSettings, DetectorView, FineTuneSettings,
    LearnConfig, MonitorSettings, RELATIVE_POSE_FEATURES,
};
pub use thresholds::{calibrate_threshold, ConformalCalibration, CHANCE_WARNING};
use thresholds::{conformal_calibration, successful_end_windows};
use windows::{augment_window, view_all, view_norm, AugmentFeatures, KindWindows, MonitorWindows};
pub use windows::{
    detector_windows, fine_tune_detector, DetectorWindows, AUGMENT_ARM_RAD, AUGMENT_FINGER_M,
    AUGMENT_TORSO_M, PHYSICAL_REASONS,
};

use planguard_plan::{Controllers, FailureAwarePlan, IntervalChecker, PlanProvenance};

/// What the pipeline reports as it goes.
#[derive(Debug, Clone, PartialEq)]
pub enum LearnEvent {
    /// A stage starts (`cached`: it will be reused from the cache).
    Stage {
        /// Stage name.
        name: &'static str,
        /// Reused from the cache or given on the command line.
        cached: bool,
    },
    /// Progress inside a stage.
    Progress {
        /// Stage name.
        stage: &'static str,
        /// Done so far.
        pos: u64,
        /// Total.
        len: u64,
        /// Detail (loss, accuracy).
        message: String,
    },
    /// A stage's cached result is not used as it is: it was made from other inputs or settings
    /// (`reason` names what differs, e.g. `inputs.random_content`; the stage is recomputed), or
    /// it is an interrupted training that resumes (`reason` says how).
    Stale {
        /// Stage name.
        stage: &'static str,
        /// What differs from the cached result's key.
        reason: String,
    },
    /// A stage finished.
    Done {
        /// Stage name.
        stage: &'static str,
        /// Wall seconds.
        seconds: f64,
        /// One-line summary.
        summary: String,
    },
}

/// The result of [`learn`].
#[derive(Debug, Clone)]
pub struct LearnReport {
    /// The plan (also saved to `out`).
    pub plan: FailureAwarePlan,
    /// Segmentation scores of the used demos against their truth (after [`align_to_task`]), if
    /// they have truth labels.
    pub segmentation: Option<nn::SegmentationScores>,
    /// Fine-tuning curve per detector kind.
    pub curves: BTreeMap<String, nn::FineTuneCurve>,
    /// Stages reused from the cache.
    pub cached: Vec<String>,
}

/// Runs the pipeline and writes the plan to `cfg.out`.
pub fn learn(cfg: &LearnConfig, on: &mut dyn FnMut(&LearnEvent)) -> Result<LearnReport> {
    // Before any work: the bundle could not be written there (it was refused after the whole
    // training, leaving OUT.cache behind).
    planguard_plan::check_plan_out(&cfg.out)?;
    let cache = Cache {
        dir: cfg.cache_dir(),
    };

    // Inputs.
    let (rds, random) = open_dataset(&cfg.random)?;
    // D_M is labelled per step by the supervisor; demonstrations are not (the Action Model
    // segments them). Said before any training, naming the folder.
    for ep in &random {
        if let Some(t) = ep.labels.iter().position(|&l| l == UNLABELLED) {
            return Err(LearnError::Dataset {
                path: cfg.random.clone(),
                message: format!(
                    "episode {} step {t} has no action label: --random needs random executions \
                     labelled per step (`planguard collect`), not demonstrations",
                    ep.meta.episode_index
                ),
            });
        }
    }
    let (dds, mut demos) = open_dataset(&cfg.demos)?;
    // And the other way round: random executions as demos were accepted, and their
    // supervisor labels then stood in for what the Action Model should find.
    if let Some(ep) = demos.iter().find(|e| e.meta.kind == EpisodeKind::Random) {
        return Err(LearnError::Dataset {
            path: cfg.demos.clone(),
            message: format!(
                "episode {} is a random execution, not a demonstration: --demos needs demos (`planguard demo`, `planguard teleop`, or `data import --kind demo`)",
                ep.meta.episode_index
            ),
        });
    }
    let names = rds.info().action_labels.clone();
    if dds.info().action_labels != names {
        return Err(LearnError::Dataset {
            path: cfg.demos.clone(),
            message: format!(
                "action labels [{}] differ from the random executions' [{}]",
                dds.info().action_labels.join(", "),
                names.join(", ")
            ),
        });
    }
    if dds.info().state_names != rds.info().state_names {
        return Err(LearnError::FeatureLayout {
            context: cfg.demos.display().to_string(),
            message: "its state features differ from the random executions'".into(),
        });
    }
    let op = perception_of(&rds.info().state_names, &cfg.random)?;
    for a in &cfg.task.actions {
        if !names.iter().any(|n| n == a.kind.label()) {
            return Err(LearnError::UnknownKind {
                context: cfg.random.display().to_string(),
                what: "action label".into(),
                kind: a.kind.label().into(),
                available: names.join(", "),
            });
        }
    }
    let (demos, heldout_demos) = select_demos(
        std::mem::take(&mut demos),
        cfg.demos_used,
        cfg.successful_demos_only,
        &cfg.demos,
    )?;
    let n_failed = demos
        .iter()
        .filter(|e| e.meta.verdict == Some(DemoVerdict::Failure))
        .count();
    let n_used = demos.len() - n_failed;
    // The datasets' content, not only their paths: another dataset at the same path (or a
    // changed file) is not mistaken for the cached one.
    let content = |ds: &Dataset, p: &Path| {
        ds.fingerprint().map_err(|e| LearnError::Dataset {
            path: p.to_path_buf(),
            message: e.to_string(),
        })
    };
    let mut inputs = serde_json::json!({
        "random": canon(&cfg.random), "random_episodes": random.len(),
        "random_content": content(&rds, &cfg.random)?,
        "demos": canon(&cfg.demos), "demos_used": n_used, "seed": cfg.seed,
        "demos_content": content(&dds, &cfg.demos)?,
    });
    if n_failed > 0 || cfg.successful_demos_only {
        // Only then in the key, so caches of plans without failed demos stay valid.
        inputs["failed_demos_used"] = serde_json::json!(n_failed);
        inputs["demo_indices"] = json(
            &demos
                .iter()
                .map(|e| e.meta.episode_index)
                .collect::<Vec<_>>(),
        );
    }

    // One learning run per cache folder: a second is refused, naming the first.
    std::fs::create_dir_all(&cache.dir).map_err(|e| LearnError::io(&cache.dir, e))?;
    let _lock = planguard_data::FolderLock::acquire(&cache.dir)?;

    let mut run = stages::Run {
        cfg,
        cache,
        on,
        timings: BTreeMap::new(),
        cached: Vec::new(),
        notes: Vec::new(),
    };
    // 1. Action Model.
    let action_model = stages::action_model::run(&mut run, &inputs, &random, &names)?;
    // 2. Segmentation of the demos (D_N).
    let seg = stages::segment::run(&mut run, &action_model, &demos, &heldout_demos, &names)?;
    // 3. Controllers.
    let controllers =
        stages::controllers::run(&mut run, &inputs, &action_model, &seg, &demos, &dds)?;
    // 4. Detect Model (MAML on D_M).
    let meta = stages::detect_model::run(&mut run, &inputs, &rds, &random, &names)?;
    // 5. One Detector per action kind of the task, fine-tuned on D_N.
    let det = stages::detectors::run(
        &mut run,
        &meta,
        &seg,
        &demos,
        &heldout_demos,
        &random,
        &rds,
        &names,
    )?;
    // 5b. Online monitors (beyond the paper).
    let monitors =
        stages::monitors::run(&mut run, &meta, &det, &seg, &demos, &random, &rds, &names)?;
    // 6. The bundle.
    let counts = stages::bundle::DemoCounts { n_used, n_failed };
    stages::bundle::run(
        run,
        counts,
        &demos,
        &random,
        seg,
        meta,
        det,
        monitors,
        controllers,
        op,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn align_to_task_removes_stray_runs_and_keeps_the_order() {
        // move x3, a stray pick, move x2, pick x2, transport x2: the stray step joins `move`.
        let pred = [0, 0, 0, 1, 0, 0, 1, 1, 2, 2];
        assert_eq!(
            align_to_task(&pred, &[0, 1, 2, 3]),
            [0, 0, 0, 0, 0, 0, 1, 1, 2, 2]
        );
        // A stray `move` late in the episode becomes part of the surrounding action.
        let pred = [0, 0, 1, 1, 0, 1, 2, 2, 3, 3];
        assert_eq!(
            align_to_task(&pred, &[0, 1, 2, 3]),
            [0, 0, 1, 1, 1, 1, 2, 2, 3, 3]
        );
        // Repeated kinds (the 8-step task) are separate segments.
        let pred = [0, 1, 0, 1];
        assert_eq!(align_to_task(&pred, &[0, 1, 0, 1]), pred);
        assert_eq!(align_to_task(&[], &[0, 1]), Vec::<usize>::new());
    }

    /// A demo episode with index `i`, a verdict and (for redone demos) its demo slot.
    fn demo(i: u64, ok: bool, slot: Option<u64>) -> Episode {
        let mut b = planguard_data::EpisodeBuilder::new(1, 1);
        b.push(&[0.0], &[0.0], 0).unwrap();
        let mut meta = planguard_data::EpisodeMeta {
            episode_index: i,
            kind: planguard_data::EpisodeKind::Demo,
            verdict: Some(if ok {
                DemoVerdict::Success
            } else {
                DemoVerdict::Failure
            }),
            ..Default::default()
        };
        if let Some(s) = slot {
            meta.extra.insert("demo".into(), serde_json::json!(s));
        }
        b.finish(meta, 10.0)
    }

    fn indices(eps: &[Episode]) -> Vec<u64> {
        eps.iter().map(|e| e.meta.episode_index).collect()
    }

    #[test]
    fn select_demos_takes_n_successes_and_the_failures_on_the_way() {
        // Demo 0: fail, ok; demo 1: ok; demo 2: fail, fail, ok; demo 3: ok.
        let eps = vec![
            demo(0, false, Some(0)),
            demo(1, true, Some(0)),
            demo(4, true, Some(1)),
            demo(8, false, Some(2)),
            demo(9, false, Some(2)),
            demo(10, true, Some(2)),
            demo(12, true, Some(3)),
        ];
        let p = Path::new("demos");
        let (used, held) = select_demos(eps.clone(), Some(2), false, p).unwrap();
        assert_eq!(
            (indices(&used), indices(&held)),
            (vec![0, 1, 4], vec![8, 9, 10, 12])
        );
        let (used, held) = select_demos(eps.clone(), Some(3), true, p).unwrap();
        assert_eq!((indices(&used), indices(&held)), (vec![1, 4, 10], vec![12]));
        let (used, held) = select_demos(eps.clone(), None, false, p).unwrap();
        assert_eq!((used.len(), held.len()), (7, 0));
        // Order comes from the episode index, not the order given.
        let mut rev = eps.clone();
        rev.reverse();
        let (used, _) = select_demos(rev, Some(1), false, p).unwrap();
        assert_eq!(indices(&used), vec![0, 1]);
        for bad in [Some(0), Some(5)] {
            let e = select_demos(eps.clone(), bad, false, p)
                .unwrap_err()
                .to_string();
            assert!(e.contains("demos") && e.contains("--demos-used"), "{e}");
        }
        // Groups: a redone demo's attempts together, any other episode alone.
        let mut g = eps.clone();
        g.push(demo(13, true, None));
        g.push(demo(14, false, None));
        assert_eq!(
            demo_groups(&g),
            vec![
                vec![0, 1],
                vec![2],
                vec![3, 4, 5],
                vec![6],
                vec![7],
                vec![8]
            ]
        );
    }

    #[test]
    fn calibrate_threshold_separates_successes_from_failures() {
        // Separable: the midpoint of the gap between the highest failure and lowest success.
        let t = calibrate_threshold(&[0.4, 0.6, 0.9], &[0.05, 0.2]).unwrap();
        assert!((t - 0.3).abs() < 1e-12, "{t}");
        // Overlap: the best balanced accuracy wins (all failures caught, one success lost:
        // 0.875), not the plain 0.5 (0.75) nor the widest gap.
        let t = calibrate_threshold(&[0.3, 0.35, 0.8, 0.9], &[0.1, 0.32]).unwrap();
        assert!((t - 0.335).abs() < 1e-12, "{t}");
        assert_eq!(calibrate_threshold(&[], &[0.1]), None);
        assert_eq!(calibrate_threshold(&[0.9], &[]), None);
    }

    #[test]
    fn augment_window_offsets_positions_per_window_and_keeps_the_rest() {
        let names: Vec<String> = FeatureLayout::new(false).names();
        let f = AugmentFeatures::of(&names);
        assert_eq!((f.arm.len(), f.torso.len(), f.fingers.len()), (7, 1, 2));
        let dim = names.len();
        let w = nn::Window {
            data: (0..3 * dim).map(|v| (v % 7) as f32 * 0.01).collect(),
            len: 3,
            dim,
        };
        let a = augment_window(&w, &f, &mut nn::Rng::new(5));
        let b = augment_window(&w, &f, &mut nn::Rng::new(5));
        assert_eq!(a, b, "seeded");
        let changed: Vec<usize> = (0..dim)
            .filter(|&j| (0..3).any(|t| a.data[t * dim + j] != w.data[t * dim + j]))
            .collect();
        let mut expect: Vec<usize> = f.arm.iter().chain(&f.torso).copied().collect();
        expect.sort_unstable();
        // Fingers may be clamped at 0 (unchanged then); every other feature is untouched.
        assert!(changed
            .iter()
            .all(|j| expect.contains(j) || f.fingers.contains(j)));
        assert!(expect.iter().all(|j| changed.contains(j)));
        // One offset per window: the same for every row.
        for &j in &f.arm {
            let d0 = a.data[j] - w.data[j];
            assert!(d0.abs() <= AUGMENT_ARM_RAD + 1e-6);
            for t in 1..3 {
                assert!((a.data[t * dim + j] - w.data[t * dim + j] - d0).abs() < 1e-6);
            }
        }
        assert!(f.fingers.iter().all(|&j| a.data[j] >= 0.0));
    }

    #[test]
    fn split_keeps_at_least_one_training_item() {
        let (a, b) = split_validation(vec![1, 2], 0.9, 0);
        assert_eq!(a.len(), 1);
        assert_eq!(b.len(), 1);
        let (a, b) = split_validation(vec![1], 0.5, 0);
        assert_eq!((a.len(), b.len()), (1, 0));
    }

    #[test]
    fn cache_dir_is_next_to_the_bundle() {
        let t = Task {
            name: "t".into(),
            actions: vec![],
            path: PathBuf::new(),
        };
        let robot = RobotModel::load(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/fetch.urdf"),
        )
        .unwrap();
        let c = LearnConfig::new("r", "d", t, "out/plan4", robot);
        assert_eq!(c.cache_dir(), PathBuf::from("out/plan4.cache"));
    }
}
