//! A hand-written f32 forward pass of the Detect Model for one window, for `Detector::check`.
//!
//! A single-window check through candle runs about 70 tensor ops of a few microseconds of
//! overhead each; this path does the same arithmetic with a dozen direct `gemm` calls and
//! in-place loops. It uses the same fast `exp`/`sigmoid` as the candle f32 path, and a test
//! checks it against the candle forward.

use crate::detect::DetectModel;
use crate::error::{CandleContext, Result};
use crate::fastmath::{exp_f32, sigmoid_f32};
use crate::matmul::mm;
use crate::params::ParamSet;
use candle_core::DType;

/// Copied f32 weights of one Detect Model, in layout order.
#[derive(Debug, Clone)]
pub(crate) struct FastDetect {
    s: usize,
    f: usize,
    d: usize,
    heads: usize,
    ff: usize,
    layers: usize,
    classes: usize,
    pos: Vec<f32>,
    w: Vec<Vec<f32>>,
}

fn add_rows(x: &mut [f32], b: &[f32]) {
    for row in x.chunks_exact_mut(b.len()) {
        for (v, bb) in row.iter_mut().zip(b) {
            *v += bb;
        }
    }
}

fn layer_norm(x: &[f32], g: &[f32], b: &[f32], out: &mut [f32]) {
    let d = g.len();
    for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        let mean = row.iter().sum::<f32>() / d as f32;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let inv = 1.0 / (var + 1e-5).sqrt();
        for j in 0..d {
            o[j] = (row[j] - mean) * inv * g[j] + b[j];
        }
    }
}

impl FastDetect {
    pub(crate) fn new(model: &DetectModel, params: &ParamSet) -> Result<Self> {
        let c = &model.config;
        let w = params
            .tensors
            .iter()
            .map(|t| t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>())
            .collect::<std::result::Result<Vec<_>, _>>()
            .ctx("copying detector weights")?;
        let pos = model
            .positions()
            .to_dtype(DType::F32)
            .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
            .ctx("copying positions")?;
        Ok(Self {
            s: c.window_len,
            f: c.input_dim,
            d: c.d_model,
            heads: c.heads,
            ff: c.ff_dim,
            layers: c.layers,
            classes: c.num_classes,
            pos,
            w,
        })
    }

