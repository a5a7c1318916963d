//! The Action Model (paper section 3.2): a bidirectional LSTM that labels sliding windows of a
//! trajectory, and the per-step vote that turns window labels into action fragments.

use crate::data::{pad_to, window_starts, Normalizer, Sequence};
use crate::decode::{decode_votes, vote_counts, Decoding};
use crate::error::{CandleContext, NnError, Result};
use crate::layers::{linear, Functional, Loss};
use crate::params::{init_params, value_and_grad, Adam, Init, ParamSet, ParamSpec};
use crate::rng::Rng;
use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

/// Sizes of the Action Model. `Default` is the project's setting (hidden 64, window 30, stride
/// 5); set `input_dim` and `num_classes` from the data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionModelConfig {
    /// Features per step.
    pub input_dim: usize,
    /// LSTM hidden size per direction.
    pub hidden: usize,
    /// Number of action labels C.
    pub num_classes: usize,
    /// Window width l (steps).
    pub window_len: usize,
    /// Stride between training windows.
    pub stride: usize,
    /// Stride between windows when labelling a trajectory (1 = every window votes, as in the paper).
    pub inference_stride: usize,
}

impl Default for ActionModelConfig {
    fn default() -> Self {
        Self {
            input_dim: 24,
            hidden: 64,
            num_classes: 4,
            window_len: 30,
            stride: 5,
            inference_stride: 1,
        }
    }
}

impl ActionModelConfig {
    /// Checks that the sizes are usable.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("input_dim", self.input_dim),
            ("hidden", self.hidden),
            ("window_len", self.window_len),
            ("stride", self.stride),
            ("inference_stride", self.inference_stride),
        ] {
            if v == 0 {
                return Err(NnError::Config {
                    field,
                    reason: "must be > 0".into(),
                });
            }
        }
        if self.num_classes < 2 {
            return Err(NnError::Config {
                field: "num_classes",
                reason: "need at least 2 action labels".into(),
            });
        }
        // A window (padded to `window_len`) and the gates are window_len x max(input_dim,
        // 4 hidden): a config read from a file cannot ask for gigabytes.
        let width = self.input_dim.max(self.hidden.saturating_mul(4));
        if self.window_len.saturating_mul(width) > crate::detect::MAX_WINDOW_ELEMENTS
            || self.num_classes > 1 << 16
        {
            return Err(NnError::Config {
                field: "window_len",
                reason: format!(
                    "window_len {} x max(input_dim {}, 4 hidden {}) (or {} classes) is beyond \
                     any usable model",
                    self.window_len, self.input_dim, self.hidden, self.num_classes
                ),
            });
        }
        Ok(())
    }
}

/// The BiLSTM architecture. Both directions run as one batched recurrence (a `[2, B, H]` state
/// and one fused `[H, 4H]` gate matmul per direction per step); the window's class comes from the
/// time-mean of both directions' hidden states.
#[derive(Debug, Clone)]
pub struct ActionModel {
    /// Sizes.
    pub config: ActionModelConfig,
    dtype: DType,
}

impl ActionModel {
    /// Builds the architecture.
    pub fn new(config: ActionModelConfig, dtype: DType) -> Result<Self> {
        config.validate()?;
        Ok(Self { config, dtype })
    }

    /// Parameter layout: `lstm.w_ih` `[2, F, 4H]`, `lstm.w_hh` `[2, H, 4H]`, `lstm.b`
    /// `[2, 1, 4H]` (gate order i, f, o, g; direction 0 forward, 1 backward), `head.w` `[2H, C]`,
    /// `head.b` `[C]`.
    pub fn specs(&self) -> Vec<ParamSpec> {
        let c = &self.config;
        let (f, h) = (c.input_dim, c.hidden);
        let u = Init::Uniform(1.0 / (h as f64).sqrt());
        vec![
            ParamSpec {
                name: "lstm.w_ih".into(),
                shape: vec![2, f, 4 * h],
                init: u,
            },
            ParamSpec {
                name: "lstm.w_hh".into(),
                shape: vec![2, h, 4 * h],
                init: u,
            },
            ParamSpec {
                name: "lstm.b".into(),
                shape: vec![2, 1, 4 * h],
                init: u,
            },
            ParamSpec {
                name: "head.w".into(),
                shape: vec![2 * h, c.num_classes],
                init: Init::Uniform(1.0 / (2.0 * h as f64).sqrt()),
            },
            ParamSpec {
                name: "head.b".into(),
                shape: vec![c.num_classes],
                init: Init::Const(0.0),
            },
        ]
    }
}

