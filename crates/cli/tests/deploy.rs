//! Issue 15, item 6: the cluster files under `deploy/` run a large D_M as shards and join them
//! into the dataset one machine writes. The Slurm array job runs here as its four array tasks
//! (its `#SBATCH` lines are comments to bash), the Kubernetes Indexed Job's command as its four
//! pods (with `JOB_COMPLETION_INDEX` set as the Job controller sets it); both merges must give
//! the one-run dataset byte for byte.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_planguard");

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-deploy-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(mut c: Command, what: &str) {
    let r = c.output().unwrap();
    assert!(
        r.status.success(),
        "{what}: {}{}",
        String::from_utf8_lossy(&r.stdout),
        String::from_utf8_lossy(&r.stderr)
    );
}

fn all_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().to_string_lossy().into_owned();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

fn assert_same_dataset(one_run: &Path, merged: &Path) {
    let (a, b) = (all_files(one_run), all_files(merged));
    let names = |v: &[(String, Vec<u8>)]| v.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "{}", merged.display());
    for (x, y) in a.iter().zip(&b) {
        assert!(x.1 == y.1, "{} differs from the one-run dataset's", x.0);
    }
}

/// The `args:` folded block (`- >-`) of a Job file, as the one line the shell receives.
fn folded_command(yaml: &str) -> String {
    let mut lines = yaml.lines().skip_while(|l| l.trim() != "- >-");
    let marker = lines.next().expect("a `- >-` command block");
    let indent = marker.len() - marker.trim_start().len();
    lines
        .take_while(|l| l.len() - l.trim_start().len() > indent && !l.trim().is_empty())
        .map(str::trim)
        .collect::<Vec<_>>()
        .join(" ")
}

#[test]
fn slurm_array_and_indexed_job_shards_merge_into_the_one_run_dataset() {
    let work = scratch("work");
    let one = work.join("one-run");
    let mut c = Command::new(BIN);
    c.current_dir(&work).args([
        "collect",
        "--scenario",
        "assets/scenarios/random.toml",
        "--task",
        "assets/tasks/pick_place.toml",
        "--episodes",
        "8",
        "--seed",
        "3",
        "--jobs",
        "2",
        "--out",
    ]);
    c.arg(&one);
    ok(c, "one run");

    // Slurm: four array tasks, then the merge job.
    let slurm = root().join("deploy/slurm");
    let out = work.join("slurm/dm");
    for k in 0..4 {
        let mut c = Command::new("bash");
        c.arg(slurm.join("collect.sbatch"))
            .current_dir(&work)
            .env("SLURM_ARRAY_TASK_ID", k.to_string())
            .env("SLURM_ARRAY_TASK_COUNT", "4")
            .env("SLURM_CPUS_PER_TASK", "1")
            .env("EPISODES", "8")
            .env("SEED", "3")
            .env("OUT", &out)
            .env("PLANGUARD", BIN);
        ok(c, &format!("array task {k}"));
    }
    let mut c = Command::new("bash");
    c.arg(slurm.join("merge.sbatch"))
        .current_dir(&work)
        .env("OUT", &out)
        .env("PLANGUARD", BIN);
    ok(c, "merge job");
    assert_same_dataset(&one, &out);

    // Kubernetes: the Indexed Job's command for every index, then the merge Job's.
    let job = std::fs::read_to_string(root().join("deploy/k8s/collect-job.yaml")).unwrap();
    assert!(
        job.contains("completions: 16") && job.contains("N=16"),
        "completions and N agree"
    );
    let out = work.join("k8s/dm");
    let collect = folded_command(&job)
        .replace("N=16", "N=4")
        .replace("EPISODES=10000", "EPISODES=8")
        .replace("SEED=0", "SEED=3")
        .replace("OUT=/data/dm", &format!("OUT={}", out.display()))
        .replace("exec planguard ", &format!("exec {BIN} "));
    for k in 0..4 {
        let mut c = Command::new("sh");
        c.args(["-c", &collect])
            .current_dir(&work)
            .env("JOB_COMPLETION_INDEX", k.to_string());
        ok(c, &format!("pod {k}: {collect}"));
    }
    let merge = std::fs::read_to_string(root().join("deploy/k8s/merge-job.yaml")).unwrap();
    let merge = folded_command(&merge)
        .replace("OUT=/data/dm", &format!("OUT={}", out.display()))
        .replace("planguard ", &format!("{BIN} "));
    let mut c = Command::new("sh");
    c.args(["-c", &merge]).current_dir(&work);
    ok(c, &format!("merge job: {merge}"));
    assert_same_dataset(&one, &out);
    let _ = std::fs::remove_dir_all(&work);
}
