//! A fused LSTM cell as one candle op with a hand-written backward pass.
//!
//! Through generic ops, one cell step is about a dozen tracked tensors (four gate slices, two
//! sigmoids, two tanhs, products and sums), and candle's backward of each slice materialises a
//! zero-padded full-size gradient. Fused, a step is one op in each direction; the backward
//! recomputes the gate activations from the saved pre-activations (cheap element-wise work).
//! Used only in supervised training (first-order); a test checks the gradient against finite
//! differences in f64.

use crate::fastmath::{sigmoid_f32, tanh_f32};
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};

trait Act:
    Copy + std::ops::Add<Output = Self> + std::ops::Mul<Output = Self> + std::ops::Sub<Output = Self>
{
    const ONE: Self;
    const ZERO: Self;
    fn sig(self) -> Self;
    fn th(self) -> Self;
}

impl Act for f32 {
    const ONE: f32 = 1.0;
    const ZERO: f32 = 0.0;
    fn sig(self) -> f32 {
        sigmoid_f32(self)
    }
    fn th(self) -> f32 {
        tanh_f32(self)
    }
}

impl Act for f64 {
    const ONE: f64 = 1.0;
    const ZERO: f64 = 0.0;
    fn sig(self) -> f64 {
        1.0 / (1.0 + (-self).exp())
    }
    fn th(self) -> f64 {
        self.tanh()
    }
}

/// Gate pre-activations `[.., 4H]` (order i, f, o, g) and previous cell `[.., H]` ->
/// `[.., 2H]` = (h, c). The forward pass keeps the activations for the backward pass (each step
/// of a recurrence is its own op instance, so the cache belongs to that step).
struct Cell {
    h: usize,
    cache: std::sync::Mutex<Option<CacheData>>,
}

enum CacheData {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// Per row: activations `[4H]` (sigmoid i, f, o; tanh g), then c `[H]`, then tanh(c) `[H]`.
fn forward<T: Act>(g: &[T], c_prev: &[T], h: usize) -> (Vec<T>, Vec<T>) {
    let rows = c_prev.len() / h;
    let zero = T::ZERO;
    let mut out = vec![zero; rows * 2 * h];
    let mut cache = vec![zero; rows * 6 * h];
    for r in 0..rows {
        let gr = &g[r * 4 * h..(r + 1) * 4 * h];
        let cp = &c_prev[r * h..(r + 1) * h];
        let cr = &mut cache[r * 6 * h..(r + 1) * 6 * h];
        let (act, rest) = cr.split_at_mut(4 * h);
        let (cs, tcs) = rest.split_at_mut(h);
        for (a, &x) in act[..3 * h].iter_mut().zip(&gr[..3 * h]) {
            *a = x.sig();
        }
        for (a, &x) in act[3 * h..].iter_mut().zip(&gr[3 * h..]) {
            *a = x.th();
        }
        for j in 0..h {
            cs[j] = act[h + j] * cp[j] + act[j] * act[3 * h + j];
        }
        for (t, &c) in tcs.iter_mut().zip(cs.iter()) {
            *t = c.th();
        }
        let o = &mut out[r * 2 * h..(r + 1) * 2 * h];
        for j in 0..h {
            o[j] = act[2 * h + j] * tcs[j];
        }
        o[h..].copy_from_slice(cs);
    }
    (out, cache)
}

fn backward<T: Act>(cache: &[T], c_prev: &[T], grad: &[T], h: usize) -> (Vec<T>, Vec<T>) {
    let rows = c_prev.len() / h;
    let one = T::ONE;
    let zero = T::ZERO;
    let mut dg = vec![zero; rows * 4 * h];
    let mut dcp = vec![zero; rows * h];
    for r in 0..rows {
        let cr = &cache[r * 6 * h..(r + 1) * 6 * h];
        let (act, rest) = cr.split_at(4 * h);
        let tcs = &rest[h..];
        let cp = &c_prev[r * h..(r + 1) * h];
        let gd = &grad[r * 2 * h..(r + 1) * 2 * h];
        let dgr = &mut dg[r * 4 * h..(r + 1) * 4 * h];
        let dcr = &mut dcp[r * h..(r + 1) * h];
        for j in 0..h {
            let (i, f, o, gg) = (act[j], act[h + j], act[2 * h + j], act[3 * h + j]);
            let tc = tcs[j];
            let dh = gd[j];
            let dc = gd[h + j] + dh * o * (one - tc * tc);
            dgr[j] = dc * gg * i * (one - i);
            dgr[h + j] = dc * cp[j] * f * (one - f);
            dgr[2 * h + j] = dh * tc * o * (one - o);
            dgr[3 * h + j] = dc * i * (one - gg * gg);
            dcr[j] = dc * f;
        }
    }
    (dg, dcp)
}

fn slice<'a, T>(v: &'a [T], l: &Layout) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("lstm cell: non-contiguous input"),
    }
}