impl Functional for ActionModel {
    /// `x`: `[B, S, input_dim]` (normalised) -> logits `[B, num_classes]`.
    fn forward(&self, p: &[Tensor], x: &Tensor) -> Result<Tensor> {
        let (b, s, f) = x.dims3().ctx("Action Model input")?;
        let h = self.config.hidden;
        if f != self.config.input_dim || s == 0 {
            return Err(NnError::Shape {
                what: "Action Model input".into(),
                expected: format!("[B, S > 0, {}]", self.config.input_dim),
                found: format!("{:?}", x.dims()),
            });
        }
        let rev: Vec<u32> = (0..s as u32).rev().collect();
        let rev = Tensor::from_vec(rev, s, &Device::Cpu).ctx("BiLSTM")?;
        let x_rev = x.index_select(&rev, 1).ctx("BiLSTM reverse")?;
        // The inputs are data (not tracked), so slicing them per step is free in the backward
        // pass; slicing a tracked all-steps projection instead would make every step's backward
        // materialise a gradient of the full [2, B, S, 4H] projection.
        // A column of ones appended to the inputs folds the bias into the input matmul (so its
        // gradient is part of one gemm instead of a strided sum over the batch).
        let ones = Tensor::ones((b, s, 1), x.dtype(), x.device()).ctx("BiLSTM input")?;
        let x2 = Tensor::stack(
            &[
                Tensor::cat(&[x, &ones], 2).ctx("BiLSTM input")?,
                Tensor::cat(&[&x_rev, &ones], 2).ctx("BiLSTM input")?,
            ],
            0,
        )
        .ctx("BiLSTM input")?
        .detach();
        let w_in = Tensor::cat(&[&p[0], &p[2]], 1).ctx("BiLSTM weights")?;
        let sum = if self.dtype == DType::F32 {
            // One op for the whole recurrence (hand-written BPTT), and the input projection of
            // every step as one matmul.
            let xw = x2
                .reshape((2, b * s, f + 1))
                .and_then(|t| t.matmul(&w_in))
                .and_then(|t| t.reshape((2, b, s, 4 * h)))
                .ctx("BiLSTM input projection")?;
            crate::lstm_layer::bilstm_sum(&xw, &p[1]).ctx("BiLSTM recurrence")?
        } else {
            cell_recurrence(&x2, &w_in, &p[1], b, s, h)?
        };
        let pooled = sum
            .affine(1.0 / s as f64, 0.0)
            .and_then(|t| t.transpose(0, 1))
            .and_then(|t| t.contiguous())
            .and_then(|t| t.reshape((b, 2 * h)))
            .ctx("BiLSTM pooling")?;
        linear(&pooled, &p[3], &p[4])
    }

    fn dtype(&self) -> DType {
        self.dtype
    }
}

