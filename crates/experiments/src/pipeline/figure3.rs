//! Figure 3: held-out accuracy per fine-tuning step.

use super::{demo_fragments, kinds_of, Ctx, StageStart};
use crate::cache;
use crate::error::stage;
use crate::error::Result;
use planguard_eval::ConvergenceCurve;
use planguard_learn::demo_groups;
use planguard_nn as nn;
use planguard_sim::Task;
use rayon::prelude::*;

/// Figure 3: held-out accuracy per fine-tuning step, per detector, demo count and seed.
#[allow(clippy::too_many_arguments)]
pub(super) fn figure3(
    cx: &mut Ctx<'_>,
    demos: &[planguard_data::Episode],
    am: &nn::TrainedActionModel,
    meta: &nn::MetaDetectModel,
    names: &[String],
    task: &Task,
    task_labels: &[usize],
) -> Result<Vec<ConvergenceCurve>> {
    let t0 = StageStart::now();
    let path = cx.out.join("rows").join("figure3.json");
    let key = serde_json::json!({"upstream": cx.key, "figure3": true});
    if let Some((c, notes)) = cache::load::<(Vec<ConvergenceCurve>, Vec<String>)>(&path, &key)? {
        cx.done("figure 3", t0, true, &format!("{} curves", c.len()));
        cx.notes.extend(notes);
        return Ok(c);
    }
    let cfg = cx.cfg;
    // A demo is its failed attempts and the attempt that ended it.
    let groups = demo_groups(demos);
    let pool = cfg.plan_demo_pool().min(groups.len());
    cx.say(&format!(
        "[figure 3] fine-tuning {} detectors x {:?} demos x {} seeds ...",
        kinds_of(task).len(),
        cfg.demo_counts,
        cfg.figure3_seeds
    ));
    let (_, frags) = demo_fragments(demos, am, names, task_labels)?;
    let held: Vec<nn::Fragment> = groups[pool..]
        .iter()
        .flatten()
        .flat_map(|&i| frags[i].iter().cloned())
        .collect();
    let wl = meta.model.config.window_len;
    let ft = nn::FineTuneConfig {
        steps: cfg.fine_tune.steps,
        lr: cfg.fine_tune.lr.unwrap_or(meta.maml.inner_lr),
        threshold: cfg.fine_tune.threshold,
        // The curves are every step's accuracy; which step a plan keeps does not enter them.
        keep_best: false,
    };
    let mut jobs = Vec::new();
    for k in planguard_eval::DETECTOR_ORDER {
        let Some(kind) = kinds_of(task).into_iter().find(|x| x.label() == k) else {
            continue;
        };
        for &n in &cfg.demo_counts {
            for seed in 0..cfg.figure3_seeds {
                jobs.push((kind, n, seed));
            }
        }
    }
    let curves: Vec<Result<Option<ConvergenceCurve>>> = jobs
        .par_iter()
        .map(|&(kind, n, seed)| {
            let act = names
                .iter()
                .position(|x| x == kind.label())
                .unwrap_or(usize::MAX);
            let mut rng = nn::Rng::new(
                cfg.seed
                    ^ (seed.wrapping_mul(0x9E37_79B9_7F4A_7C15))
                    ^ ((n as u64) << 40)
                    ^ (act as u64) << 56,
            );
            let mut idx: Vec<usize> = (0..pool).collect();
            rng.shuffle(&mut idx);
            let train_frags: Vec<nn::Fragment> = idx
                .iter()
                .take(n)
                .flat_map(|&g| groups[g].iter())
                .flat_map(|&i| frags[i].iter().cloned())
                .collect();
            let st = |e| stage(format!("figure 3 {kind} {n} demos seed {seed}"))(e);
            let grouped =
                nn::fine_tune_set_grouped(&train_frags, act, wl, cfg.figure3_crops + 1, &mut rng)
                    .map_err(st)?;
            if !grouped.iter().any(|(w, _)| w.success) {
                return Ok(None);
            }
            let heldout = nn::fine_tune_set(&held, act, wl, 1, &mut rng).map_err(st)?;
            if heldout.is_empty() {
                return Ok(None);
            }
            // The plans' loss: the failed ends' share of the negatives (0: plain balance).
            let (train, groups): (Vec<nn::LabeledWindow>, Vec<nn::WindowGroup>) =
                grouped.into_iter().unzip();
            let weights = nn::group_weights(&groups, cfg.fine_tune.failed_share);
            let (_, curve) = nn::fine_tune_weighted(
                &meta.model,
                &meta.params,
                &meta.norm,
                &train,
                &weights,
                &heldout,
                &ft,
                kind.label(),
            )
            .map_err(st)?;
            Ok(Some(ConvergenceCurve {
                detector: kind.label().to_string(),
                demos: n as u32,
                seed,
                accuracy: curve.accuracy,
            }))
        })
        .collect();
    let mut out = Vec::new();
    let mut skipped = 0;
    let mut notes = Vec::new();
    for c in curves {
        match c? {
            Some(c) => out.push(c),
            None => skipped += 1,
        }
    }
    if skipped > 0 {
        notes.push(format!(
            "Figure 3: {skipped} of {} (detector, demos, seed) runs skipped: their drawn demos hold no successful fragment of the action.",
            jobs.len()
        ));
    }
    cache::store(&path, &key, &(&out, &notes))?;
    cx.notes.extend(notes);
    cx.done("figure 3", t0, false, &format!("{} curves", out.len()));
    Ok(out)
}
