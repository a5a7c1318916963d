//! Fused layer norm and softmax (last dimension) as candle ops with hand-written backward
//! passes, f32 and f64.
//!
//! Written with generic ops, a layer norm is about a dozen tracked tensors and a softmax five;
//! with their backward passes they were a large share of a transformer training step. These
//! ops do one pass each way. Their gradients are exact (first-order autodiff is all that MAML's
//! finite-difference Hessian-vector products need), checked against finite differences in f64.

use crate::fastmath::exp_f32;
use crate::matmul::{mm, Unit};
use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Shape, Tensor};

trait Real:
    Copy
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
{
    const ZERO: Self;
    const ONE: Self;
    fn of(v: usize) -> Self;
    fn of_f64(v: f64) -> Self;
    fn sqrt(self) -> Self;
    fn exp(self) -> Self;
}

impl Real for f32 {
    const ZERO: f32 = 0.0;
    const ONE: f32 = 1.0;
    fn of(v: usize) -> f32 {
        v as f32
    }
    fn of_f64(v: f64) -> f32 {
        v as f32
    }
    fn sqrt(self) -> f32 {
        f32::sqrt(self)
    }
    fn exp(self) -> f32 {
        exp_f32(self)
    }
}

impl Real for f64 {
    const ZERO: f64 = 0.0;
    const ONE: f64 = 1.0;
    fn of(v: usize) -> f64 {
        v as f64
    }
    fn of_f64(v: f64) -> f64 {
        v
    }
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    fn exp(self) -> f64 {
        f64::exp(self)
    }
}

fn cont<'a, T>(v: &'a [T], l: &Layout) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("fused op: non-contiguous input"),
    }
}

/// A custom op's backward pass written once for both float types: it gets the flattened,
/// contiguous values of the `I` tensors it needs and returns `O` flattened gradients.
///
/// Every op here needs the same dispatch around its kernel (pick f32 or f64 from the dtype,
/// copy the tensors out, shape the gradients back); [`backward`] does it for all of them.
trait BackwardKernel<const I: usize, const O: usize> {
    /// The op's name in error messages.
    const OP: &'static str;
    /// The gradients, flattened, in the element type `T` of the inputs.
    fn grads<T: Real + Unit>(&self, inputs: [&[T]; I]) -> [Vec<T>; O];
}

/// Runs `kernel` in the dtype of `inputs[0]` (f32 or f64; anything else is an error naming the
/// op) and gives gradient `k` the shape and device of `like[k]`.
fn backward<K: BackwardKernel<I, O>, const I: usize, const O: usize>(
    kernel: &K,
    inputs: [&Tensor; I],
    like: [&Tensor; O],
) -> candle_core::Result<[Tensor; O]> {
    match inputs[0].dtype() {
        candle_core::DType::F32 => backward_in::<f32, K, I, O>(kernel, inputs, like),
        candle_core::DType::F64 => backward_in::<f64, K, I, O>(kernel, inputs, like),
        d => candle_core::bail!("{}: unsupported dtype {d:?}", K::OP),
    }
}

/// [`backward`] in one element type.
fn backward_in<T, K, const I: usize, const O: usize>(
    kernel: &K,
    inputs: [&Tensor; I],
    like: [&Tensor; O],
) -> candle_core::Result<[Tensor; O]>
where
    T: Real + Unit + candle_core::WithDType,
    K: BackwardKernel<I, O>,
{
    let values = inputs
        .iter()
        .map(|t| t.contiguous()?.flatten_all()?.to_vec1::<T>())
        .collect::<candle_core::Result<Vec<Vec<T>>>>()?;
    let grads = kernel.grads(std::array::from_fn(|i| values[i].as_slice()));
    let tensors = grads
        .into_iter()
        .zip(like)
        .map(|(g, l)| Tensor::from_vec(g, l.dims(), l.device()))
        .collect::<candle_core::Result<Vec<Tensor>>>()?;
    match tensors.try_into() {
        Ok(t) => Ok(t),
        Err(_) => candle_core::bail!("{}: wrong number of gradients", K::OP),
    }
}

