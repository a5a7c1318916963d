//! Beyond the paper: a failure detector that needs no failure data. An autoencoder learns what
//! the end of a *successful* action looks like; its reconstruction error is the anomaly score,
//! and the threshold is the split-conformal quantile of the scores of held-out successful
//! windows, so that at most `alpha` of successful ends alarm. This is the line of work of
//! Park et al. 2018 (an LSTM-VAE's reconstruction score) and FAIL-Detect (RSS 2025, conformal
//! thresholds on scores learned from successes only); the network here is a small MLP
//! autoencoder of the time-pooled window, not an LSTM-VAE.

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::data::{Normalizer, Window};
use crate::error::{CandleContext, NnError, Result};
use crate::layers::Functional;
use crate::layers::{Activation, Loss, Mlp};
use crate::params::{init_params, value_and_grad, Adam};
use crate::rng::Rng;

/// Sizes and training of an [`AnomalyModel`]. `Default`: 8 pooled steps, a 64-16-64
/// autoencoder, 300 full-batch Adam steps of rate 3e-3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnomalyConfig {
    /// The window is averaged into this many equal time chunks before encoding.
    pub pooled_steps: usize,
    /// Width of the hidden layers.
    pub hidden: usize,
    /// Width of the code (bottleneck).
    pub code: usize,
    /// Full-batch Adam steps.
    pub steps: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Smallest standard deviation of a feature in the normalisation (its units: m, rad, N):
    /// a feature that never moved in the successful windows would otherwise make every small
    /// change an anomaly.
    pub min_std: f32,
    /// Seed of the initialisation.
    pub seed: u64,
}

impl Default for AnomalyConfig {
    fn default() -> Self {
        Self {
            pooled_steps: 8,
            hidden: 64,
            code: 16,
            steps: 300,
            lr: 3e-3,
            min_std: 0.01,
            seed: 0,
        }
    }
}

/// An autoencoder of successful windows of one action ([`train_anomaly_model`]).
#[derive(Debug, Clone)]
pub struct AnomalyModel {
    mlp: Mlp,
    params: Vec<Tensor>,
    norm: Normalizer,
    pooled_steps: usize,
    dim: usize,
    /// Training loss (mean squared reconstruction error) after the last step.
    pub final_loss: f64,
}

/// Normalises `w` and averages it into `p` time chunks: `p * dim` values.
fn pooled(w: &Window, norm: &Normalizer, p: usize) -> Vec<f32> {
    let mut out = vec![0f32; p * w.dim];
    for k in 0..p {
        let (a, b) = (k * w.len / p, ((k + 1) * w.len / p).max(k * w.len / p + 1));
        let b = b.min(w.len);
        for t in a..b {
            for j in 0..w.dim {
                let v = (w.data[t * w.dim + j] - norm.mean[j]) / norm.std[j];
                out[k * w.dim + j] += v / (b - a) as f32;
            }
        }
    }
    out
}

/// Trains an autoencoder on `windows` (successful ends of one action; at least 2, all of one
/// feature width and at least `cfg.pooled_steps` steps long).
pub fn train_anomaly_model(windows: &[Window], cfg: &AnomalyConfig) -> Result<AnomalyModel> {
    if windows.len() < 2 {
        return Err(NnError::Empty {
            what: format!(
                "successful windows for the anomaly model ({} given, 2 needed)",
                windows.len()
            ),
        });
    }
    let dim = windows[0].dim;
    if let Some(w) = windows
        .iter()
        .find(|w| w.dim != dim || w.len < cfg.pooled_steps.max(1))
    {
        return Err(NnError::Shape {
            what: "anomaly model window".into(),
            expected: format!("{dim} features, at least {} steps", cfg.pooled_steps),
            found: format!("{} features, {} steps", w.dim, w.len),
        });
    }
    let p = cfg.pooled_steps.max(1);
    let mut norm = Normalizer::fit(windows.iter().map(|w| w.data.as_slice()), dim)?;
    for s in &mut norm.std {
        *s = s.max(cfg.min_std);
    }
    let x: Vec<f32> = windows.iter().flat_map(|w| pooled(w, &norm, p)).collect();
    let x = Tensor::from_vec(x, (windows.len(), p * dim), &Device::Cpu).ctx("anomaly input")?;
    let mlp = Mlp {
        widths: vec![p * dim, cfg.hidden, cfg.code, cfg.hidden, p * dim],
        activation: Activation::Gelu,
        dtype: DType::F32,
    };
    let mut rng = Rng::new(cfg.seed);
    let mut params = init_params(&mlp.specs(), DType::F32, &mut rng)?.tensors;
    let mut adam = Adam::new(cfg.lr);
    let mut final_loss = f64::NAN;
    for _ in 0..cfg.steps {
        let (loss, g) = value_and_grad(&params, |ps| Loss::Mse.compute(&mlp.forward(ps, &x)?, &x))?;
        adam.step(&mut params, &g)?;
        final_loss = loss;
    }
    Ok(AnomalyModel {
        mlp,
        params,
        norm,
        pooled_steps: p,
        dim,
        final_loss,
    })
}

/// An [`AnomalyModel`] as plain data (serde), for caches and files: the layer widths, every
/// parameter tensor's values (f32, row-major) and the normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnomalyModelData {
    /// MLP widths, input to output.
    pub widths: Vec<usize>,
    /// Parameter values in the MLP's order (`l{i}.w` `[in, out]`, `l{i}.b`).
    pub params: Vec<Vec<f32>>,
    /// The normalisation.
    pub norm: Normalizer,
    /// Time chunks the window is averaged into.
    pub pooled_steps: usize,
    /// Features per step.
    pub dim: usize,
    /// Training loss after the last step.
    pub final_loss: f64,
}

