//! Fine-tuning the meta-learned Detect Model into a per-action [`Detector`] (paper section 3.4).

use crate::data::{Normalizer, Window};
use crate::detect::DetectModel;
use crate::error::{CandleContext, NnError, Result};
use crate::infer::FastDetect;
use crate::layers::{softmax_last, Functional};
use crate::params::{axpy, value_and_grad, ParamSet};
use crate::rng::Rng;
use crate::stages::{stage_windows, windows_tensor, Fragment, Stage};
use crate::view::InputView;
use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

/// A window with its fine-tuning label: `success` is true for the end stage of a successful
/// execution of the detector's action.
#[derive(Debug, Clone)]
pub struct LabeledWindow {
    /// The window.
    pub window: Window,
    /// Positive (the action has succeeded) or negative.
    pub success: bool,
}

/// The fine-tuning set of `action` (paper section 3.4): positives are end-stage windows of
/// successful fragments of the action; negatives are its start and middle stages, every stage of
/// the other actions, and end stages of failed fragments of the action.
pub fn fine_tune_set(
    fragments: &[Fragment],
    action: usize,
    window_len: usize,
    crops: usize,
    rng: &mut Rng,
) -> Result<Vec<LabeledWindow>> {
    let mut out = Vec::new();
    for f in fragments {
        for st in Stage::ALL {
            let positive = f.action == action && st == Stage::End && f.success;
            for w in stage_windows(&f.seq, st, window_len, crops.max(1), rng)? {
                out.push(LabeledWindow {
                    window: w,
                    success: positive,
                });
            }
        }
    }
    Ok(out)
}

/// Which part of a fine-tuning set a window belongs to (see [`fine_tune_set_grouped`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum WindowGroup {
    /// End stage of a successful fragment of the detector's action.
    Positive,
    /// End stage of a *failed* fragment of the detector's action: the negatives a detector
    /// exists for, and the rarest.
    FailedEnd,
    /// Every other negative (start and middle stages, other actions).
    Other,
}

/// [`fine_tune_set`] with each window's [`WindowGroup`] (same windows, same order, same
/// random draws).
pub fn fine_tune_set_grouped(
    fragments: &[Fragment],
    action: usize,
    window_len: usize,
    crops: usize,
    rng: &mut Rng,
) -> Result<Vec<(LabeledWindow, WindowGroup)>> {
    let mut out = Vec::new();
    for f in fragments {
        for st in Stage::ALL {
            let group = match (f.action == action && st == Stage::End, f.success) {
                (true, true) => WindowGroup::Positive,
                (true, false) => WindowGroup::FailedEnd,
                _ => WindowGroup::Other,
            };
            for w in stage_windows(&f.seq, st, window_len, crops.max(1), rng)? {
                out.push((
                    LabeledWindow {
                        window: w,
                        success: group == WindowGroup::Positive,
                    },
                    group,
                ));
            }
        }
    }
    Ok(out)
}

/// Per-window loss weights: positives share half of the loss; the negatives the other half, of
/// which the [`WindowGroup::FailedEnd`] windows get `failed_share` (if there are any; 0 gives
/// the plain class-balanced weights of [`fine_tune`]).
pub fn group_weights(groups: &[WindowGroup], failed_share: f64) -> Vec<f64> {
    let count = |g: WindowGroup| groups.iter().filter(|&&x| x == g).count();
    let (np, nf, no) = (
        count(WindowGroup::Positive),
        count(WindowGroup::FailedEnd),
        count(WindowGroup::Other),
    );
    let has_neg = nf + no > 0;
    let pos_total = if np > 0 && has_neg { 0.5 } else { 1.0 };
    let neg_total = 1.0 - if np > 0 { pos_total } else { 0.0 };
    let share = failed_share.clamp(0.0, 1.0);
    groups
        .iter()
        .map(|g| match g {
            WindowGroup::Positive => pos_total / np as f64,
            WindowGroup::FailedEnd if share > 0.0 && no > 0 => neg_total * share / nf as f64,
            WindowGroup::Other if share > 0.0 && nf > 0 => neg_total * (1.0 - share) / no as f64,
            _ => neg_total / (nf + no) as f64,
        })
        .collect()
}

