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
mod stages;

use planguard_plan::{
    Controllers, FailureAwarePlan, IntervalChecker, PlanError, PlanProvenance, Result,
};

/// Action Model settings (defaults as `planguard train action-model`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionModelSettings {
    /// LSTM hidden size per direction.
    pub hidden: usize,
    /// Window width l.
    pub window: usize,
    /// Stride between training windows.
    pub stride: usize,
    /// Maximum epochs.
    pub epochs: usize,
    /// Windows per step.
    pub batch_size: usize,
    /// Adam rate.
    pub lr: f64,
    /// Episodes held out for validation.
    pub val_fraction: f64,
    /// Early-stopping patience.
    pub patience: usize,
}

impl Default for ActionModelSettings {
    fn default() -> Self {
        Self {
            hidden: 64,
            window: 30,
            stride: 5,
            epochs: 30,
            batch_size: 32,
            lr: 3e-3,
            val_fraction: 0.2,
            patience: 5,
        }
    }
}

/// Detect Model and MAML settings (defaults as `planguard train detect-model`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectModelSettings {
    /// Steps per window.
    pub window: usize,
    /// Transformer width.
    pub d_model: usize,
    /// Heads.
    pub heads: usize,
    /// Encoder layers.
    pub layers: usize,
    /// Feed-forward width.
    pub ff: usize,
    /// Outer steps.
    pub iterations: usize,
    /// Inner steps K.
    pub inner_steps: usize,
    /// Inner rate alpha.
    pub inner_lr: f64,
    /// Outer Adam rate.
    pub outer_lr: f64,
    /// Tasks per outer step.
    pub meta_batch: usize,
    /// Support windows per class.
    pub shots: usize,
    /// Query windows per class.
    pub queries: usize,
    /// Extra random crops per stage.
    pub crops: usize,
    /// First-order MAML instead of second-order.
    pub first_order: bool,
    /// Episodes held out for meta-validation.
    pub val_fraction: f64,
    /// Fixed meta-validation tasks.
    pub val_tasks: usize,
    /// Validate and checkpoint every this many steps.
    pub val_every: usize,
    /// Where the end stages of failed D_M fragments go in the pre-training categories
    /// ([`planguard_nn::FailedEnds`]; absent from older keys = mixed, as before).
    #[serde(default, skip_serializing_if = "is_mixed")]
    pub failed_ends: nn::FailedEnds,
}

impl DetectModelSettings {
    /// The transformer these settings describe, for state rows of `input_dim` features.
    pub fn model_config(&self, input_dim: usize) -> nn::DetectModelConfig {
        nn::DetectModelConfig {
            input_dim,
            window_len: self.window,
            d_model: self.d_model,
            heads: self.heads,
            layers: self.layers,
            ff_dim: self.ff,
            num_classes: 2,
        }
    }

    /// The meta-learner: the exact second-order meta-gradient unless `first_order`,
    /// cross-entropy, and the meta-gradient clipped at norm 10 (a few early tasks otherwise
    /// throw the outer step far off).
    pub fn maml_config(&self) -> nn::MamlConfig {
        nn::MamlConfig {
            inner_steps: self.inner_steps,
            inner_lr: self.inner_lr,
            outer_lr: self.outer_lr,
            meta_batch: self.meta_batch,
            mode: if self.first_order {
                nn::MetaGradient::FirstOrder
            } else {
                nn::MetaGradient::SecondOrder
            },
            hvp_eps: None,
            loss: nn::Loss::CrossEntropy,
            clip_norm: Some(10.0),
        }
    }

    /// The pre-training schedule, its tasks drawn from `seed`.
    pub fn pretrain_config(&self, seed: u64) -> nn::PretrainConfig {
        nn::PretrainConfig {
            iterations: self.iterations,
            shots: self.shots,
            queries: self.queries,
            val_tasks: self.val_tasks,
            val_every: self.val_every,
            seed,
        }
    }

    /// D_M's episodes split into meta-training and validation ones (`val_fraction` of them,
    /// shuffled by `seed`; see [`split_validation`]).
    pub fn split_episodes<T>(&self, episodes: Vec<T>, seed: u64) -> (Vec<T>, Vec<T>) {
        split_validation(episodes, self.val_fraction, seed ^ 0xD5)
    }
}

fn is_mixed(f: &nn::FailedEnds) -> bool {
    *f == nn::FailedEnds::Mixed
}

impl Default for DetectModelSettings {
    fn default() -> Self {
        Self {
            window: 40,
            d_model: 64,
            heads: 4,
            layers: 2,
            ff: 128,
            iterations: 2000,
            inner_steps: 1,
            inner_lr: 0.05,
            outer_lr: 1e-3,
            meta_batch: 4,
            shots: 5,
            queries: 5,
            crops: 0,
            first_order: false,
            val_fraction: 0.2,
            val_tasks: 40,
            val_every: 100,
            failed_ends: nn::FailedEnds::Mixed,
        }
    }
}

