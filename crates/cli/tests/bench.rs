//! `planguard bench` (issue 15): every group prints its items with a wall time and a CPU time,
//! as JSON; bad options are errors. Timings are not checked (speed is for benchmarks, not for
//! tests): one repeat each, only that the figures exist and are positive.

use std::process::Command;

fn planguard(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_planguard"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn every_group_reports_its_items_as_json() {
    let r = planguard(&["bench", "--json", "--reps", "1", "--threads", "2"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let items = v["items"].as_array().unwrap();
    let names: Vec<(&str, u64)> = items
        .iter()
        .map(|i| (i["name"].as_str().unwrap(), i["threads"].as_u64().unwrap()))
        .collect();
    for want in [
        ("world", 1),
        ("bilstm-train-step", 1),
        ("bilstm-train-step", 2),
        ("transformer-train-step", 1),
        ("transformer-train-step", 2),
        ("detector-check", 1),
        ("detector-check-32", 1),
        ("monitor-row-online", 1),
        ("monitor-row", 1),
        ("monitor-end-check", 1),
        ("dmp-fit", 1),
        ("dmp-rollout", 1),
        ("collect", 2),
        ("dataset-read", 1),
    ] {
        assert!(names.contains(&want), "{want:?} missing from {names:?}");
    }
    for i in items {
        assert!(i["wall_median_ms"].as_f64().unwrap() > 0.0, "{i}");
        assert!(i["cpu_mean_ms"].as_f64().unwrap() >= 0.0, "{i}");
        assert_eq!(i["reps"], 1, "{i}");
    }
    let world = items.iter().find(|i| i["name"] == "world").unwrap();
    assert!(world["real_time_factor"].as_f64().unwrap() > 0.0, "{world}");
    let read = items.iter().find(|i| i["name"] == "dataset-read").unwrap();
    assert!(read["frames_per_second"].as_f64().unwrap() > 0.0, "{read}");
}

#[test]
fn an_unknown_group_or_zero_repeats_is_an_error() {
    let r = planguard(&["bench", "--only", "check,gpu"]);
    assert!(!r.status.success());
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        e.contains("unknown group `gpu`") && e.contains("world"),
        "{e}"
    );
    let r = planguard(&["bench", "--only", "dmp", "--reps", "0"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("--reps"));
}
