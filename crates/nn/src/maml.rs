//! Model-Agnostic Meta-Learning (Finn et al. 2017) with the true second-order meta-gradient.
//!
//! candle detaches gradients inside `backward` (unless an environment variable is read at the
//! first backward of each thread), so differentiating through the inner updates with autodiff is
//! silently first-order. This module computes the exact meta-gradient another way: with
//! `theta_{k+1} = theta_k - alpha * grad L_S(theta_k)`, the meta-gradient of `L_Q(theta_K)` is
//!
//! `v_K = grad L_Q(theta_K);  v_k = v_{k+1} - alpha * H_S(theta_k) v_{k+1};  result v_0`,
//!
//! and each Hessian-vector product `H v` is a central finite difference of two gradients along
//! the unit direction of `v`. The test `tests/maml_gradient.rs` checks the result against central
//! finite differences of the whole outer loss.

use crate::error::{CandleContext, NnError, Result};
use crate::layers::{Functional, Loss};
use crate::params::{axpy, global_norm, scale, value_and_grad, Adam, AdamState};
use candle_core::{DType, Tensor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How the meta-gradient treats the inner updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum MetaGradient {
    /// Exact: differentiates through the inner SGD steps (Hessian-vector products).
    SecondOrder,
    /// First-order MAML: the query gradient at the adapted parameters, used as is.
    FirstOrder,
}

/// One few-shot task: a support set to adapt on and a query set to evaluate.
#[derive(Debug, Clone)]
pub struct Task {
    /// Support inputs `[N, ...]`.
    pub support_x: Tensor,
    /// Support targets (`u32 [N]` for classification).
    pub support_y: Tensor,
    /// Query inputs.
    pub query_x: Tensor,
    /// Query targets.
    pub query_y: Tensor,
}

/// MAML settings. `Default`: 1 inner step, alpha 0.01, Adam 1e-3, meta-batch 4, second order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MamlConfig {
    /// Inner SGD steps K.
    pub inner_steps: usize,
    /// Inner learning rate alpha.
    pub inner_lr: f64,
    /// Outer Adam learning rate.
    pub outer_lr: f64,
    /// Tasks per outer step.
    pub meta_batch: usize,
    /// Second or first order.
    pub mode: MetaGradient,
    /// Finite-difference step of the Hessian-vector products (None: 5e-3 in f32, 1e-5 in f64).
    pub hvp_eps: Option<f64>,
    /// Task loss.
    pub loss: Loss,
    /// Global-norm clipping of the outer gradient (None: off).
    pub clip_norm: Option<f64>,
}

impl Default for MamlConfig {
    fn default() -> Self {
        Self {
            inner_steps: 1,
            inner_lr: 0.01,
            outer_lr: 1e-3,
            meta_batch: 4,
            mode: MetaGradient::SecondOrder,
            hvp_eps: None,
            loss: Loss::CrossEntropy,
            clip_norm: None,
        }
    }
}

impl MamlConfig {
    fn eps_for(&self, dtype: DType) -> f64 {
        self.hvp_eps.unwrap_or(match dtype {
            DType::F64 => 1e-5,
            _ => 5e-3,
        })
    }
}

/// Mean task loss of `params` on `(x, y)`.
pub fn task_loss<M: Functional>(
    model: &M,
    params: &[Tensor],
    x: &Tensor,
    y: &Tensor,
    loss: Loss,
) -> Result<f64> {
    let l = loss.compute(&model.forward(params, x)?, y)?;
    l.to_dtype(DType::F64)
        .and_then(|l| l.to_scalar::<f64>())
        .ctx("reading a loss")
}

/// `steps` plain SGD steps of rate `lr` on `(x, y)` from `params` (MAML's inner loop and
/// fine-tuning). Returns every iterate, `params` first.
pub fn adapt_path<M: Functional>(
    model: &M,
    params: &[Tensor],
    x: &Tensor,
    y: &Tensor,
    loss: Loss,
    steps: usize,
    lr: f64,
) -> Result<Vec<Vec<Tensor>>> {
    let mut path = vec![params.to_vec()];
    for _ in 0..steps {
        let cur = path.last().expect("non-empty");
        let (_, g) = value_and_grad(cur, |p| loss.compute(&model.forward(p, x)?, y))?;
        let next = axpy(cur, -lr, &g)?;
        path.push(next);
    }
    Ok(path)
}