/// The recurrence step by step with the fused cell op (any float dtype; the reference the
/// whole-sequence op is tested against). Returns the sum over steps of the hidden states.
fn cell_recurrence(
    x2: &Tensor,
    w_in: &Tensor,
    w_hh: &Tensor,
    b: usize,
    s: usize,
    h: usize,
) -> Result<Tensor> {
    let p1 = w_hh;
    let mut hs: Option<Tensor> = None;
    let mut cs: Option<Tensor> = None;
    let mut sum: Option<Tensor> = None;
    for t in 0..s {
        let xt = x2
            .narrow(2, t, 1)
            .and_then(|v| v.squeeze(2))
            .and_then(|v| v.contiguous())
            .ctx("BiLSTM step")?;
        let xg = xt.matmul(w_in).ctx("BiLSTM gates")?;
        let gates = match &hs {
            Some(hp) => (xg + hp.matmul(p1)?).ctx("BiLSTM gates")?,
            None => xg,
        };
        let c_prev = match &cs {
            Some(cp) => cp.clone(),
            None => Tensor::zeros((2, b, h), gates.dtype(), gates.device()).ctx("BiLSTM cell")?,
        };
        let hc = crate::lstm_cell::lstm_cell(&gates, &c_prev, h).ctx("BiLSTM cell")?;
        let hn = hc.narrow(2, 0, h).ctx("BiLSTM cell")?;
        let c = hc.narrow(2, h, h).ctx("BiLSTM cell")?;
        sum = Some(match sum {
            Some(acc) => (acc + &hn).ctx("BiLSTM pooling")?,
            None => hn.clone(),
        });
        hs = Some(hn);
        cs = Some(c);
    }
    sum.ok_or_else(|| NnError::Empty {
        what: "BiLSTM input (no steps)".into(),
    })
}

/// A trajectory with one action label per step (the Action Model's training data, D_M).
#[derive(Debug, Clone)]
pub struct LabeledSequence {
    /// The observations.
    pub seq: Sequence,
    /// One label in `0..C` per step.
    pub labels: Vec<usize>,
}

/// Supervised training settings. `Default` is a sensible start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionTrainConfig {
    /// Maximum epochs over the training windows.
    pub epochs: usize,
    /// Windows per gradient step.
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Fraction of sequences held out for validation (0 = none; at least one sequence is kept
    /// for training).
    pub val_fraction: f64,
    /// Stop after this many epochs without a better validation frame accuracy.
    pub patience: usize,
    /// Seed of initialisation, split and shuffling.
    pub seed: u64,
}

impl Default for ActionTrainConfig {
    fn default() -> Self {
        Self {
            epochs: 30,
            batch_size: 32,
            lr: 3e-3,
            val_fraction: 0.2,
            patience: 5,
            seed: 0,
        }
    }
}

/// What one epoch did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochReport {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Mean training cross-entropy.
    pub train_loss: f64,
    /// Frame accuracy (after the vote) on the validation sequences (training ones if none held out).
    pub val_frame_accuracy: f64,
    /// True if this epoch's weights are the best so far (and are the ones kept).
    pub improved: bool,
}

/// A trained Action Model: architecture, weights and the input normalisation.
#[derive(Debug, Clone)]
pub struct TrainedActionModel {
    /// Architecture.
    pub model: ActionModel,
    /// Weights.
    pub params: ParamSet,
    /// Input standardisation fitted on the training data.
    pub norm: Normalizer,
}

fn validate_labeled(data: &[LabeledSequence], cfg: &ActionModelConfig) -> Result<()> {
    if data.is_empty() {
        return Err(NnError::Empty {
            what: "Action Model training data".into(),
        });
    }
    for (k, d) in data.iter().enumerate() {
        if d.seq.dim != cfg.input_dim {
            return Err(NnError::Shape {
                what: format!("sequence {k}"),
                expected: format!("{} features", cfg.input_dim),
                found: format!("{}", d.seq.dim),
            });
        }
        if d.seq.is_empty() || d.labels.len() != d.seq.len() {
            return Err(NnError::Shape {
                what: format!("labels of sequence {k}"),
                expected: format!("{} labels (one per step, > 0)", d.seq.len()),
                found: format!("{}", d.labels.len()),
            });
        }
        if let Some(&label) = d.labels.iter().find(|&&l| l >= cfg.num_classes) {
            return Err(NnError::Label {
                what: format!("sequence {k}"),
                label,
                num_classes: cfg.num_classes,
            });
        }
    }
    Ok(())
}