/// Per row: mean and 1/std.
fn stats<T: Real>(row: &[T], eps: T) -> (T, T) {
    let d = T::of(row.len());
    let mut m = T::ZERO;
    for &v in row {
        m += v;
    }
    let m = m / d;
    let mut var = T::ZERO;
    for &v in row {
        var += (v - m) * (v - m);
    }
    (m, T::ONE / (var / d + eps).sqrt())
}

fn ln_fwd<T: Real>(x: &[T], g: &[T], b: &[T], eps: f64) -> Vec<T> {
    let d = g.len();
    let eps = T::of_f64(eps);
    let mut out = vec![T::ZERO; x.len()];
    for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        let (m, r) = stats(row, eps);
        for j in 0..d {
            o[j] = (row[j] - m) * r * g[j] + b[j];
        }
    }
    out
}

fn ln_bwd<T: Real>(x: &[T], g: &[T], dy: &[T], eps: f64) -> (Vec<T>, Vec<T>, Vec<T>) {
    let d = g.len();
    let eps = T::of_f64(eps);
    let mut dx = vec![T::ZERO; x.len()];
    let mut dg = vec![T::ZERO; d];
    let mut db = vec![T::ZERO; d];
    let dn = T::of(d);
    for ((row, dyr), dxr) in x
        .chunks_exact(d)
        .zip(dy.chunks_exact(d))
        .zip(dx.chunks_exact_mut(d))
    {
        let (m, r) = stats(row, eps);
        let mut s1 = T::ZERO;
        let mut s2 = T::ZERO;
        for j in 0..d {
            let xh = (row[j] - m) * r;
            let dxh = dyr[j] * g[j];
            db[j] += dyr[j];
            dg[j] += dyr[j] * xh;
            s1 += dxh;
            s2 += dxh * xh;
        }
        let (s1, s2) = (s1 / dn, s2 / dn);
        for j in 0..d {
            let xh = (row[j] - m) * r;
            dxr[j] = r * (dyr[j] * g[j] - s1 - xh * s2);
        }
    }
    (dx, dg, db)
}

struct LayerNorm {
    eps: f64,
}

impl CustomOp3 for LayerNorm {
    fn name(&self) -> &'static str {
        "fused-layer-norm"
    }

    #[allow(clippy::too_many_arguments)]
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(x), CpuStorage::F32(g), CpuStorage::F32(b)) => {
                CpuStorage::F32(ln_fwd(cont(x, l1)?, cont(g, l2)?, cont(b, l3)?, self.eps))
            }
            (CpuStorage::F64(x), CpuStorage::F64(g), CpuStorage::F64(b)) => {
                CpuStorage::F64(ln_fwd(cont(x, l1)?, cont(g, l2)?, cont(b, l3)?, self.eps))
            }
            _ => candle_core::bail!("fused layer norm: f32 or f64 inputs of one dtype"),
        };
        Ok((out, l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        g: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let [dx, dg, db] = backward(self, [x, g, dy], [x, g, b])?;
        Ok((Some(dx), Some(dg), Some(db)))
    }
}

impl BackwardKernel<3, 3> for LayerNorm {
    const OP: &'static str = "fused layer norm";
    fn grads<T: Real + Unit>(&self, [x, g, dy]: [&[T]; 3]) -> [Vec<T>; 3] {
        let (dx, dg, db) = ln_bwd(x, g, dy, self.eps);
        [dx, dg, db]
    }
}

/// Layer norm over the last dimension: `(x - mean) / sqrt(var + eps) * gain + bias`.
pub fn layer_norm(
    x: &Tensor,
    gain: &Tensor,
    bias: &Tensor,
    eps: f64,
) -> candle_core::Result<Tensor> {
    let d = gain.elem_count();
    if x.dims().last() != Some(&d) || bias.elem_count() != d {
        candle_core::bail!(
            "layer norm: input {:?}, gain {:?}, bias {:?}",
            x.dims(),
            gain.dims(),
            bias.dims()
        );
    }
    x.contiguous()?
        .apply_op3(&gain.contiguous()?, &bias.contiguous()?, LayerNorm { eps })
}