/// Fine-tuning settings (defaults as `planguard train detector`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FineTuneSettings {
    /// Gradient steps.
    pub steps: usize,
    /// SGD rate (default: the meta-model's inner rate).
    pub lr: Option<f64>,
    /// Decision threshold on the success probability.
    pub threshold: f64,
    /// Extra random crops per stage of the demos.
    pub crops: usize,
    /// Beyond the paper: also fine-tune on up to this many successful and this many failed
    /// fragments of each kind from D_M (seeded pick; same positive/negative rule). 0 = the
    /// paper (D_N only). Five demos rarely contain a failed transport, so without D_M the
    /// detectors never see, e.g., a transport that ends without the cube.
    #[serde(default)]
    pub dm_fragments: usize,
    /// Beyond the paper: what the detectors (and the MAML pre-training, when this pipeline
    /// runs it) see of the state. [`DetectorView::Raw`] = the paper.
    #[serde(default)]
    pub view: DetectorView,
    /// Beyond the paper: the share of the negatives' half of the loss given to the end stages
    /// of *failed* fragments of the detector's action (0 = plain class balance, the paper's
    /// setting). They are the negatives a detector exists for, yet a few dozen among
    /// thousands of start/middle/other-action windows, so with plain balance they barely count.
    #[serde(default)]
    pub failed_share: f64,
    /// Beyond the paper: calibrate each detector's threshold on up to this many successful and
    /// this many failed fragments of its kind from D_M, disjoint from those fine-tuned on
    /// (0 = keep `threshold`); of the failed ones only those with a physical reason
    /// ([`PHYSICAL_REASONS`]: an `off_target` end is not visible in the state). At run time a detector only ever judges the end of its own
    /// action, so the threshold is chosen to separate those two groups (see
    /// [`calibrate_threshold`]), not the start/middle/other-action negatives of training.
    #[serde(default)]
    pub calibrate: usize,
    /// Beyond the paper: this many augmented copies of every fine-tuning window, with the arm,
    /// torso and finger positions offset at random (see [`AUGMENT_ARM_RAD`]): some of the scene
    /// variety of VeR (table heights, cube sizes) that the SeR demos and D_M never show.
    #[serde(default)]
    pub augment: usize,
    /// Keep each detector's weights at the fine-tuning step with the best balanced accuracy on
    /// the held-out demos (ties: the later step), not the last step's
    /// ([`planguard_nn::FineTuneConfig::keep_best`]). Without held-out demos the last step is
    /// kept. A detector whose held-out balanced accuracy stays near chance is warned about
    /// ([`CHANCE_WARNING`]).
    #[serde(default = "default_true")]
    pub keep_best: bool,
    /// Beyond the paper: bound each detector's false alarms. Its threshold becomes the
    /// split-conformal quantile of its success probabilities on the held-out demos' successful
    /// end windows, so that at most `alpha` of them (in expectation, for exchangeable windows)
    /// alarm ([`conformal_threshold`]); `None` keeps `threshold` (the paper). Applied after
    /// any D_M calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// Beyond the paper: the detectors (and the MAML pre-training and the online monitors) also
    /// read the action's goal in the robot's frame after the state
    /// ([`planguard_sim::GOAL_FEATURES`]: the map's work pose of the action against
    /// localisation, per step), so a move that stopped short of its table is visible. Needs
    /// episodes with a recorded map (`scenario_draw`); see [`goal_sequence`].
    #[serde(default, skip_serializing_if = "is_false")]
    pub goal_features: bool,
}

fn default_true() -> bool {
    true
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// A detector whose held-out balanced accuracy at its chosen step is at most this is warned
/// about in the plan's notes and the learning log: it is no better than a coin, and would
/// false-alarm or miss on most executions.
pub const CHANCE_WARNING: f64 = 0.6;

/// What the conformal calibration of one detector or online monitor did
/// ([`FineTuneSettings::alpha`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConformalCalibration {
    /// The asked false-alarm rate.
    pub alpha: f64,
    /// Held-out successful windows scored (a detector's end windows, a monitor's healthy ones).
    pub windows: usize,
    /// The threshold set (`None`: the detector's threshold was kept, see `why`).
    pub threshold: Option<f64>,
    /// Of the held-out successful windows, the share that alarm at the threshold in force.
    pub heldout_false_alarm_rate: f64,
    /// Why no threshold was set (empty when one was).
    pub why: String,
}

/// The end windows of the successful fragments of action `act` in `frags`: what a detector's
/// threshold is calibrated on.
fn successful_end_windows(
    frags: &[nn::Fragment],
    act: usize,
    wl: usize,
) -> std::result::Result<Vec<nn::Window>, nn::NnError> {
    frags
        .iter()
        .filter(|f| f.action == act && f.success)
        .map(|f| nn::stage_window(&f.seq, nn::Stage::End, wl))
        .collect()
}

/// Calibrates `det` (a detector or an online monitor) on `windows`, successful windows it was
/// not trained on, described by `what` in messages ([`conformal_threshold`]); `held_out` says
/// whether they really were held out (if not, nothing is set: the rate would not be bounded),
/// and the threshold in force is left to the caller to set from the result.
fn conformal_calibration(
    det: &nn::Detector,
    windows: &[nn::Window],
    what: &str,
    alpha: f64,
    held_out: bool,
) -> std::result::Result<ConformalCalibration, nn::NnError> {
    let p: Vec<f64> = if windows.is_empty() {
        Vec::new()
    } else {
        det.check_many(windows)?
            .iter()
            .map(|v| v.probability)
            .collect()
    };
    let threshold = if held_out {
        conformal_threshold(&p, alpha)
    } else {
        None
    };
    let t = threshold.unwrap_or(det.threshold);
    let alarms = p.iter().filter(|&&x| x < t).count();
    let why = match (held_out, threshold) {
        (false, _) => "no held-out demos (the demos after --demos-used) to calibrate on".into(),
        (true, None) => format!(
            "{} {what} cannot bound the false-alarm rate at alpha {alpha} (at least {} are needed)",
            p.len(),
            ((1.0 / alpha).ceil() as usize).saturating_sub(1)
        ),
        (true, Some(_)) => String::new(),
    };
    Ok(ConformalCalibration {
        alpha,
        windows: p.len(),
        threshold,
        heldout_false_alarm_rate: if p.is_empty() {
            0.0
        } else {
            alarms as f64 / p.len() as f64
        },
        why,
    })
}

