//! A whole bidirectional LSTM recurrence as one candle op (f32), with backpropagation through
//! time written by hand.
//!
//! Input: the input projections of every step of both directions, `xw` `[2, B, S, 4H]`
//! (direction 1 already time-reversed; bias included), and the recurrent weights `w_hh`
//! `[2, H, 4H]`. Output: the sum over steps of the hidden states, `[2, B, H]` (the Action Model
//! pools by the time-mean). The forward pass keeps gate activations and hidden states; the
//! backward pass returns the gradients of `xw` (so candle backpropagates the input projection
//! as one large matmul) and of `w_hh` (one gemm per step). A test checks it against the
//! per-step fused-cell graph.

use crate::fastmath::{sigmoid_f32, tanh_f32};
use crate::matmul::mm;
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};
use std::sync::Mutex;

struct Saved {
    /// `[2, S, B, 6H]`: sigmoid i, f, o, tanh g, c, tanh c.
    acts: Vec<f32>,
    /// `[2, S, B, H]`: hidden states.
    hs: Vec<f32>,
    /// `[2, H, 4H]` recurrent weights.
    w: Vec<f32>,
}

struct BiLstm {
    b: usize,
    s: usize,
    h: usize,
    saved: Mutex<Option<Saved>>,
}

fn contiguous<'a>(v: &'a [f32], l: &Layout) -> candle_core::Result<&'a [f32]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("bilstm: non-contiguous input"),
    }
}

impl CustomOp2 for BiLstm {
    fn name(&self) -> &'static str {
        "bilstm-layer"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (xw, w) = match (s1, s2) {
            (CpuStorage::F32(a), CpuStorage::F32(b)) => (contiguous(a, l1)?, contiguous(b, l2)?),
            _ => candle_core::bail!("bilstm: f32 only"),
        };
        let (bsz, s, h) = (self.b, self.s, self.h);
        let mut acts = vec![0f32; 2 * s * bsz * 6 * h];
        let mut hs = vec![0f32; 2 * s * bsz * h];
        let mut sum = vec![0f32; 2 * bsz * h];
        // The two directions share nothing: one thread each (the same arithmetic as one after
        // the other, so the same bits for any pool size).
        let (xw0, xw1) = xw.split_at(bsz * s * 4 * h);
        let (w0, w1) = w.split_at(h * 4 * h);
        let (a0, a1) = acts.split_at_mut(s * bsz * 6 * h);
        let (h0, h1) = hs.split_at_mut(s * bsz * h);
        let (s0, s1) = sum.split_at_mut(bsz * h);
        let dims = (bsz, s, h);
        rayon::join(
            || forward_direction(xw0, w0, a0, h0, s0, dims),
            || forward_direction(xw1, w1, a1, h1, s1, dims),
        );
        *self.saved.lock().expect("lock") = Some(Saved {
            acts,
            hs,
            w: w.to_vec(),
        });
        Ok((CpuStorage::F32(sum), Shape::from((2, bsz, h))))
    }

    fn bwd(
        &self,
        xw: &Tensor,
        w_hh: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let guard = self.saved.lock().expect("lock");
        let sv = match guard.as_ref() {
            Some(s) => s,
            None => candle_core::bail!("bilstm: backward before forward"),
        };
        let dsum = grad.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let (bsz, s, h) = (self.b, self.s, self.h);
        let g4 = 4 * h;
        let mut dxw = vec![0f32; 2 * bsz * s * g4];
        let mut dw = vec![0f32; 2 * h * g4];
        let (dx0, dx1) = dxw.split_at_mut(bsz * s * g4);
        let (dw0, dw1) = dw.split_at_mut(h * g4);
        let (w0, w1) = sv.w.split_at(h * g4);
        let (a0, a1) = sv.acts.split_at(s * bsz * 6 * h);
        let (h0, h1) = sv.hs.split_at(s * bsz * h);
        let (ds0, ds1) = dsum.split_at(bsz * h);
        let dims = (bsz, s, h);
        rayon::join(
            || backward_direction(w0, a0, h0, ds0, dx0, dw0, dims),
            || backward_direction(w1, a1, h1, ds1, dx1, dw1, dims),
        );
        let dev = xw.device();
        Ok((
            Some(Tensor::from_vec(dxw, xw.dims(), dev)?),
            Some(Tensor::from_vec(dw, w_hh.dims(), dev)?),
        ))
    }
}