/// Majority label of a window; ties go to the label at the window centre, then the smallest.
fn window_label(labels: &[usize], num_classes: usize) -> usize {
    let mut counts = vec![0usize; num_classes];
    for &l in labels {
        counts[l] += 1;
    }
    let best = *counts.iter().max().unwrap_or(&0);
    let centre = labels[labels.len() / 2];
    if counts[centre] == best {
        centre
    } else {
        counts.iter().position(|&c| c == best).unwrap_or(0)
    }
}

/// Stacks windows `(seq index, start)` of normalised, padded sequences into `[B, l, F]`.
fn batch_tensor(
    seqs: &[Sequence],
    items: &[(usize, usize)],
    l: usize,
    dtype: DType,
) -> Result<Tensor> {
    let f = seqs[0].dim;
    let mut buf = Vec::with_capacity(items.len() * l * f);
    for &(k, s) in items {
        buf.extend_from_slice(&seqs[k].data[s * f..(s + l) * f]);
    }
    Tensor::from_vec(buf, (items.len(), l, f), &Device::Cpu)
        .and_then(|t| t.to_dtype(dtype))
        .ctx("building a batch")
}

/// Trains an Action Model on labelled trajectories.
///
/// Sequences are split (seeded) into training and validation; windows of width `window_len` and
/// stride `stride` are labelled by majority; Adam minimises cross-entropy; after each epoch the
/// validation frame accuracy (after the per-step vote) decides early stopping, and the best
/// weights are returned. `init` resumes from earlier weights (Adam restarts). `on_epoch` sees
/// every report and the best model so far (for progress bars and checkpoints).
pub fn train_action_model(
    config: ActionModelConfig,
    data: &[LabeledSequence],
    tc: &ActionTrainConfig,
    init: Option<&TrainedActionModel>,
    on_epoch: &mut dyn FnMut(&EpochReport, &TrainedActionModel),
) -> Result<(TrainedActionModel, Vec<EpochReport>)> {
    validate_labeled(data, &config)?;
    if tc.batch_size == 0 {
        return Err(NnError::Config {
            field: "batch_size",
            reason: "must be > 0".into(),
        });
    }
    if !(0.0..1.0).contains(&tc.val_fraction) {
        return Err(NnError::Config {
            field: "val_fraction",
            reason: format!(
                "{} is not a share in [0, 1): at least one sequence must be left to train on",
                tc.val_fraction
            ),
        });
    }
    let model = ActionModel::new(config.clone(), DType::F32)?;
    let mut rng = Rng::new(tc.seed);
    let mut order: Vec<usize> = (0..data.len()).collect();
    rng.shuffle(&mut order);
    let n_val = ((data.len() as f64 * tc.val_fraction).round() as usize).min(data.len() - 1);
    let (val_idx, train_idx) = order.split_at(n_val);
    let norm = match init {
        Some(m) => m.norm.clone(),
        None => Normalizer::fit(
            train_idx.iter().map(|&k| &data[k].seq.data[..]),
            config.input_dim,
        )?,
    };
    let l = config.window_len;
    let mut seqs = Vec::new();
    let mut items = Vec::new();
    let mut targets = Vec::new();
    for &k in train_idx {
        let d = &data[k];
        let n = Sequence {
            data: norm.apply(&d.seq.data),
            dim: d.seq.dim,
        };
        let padded = pad_to(&n, l);
        let mut labels = d.labels.clone();
        let last = *labels.last().expect("validated non-empty");
        labels.resize(padded.len(), last);
        let si = seqs.len();
        for s in window_starts(padded.len(), l, config.stride) {
            items.push((si, s));
            targets.push(window_label(&labels[s..s + l], config.num_classes) as u32);
        }
        seqs.push(padded);
    }
    let val: Vec<&LabeledSequence> = if val_idx.is_empty() {
        train_idx.iter().map(|&k| &data[k]).collect()
    } else {
        val_idx.iter().map(|&k| &data[k]).collect()
    };
    let mut current = match init {
        Some(m) => m.params.clone(),
        None => init_params(&model.specs(), DType::F32, &mut rng)?,
    };
    let mut best = TrainedActionModel {
        model: model.clone(),
        params: current.clone(),
        norm: norm.clone(),
    };
    let mut best_acc = f64::NEG_INFINITY;
    let mut since_best = 0;
    let mut opt = Adam::new(tc.lr);
    opt.clip_norm = Some(5.0);
    let mut reports = Vec::new();
    let mut perm: Vec<usize> = (0..items.len()).collect();
    for epoch in 1..=tc.epochs {
        rng.shuffle(&mut perm);
        let mut loss_sum = 0.0;
        let mut batches = 0;
        for chunk in perm.chunks(tc.batch_size) {
            let its: Vec<(usize, usize)> = chunk.iter().map(|&i| items[i]).collect();
            let x = batch_tensor(&seqs, &its, l, DType::F32)?;
            let y: Vec<u32> = chunk.iter().map(|&i| targets[i]).collect();
            let y = Tensor::from_vec(y, chunk.len(), &Device::Cpu).ctx("labels")?;
            let (loss, grads) = value_and_grad(&current.tensors, |p| {
                Loss::CrossEntropy.compute(&model.forward(p, &x)?, &y)
            })?;
            opt.step(&mut current.tensors, &grads)?;
            loss_sum += loss;
            batches += 1;
        }
        let candidate = TrainedActionModel {
            model: model.clone(),
            params: current.clone(),
            norm: norm.clone(),
        };
        let mut correct = 0usize;
        let mut total = 0usize;
        for v in &val {
            let pred = candidate.label_steps(&v.seq)?;
            correct += pred.iter().zip(&v.labels).filter(|(a, b)| a == b).count();
            total += v.labels.len();
        }
        let acc = correct as f64 / total.max(1) as f64;
        let improved = acc > best_acc;
        if improved {
            best_acc = acc;
            best = candidate;
            since_best = 0;
        } else {
            since_best += 1;
        }
        let report = EpochReport {
            epoch,
            train_loss: loss_sum / batches.max(1) as f64,
            val_frame_accuracy: acc,
            improved,
        };
        on_epoch(&report, &best);
        reports.push(report);
        if since_best >= tc.patience.max(1) {
            break;
        }
    }
    Ok((best, reports))
}

