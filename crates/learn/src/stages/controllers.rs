//! Stage 3, `controllers`: one DMP controller per action kind, fitted from the segmented
//! fragments of the successful demos (or the scripted skills, when asked), cached.

use super::Run;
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
    let cache = &run.cache;
    let on = &mut *run.on;
    let (cached, notes, timings) = (&mut run.cached, &mut run.notes, &mut run.timings);
    let (seg_json, seg_labels) = (&seg.seg_json, &seg.seg_labels);
    let t0 = Instant::now();
    let ckey = serde_json::json!({"inputs": inputs, "segmented_by": json(&action_model.model.config),
        "segmentation": seg_json, "controllers": json(&cfg.controllers), "task": json(&cfg.task)});
    let cpath = cache.dir.join("controllers.json");
    let controllers = match &cfg.controllers {
        ControllerChoice::Scripted => {
            on(&LearnEvent::Stage {
                name: "controllers",
                cached: false,
            });
            notes.push("controllers: the simulator's scripted skills (asked for with --scripted-controllers), not learned DMPs".to_string());
            Controllers::Scripted(SkillParams::default())
        }
        ControllerChoice::Learned(ccfg) => {
            let state = cache.state("controllers", &ckey);
            if state == KeyState::Complete {
                on(&LearnEvent::Stage {
                    name: "controllers",
                    cached: true,
                });
                cached.push("controllers".into());
                Controllers::Learned(Arc::new(LearnedControllers::load_json(&cpath).map_err(
                    |e| PlanError::controllers(format!("loading {}", cpath.display()), e),
                )?))
            } else {
                if let KeyState::Stale(reason) = state {
                    on(&LearnEvent::Stale {
                        stage: "controllers",
                        reason,
                    });
                }
                on(&LearnEvent::Stage {
                    name: "controllers",
                    cached: false,
                });
                let mut eps: Vec<Episode> = Vec::new();
                for (ep, l) in demos.iter().zip(seg_labels) {
                    if ep.meta.verdict == Some(DemoVerdict::Failure) {
                        continue;
                    }
                    let mut e = ep.clone();
                    e.set_labels(l.iter().map(|&x| x as i32).collect())
                        .map_err(|e| PlanError::Stage {
                            stage: "controllers".into(),
                            message: e.to_string(),
                        })?;
                    eps.push(e);
                }
                if eps.is_empty() {
                    return Err(PlanError::Stage {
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
                .map_err(|e| PlanError::controllers("cutting the segmented demos", e))?;
                let c = LearnedControllers::fit(&frags, &cfg.robot, ccfg).map_err(|e| {
                    PlanError::controllers(
                        "fitting the DMP controllers (use --scripted-controllers to run with the scripted skills)",
                        e,
                    )
                })?;
                c.save_json(&cpath).map_err(|e| {
                    PlanError::controllers(format!("saving {}", cpath.display()), e)
                })?;
                cache.mark("controllers", &ckey, true)?;
                Controllers::Learned(Arc::new(c))
            }
        }
    };
    controllers.check_task(&cfg.task)?;
    let dt = t0.elapsed().as_secs_f64();
    timings.insert("controllers".to_string(), dt);
    on(&LearnEvent::Done {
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