    /// Class probabilities of one normalised window `[s, f]`.
    pub(crate) fn probabilities(&self, x: &[f32]) -> Vec<f32> {
        let (s, f, d, ff) = (self.s, self.f, self.d, self.ff);
        let dh = d / self.heads;
        let w = &self.w;
        let mut h = self.pos.clone();
        mm(&mut h, d, true, s, d, f, x, f, 1, &w[0], d, 1);
        add_rows(&mut h, &w[1]);
        let mut a = vec![0f32; s * d];
        let mut qkv = vec![0f32; s * 3 * d];
        let mut ctx = vec![0f32; s * d];
        let mut scores = vec![0f32; s * s];
        let mut hid = vec![0f32; s * ff];
        let scale = 1.0 / (dh as f32).sqrt();
        for l in 0..self.layers {
            let q = &w[2 + 12 * l..2 + 12 * (l + 1)];
            layer_norm(&h, &q[0], &q[1], &mut a);
            mm(
                &mut qkv,
                3 * d,
                false,
                s,
                3 * d,
                d,
                &a,
                d,
                1,
                &q[2],
                3 * d,
                1,
            );
            add_rows(&mut qkv, &q[3]);
            for hd in 0..self.heads {
                let qo = hd * dh;
                let ko = d + hd * dh;
                let vo = 2 * d + hd * dh;
                // scores = q_h k_h^T
                mm(
                    &mut scores,
                    s,
                    false,
                    s,
                    s,
                    dh,
                    &qkv[qo..],
                    3 * d,
                    1,
                    &qkv[ko..],
                    1,
                    3 * d,
                );
                for row in scores.chunks_exact_mut(s) {
                    let mx = row.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)) * scale;
                    let mut sum = 0.0;
                    for v in row.iter_mut() {
                        *v = exp_f32(*v * scale - mx);
                        sum += *v;
                    }
                    let inv = 1.0 / sum;
                    for v in row.iter_mut() {
                        *v *= inv;
                    }
                }
                // ctx[:, head] = P v_h
                mm(
                    &mut ctx[qo..],
                    d,
                    false,
                    s,
                    dh,
                    s,
                    &scores,
                    s,
                    1,
                    &qkv[vo..],
                    3 * d,
                    1,
                );
            }
            mm(&mut h, d, true, s, d, d, &ctx, d, 1, &q[4], d, 1);
            add_rows(&mut h, &q[5]);
            layer_norm(&h, &q[6], &q[7], &mut a);
            mm(&mut hid, ff, false, s, ff, d, &a, d, 1, &q[8], ff, 1);
            add_rows(&mut hid, &q[9]);
            for v in hid.iter_mut() {
                *v *= sigmoid_f32(1.702 * *v);
            }
            mm(&mut h, d, true, s, d, ff, &hid, ff, 1, &q[10], d, 1);
            add_rows(&mut h, &q[11]);
        }
        let k = 2 + 12 * self.layers;
        layer_norm(&h.clone(), &w[k], &w[k + 1], &mut h);
        let mut pooled = vec![0f32; d];
        for row in h.chunks_exact(d) {
            for (p, v) in pooled.iter_mut().zip(row) {
                *p += v;
            }
        }
        for p in pooled.iter_mut() {
            *p /= s as f32;
        }
        let mut logits = w[k + 3].clone();
        mm(
            &mut logits,
            self.classes,
            true,
            1,
            self.classes,
            d,
            &pooled,
            d,
            1,
            &w[k + 2],
            self.classes,
            1,
        );
        let mx = logits.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
        let e: Vec<f32> = logits.iter().map(|v| exp_f32(v - mx)).collect();
        let sum: f32 = e.iter().sum();
        e.into_iter().map(|v| v / sum).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::DetectModelConfig;
    use crate::layers::{softmax_last, Functional};
    use crate::params::init_params;
    use crate::rng::Rng;
    use candle_core::{Device, Tensor};

    #[test]
    fn fast_path_matches_the_candle_forward() {
        for (layers, heads) in [(1, 2), (2, 4)] {
            let cfg = DetectModelConfig {
                input_dim: 5,
                window_len: 7,
                d_model: 16,
                heads,
                layers,
                ff_dim: 24,
                num_classes: 2,
            };
            let m = DetectModel::new(cfg, DType::F32).unwrap();
            let mut rng = Rng::new(layers as u64);
            let p = init_params(&m.specs(), DType::F32, &mut rng).unwrap();
            // non-trivial layer-norm gains and biases
            let p = p.with_tensors(
                p.tensors
                    .iter()
                    .map(|t| {
                        let noise: Vec<f32> = (0..t.elem_count())
                            .map(|_| 0.3 * rng.normal() as f32)
                            .collect();
                        (t + Tensor::from_vec(noise, t.dims(), &Device::Cpu).unwrap()).unwrap()
                    })
                    .collect(),
            );
            let fast = FastDetect::new(&m, &p).unwrap();
            for _ in 0..5 {
                let x: Vec<f32> = (0..35).map(|_| rng.normal() as f32).collect();
                let t = Tensor::from_vec(x.clone(), (1, 7, 5), &Device::Cpu).unwrap();
                let slow = softmax_last(&m.forward(&p.tensors, &t).unwrap())
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap();
                let quick = fast.probabilities(&x);
                for (a, b) in slow.iter().zip(&quick) {
                    assert!((a - b).abs() < 1e-5, "{slow:?} vs {quick:?}");
                }
            }
        }
    }
}
