//! Stage 2, `segment`: the demos labelled step by step by the Action Model (D_N), aligned to
//! the task's order and scored against the demos' truth labels where they have them.

use super::Run;
use crate::*;

/// The segmented demos.
pub(crate) struct Segmentation {
    /// Per used demo, its label per step, aligned to the task.
    pub seg_labels: Vec<Vec<usize>>,
    /// The same for the held-out demos.
    pub held_labels: Vec<Vec<usize>>,
    /// What `segmentation.json` holds (part of the controllers' cache key).
    pub seg_json: serde_json::Value,
    /// Scores of the raw vote (or decoding) against the truth labels, if the demos have them.
    pub raw_scores: Option<nn::SegmentationScores>,
    /// Scores after the alignment to the task.
    pub seg_scores: Option<nn::SegmentationScores>,
}

/// Segments the used and the held-out demos and writes `segmentation.json` to the cache.
pub(crate) fn run(
    run: &mut Run,
    action_model: &nn::TrainedActionModel,
    demos: &[Episode],
    heldout_demos: &[Episode],
    names: &[String],
) -> Result<Segmentation> {
    let cfg = run.cfg;
    let cache = &run.cache;
    let on = &mut *run.on;
    let timings = &mut run.timings;
    let t0 = Instant::now();
    on(&LearnEvent::Stage {
        name: "segment",
        cached: false,
    });
    let decoding = &cfg.segment_decoding;
    let (raw_labels, raw_scores) = segment_episodes_with(action_model, demos, decoding)?;
    let (held_raw, _) = segment_episodes_with(action_model, heldout_demos, decoding)?;
    let task_labels: Vec<usize> = cfg
        .task
        .actions
        .iter()
        .map(|a| {
            names
                .iter()
                .position(|n| n == a.kind.label())
                .expect("checked against the labels above")
        })
        .collect();
    let seg_labels: Vec<Vec<usize>> = raw_labels
        .iter()
        .map(|l| align_to_task(l, &task_labels))
        .collect();
    let held_labels: Vec<Vec<usize>> = held_raw
        .iter()
        .map(|l| align_to_task(l, &task_labels))
        .collect();
    let seg_scores = score_segmentation(demos, &seg_labels)?;
    let seg_path = cache.dir.join("segmentation.json");
    let seg_json = serde_json::json!({
        "labels": names, "episodes": demos.iter().zip(&seg_labels).map(|(ep, l)| serde_json::json!({
            "episode_index": ep.meta.episode_index,
            "fragments": nn::label_runs(l).iter().map(|s| serde_json::json!({"label": names[s.label], "start": s.start(), "end": s.end()})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "scores_vote": raw_scores,
        "scores_aligned_to_task": seg_scores,
    });
    // Recorded (and so part of the controllers' cache key) only when it is not the vote, so the
    // default files stay as they were.
    let mut seg_json = seg_json;
    if !decoding.is_vote() {
        if let Some(m) = seg_json.as_object_mut() {
            m.remove("scores_vote");
        }
        seg_json["scores_decoded"] = json(&raw_scores);
        seg_json["decoding"] = json(decoding);
    }
    std::fs::create_dir_all(&cache.dir).map_err(|e| LearnError::io(&cache.dir, e))?;
    planguard_util::write_atomic(
        &seg_path,
        &serde_json::to_vec_pretty(&seg_json).expect("plain data"),
    )
    .map_err(|e| LearnError::io(&seg_path, e.into_io()))?;
    let dt = t0.elapsed().as_secs_f64();
    timings.insert("segment".to_string(), dt);
    on(&LearnEvent::Done {
        stage: "segment",
        seconds: dt,
        summary: match (&raw_scores, &seg_scores) {
            (Some(r), Some(s)) => format!(
                "{} demos: {} frame accuracy {:.4}, edit {:.4}, F1@50 {:.4}; aligned to the task: frame accuracy {:.4}, edit {:.4}, F1@10 {:.4}, F1@25 {:.4}, F1@50 {:.4}",
                demos.len(),
                decoding.describe(),
                r.frame_accuracy,
                r.edit,
                r.f1_50,
                s.frame_accuracy,
                s.edit,
                s.f1_10,
                s.f1_25,
                s.f1_50
            ),
            _ => format!("{} demos (no truth labels: not scored)", demos.len()),
        },
    });
    Ok(Segmentation {
        seg_labels,
        held_labels,
        seg_json,
        raw_scores,
        seg_scores,
    })
}