/// The threshold on the success probability that maximises the balanced accuracy of
/// successful (`pos`) against failed (`neg`) end windows: the midpoint of the best gap between
/// consecutive probabilities (the widest one among equally good gaps). `None` if either
/// group is empty.
pub fn calibrate_threshold(pos: &[f64], neg: &[f64]) -> Option<f64> {
    if pos.is_empty() || neg.is_empty() {
        return None;
    }
    let mut all: Vec<(f64, bool)> = pos
        .iter()
        .map(|&p| (p, true))
        .chain(neg.iter().map(|&p| (p, false)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (np, nn_) = (pos.len() as f64, neg.len() as f64);
    // Threshold between all[i-1] and all[i]: everything from i on is judged a success.
    let mut best: Option<(f64, f64, f64)> = None; // (balanced accuracy, gap, threshold)
    let mut neg_below = 0usize;
    let mut pos_below = 0usize;
    for i in 0..=all.len() {
        if i > 0 {
            if all[i - 1].1 {
                pos_below += 1;
            } else {
                neg_below += 1;
            }
        }
        let lo = if i == 0 { 0.0 } else { all[i - 1].0 };
        let hi = if i == all.len() { 1.0 } else { all[i].0 };
        if hi <= lo && i > 0 && i < all.len() {
            continue;
        }
        let bal = 0.5 * (neg_below as f64 / nn_ + (np - pos_below as f64) / np);
        let gap = hi - lo;
        let t = 0.5 * (lo + hi);
        let better = match best {
            None => true,
            Some((b, g, _)) => bal > b + 1e-12 || ((bal - b).abs() <= 1e-12 && gap > g),
        };
        if better {
            best = Some((bal, gap, t));
        }
    }
    best.map(|(_, _, t)| t)
}

impl Default for FineTuneSettings {
    fn default() -> Self {
        Self {
            steps: 15,
            lr: None,
            threshold: 0.5,
            crops: 4,
            dm_fragments: 0,
            view: DetectorView::Raw,
            failed_share: 0.0,
            calibrate: 0,
            augment: 0,
            keep_best: true,
            alpha: None,
            goal_features: false,
        }
    }
}

/// The detectors' view of the state features (beyond the paper; see [`planguard_nn::InputView`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DetectorView {
    /// The raw state, absolute localisation and odometry included (the paper).
    #[default]
    Raw,
    /// Localisation and odometry poses (`loc_x`, `loc_y`, `loc_yaw`, `odom_x`, `odom_y`,
    /// `odom_yaw`) relative to the window's last row: a detector then judges how the action
    /// ended, not where in the room it happened, so moved tables (VeR) and a second table
    /// (`move_2` of the 8-step task) do not look like failures.
    Relative,
    /// The same six pose features not seen at all (only the speeds `odom_v`, `odom_omega` of
    /// the base remain): the detectors judge the arm, the gripper and the forces, and whether
    /// the base has stopped, not the path that led there (`move_2` of the 8-step task arrives
    /// from the other table, turning).
    NoPose,
}

/// The pose features [`DetectorView::Relative`] makes relative, and which of them are angles.
pub const RELATIVE_POSE_FEATURES: [(&str, bool); 6] = [
    ("odom_x", false),
    ("odom_y", false),
    ("odom_yaw", true),
    ("loc_x", false),
    ("loc_y", false),
    ("loc_yaw", true),
];

impl std::str::FromStr for DetectorView {
    type Err = PlanError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "raw" => Ok(Self::Raw),
            "relative" => Ok(Self::Relative),
            "no-pose" | "no_pose" => Ok(Self::NoPose),
            other => Err(PlanError::InvalidArgument {
                what: "detector view".into(),
                problem: format!("`{other}` is not one of: raw, relative, no-pose"),
            }),
        }
    }
}

impl DetectorView {
    /// The view over the state features `names` (a pose feature missing from `names` is an
    /// error naming it).
    pub fn input_view(self, names: &[String]) -> Result<nn::InputView> {
        match self {
            Self::Raw => Ok(nn::InputView::identity()),
            Self::Relative | Self::NoPose => {
                let (mut rel, mut ang) = (Vec::new(), Vec::new());
                for (f, is_angle) in RELATIVE_POSE_FEATURES {
                    let i = names.iter().position(|n| n == f).ok_or_else(|| {
                        PlanError::FeatureLayout {
                            context: "detector view".into(),
                            message: format!("the state has no feature `{f}`"),
                        }
                    })?;
                    rel.push(i);
                    if is_angle {
                        ang.push(i);
                    }
                }
                if self == Self::NoPose {
                    return Ok(nn::InputView::dropping(rel));
                }
                Ok(nn::InputView::relative(rel, ang))
            }
        }
    }
}

/// One action kind's online-monitor windows (viewed): training and held-out, and the
/// normaliser, built before the kinds are fine-tuned in parallel.
struct MonitorWindows {
    set: Vec<nn::LabeledWindow>,
    held: Vec<nn::LabeledWindow>,
    norm: nn::Normalizer,
}

/// One action kind's fine-tuning windows (viewed), their demo groups, the held-out windows and
/// the normaliser, built before the kinds are fine-tuned in parallel.
struct KindWindows {
    kind: ActionKind,
    act: usize,
    train: Vec<nn::LabeledWindow>,
    groups: Vec<nn::WindowGroup>,
    held: Vec<nn::LabeledWindow>,
    norm: nn::Normalizer,
}

