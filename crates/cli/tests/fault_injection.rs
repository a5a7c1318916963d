//! Fault injection (issue 16): a writing command killed with SIGKILL at some point of its run,
//! then run again, leaves exactly the files an uninterrupted run leaves. The kill can land
//! anywhere (starting, mid-episode, between an episode's rename and the metadata rewrite,
//! after the end): the resumed folder is compared byte for byte with the reference, so where it
//! landed does not matter. The killed run's lock is taken over by the rerun.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

mod common;
use common::{files, root};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-fault-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn planguard(args: &[&str], out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_planguard"));
    c.current_dir(root())
        .args(args)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    c
}

/// Kills at these fractions of the uninterrupted run's wall time (so the kills land inside the
/// run on a machine of any speed).
const KILL_AT: [f64; 5] = [0.05, 0.2, 0.4, 0.6, 0.85];

fn killed_then_resumed_matches(args: &[&str], name: &str) {
    let reference = tmp(&format!("{name}-ref"));
    let t0 = std::time::Instant::now();
    assert!(planguard(args, &reference).status().unwrap().success());
    let run = t0.elapsed();
    let want = files(&reference);
    assert!(want.keys().any(|k| k.ends_with(".parquet")), "{want:?}");
    let mut interrupted = 0;
    for f in KILL_AT {
        let at = run.mul_f64(f);
        let ms = at.as_millis();
        let out = tmp(&format!("{name}-{ms}"));
        let mut child = planguard(args, &out).spawn().unwrap();
        std::thread::sleep(at);
        let _ = child.kill();
        let _ = child.wait();
        if !out.exists() || files(&out) != want {
            interrupted += 1;
        }
        let rerun = planguard(args, &out).status().unwrap();
        assert!(
            rerun.success(),
            "{name}: the rerun after a kill at {ms} ms failed"
        );
        let got = files(&out);
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>(),
            "{name}: other files after a kill at {ms} ms"
        );
        for (k, v) in &want {
            assert!(got[k] == *v, "{name}: {k} differs after a kill at {ms} ms");
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    // At least one kill landed before the end (else the test could not fail).
    assert!(interrupted >= 1, "{name}: no kill interrupted the run");
    let _ = std::fs::remove_dir_all(&reference);
}

#[test]
fn collect_killed_anywhere_resumes_to_the_same_dataset() {
    killed_then_resumed_matches(
        &["collect", "--episodes", "8", "--seed", "4", "--jobs", "2"],
        "collect",
    );
}

#[test]
fn demo_killed_anywhere_resumes_to_the_same_dataset() {
    killed_then_resumed_matches(
        &[
            "demo",
            "--count",
            "3",
            "--seed",
            "4",
            "--redo-failed",
            "1",
            "--jobs",
            "2",
        ],
        "demo",
    );
}

/// `learn` killed anywhere, then run again, writes a complete plan that loads, and leaves no
/// half-written bundle or temp folder beside it. (Not byte-identical: an Action Model training
/// resumed from its best checkpoint differs from an uninterrupted one, which `learn` says;
/// docs/plan.md.)
#[test]
fn learn_killed_anywhere_resumes_to_a_complete_plan() {
    let data = tmp("learn-data");
    let random = data.join("random");
    let demos = data.join("demos");
    assert!(
        planguard(&["collect", "--episodes", "6", "--seed", "3"], &random)
            .status()
            .unwrap()
            .success()
    );
    assert!(planguard(&["demo", "--count", "3", "--seed", "4"], &demos)
        .status()
        .unwrap()
        .success());
    let (r, d) = (random.display().to_string(), demos.display().to_string());
    let args = [
        "learn",
        "--random",
        &r,
        "--demos",
        &d,
        "--epochs",
        "3",
        "--hidden",
        "8",
        "--iterations",
        "30",
        "--d-model",
        "8",
        "--heads",
        "2",
        "--layers",
        "1",
        "--ff",
        "16",
        "--window",
        "10",
        "--fine-tune-steps",
        "3",
        "--no-monitors",
    ];
    let reference = data.join("ref");
    let t0 = std::time::Instant::now();
    assert!(planguard(&args, &reference).status().unwrap().success());
    let run = t0.elapsed();
    let mut interrupted = 0;
    for f in KILL_AT {
        let at = run.mul_f64(f);
        let out = data.join(format!("plan-{}", at.as_millis()));
        let mut child = planguard(&args, &out).spawn().unwrap();
        std::thread::sleep(at);
        let _ = child.kill();
        let _ = child.wait();
        if !out.join("plan.json").is_file() {
            interrupted += 1;
        }
        assert!(
            planguard(&args, &out).status().unwrap().success(),
            "the rerun after a kill at {at:?} failed"
        );
        let show = Command::new(env!("CARGO_BIN_EXE_planguard"))
            .args(["plan", "show"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            show.status.success(),
            "{}",
            String::from_utf8_lossy(&show.stderr)
        );
        let leftovers: Vec<_> = std::fs::read_dir(&data)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect();
        assert!(leftovers.is_empty(), "left behind: {leftovers:?}");
    }
    assert!(interrupted >= 1, "no kill interrupted learn");
    let _ = std::fs::remove_dir_all(&data);
}

/// Outputs that cannot be written (under `/proc`, refused even to root) are clear errors naming
/// the path, with a non-zero exit, never a panic: the writers of datasets and reports, and the
/// three export formats. (A full disk is `tests/disk_full.rs`.)
#[test]
fn unwritable_outputs_are_clear_errors() {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let bad = Path::new("/proc/planguard-cannot-write");
    let data = tmp("unwritable-src");
    let made = Command::new(env!("CARGO_BIN_EXE_planguard"))
        .current_dir(root())
        .args(["collect", "--episodes", "1", "--out"])
        .arg(&data)
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let data = data.to_str().unwrap();
    for (args, flag) in [
        (vec!["collect", "--episodes", "1"], "--out"),
        (vec!["demo", "--count", "1"], "--out"),
        (vec!["reproduce", "--quick"], "--out"),
        (vec!["data", "export", data], "--out"),
        (vec!["data", "export", data], "--mcap"),
        (vec!["data", "export", data], "--lerobot"),
    ] {
        let r = Command::new(env!("CARGO_BIN_EXE_planguard"))
            .current_dir(root())
            .args(&args)
            .arg(flag)
            .arg(bad.join("out"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains("/proc/planguard-cannot-write"),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(data);
}
