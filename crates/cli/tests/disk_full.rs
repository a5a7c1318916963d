//! Disk-full outputs (issue 16). A command whose filesystem fills up half-way stops with an
//! error naming the file it could not write and the system's reason, exits 1, does not panic,
//! and leaves nothing half-written: the partial output is either absent or a valid prefix that
//! a rerun, once space is freed, completes to exactly the files an uninterrupted run writes.
//!
//! The full filesystem is real: a small tmpfs mounted in a private user and mount namespace
//! (`unshare -rm`, which needs no privileges where unprivileged user namespaces are allowed, as
//! on Debian and Ubuntu), then remounted larger for the rerun. Where namespaces are not allowed,
//! each test says so on stderr and uses the per-file size limit instead (`ulimit -f`, so writes
//! fail with `EFBIG`, "File too large"): the same failing-write path, without the rerun.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{files, root};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-diskfull-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_planguard")
}

/// Runs planguard with `args` (relative to the repository, for the built-in assets).
fn planguard(args: &[&str]) -> Output {
    Command::new(bin())
        .current_dir(root())
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) {
    let r = planguard(args);
    assert!(
        r.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&r.stderr)
    );
}

fn total_bytes(dir: &Path) -> u64 {
    files(dir).values().map(|v| v.len() as u64).sum()
}

