//! Vectorisable `exp`, `sigmoid` and `tanh` for f32; sigmoid and tanh as candle custom ops with
//! backward (the fused softmax uses `exp_f32` directly).
//!
//! candle's CPU unary ops call the scalar libm functions one element at a time; in the BiLSTM
//! and the transformer these took about a quarter of a training step (`perf`: `__expm1f`,
//! `__tanhf`, `__expf`). These kernels use Cody-Waite range reduction and a degree-6 polynomial
//! written so the compiler can vectorise the loop (relative error below 3e-7). f64 tensors use
//! the exact std functions, so the f64 gradient tests see exact functions.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;
/// 1.5 * 2^23: adding and subtracting it rounds an f32 to the nearest integer with plain SSE2.
const ROUND: f32 = 12_582_912.0;

/// `e^x` for f32, branch-free (vectorisable); saturates below -87 and above 88.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // `n` as an integer, read from `t`'s bits (t lies in [2^23, 2^24), where consecutive
    // integers have consecutive bit patterns) rather than by `n as i32`: Rust's saturating
    // float-to-int cast has a NaN branch that kept every loop calling this scalar (`perf`: the
    // single-window check spent most of its time in scalar `exp`). Same value, same bits.
    let ni = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let scale = f32::from_bits((ni.wrapping_add(127) as u32) << 23);
    p * scale
}

/// `1 / (1 + e^-x)` for f32.
#[inline(always)]
pub fn sigmoid_f32(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

/// `tanh x` for f32: `2 sigmoid(2x) - 1`, with an odd polynomial near 0 for relative accuracy.
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    let big = 2.0 / (1.0 + exp_f32(-2.0 * x)) - 1.0;
    let x2 = x * x;
    let small = x * (1.0 + x2 * (-1.0 / 3.0 + x2 * (2.0 / 15.0 + x2 * (-17.0 / 315.0))));
    if x.abs() < 0.125 {
        small
    } else {
        big
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Sigmoid,
    Tanh,
}

struct Fast(Kind);

fn map<T: Copy>(src: &[T], layout: &Layout, f: impl Fn(T) -> T) -> candle_core::Result<Vec<T>> {
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(src[a..b].iter().map(|&v| f(v)).collect()),
        // The public wrappers make their input contiguous first.
        None => candle_core::bail!("fast math op on a non-contiguous tensor"),
    }
}

impl CustomOp1 for Fast {
    fn name(&self) -> &'static str {
        match self.0 {
            Kind::Sigmoid => "fast-sigmoid",
            Kind::Tanh => "fast-tanh",
        }
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let out = match (storage, self.0) {
            (CpuStorage::F32(s), Kind::Sigmoid) => CpuStorage::F32(map(s, layout, sigmoid_f32)?),
            (CpuStorage::F32(s), Kind::Tanh) => CpuStorage::F32(map(s, layout, tanh_f32)?),
            (CpuStorage::F64(s), Kind::Sigmoid) => {
                CpuStorage::F64(map(s, layout, |v| 1.0 / (1.0 + (-v).exp()))?)
            }
            (CpuStorage::F64(s), Kind::Tanh) => CpuStorage::F64(map(s, layout, f64::tanh)?),
            _ => candle_core::bail!("{}: only f32 and f64 tensors are supported", self.name()),
        };
        Ok((out, layout.shape().clone()))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let d = match self.0 {
            Kind::Sigmoid => (res * res.affine(-1.0, 1.0)?)?,
            Kind::Tanh => res.sqr()?.affine(-1.0, 1.0)?,
        };
        Ok(Some((grad * d)?))
    }
}

/// Element-wise logistic sigmoid with a backward pass.
pub fn sigmoid(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(Fast(Kind::Sigmoid))
}

