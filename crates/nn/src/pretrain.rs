//! MAML pre-training of the Detect Model on binary tasks drawn from the C x 3 stage categories.

use crate::detect::{DetectModel, DetectModelConfig};
use crate::error::{NnError, Result};
use crate::io::MetaDetectModel;
use crate::maml::{adapted_accuracy, MamlConfig, MamlTrainer, Task};
use crate::params::init_params;
use crate::rng::Rng;
use crate::stages::{StageCategories, TaskSampler};
use candle_core::DType;
use serde::{Deserialize, Serialize};

/// Pre-training schedule. `Default`: 2000 outer steps, 5 shots and 5 queries per class,
/// validation on 20 fixed tasks every 100 steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretrainConfig {
    /// Total outer steps (a resumed run continues up to this number).
    pub iterations: usize,
    /// Support windows per class.
    pub shots: usize,
    /// Query windows per class.
    pub queries: usize,
    /// Number of fixed meta-validation tasks.
    pub val_tasks: usize,
    /// Validate every this many steps (and at the end).
    pub val_every: usize,
    /// Seed of initialisation and task sampling.
    pub seed: u64,
}

impl Default for PretrainConfig {
    fn default() -> Self {
        Self {
            iterations: 2000,
            shots: 5,
            queries: 5,
            val_tasks: 20,
            val_every: 100,
            seed: 0,
        }
    }
}

/// One meta-validation point: query accuracy after 0..=K adaptation steps, averaged over the
/// validation tasks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetaValidation {
    /// Outer steps done.
    pub iteration: usize,
    /// Mean training query loss over the last `val_every` steps.
    pub train_query_loss: f64,
    /// Accuracy after k inner steps, k = 0..=inner_steps.
    pub accuracy_after_steps: Vec<f64>,
}

/// Meta-trains a Detect Model with MAML.
///
/// Tasks of step `i` come from a generator seeded by `(seed, i)`, and checkpoints carry Adam's
/// state, so a run resumed from a checkpoint (`init`) gives bit for bit the weights of an
/// uninterrupted one (tested). Validation tasks come from `val_categories` (held-out fragments) or, if `None`, from
/// the training categories. `on_validation` sees each validation point and the current model.
pub fn pretrain_detect_model(
    categories: &StageCategories,
    val_categories: Option<&StageCategories>,
    model_config: DetectModelConfig,
    maml: MamlConfig,
    cfg: &PretrainConfig,
    init: Option<MetaDetectModel>,
    on_validation: &mut dyn FnMut(&MetaValidation, &MetaDetectModel) -> Result<()>,
) -> Result<(MetaDetectModel, Vec<MetaValidation>)> {
    if cfg.shots == 0 || cfg.queries == 0 {
        return Err(NnError::Config {
            field: "shots/queries",
            reason: "must be > 0".into(),
        });
    }
    let model = DetectModel::new(model_config, DType::F32)?;
    let (norm, params, start, optimizer) = match init {
        Some(m) => {
            if m.model.config != model.config {
                return Err(NnError::Config {
                    field: "model_config",
                    reason: "differs from the checkpoint being resumed".into(),
                });
            }
            (m.norm, m.params, m.iteration, m.optimizer)
        }
        None => {
            let norm = categories.normalizer()?;
            let params = init_params(&model.specs(), DType::F32, &mut Rng::new(cfg.seed))?;
            (norm, params, 0, None)
        }
    };
    let names = params.names.clone();
    let sampler = TaskSampler {
        categories,
        norm: &norm,
        shots: cfg.shots,
        queries: cfg.queries,
        dtype: DType::F32,
    };
    let vsampler = TaskSampler {
        categories: val_categories.unwrap_or(categories),
        ..sampler.clone()
    };
    let mut vrng = Rng::new(cfg.seed ^ 0xA5A5_5A5A_0F0F_F0F0);
    let val: Vec<Task> = (0..cfg.val_tasks)
        .map(|_| vsampler.sample(&mut vrng))
        .collect::<Result<_>>()?;
    let mut trainer = MamlTrainer::new(params.tensors, maml.clone(), start)?;
    if let Some(st) = optimizer {
        trainer.restore_optimizer(st)?;
    }
    let mut history = Vec::new();
    let mut loss_acc = 0.0;
    let mut loss_n = 0usize;
    let snapshot = |t: &MamlTrainer| MetaDetectModel {
        model: model.clone(),
        params: crate::params::ParamSet {
            names: names.clone(),
            tensors: t.params.clone(),
        },
        norm: norm.clone(),
        maml: maml.clone(),
        iteration: t.iteration(),
        optimizer: Some(t.optimizer_state()),
    };
    while trainer.iteration() < cfg.iterations {
        let i = trainer.iteration();
        let mut rng = Rng::new(cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (i as u64 + 1));
        let tasks: Vec<Task> = (0..maml.meta_batch)
            .map(|_| sampler.sample(&mut rng))
            .collect::<Result<_>>()?;
        loss_acc += trainer.step(&model, &tasks)?;
        loss_n += 1;
        let done = trainer.iteration();
        if done % cfg.val_every.max(1) == 0 || done == cfg.iterations {
            let acc = if val.is_empty() {
                Vec::new()
            } else {
                adapted_accuracy(
                    &model,
                    &trainer.params,
                    &val,
                    maml.loss,
                    maml.inner_steps,
                    maml.inner_lr,
                )?
            };
            let v = MetaValidation {
                iteration: done,
                train_query_loss: loss_acc / loss_n.max(1) as f64,
                accuracy_after_steps: acc,
            };
            on_validation(&v, &snapshot(&trainer))?;
            history.push(v);
            loss_acc = 0.0;
            loss_n = 0;
        }
    }
    Ok((snapshot(&trainer), history))
}