impl CustomOp2 for Cell {
    fn name(&self) -> &'static str {
        "lstm-cell"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let mut dims = l2.shape().dims().to_vec();
        *dims.last_mut().expect("rank >= 1") = 2 * self.h;
        let (out, cache) = match (s1, s2) {
            (CpuStorage::F32(g), CpuStorage::F32(c)) => {
                let (o, k) = forward(slice(g, l1)?, slice(c, l2)?, self.h);
                (CpuStorage::F32(o), CacheData::F32(k))
            }
            (CpuStorage::F64(g), CpuStorage::F64(c)) => {
                let (o, k) = forward(slice(g, l1)?, slice(c, l2)?, self.h);
                (CpuStorage::F64(o), CacheData::F64(k))
            }
            _ => candle_core::bail!("lstm cell: f32 or f64 inputs of one dtype"),
        };
        *self.cache.lock().expect("cache lock") = Some(cache);
        Ok((out, Shape::from(dims)))
    }

    fn bwd(
        &self,
        gates: &Tensor,
        c_prev: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let dev = gates.device();
        let guard = self.cache.lock().expect("cache lock");
        let (dg, dc) = match guard.as_ref() {
            Some(CacheData::F32(k)) => {
                let c = c_prev.flatten_all()?.to_vec1::<f32>()?;
                let d = grad.flatten_all()?.to_vec1::<f32>()?;
                let (a, b) = backward(k, &c, &d, self.h);
                (
                    Tensor::from_vec(a, gates.dims(), dev)?,
                    Tensor::from_vec(b, c_prev.dims(), dev)?,
                )
            }
            Some(CacheData::F64(k)) => {
                let c = c_prev.flatten_all()?.to_vec1::<f64>()?;
                let d = grad.flatten_all()?.to_vec1::<f64>()?;
                let (a, b) = backward(k, &c, &d, self.h);
                (
                    Tensor::from_vec(a, gates.dims(), dev)?,
                    Tensor::from_vec(b, c_prev.dims(), dev)?,
                )
            }
            None => candle_core::bail!("lstm cell: backward before forward"),
        };
        Ok((Some(dg), Some(dc)))
    }
}

/// One LSTM step: `gates` `[.., 4H]` (i, f, o, g pre-activations), `c_prev` `[.., H]` ->
/// `[.., 2H]`, the new hidden state then the new cell state.
pub fn lstm_cell(gates: &Tensor, c_prev: &Tensor, hidden: usize) -> candle_core::Result<Tensor> {
    gates.contiguous()?.apply_op2(
        &c_prev.contiguous()?,
        Cell {
            h: hidden,
            cache: std::sync::Mutex::new(None),
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use candle_core::{Device, Var};

    #[test]
    fn fused_cell_matches_generic_ops_and_finite_differences() {
        let h = 3;
        let mut rng = Rng::new(9);
        let gv: Vec<f64> = (0..2 * 4 * h).map(|_| rng.normal()).collect();
        let cv: Vec<f64> = (0..2 * h).map(|_| rng.normal()).collect();
        let wv: Vec<f64> = (0..2 * 2 * h).map(|_| rng.normal()).collect();
        let w = Tensor::from_vec(wv, (2, 2 * h), &Device::Cpu).unwrap();
        let loss = |g: &Tensor, c: &Tensor| -> Tensor {
            (lstm_cell(g, c, h).unwrap() * &w)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        let g = Var::from_vec(gv.clone(), (2, 4 * h), &Device::Cpu).unwrap();
        let c = Var::from_vec(cv.clone(), (2, h), &Device::Cpu).unwrap();
        let grads = loss(g.as_tensor(), c.as_tensor()).backward().unwrap();
        let dg = grads
            .get(g.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        let dc = grads
            .get(c.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        let eps = 1e-6;
        let eval = |gv: &[f64], cv: &[f64]| -> f64 {
            let g = Tensor::from_vec(gv.to_vec(), (2, 4 * h), &Device::Cpu).unwrap();
            let c = Tensor::from_vec(cv.to_vec(), (2, h), &Device::Cpu).unwrap();
            loss(&g, &c).to_scalar::<f64>().unwrap()
        };
        for k in 0..gv.len() {
            let (mut p, mut m) = (gv.clone(), gv.clone());
            p[k] += eps;
            m[k] -= eps;
            let fd = (eval(&p, &cv) - eval(&m, &cv)) / (2.0 * eps);
            assert!((fd - dg[k]).abs() < 1e-7, "gate {k}: {fd} vs {}", dg[k]);
        }
        for k in 0..cv.len() {
            let (mut p, mut m) = (cv.clone(), cv.clone());
            p[k] += eps;
            m[k] -= eps;
            let fd = (eval(&gv, &p) - eval(&gv, &m)) / (2.0 * eps);
            assert!((fd - dc[k]).abs() < 1e-7, "cell {k}: {fd} vs {}", dc[k]);
        }
        // Forward equals the textbook formulas.
        let out = lstm_cell(g.as_tensor(), c.as_tensor(), h)
            .unwrap()
            .to_vec2::<f64>()
            .unwrap();
        let s = |x: f64| 1.0 / (1.0 + (-x).exp());
        for r in 0..2 {
            for j in 0..h {
                let gr = &gv[r * 4 * h..];
                let cn = s(gr[h + j]) * cv[r * h + j] + s(gr[j]) * gr[3 * h + j].tanh();
                assert!((out[r][h + j] - cn).abs() < 1e-12);
                assert!((out[r][j] - s(gr[2 * h + j]) * cn.tanh()).abs() < 1e-12);
            }
        }
    }
}
