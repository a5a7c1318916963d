//! Functional building blocks shared by the networks, written only with ops that have a backward
//! pass in candle (no fused `layer_norm` or `softmax_last_dim`).

use crate::error::{CandleContext, Result};
use candle_core::{DType, Tensor};

/// A network written as a pure function of its parameters, the form MAML needs.
pub trait Functional {
    /// Network output (logits or regression values) for a batch `x`.
    fn forward(&self, params: &[Tensor], x: &Tensor) -> Result<Tensor>;
    /// Floating-point type of the parameters and inputs.
    fn dtype(&self) -> DType;
}

/// Training losses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Loss {
    /// Mean cross-entropy of logits `[N, C]` against `u32` labels `[N]`.
    CrossEntropy,
    /// Mean squared error against targets of the output's shape.
    Mse,
}

impl Loss {
    /// The scalar loss.
    pub fn compute(&self, out: &Tensor, y: &Tensor) -> Result<Tensor> {
        match self {
            Loss::CrossEntropy => candle_nn::loss::cross_entropy(out, y).ctx("cross-entropy"),
            Loss::Mse => (out - y)
                .and_then(|d| d.sqr()?.mean_all())
                .ctx("squared error"),
        }
    }
}

/// `x @ w + b` for `x` of any rank (the last dim is the input dim), `w` `[in, out]`, `b` `[out]`,
/// through one fused op (candle's backward of a broadcast bias is a slow strided sum).
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor> {
    let dims = x.dims().to_vec();
    let inp = *dims.last().unwrap_or(&0);
    let rows: usize = dims[..dims.len() - 1].iter().product();
    let out = w.dim(1).ctx("linear layer")?;
    let y = x
        .reshape((rows, inp))
        .and_then(|x| crate::fused::linear2d(&x, w, b))
        .ctx("linear layer")?;
    let mut od = dims;
    *od.last_mut().unwrap() = out;
    y.reshape(od).ctx("linear layer")
}

/// Layer normalisation over the last dimension (a fused op with an exact hand-written backward
/// pass; candle's own `layer_norm` has none).
pub fn layer_norm(x: &Tensor, gain: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    crate::fused::layer_norm(x, gain, bias, eps).ctx("layer norm")
}

/// Softmax probabilities of the last dimension (a fused op with an exact backward pass; candle's
/// `softmax_last_dim` has none).
pub fn softmax_last(x: &Tensor) -> Result<Tensor> {
    crate::fused::softmax_last(x).ctx("softmax")
}

/// GELU, sigmoid approximation `x * sigmoid(1.702 x)` (Hendrycks & Gimpel 2016), as one fused
/// op with an exact backward pass (candle's tanh-form GELU backward uses slow `powf`).
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    crate::fused::gelu(x).ctx("gelu")
}

/// A small fully connected network (the sinusoid benchmark's 1-40-40-1 and the gradient test's
/// smooth model).
#[derive(Debug, Clone)]
pub struct Mlp {
    /// Layer widths including input and output, e.g. `[1, 40, 40, 1]`.
    pub widths: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Parameter dtype.
    pub dtype: DType,
}

/// Hidden-layer activations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// max(0, x), as in Finn et al. 2017.
    Relu,
    /// tanh, smooth (used where second derivatives must be exact).
    Tanh,
    /// GELU in its sigmoid form `x * sigmoid(1.702 x)`: smooth, and several times cheaper to
    /// differentiate in candle than the tanh form (whose backward uses `powf`).
    Gelu,
}

impl Activation {
    /// Applies the activation.
    pub fn apply(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Activation::Relu => x.relu(),
            Activation::Tanh => crate::fastmath::tanh(x),
            Activation::Gelu => return gelu(x),
        }
        .ctx("activation")
    }
}

impl Mlp {
    /// Parameter layout: `l{i}.w` `[in, out]` (uniform +-1/sqrt(in)) and `l{i}.b` (zero).
    pub fn specs(&self) -> Vec<crate::params::ParamSpec> {
        use crate::params::{Init, ParamSpec};
        let mut specs = Vec::new();
        for (i, w) in self.widths.windows(2).enumerate() {
            specs.push(ParamSpec {
                name: format!("l{i}.w"),
                shape: vec![w[0], w[1]],
                init: Init::Uniform(1.0 / (w[0] as f64).sqrt()),
            });
            specs.push(ParamSpec {
                name: format!("l{i}.b"),
                shape: vec![w[1]],
                init: Init::Const(0.0),
            });
        }
        specs
    }
}

impl Functional for Mlp {
    fn forward(&self, params: &[Tensor], x: &Tensor) -> Result<Tensor> {
        let n = self.widths.len() - 1;
        let mut h = x.clone();
        for i in 0..n {
            h = linear(&h, &params[2 * i], &params[2 * i + 1])?;
            if i + 1 < n {
                h = self.activation.apply(&h)?;
            }
        }
        Ok(h)
    }

    fn dtype(&self) -> DType {
        self.dtype
    }
}
