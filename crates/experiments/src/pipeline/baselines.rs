//! The baselines: the paper's (interval postconditions and from-scratch networks) and the
//! anomaly baseline beyond it.

use super::{kinds_of, Ctx, StageStart};
use crate::anomaly::AnomalyChecker;
use crate::config::ReproduceConfig;
use crate::error::Result;
use crate::error::{stage, ExperimentError};
use crate::{anomaly, cache};
use planguard_learn::{
    align_to_task, episode_fragments, episode_labels, episode_sequence, fit_interval_checker,
    open_dataset, segment_episodes, select_demos,
};
use planguard_nn as nn;
use planguard_nn::Functional as _;
use planguard_plan::{DetectorSet, IntervalChecker};
use planguard_sim::{ActionKind, Task};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Beyond the paper: the anomaly baseline ([`AnomalyChecker`]): per kind an autoencoder of the
/// successful end windows of the main plan's demos (segmented by the Action Model) and of
/// D_M's successful fragments, thresholded conformally on the held-out demos' successful ends.
#[allow(clippy::too_many_arguments)]
pub(super) fn anomaly_baseline(
    cx: &mut Ctx<'_>,
    random_dir: &Path,
    demos_dir: &Path,
    plan_demos: &[planguard_data::Episode],
    am: &nn::TrainedActionModel,
    names: &[String],
    task: &Task,
    task_labels: &[usize],
    wl: usize,
) -> Result<AnomalyChecker> {
    let t0 = StageStart::now();
    let n = cx.cfg.main_demos;
    let path = cx
        .out
        .join("plans")
        .join(format!("anomaly-{n}"))
        .join("models.json");
    let key = serde_json::json!({"upstream": cx.key, "anomaly": n, "window": wl,
        "config": nn::AnomalyConfig::default(), "alpha": anomaly::ANOMALY_ALPHA});
    type Cached = (Vec<(ActionKind, nn::AnomalyModelData, f64)>, String);
    let cached = cache::load::<Cached>(&path, &key)?;
    let was_cached = cached.is_some();
    let (checker, summary) = match cached {
        Some((data, summary)) => (AnomalyChecker::from_data(wl, &data)?, summary),
        None => {
            let (c, summary) = train_anomaly(
                cx.cfg,
                demos_dir,
                plan_demos,
                am,
                names,
                task,
                task_labels,
                random_dir,
                wl,
            )?;
            if let Some(dir) = path.parent() {
                cache::mkdir(dir)?;
            }
            cache::store(&path, &key, &(c.to_data()?, &summary))?;
            (c, summary)
        }
    };
    cx.notes.push(format!(
        "anomaly ({n}) (beyond the paper; successful ends only, conformal thresholds): {summary}"
    ));
    cx.done(&format!("anomaly ({n})"), t0, was_cached, &summary);
    Ok(checker)
}

