//! Functional parameters: a named list of tensors, gradients of a loss with respect to them, and
//! Adam.
//!
//! The networks are written as pure functions of a parameter list (`forward(params, x)`), which is
//! what MAML needs: the inner loop evaluates the same network at adapted parameters without
//! touching the meta-parameters.

use crate::error::{CandleContext, NnError, Result};
use crate::rng::Rng;
use candle_core::{DType, Device, Tensor, Var};

/// Named parameter tensors in a fixed order (the order of the model's layout).
#[derive(Debug, Clone)]
pub struct ParamSet {
    /// Parameter names, unique, in layout order.
    pub names: Vec<String>,
    /// Parameter values, same order as `names`.
    pub tensors: Vec<Tensor>,
}

impl ParamSet {
    /// Total number of scalar parameters.
    pub fn num_scalars(&self) -> usize {
        self.tensors.iter().map(|t| t.elem_count()).sum()
    }

    /// The tensor called `name`, if any.
    pub fn get(&self, name: &str) -> Option<&Tensor> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| &self.tensors[i])
    }

    /// The same names with new values (e.g. after adaptation).
    pub fn with_tensors(&self, tensors: Vec<Tensor>) -> ParamSet {
        ParamSet {
            names: self.names.clone(),
            tensors,
        }
    }

    /// Converts every tensor to `dtype`.
    pub fn to_dtype(&self, dtype: DType) -> Result<ParamSet> {
        let tensors = self
            .tensors
            .iter()
            .map(|t| t.to_dtype(dtype))
            .collect::<std::result::Result<Vec<_>, _>>()
            .ctx("converting parameters")?;
        Ok(self.with_tensors(tensors))
    }
}

/// The shape and initialisation of one parameter; models list these to build a [`ParamSet`].
#[derive(Debug, Clone)]
pub struct ParamSpec {
    /// Unique name.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// How to fill it.
    pub init: Init,
}

/// Initialisation rules (all drawn from the crate's seeded [`Rng`]).
#[derive(Debug, Clone, Copy)]
pub enum Init {
    /// Uniform in [-bound, bound].
    Uniform(f64),
    /// A constant (0 for biases, 1 for layer-norm gains).
    Const(f64),
}

/// Builds parameters from specs with a seeded generator, in `dtype` on the CPU.
pub fn init_params(specs: &[ParamSpec], dtype: DType, rng: &mut Rng) -> Result<ParamSet> {
    let mut names = Vec::with_capacity(specs.len());
    let mut tensors = Vec::with_capacity(specs.len());
    for s in specs {
        let n: usize = s.shape.iter().product();
        let vals: Vec<f64> = match s.init {
            Init::Uniform(b) => (0..n).map(|_| rng.range(-b, b)).collect(),
            Init::Const(c) => vec![c; n],
        };
        let t = Tensor::from_vec(vals, s.shape.as_slice(), &Device::Cpu)
            .and_then(|t| t.to_dtype(dtype))
            .ctx("initialising parameters")?;
        names.push(s.name.clone());
        tensors.push(t);
    }
    Ok(ParamSet { names, tensors })
}

/// Evaluates `f(params)` and its gradient with respect to every parameter.
///
/// The parameters are copied into fresh leaf variables, so the returned gradients are plain
/// (untracked) tensors and the caller's tensors are never modified. A parameter the loss does not
/// depend on gets a zero gradient.
pub fn value_and_grad<F>(params: &[Tensor], f: F) -> Result<(f64, Vec<Tensor>)>
where
    F: FnOnce(&[Tensor]) -> Result<Tensor>,
{
    let vars = params
        .iter()
        .map(Var::from_tensor)
        .collect::<std::result::Result<Vec<_>, _>>()
        .ctx("creating gradient variables")?;
    let inputs: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let loss = f(&inputs)?;
    let value = loss
        .to_dtype(DType::F64)
        .and_then(|l| l.to_scalar::<f64>())
        .ctx("reading the loss")?;
    if !value.is_finite() {
        return Err(NnError::NonFinite {
            what: "loss".into(),
            index: 0,
        });
    }
    let grads = loss.backward().ctx("backpropagating")?;
    let out = inputs
        .iter()
        .map(|t| match grads.get(t) {
            Some(g) => Ok(g.detach()),
            None => t.zeros_like(),
        })
        .collect::<std::result::Result<Vec<_>, _>>()
        .ctx("collecting gradients")?;
    Ok((value, out))
}

/// `a + s * b` element-wise over parameter lists.
pub fn axpy(a: &[Tensor], s: f64, b: &[Tensor]) -> Result<Vec<Tensor>> {
    a.iter()
        .zip(b)
        .map(|(x, y)| x + y.affine(s, 0.0)?)
        .collect::<std::result::Result<Vec<_>, _>>()
        .ctx("updating parameters")
}

/// `s * a` over a parameter list.
pub fn scale(a: &[Tensor], s: f64) -> Result<Vec<Tensor>> {
    a.iter()
        .map(|x| x.affine(s, 0.0))
        .collect::<std::result::Result<Vec<_>, _>>()
        .ctx("scaling parameters")
}