/// Element-wise tanh with a backward pass.
pub fn tanh(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(Fast(Kind::Tanh))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};

    #[test]
    fn fast_functions_match_std_within_3e7() {
        let mut worst = [0f64; 3];
        for i in -200_000..=200_000 {
            let x = i as f32 * 1e-4 * 4.0; // [-80, 80]
            let e = (x as f64).exp();
            worst[0] = worst[0].max(((exp_f32(x) as f64) - e).abs() / e);
            let s = 1.0 / (1.0 + (-(x as f64)).exp());
            worst[1] = worst[1].max(((sigmoid_f32(x) as f64) - s).abs());
            let t = (x as f64).tanh();
            worst[2] = worst[2].max(((tanh_f32(x) as f64) - t).abs() / t.abs().max(1e-3));
        }
        assert!(worst[0] < 3e-7, "exp rel err {}", worst[0]);
        assert!(worst[1] < 3e-7, "sigmoid abs err {}", worst[1]);
        assert!(worst[2] < 1e-6, "tanh rel err {}", worst[2]);
        assert_eq!(exp_f32(-1000.0), exp_f32(-87.0));
        assert!(exp_f32(1000.0).is_finite());
    }

    /// The vectorisable exponent extraction must give the very bits the `n as i32` form did
    /// (every result computed before the change stays as it was): every f32 from -100 to 100
    /// whose bit pattern is a multiple of 61, and the clamp's edges.
    #[test]
    fn regression_exp_without_the_saturating_cast_gives_the_same_bits() {
        fn exp_as_cast(x: f32) -> f32 {
            let x = x.clamp(-87.0, 88.0);
            let n = (x * LOG2E + ROUND) - ROUND;
            let r = x - n * LN2_HI - n * LN2_LO;
            let p = 1.0
                + r * (1.0
                    + r * (0.5
                        + r * (1.0 / 6.0
                            + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
            p * f32::from_bits(((n as i32 + 127) as u32) << 23)
        }
        let mut checked = 0u64;
        for hi in [0u32, 0x8000_0000] {
            for b in (0..=100f32.to_bits()).step_by(61) {
                let x = f32::from_bits(b | hi);
                assert_eq!(exp_f32(x).to_bits(), exp_as_cast(x).to_bits(), "x = {x}");
                checked += 1;
            }
        }
        for x in [-1e9f32, -87.0, -86.99999, 87.99999, 88.0, 1e9, 0.0, -0.0] {
            assert_eq!(exp_f32(x).to_bits(), exp_as_cast(x).to_bits(), "x = {x}");
        }
        assert!(checked > 30_000_000, "{checked}");
    }

    #[test]
    fn ops_have_the_right_gradient_and_strided_input_works() {
        let x = Var::new(&[[-1.0f64, 0.5], [2.0, -0.1]], &Device::Cpu).unwrap();
        let sig_d: fn(f64) -> f64 = |v| {
            let s = 1.0 / (1.0 + (-v).exp());
            s * (1.0 - s)
        };
        let tanh_d: fn(f64) -> f64 = |v| 1.0 - v.tanh() * v.tanh();
        type Op = fn(&Tensor) -> candle_core::Result<Tensor>;
        for (f, df) in [(sigmoid as Op, sig_d), (tanh as Op, tanh_d)] {
            let y = f(x.as_tensor()).unwrap().sum_all().unwrap();
            let g = y.backward().unwrap();
            let g = g
                .get(x.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f64>()
                .unwrap();
            let xs = x
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f64>()
                .unwrap();
            for (gi, xi) in g.iter().zip(&xs) {
                assert!((gi - df(*xi)).abs() < 1e-12);
            }
        }
        let t = Tensor::new(&[[1.0f32, 2.0], [3.0, 4.0]], &Device::Cpu)
            .unwrap()
            .t()
            .unwrap();
        let e = sigmoid(&t)
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap()
            .to_vec2::<f64>()
            .unwrap();
        assert!((e[0][1] - 1.0 / (1.0 + (-3f64).exp())).abs() < 1e-6);
    }
}