/// The normalisation of a detector reading `view`: the meta-model's if it was pre-trained on
/// the same view, else the meta-model's with the view's features refitted on `train`.
fn view_norm(
    view: &nn::InputView,
    meta_saw_view: bool,
    meta: &nn::Normalizer,
    train: &[nn::LabeledWindow],
) -> Result<nn::Normalizer> {
    if meta_saw_view {
        return Ok(meta.clone());
    }
    let refs: Vec<&nn::Window> = train.iter().map(|w| &w.window).collect();
    view.refit_normalizer(meta, &refs)
        .map_err(|e| PlanError::nn("detector view normalisation", e))
}

/// Amplitudes of [`FineTuneSettings::augment`]: per window, one offset per arm joint and the
/// torso (uniform, rad or m) and one common offset of both fingers (m). (Scaling the efforts and
/// wrist forces by up to 30% as well was measured and dropped: the place detector then raised
/// false alarms, see docs/plan.md.)
pub const AUGMENT_ARM_RAD: f32 = 0.12;
/// See [`AUGMENT_ARM_RAD`].
pub const AUGMENT_TORSO_M: f32 = 0.03;
/// See [`AUGMENT_ARM_RAD`].
pub const AUGMENT_FINGER_M: f32 = 0.004;

/// The feature indices [`augment_window`] perturbs.
#[derive(Debug, Clone, Default)]
struct AugmentFeatures {
    arm: Vec<usize>,
    torso: Vec<usize>,
    fingers: Vec<usize>,
}

impl AugmentFeatures {
    fn of(names: &[String]) -> Self {
        let mut a = Self::default();
        for (i, n) in names.iter().enumerate() {
            if n == "torso_lift" {
                a.torso.push(i);
            } else if n == "finger_r_pos" || n == "finger_l_pos" {
                a.fingers.push(i);
            } else if n.ends_with("_pos") {
                a.arm.push(i);
            }
        }
        a
    }
}

/// A copy of `w` with the nuisances a new scene brings (a table of another height, a cube of
/// another size: VeR) drawn at random: constant offsets of the arm joints, the torso and the
/// fingers (never below 0, closed). Seeded; sensor values only.
fn augment_window(w: &nn::Window, f: &AugmentFeatures, rng: &mut nn::Rng) -> nn::Window {
    let mut u = |a: f32| (rng.range(-1.0, 1.0) as f32) * a;
    let arm: Vec<f32> = f.arm.iter().map(|_| u(AUGMENT_ARM_RAD)).collect();
    let torso: Vec<f32> = f.torso.iter().map(|_| u(AUGMENT_TORSO_M)).collect();
    let finger = u(AUGMENT_FINGER_M);
    let mut data = w.data.clone();
    for row in data.chunks_exact_mut(w.dim) {
        for (j, d) in f.arm.iter().zip(&arm) {
            row[*j] += d;
        }
        for (j, d) in f.torso.iter().zip(&torso) {
            row[*j] += d;
        }
        for j in &f.fingers {
            row[*j] = (row[*j] + finger).max(0.0);
        }
    }
    nn::Window {
        data,
        len: w.len,
        dim: w.dim,
    }
}

/// `windows` seen through `view`.
fn view_all(view: &nn::InputView, windows: &mut [nn::LabeledWindow]) -> Result<()> {
    for w in windows {
        w.window = view
            .apply(&w.window)
            .map_err(|e| PlanError::nn("detector view", e))?;
    }
    Ok(())
}

/// Online-monitor settings (beyond the paper). A monitor of action kind `a` is fine-tuned from
/// the meta-learned Detect Model to tell the last `window_s` seconds of a *healthy running*
/// `a` (sliding windows over successful fragments of `a` in the demos and in D_M) from the
/// last seconds of an `a` that has physically failed (failed fragments of `a` in D_M and the
/// demos with a physical reason: slipped, dropped, missed, not held, collision, ...). The
/// end-stage Detectors cannot do this: they are trained to call anything before the end stage
/// "not yet successful".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonitorSettings {
    /// Train monitors at all.
    pub enabled: bool,
    /// Seconds of states per window.
    pub window_s: f64,
    /// At most this many windows per class and kind (seeded subsample).
    pub max_windows: usize,
}

impl Default for MonitorSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            window_s: 1.0,
            max_windows: 300,
        }
    }
}

/// The failure reasons a monitor learns to alarm on: the action has physically gone wrong.
pub const PHYSICAL_REASONS: [&str; 7] = [
    "slipped",
    "dropped",
    "missed",
    "not_held",
    "collision",
    "fell_off_table",
    "toppled",
];

/// Which controllers the plan gets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerChoice {
    /// DMPs fitted from the segmented demos (the paper).
    Learned(Box<ControllersConfig>),
    /// The simulator's scripted skills (for debugging; recorded in plan.json).
    Scripted,
}