/// The adapted parameters after `steps` inner steps.
pub fn adapt<M: Functional>(
    model: &M,
    params: &[Tensor],
    x: &Tensor,
    y: &Tensor,
    loss: Loss,
    steps: usize,
    lr: f64,
) -> Result<Vec<Tensor>> {
    Ok(adapt_path(model, params, x, y, loss, steps, lr)?
        .pop()
        .expect("non-empty"))
}

/// The full outer loss of a task: query loss after adapting on the support set. The function the
/// meta-gradient differentiates (used by the finite-difference test).
pub fn outer_loss<M: Functional>(
    model: &M,
    params: &[Tensor],
    task: &Task,
    cfg: &MamlConfig,
) -> Result<f64> {
    let adapted = adapt(
        model,
        params,
        &task.support_x,
        &task.support_y,
        cfg.loss,
        cfg.inner_steps,
        cfg.inner_lr,
    )?;
    task_loss(model, &adapted, &task.query_x, &task.query_y, cfg.loss)
}

/// `H(params) v` of the loss on `(x, y)` by a central difference of gradients along `v / |v|`.
pub fn hessian_vector_product<M: Functional>(
    model: &M,
    params: &[Tensor],
    x: &Tensor,
    y: &Tensor,
    loss: Loss,
    v: &[Tensor],
    eps: f64,
) -> Result<Vec<Tensor>> {
    let norm = global_norm(v)?;
    if norm == 0.0 {
        return scale(v, 0.0);
    }
    let step = eps / norm;
    let plus = axpy(params, step, v)?;
    let minus = axpy(params, -step, v)?;
    let f = |p: &[Tensor]| loss.compute(&model.forward(p, x)?, y);
    let (_, gp) = value_and_grad(&plus, f)?;
    let (_, gm) = value_and_grad(&minus, f)?;
    let diff = axpy(&gp, -1.0, &gm)?;
    scale(&diff, 1.0 / (2.0 * step))
}

/// The meta-gradient of one task's outer loss at `params`, and that loss.
pub fn meta_gradient<M: Functional>(
    model: &M,
    params: &[Tensor],
    task: &Task,
    cfg: &MamlConfig,
) -> Result<(f64, Vec<Tensor>)> {
    let path = adapt_path(
        model,
        params,
        &task.support_x,
        &task.support_y,
        cfg.loss,
        cfg.inner_steps,
        cfg.inner_lr,
    )?;
    let last = path.last().expect("non-empty");
    let (q, mut v) = value_and_grad(last, |p| {
        cfg.loss
            .compute(&model.forward(p, &task.query_x)?, &task.query_y)
    })?;
    if cfg.mode == MetaGradient::SecondOrder {
        let eps = cfg.eps_for(model.dtype());
        for theta in path[..path.len() - 1].iter().rev() {
            let hv = hessian_vector_product(
                model,
                theta,
                &task.support_x,
                &task.support_y,
                cfg.loss,
                &v,
                eps,
            )?;
            v = axpy(&v, -cfg.inner_lr, &hv)?;
        }
    }
    Ok((q, v))
}

/// Outer-loop state: the meta-parameters and their Adam optimiser.
#[derive(Debug, Clone)]
pub struct MamlTrainer {
    /// Current meta-parameters.
    pub params: Vec<Tensor>,
    /// Settings.
    pub config: MamlConfig,
    adam: Adam,
    iteration: usize,
}

impl MamlTrainer {
    /// Starts (or resumes, with `iteration` > 0) meta-training from `params`.
    pub fn new(params: Vec<Tensor>, config: MamlConfig, iteration: usize) -> Result<Self> {
        if config.meta_batch == 0 {
            return Err(NnError::Config {
                field: "meta_batch",
                reason: "must be > 0".into(),
            });
        }
        if !(config.inner_lr.is_finite() && config.outer_lr.is_finite() && config.outer_lr > 0.0) {
            return Err(NnError::Config {
                field: "inner_lr/outer_lr",
                reason: "learning rates must be finite and outer_lr > 0".into(),
            });
        }
        let mut adam = Adam::new(config.outer_lr);
        adam.clip_norm = config.clip_norm;
        Ok(Self {
            params,
            config,
            adam,
            iteration,
        })
    }