impl AnomalyModel {
    /// The model as plain data.
    pub fn to_data(&self) -> Result<AnomalyModelData> {
        let params = self
            .params
            .iter()
            .map(|t| t.flatten_all().and_then(|t| t.to_vec1::<f32>()))
            .collect::<std::result::Result<Vec<_>, _>>()
            .ctx("anomaly model parameters")?;
        Ok(AnomalyModelData {
            widths: self.mlp.widths.clone(),
            params,
            norm: self.norm.clone(),
            pooled_steps: self.pooled_steps,
            dim: self.dim,
            final_loss: self.final_loss,
        })
    }

    /// A model from plain data; shapes are checked against the widths.
    pub fn from_data(d: &AnomalyModelData) -> Result<Self> {
        let mlp = Mlp {
            widths: d.widths.clone(),
            activation: Activation::Gelu,
            dtype: DType::F32,
        };
        let specs = mlp.specs();
        let bad = |what: String| NnError::Shape {
            what: "anomaly model data".into(),
            expected: format!("{} tensors for widths {:?}", specs.len(), d.widths),
            found: what,
        };
        if specs.len() != d.params.len()
            || d.widths.first() != Some(&(d.pooled_steps * d.dim))
            || d.norm.dim() != d.dim
        {
            return Err(bad(format!(
                "{} tensors, {} x {} inputs",
                d.params.len(),
                d.pooled_steps,
                d.dim
            )));
        }
        let mut params = Vec::with_capacity(specs.len());
        for (s, v) in specs.iter().zip(&d.params) {
            if s.shape.iter().product::<usize>() != v.len() || v.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!(
                    "{} values for `{}` {:?}",
                    v.len(),
                    s.name,
                    s.shape
                )));
            }
            params.push(
                Tensor::from_vec(v.clone(), s.shape.clone(), &Device::Cpu)
                    .ctx("anomaly model parameters")?,
            );
        }
        Ok(Self {
            mlp,
            params,
            norm: d.norm.clone(),
            pooled_steps: d.pooled_steps,
            dim: d.dim,
            final_loss: d.final_loss,
        })
    }

    /// The anomaly score of each window: its mean squared reconstruction error (higher = less
    /// like the successful windows trained on).
    pub fn scores(&self, windows: &[Window]) -> Result<Vec<f64>> {
        if windows.is_empty() {
            return Ok(Vec::new());
        }
        if let Some(w) = windows
            .iter()
            .find(|w| w.dim != self.dim || w.len < self.pooled_steps)
        {
            return Err(NnError::Shape {
                what: "anomaly model window".into(),
                expected: format!(
                    "{} features, at least {} steps",
                    self.dim, self.pooled_steps
                ),
                found: format!("{} features, {} steps", w.dim, w.len),
            });
        }
        let n = self.pooled_steps * self.dim;
        let x: Vec<f32> = windows
            .iter()
            .flat_map(|w| pooled(w, &self.norm, self.pooled_steps))
            .collect();
        let xt =
            Tensor::from_vec(x.clone(), (windows.len(), n), &Device::Cpu).ctx("anomaly input")?;
        let y: Vec<f32> = self
            .mlp
            .forward(&self.params, &xt)?
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .ctx("anomaly reconstruction")?;
        Ok(x.chunks(n)
            .zip(y.chunks(n))
            .map(|(a, b)| {
                a.iter()
                    .zip(b)
                    .map(|(u, v)| ((u - v) as f64).powi(2))
                    .sum::<f64>()
                    / n as f64
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(rng: &mut Rng, len: usize, dim: usize, shift: f32) -> Window {
        let data = (0..len * dim)
            .map(|i| (i % dim) as f32 * 0.1 + 0.02 * rng.normal() as f32 + shift)
            .collect();
        Window::new(data, len, dim).unwrap()
    }

    #[test]
    fn unlike_windows_score_higher_than_like_ones() {
        let mut rng = Rng::new(3);
        let train: Vec<Window> = (0..40).map(|_| window(&mut rng, 12, 3, 0.0)).collect();
        let cfg = AnomalyConfig {
            pooled_steps: 4,
            hidden: 16,
            code: 4,
            steps: 200,
            ..Default::default()
        };
        let m = train_anomaly_model(&train, &cfg).unwrap();
        let like: Vec<Window> = (0..10).map(|_| window(&mut rng, 12, 3, 0.0)).collect();
        let unlike: Vec<Window> = (0..10).map(|_| window(&mut rng, 12, 3, 0.5)).collect();
        let (a, b) = (m.scores(&like).unwrap(), m.scores(&unlike).unwrap());
        let max_like = a.iter().cloned().fold(f64::MIN, f64::max);
        let min_unlike = b.iter().cloned().fold(f64::MAX, f64::min);
        assert!(max_like < min_unlike, "{a:?} vs {b:?}");
        let e = train_anomaly_model(&train[..1], &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 needed"), "{e}");
        let e = m
            .scores(&[window(&mut rng, 12, 2, 0.0)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("3 features"), "{e}");
        // Plain data round trip: the same scores, bit for bit; bad data is refused.
        let d = m.to_data().unwrap();
        let back = AnomalyModel::from_data(&d).unwrap();
        assert_eq!(back.scores(&unlike).unwrap(), b);
        let mut bad = d.clone();
        bad.params[0].pop();
        assert!(AnomalyModel::from_data(&bad).is_err());
    }
}