/// Whether `unshare -rm` works here (`PLANGUARD_DISK_FULL_NO_NAMESPACE=1` says no, to try the
/// fallback).
fn namespaces_allowed() -> bool {
    if std::env::var_os("PLANGUARD_DISK_FULL_NO_NAMESPACE").is_some() {
        return false;
    }
    Command::new("unshare")
        .args(["-rm", "true"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// What one disk-full case saw.
struct Seen {
    /// The first run's exit code and stderr, on the full filesystem.
    code: Option<i32>,
    stderr: String,
    /// The files the first run left (all of them, by relative path under the mount).
    left: BTreeMap<String, Vec<u8>>,
    /// The rerun's output once space was freed (None with the `ulimit` fallback).
    rerun: Option<BTreeMap<String, Vec<u8>>>,
}

/// Runs `planguard ARGS... OUT_FLAG MNT/NAME` with `MNT` a filesystem of `kb` KiB; then frees
/// the space and runs the same command again. `args` may name files outside the mount.
fn run_on_full_disk(work: &Path, kb: u64, args: &[&str], out_flag: &str, name: &str) -> Seen {
    let mnt = work.join("mnt");
    let keep = work.join("keep");
    let _ = std::fs::remove_dir_all(&keep);
    std::fs::create_dir_all(&mnt).unwrap();
    std::fs::create_dir_all(&keep).unwrap();
    let quoted: Vec<String> = args.iter().map(|a| format!("'{a}'")).collect();
    let cmd = format!("\"$BIN\" {} {out_flag} \"$MNT/{name}\"", quoted.join(" "));
    let allowed = namespaces_allowed();
    let script = if allowed {
        format!(
            "set -u; mount -t tmpfs -o size={kb}k tmpfs \"$MNT\" || exit 90
             {cmd} 2>\"$KEEP/stderr\"; echo $? >\"$KEEP/code\"
             cp -a \"$MNT/.\" \"$KEEP/left\"
             mount -o remount,size=262144k tmpfs \"$MNT\" || exit 91
             {cmd} >/dev/null 2>\"$KEEP/rerun-stderr\" || exit 92
             cp -a \"$MNT/{name}\" \"$KEEP/rerun\""
        )
    } else {
        eprintln!(
            "disk_full: unprivileged user namespaces are not allowed here; using a per-file \
             size limit of {kb} KiB (ulimit -f) instead of a full filesystem"
        );
        // dash counts `ulimit -f` in 512-byte blocks, bash in 1024-byte ones: 2*kb blocks is at
        // most 2*kb KiB, so pass a quarter of the budget either way.
        format!(
            "set -u; mkdir -p \"$KEEP/left\"; MNT=\"$KEEP/left\"
             (ulimit -f {blocks}; trap '' XFSZ; {cmd} 2>\"$KEEP/stderr\"); echo $? >\"$KEEP/code\"",
            blocks = (kb / 2).max(1)
        )
    };
    let mut c = if allowed {
        let mut c = Command::new("unshare");
        c.args(["-rm", "sh", "-c", &script]);
        c
    } else {
        let mut c = Command::new("sh");
        c.args(["-c", &script]);
        c
    };
    let status = c
        .current_dir(root())
        .env("BIN", bin())
        .env("MNT", &mnt)
        .env("KEEP", &keep)
        .status()
        .unwrap();
    let read = |f: &str| std::fs::read_to_string(keep.join(f)).unwrap_or_default();
    assert!(
        status.success(),
        "{name}: the script failed ({status}); the rerun said: {}",
        read("rerun-stderr")
    );
    let stderr = read("stderr");
    Seen {
        code: read("code").trim().parse().ok(),
        stderr: stderr.replace(&keep.join("left").display().to_string(), "$MNT"),
        left: files(&keep.join("left")),
        rerun: allowed.then(|| files(&keep.join("rerun"))),
    }
}

/// The first run failed as it should: exit 1, one error naming a file under the mount and the
/// system's reason, no panic, no temp file left.
fn assert_clear_failure(seen: &Seen, name: &str) {
    // Progress lines may come first; the error is the last line.
    let err = seen.stderr.trim_end().lines().last().unwrap_or_default();
    assert_eq!(seen.code, Some(1), "{name}: {}", seen.stderr);
    assert!(err.starts_with("error: "), "{name}: {}", seen.stderr);
    assert!(
        err.contains("No space left on device") || err.contains("File too large"),
        "{name}: {err}"
    );
    assert!(
        err.contains("mnt/") || err.contains("$MNT"),
        "{name}: {err}"
    );
    assert!(!err.contains("panicked"), "{name}: {err}");
    let temps: Vec<&String> = seen
        .left
        .keys()
        .filter(|k| k.contains(".tmp") || k.contains("tmp-"))
        .collect();
    assert!(temps.is_empty(), "{name}: temp files left: {temps:?}");
}

fn collect_reference(work: &Path) -> PathBuf {
    let reference = work.join("reference");
    let r = reference.display().to_string();
    ok(&[
        "collect",
        "--episodes",
        "6",
        "--seed",
        "4",
        "--jobs",
        "2",
        "--out",
        &r,
    ]);
    reference
}

#[test]
fn collect_on_a_full_disk_stops_clearly_and_resumes_to_the_same_dataset() {
    let work = tmp("collect");
    let reference = collect_reference(&work);
    let want = files(&reference);
    let kb = total_bytes(&reference) / 1024 / 2;
    let seen = run_on_full_disk(
        &work,
        kb,
        &["collect", "--episodes", "6", "--seed", "4", "--jobs", "2"],
        "--out",
        "out",
    );
    assert_clear_failure(&seen, "collect");
    let left_episodes = seen.left.keys().filter(|k| k.ends_with(".parquet")).count();
    assert!(
        left_episodes < want.len(),
        "the disk did not fill: {:?}",
        seen.left.keys()
    );
    if let Some(rerun) = seen.rerun {
        assert_eq!(
            rerun.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>()
        );
        for (k, v) in &want {
            assert!(rerun[k] == *v, "collect: {k} differs after the disk filled");
        }
    }
    let _ = std::fs::remove_dir_all(&work);
}

/// `data export` as CSV, MCAP and LeRobot: a full disk leaves no partial export (the file or
/// folder is written under a temp name and renamed), and the rerun writes what a run on an
/// empty disk writes.
#[test]
fn exports_on_a_full_disk_leave_nothing_half_written() {
    let work = tmp("export");
    let reference = collect_reference(&work);
    let r = reference.display().to_string();
    for (flag, name) in [
        ("--out", "dm.csv"),
        ("--mcap", "dm.mcap"),
        ("--lerobot", "dm-lerobot"),
    ] {
        let full = work.join(format!("full-{name}"));
        let f = full.display().to_string();
        ok(&["data", "export", &r, flag, &f]);
        let want = files(&full);
        // The CSV and MCAP exports are one file, each smaller than the dataset.
        let kb = (total_bytes(&full) / 1024 / 2).max(8);
        let seen = run_on_full_disk(&work, kb, &["data", "export", &r], flag, name);
        assert_clear_failure(&seen, name);
        assert!(
            seen.left.keys().all(|k| !k.starts_with(name)),
            "{name}: a partial export was left: {:?}",
            seen.left.keys()
        );
        if let Some(rerun) = seen.rerun {
            assert!(
                rerun == want,
                "{name}: the rerun differs from a run on an empty disk"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&work);
}

#[test]
fn demo_on_a_full_disk_stops_clearly_and_resumes_to_the_same_dataset() {
    let work = tmp("demo");
    let reference = work.join("reference");
    let args = ["demo", "--count", "2", "--seed", "4", "--jobs", "2"];
    let mut with_out = args.to_vec();
    let r = reference.display().to_string();
    with_out.extend(["--out", &r]);
    ok(&with_out);
    let want = files(&reference);
    let seen = run_on_full_disk(
        &work,
        total_bytes(&reference) / 1024 / 2,
        &args,
        "--out",
        "out",
    );
    assert_clear_failure(&seen, "demo");
    if let Some(rerun) = seen.rerun {
        assert!(rerun == want, "demo: the resumed dataset differs");
    }
    let _ = std::fs::remove_dir_all(&work);
}

/// `learn` on a full disk: a clear error, no half-written bundle or hidden temp folder; once
/// space is freed the rerun writes a complete plan that loads.
#[test]
fn learn_on_a_full_disk_stops_clearly_and_resumes_to_a_complete_plan() {
    let work = tmp("learn");
    let random = work.join("random").display().to_string();
    let demos = work.join("demos").display().to_string();
    ok(&[
        "collect",
        "--episodes",
        "6",
        "--seed",
        "3",
        "--out",
        &random,
    ]);
    ok(&["demo", "--count", "3", "--seed", "4", "--out", &demos]);
    let args = [
        "learn",
        "--random",
        &random,
        "--demos",
        &demos,
        "--epochs",
        "2",
        "--hidden",
        "8",
        "--iterations",
        "10",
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
    let reference = work.join("reference");
    let mut with_out = args.to_vec();
    let r = reference.display().to_string();
    with_out.extend(["--out", &r]);
    ok(&with_out);
    let mut cache = reference.as_os_str().to_owned();
    cache.push(".cache");
    let size = total_bytes(&reference) + total_bytes(Path::new(&cache));
    // The disk fills in different stages: early (the Action Model) and late (the detectors).
    for f in [0.3, 0.8] {
        let kb = (size as f64 * f / 1024.0) as u64;
        let seen = run_on_full_disk(&work, kb, &args, "--out", "plan");
        assert_clear_failure(&seen, &format!("learn, {kb} KiB"));
        assert!(
            !seen.left.contains_key("plan/plan.json"),
            "learn wrote a plan on a full disk: {:?}",
            seen.left.keys()
        );
        if let Some(rerun) = seen.rerun {
            assert!(rerun.contains_key("plan.json"), "{:?}", rerun.keys());
        }
    }
    let _ = std::fs::remove_dir_all(&work);
}