/// One direction's recurrence: `xw` `[B, S, 4H]`, `w` `[H, 4H]`; fills `acts` `[S, B, 6H]`,
/// `hs` `[S, B, H]` and adds the hidden states into `sum` `[B, H]`.
fn forward_direction(
    xw: &[f32],
    w: &[f32],
    acts: &mut [f32],
    hs: &mut [f32],
    sum: &mut [f32],
    (bsz, s, h): (usize, usize, usize),
) {
    let g4 = 4 * h;
    let mut gates = vec![0f32; bsz * g4];
    for t in 0..s {
        for b in 0..bsz {
            let src = (b * s + t) * g4;
            gates[b * g4..(b + 1) * g4].copy_from_slice(&xw[src..src + g4]);
        }
        if t > 0 {
            let hp = &hs[(t - 1) * bsz * h..t * bsz * h];
            mm(&mut gates, g4, true, bsz, g4, h, hp, h, 1, w, g4, 1);
        }
        let base = t * bsz;
        for b in 0..bsz {
            let gr = &gates[b * g4..(b + 1) * g4];
            let row = (base + b) * 6 * h;
            for k in 0..3 * h {
                acts[row + k] = sigmoid_f32(gr[k]);
            }
            for k in 3 * h..g4 {
                acts[row + k] = tanh_f32(gr[k]);
            }
        }
        // Cell update, written with explicit indices to keep the borrow checker happy.
        for b in 0..bsz {
            let row = (base + b) * 6 * h;
            let prev = if t > 0 {
                Some((base - bsz + b) * 6 * h + 4 * h)
            } else {
                None
            };
            for j in 0..h {
                let cp = prev.map(|o| acts[o + j]).unwrap_or(0.0);
                let c = acts[row + h + j] * cp + acts[row + j] * acts[row + 3 * h + j];
                acts[row + 4 * h + j] = c;
            }
            for j in 0..h {
                let tc = tanh_f32(acts[row + 4 * h + j]);
                acts[row + 5 * h + j] = tc;
                let hv = acts[row + 2 * h + j] * tc;
                hs[(base + b) * h + j] = hv;
                sum[b * h + j] += hv;
            }
        }
    }
}

/// One direction's backpropagation through time, from its saved `acts` and `hs` (as
/// [`forward_direction`] wrote them) and the gradient of its sum `dsum` `[B, H]`: writes `dxw`
/// `[B, S, 4H]` and adds into `dw` `[H, 4H]`.
fn backward_direction(
    w: &[f32],
    acts: &[f32],
    hs: &[f32],
    dsum: &[f32],
    dxw: &mut [f32],
    dw: &mut [f32],
    (bsz, s, h): (usize, usize, usize),
) {
    let g4 = 4 * h;
    let mut dg = vec![0f32; bsz * g4];
    let mut dh_rec = vec![0f32; bsz * h];
    let mut dc_rec = vec![0f32; bsz * h];
    for t in (0..s).rev() {
        let base = t * bsz;
        for b in 0..bsz {
            let row = (base + b) * 6 * h;
            let a = &acts[row..row + 6 * h];
            let prev = if t > 0 {
                Some((base - bsz + b) * 6 * h + 4 * h)
            } else {
                None
            };
            for j in 0..h {
                let (i, f, o, gg, tc) = (a[j], a[h + j], a[2 * h + j], a[3 * h + j], a[5 * h + j]);
                let cp = prev.map(|p| acts[p + j]).unwrap_or(0.0);
                let dh = dsum[b * h + j] + dh_rec[b * h + j];
                let dc = dc_rec[b * h + j] + dh * o * (1.0 - tc * tc);
                let r = &mut dg[b * g4..(b + 1) * g4];
                r[j] = dc * gg * i * (1.0 - i);
                r[h + j] = dc * cp * f * (1.0 - f);
                r[2 * h + j] = dh * tc * o * (1.0 - o);
                r[3 * h + j] = dc * i * (1.0 - gg * gg);
                dc_rec[b * h + j] = dc * f;
            }
            let dst = (b * s + t) * g4;
            dxw[dst..dst + g4].copy_from_slice(&dg[b * g4..(b + 1) * g4]);
        }
        if t > 0 {
            // dh_{t-1} = dgates_t @ w_hh^T ; dW_hh += h_{t-1}^T @ dgates_t
            mm(&mut dh_rec, h, false, bsz, h, g4, &dg, g4, 1, w, 1, g4);
            let hp = &hs[(t - 1) * bsz * h..t * bsz * h];
            mm(dw, g4, true, h, g4, bsz, hp, 1, h, &dg, g4, 1);
        }
    }
}

