//! Stage 4, `detect-model`: the Detect Model pre-trained with second-order MAML on the C x 3
//! stage categories of D_M (or loaded from `--detect-model`), cached and resumable.

use super::Run;
use crate::*;

/// The meta-learned Detect Model and what the detectors' stage needs to read windows as it did.
pub(crate) struct MetaModel {
    /// The meta-learned model.
    pub meta: nn::MetaDetectModel,
    /// Whether its normalisation was fitted on windows seen through `view`.
    pub meta_saw_view: bool,
    /// The detectors' input view.
    pub view: nn::InputView,
    /// The goal features the detectors read after the state (empty unless asked for).
    pub goal_names: Vec<String>,
}

/// Pre-trains (or loads, or reuses from the cache) the Detect Model.
pub(crate) fn run(
    run: &mut Run,
    inputs: &serde_json::Value,
    rds: &Dataset,
    random: &[Episode],
    names: &[String],
) -> Result<MetaModel> {
    let cfg = run.cfg;
    let cache = &run.cache;
    let on = &mut *run.on;
    let (cached, timings) = (&mut run.cached, &mut run.timings);
    let t0 = Instant::now();
    let goal_names: Vec<String> = if cfg.fine_tune.goal_features {
        GOAL_FEATURES.iter().map(|s| s.to_string()).collect()
    } else {
        Vec::new()
    };
    let view = cfg
        .fine_tune
        .view
        .input_view(&rds.info().state_names)?
        .appending(goal_names.clone());
    // The detectors' input: the state, then the goal features if asked for.
    let input_dim = rds.info().state_names.len() + goal_names.len();
    let detector_sequence =
        |ep: &Episode, labels: &[usize]| super::detector_sequence(cfg, names, ep, labels);
    let mut dkey = serde_json::json!({"inputs": inputs, "settings": json(&cfg.detect)});
    if cfg.fine_tune.view != DetectorView::Raw {
        // Only a non-raw view enters the key, so caches of raw runs stay valid.
        dkey["view"] = json(&cfg.fine_tune.view);
    }
    if cfg.fine_tune.goal_features {
        dkey["goal_features"] = json(&goal_names);
    }
    // Whether the meta-model's normalisation was fitted on windows seen through `view`.
    let mut meta_saw_view = cfg.fine_tune.view == DetectorView::Raw;
    let ddir = cache.dir.join("detect_model");
    let state = cache.state("detect_model", &dkey);
    let meta = if let Some(p) = &cfg.detect_model {
        on(&LearnEvent::Stage {
            name: "detect-model",
            cached: true,
        });
        cached.push("detect-model (given)".into());
        nn::load_detect_model(p)
            .map_err(|e| PlanError::nn(format!("loading {}", p.display()), e))?
    } else if state == KeyState::Complete {
        on(&LearnEvent::Stage {
            name: "detect-model",
            cached: true,
        });
        cached.push("detect-model".into());
        meta_saw_view = true;
        nn::load_detect_model(&ddir)
            .map_err(|e| PlanError::nn(format!("loading {}", ddir.display()), e))?
    } else {
        if let KeyState::Stale(reason) = &state {
            on(&LearnEvent::Stale {
                stage: "detect-model",
                reason: reason.clone(),
            });
        }
        on(&LearnEvent::Stage {
            name: "detect-model",
            cached: false,
        });
        let resume = state == KeyState::Incomplete;
        cache.mark("detect_model", &dkey, false)?;
        let d = &cfg.detect;
        let (train_eps, val_eps) = d.split_episodes(random.to_vec(), cfg.seed);
        let mut rng = nn::Rng::new(cfg.seed);
        let mut cats_of = |eps: &[Episode]| -> Result<Option<nn::StageCategories>> {
            if eps.is_empty() {
                return Ok(None);
            }
            let mut frags = Vec::new();
            for ep in eps {
                let labels = episode_labels(ep, names.len())?;
                let seq = detector_sequence(ep, &labels)?;
                frags.extend(episode_fragments(ep, &seq, &labels, names));
            }
            let mut c = nn::StageCategories::from_fragments_with(
                &frags,
                names.len(),
                d.window,
                d.crops + 1,
                &mut rng,
                d.failed_ends,
            )
            .map_err(|e| PlanError::nn("stage categories of D_M", e))?;
            for w in c.windows.iter_mut().flatten() {
                *w = view
                    .apply(w)
                    .map_err(|e| PlanError::nn("detector view of D_M", e))?;
            }
            Ok(Some(c))
        };
        let cats = cats_of(&train_eps)?.ok_or_else(|| PlanError::Stage {
            stage: "detect-model".into(),
            message: "no training episodes".into(),
        })?;
        let val_cats = cats_of(&val_eps)?;
        let mcfg = d.model_config(input_dim);
        let maml = d.maml_config();
        let pc = d.pretrain_config(cfg.seed);
        let init = if resume {
            nn::load_detect_model(&ddir)
                .ok()
                .filter(|m| m.model.config == mcfg)
        } else {
            None
        };
        let iters = d.iterations as u64;
        let (m, _) = nn::pretrain_detect_model(
            &cats,
            val_cats.as_ref(),
            mcfg,
            maml,
            &pc,
            init,
            &mut |v, m| {
                on(&LearnEvent::Progress {
                    stage: "detect-model",
                    pos: v.iteration as u64,
                    len: iters,
                    message: format!(
                        "query loss {:.4}, accuracy after adaptation {:.3}",
                        v.train_query_loss,
                        v.accuracy_after_steps.last().copied().unwrap_or(f64::NAN)
                    ),
                });
                nn::save_detect_model(m, &ddir)
            },
        )
        .map_err(|e| PlanError::nn("pre-training the Detect Model", e))?;
        nn::save_detect_model(&m, &ddir)
            .map_err(|e| PlanError::nn(format!("saving {}", ddir.display()), e))?;
        cache.mark("detect_model", &dkey, true)?;
        meta_saw_view = true;
        m
    };
    if meta.model.config.input_dim != input_dim {
        return Err(PlanError::FeatureLayout {
            context: "Detect Model".into(),
            message: format!(
                "it reads {} features, the datasets have {}{}",
                meta.model.config.input_dim,
                rds.info().state_names.len(),
                if goal_names.is_empty() {
                    String::new()
                } else {
                    format!(" plus {} goal features", goal_names.len())
                }
            ),
        });
    }
    let dt = t0.elapsed().as_secs_f64();
    timings.insert("detect_model".to_string(), dt);
    on(&LearnEvent::Done {
        stage: "detect-model",
        seconds: dt,
        summary: format!("{} meta-steps", meta.iteration),
    });
    Ok(MetaModel {
        meta,
        meta_saw_view,
        view,
        goal_names,
    })
}