/// Euclidean norm of a parameter list, as f64.
pub fn global_norm(a: &[Tensor]) -> Result<f64> {
    let mut s = 0.0;
    for t in a {
        s += t
            .to_dtype(DType::F64)
            .and_then(|t| t.sqr()?.sum_all()?.to_scalar::<f64>())
            .ctx("computing a norm")?;
    }
    Ok(s.sqrt())
}

/// Dot product of two parameter lists, as f64.
pub fn dot(a: &[Tensor], b: &[Tensor]) -> Result<f64> {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += (x * y)
            .and_then(|p| p.to_dtype(DType::F64)?.sum_all()?.to_scalar::<f64>())
            .ctx("computing a dot product")?;
    }
    Ok(s)
}

/// Flattens a parameter list into one f64 vector (for tests and finite differences).
pub fn flatten(a: &[Tensor]) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for t in a {
        out.extend(
            t.to_dtype(DType::F64)
                .and_then(|t| t.flatten_all()?.to_vec1::<f64>())
                .ctx("flattening parameters")?,
        );
    }
    Ok(out)
}

/// Adam's moment estimates and step count (saved in checkpoints for exact resuming).
#[derive(Debug, Clone)]
pub struct AdamState {
    /// First moments, one per parameter (empty before the first step).
    pub m: Vec<Tensor>,
    /// Second moments.
    pub v: Vec<Tensor>,
    /// Steps taken.
    pub t: u64,
}

/// Adam (Kingma & Ba), the outer optimiser of MAML and the optimiser of supervised training.
///
/// Kept by hand rather than candle-nn's because the parameters here are plain tensors, not
/// `Var`s tied to one graph; its state ([`AdamState`]) is saved with the model for resuming.
#[derive(Debug, Clone)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator guard.
    pub eps: f64,
    /// Global-norm gradient clipping threshold (None: no clipping).
    pub clip_norm: Option<f64>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: u64,
}

impl Adam {
    /// Adam with the usual defaults (0.9, 0.999, 1e-8) and no clipping.
    pub fn new(lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            clip_norm: None,
            m: Vec::new(),
            v: Vec::new(),
            t: 0,
        }
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// The moment estimates and step count, for checkpoints (empty before the first step).
    pub fn state(&self) -> AdamState {
        AdamState {
            m: self.m.clone(),
            v: self.v.clone(),
            t: self.t,
        }
    }

    /// Restores a state saved by [`Adam::state`], so a resumed run continues exactly.
    pub fn restore(&mut self, state: AdamState) {
        self.m = state.m;
        self.v = state.v;
        self.t = state.t;
    }

    /// One update of `params` in place from `grads`.
    pub fn step(&mut self, params: &mut [Tensor], grads: &[Tensor]) -> Result<()> {
        if params.len() != grads.len() {
            return Err(NnError::Shape {
                what: "Adam gradients".into(),
                expected: format!("{} tensors", params.len()),
                found: format!("{}", grads.len()),
            });
        }
        let clip = match self.clip_norm {
            Some(c) => {
                let n = global_norm(grads)?;
                if n > c {
                    c / n
                } else {
                    1.0
                }
            }
            None => 1.0,
        };
        if self.m.is_empty() {
            self.m = grads
                .iter()
                .map(|g| g.zeros_like())
                .collect::<std::result::Result<_, _>>()
                .ctx("initialising Adam")?;
            self.v = self.m.clone();
        }
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t as i32);
        let bc2 = 1.0 - self.beta2.powi(self.t as i32);
        let step = self.lr / bc1;
        for i in 0..params.len() {
            let g = grads[i].affine(clip, 0.0).ctx("Adam step")?;
            let m = (self.m[i].affine(self.beta1, 0.0)? + g.affine(1.0 - self.beta1, 0.0)?)
                .ctx("Adam step")?;
            let v = (self.v[i].affine(self.beta2, 0.0)?
                + g.sqr()?.affine(1.0 - self.beta2, 0.0)?)
            .ctx("Adam step")?;
            let denom = v
                .affine(1.0 / bc2, 0.0)
                .and_then(|x| x.sqrt())
                .and_then(|x| x.affine(1.0, self.eps))
                .ctx("Adam step")?;
            let upd = (&m / &denom)
                .and_then(|u| u.affine(step, 0.0))
                .ctx("Adam step")?;
            params[i] = (&params[i] - upd).ctx("Adam step")?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_and_grad_of_a_quadratic() {
        let p = vec![Tensor::new(&[1.0f64, -2.0], &Device::Cpu).unwrap()];
        let (v, g) = value_and_grad(&p, |p| Ok(p[0].sqr()?.sum_all()?)).unwrap();
        assert_eq!(v, 5.0);
        assert_eq!(g[0].to_vec1::<f64>().unwrap(), vec![2.0, -4.0]);
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut p = vec![Tensor::new(&[3.0f32, -1.0], &Device::Cpu).unwrap()];
        let mut opt = Adam::new(0.1);
        for _ in 0..300 {
            let (_, g) = value_and_grad(&p, |p| Ok(p[0].sqr()?.sum_all()?)).unwrap();
            opt.step(&mut p, &g).unwrap();
        }
        let v = p[0].to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|x| x.abs() < 0.05), "{v:?}");
    }
}