    /// Outer steps taken (including those before a resume).
    pub fn iteration(&self) -> usize {
        self.iteration
    }

    /// The outer optimiser's state (for checkpoints).
    pub fn optimizer_state(&self) -> AdamState {
        self.adam.state()
    }

    /// Restores the outer optimiser's state from a checkpoint.
    pub fn restore_optimizer(&mut self, state: AdamState) -> Result<()> {
        if !state.m.is_empty() && state.m.len() != self.params.len() {
            return Err(NnError::Shape {
                what: "optimiser state".into(),
                expected: format!("{} moment tensors", self.params.len()),
                found: format!("{}", state.m.len()),
            });
        }
        self.adam.restore(state);
        Ok(())
    }

    /// One outer Adam step on the mean meta-gradient of `tasks`; returns the mean query loss
    /// after adaptation (before the step).
    pub fn step<M: Functional + Sync>(&mut self, model: &M, tasks: &[Task]) -> Result<f64> {
        if tasks.is_empty() {
            return Err(NnError::Empty {
                what: "meta-batch".into(),
            });
        }
        // The tasks' meta-gradients in parallel over the current pool, summed in task order:
        // the same sum, bit for bit, for any pool size.
        let per_task = tasks
            .par_iter()
            .with_max_len(1)
            .map(|task| meta_gradient(model, &self.params, task, &self.config))
            .collect::<Result<Vec<_>>>()?;
        let mut total: Option<Vec<Tensor>> = None;
        let mut loss = 0.0;
        for (l, g) in per_task {
            loss += l;
            total = Some(match total {
                Some(t) => axpy(&t, 1.0, &g)?,
                None => g,
            });
        }
        let n = tasks.len() as f64;
        let grad = scale(&total.expect("non-empty"), 1.0 / n)?;
        self.adam.step(&mut self.params, &grad)?;
        self.iteration += 1;
        Ok(loss / n)
    }
}

/// Classification accuracy of `params` on `(x, y)` (`y` u32 labels).
pub fn accuracy<M: Functional>(
    model: &M,
    params: &[Tensor],
    x: &Tensor,
    y: &Tensor,
) -> Result<f64> {
    let pred = model
        .forward(params, x)?
        .argmax(1)
        .and_then(|t| t.to_vec1::<u32>())
        .ctx("accuracy")?;
    let truth = y.to_vec1::<u32>().ctx("accuracy labels")?;
    let ok = pred.iter().zip(&truth).filter(|(a, b)| a == b).count();
    Ok(ok as f64 / truth.len().max(1) as f64)
}

/// Mean query accuracy over `tasks` after 0..=`steps` inner steps of rate `lr` (meta-validation).
pub fn adapted_accuracy<M: Functional + Sync>(
    model: &M,
    params: &[Tensor],
    tasks: &[Task],
    loss: Loss,
    steps: usize,
    lr: f64,
) -> Result<Vec<f64>> {
    // Per task in parallel, summed in task order (the same for any pool size).
    let per_task = tasks
        .par_iter()
        .with_max_len(1)
        .map(|task| {
            let path = adapt_path(
                model,
                params,
                &task.support_x,
                &task.support_y,
                loss,
                steps,
                lr,
            )?;
            path.iter()
                .map(|p| accuracy(model, p, &task.query_x, &task.query_y))
                .collect::<Result<Vec<f64>>>()
        })
        .collect::<Result<Vec<_>>>()?;
    let mut acc = vec![0.0; steps + 1];
    for task_acc in per_task {
        for (k, a) in task_acc.into_iter().enumerate() {
            acc[k] += a;
        }
    }
    let n = tasks.len().max(1) as f64;
    Ok(acc.into_iter().map(|a| a / n).collect())
}
