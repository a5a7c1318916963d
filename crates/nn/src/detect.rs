//! The Detect Model (paper section 3.4): a transformer encoder binary classifier over a window.
//!
//! Input projection, sinusoidal positional encoding, `layers` pre-norm encoder layers
//! (multi-head self-attention and a GELU (sigmoid form) feed-forward block, each with a residual and a
//! hand-written layer norm), a final layer norm, mean pooling over steps and a 2-way head.

use crate::error::{CandleContext, NnError, Result};
use crate::layers::{gelu, layer_norm, linear, softmax_last, Functional};
use crate::params::{Init, ParamSpec};
use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

/// Sizes of the Detect Model. `Default` gives the project's sizes (2 layers, d_model 64, 4 heads,
/// ff 128, window 40); set `input_dim` to the feature count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectModelConfig {
    /// Features per step.
    pub input_dim: usize,
    /// Steps per window (fragments are resampled to this length).
    pub window_len: usize,
    /// Model width.
    pub d_model: usize,
    /// Attention heads (must divide `d_model`).
    pub heads: usize,
    /// Encoder layers.
    pub layers: usize,
    /// Feed-forward hidden width.
    pub ff_dim: usize,
    /// Output classes (2 for the binary detector).
    pub num_classes: usize,
}

impl Default for DetectModelConfig {
    fn default() -> Self {
        Self {
            input_dim: 24,
            window_len: 40,
            d_model: 64,
            heads: 4,
            layers: 2,
            ff_dim: 128,
            num_classes: 2,
        }
    }
}

/// The largest `window_len x max(d_model, ff_dim)` a Detect Model may have (16 M elements; the
/// paper's sizes use about 10 k).
pub const MAX_WINDOW_ELEMENTS: usize = 1 << 24;

impl DetectModelConfig {
    /// Checks that the sizes are usable.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("input_dim", self.input_dim),
            ("window_len", self.window_len),
            ("d_model", self.d_model),
            ("heads", self.heads),
            ("layers", self.layers),
            ("ff_dim", self.ff_dim),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(NnError::Config {
                    field,
                    reason: "must be > 0".into(),
                });
            }
        }
        // A window's positional table (and every activation) is window_len x d_model: a
        // config read from a file cannot ask for gigabytes (a damaged one did, and the
        // allocation aborted the program).
        if self
            .window_len
            .saturating_mul(self.d_model.max(self.ff_dim))
            > MAX_WINDOW_ELEMENTS
            || self.layers > 1024
        {
            return Err(NnError::Config {
                field: "window_len",
                reason: format!(
                    "window_len {} x max(d_model {}, ff_dim {}) (or {} layers) is beyond any \
                     usable model (at most {MAX_WINDOW_ELEMENTS} elements per window, 1024 layers)",
                    self.window_len, self.d_model, self.ff_dim, self.layers
                ),
            });
        }
        if !self.d_model.is_multiple_of(self.heads) {
            return Err(NnError::Config {
                field: "heads",
                reason: format!(
                    "{} heads do not divide d_model {}",
                    self.heads, self.d_model
                ),
            });
        }
        if self.num_classes < 2 {
            return Err(NnError::Config {
                field: "num_classes",
                reason: "need at least 2 classes".into(),
            });
        }
        Ok(())
    }
}

/// The Detect Model's architecture (its weights live in a [`crate::ParamSet`]).
#[derive(Debug, Clone)]
pub struct DetectModel {
    /// Sizes.
    pub config: DetectModelConfig,
    dtype: DType,
    pos: Tensor,
}

impl DetectModel {
    /// Builds the architecture for `dtype` (F32 normally, F64 for gradient tests).
    pub fn new(config: DetectModelConfig, dtype: DType) -> Result<Self> {
        config.validate()?;
        let (s, d) = (config.window_len, config.d_model);
        let mut pe = vec![0f64; s * d];
        for p in 0..s {
            for i in 0..d {
                let freq = 1.0 / 10000f64.powf((2 * (i / 2)) as f64 / d as f64);
                let a = p as f64 * freq;
                pe[p * d + i] = if i % 2 == 0 { a.sin() } else { a.cos() };
            }
        }
        let pos = Tensor::from_vec(pe, (s, d), &Device::Cpu)
            .and_then(|t| t.to_dtype(dtype))
            .ctx("building the positional encoding")?;
        Ok(Self { config, dtype, pos })
    }