/// Fine-tuning settings. `Default`: 15 full-batch SGD steps of rate 0.05, threshold 0.5.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FineTuneConfig {
    /// Gradient steps (the paper converges in about 10-15).
    pub steps: usize,
    /// SGD learning rate.
    pub lr: f64,
    /// Probability of success above which a check passes.
    pub threshold: f64,
    /// Keep the weights of the step with the best held-out balanced accuracy (ties: the later
    /// step) instead of the last step's. Full-batch SGD at a meta-learned rate can end a few
    /// steps past its best, e.g. on a detector that then false-alarms on every execution; the
    /// held-out windows (demos not trained on) choose. Without held-out windows the last step
    /// is kept.
    #[serde(default)]
    pub keep_best: bool,
}

impl Default for FineTuneConfig {
    fn default() -> Self {
        Self {
            steps: 15,
            lr: 0.05,
            threshold: 0.5,
            keep_best: false,
        }
    }
}

/// Held-out performance after each fine-tuning step (index 0 = before fine-tuning): the data of
/// the paper's Figure 3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FineTuneCurve {
    /// Held-out accuracy per step.
    pub accuracy: Vec<f64>,
    /// Held-out balanced accuracy (mean of the per-class recalls) per step.
    pub balanced_accuracy: Vec<f64>,
    /// Class-balanced training loss per step.
    pub train_loss: Vec<f64>,
    /// The step whose weights the detector holds (the last one unless
    /// [`FineTuneConfig::keep_best`] chose another).
    #[serde(default)]
    pub chosen_step: usize,
}

impl FineTuneCurve {
    /// Held-out balanced accuracy at the chosen step (NaN without held-out windows).
    pub fn chosen_balanced_accuracy(&self) -> f64 {
        self.balanced_accuracy
            .get(self.chosen_step)
            .copied()
            .unwrap_or(f64::NAN)
    }
}

/// The answer of a check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DetectorVerdict {
    /// True if the action is judged successful (`probability >= threshold`).
    pub success: bool,
    /// Probability of success from the network.
    pub probability: f64,
}

/// A fine-tuned per-action failure detector: `Detector_a(s)` of the paper.
///
/// The weights are fixed at construction (a single-window fast path is built from them); build a
/// new Detector to change them.
#[derive(Debug, Clone)]
pub struct Detector {
    /// The action this detector checks (its name in the plan).
    pub action: String,
    /// Decision threshold on the success probability.
    pub threshold: f64,
    model: DetectModel,
    params: ParamSet,
    norm: Normalizer,
    view: InputView,
    fast: Option<FastDetect>,
}

impl Detector {
    /// A detector from fine-tuned weights; checks that the weights and the normalisation fit
    /// the architecture.
    pub fn new(
        action: impl Into<String>,
        model: DetectModel,
        params: ParamSet,
        norm: Normalizer,
        threshold: f64,
    ) -> Result<Self> {
        let specs = model.specs();
        if specs.len() != params.tensors.len()
            || specs
                .iter()
                .zip(&params.tensors)
                .any(|(s, t)| s.shape.as_slice() != t.dims())
        {
            return Err(NnError::Shape {
                what: "detector weights".into(),
                expected: format!("the {} tensors of the Detect Model layout", specs.len()),
                found: format!("{} tensors of other shapes", params.tensors.len()),
            });
        }
        if norm.dim() != model.config.input_dim {
            return Err(NnError::Shape {
                what: "detector normalisation".into(),
                expected: format!("{} features", model.config.input_dim),
                found: format!("{}", norm.dim()),
            });
        }
        if !(0.0..=1.0).contains(&threshold) {
            return Err(NnError::Config {
                field: "threshold",
                reason: format!("{threshold} is not in [0, 1]"),
            });
        }
        let fast = if model.dtype() == DType::F32 {
            Some(FastDetect::new(&model, &params)?)
        } else {
            None
        };
        Ok(Self {
            action: action.into(),
            threshold,
            model,
            params,
            norm,
            view: InputView::identity(),
            fast,
        })
    }