fn lin_fwd<T: Real + Unit>(x: &[T], w: &[T], b: &[T], rows: usize, inp: usize) -> Vec<T> {
    let out = b.len();
    let mut y = Vec::with_capacity(rows * out);
    for _ in 0..rows {
        y.extend_from_slice(b);
    }
    mm(&mut y, out, true, rows, out, inp, x, inp, 1, w, out, 1);
    y
}

fn lin_bwd<T: Real + Unit>(
    x: &[T],
    w: &[T],
    dy: &[T],
    rows: usize,
    inp: usize,
    out: usize,
) -> (Vec<T>, Vec<T>, Vec<T>) {
    let mut dx = vec![T::ZERO; rows * inp];
    let mut dw = vec![T::ZERO; inp * out];
    let mut db = vec![T::ZERO; out];
    mm(&mut dx, inp, false, rows, inp, out, dy, out, 1, w, 1, out);
    mm(&mut dw, out, false, inp, out, rows, x, 1, inp, dy, out, 1);
    for row in dy.chunks_exact(out) {
        for (d, &v) in db.iter_mut().zip(row) {
            *d += v;
        }
    }
    (dx, dw, db)
}

struct Linear;

impl CustomOp3 for Linear {
    fn name(&self) -> &'static str {
        "fused-linear"
    }

    #[allow(clippy::too_many_arguments)]
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (rows, inp) = l1.shape().dims2()?;
        let out = l3.shape().elem_count();
        let y = match (s1, s2, s3) {
            (CpuStorage::F32(x), CpuStorage::F32(w), CpuStorage::F32(b)) => {
                CpuStorage::F32(lin_fwd(cont(x, l1)?, cont(w, l2)?, cont(b, l3)?, rows, inp))
            }
            (CpuStorage::F64(x), CpuStorage::F64(w), CpuStorage::F64(b)) => {
                CpuStorage::F64(lin_fwd(cont(x, l1)?, cont(w, l2)?, cont(b, l3)?, rows, inp))
            }
            _ => candle_core::bail!("fused linear: f32 or f64 inputs of one dtype"),
        };
        Ok((y, Shape::from((rows, out))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (rows, inp) = x.dims2()?;
        let out = b.elem_count();
        let kernel = LinearBackward { rows, inp, out };
        let [dx, dw, db] = backward(&kernel, [x, w, dy], [x, w, b])?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

/// The backward pass of [`Linear`], which needs the shapes the flattened values lost.
struct LinearBackward {
    rows: usize,
    inp: usize,
    out: usize,
}

impl BackwardKernel<3, 3> for LinearBackward {
    const OP: &'static str = "fused linear";
    fn grads<T: Real + Unit>(&self, [x, w, dy]: [&[T]; 3]) -> [Vec<T>; 3] {
        let (dx, dw, db) = lin_bwd(x, w, dy, self.rows, self.inp, self.out);
        [dx, dw, db]
    }
}

/// `x @ w + b` for `x` `[rows, in]`, `w` `[in, out]`, `b` `[out]`, as one op (one gemm forward,
/// two backward, and a column sum for the bias).
pub fn linear2d(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let (_, inp) = x.dims2()?;
    let (wi, wo) = w.dims2()?;
    if wi != inp || b.elem_count() != wo {
        candle_core::bail!(
            "linear: input {:?}, weight {:?}, bias {:?}",
            x.dims(),
            w.dims(),
            b.dims()
        );
    }
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, Linear)
}

fn sm_fwd<T: Real>(x: &[T], d: usize) -> Vec<T> {
    let mut out = vec![T::ZERO; x.len()];
    for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        let mx = row.iter().fold(row[0], |m, &v| if v > m { v } else { m });
        // Separate loops so the exponentials vectorise (the sum is a sequential reduction).
        for (oj, &xj) in o.iter_mut().zip(row) {
            *oj = (xj - mx).exp();
        }
        let mut s = T::ZERO;
        for &v in o.iter() {
            s += v;
        }
        let inv = T::ONE / s;
        for v in o.iter_mut() {
            *v = *v * inv;
        }
    }
    out
}

