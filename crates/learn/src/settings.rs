//! The learning run's settings: [`LearnConfig`] and the settings of each model and stage.

use crate::*;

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

    /// The C x 3 stage categories MAML draws its tasks from, cut from `episodes` by their
    /// supervisor labels (`window` steps per window, `crops` extra crops, failed ends as
    /// `failed_ends` says); `sequence` gives an episode's input rows from its labels. `None`
    /// for no episodes. `planguard learn` and `planguard train detect-model` both build them
    /// here.
    pub fn stage_categories(
        &self,
        episodes: &[Episode],
        names: &[String],
        sequence: &dyn Fn(&Episode, &[usize]) -> Result<nn::Sequence>,
        rng: &mut nn::Rng,
    ) -> Result<Option<nn::StageCategories>> {
        if episodes.is_empty() {
            return Ok(None);
        }
        let mut frags = Vec::new();
        for ep in episodes {
            let labels = episode_labels(ep, names.len())?;
            let seq = sequence(ep, &labels)?;
            frags.extend(episode_fragments(ep, &seq, &labels, names));
        }
        nn::StageCategories::from_fragments_with(
            &frags,
            names.len(),
            self.window,
            self.crops + 1,
            rng,
            self.failed_ends,
        )
        .map(Some)
        .map_err(|e| LearnError::nn("stage categories of D_M", e))
    }
}

pub(crate) fn is_mixed(f: &nn::FailedEnds) -> bool {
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

pub(crate) fn default_true() -> bool {
    true
}

pub(crate) fn is_false(b: &bool) -> bool {
    !*b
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
    type Err = LearnError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "raw" => Ok(Self::Raw),
            "relative" => Ok(Self::Relative),
            "no-pose" | "no_pose" => Ok(Self::NoPose),
            other => Err(LearnError::InvalidArgument {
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
                        LearnError::FeatureLayout {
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
