//! End-to-end: a tiny reproduction writes a report with every table, a rerun reuses the cache
//! bit for bit, a run killed part-way resumes to the same results, and bad output folders /
//! corrupt cached files are clear errors.

use std::path::{Path, PathBuf};

use planguard_eval::Results;
use planguard_experiments::{
    rebuild_report, reproduce, AssetPaths, ExperimentError, ReproduceConfig, PIPELINE_REVISION,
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
    r.provenance.worker_threads = 0;
    for s in &mut r.provenance.stages {
        s.wall_seconds = 0.0;
        s.cpu_seconds = None;
        s.cached = false;
    }
    r
}

/// Panics with the first differing line unless two results' JSON texts are equal.
fn same_json(a: &str, b: &str, what: &str) {
    if a != b {
        let d = a.lines().zip(b.lines()).find(|(x, y)| x != y);
        panic!("{what} differs: {d:?}");
    }
}

/// Set in a child's environment to the folder it reproduces into, and the thread count.
const CHILD_OUT: &str = "PLANGUARD_REPRODUCE_CHILD_OUT";
const CHILD_JOBS: &str = "PLANGUARD_REPRODUCE_CHILD_JOBS";

/// Not a test on its own: runs the tiny reproduction when this test binary is started again by
/// [`kill_child_after`] (so a kill hits a real process mid-work), and does nothing otherwise.
#[test]
fn child_reproduction() {
    let Some(out) = std::env::var_os(CHILD_OUT) else {
        return;
    };
    let jobs = std::env::var(CHILD_JOBS).unwrap().parse().unwrap();
    let cfg = ReproduceConfig {
        jobs,
        ..ReproduceConfig::tiny(PathBuf::from(out), AssetPaths::under(&root()))
    };
    reproduce(&cfg, vec!["test".into()], &mut |_| {}).expect("child reproduction");
}

/// Starts the tiny reproduction into `out` on `jobs` threads in a child process and kills it
/// (SIGKILL) after `seconds`; true if it was still running then.
fn kill_child_after(out: &Path, jobs: usize, seconds: f64) -> bool {
    use std::time::{Duration, Instant};
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_reproduction", "--test-threads", "1"])
        .env(CHILD_OUT, out)
        .env(CHILD_JOBS, jobs.to_string())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    true
}