/// Trains [`anomaly_baseline`]'s checker; returns it with a summary of its thresholds.
#[allow(clippy::too_many_arguments)]
pub(super) fn train_anomaly(
    cfg: &ReproduceConfig,
    demos_dir: &Path,
    plan_demos: &[planguard_data::Episode],
    am: &nn::TrainedActionModel,
    names: &[String],
    task: &Task,
    task_labels: &[usize],
    random_dir: &Path,
    wl: usize,
) -> Result<(AnomalyChecker, String)> {
    let n = cfg.main_demos;
    let st = |e: planguard_learn::LearnError| ExperimentError::Stage {
        stage: format!("anomaly ({n})"),
        message: e.to_string(),
    };
    let (used, held) = select_demos(plan_demos.to_vec(), Some(n), false, demos_dir).map_err(st)?;
    let (_, used_f) = demo_fragments(&used, am, names, task_labels)?;
    let (_, held_f) = demo_fragments(&held, am, names, task_labels)?;
    let (_, dm) = open_dataset(random_dir).map_err(st)?;
    let mut dm_f = Vec::new();
    for ep in &dm {
        let seq = episode_sequence(ep, false).map_err(st)?;
        let l = episode_labels(ep, names.len()).map_err(st)?;
        dm_f.extend(episode_fragments(ep, &seq, &l, names));
    }
    let train_f: Vec<&nn::Fragment> = used_f.iter().flatten().chain(dm_f.iter()).collect();
    let held_f: Vec<&nn::Fragment> = held_f.iter().flatten().collect();
    let mut checker = AnomalyChecker::new(wl);
    let mut summary = Vec::new();
    for k in kinds_of(task) {
        let act =
            names
                .iter()
                .position(|x| x == k.label())
                .ok_or_else(|| ExperimentError::Stage {
                    stage: format!("anomaly ({n})"),
                    message: format!("no action label `{k}` in D_M"),
                })?;
        let train = anomaly::successful_ends(&train_f, act, wl)?;
        let held = anomaly::successful_ends(&held_f, act, wl)?;
        let acfg = nn::AnomalyConfig {
            seed: cfg.seed ^ (0xA40 + act as u64),
            ..Default::default()
        };
        let (t, fa, alpha) = checker.add(k, &train, &held, &acfg)?;
        summary.push(format!(
            "{k}: trained on {} successful ends, threshold {t:.4} for at most {:.1}% false alarms ({} held-out ends: {:.1}%)",
            train.len(),
            100.0 * alpha,
            held.len(),
            100.0 * fa
        ));
    }
    Ok((checker, summary.join("; ")))
}

/// The action fragments of each demo.
pub(super) type DemoFragments = Vec<Vec<nn::Fragment>>;

/// Labels and fragments of demos, segmented by the Action Model and aligned to the task.
pub(super) fn demo_fragments(
    eps: &[planguard_data::Episode],
    am: &nn::TrainedActionModel,
    names: &[String],
    task_labels: &[usize],
) -> Result<(Vec<Vec<usize>>, DemoFragments)> {
    let (raw, _) = segment_episodes(am, eps).map_err(stage("segmenting demos"))?;
    let labels: Vec<Vec<usize>> = raw.iter().map(|l| align_to_task(l, task_labels)).collect();
    let mut frags = Vec::new();
    for (ep, l) in eps.iter().zip(&labels) {
        let seq = episode_sequence(ep, false).map_err(stage("demo features"))?;
        frags.push(episode_fragments(ep, &seq, l, names));
    }
    Ok((labels, frags))
}

#[derive(Serialize, Deserialize)]
pub(super) struct BaselineCache {
    rules: BTreeMap<ActionKind, planguard_plan::IntervalPostcondition>,
    window_len: usize,
}

