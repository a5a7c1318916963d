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

thread_local! {
    /// [`FastDetect::probabilities`]' intermediate buffers, kept between the checks a thread
    /// runs (a monitor checks every few rows; allocating them each time was a few percent).
    static SCRATCH: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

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

#[inline(always)]
fn add_rows(x: &mut [f32], b: &[f32]) {
    for row in x.chunks_exact_mut(b.len()) {
        for (v, bb) in row.iter_mut().zip(b) {
            *v += bb;
        }
    }
}

/// `out[r] = f(...f(f(init, x[r, 0]), x[r, 1])..., x[r, d-1])` for each row `r` of the
/// row-major `x` (`d` columns), folded in that order: the same bits as a plain loop over each
/// row. Eight rows run side by side, so eight independent operations are in flight rather than
/// one waiting for the last (a row's sum was a chain of dependent additions).
#[inline(always)]
fn fold_rows(x: &[f32], d: usize, init: f32, f: impl Fn(f32, f32) -> f32, out: &mut [f32]) {
    const LANES: usize = 8;
    let rows = x.len() / d;
    let mut r = 0;
    while r + LANES <= rows {
        let mut acc = [init; LANES];
        for j in 0..d {
            for (l, a) in acc.iter_mut().enumerate() {
                *a = f(*a, x[(r + l) * d + j]);
            }
        }
        out[r..r + LANES].copy_from_slice(&acc);
        r += LANES;
    }
    for (o, row) in out[r..rows].iter_mut().zip(x[r * d..].chunks_exact(d)) {
        *o = row.iter().fold(init, |a, &v| f(a, v));
    }
}

/// Each row's sum from `init`, added in order ([`fold_rows`]).
#[inline(always)]
fn row_sums(x: &[f32], d: usize, init: f32, out: &mut [f32]) {
    fold_rows(x, d, init, |a, v| a + v, out);
}

/// Each row's largest value ([`fold_rows`]; a maximum does not depend on the order anyway).
#[inline(always)]
fn row_maxima(x: &[f32], d: usize, out: &mut [f32]) {
    fold_rows(x, d, f32::NEG_INFINITY, f32::max, out);
}

/// Layer norm of each row of `x` into `out` (`x.len()` values, rows of `g.len()`); `sq` is
/// scratch of the same size. The means and variances are the sums `Iterator::sum` gives
/// (which starts from -0.0), in the same order.
#[inline(always)]
fn layer_norm(x: &[f32], g: &[f32], b: &[f32], out: &mut [f32], stats: &mut [f32]) {
    let d = g.len();
    let rows = x.len() / d;
    let (mean, var) = stats[..2 * rows].split_at_mut(rows);
    row_sums(x, d, -0.0, mean);
    for m in mean.iter_mut() {
        *m /= d as f32;
    }
    for ((o, row), &m) in out
        .chunks_exact_mut(d)
        .zip(x.chunks_exact(d))
        .zip(mean.iter())
    {
        for (oj, v) in o.iter_mut().zip(row) {
            *oj = (v - m) * (v - m);
        }
    }
    row_sums(out, d, -0.0, var);
    for ((o, row), (&m, &v)) in out
        .chunks_exact_mut(d)
        .zip(x.chunks_exact(d))
        .zip(mean.iter().zip(var.iter()))
    {
        let inv = 1.0 / (v / d as f32 + 1e-5).sqrt();
        for j in 0..d {
            o[j] = (row[j] - m) * inv * g[j] + b[j];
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
    ///
    /// On an x86-64 CPU with AVX2 the same code is compiled a second time for it and picked at
    /// run time: the element-wise loops (the exponentials of the softmax and the GELU, the
    /// layer norms) then run 8 lanes wide instead of SSE2's 4. The arithmetic is the same
    /// operations in the same order (no fused multiply-add, the sums sequential), so both
    /// give the same bits (`avx2_and_baseline_give_the_same_bits`).
    pub(crate) fn probabilities(&self, x: &[f32]) -> Vec<f32> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { self.probabilities_avx2(x) };
        }
        self.probabilities_baseline(x)
    }

    /// [`Self::probabilities`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn probabilities_avx2(&self, x: &[f32]) -> Vec<f32> {
        self.probabilities_inline(x)
    }

    /// [`Self::probabilities`] for the crate's baseline target.
    pub(crate) fn probabilities_baseline(&self, x: &[f32]) -> Vec<f32> {
        self.probabilities_inline(x)
    }

    #[inline(always)]
    fn probabilities_inline(&self, x: &[f32]) -> Vec<f32> {
        let (s, f, d, ff) = (self.s, self.f, self.d, self.ff);
        let dh = d / self.heads;
        let w = &self.w;
        // The intermediate buffers, reused from this thread's last check (each is written
        // whole before it is read, so what a last check left there does not matter).
        // Each buffer starts on a 64-byte line (the 8-lane loops and gemm's loads then never
        // straddle one): measured, an unaligned start made single checks vary 105-180 us from
        // one process to the next.
        let mut buf = SCRATCH.with(|c| c.take());
        buf.resize(s * (2 * d + 3 * d + d + s + ff + 3) + 16, 0.0);
        let skip = buf.as_ptr().align_offset(64).min(16);
        let (h, rest) = buf[skip..].split_at_mut(s * d);
        let (a, rest) = rest.split_at_mut(s * d);
        let (qkv, rest) = rest.split_at_mut(s * 3 * d);
        let (ctx, rest) = rest.split_at_mut(s * d);
        let (scores, rest) = rest.split_at_mut(s * s);
        let (hid, rest) = rest.split_at_mut(s * ff);
        let (stats, sums) = rest.split_at_mut(2 * s);
        h.copy_from_slice(&self.pos);
        mm(h, d, true, s, d, f, x, f, 1, &w[0], d, 1);
        add_rows(h, &w[1]);
        let scale = 1.0 / (dh as f32).sqrt();
        for l in 0..self.layers {
            let q = &w[2 + 12 * l..2 + 12 * (l + 1)];
            layer_norm(h, &q[0], &q[1], a, stats);
            mm(qkv, 3 * d, false, s, 3 * d, d, a, d, 1, &q[2], 3 * d, 1);
            add_rows(qkv, &q[3]);
            for hd in 0..self.heads {
                let qo = hd * dh;
                let ko = d + hd * dh;
                let vo = 2 * d + hd * dh;
                // scores = q_h k_h^T
                mm(
                    scores,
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
                // Separate loops so the exponentials vectorise; each row's sum stays a
                // sequential reduction from 0, in the same order (the same bits).
                row_maxima(scores, s, sums);
                for (row, &m) in scores.chunks_exact_mut(s).zip(sums.iter()) {
                    let mx = m * scale;
                    for v in row.iter_mut() {
                        *v = exp_f32(*v * scale - mx);
                    }
                }
                row_sums(scores, s, 0.0, sums);
                for (row, &sum) in scores.chunks_exact_mut(s).zip(sums.iter()) {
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
                    scores,
                    s,
                    1,
                    &qkv[vo..],
                    3 * d,
                    1,
                );
            }
            mm(h, d, true, s, d, d, ctx, d, 1, &q[4], d, 1);
            add_rows(h, &q[5]);
            layer_norm(h, &q[6], &q[7], a, stats);
            mm(hid, ff, false, s, ff, d, a, d, 1, &q[8], ff, 1);
            add_rows(hid, &q[9]);
            for v in hid.iter_mut() {
                *v *= sigmoid_f32(1.702 * *v);
            }
            mm(h, d, true, s, d, ff, hid, ff, 1, &q[10], d, 1);
            add_rows(h, &q[11]);
        }
        let k = 2 + 12 * self.layers;
        layer_norm(h, &w[k], &w[k + 1], a, stats);
        let mut pooled = vec![0f32; d];
        for row in a.chunks_exact(d) {
            for (p, v) in pooled.iter_mut().zip(row) {
                *p += v;
            }
        }
        SCRATCH.with(|c| c.set(buf));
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

    /// The row-parallel sums, maxima and layer norm give the very bits of the per-row loops
    /// they replaced (the detectors' verdicts, and every result computed before, stay as they
    /// were), for every row count around the eight lanes.
    #[test]
    fn regression_row_parallel_reductions_give_the_same_bits() {
        fn layer_norm_per_row(x: &[f32], g: &[f32], b: &[f32], out: &mut [f32]) {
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
        let bits = |v: &[f32]| v.iter().map(|p| p.to_bits()).collect::<Vec<_>>();
        let mut rng = Rng::new(9);
        for rows in [1, 7, 8, 9, 17, 40] {
            for d in [3, 16, 64] {
                let mut x: Vec<f32> = (0..rows * d).map(|_| 3.0 * rng.normal() as f32).collect();
                x[0] = 1e4; // a large value makes the summation order matter
                let g: Vec<f32> = (0..d).map(|_| 1.0 + rng.normal() as f32).collect();
                let b: Vec<f32> = (0..d).map(|_| rng.normal() as f32).collect();
                let (mut want, mut got) = (vec![0f32; rows * d], vec![0f32; rows * d]);
                layer_norm_per_row(&x, &g, &b, &mut want);
                layer_norm(&x, &g, &b, &mut got, &mut vec![0f32; 2 * rows]);
                assert_eq!(bits(&want), bits(&got), "layer norm, {rows} x {d}");
                let mut sums = vec![0f32; rows];
                row_sums(&x, d, 0.0, &mut sums);
                let per_row: Vec<f32> = x
                    .chunks_exact(d)
                    .map(|r| r.iter().fold(0.0, |a, v| a + v))
                    .collect();
                assert_eq!(bits(&per_row), bits(&sums), "sums, {rows} x {d}");
                row_maxima(&x, d, &mut sums);
                let per_row: Vec<f32> = x
                    .chunks_exact(d)
                    .map(|r| r.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)))
                    .collect();
                assert_eq!(bits(&per_row), bits(&sums), "maxima, {rows} x {d}");
            }
        }
    }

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
                // avx2_and_baseline_give_the_same_bits: whichever path `probabilities` took,
                // the baseline build gives the very same bits.
                let base = fast.probabilities_baseline(&x);
                let bits = |v: &[f32]| v.iter().map(|p| p.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&quick), bits(&base));
            }
        }
    }
}
