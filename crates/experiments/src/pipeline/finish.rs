//! Steps 9 and 10 and the end: Figure 3, a segmented demo against its truth, provenance, and the
//! report.

use std::path::Path;

use planguard_eval::{
    write_report, ErrorCount, ReportFiles, Results, SegmentationTrace, StageTiming,
};
use planguard_learn::{align_to_task, segment_episodes};

use super::plans::Shared;
use super::{notes, Ctx, Seeds, StageStart};
use crate::error::{stage, Result};

/// Step 10: the first demo of the plans' pool, segmented by the Action Model and aligned to the
/// task, beside its true labels (`None` without truth labels).
pub(super) fn segmentation_trace(
    cx: &Ctx<'_>,
    shared: &Shared,
) -> Result<Option<SegmentationTrace>> {
    let Shared {
        action_model,
        op,
        plan_demos,
        names,
        task_labels,
        ..
    } = shared;
    let op = *op;
    if let Some(ep) = plan_demos.first() {
        let (labels, _) = segment_episodes(action_model, std::slice::from_ref(ep))
            .map_err(stage("segmenting demo 0"))?;
        if let (Some(pred), Some(truth)) = (labels.first(), &ep.truth_labels) {
            let pred = align_to_task(pred, task_labels);
            if truth.iter().all(|&t| t >= 0 && (t as usize) < names.len()) {
                return Ok(Some(SegmentationTrace {
                    episode: format!("demo {}", ep.meta.episode_index),
                    labels: names.clone(),
                    truth: truth.iter().map(|&t| t as u32).collect(),
                    predicted: pred.iter().map(|&p| p as u32).collect(),
                    frame_dt: cx.episode_cfg(op).world.control_dt(),
                }));
            }
        }
    }
    Ok(None)
}

/// The end: provenance, notes and the report, written twice so that the report's own time is in
/// its provenance.
pub(super) fn finish(
    cx: &mut Ctx<'_>,
    mut results: Results,
    errors: Vec<ErrorCount>,
    seeds: &Seeds,
    total0: StageStart,
) -> Result<(Results, ReportFiles)> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let out: &Path = &cx.out.clone();
    results.errors = errors;
    let p = &mut results.provenance;
    p.seeds = seeds.named();
    let q = if cfg.quick { " --quick" } else { "" };
    let d = out.display();
    p.rerun_commands = vec![
        format!("planguard reproduce --out {d} --seed {}{q}", cfg.seed),
        format!("rm {d}/rows/table1-ours-{main_n}-ser.json && planguard reproduce --out {d} --seed {}{q}   # rerun one row", cfg.seed),
        format!(
            "planguard run --plan {d}/plans/ours-{main_n} --scenario {} --runs {} --seed {}",
            cfg.assets.ser.display(),
            cfg.executions,
            seeds.ser
        ),
        format!("planguard report --results {d}/results.json --out {d}"),
    ];
    results.notes = notes(cfg, main_n);
    results.notes.append(&mut cx.notes);
    let t0 = StageStart::now();
    results.provenance.stages = std::mem::take(&mut cx.stages);
    let files = write_report(&results, out)?;
    results.provenance.stages.push(StageTiming {
        name: "report".into(),
        wall_seconds: t0.elapsed().as_secs_f64(),
        cached: false,
        cpu_seconds: t0.cpu_seconds(),
    });
    results.provenance.total_wall_seconds = total0.elapsed().as_secs_f64();
    let files2 = write_report(&results, out)?;
    debug_assert_eq!(files.markdown, files2.markdown);
    (cx.on)(&format!(
        "[report] {} and {} ({:.1} s in all)",
        files2.markdown.display(),
        files2.html.display(),
        results.provenance.total_wall_seconds
    ));
    Ok((results, files2))
}