/// The paper's baseline from the first `n` demos of `dir`: interval postconditions fitted on
/// the segmented demos (after Konidaris et al. 2018) and the Detect Model's network trained from
/// scratch on windows labelled by them.
#[allow(clippy::too_many_arguments)]
pub(super) fn baseline(
    cx: &mut Ctx<'_>,
    dir: &Path,
    n: usize,
    am: &nn::TrainedActionModel,
    meta: &nn::MetaDetectModel,
    names: &[String],
    task: &Task,
    task_labels: &[usize],
) -> Result<(DetectorSet, IntervalChecker)> {
    let t0 = StageStart::now();
    let name = format!("baseline ({n})");
    let bdir = cx.out.join("plans").join(format!("baseline-{n}"));
    let rules_path = bdir.join("rules.json");
    let key = serde_json::json!({"upstream": cx.key, "demos": n});
    let kinds = kinds_of(task);
    let wl = meta.model.config.window_len;
    if let Some(c) = cache::load::<BaselineCache>(&rules_path, &key)? {
        let mut d = BTreeMap::new();
        for k in &kinds {
            let p = bdir.join(k.label());
            let det = nn::load_detector(&p).map_err(|e| ExperimentError::CorruptCache {
                path: p.clone(),
                problem: e.to_string(),
            })?;
            d.insert(*k, det);
        }
        let set = DetectorSet::new(d).map_err(stage(name.clone()))?;
        cx.done(&name, t0, true, &format!("{}", bdir.display()));
        return Ok((
            set,
            IntervalChecker {
                rules: c.rules,
                window_len: c.window_len,
            },
        ));
    }
    cx.say(&format!(
        "[{name}] rules and from-scratch networks from {n} demos ..."
    ));
    let (_, eps) = open_dataset(dir).map_err(stage(name.clone()))?;
    // The first n successful demos and the failed attempts on the way, as the plans select.
    let (eps, _) = select_demos(eps, Some(n), false, dir).map_err(stage(name.clone()))?;
    let (labels, frags) = demo_fragments(&eps, am, names, task_labels)?;
    let rules = fit_interval_checker(
        &eps,
        &labels,
        names,
        &planguard_plan::IntervalOptions::default(),
        wl,
    )
    .map_err(stage(name.clone()))?;
    let all: Vec<&nn::Fragment> = frags.iter().flatten().collect();
    let cfg = cx.cfg;
    let trained: Vec<Result<(ActionKind, nn::Detector)>> = kinds
        .par_iter()
        .enumerate()
        .map(|(i, k)| {
            let act = names.iter().position(|x| x == k.label()).ok_or_else(|| {
                ExperimentError::Stage {
                    stage: format!("baseline ({n})"),
                    message: format!("no action label `{k}` in D_M"),
                }
            })?;
            let rule = rules.rules.get(k).ok_or_else(|| ExperimentError::Stage {
                stage: format!("baseline ({n})"),
                message: format!("no successful `{k}` fragment in the {n} demos: no postcondition"),
            })?;
            let mut rng = nn::Rng::new(cfg.seed ^ (0xBA5E_0000 + 16 * n as u64 + i as u64));
            let mut train = Vec::new();
            for f in &all {
                let last = f.seq.row(f.seq.len().saturating_sub(1));
                for st in nn::Stage::ALL {
                    let positive = f.action == act && st == nn::Stage::End && rule.holds(last);
                    for w in nn::stage_windows(&f.seq, st, wl, 1, &mut rng)
                        .map_err(stage(format!("baseline ({n}) windows")))?
                    {
                        train.push(nn::LabeledWindow {
                            window: w,
                            success: positive,
                        });
                    }
                }
            }
            let dim = meta.model.config.input_dim;
            let norm = nn::Normalizer::fit(
                train
                    .iter()
                    .flat_map(|w| w.window.data.chunks(w.window.dim)),
                dim,
            )
            .map_err(stage(format!("baseline ({n}) normalisation")))?;
            let params = nn::init_params(&meta.model.specs(), meta.model.dtype(), &mut rng)
                .map_err(stage(format!("baseline ({n}) init")))?;
            let ft = nn::FineTuneConfig {
                steps: cfg.baseline_steps,
                lr: cfg.baseline_lr,
                threshold: cfg.fine_tune.threshold,
                keep_best: false,
            };
            let (det, _) = nn::fine_tune(&meta.model, &params, &norm, &train, &[], &ft, k.label())
                .map_err(stage(format!("baseline ({n}) Detector_{k}")))?;
            Ok((*k, det))
        })
        .collect();
    let mut d = BTreeMap::new();
    for t in trained {
        let (k, det) = t?;
        let p = bdir.join(k.label());
        cache::mkdir(&p)?;
        nn::save_detector(&det, &p).map_err(stage(format!("saving {}", p.display())))?;
        d.insert(k, det);
    }
    let set = DetectorSet::new(d).map_err(stage(name.clone()))?;
    cache::store(
        &rules_path,
        &key,
        &BaselineCache {
            rules: rules.rules.clone(),
            window_len: rules.window_len,
        },
    )?;
    cx.done(&name, t0, false, &format!("{}", bdir.display()));
    Ok((set, rules))
}
