//! Writes two small synthetic datasets (random executions with outcomes, demos with hidden
//! truth labels) so tools outside Rust can be checked without the simulator:
//!
//! ```sh
//! cargo run --release -p planguard-data --example fixture -- /tmp/pg-fixture
//! python3 scripts/check_pandas.py /tmp/pg-fixture/random /tmp/pg-fixture/demo
//! ```

use std::path::PathBuf;

use planguard_data::*;

fn main() -> Result<()> {
    let root = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "target/pg-fixture".into()),
    );
    for truth in [false, true] {
        let dir = root.join(if truth { "demo" } else { "random" });
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| DataError::InvalidArgument(e.to_string()))?;
        }
        let info = DatasetInfo::new(
            "fetch",
            10.0,
            vec![
                "base_x".into(),
                "base_y".into(),
                "base_yaw".into(),
                "grip".into(),
            ],
            vec!["base_v".into(), "base_w".into()],
        )
        .with_truth_labels(truth);
        let w = DatasetWriter::open_or_create(&dir, info.clone())?;
        for i in 0..5u64 {
            let n = 40 + 3 * i as usize;
            let mut b = EpisodeBuilder::for_info(&info);
            for t in 0..n {
                let s = t as f32 / n as f32;
                let state = [
                    s * 3.0,
                    (s * 6.0).sin(),
                    s,
                    if t > n / 2 { 0.02 } else { 0.05 },
                ];
                let cmd = [0.5, 0.1 * (s * 9.0).cos()];
                let label = (4 * t / n) as i32;
                if truth {
                    b.push_with_truth(&state, &cmd, UNLABELLED, label)?;
                } else {
                    b.push(&state, &cmd, label)?;
                }
            }
            let ok = i % 3 != 2;
            let meta = EpisodeMeta {
                episode_index: i,
                task: "pick_place".into(),
                scenario: "ser".into(),
                scenario_draw: serde_json::json!({"cube_x": 1.0 + i as f64 * 0.01}),
                seed: i,
                kind: if truth {
                    EpisodeKind::Demo
                } else {
                    EpisodeKind::Random
                },
                outcomes: DEFAULT_ACTION_LABELS
                    .iter()
                    .enumerate()
                    .map(|(k, a)| ActionOutcome {
                        action: a.to_string(),
                        span: Span::new(k * n / 4, (k + 1) * n / 4),
                        success: ok || k != 1,
                        reason: (!ok && k == 1).then(|| "grasp missed".into()),
                    })
                    .collect(),
                verdict: truth.then_some(if ok {
                    DemoVerdict::Success
                } else {
                    DemoVerdict::Failure
                }),
                ..Default::default()
            };
            w.write_episode(&b.finish(meta, 10.0))?;
        }
        let info = w.finish()?;
        println!(
            "{}: {} episodes, {} frames",
            dir.display(),
            info.total_episodes,
            info.total_frames
        );
    }
    Ok(())
}