    /// The fixed sinusoidal positional encoding `[window_len, d_model]`.
    pub fn positions(&self) -> &Tensor {
        &self.pos
    }

    /// The parameter layout, in order.
    pub fn specs(&self) -> Vec<ParamSpec> {
        let c = &self.config;
        let (f, d, ff) = (c.input_dim, c.d_model, c.ff_dim);
        let u = |n: usize| Init::Uniform(1.0 / (n as f64).sqrt());
        let mut s = vec![
            spec("in.w", &[f, d], u(f)),
            spec("in.b", &[d], Init::Const(0.0)),
        ];
        for l in 0..c.layers {
            let p = |n: &str| format!("l{l}.{n}");
            s.push(spec(&p("ln1.g"), &[d], Init::Const(1.0)));
            s.push(spec(&p("ln1.b"), &[d], Init::Const(0.0)));
            s.push(spec(&p("qkv.w"), &[d, 3 * d], u(d)));
            s.push(spec(&p("qkv.b"), &[3 * d], Init::Const(0.0)));
            s.push(spec(&p("out.w"), &[d, d], u(d)));
            s.push(spec(&p("out.b"), &[d], Init::Const(0.0)));
            s.push(spec(&p("ln2.g"), &[d], Init::Const(1.0)));
            s.push(spec(&p("ln2.b"), &[d], Init::Const(0.0)));
            s.push(spec(&p("ff1.w"), &[d, ff], u(d)));
            s.push(spec(&p("ff1.b"), &[ff], Init::Const(0.0)));
            s.push(spec(&p("ff2.w"), &[ff, d], u(ff)));
            s.push(spec(&p("ff2.b"), &[d], Init::Const(0.0)));
        }
        s.push(spec("final.g", &[d], Init::Const(1.0)));
        s.push(spec("final.b", &[d], Init::Const(0.0)));
        s.push(spec("head.w", &[d, c.num_classes], u(d)));
        s.push(spec("head.b", &[c.num_classes], Init::Const(0.0)));
        s
    }

    fn attention(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        ow: &Tensor,
        ob: &Tensor,
    ) -> Result<Tensor> {
        let (bsz, s, d) = x.dims3().ctx("attention input")?;
        let h = self.config.heads;
        let dh = d / h;
        let qkv = linear(x, w, b)?
            .reshape((bsz, s, 3, h, dh))
            .ctx("attention")?;
        let part = |i: usize| -> Result<Tensor> {
            qkv.narrow(2, i, 1)
                .and_then(|t| t.squeeze(2))
                .and_then(|t| t.transpose(1, 2))
                .and_then(|t| t.contiguous())
                .and_then(|t| t.reshape((bsz * h, s, dh)))
                .ctx("attention heads")
        };
        let (q, k, v) = (part(0)?, part(1)?, part(2)?);
        let kt = k.t().ctx("attention")?;
        let scores = q
            .matmul(&kt)
            .and_then(|t| t.affine(1.0 / (dh as f64).sqrt(), 0.0))
            .ctx("attention scores")?;
        let att = softmax_last(&scores)?;
        let ctx = att
            .matmul(&v)
            .and_then(|t| t.reshape((bsz, h, s, dh)))
            .and_then(|t| t.transpose(1, 2))
            .and_then(|t| t.contiguous())
            .and_then(|t| t.reshape((bsz, s, d)))
            .ctx("attention output")?;
        linear(&ctx, ow, ob)
    }
}

fn spec(name: &str, shape: &[usize], init: Init) -> ParamSpec {
    ParamSpec {
        name: name.to_string(),
        shape: shape.to_vec(),
        init,
    }
}

