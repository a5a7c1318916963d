//! End-to-end: a tiny reproduction writes a report with every table, a rerun reuses the cache
//! bit for bit, and bad output folders / corrupt cached files are clear errors.

use std::path::{Path, PathBuf};

use planguard_eval::Results;
use planguard_experiments::{
    rebuild_report, reproduce, AssetPaths, ExperimentError, ReproduceConfig,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-exp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Results without what legitimately differs between a run and its rerun: wall times, whether
/// a stage came from the cache, and the git commit (other work may be committed in between).
fn without_timings(mut r: Results) -> Results {
    r.provenance.total_wall_seconds = 0.0;
    r.provenance.git_commit = None;
    for s in &mut r.provenance.stages {
        s.wall_seconds = 0.0;
        s.cached = false;
    }
    r
}

#[test]
fn tiny_run_writes_every_table_and_a_rerun_reuses_the_cache() {
    let out = tmp("tiny");
    let cfg = ReproduceConfig::tiny(&out, AssetPaths::under(&root()));
    let mut lines = Vec::new();
    let (r1, files) = reproduce(&cfg, vec!["test".into()], &mut |l| {
        lines.push(l.to_string())
    })
    .expect("tiny reproduction");
    assert!(r1.quick);
    // Table 1: Ours (2), Ours (no-ft), baseline (2), baseline (3), baseline-rules (2) on SeR
    // and VeR, unless a baseline could not be fitted (then a note says so).
    for a in ["Ours (2)", "Ours (no-ft)"] {
        for req in ["SeR", "VeR"] {
            assert!(
                r1.table1
                    .iter()
                    .any(|t| t.approach == a && t.request.label() == req),
                "missing {a} {req}"
            );
        }
    }
    for t in &r1.table1 {
        assert_eq!(t.row.executions, 2, "{} {}", t.approach, t.request);
        assert!(t.row.counts.cnt() >= 2, "at least one check per execution");
    }
    assert!(r1.table2.iter().any(|t| t.demos == 2));
    assert!(r1.table3.is_some());
    assert!(!r1.figure3.is_empty());
    assert_eq!(r1.recovery.len(), 1);
    let md = std::fs::read_to_string(&files.markdown).unwrap();
    for s in ["Table 1", "Table 2", "Table 3", "Figure 3", "Quick mode"] {
        assert!(md.contains(s), "report lacks {s}");
    }
    assert!(files.html.is_file());
    assert!(lines.iter().any(|l| l.starts_with("[collect D_M]")));

    // Rerun: everything from the cache, identical results apart from timings.
    let (r2, _) = reproduce(&cfg, vec!["test".into()], &mut |_| {}).expect("rerun");
    assert!(
        r2.provenance
            .stages
            .iter()
            .filter(|s| s.name != "report")
            .all(|s| s.cached),
        "every stage reused: {:?}",
        r2.provenance.stages
    );
    let (a, b) = (
        without_timings(r1.clone()).to_json(),
        without_timings(r2).to_json(),
    );
    if a != b {
        let d = a.lines().zip(b.lines()).find(|(x, y)| x != y);
        panic!("rerun differs: {d:?}");
    }

    // `planguard report` rebuilds the same report elsewhere.
    let out2 = tmp("tiny-report");
    let f2 = rebuild_report(&files.results_json, &out2).unwrap();
    assert_eq!(
        std::fs::read_to_string(&f2.results_json).unwrap(),
        std::fs::read_to_string(&files.results_json).unwrap()
    );

    // A corrupt cached row is a clear error naming the file.
    let row = out.join("rows").join("table1-ours-2-ser.json");
    std::fs::write(&row, "{ not json").unwrap();
    let e = reproduce(&cfg, vec!["test".into()], &mut |_| {}).unwrap_err();
    assert!(matches!(e, ExperimentError::CorruptCache { .. }), "{e}");
    assert!(e.to_string().contains("table1-ours-2-ser.json"), "{e}");
    std::fs::remove_dir_all(&out).ok();
    std::fs::remove_dir_all(&out2).ok();
}

#[test]
fn out_that_is_a_file_is_refused() {
    let f = tmp("file");
    std::fs::write(&f, "x").unwrap();
    let cfg = ReproduceConfig::tiny(&f, AssetPaths::under(&root()));
    let e = reproduce(&cfg, vec![], &mut |_| {}).unwrap_err();
    assert!(matches!(e, ExperimentError::OutDir { .. }), "{e}");
    assert!(e.to_string().contains(&f.display().to_string()), "{e}");
    std::fs::remove_file(&f).ok();
}

#[test]
fn bad_settings_and_bad_results_files_are_errors() {
    let mut cfg = ReproduceConfig::tiny(tmp("bad"), AssetPaths::under(&root()));
    cfg.demo_counts = vec![1];
    let e = reproduce(&cfg, vec![], &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("main_demos"), "{e}");
    let bad = tmp("bad-results.json");
    std::fs::write(&bad, "[]").unwrap();
    let e = rebuild_report(&bad, &tmp("bad-report")).unwrap_err();
    assert!(e.to_string().contains("bad-results.json"), "{e}");
    std::fs::remove_file(&bad).ok();
}