impl TrainedActionModel {
    /// Window-level class probabilities for every window start of `inference_stride` over the
    /// (normalised, padded) sequence: returns the starts and the argmax label of each window.
    fn window_predictions(&self, seq: &Sequence) -> Result<(Vec<usize>, Vec<usize>, usize)> {
        let c = &self.model.config;
        if seq.dim != c.input_dim {
            return Err(NnError::Shape {
                what: "sequence to segment".into(),
                expected: format!("{} features", c.input_dim),
                found: format!("{}", seq.dim),
            });
        }
        if seq.is_empty() {
            return Err(NnError::Empty {
                what: "sequence to segment".into(),
            });
        }
        crate::data::check_finite(&seq.data, "sequence to segment")?;
        let n = Sequence {
            data: self.norm.apply(&seq.data),
            dim: seq.dim,
        };
        let padded = pad_to(&n, c.window_len);
        let starts = window_starts(padded.len(), c.window_len, c.inference_stride);
        let seqs = [padded];
        let mut labels = Vec::with_capacity(starts.len());
        for chunk in starts.chunks(256) {
            let items: Vec<(usize, usize)> = chunk.iter().map(|&s| (0, s)).collect();
            let x = batch_tensor(&seqs, &items, c.window_len, self.model.dtype())?;
            let logits = self.model.forward(&self.params.tensors, &x)?;
            let am = logits
                .argmax(1)
                .and_then(|t| t.to_vec1::<u32>())
                .ctx("window labels")?;
            labels.extend(am.into_iter().map(|v| v as usize));
        }
        Ok((starts, labels, seqs[0].len()))
    }