fn gelu_fwd<T: Real>(x: &[T]) -> Vec<T> {
    let k = T::of_f64(1.702);
    x.iter()
        .map(|&v| v * (T::ONE / (T::ONE + (T::ZERO - k * v).exp())))
        .collect()
}

fn gelu_bwd<T: Real>(x: &[T], dy: &[T]) -> Vec<T> {
    let k = T::of_f64(1.702);
    x.iter()
        .zip(dy)
        .map(|(&v, &g)| {
            let s = T::ONE / (T::ONE + (T::ZERO - k * v).exp());
            g * (s + v * k * s * (T::ONE - s))
        })
        .collect()
}

struct Gelu;

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "fused-gelu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let out = match s {
            CpuStorage::F32(x) => CpuStorage::F32(gelu_fwd(cont(x, l)?)),
            CpuStorage::F64(x) => CpuStorage::F64(gelu_fwd(cont(x, l)?)),
            _ => candle_core::bail!("fused gelu: f32 or f64 only"),
        };
        Ok((out, l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, dy: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let [dx] = backward(self, [x, dy], [x])?;
        Ok(Some(dx))
    }
}

impl BackwardKernel<2, 1> for Gelu {
    const OP: &'static str = "fused gelu";
    fn grads<T: Real + Unit>(&self, [x, dy]: [&[T]; 2]) -> [Vec<T>; 1] {
        [gelu_bwd(x, dy)]
    }
}

/// GELU in its sigmoid form, `x * sigmoid(1.702 x)`, as one op.
pub fn gelu(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(Gelu)
}

fn sm_bwd<T: Real>(y: &[T], dy: &[T], d: usize) -> Vec<T> {
    let mut dx = vec![T::ZERO; y.len()];
    for ((yr, dyr), dxr) in y
        .chunks_exact(d)
        .zip(dy.chunks_exact(d))
        .zip(dx.chunks_exact_mut(d))
    {
        let mut dot = T::ZERO;
        for j in 0..d {
            dot += yr[j] * dyr[j];
        }
        for j in 0..d {
            dxr[j] = yr[j] * (dyr[j] - dot);
        }
    }
    dx
}

struct Softmax;

