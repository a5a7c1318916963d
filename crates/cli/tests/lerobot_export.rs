//! `planguard data export DIR --lerobot OUT_DIR` as a user runs it (issue 17, item 5): what it
//! prints, the folder it writes, and the clear, non-zero refusals (a non-empty OUT_DIR, no
//! target, --episode with --lerobot). The layout itself is checked field by field in
//! crates/data/tests/lerobot.rs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use planguard_data::*;

const BIN: &str = env!("CARGO_BIN_EXE_planguard");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-lerobot-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Two random executions of 12 and 7 frames.
fn dataset(dir: &Path) {
    let info = DatasetInfo::new(
        "fetch",
        10.0,
        vec!["x".into(), "y".into()],
        vec!["v".into()],
    );
    let w = DatasetWriter::open_or_create(dir, info.clone()).unwrap();
    for (i, n) in [(0u64, 12usize), (1, 7)] {
        let mut b = EpisodeBuilder::for_info(&info);
        for t in 0..n {
            b.push(&[t as f32, -(t as f32)], &[0.5], (t * 4 / n) as i32)
                .unwrap();
        }
        let meta = EpisodeMeta {
            episode_index: i,
            task: "pick_place".into(),
            ..Default::default()
        };
        w.write_episode(&b.finish(meta, 10.0)).unwrap();
    }
    w.finish().unwrap();
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn exports_and_refuses_clearly() {
    let d = scratch("cli");
    let src = d.join("src");
    dataset(&src);
    let out = d.join("lerobot");
    let (s, o) = (src.to_str().unwrap(), out.to_str().unwrap());

    let r = run(&["data", "export", s, "--lerobot", o]);
    assert!(r.status.success(), "{}", text(&r));
    assert!(
        text(&r).contains("wrote 2 episodes, 19 frames, 1 tasks in 1 data files"),
        "{}",
        text(&r)
    );
    for f in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let before = std::fs::read(out.join("meta/info.json")).unwrap();

    // A second export into the now full folder: refused, naming it, nothing changed.
    let r = run(&["data", "export", s, "--lerobot", o]);
    assert!(!r.status.success());
    assert!(
        text(&r).contains("already exists and is not empty") && text(&r).contains(o),
        "{}",
        text(&r)
    );
    assert_eq!(std::fs::read(out.join("meta/info.json")).unwrap(), before);

    let r = run(&["data", "export", s]);
    assert!(!r.status.success());
    assert!(text(&r).contains("--lerobot"), "{}", text(&r));
    let other = d.join("other");
    let r = run(&[
        "data",
        "export",
        s,
        "--lerobot",
        other.to_str().unwrap(),
        "--episode",
        "1",
    ]);
    assert!(!r.status.success());
    assert!(!other.exists());

    let csv = d.join("x.csv");
    let r = run(&[
        "data",
        "export",
        s,
        "--out",
        csv.to_str().unwrap(),
        "--data-file-mb",
        "5",
    ]);
    assert!(
        !r.status.success() && text(&r).contains("--data-file-mb"),
        "{}",
        text(&r)
    );
    assert!(!csv.exists());

    let r = run(&["data", "export", "--help"]);
    assert!(
        text(&r).contains("--lerobot runs/dm-lerobot"),
        "{}",
        text(&r)
    );
}