    /// The same detector reading its windows through `view` (applied before the
    /// normalisation, in [`Detector::check`] and [`Detector::check_many`]); the weights must
    /// have been fine-tuned on windows seen through the same view.
    pub fn with_view(mut self, view: InputView) -> Result<Self> {
        view.validate(self.model.config.input_dim)?;
        self.view = view;
        Ok(self)
    }

    /// The input view (identity unless set with [`Detector::with_view`]).
    pub fn view(&self) -> &InputView {
        &self.view
    }

    /// The architecture.
    pub fn model(&self) -> &DetectModel {
        &self.model
    }

    /// The fine-tuned weights.
    pub fn params(&self) -> &ParamSet {
        &self.params
    }

    /// The input normalisation.
    pub fn norm(&self) -> &Normalizer {
        &self.norm
    }

    fn check_window(&self, k: usize, w: &Window) -> Result<()> {
        let c = &self.model.config;
        if w.len != c.window_len || w.dim != c.input_dim || w.data.len() != w.len * w.dim {
            return Err(NnError::Shape {
                what: format!("window {k} given to detector '{}'", self.action),
                expected: format!("{} x {}", c.window_len, c.input_dim),
                found: format!("{} x {} ({} values)", w.len, w.dim, w.data.len()),
            });
        }
        crate::data::check_finite(&w.data, "window given to a detector")
    }

    fn verdict(&self, p: f64) -> DetectorVerdict {
        DetectorVerdict {
            success: p >= self.threshold,
            probability: p,
        }
    }

    /// Checks one window (the end stage of an execution, see [`crate::stage_window`]).
    pub fn check(&self, window: &Window) -> Result<DetectorVerdict> {
        self.check_window(0, window)?;
        match &self.fast {
            Some(f) => {
                let seen = self.view.view(window)?;
                Ok(self.verdict(f.probabilities(&self.norm.apply(&seen.data))[1] as f64))
            }
            None => Ok(self.check_many(std::slice::from_ref(window))?[0]),
        }
    }

    /// Checks several windows in one batch (through candle).
    pub fn check_many(&self, windows: &[Window]) -> Result<Vec<DetectorVerdict>> {
        let mut seen = Vec::with_capacity(windows.len());
        for (k, w) in windows.iter().enumerate() {
            self.check_window(k, w)?;
            seen.push(self.view.view(w)?);
        }
        let refs: Vec<&Window> = seen.iter().map(|w| w.as_ref()).collect();
        let probs = success_probabilities(&self.model, &self.params.tensors, &refs, &self.norm)?;
        Ok(probs.into_iter().map(|p| self.verdict(p)).collect())
    }
}

fn success_probabilities(
    model: &DetectModel,
    params: &[Tensor],
    windows: &[&Window],
    norm: &Normalizer,
) -> Result<Vec<f64>> {
    let x = windows_tensor(windows, norm, model.dtype())?;
    let p = softmax_last(&model.forward(params, &x)?)?;
    p.narrow(1, 1, 1)
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.to_dtype(DType::F64))
        .and_then(|t| t.to_vec1::<f64>())
        .ctx("reading probabilities")
}