const LN_EPS: f64 = 1e-5;

impl Functional for DetectModel {
    /// `x`: `[B, window_len, input_dim]` (normalised) -> logits `[B, num_classes]`.
    fn forward(&self, p: &[Tensor], x: &Tensor) -> Result<Tensor> {
        let c = &self.config;
        let (_, s, f) = x.dims3().ctx("Detect Model input")?;
        if s != c.window_len || f != c.input_dim {
            return Err(NnError::Shape {
                what: "Detect Model input".into(),
                expected: format!("[B, {}, {}]", c.window_len, c.input_dim),
                found: format!("{:?}", x.dims()),
            });
        }
        let mut h = linear(x, &p[0], &p[1])?
            .broadcast_add(&self.pos)
            .ctx("positional encoding")?;
        for l in 0..c.layers {
            let q = &p[2 + 12 * l..2 + 12 * (l + 1)];
            let a = layer_norm(&h, &q[0], &q[1], LN_EPS)?;
            let a = self.attention(&a, &q[2], &q[3], &q[4], &q[5])?;
            h = (h + a).ctx("residual")?;
            let m = layer_norm(&h, &q[6], &q[7], LN_EPS)?;
            let m = gelu(&linear(&m, &q[8], &q[9])?)?;
            let m = linear(&m, &q[10], &q[11])?;
            h = (h + m).ctx("residual")?;
        }
        let k = 2 + 12 * c.layers;
        let h = layer_norm(&h, &p[k], &p[k + 1], LN_EPS)?;
        // Mean over steps as a last-dim reduction (candle's reduction over a middle dim is slow).
        let pooled = h
            .transpose(1, 2)
            .and_then(|t| t.contiguous())
            .and_then(|t| t.mean(2))
            .ctx("mean pooling")?;
        linear(&pooled, &p[k + 2], &p[k + 3])
    }

    fn dtype(&self) -> DType {
        self.dtype
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::init_params;
    use crate::rng::Rng;

    /// Issue 16 (found by planguard-fuzz): a detector config.json with a huge `window_len`
    /// made loading allocate a window_len x d_model positional table, and the process died of
    /// memory exhaustion instead of an error.
    #[test]
    fn regression_a_huge_window_in_a_config_file_exhausted_the_memory() {
        let cfg = DetectModelConfig {
            input_dim: 3,
            window_len: 1 << 40,
            d_model: 8,
            heads: 2,
            layers: 1,
            ff_dim: 8,
            num_classes: 2,
        };
        let e = DetectModel::new(cfg.clone(), DType::F32)
            .unwrap_err()
            .to_string();
        assert!(e.contains("window_len") && e.contains("beyond"), "{e}");
        let many_layers = DetectModelConfig {
            window_len: 5,
            layers: 1 << 30,
            ..cfg
        };
        assert!(many_layers.validate().is_err());
    }

    #[test]
    fn forward_shape_and_bad_input_shape() {
        let cfg = DetectModelConfig {
            input_dim: 3,
            window_len: 5,
            d_model: 8,
            heads: 2,
            layers: 1,
            ff_dim: 8,
            num_classes: 2,
        };
        let m = DetectModel::new(cfg, DType::F32).unwrap();
        let p = init_params(&m.specs(), DType::F32, &mut Rng::new(0)).unwrap();
        let x = Tensor::zeros((4, 5, 3), DType::F32, &Device::Cpu).unwrap();
        assert_eq!(m.forward(&p.tensors, &x).unwrap().dims(), &[4, 2]);
        let bad = Tensor::zeros((4, 6, 3), DType::F32, &Device::Cpu).unwrap();
        assert!(matches!(
            m.forward(&p.tensors, &bad),
            Err(NnError::Shape { .. })
        ));
    }

    #[test]
    fn heads_must_divide_d_model() {
        let cfg = DetectModelConfig {
            d_model: 10,
            heads: 4,
            ..Default::default()
        };
        assert!(matches!(
            cfg.validate(),
            Err(NnError::Config { field: "heads", .. })
        ));
    }
}
