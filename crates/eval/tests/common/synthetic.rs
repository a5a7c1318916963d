//! Synthetic results for tests and the layout demo: made-up numbers, clearly marked as such.
//!
//! Shared by `tests/*.rs` and `examples/demo_report.rs` (included with `#[path]`). Rows are
//! built by simulating executions through `TableRow::add_execution`, so they are internally
//! consistent (#EF <= #TN, ...), from a tiny seeded generator: same seed, same results.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use planguard_eval::{
    AblationRow, ActionInterval, ConvergenceCurve, ErrorCount, Judgement, MapFigure, MonitoringRow,
    NamedSeed, ProbabilityTrace, Provenance, RecoveryRow, RequestType, Results, SegmentationTrace,
    StageTiming, Table1Row, Table2Row, Table3Row, TableRow,
};

/// SplitMix64: a small, seeded, portable generator.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Simulates `executions` runs of a `plan_len`-action plan: each action truly succeeds with
/// `p_success`, the detector is right with `p_correct`; a "failure" verdict stops the run.
pub fn simulate_row(
    rng: &mut Rng,
    executions: u64,
    plan_len: usize,
    p_success: f64,
    p_correct: f64,
) -> TableRow {
    let mut row = TableRow::default();
    for _ in 0..executions {
        let mut js = Vec::new();
        for _ in 0..plan_len {
            let truly = rng.f64() < p_success;
            let right = rng.f64() < p_correct;
            let judged = if right { truly } else { !truly };
            let j = Judgement::classify(judged, truly);
            js.push(j);
            if !judged {
                break;
            }
        }
        row.add_execution(&js, plan_len);
    }
    row
}