/// Everything `planguard learn` needs. Build with [`LearnConfig::new`] and struct update.
#[derive(Debug, Clone)]
pub struct LearnConfig {
    /// Random executions (D_M).
    pub random: PathBuf,
    /// Demonstrations.
    pub demos: PathBuf,
    /// The task the plan executes.
    pub task: Task,
    /// Output bundle folder.
    pub out: PathBuf,
    /// Cache folder (default `<out>.cache`).
    pub cache: Option<PathBuf>,
    /// Use this trained Action Model instead of training one.
    pub action_model: Option<PathBuf>,
    /// Use this meta-trained Detect Model instead of pre-training one.
    pub detect_model: Option<PathBuf>,
    /// Learn from the first N successful demos and the failed ones recorded on the way to them
    /// (all if `None`; [`select_demos`]); the demos after them, if any, score the fine-tuning.
    pub demos_used: Option<usize>,
    /// Drop the failed demos from the ones used (an ablation: the paper's fine-tuning then
    /// never sees a failed end). Failed demos after the used ones still score the fine-tuning.
    pub successful_demos_only: bool,
    /// Seed of every stage.
    pub seed: u64,
    /// The robot (forward kinematics of the demos, for the controllers).
    pub robot: RobotModel,
    /// Action Model settings.
    pub action: ActionModelSettings,
    /// Detect Model settings.
    pub detect: DetectModelSettings,
    /// Fine-tuning settings.
    pub fine_tune: FineTuneSettings,
    /// Controllers.
    pub controllers: ControllerChoice,
    /// Online monitors.
    pub monitors: MonitorSettings,
    /// How the demos' per-step labels are read off the Action Model's window votes (default:
    /// the paper's vote; Viterbi or a minimum segment duration cut fewer spurious segments,
    /// docs/models.md "Decoding").
    pub segment_decoding: nn::Decoding,
}

impl LearnConfig {
    /// Default settings for these inputs.
    pub fn new(
        random: impl Into<PathBuf>,
        demos: impl Into<PathBuf>,
        task: Task,
        out: impl Into<PathBuf>,
        robot: RobotModel,
    ) -> Self {
        Self {
            random: random.into(),
            demos: demos.into(),
            task,
            out: out.into(),
            cache: None,
            action_model: None,
            detect_model: None,
            demos_used: None,
            successful_demos_only: false,
            seed: 0,
            robot,
            action: ActionModelSettings::default(),
            detect: DetectModelSettings::default(),
            fine_tune: FineTuneSettings::default(),
            controllers: ControllerChoice::Learned(Box::default()),
            monitors: MonitorSettings::default(),
            segment_decoding: nn::Decoding::default(),
        }
    }

    /// The cache folder.
    pub fn cache_dir(&self) -> PathBuf {
        self.cache.clone().unwrap_or_else(|| {
            let mut s = self.out.as_os_str().to_owned();
            s.push(".cache");
            PathBuf::from(s)
        })
    }
}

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

/// Which demos a plan learns from: the first `n` successful demos (a demo without a verdict
/// counts as successful) and the failed ones recorded on the way to them, in episode order, as
/// `(used, held_out)`; `n = None` uses them all. With `successful_only` the failed demos among
/// the used ones are dropped (they stay out of the held-out part too, which is what follows the
/// `n`-th successful demo). An `n` of 0, or more than the dataset's successful demos, is an
/// error naming the dataset.
pub fn select_demos(
    mut demos: Vec<Episode>,
    n: Option<usize>,
    successful_only: bool,
    what: &Path,
) -> Result<(Vec<Episode>, Vec<Episode>)> {
    demos.sort_by_key(|e| e.meta.episode_index);
    let ok = |e: &Episode| e.meta.verdict != Some(DemoVerdict::Failure);
    let n_ok = demos.iter().filter(|e| ok(e)).count();
    let n = n.unwrap_or(n_ok);
    let bad = |message: String| PlanError::Dataset {
        path: what.to_path_buf(),
        message,
    };
    if n == 0 {
        return Err(bad("--demos-used must be at least 1".into()));
    }
    if n > n_ok {
        return Err(bad(format!(
            "--demos-used {n} asks for {n} successful demos; the dataset has {n_ok} (of {} episodes)",
            demos.len()
        )));
    }
    let mut seen = 0;
    let cut = demos
        .iter()
        .position(|e| {
            seen += usize::from(ok(e));
            seen == n
        })
        .expect("n <= the successful demos")
        + 1;
    let held = demos.split_off(cut);
    if successful_only {
        demos.retain(ok);
    }
    Ok((demos, held))
}

/// The demos of a demo dataset as groups of episode positions in `eps`: a demo recorded with
/// redos (`DemoConfig::redo_failed` of planguard-collect) is its failed attempts followed by the
/// attempt that ended it (the same `demo` in their `extra`); any other episode is a demo of its
/// own. Groups come in the order of their first episode.
pub fn demo_groups(eps: &[Episode]) -> Vec<Vec<usize>> {
    let mut groups: Vec<(Option<u64>, Vec<usize>)> = Vec::new();
    for (i, e) in eps.iter().enumerate() {
        let slot = e.meta.extra.get("demo").and_then(|v| v.as_u64());
        match groups.last_mut() {
            Some((Some(s), g)) if slot == Some(*s) => g.push(i),
            _ => groups.push((slot, vec![i])),
        }
    }
    groups.into_iter().map(|(_, g)| g).collect()
}

/// Opens a dataset and reads all episodes (an empty dataset is an error).
pub fn open_dataset(dir: &Path) -> Result<(Dataset, Vec<Episode>)> {
    let ds_err = |e: planguard_data::DataError| PlanError::Dataset {
        path: dir.to_path_buf(),
        message: e.to_string(),
    };
    let ds = Dataset::open(dir).map_err(ds_err)?;
    let eps = ds.read_all().map_err(ds_err)?;
    if eps.is_empty() {
        return Err(PlanError::Dataset {
            path: dir.to_path_buf(),
            message: "no episodes".into(),
        });
    }
    Ok((ds, eps))
}