impl CustomOp1 for Softmax {
    fn name(&self) -> &'static str {
        "fused-softmax"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = *l.shape().dims().last().unwrap_or(&1);
        let out = match s {
            CpuStorage::F32(x) => CpuStorage::F32(sm_fwd(cont(x, l)?, d)),
            CpuStorage::F64(x) => CpuStorage::F64(sm_fwd(cont(x, l)?, d)),
            _ => candle_core::bail!("fused softmax: f32 or f64 only"),
        };
        Ok((out, l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, y: &Tensor, dy: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let d = *y.dims().last().unwrap_or(&1);
        let [dx] = backward(&SoftmaxBackward { d }, [y, dy], [y])?;
        Ok(Some(dx))
    }
}

/// The backward pass of [`Softmax`] (from its output), rows of `d` values.
struct SoftmaxBackward {
    d: usize,
}

impl BackwardKernel<2, 1> for SoftmaxBackward {
    const OP: &'static str = "fused softmax";
    fn grads<T: Real + Unit>(&self, [y, dy]: [&[T]; 2]) -> [Vec<T>; 1] {
        [sm_bwd(y, dy, self.d)]
    }
}

/// Softmax over the last dimension.
pub fn softmax_last(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(Softmax)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use candle_core::{Device, Var};

    fn fd_check(f: &dyn Fn(&[Tensor]) -> Tensor, inputs: Vec<Vec<f64>>, shapes: Vec<Vec<usize>>) {
        let vars: Vec<Var> = inputs
            .iter()
            .zip(&shapes)
            .map(|(v, s)| Var::from_vec(v.clone(), s.as_slice(), &Device::Cpu).unwrap())
            .collect();
        let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let grads = f(&ts).backward().unwrap();
        let eps = 1e-6;
        for (i, v) in inputs.iter().enumerate() {
            let g = grads
                .get(&ts[i])
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f64>()
                .unwrap();
            for k in 0..v.len() {
                let eval = |delta: f64| {
                    let ts: Vec<Tensor> = inputs
                        .iter()
                        .zip(&shapes)
                        .enumerate()
                        .map(|(j, (w, s))| {
                            let mut w = w.clone();
                            if j == i {
                                w[k] += delta;
                            }
                            Tensor::from_vec(w, s.as_slice(), &Device::Cpu).unwrap()
                        })
                        .collect();
                    f(&ts).to_scalar::<f64>().unwrap()
                };
                let fd = (eval(eps) - eval(-eps)) / (2.0 * eps);
                assert!(
                    (fd - g[k]).abs() < 1e-7 * (1.0 + fd.abs()),
                    "input {i} elem {k}: {fd} vs {}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn fused_layer_norm_and_softmax_have_exact_gradients() {
        let mut rng = Rng::new(5);
        let mut r = |n: usize| -> Vec<f64> { (0..n).map(|_| rng.normal()).collect() };
        let mix = Tensor::from_vec(r(12), (3, 4), &Device::Cpu).unwrap();
        let m2 = mix.clone();
        fd_check(
            &move |t| {
                (layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap() * &m2)
                    .unwrap()
                    .sum_all()
                    .unwrap()
            },
            vec![r(12), r(4), r(4)],
            vec![vec![3, 4], vec![4], vec![4]],
        );
        fd_check(
            &move |t| {
                (softmax_last(&t[0]).unwrap() * &mix)
                    .unwrap()
                    .sum_all()
                    .unwrap()
            },
            vec![r(12)],
            vec![vec![3, 4]],
        );
    }

    #[test]
    fn fused_linear_and_gelu_have_exact_gradients() {
        let mut rng = Rng::new(6);
        let mut r = |n: usize| -> Vec<f64> { (0..n).map(|_| rng.normal()).collect() };
        let mix = Tensor::from_vec(r(6), (2, 3), &Device::Cpu).unwrap();
        let m2 = mix.clone();
        fd_check(
            &move |t| {
                (linear2d(&t[0], &t[1], &t[2]).unwrap() * &m2)
                    .unwrap()
                    .sum_all()
                    .unwrap()
            },
            vec![r(8), r(12), r(3)],
            vec![vec![2, 4], vec![4, 3], vec![3]],
        );
        fd_check(
            &move |t| (gelu(&t[0]).unwrap() * &mix).unwrap().sum_all().unwrap(),
            vec![r(6)],
            vec![vec![2, 3]],
        );
    }

    #[test]
    fn backward_refuses_other_dtypes_naming_the_op() {
        let x = Tensor::new(&[1u32, 2], &Device::Cpu).unwrap();
        let err = backward(&Gelu, [&x, &x], [&x]).unwrap_err().to_string();
        assert!(err.contains("fused gelu") && err.contains("U32"), "{err}");
    }

    #[test]
    fn fused_ops_match_the_generic_formulas() {
        let x = Tensor::new(&[[1.0f32, 2.0, 4.0], [-1.0, 0.0, 3.0]], &Device::Cpu).unwrap();
        let g = Tensor::new(&[1.0f32, 0.5, 2.0], &Device::Cpu).unwrap();
        let b = Tensor::new(&[0.0f32, 1.0, -1.0], &Device::Cpu).unwrap();
        let a = layer_norm(&x, &g, &b, 1e-5)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        let mean = x.mean_keepdim(1).unwrap();
        let xc = x.broadcast_sub(&mean).unwrap();
        let var = xc.sqr().unwrap().mean_keepdim(1).unwrap();
        let e = xc
            .broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap())
            .unwrap()
            .broadcast_mul(&g)
            .unwrap()
            .broadcast_add(&b)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        for (u, v) in a.iter().flatten().zip(e.iter().flatten()) {
            assert!((u - v).abs() < 1e-5);
        }
        let s = softmax_last(&x).unwrap().to_vec2::<f32>().unwrap();
        let t = candle_nn::ops::softmax(&x, 1)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        for (u, v) in s.iter().flatten().zip(t.iter().flatten()) {
            assert!((u - v).abs() < 1e-6);
        }
    }
}