/// Class-balanced cross-entropy: the mean loss over positives and over negatives, averaged, so a
/// handful of positives is not drowned by the negatives.
fn balanced_loss(logits: &Tensor, y: &Tensor, weights: &Tensor) -> Result<Tensor> {
    let lsm = candle_nn::ops::log_softmax(logits, 1).ctx("balanced loss")?;
    lsm.gather(&y.unsqueeze(1)?, 1)
        .and_then(|t| t.squeeze(1))
        .and_then(|t| (t * weights)?.sum_all())
        .and_then(|t| t.neg())
        .ctx("balanced loss")
}

fn labels_and_weights(data: &[LabeledWindow], dtype: DType) -> Result<(Tensor, Tensor)> {
    let pos = data.iter().filter(|d| d.success).count();
    let neg = data.len() - pos;
    let y: Vec<u32> = data.iter().map(|d| u32::from(d.success)).collect();
    let classes = (pos > 0) as usize + (neg > 0) as usize;
    let w: Vec<f64> = data
        .iter()
        .map(|d| 1.0 / (classes as f64 * if d.success { pos } else { neg } as f64))
        .collect();
    let n = data.len();
    Ok((
        Tensor::from_vec(y, n, &Device::Cpu).ctx("labels")?,
        Tensor::from_vec(w, n, &Device::Cpu)
            .and_then(|t| t.to_dtype(dtype))
            .ctx("weights")?,
    ))
}

fn scores(
    model: &DetectModel,
    params: &[Tensor],
    data: &[LabeledWindow],
    norm: &Normalizer,
    thr: f64,
) -> Result<(f64, f64)> {
    let refs: Vec<&Window> = data.iter().map(|d| &d.window).collect();
    let p = success_probabilities(model, params, &refs, norm)?;
    let (mut tp, mut tn, mut np, mut nn) = (0usize, 0usize, 0usize, 0usize);
    for (pr, d) in p.iter().zip(data) {
        let said = *pr >= thr;
        if d.success {
            np += 1;
            tp += usize::from(said);
        } else {
            nn += 1;
            tn += usize::from(!said);
        }
    }
    let acc = (tp + tn) as f64 / data.len().max(1) as f64;
    let recalls: Vec<f64> = [(tp, np), (tn, nn)]
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(k, n)| *k as f64 / *n as f64)
        .collect();
    let bal = recalls.iter().sum::<f64>() / recalls.len().max(1) as f64;
    Ok((acc, bal))
}

/// Fine-tunes the meta-learned weights on `train` with full-batch SGD and class-balanced
/// cross-entropy, recording the held-out curve after every step; returns the Detector after the
/// last step.
pub fn fine_tune(
    model: &DetectModel,
    meta_params: &ParamSet,
    norm: &Normalizer,
    train: &[LabeledWindow],
    heldout: &[LabeledWindow],
    cfg: &FineTuneConfig,
    action: &str,
) -> Result<(Detector, FineTuneCurve)> {
    if train.is_empty() {
        return Err(NnError::Empty {
            what: format!("fine-tuning set of detector '{action}'"),
        });
    }
    if !train.iter().any(|d| d.success) {
        return Err(NnError::Empty {
            what: format!("positive (successful end-stage) windows for detector '{action}'"),
        });
    }
    let (y, w) = labels_and_weights(train, model.dtype())?;
    fine_tune_inner(model, meta_params, norm, train, y, w, heldout, cfg, action)
}

/// [`fine_tune`] with explicit per-window loss weights (e.g. [`group_weights`]); they must be
/// finite, non-negative and one per training window.
#[allow(clippy::too_many_arguments)]
pub fn fine_tune_weighted(
    model: &DetectModel,
    meta_params: &ParamSet,
    norm: &Normalizer,
    train: &[LabeledWindow],
    weights: &[f64],
    heldout: &[LabeledWindow],
    cfg: &FineTuneConfig,
    action: &str,
) -> Result<(Detector, FineTuneCurve)> {
    if weights.len() != train.len() {
        return Err(NnError::Shape {
            what: format!("loss weights of detector '{action}'"),
            expected: format!("{} (one per training window)", train.len()),
            found: format!("{}", weights.len()),
        });
    }
    if let Some(i) = weights.iter().position(|w| !w.is_finite() || *w < 0.0) {
        return Err(NnError::Config {
            field: "weights",
            reason: format!("weight {i} is {}", weights[i]),
        });
    }
    let (y, _) = labels_and_weights(train, model.dtype())?;
    let n = weights.len();
    let w = Tensor::from_vec(weights.to_vec(), n, &Device::Cpu)
        .and_then(|t| t.to_dtype(model.dtype()))
        .ctx("weights")?;
    fine_tune_inner(model, meta_params, norm, train, y, w, heldout, cfg, action)
}

