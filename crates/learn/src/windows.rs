//! The windows detectors and monitors are fine-tuned on: views, normalisation, augmentation.

use crate::*;

/// One action kind's online-monitor windows (viewed): training and held-out, and the
/// normaliser, built before the kinds are fine-tuned in parallel.
pub(crate) struct MonitorWindows {
    pub(crate) set: Vec<nn::LabeledWindow>,
    pub(crate) held: Vec<nn::LabeledWindow>,
    pub(crate) norm: nn::Normalizer,
}

/// One action kind's fine-tuning windows (viewed) and the normaliser, built before the kinds
/// are fine-tuned in parallel.
pub(crate) struct KindWindows {
    pub(crate) kind: ActionKind,
    pub(crate) act: usize,
    pub(crate) windows: DetectorWindows,
    pub(crate) norm: nn::Normalizer,
}

/// The windows one Detector is fine-tuned on: training windows with their demo groups (which
/// [`nn::group_weights`] weighs), and held-out windows (the curve, `keep_best`).
///
/// `planguard learn` and `planguard train detector` both cut them with [`detector_windows`]
/// and fine-tune on them with [`fine_tune_detector`], so the two cannot drift apart.
#[derive(Debug, Clone)]
pub struct DetectorWindows {
    /// The training windows.
    pub train: Vec<nn::LabeledWindow>,
    /// Each training window's group, one per window.
    pub groups: Vec<nn::WindowGroup>,
    /// The held-out windows.
    pub held: Vec<nn::LabeledWindow>,
}

impl DetectorWindows {
    /// How many training windows are positive (successful end stages).
    pub fn train_positives(&self) -> usize {
        self.train.iter().filter(|w| w.success).count()
    }

    /// How many held-out windows are positive.
    pub fn held_positives(&self) -> usize {
        self.held.iter().filter(|w| w.success).count()
    }
}

/// Action `act`'s fine-tuning windows, all `wl` steps long, drawn from `rng` in this order:
/// the demo fragments' (`train`) with `crops` extra random crops per stage, D_M's fragments'
/// (`dm`, may be empty) with none (they are many already), then the held-out fragments' with
/// none. `what` names the Detector in errors.
#[allow(clippy::too_many_arguments)]
pub fn detector_windows(
    train: &[nn::Fragment],
    dm: &[nn::Fragment],
    held: &[nn::Fragment],
    act: usize,
    wl: usize,
    crops: usize,
    rng: &mut nn::Rng,
    what: &str,
) -> Result<DetectorWindows> {
    let mut grouped = nn::fine_tune_set_grouped(train, act, wl, crops + 1, rng)
        .map_err(|e| LearnError::nn(format!("fine-tuning set of `{what}`"), e))?;
    grouped.extend(
        nn::fine_tune_set_grouped(dm, act, wl, 1, rng)
            .map_err(|e| LearnError::nn(format!("D_M fine-tuning set of `{what}`"), e))?,
    );
    let (train, groups) = grouped.into_iter().unzip();
    let held = nn::fine_tune_set(held, act, wl, 1, rng)
        .map_err(|e| LearnError::nn(format!("held-out set of `{what}`"), e))?;
    Ok(DetectorWindows {
        train,
        groups,
        held,
    })
}

/// Fine-tunes one Detector of action `action` from the meta-learned Detect Model on `w`,
/// normalised by `norm`: the loss weighs the windows by [`nn::group_weights`] with
/// `failed_share` of the negatives' weight on failed end stages, or (at 0) by plain class
/// balance ([`nn::fine_tune`]).
pub fn fine_tune_detector(
    meta: &nn::MetaDetectModel,
    norm: &nn::Normalizer,
    w: &DetectorWindows,
    failed_share: f64,
    ft: &nn::FineTuneConfig,
    action: &str,
) -> nn::Result<(nn::Detector, nn::FineTuneCurve)> {
    if failed_share > 0.0 {
        let weights = nn::group_weights(&w.groups, failed_share);
        nn::fine_tune_weighted(
            &meta.model,
            &meta.params,
            norm,
            &w.train,
            &weights,
            &w.held,
            ft,
            action,
        )
    } else {
        nn::fine_tune(
            &meta.model,
            &meta.params,
            norm,
            &w.train,
            &w.held,
            ft,
            action,
        )
    }
}

/// The normalisation of a detector reading `view`: the meta-model's if it was pre-trained on
/// the same view, else the meta-model's with the view's features refitted on `train`.
pub(crate) fn view_norm(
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
        .map_err(|e| LearnError::nn("detector view normalisation", e))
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
pub(crate) struct AugmentFeatures {
    pub(crate) arm: Vec<usize>,
    pub(crate) torso: Vec<usize>,
    pub(crate) fingers: Vec<usize>,
}

impl AugmentFeatures {
    pub(crate) fn of(names: &[String]) -> Self {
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
pub(crate) fn augment_window(w: &nn::Window, f: &AugmentFeatures, rng: &mut nn::Rng) -> nn::Window {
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
pub(crate) fn view_all(view: &nn::InputView, windows: &mut [nn::LabeledWindow]) -> Result<()> {
    for w in windows {
        w.window = view
            .apply(&w.window)
            .map_err(|e| LearnError::nn("detector view", e))?;
    }
    Ok(())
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