#[test]
fn tiny_run_writes_every_table_and_a_rerun_reuses_the_cache() {
    let out = tmp("tiny");
    let cfg = ReproduceConfig {
        jobs: 2,
        ..ReproduceConfig::tiny(&out, AssetPaths::under(&root()))
    };
    let mut lines = Vec::new();
    let (r1, files) = reproduce(&cfg, vec!["test".into()], &mut |l| {
        lines.push(l.to_string())
    })
    .expect("tiny reproduction");
    assert!(r1.quick);
    // Table 1: Ours (2), Ours (no-ft), baseline (2), baseline (3), baseline-rules (2) on SeR
    // and VeR, unless a baseline could not be fitted (then a note says so).
    // Ours+ (2): beyond the paper, the improved detector options on the same executions.
    for a in ["Ours (2)", "Ours (no-ft)", "Ours+ (2)"] {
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
    let plus8 = r1.table3_plus.as_ref().expect("Table 3 Ours+ row");
    assert_eq!(plus8.row.executions, 2);
    assert!(!r1.figure3.is_empty());
    // Recovery: Ours (2) and Ours+ (2), each on SeR and VeR with the main task and on SeR with
    // the 8-step task (whose no-recovery baseline is Table 3's completions); online
    // monitoring: both on SeR.
    let task8 = &r1.table3.as_ref().unwrap().task;
    let main_task = &r1.recovery[0].task;
    let rec: Vec<(String, &str, &str)> = r1
        .recovery
        .iter()
        .map(|x| (x.approach.clone(), x.request.label(), x.task.as_str()))
        .collect();
    for a in ["Ours (2)", "Ours+ (2)"] {
        for (req, task) in [("SeR", main_task), ("VeR", main_task), ("SeR", task8)] {
            assert!(
                rec.contains(&(a.to_string(), req, task.as_str())),
                "recovery {a} {req} {task}: {rec:?}"
            );
        }
    }
    // The longer task of our own (three cubes), composed from the main plan like the 8-step
    // one, with recovery for both approaches.
    for a in ["Ours (2)", "Ours+ (2)"] {
        assert!(
            rec.contains(&(a.to_string(), "SeR", "three_cubes")),
            "recovery {a} three_cubes: {rec:?}"
        );
    }
    assert_eq!(rec.len(), 8);
    assert_ne!(main_task, task8);
    assert!(out.join("plans/ours-2-three_cubes/plan.json").is_file());
    // Completion of the controllers alone: SeR, VeR, the 8-step task, every held-out scene and
    // the longer task, each with its executions and the first failures adding up.
    let scenes: Vec<(&str, &str)> = r1
        .completion
        .iter()
        .map(|c| (c.scene.as_str(), c.task.as_str()))
        .collect();
    assert_eq!(
        scenes.len(),
        3 + AssetPaths::under(&root()).heldout.len() + 1,
        "{scenes:?}"
    );
    assert!(
        scenes.contains(&("SeR-three-cubes", "three_cubes")),
        "{scenes:?}"
    );
    for c in &r1.completion {
        let failed: u64 = c.first_failures.iter().map(|f| f.executions).sum();
        assert_eq!(c.executions, 2, "{c:?}");
        assert_eq!(failed + c.completed, c.executions, "{c:?}");
    }
    // Demos that grip firmly: the main plan's rows (its completion, Table 1 and recovery rows)
    // beside the plan learned from firm-grip demos, on SeR and VeR.
    let grip: Vec<(&str, &str)> = r1
        .grip
        .iter()
        .map(|g| (g.approach.as_str(), g.request.label()))
        .collect();
    assert_eq!(
        grip,
        [
            ("Ours (2)", "SeR"),
            ("Ours (2), firm-grip demos", "SeR"),
            ("Ours+ (2)", "SeR"),
            ("Ours+ (2), firm-grip demos", "SeR"),
            ("Ours (2)", "VeR"),
            ("Ours (2), firm-grip demos", "VeR"),
            ("Ours+ (2)", "VeR"),
            ("Ours+ (2), firm-grip demos", "VeR"),
        ]
    );
    for g in &r1.grip {
        let failed: u64 = g.first_failures.iter().map(|f| f.executions).sum();
        assert_eq!(failed + g.completed_alone, g.executions, "{g:?}");
        assert_eq!(g.row.executions, 2, "{g:?}");
        assert!(
            g.completed_with_recovery.is_some() && g.policy.is_some(),
            "{g:?}"
        );
    }
    let main_ser = r1
        .completion
        .iter()
        .find(|c| c.request.is_some_and(|q| q.label() == "SeR") && c.task == *main_task)
        .unwrap();
    assert_eq!(r1.grip[0].completed_alone, main_ser.completed);
    assert_eq!(r1.grip[0].grip_range, [14.0, 22.0]);
    assert_eq!(r1.grip[1].grip_range, [32.0, 44.0]);
    // Ours+ judges the same executions as Ours: the same completions alone.
    assert_eq!(r1.grip[2].completed_alone, r1.grip[0].completed_alone);
    assert_eq!(r1.grip[3].completed_alone, r1.grip[1].completed_alone);
    for p in ["ours-2-firm-grip-32-44", "ours-plus-2-firm-grip-32-44"] {
        assert!(out.join("plans").join(p).join("plan.json").is_file(), "{p}");
    }
    let eight = r1.recovery.iter().find(|x| &x.task == task8).unwrap();
    assert_eq!(eight.executions, 2);
    assert!(eight.completed_without_recovery <= eight.executions);
    let mon: Vec<&str> = r1.monitoring.iter().map(|m| m.approach.as_str()).collect();
    assert_eq!(mon, ["Ours (2)", "Ours+ (2)"]);
    // Conformal thresholds (alpha 0.1): Ours (2) and Ours+ (2) again, each detector's
    // calibration recorded (one held-out demo cannot bound alpha 0.1: kept, and said why),
    // their executions Table 1 rows; the same weights as the plans they vary.
    let alphas: Vec<&str> = r1.alpha.iter().map(|a| a.approach.as_str()).collect();
    assert_eq!(alphas, ["Ours (2), alpha 0.1", "Ours+ (2), alpha 0.1"]);
    for a in &r1.alpha {
        assert_eq!(a.detectors.len(), 4, "{}", a.approach);
        for c in a.detectors.values() {
            assert!(
                c.threshold.is_none() && c.why.contains("at least 9"),
                "{c:?}"
            );
        }
        assert!(r1.table1.iter().any(|t| t.approach == a.approach));
    }
    for (plan, variant) in [
        ("ours-2", "ours-2-alpha-0.1"),
        ("ours-plus-2", "ours-plus-2-alpha-0.1"),
    ] {
        let weights = |p: &str| {
            let m: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(out.join("plans").join(p).join("plan.json")).unwrap(),
            )
            .unwrap();
            m["files"]
                .as_object()
                .unwrap()
                .iter()
                .filter(|(f, _)| f.starts_with("detectors/") && f.ends_with(".safetensors"))
                .map(|(f, c)| (f.clone(), c.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            weights(plan),
            weights(variant),
            "{variant} has other weights"
        );
    }
    let md = std::fs::read_to_string(&files.markdown).unwrap();
    for s in [
        "Table 1",
        "Table 2",
        "Table 3",
        "Figure 3",
        "Quick mode",
        "Demos that grip firmly",
    ] {
        assert!(md.contains(s), "report lacks {s}");
    }
    assert!(
        md.contains("| Ours+ (2) | SeR | ours (beyond the paper) |"),
        "report lacks the Ours+ row marked beyond the paper"
    );
    assert!(out.join("plans/ours-plus-2/plan.json").is_file());
    assert!(
        md.contains("Ours+ (beyond the paper)"),
        "report lacks Table 3 Ours+"
    );
    assert!(files.html.is_file());
    assert!(lines.iter().any(|l| l.starts_with("[collect D_M]")));

    // Maps of typical failures (and one success) of the main rows, drawn by the simulator.
    assert!(!r1.traces.maps.is_empty(), "no maps: {:?}", r1.notes);
    for m in &r1.traces.maps {
        let p = out.join(&m.path);
        let svg = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(
            svg.starts_with("<svg") && svg.contains("start"),
            "{}",
            p.display()
        );
        assert!(m.caption.starts_with("Table 1 Ours (2)"), "{}", m.caption);
    }
    assert!(files.figures.iter().any(|f| f.ends_with("map_0.svg")));

    // The HTML page stands alone: every figure embedded as a data: URI, no external
    // reference, every table there.
    let html = std::fs::read_to_string(&files.html).unwrap();
    for f in &files.figures {
        let name = f.file_name().unwrap().to_string_lossy();
        assert!(
            html.contains(&format!("alt=\"{name}\" src=\"data:image/svg+xml;base64,")),
            "{name} not embedded"
        );
    }
    let lower = html.to_lowercase();
    for bad in ["http://", "https://", "<script", "<link", "url(", "@import"] {
        assert!(!lower.contains(bad), "index.html contains {bad}");
    }
    for h in [
        "Table 1 (RQ1)",
        "Table 2 (RQ2)",
        "Table 3 (RQ3)",
        "Feature-group ablation",
    ] {
        assert!(html.contains(h), "index.html lacks {h}");
    }
    assert!(html.matches("<table").count() >= 8, "tables missing");
    assert!(md.contains("Top-down map: Table 1 Ours (2)"));

    // The feature-group ablation: Ours (2) proprioception only (the Table 1 rows) against
    // Ours (2) learned with object perception, SeR and VeR.
    let feats: Vec<(&str, &str)> = r1
        .ablation
        .iter()
        .map(|a| (a.features.as_str(), a.request.label()))
        .collect();
    assert_eq!(
        feats,
        vec![
            ("proprioception only", "SeR"),
            ("proprioception + object perception", "SeR"),
            ("proprioception only", "VeR"),
            ("proprioception + object perception", "VeR"),
        ],
        "{:?}",
        r1.notes
    );
    let main_ser = r1
        .table1
        .iter()
        .find(|t| t.approach == "Ours (2)" && t.request.label() == "SeR")
        .unwrap();
    assert_eq!(r1.ablation[0].row, main_ser.row);
    assert_eq!(r1.ablation[1].row.executions, 2);
    assert!(out.join("plans/ours-2-objects/plan.json").is_file());

    // Rerun, the output folder spelled another way (`DIR/../NAME`, issue 17: the caches of
    // `--out report` and `--out /abs/report` missed each other): everything from the cache,
    // identical results apart from timings.
    let spelled = ReproduceConfig {
        out: out.join("..").join(out.file_name().unwrap()),
        ..cfg.clone()
    };
    let (r2, _) = reproduce(&spelled, vec!["test".into()], &mut |_| {}).expect("rerun");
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
    same_json(&a, &b, "rerun");

    // Issue 15: the same results, bit for bit, on one worker thread (every stage recomputed
    // in another folder) as on two. Issue 16: that one-thread run is killed with SIGKILL part-way
    // (a child process, see `child_reproduction`) and then resumed in the same folder, which
    // must not change a number either.
    assert_eq!(r1.provenance.worker_threads, 2);
    let run = r1.provenance.total_wall_seconds;
    let out1 = tmp("tiny-one-thread");
    let one = ReproduceConfig {
        out: out1.clone(),
        jobs: 1,
        ..cfg.clone()
    };
    assert!(
        kill_child_after(&out1, 1, run * 0.35),
        "the kill did not interrupt the one-thread reproduction"
    );
    let (r1t, _) = reproduce(&one, vec!["test".into()], &mut |_| {}).expect("one thread");
    assert_eq!(r1t.provenance.worker_threads, 1);
    let c = without_timings(r1t).to_json();
    let c = c.replace(&out1.display().to_string(), &out.display().to_string());
    same_json(&a, &c, "one thread, killed and resumed, against two,");
    std::fs::remove_dir_all(&out1).ok();
    // Killed late (the rows and the report), on two threads.
    let out_late = tmp("tiny-killed-late");
    let late = ReproduceConfig {
        out: out_late.clone(),
        ..cfg.clone()
    };
    let interrupted = kill_child_after(&out_late, 2, run * 0.8);
    let (rl, _) = reproduce(&late, vec!["test".into()], &mut |_| {}).expect("resumed");
    let l = without_timings(rl).to_json();
    let l = l.replace(&out_late.display().to_string(), &out.display().to_string());
    same_json(
        &a,
        &l,
        &format!("killed late (interrupted: {interrupted}) and resumed,"),
    );
    std::fs::remove_dir_all(&out_late).ok();

    // `planguard report` rebuilds the same report elsewhere (the maps are copied along).
    let out2 = tmp("tiny-report");
    let f2 = rebuild_report(&files.results_json, &out2).unwrap();
    assert_eq!(
        std::fs::read_to_string(&f2.results_json).unwrap(),
        std::fs::read_to_string(&files.results_json).unwrap()
    );
    assert_eq!(
        std::fs::read_to_string(&f2.html).unwrap(),
        std::fs::read_to_string(&files.html).unwrap()
    );
    assert!(out2.join(&r1.traces.maps[0].path).is_file());
    // CI screenshots this real report (instead of running the tiny reproduction again).
    if let Some(keep) = std::env::var_os("PLANGUARD_KEEP_TINY_REPORT") {
        let keep = std::path::PathBuf::from(keep);
        let _ = std::fs::remove_dir_all(&keep);
        rebuild_report(&files.results_json, &keep).expect("keeping the tiny report");
    }

    // A row cached by another pipeline revision (older code) is recomputed, not reused; so is
    // a row whose map files were deleted. Everything else still comes from the cache.
    let noft = out.join("rows").join("table1-ours-noft-ser.json");
    let text = std::fs::read_to_string(&noft).unwrap();
    let rev = format!("\"pipeline_revision\": {PIPELINE_REVISION}");
    assert!(text.contains(&rev), "the key holds the code version");
    std::fs::write(&noft, text.replace(&rev, "\"pipeline_revision\": 0")).unwrap();
    std::fs::remove_file(out.join(&r1.traces.maps[0].path)).unwrap();
    let (r3, _) = reproduce(&cfg, vec!["test".into()], &mut |_| {}).expect("rerun");
    let recomputed: Vec<&str> = r3
        .provenance
        .stages
        .iter()
        .filter(|s| !s.cached && s.name != "report")
        .map(|s| s.name.as_str())
        .collect();
    // The stale row judges SeR's shared executions, simulated again for it; the row with maps
    // runs live (it keeps its records).
    assert_eq!(
        recomputed,
        vec![
            "simulate SeR pick_place (seed 100)",
            "run table1-ours-noft-ser",
            "run table1-ours-2-ser"
        ],
        "only the stale row (and its executions) and the row with a missing map"
    );
    assert!(out.join(&r1.traces.maps[0].path).is_file());
    assert_eq!(
        without_timings(r3).to_json(),
        a,
        "same results after recomputing"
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
