//! Stage 4, `detect-model`: the Detect Model pre-trained with second-order MAML on the C x 3
//! stage categories of D_M (or loaded from `--detect-model`), cached and resumable.

use super::{Run, Source};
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

impl MetaModel {
    /// Training and held-out windows as the detectors read them (through the view), and the
    /// normalisation fitted for them: the meta-model's if it was pre-trained through the same
    /// view, else refitted on `train`'s view features.
    pub fn prepare(
        &self,
        train: &mut [nn::LabeledWindow],
        held: &mut [nn::LabeledWindow],
    ) -> Result<nn::Normalizer> {
        view_all(&self.view, train)?;
        view_all(&self.view, held)?;
        view_norm(&self.view, self.meta_saw_view, &self.meta.norm, train)
    }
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
    let source = run.source(
        "detect-model",
        "detect_model",
        &dkey,
        cfg.detect_model.as_deref(),
    )?;
    let cache = &run.cache;
    let on = &mut *run.on;
    let timings = &mut run.timings;
    let ddir = cache.dir.join("detect_model");
    let meta = match source {
        Source::Given(p) => nn::load_detect_model(p)
            .map_err(|e| LearnError::nn(format!("loading {}", p.display()), e))?,
        Source::Cached => {
            meta_saw_view = true;
            nn::load_detect_model(&ddir)
                .map_err(|e| LearnError::nn(format!("loading {}", ddir.display()), e))?
        }
        Source::Compute { resume } => {
            let m = Pretraining {
                cfg,
                names,
                view: &view,
                input_dim,
                dir: &ddir,
            }
            .run(random, resume, on)?;
            cache.mark("detect_model", &dkey, true)?;
            meta_saw_view = true;
            m
        }
    };
    if meta.model.config.input_dim != input_dim {
        return Err(LearnError::FeatureLayout {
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

/// What the Detect Model's pre-training reads, and where it checkpoints.
struct Pretraining<'a> {
    cfg: &'a LearnConfig,
    names: &'a [String],
    /// The detectors' input view, applied to every stage window.
    view: &'a nn::InputView,
    /// The detectors' input width.
    input_dim: usize,
    /// The cache folder the model is checkpointed to (and resumed from).
    dir: &'a std::path::Path,
}

impl Pretraining<'_> {
    /// MAML on the C x 3 stage categories of D_M's training episodes (validated on the others),
    /// checkpointed every validation; `resume` starts from the checkpoint if it fits.
    fn run(
        &self,
        random: &[Episode],
        resume: bool,
        on: &mut dyn FnMut(&LearnEvent),
    ) -> Result<nn::MetaDetectModel> {
        let (cfg, names, view, input_dim, ddir) =
            (self.cfg, self.names, self.view, self.input_dim, self.dir);
        let detector_sequence =
            |ep: &Episode, labels: &[usize]| super::detector_sequence(cfg, names, ep, labels);
        let d = &cfg.detect;
        let (train_eps, val_eps) = d.split_episodes(random.to_vec(), cfg.seed);
        let mut rng = nn::Rng::new(cfg.seed);
        let mut cats_of = |eps: &[Episode]| -> Result<Option<nn::StageCategories>> {
            let Some(mut c) = d.stage_categories(eps, names, &detector_sequence, &mut rng)? else {
                return Ok(None);
            };
            for w in c.windows.iter_mut().flatten() {
                *w = view
                    .apply(w)
                    .map_err(|e| LearnError::nn("detector view of D_M", e))?;
            }
            Ok(Some(c))
        };
        let cats = cats_of(&train_eps)?.ok_or_else(|| LearnError::Stage {
            stage: "detect-model".into(),
            message: "no training episodes".into(),
        })?;
        let val_cats = cats_of(&val_eps)?;
        let mcfg = d.model_config(input_dim);
        let maml = d.maml_config();
        let pc = d.pretrain_config(cfg.seed);
        let init = if resume {
            nn::load_detect_model(ddir)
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
                nn::save_detect_model(m, ddir)
            },
        )
        .map_err(|e| LearnError::nn("pre-training the Detect Model", e))?;
        nn::save_detect_model(&m, ddir)
            .map_err(|e| LearnError::nn(format!("saving {}", ddir.display()), e))?;
        Ok(m)
    }
}