#[allow(clippy::too_many_arguments)]
fn fine_tune_inner(
    model: &DetectModel,
    meta_params: &ParamSet,
    norm: &Normalizer,
    train: &[LabeledWindow],
    y: Tensor,
    w: Tensor,
    heldout: &[LabeledWindow],
    cfg: &FineTuneConfig,
    action: &str,
) -> Result<(Detector, FineTuneCurve)> {
    if train.is_empty() {
        return Err(NnError::Empty {
            what: format!("fine-tuning set of detector '{action}'"),
        });
    }
    if !train.iter().any(|d| d.success) {
        return Err(NnError::Empty {
            what: format!("positive (successful end-stage) windows for detector '{action}'"),
        });
    }
    let refs: Vec<&Window> = train.iter().map(|d| &d.window).collect();
    let x = windows_tensor(&refs, norm, model.dtype())?;
    let mut params = meta_params.tensors.clone();
    let mut curve = FineTuneCurve {
        accuracy: Vec::new(),
        balanced_accuracy: Vec::new(),
        train_loss: Vec::new(),
        chosen_step: cfg.steps,
    };
    // (balanced accuracy, step, weights) of the best step so far, with `keep_best`.
    let mut best: Option<(f64, usize, Vec<Tensor>)> = None;
    for step in 0..=cfg.steps {
        let (loss, g) = value_and_grad(&params, |p| balanced_loss(&model.forward(p, &x)?, &y, &w))?;
        if !heldout.is_empty() {
            let (a, b) = scores(model, &params, heldout, norm, cfg.threshold)?;
            curve.accuracy.push(a);
            curve.balanced_accuracy.push(b);
            if cfg.keep_best && best.as_ref().is_none_or(|(bb, _, _)| b >= *bb) {
                best = Some((b, step, params.clone()));
            }
        }
        curve.train_loss.push(loss);
        if step < cfg.steps {
            params = axpy(&params, -cfg.lr, &g)?;
        }
    }
    if let Some((_, step, p)) = best {
        curve.chosen_step = step;
        params = p;
    }
    let det = Detector::new(
        action,
        model.clone(),
        meta_params.with_tensors(params),
        norm.clone(),
        cfg.threshold,
    )?;
    Ok((det, curve))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_weights_balance_classes_and_give_failed_ends_their_share() {
        use WindowGroup::*;
        let g = [Positive, Positive, FailedEnd, Other, Other, Other, Other];
        // Plain class balance: each class half the loss, negatives alike.
        let w = group_weights(&g, 0.0);
        assert!((w[0] - 0.25).abs() < 1e-12);
        assert!(w[2..].iter().all(|x| (x - 0.1).abs() < 1e-12));
        // A share of 0.4: the one failed end gets 0.5 * 0.4, the others 0.5 * 0.6 / 4.
        let w = group_weights(&g, 0.4);
        assert!((w[2] - 0.2).abs() < 1e-12);
        assert!(w[3..].iter().all(|x| (x - 0.075).abs() < 1e-12));
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // No failed ends: the share has nothing to go to, plain balance.
        let w = group_weights(&[Positive, Other, Other], 0.4);
        assert_eq!(w, vec![0.5, 0.25, 0.25]);
    }
}