/// Sum over steps of both directions' hidden states, `[2, B, H]`, from the input projections
/// `xw` `[2, B, S, 4H]` and recurrent weights `w_hh` `[2, H, 4H]` (f32).
pub fn bilstm_sum(xw: &Tensor, w_hh: &Tensor) -> candle_core::Result<Tensor> {
    let (two, b, s, g4) = xw.dims4()?;
    let h = g4 / 4;
    if two != 2 || w_hh.dims() != [2, h, g4] {
        candle_core::bail!("bilstm: shapes {:?} and {:?}", xw.dims(), w_hh.dims());
    }
    xw.contiguous()?.apply_op2(
        &w_hh.contiguous()?,
        BiLstm {
            b,
            s,
            h,
            saved: Mutex::new(None),
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use candle_core::{Device, Var};

    /// The same recurrence with per-step ops (through the fused cell), as a reference.
    fn reference(xw: &Tensor, w: &Tensor) -> Tensor {
        let (_, b, s, g4) = xw.dims4().unwrap();
        let h = g4 / 4;
        let mut hs: Option<Tensor> = None;
        let mut cs = Tensor::zeros((2, b, h), xw.dtype(), xw.device()).unwrap();
        let mut sum = Tensor::zeros((2, b, h), xw.dtype(), xw.device()).unwrap();
        for t in 0..s {
            let mut g = xw.narrow(2, t, 1).unwrap().squeeze(2).unwrap();
            if let Some(hp) = &hs {
                g = (g + hp.matmul(w).unwrap()).unwrap();
            }
            let hc = crate::lstm_cell::lstm_cell(&g, &cs, h).unwrap();
            let hn = hc.narrow(2, 0, h).unwrap();
            cs = hc.narrow(2, h, h).unwrap();
            sum = (sum + &hn).unwrap();
            hs = Some(hn);
        }
        sum
    }

    #[test]
    fn whole_sequence_op_matches_the_per_step_graph() {
        let (b, s, h) = (3, 5, 4);
        let mut rng = Rng::new(21);
        let mut rand = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.normal() as f32).collect() };
        let xw = Var::from_vec(rand(2 * b * s * 4 * h), (2, b, s, 4 * h), &Device::Cpu).unwrap();
        let w = Var::from_vec(rand(2 * h * 4 * h), (2, h, 4 * h), &Device::Cpu).unwrap();
        let mix = Tensor::from_vec(rand(2 * b * h), (2, b, h), &Device::Cpu).unwrap();
        let run = |f: &dyn Fn(&Tensor, &Tensor) -> Tensor| {
            let out = f(xw.as_tensor(), w.as_tensor());
            let g = (&out * &mix)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            (
                out.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                g.get(xw.as_tensor())
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
                g.get(w.as_tensor())
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
            )
        };
        let fast = run(&|x, w| bilstm_sum(x, w).unwrap());
        let slow = run(&|x, w| reference(x, w));
        for (name, a, b) in [
            ("output", &fast.0, &slow.0),
            ("d xw", &fast.1, &slow.1),
            ("d w_hh", &fast.2, &slow.2),
        ] {
            for (u, v) in a.iter().zip(b.iter()) {
                assert!((u - v).abs() < 1e-5 * (1.0 + v.abs()), "{name}: {u} vs {v}");
            }
        }
    }
}
