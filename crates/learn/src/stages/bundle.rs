//! Stage 6, `bundle`: the plan written as a folder, with the provenance of every stage.

use super::detect_model::MetaModel;
use super::detectors::Detectors;
use super::monitors::Monitors;
use super::segment::Segmentation;
use super::Run;
use crate::*;

/// How many demos were used, and how many of them failed.
pub(crate) struct DemoCounts {
    /// Successful demos used.
    pub n_used: usize,
    /// Failed demos used.
    pub n_failed: usize,
}

/// Writes the plan to `cfg.out` and reports what was learned.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    run: Run,
    counts: DemoCounts,
    demos: &[Episode],
    random: &[Episode],
    seg: Segmentation,
    meta: MetaModel,
    det: Detectors,
    (monitors, monitor_conformal): Monitors,
    controllers: Controllers,
    op: bool,
) -> Result<LearnReport> {
    let Run {
        cfg,
        on,
        timings,
        cached,
        mut notes,
        ..
    } = run;
    let DemoCounts { n_used, n_failed } = counts;
    let Segmentation {
        raw_scores,
        seg_scores,
        ..
    } = seg;
    let goal_names = meta.goal_names;
    let Detectors {
        detectors,
        curves,
        conformal,
        calibration,
        ft,
        held_on,
        ..
    } = det;
    let t0 = Instant::now();
    on(&LearnEvent::Stage {
        name: "bundle",
        cached: false,
    });
    let mut datasets = BTreeMap::new();
    datasets.insert("random".to_string(), cfg.random.display().to_string());
    datasets.insert("demos".to_string(), cfg.demos.display().to_string());
    let mut seeds = BTreeMap::new();
    seeds.insert("learn".to_string(), cfg.seed);
    if !cached.is_empty() {
        notes.push(format!("reused: {}", cached.join(", ")));
    }
    if cfg.fine_tune.view != DetectorView::Raw {
        notes.push(format!(
            "detectors read the state through the `{}` view (beyond the paper): {}",
            serde_json::to_value(cfg.fine_tune.view)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            RELATIVE_POSE_FEATURES
                .iter()
                .map(|(f, _)| *f)
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if cfg.fine_tune.goal_features {
        notes.push(format!(
            "detectors also read the action's goal in the robot's frame (beyond the paper): {}",
            goal_names.join(", ")
        ));
    }
    let mut learning = serde_json::json!({
        "demos_used": n_used,
        "failed_demos_used": n_failed,
        "successful_demos_only": cfg.successful_demos_only,
        "detector_view": json(&cfg.fine_tune.view),
        "dm_fragments": cfg.fine_tune.dm_fragments,
        "failed_share": cfg.fine_tune.failed_share,
        "calibration": calibration,
        "alpha": cfg.fine_tune.alpha,
        "conformal": conformal,
        "monitor_conformal": monitor_conformal,
        "augment": cfg.fine_tune.augment,
        "demo_indices": demos.iter().map(|e| e.meta.episode_index).collect::<Vec<_>>(),
        "random_episodes": random.len(),
        "action_model": cfg.action_model.as_ref().map(|p| p.display().to_string()),
        "detect_model": cfg.detect_model.as_ref().map(|p| p.display().to_string()),
        "action_settings": json(&cfg.action),
        "detect_settings": json(&cfg.detect),
        "fine_tune": json(&ft),
        "fine_tune_crops": cfg.fine_tune.crops,
        "segmentation_vote": raw_scores,
        "segmentation_aligned": seg_scores,
        "curves_on": held_on,
        "curves": json(&curves),
    });
    if cfg.fine_tune.goal_features {
        learning["goal_features"] = json(&goal_names);
    }
    if !cfg.segment_decoding.is_vote() {
        // The raw scores are the decoding's, not the vote's: say so under another name.
        if let Some(m) = learning.as_object_mut() {
            m.remove("segmentation_vote");
        }
        learning["segmentation_decoded"] = json(&raw_scores);
        learning["segment_decoding"] = json(&cfg.segment_decoding);
    }
    let plan = FailureAwarePlan::new(
        cfg.task.clone(),
        detectors,
        controllers,
        op,
        PlanProvenance {
            datasets,
            seeds,
            tool_version: env!("CARGO_PKG_VERSION").to_string(),
            timings_s: timings,
            notes,
            learning,
            composed_from: None,
        },
    )?;
    let plan = if monitors.is_empty() {
        plan
    } else {
        plan.with_monitors(monitors, cfg.monitors.window_s)?
    };
    plan.save(&cfg.out)?;
    on(&LearnEvent::Done {
        stage: "bundle",
        seconds: t0.elapsed().as_secs_f64(),
        summary: format!("wrote {}", cfg.out.display()),
    });
    Ok(LearnReport {
        plan,
        segmentation: seg_scores,
        curves,
        cached,
    })
}
