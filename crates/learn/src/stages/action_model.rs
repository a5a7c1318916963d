//! Stage 1, `action-model`: the BiLSTM Action Model trained on D_M (or loaded from
//! `--action-model`), cached and resumable.

use super::{Run, Source};
use crate::*;

/// Trains (or loads, or reuses from the cache) the Action Model on D_M's labelled episodes.
pub(crate) fn run(
    run: &mut Run,
    inputs: &serde_json::Value,
    random: &[Episode],
    names: &[String],
) -> Result<nn::TrainedActionModel> {
    let cfg = run.cfg;
    let t0 = Instant::now();
    let akey = serde_json::json!({"inputs": inputs, "settings": json(&cfg.action)});
    let source = run.source(
        "action-model",
        "action_model",
        &akey,
        cfg.action_model.as_deref(),
    )?;
    let cache = &run.cache;
    let on = &mut *run.on;
    let (notes, timings) = (&mut run.notes, &mut run.timings);
    let adir = cache.dir.join("action_model");
    let action_model = match source {
        Source::Given(p) => nn::load_action_model(p)
            .map_err(|e| LearnError::nn(format!("loading {}", p.display()), e))?,
        Source::Cached => nn::load_action_model(&adir)
            .map_err(|e| LearnError::nn(format!("loading {}", adir.display()), e))?,
        Source::Compute { resume } => {
            let mut data = Vec::with_capacity(random.len());
            for ep in random {
                data.push(nn::LabeledSequence {
                    seq: episode_sequence(ep, false)?,
                    labels: episode_labels(ep, names.len())?,
                });
            }
            let mc = nn::ActionModelConfig {
                input_dim: data[0].seq.dim,
                hidden: cfg.action.hidden,
                num_classes: names.len(),
                window_len: cfg.action.window,
                stride: cfg.action.stride,
                inference_stride: 1,
            };
            let tc = nn::ActionTrainConfig {
                epochs: cfg.action.epochs,
                batch_size: cfg.action.batch_size,
                lr: cfg.action.lr,
                val_fraction: cfg.action.val_fraction,
                patience: cfg.action.patience,
                seed: cfg.seed,
            };
            let init = if resume {
                nn::load_action_model(&adir)
                    .ok()
                    .filter(|m| m.model.config == mc)
            } else {
                None
            };
            if init.is_some() {
                // Not an exact resume: the optimiser's state and the epoch count are not kept.
                let why =
                    "an interrupted training resumes from its best checkpoint so far, training \
                       all epochs again: the weights differ from an uninterrupted run's"
                        .to_string();
                on(&LearnEvent::Stale {
                    stage: "action-model",
                    reason: why.clone(),
                });
                notes.push(format!("action-model: {why}"));
            }
            let mut save_err = None;
            let epochs = cfg.action.epochs as u64;
            let (model, _) =
                nn::train_action_model(mc, &data, &tc, init.as_ref(), &mut |r, best| {
                    on(&LearnEvent::Progress {
                        stage: "action-model",
                        pos: r.epoch as u64 + 1,
                        len: epochs,
                        message: format!(
                            "loss {:.4} val frame acc {:.4}",
                            r.train_loss, r.val_frame_accuracy
                        ),
                    });
                    if r.improved {
                        if let Err(e) = nn::save_action_model(best, &adir) {
                            save_err = Some(e);
                        }
                    }
                })
                .map_err(|e| LearnError::nn("training the Action Model", e))?;
            if let Some(e) = save_err {
                return Err(LearnError::nn("checkpointing the Action Model", e));
            }
            nn::save_action_model(&model, &adir)
                .map_err(|e| LearnError::nn(format!("saving {}", adir.display()), e))?;
            cache.mark("action_model", &akey, true)?;
            model
        }
    };
    if action_model.model.config.num_classes != names.len() {
        return Err(LearnError::Stage {
            stage: "action-model".into(),
            message: format!(
                "the Action Model has {} classes, the datasets {} labels",
                action_model.model.config.num_classes,
                names.len()
            ),
        });
    }
    let dt = t0.elapsed().as_secs_f64();
    timings.insert("action_model".to_string(), dt);
    on(&LearnEvent::Done {
        stage: "action-model",
        seconds: dt,
        summary: format!("{} classes", names.len()),
    });
    Ok(action_model)
}