/// A complete synthetic [`Results`] with every section filled.
pub fn synthetic_results(seed: u64, quick: bool) -> Results {
    let mut rng = Rng::new(seed);
    let n = if quick { 10 } else { 50 };
    let provenance = Provenance {
        command_line: vec![
            "planguard".into(),
            "reproduce".into(),
            "--out".into(),
            "report dir".into(),
            "--seed".into(),
            seed.to_string(),
        ],
        seeds: vec![
            NamedSeed {
                name: "reproduce".into(),
                seed,
            },
            NamedSeed {
                name: "figure3".into(),
                seed: seed + 1,
            },
        ],
        tool_version: "0.1.0".into(),
        git_commit: Some("0123456789abcdef0123456789abcdef01234567".into()),
        stages: vec![
            StageTiming {
                name: "collect D_M".into(),
                wall_seconds: 61.5,
                cached: false,
                cpu_seconds: None,
            },
            StageTiming {
                name: "learn plan (5 demos)".into(),
                wall_seconds: 120.25,
                cached: true,
                cpu_seconds: None,
            },
            StageTiming {
                name: "table 1".into(),
                wall_seconds: 300.0,
                cached: false,
                cpu_seconds: None,
            },
        ],
        total_wall_seconds: 481.75,
        machine_cores: 2,
        worker_threads: 2,
        rerun_commands: vec![format!(
            "cargo run --release -p planguard-cli -- reproduce --out report --seed {seed}"
        )],
    };
    let mut r = Results::new("planguard reproduction (synthetic layout demo)", provenance);
    r.synthetic = true;
    r.quick = quick;
    for (approach, ps, pc) in [
        ("baseline (5)", 0.9, 0.8),
        ("baseline (100)", 0.9, 0.9),
        ("baseline-rules (5)", 0.9, 0.7),
        ("Ours (no-ft)", 0.9, 0.6),
        ("Ours (5)", 0.9, 0.97),
    ] {
        for req in [RequestType::SeR, RequestType::VeR] {
            let pc = if req == RequestType::VeR {
                pc - 0.05
            } else {
                pc
            };
            r.table1.push(Table1Row {
                approach: approach.into(),
                request: req,
                row: simulate_row(&mut rng, n, 4, ps, pc),
                failed_demos: None,
            });
        }
    }
    for (demos, pc) in [(1, 0.85), (5, 0.95), (10, 0.97), (20, 0.98)] {
        r.table2.push(Table2Row {
            demos,
            row: simulate_row(&mut rng, n, 4, 0.9, pc),
            failed_demos: None,
        });
    }
    r.table3 = Some(Table3Row {
        demos: 5,
        task: "two_cubes_8".into(),
        row: simulate_row(&mut rng, n, 8, 0.93, 0.95),
        failed_demos: None,
    });
    for req in [RequestType::SeR, RequestType::VeR] {
        r.recovery.push(RecoveryRow {
            approach: "Ours (5)".into(),
            request: req,
            task: "pick_place".into(),
            policy: "retry:2".into(),
            executions: n,
            completed_without_recovery: n * 6 / 10,
            completed_with_recovery: n * 8 / 10,
            recovery_attempts: n / 3,
            successful_recoveries: n / 5,
        });
        let delays: Vec<f64> = (0..6).map(|_| 0.1 + 0.4 * rng.f64()).collect();
        r.monitoring.push(MonitoringRow {
            approach: "Ours (5)".into(),
            request: req,
            period_s: 0.1,
            executions: n,
            physical_failures: 8,
            detected_failures: delays.len() as u64,
            delays_s: delays,
            false_alarms: 3,
            action_seconds: 40.0 * n as f64,
            row: Some(simulate_row(&mut rng, n, 4, 0.9, 0.95)),
        });
    }
    for (features, pc) in [
        ("proprioception only", 0.85),
        ("proprioception + object perception", 0.96),
    ] {
        r.ablation.push(AblationRow {
            features: features.into(),
            request: RequestType::SeR,
            demos: 5,
            row: simulate_row(&mut rng, n, 4, 0.9, pc),
        });
    }
    let seeds = if quick { 3 } else { 10 };
    for (di, det) in ["move", "pick", "transport", "place"].iter().enumerate() {
        for demos in [1u32, 5, 10, 20] {
            for s in 0..seeds {
                let top = 0.75 + 0.05 * (demos as f64).ln() / 3.0 + 0.03 * di as f64;
                let rate = if *det == "transport" { 0.2 } else { 0.35 };
                let acc: Vec<f64> = (0..=25)
                    .map(|k| {
                        let base = 0.5 + (top - 0.5) * (1.0 - (-rate * k as f64).exp());
                        (base + 0.06 * (rng.f64() - 0.5)).clamp(0.0, 1.0)
                    })
                    .collect();
                r.figure3.push(ConvergenceCurve {
                    detector: det.to_string(),
                    demos,
                    seed: s,
                    accuracy: acc,
                });
            }
        }
    }
    for (det, reason, fp, fn_) in [
        ("move", None, 2, 0),
        ("pick", Some("missed"), 0, 2),
        ("pick", None, 1, 0),
        ("transport", Some("slipped"), 0, 3),
        ("transport", Some("dropped"), 0, 1),
        ("place", Some("toppled"), 0, 1),
    ] {
        r.errors.push(ErrorCount {
            experiment: "Ours (5) SeR".into(),
            detector: det.into(),
            reason: reason.map(str::to_string),
            fp,
            fn_,
        });
    }
    // Segmentation: 4 actions of 40 frames, predicted boundaries a few frames off.
    let mut truth = Vec::new();
    let mut predicted = Vec::new();
    for a in 0..4u32 {
        for f in 0..40 {
            truth.push(a);
            let off = a > 0 && f < 3;
            predicted.push(if off { a - 1 } else { a });
        }
    }
    r.traces.segmentation = Some(SegmentationTrace {
        episode: "demos/episode_000002".into(),
        labels: vec![
            "move".into(),
            "pick".into(),
            "transport".into(),
            "place".into(),
        ],
        truth,
        predicted,
        frame_dt: 0.1,
    });
    for failed in [true, false] {
        let bounds = [0.0, 4.0, 8.0, 12.0, 16.0];
        let names = ["move", "pick", "transport", "place"];
        let fail_t = 9.5;
        let mut times = Vec::new();
        let mut prob = Vec::new();
        let end = if failed { 10.0 } else { 16.0 };
        let mut t = 0.0;
        while t <= end + 1e-9 {
            let p = if failed && t > fail_t {
                0.15 + 0.1 * rng.f64()
            } else {
                0.8 + 0.15 * rng.f64()
            };
            times.push(t);
            prob.push(p);
            t += 0.25;
        }
        let segments = (0..4)
            .filter(|&k| bounds[k] < end)
            .map(|k| ActionInterval {
                action: names[k].into(),
                start: bounds[k],
                end: bounds[k + 1].min(end),
                truly_succeeded: !(failed && k == 2),
                judged_success: Some(!(failed && k == 2)),
            })
            .collect();
        r.traces.probability.push(ProbabilityTrace {
            title: if failed {
                "SeR execution 17: cube slipped during transport".into()
            } else {
                "SeR execution 3: all four actions succeeded".into()
            },
            failed,
            times,
            probability: prob,
            threshold: 0.5,
            segments,
            failure_time: failed.then_some(fail_t),
        });
    }
    r.notes
        .push("Synthetic: generated by tests/common/synthetic.rs to show the layout.".into());
    r
}

/// Writes a tiny top-down map SVG into `dir` and returns its path relative to `dir`, for
/// [`MapFigure`].
pub fn write_synthetic_map(dir: &Path) -> PathBuf {
    let rel = PathBuf::from("maps/synthetic_map.svg");
    std::fs::create_dir_all(dir.join("maps")).unwrap();
    std::fs::write(
        dir.join(&rel),
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"300\" height=\"200\">\
         <rect width=\"300\" height=\"200\" fill=\"#f8f8f8\"/>\
         <rect x=\"20\" y=\"20\" width=\"60\" height=\"40\" fill=\"#a0522d\"/>\
         <rect x=\"200\" y=\"130\" width=\"60\" height=\"40\" fill=\"#a0522d\"/>\
         <circle cx=\"150\" cy=\"100\" r=\"10\" fill=\"#1f77b4\"/>\
         <text x=\"10\" y=\"195\" font-size=\"12\">synthetic map</text></svg>\n",
    )
    .unwrap();
    rel
}

/// [`synthetic_results`] with a map figure written into `dir`.
pub fn synthetic_results_with_map(seed: u64, quick: bool, dir: &Path) -> Results {
    let mut r = synthetic_results(seed, quick);
    let rel = write_synthetic_map(dir);
    r.traces.maps.push(MapFigure {
        caption: "typical failure: cube dropped during transport (synthetic)".into(),
        path: rel,
    });
    r
}