/// The network input of an episode: its `observation.state` rows, optionally followed by the
/// `action` (command) columns.
pub fn episode_sequence(ep: &Episode, with_commands: bool) -> Result<nn::Sequence> {
    let dim = ep.state_dim + if with_commands { ep.command_dim } else { 0 };
    let mut data = Vec::with_capacity(ep.len() * dim);
    for t in 0..ep.len() {
        data.extend_from_slice(ep.state(t));
        if with_commands {
            data.extend_from_slice(ep.command(t));
        }
    }
    nn::Sequence::new(data, dim)
        .map_err(|e| PlanError::nn(format!("episode {} features", ep.meta.episode_index), e))
}

/// What [`goal_sequence`] needs to compute each step's goal: the task whose actions the
/// episodes' fragments are matched to, and the robot (its footprint sets the work poses).
#[derive(Debug, Clone, Copy)]
pub struct GoalContext<'a> {
    /// The task (the k-th fragment of a kind is the task's k-th action of that kind; fragments
    /// beyond the task's count reuse its last such action).
    pub task: &'a Task,
    /// The robot.
    pub robot: &'a RobotModel,
    /// The label names of the dataset (`action_labels`).
    pub names: &'a [String],
}

/// An episode's detector input with the goal features: [`episode_sequence`] (states only),
/// each step followed by its action's goal in the robot's frame
/// ([`planguard_sim::ActionTargets::goal_features`] from the episode's recorded map and the
/// step's `loc_x`, `loc_y`, `loc_yaw`). `labels` are the per-step labels (the supervisor's or a
/// segmentation) that say which action each step belongs to. An episode without a map, a
/// label that is no action kind of the task, or a state without localisation is an error
/// naming the episode.
pub fn goal_sequence(ep: &Episode, labels: &[usize], g: &GoalContext) -> Result<nn::Sequence> {
    let idx = ep.meta.episode_index;
    let bad = |message: String| PlanError::Stage {
        stage: "goal features".into(),
        message: format!("episode {idx}: {message}"),
    };
    let draw = recorded_draw(ep).map_err(|p| bad(format!("{p}, so the goals are unknown")))?;
    let loc = FeatureLayout::new(false)
        .localization()
        .filter(|l| l.iter().all(|&i| i < ep.state_dim))
        .ok_or_else(|| bad("the state has no loc_x, loc_y, loc_yaw".into()))?;
    if labels.len() != ep.len() {
        return Err(bad(format!(
            "{} labels for {} steps",
            labels.len(),
            ep.len()
        )));
    }
    let params = SkillParams::default();
    let mut seen: BTreeMap<usize, usize> = BTreeMap::new();
    let dim = ep.state_dim + GOAL_FEATURES.len();
    let mut data = Vec::with_capacity(ep.len() * dim);
    for sg in nn::label_runs(labels) {
        let name = g
            .names
            .get(sg.label)
            .ok_or_else(|| bad(format!("label {} is not in the label set", sg.label)))?;
        let of_kind: Vec<usize> = g
            .task
            .actions
            .iter()
            .enumerate()
            .filter(|(_, a)| a.kind.label() == name)
            .map(|(i, _)| i)
            .collect();
        let k = seen.entry(sg.label).or_insert(0);
        let index = *of_kind
            .get(*k)
            .or(of_kind.last())
            .ok_or_else(|| bad(format!("`{name}` is no action of task `{}`", g.task.name)))?;
        *k += 1;
        let targets = ActionTargets::compute(g.task, index, &draw, g.robot, &params);
        for t in sg.start()..sg.end() {
            let st = ep.state(t);
            data.extend_from_slice(st);
            let l = loc.map(|i| f64::from(st[i]));
            data.extend(targets.goal_features(l).iter().map(|v| *v as f32));
        }
    }
    nn::Sequence::new(data, dim)
        .map_err(|e| PlanError::nn(format!("episode {idx} goal features"), e))
}

/// The visible per-step labels of an episode as `0..n` (an unlabelled or out-of-range step is
/// an error).
pub fn episode_labels(ep: &Episode, n: usize) -> Result<Vec<usize>> {
    ep.labels
        .iter()
        .enumerate()
        .map(|(t, &l)| {
            if l == UNLABELLED || l < 0 || l as usize >= n {
                Err(PlanError::Stage {
                    stage: "labels".into(),
                    message: format!(
                        "episode {} step {t} has label {l}, expected 0..{n}",
                        ep.meta.episode_index
                    ),
                })
            } else {
                Ok(l as usize)
            }
        })
        .collect()
}

/// The action fragments of an episode cut by `labels` (runs of equal labels).
pub fn episode_fragments(
    ep: &Episode,
    seq: &nn::Sequence,
    labels: &[usize],
    names: &[String],
) -> Vec<nn::Fragment> {
    nn::label_runs(labels)
        .into_iter()
        .map(|s| nn::Fragment {
            action: s.label,
            seq: seq.slice(s.start(), s.end()),
            success: ep.fragment_succeeded(&names[s.label], s.span),
        })
        .collect()
}

/// Per-step labels of each episode by the Action Model's vote, and the scores over all
/// episodes that have `truth.action_label` (frame accuracy over all steps, the other scores
/// averaged per episode).
pub fn segment_episodes(
    model: &nn::TrainedActionModel,
    eps: &[Episode],
) -> Result<(Vec<Vec<usize>>, Option<nn::SegmentationScores>)> {
    segment_episodes_with(model, eps, &nn::Decoding::default())
}