    /// One label per step of `seq` by the paper's vote: each step takes the label most often
    /// predicted by the windows covering it (ties to the smallest label).
    pub fn label_steps(&self, seq: &Sequence) -> Result<Vec<usize>> {
        let c = &self.model.config;
        let (starts, labels, padded_len) = self.window_predictions(seq)?;
        Ok(vote(&starts, &labels, c.window_len, padded_len, c.num_classes)[..seq.len()].to_vec())
    }

    /// One label per step of `seq` read off the same votes by `decoding` (Viterbi with a
    /// switching penalty, a minimum segment duration; see [`crate::Decoding`]), against the
    /// over-segmentation of the plain vote. The default decoding gives exactly
    /// [`Self::label_steps`]. Only the sequence's own steps are decoded (not the padding).
    pub fn label_steps_with(&self, seq: &Sequence, decoding: &Decoding) -> Result<Vec<usize>> {
        decoding.validate()?;
        if decoding.is_vote() {
            return self.label_steps(seq);
        }
        let c = &self.model.config;
        let (starts, labels, padded_len) = self.window_predictions(seq)?;
        let mut counts = vote_counts(&starts, &labels, c.window_len, padded_len, c.num_classes);
        counts.truncate(seq.len() * c.num_classes);
        decode_votes(&counts, c.num_classes, decoding)
    }
}

/// The per-step vote (paper eq. in section 3.2): step i takes the most frequent label among the
/// windows `[start, start + width)` that contain it (ties to the smallest label).
pub fn vote(
    starts: &[usize],
    labels: &[usize],
    width: usize,
    len: usize,
    num_classes: usize,
) -> Vec<usize> {
    let counts = crate::decode::vote_counts(starts, labels, width, len, num_classes);
    crate::decode::argmax_steps(&counts, num_classes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_asking_for_gigabytes_is_an_error() {
        let cfg = ActionModelConfig {
            input_dim: 3,
            hidden: 4,
            num_classes: 4,
            window_len: 1 << 40,
            stride: 3,
            inference_stride: 1,
        };
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("window_len") && e.contains("beyond"), "{e}");
    }

    #[test]
    fn vote_resolves_a_boundary_from_window_majorities() {
        // 10 steps, true boundary at 5, width 4 stride 1, windows labelled by majority.
        let truth: Vec<usize> = (0..10).map(|t| usize::from(t >= 5)).collect();
        let starts = window_starts(10, 4, 1);
        let labels: Vec<usize> = starts
            .iter()
            .map(|&s| window_label(&truth[s..s + 4], 2))
            .collect();
        assert_eq!(vote(&starts, &labels, 4, 10, 2), truth);
    }

    #[test]
    fn window_label_is_the_majority() {
        assert_eq!(window_label(&[0, 1, 1, 2], 3), 1);
        assert_eq!(window_label(&[2, 2, 0, 0], 3), 0);
    }

    #[test]
    fn forward_shape_and_wrong_feature_count() {
        let cfg = ActionModelConfig {
            input_dim: 3,
            hidden: 4,
            num_classes: 3,
            window_len: 6,
            stride: 2,
            inference_stride: 1,
        };
        let m = ActionModel::new(cfg, DType::F32).unwrap();
        let p = init_params(&m.specs(), DType::F32, &mut Rng::new(0)).unwrap();
        let x = Tensor::zeros((5, 6, 3), DType::F32, &Device::Cpu).unwrap();
        assert_eq!(m.forward(&p.tensors, &x).unwrap().dims(), &[5, 3]);
        let bad = Tensor::zeros((5, 6, 2), DType::F32, &Device::Cpu).unwrap();
        assert!(m.forward(&p.tensors, &bad).is_err());
    }
}
