//! Tiny fixtures shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

use planguard_data::*;

/// A fresh, empty temp folder unique to `name` and this process.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-data-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 3-feature, 2-command description with the paper's labels.
pub fn info(truth: bool) -> DatasetInfo {
    DatasetInfo::new(
        "fetch",
        10.0,
        vec!["base_x".into(), "base_y".into(), "grip".into()],
        vec!["cmd_v".into(), "cmd_w".into()],
    )
    .with_truth_labels(truth)
}

/// A deterministic episode of `n` steps with awkward float values and four fragments.
pub fn episode(index: u64, n: usize, truth: bool) -> Episode {
    let mut b = EpisodeBuilder::new(3, 2);
    for t in 0..n {
        let x = (t as f32 * 0.1 + index as f32).sin() * 1e-3 + f32::MIN_POSITIVE * (t % 3) as f32;
        let state = [x, -0.0, 1.0 / (t as f32 + 3.0)];
        let command = [index as f32 * 1e7 + t as f32, f32::EPSILON * t as f32];
        let label = (4 * t / n) as i32;
        if truth {
            b.push_with_truth(&state, &command, UNLABELLED, label)
                .unwrap();
        } else {
            b.push(&state, &command, label).unwrap();
        }
    }
    let meta = EpisodeMeta {
        episode_index: index,
        task: "pick_place".into(),
        scenario: "ser".into(),
        scenario_draw: serde_json::json!({"cube": [1.5, 0.25, 0.8], "table_a": index}),
        seed: 1000 + index,
        kind: if truth {
            EpisodeKind::Demo
        } else {
            EpisodeKind::Random
        },
        outcomes: vec![
            ActionOutcome {
                action: "move".into(),
                span: Span::new(0, n / 4),
                success: true,
                reason: None,
            },
            ActionOutcome {
                action: "pick".into(),
                span: Span::new(n / 4, n / 2),
                success: index.is_multiple_of(2),
                reason: (!index.is_multiple_of(2)).then(|| "cube slipped".to_string()),
            },
        ],
        verdict: truth.then_some(if index.is_multiple_of(2) {
            DemoVerdict::Success
        } else {
            DemoVerdict::Failure
        }),
        ..Default::default()
    };
    b.finish(meta, 10.0)
}

/// Writes episodes `0..count` (of `n` steps) into a new dataset at `dir`.
pub fn write_dataset(dir: &std::path::Path, count: u64, n: usize, truth: bool) {
    let w = DatasetWriter::open_or_create(dir, info(truth)).unwrap();
    for i in 0..count {
        w.write_episode(&episode(i, n, truth)).unwrap();
    }
    w.finish().unwrap();
}