/// [`segment_episodes`] with the votes read by `decoding` (Viterbi, a minimum segment
/// duration); the default decoding gives exactly [`segment_episodes`]'s labels.
pub fn segment_episodes_with(
    model: &nn::TrainedActionModel,
    eps: &[Episode],
    decoding: &nn::Decoding,
) -> Result<(Vec<Vec<usize>>, Option<nn::SegmentationScores>)> {
    // One episode per task over the current pool; each is labelled on its own, so the labels
    // do not depend on the pool's size.
    let labels = eps
        .par_iter()
        .with_max_len(1)
        .map(|ep| {
            let seq = episode_sequence(ep, false)?;
            model.label_steps_with(&seq, decoding).map_err(|e| {
                PlanError::nn(format!("segmenting episode {}", ep.meta.episode_index), e)
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let scores = score_segmentation(eps, &labels)?;
    Ok((labels, scores))
}

/// Scores per-step `labels` (one vector per episode) against the episodes'
/// `truth.action_label`: frame accuracy over all steps, edit and F1@{10,25,50} averaged per
/// episode; `None` if no episode has truth labels.
pub fn score_segmentation(
    eps: &[Episode],
    labels: &[Vec<usize>],
) -> Result<Option<nn::SegmentationScores>> {
    let (mut all_p, mut all_t) = (Vec::new(), Vec::new());
    let mut sums = [0.0f64; 4];
    let mut scored = 0usize;
    for (ep, pred) in eps.iter().zip(labels) {
        if let Some(truth) = &ep.truth_labels {
            let truth: Vec<usize> = truth
                .iter()
                .map(|&l| if l < 0 { usize::MAX } else { l as usize })
                .collect();
            let s = nn::segmentation_scores(pred, &truth)
                .map_err(|e| PlanError::nn("segmentation scores", e))?;
            sums[0] += s.edit;
            sums[1] += s.f1_10;
            sums[2] += s.f1_25;
            sums[3] += s.f1_50;
            scored += 1;
            all_p.extend_from_slice(pred);
            all_t.extend_from_slice(&truth);
        }
    }
    if scored == 0 {
        return Ok(None);
    }
    let n = scored as f64;
    Ok(Some(nn::SegmentationScores {
        frame_accuracy: nn::frame_accuracy(&all_p, &all_t)
            .map_err(|e| PlanError::nn("frame accuracy", e))?,
        edit: sums[0] / n,
        f1_10: sums[1] / n,
        f1_25: sums[2] / n,
        f1_50: sums[3] / n,
    }))
}

/// Aligns per-step labels to the task's action sequence: the labelling with the task's actions
/// as consecutive (possibly empty) segments, in order, that disagrees with `pred` on the fewest
/// steps (an exact O(K T) dynamic programme).
///
/// The Action Model's vote can leave short stray runs of another label inside an action; the
/// plan knows its own action order, so fragments are cut from the aligned labels (the raw and
/// the aligned segmentation are both scored). Ties prefer the earliest boundary.
pub fn align_to_task(pred: &[usize], task: &[usize]) -> Vec<usize> {
    let t_len = pred.len();
    let k_len = task.len();
    if t_len == 0 || k_len == 0 {
        return pred.to_vec();
    }
    // prefix[k][t]: steps of pred[..t] labelled task[k].
    let prefix: Vec<Vec<u32>> = task
        .iter()
        .map(|&lab| {
            let mut p = vec![0u32; t_len + 1];
            for t in 0..t_len {
                p[t + 1] = p[t] + u32::from(pred[t] == lab);
            }
            p
        })
        .collect();
    // dp[k][t]: least mismatches covering pred[..t] with the first k segments.
    let inf = u64::MAX / 4;
    let mut dp = vec![vec![inf; t_len + 1]; k_len + 1];
    let mut back = vec![vec![0usize; t_len + 1]; k_len + 1];
    dp[0][0] = 0;
    for k in 1..=k_len {
        let p = &prefix[k - 1];
        let mut best = inf;
        let mut arg = 0usize;
        for t in 0..=t_len {
            // Candidate start s = t: dp[k-1][s] - s + p[s].
            if dp[k - 1][t] < inf {
                let v = dp[k - 1][t] + u64::from(p[t]) + (t_len - t) as u64;
                if v < best {
                    best = v;
                    arg = t;
                }
            }
            if best < inf {
                // cost(s..t) = (t - s) - (p[t] - p[s]); stored with an offset of t_len.
                dp[k][t] = best + t as u64 - u64::from(p[t]) - t_len as u64;
                back[k][t] = arg;
            }
        }
    }
    let mut out = vec![0usize; t_len];
    let mut t = t_len;
    for k in (1..=k_len).rev() {
        let s = back[k][t];
        for x in &mut out[s..t] {
            *x = task[k - 1];
        }
        t = s;
    }
    out
}

/// The rule-based baseline of the paper's Table 1 (after Konidaris et al. 2018): per action
/// kind, an interval postcondition around the last states of the successful fragments of that
/// kind in `eps` cut by `labels` (one label vector per episode).
pub fn fit_interval_checker(
    eps: &[Episode],
    labels: &[Vec<usize>],
    names: &[String],
    opts: &planguard_plan::IntervalOptions,
    window_len: usize,
) -> Result<IntervalChecker> {
    let mut ends: BTreeMap<ActionKind, Vec<Vec<f32>>> = BTreeMap::new();
    for (ep, l) in eps.iter().zip(labels) {
        for s in nn::label_runs(l) {
            let Some(kind) = ActionKind::from_label(&names[s.label]) else {
                continue;
            };
            if ep.fragment_succeeded(&names[s.label], s.span) {
                ends.entry(kind)
                    .or_default()
                    .push(ep.state(s.end() - 1).to_vec());
            }
        }
    }
    let mut rules = BTreeMap::new();
    for (k, e) in ends {
        let r =
            planguard_plan::IntervalPostcondition::fit(&e, opts).map_err(|e| PlanError::Stage {
                stage: "baseline".into(),
                message: format!("postcondition of `{k}`: {e}"),
            })?;
        rules.insert(k, r);
    }
    Ok(IntervalChecker { rules, window_len })
}

/// `items` shuffled by `seed` and split into (training, validation), the validation part
/// `fraction` of them, rounded, but never all of them: at least one item is left to train on.
pub fn split_validation<T>(mut items: Vec<T>, fraction: f64, seed: u64) -> (Vec<T>, Vec<T>) {
    let mut rng = nn::Rng::new(seed);
    rng.shuffle(&mut items);
    let n_val =
        ((items.len() as f64 * fraction).round() as usize).min(items.len().saturating_sub(1));
    let val = items.split_off(items.len() - n_val);
    (items, val)
}

/// The world's object-perception setting whose layout is `names`.
fn perception_of(names: &[String], what: &Path) -> Result<bool> {
    for op in [true, false] {
        if FeatureLayout::new(op).names() == names {
            return Ok(op);
        }
    }
    Err(PlanError::FeatureLayout {
        context: what.display().to_string(),
        message: format!(
            "its {} state features are not the simulated world's layout (with or without object perception)",
            names.len()
        ),
    })
}

/// A stage's cache key file.
struct Cache {
    dir: PathBuf,
}

/// A stage's cache against the key of this run.
#[derive(Debug, Clone, PartialEq, Eq)]
enum KeyState {
    /// Nothing cached.
    Absent,
    /// Cached with this key, finished: reuse it.
    Complete,
    /// Started with this key and interrupted: resume it.
    Incomplete,
    /// Cached from other inputs or settings (the reason names what differs): recompute.
    Stale(String),
}

#[derive(Serialize, Deserialize, PartialEq)]
struct KeyFile {
    key: serde_json::Value,
    complete: bool,
}

impl Cache {
    fn key_path(&self, stage: &str) -> PathBuf {
        self.dir.join(format!("{stage}.key.json"))
    }
    /// What the cache holds for `stage` against `key`, from one read of its key file.
    fn state(&self, stage: &str, key: &serde_json::Value) -> KeyState {
        let Ok(text) = std::fs::read(self.key_path(stage)) else {
            return KeyState::Absent;
        };
        let Ok(k) = serde_json::from_slice::<KeyFile>(&text) else {
            return KeyState::Stale(
                "not reusing the cached result: its key file does not parse".into(),
            );
        };
        if k.key == *key {
            return if k.complete {
                KeyState::Complete
            } else {
                KeyState::Incomplete
            };
        }
        let mut diffs = Vec::new();
        key_diff(&k.key, key, "", &mut diffs);
        let n = diffs.len();
        diffs.truncate(4);
        KeyState::Stale(format!(
            "not reusing the cached result: {} changed{}",
            diffs.join(", "),
            if n > 4 {
                format!(" (and {} more)", n - 4)
            } else {
                String::new()
            }
        ))
    }
    fn mark(&self, stage: &str, key: &serde_json::Value, complete: bool) -> Result<()> {
        std::fs::create_dir_all(&self.dir).map_err(|e| PlanError::io(&self.dir, e))?;
        let p = self.key_path(stage);
        let text = serde_json::to_vec_pretty(&KeyFile {
            key: key.clone(),
            complete,
        })
        .expect("plain data");
        planguard_util::write_atomic(&p, &text).map_err(|e| PlanError::io(&p, e.into_io()))
    }
}

/// The paths (`inputs.random_content`) at which two keys differ, depth first.
fn key_diff(old: &serde_json::Value, new: &serde_json::Value, at: &str, out: &mut Vec<String>) {
    match (old, new) {
        (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
            let names: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for n in names {
                let path = if at.is_empty() {
                    n.clone()
                } else {
                    format!("{at}.{n}")
                };
                match (a.get(n), b.get(n)) {
                    (Some(x), Some(y)) => key_diff(x, y, &path, out),
                    _ => out.push(path),
                }
            }
        }
        (a, b) if a != b => out.push(if at.is_empty() {
            "the key".into()
        } else {
            at.into()
        }),
        _ => {}
    }
}

fn json<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).expect("plain data serialises")
}

fn canon(p: &Path) -> String {
    std::fs::canonicalize(p)
        .unwrap_or_else(|_| p.to_path_buf())
        .display()
        .to_string()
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
            return Err(PlanError::Dataset {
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
        return Err(PlanError::Dataset {
            path: cfg.demos.clone(),
            message: format!(
                "episode {} is a random execution, not a demonstration: --demos needs demos (`planguard demo`, `planguard teleop`, or `data import --kind demo`)",
                ep.meta.episode_index
            ),
        });
    }
    let names = rds.info().action_labels.clone();
    if dds.info().action_labels != names {
        return Err(PlanError::Dataset {
            path: cfg.demos.clone(),
            message: format!(
                "action labels [{}] differ from the random executions' [{}]",
                dds.info().action_labels.join(", "),
                names.join(", ")
            ),
        });
    }
    if dds.info().state_names != rds.info().state_names {
        return Err(PlanError::FeatureLayout {
            context: cfg.demos.display().to_string(),
            message: "its state features differ from the random executions'".into(),
        });
    }
    let op = perception_of(&rds.info().state_names, &cfg.random)?;
    for a in &cfg.task.actions {
        if !names.iter().any(|n| n == a.kind.label()) {
            return Err(PlanError::UnknownKind {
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
        ds.fingerprint().map_err(|e| PlanError::Dataset {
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
    std::fs::create_dir_all(&cache.dir).map_err(|e| PlanError::io(&cache.dir, e))?;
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
