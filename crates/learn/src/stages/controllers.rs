//! Stage 3, `controllers`: one DMP controller per action kind, fitted from the segmented
//! fragments of the successful demos (or the scripted skills, when asked), cached.

use super::{Run, Source};
use crate::*;

/// Fits (or reuses from the cache) the plan's controllers.
pub(crate) fn run(
    run: &mut Run,
    inputs: &serde_json::Value,
    action_model: &nn::TrainedActionModel,
    seg: &super::segment::Segmentation,
    demos: &[Episode],
    dds: &Dataset,
) -> Result<Controllers> {
    let cfg = run.cfg;
    let seg_labels = &seg.seg_labels;
    let t0 = Instant::now();
    let ckey = serde_json::json!({"inputs": inputs, "segmented_by": json(&action_model.model.config),
        "segmentation": &seg.seg_json, "controllers": json(&cfg.controllers), "task": json(&cfg.task)});
    let cpath = run.cache.dir.join("controllers.json");
    let controllers = match &cfg.controllers {
        ControllerChoice::Scripted => {
            (run.on)(&LearnEvent::Stage {
                name: "controllers",
                cached: false,
            });
            run.notes.push("controllers: the simulator's scripted skills (asked for with --scripted-controllers), not learned DMPs".to_string());
            Controllers::Scripted(SkillParams::default())
        }
        ControllerChoice::Learned(ccfg) => {
            match run.source("controllers", "controllers", &ckey, None)? {
                Source::Given(_) | Source::Cached => {
                    Controllers::Learned(Arc::new(LearnedControllers::load_json(&cpath).map_err(
                        |e| LearnError::controllers(format!("loading {}", cpath.display()), e),
                    )?))
                }
                Source::Compute { .. } => {
                    let c = fit(cfg, ccfg, seg_labels, demos, dds)?;
                    c.save_json(&cpath).map_err(|e| {
                        LearnError::controllers(format!("saving {}", cpath.display()), e)
                    })?;
                    run.cache.mark("controllers", &ckey, true)?;
                    Controllers::Learned(Arc::new(c))
                }
            }
        }
    };
    controllers.check_task(&cfg.task)?;
    let dt = t0.elapsed().as_secs_f64();
    run.timings.insert("controllers".to_string(), dt);
    (run.on)(&LearnEvent::Done {
        stage: "controllers",
        seconds: dt,
        summary: match &controllers {
            Controllers::Learned(c) => format!(
                "learned: {}",
                c.fragments_used
                    .iter()
                    .map(|(k, n)| format!("{k} from {n} fragments"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Controllers::Scripted(_) => "scripted skills".into(),
        },
    });
    Ok(controllers)
}

/// Fits one DMP controller per action kind from the successful demos' fragments, cut by the
/// segmentation `seg_labels`.
fn fit(
    cfg: &LearnConfig,
    ccfg: &ControllersConfig,
    seg_labels: &[Vec<usize>],
    demos: &[Episode],
    dds: &Dataset,
) -> Result<LearnedControllers> {
    let mut eps: Vec<Episode> = Vec::new();
    for (ep, l) in demos.iter().zip(seg_labels) {
        if ep.meta.verdict == Some(DemoVerdict::Failure) {
            continue;
        }
        let mut e = ep.clone();
        e.set_labels(l.iter().map(|&x| x as i32).collect())
            .map_err(|e| LearnError::Stage {
                stage: "controllers".into(),
                message: e.to_string(),
            })?;
        eps.push(e);
    }
    if eps.is_empty() {
        return Err(LearnError::Stage {
            stage: "controllers".into(),
            message: format!(
                "none of the {} demos used is a successful demonstration",
                demos.len()
            ),
        });
    }
    let info = dds.info();
    let frags = fragments_from_episodes(
        &eps,
        info,
        LabelSource::Visible,
        &cfg.task,
        &cfg.robot,
        &cfg.demos.display().to_string(),
        false,
    )
    .map_err(|e| LearnError::controllers("cutting the segmented demos", e))?;
    LearnedControllers::fit(&frags, &cfg.robot, ccfg).map_err(|e| {
        LearnError::controllers(
            "fitting the DMP controllers (use --scripted-controllers to run with the scripted skills)",
            e,
        )
    })
}
