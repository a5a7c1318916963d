//! `planguard segment --decode viterbi` / `--min-segment` (issue 17, item 6): on a sequence
//! whose windows' vote cuts a short spurious segment, both remove it, the vote keeps it, and a
//! penalty of 0 is the vote; inconsistent flags are errors naming the flag.
//!
//! A tiny Action Model learns "feature x is 0 -> label a, 1 -> label b" from imported CSV
//! episodes; the held-out sequence is all `a` with a 6-step burst of x = 1 in it, so the windows
//! over the burst vote `b` for a few steps.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-segdec-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn planguard(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planguard"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) -> String {
    let out = planguard(args);
    assert!(
        out.status.success(),
        "planguard {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Writes `rows` of (episode, x, label) as CSV.
fn csv(path: &Path, rows: &[(usize, f64, &str)]) {
    let mut s = String::from("episode_index,x,y,label\n");
    for (k, &(ep, x, label)) in rows.iter().enumerate() {
        // y: a small deterministic wiggle, so no feature is constant
        let y = ((k * 7919) % 13) as f64 / 13.0;
        s.push_str(&format!("{ep},{x},{y},{label}\n"));
    }
    std::fs::write(path, s).unwrap();
}

/// Imports a training set and the burst sequence and trains the tiny model (once per test).
fn setup(name: &str) -> (PathBuf, String, String) {
    let dir = tmp(name);
    let mut train = Vec::new();
    for ep in 0..8 {
        for (k, len) in [12 + ep, 20, 15 + 2 * ep, 18].into_iter().enumerate() {
            let (x, label) = if k % 2 == 0 { (0.0, "a") } else { (1.0, "b") };
            train.extend(std::iter::repeat_n((ep, x, label), len));
        }
    }
    csv(&dir.join("train.csv"), &train);
    let test: Vec<(usize, f64, &str)> = (0..48)
        .map(|t| (0, if (20..26).contains(&t) { 1.0 } else { 0.0 }, "a"))
        .collect();
    csv(&dir.join("test.csv"), &test);
    let s = |p: PathBuf| p.display().to_string();
    let (train_ds, test_ds, model) = (s(dir.join("dm")), s(dir.join("demo")), s(dir.join("m")));
    let common = [
        "--features",
        "x,y",
        "--label-column",
        "label",
        "--labels",
        "a,b",
    ];
    let train_csv = s(dir.join("train.csv"));
    let test_csv = s(dir.join("test.csv"));
    let mut args = vec![
        "data", "import", "--csv", &train_csv, "--kind", "random", "--out",
    ];
    args.push(&train_ds);
    args.extend(common);
    ok(&args);
    let mut args = vec![
        "data", "import", "--csv", &test_csv, "--kind", "demo", "--out",
    ];
    args.push(&test_ds);
    args.extend(common);
    ok(&args);
    ok(&[
        "train",
        "action-model",
        "--data",
        &train_ds,
        "--out",
        &model,
        "--hidden",
        "8",
        "--window",
        "6",
        "--stride",
        "1",
        "--epochs",
        "15",
        "--patience",
        "15",
        "--val-fraction",
        "0",
    ]);
    (dir, model, test_ds)
}

/// The fragments `segment --json` finds in the one test episode, as (label, start, end).
fn fragments(model: &str, data: &str, extra: &[&str]) -> Vec<(String, u64, u64)> {
    let mut args = vec!["segment", "--model", model, "--data", data, "--json"];
    args.extend(extra);
    let doc: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
    doc["episodes"][0]["fragments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["label"].as_str().unwrap().to_string(),
                f["start"].as_u64().unwrap(),
                f["end"].as_u64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn viterbi_and_min_segment_remove_the_spurious_segment_the_vote_keeps() {
    let (dir, model, data) = setup("decode");
    let vote = fragments(&model, &data, &[]);
    assert_eq!(vote.len(), 3, "the vote should cut the burst out: {vote:?}");
    assert_eq!(vote[1].0, "b", "{vote:?}");
    let zero = fragments(
        &model,
        &data,
        &["--decode", "viterbi", "--switch-penalty", "0"],
    );
    assert_eq!(zero, vote, "penalty 0 is the vote");
    let whole = vec![("a".to_string(), 0, 48)];
    let viterbi = fragments(
        &model,
        &data,
        &["--decode", "viterbi", "--switch-penalty", "30"],
    );
    assert_eq!(viterbi, whole);
    let merged = fragments(&model, &data, &["--min-segment", "10"]);
    assert_eq!(merged, whole);
    // the scores say so too, and the decoding is recorded
    let out = ok(&[
        "segment",
        "--model",
        &model,
        "--data",
        &data,
        "--json",
        "--decode",
        "viterbi",
        "--switch-penalty",
        "30",
    ]);
    let doc: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(doc["scores"]["edit"], 1.0);
    assert_eq!(doc["decoding"]["method"], "viterbi");
    let plain: serde_json::Value = serde_json::from_str(&ok(&[
        "segment", "--model", &model, "--data", &data, "--json",
    ]))
    .unwrap();
    assert!(plain["scores"]["edit"].as_f64().unwrap() < 1.0);
    assert!(
        plain.get("decoding").is_none(),
        "the default output is unchanged"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn inconsistent_decoding_flags_are_errors_naming_the_flag() {
    // Checked before the model is read, so no model is needed.
    for (args, want) in [
        (
            vec!["--switch-penalty", "3"],
            "--switch-penalty is only used by --decode viterbi",
        ),
        (
            vec!["--decode", "viterbi"],
            "--decode viterbi needs --switch-penalty",
        ),
        (
            vec!["--decode", "viterbi", "--switch-penalty=-1"],
            "not a finite value",
        ),
    ] {
        let mut all = vec![
            "segment",
            "--model",
            "/nonexistent",
            "--data",
            "/nonexistent",
        ];
        all.extend(args);
        let out = planguard(&all);
        assert!(!out.status.success(), "{all:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{all:?}: {err}");
    }
}
