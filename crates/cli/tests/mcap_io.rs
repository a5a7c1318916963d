//! `planguard data import --mcap` and `data export --mcap` as a user runs them (issue 17,
//! item 3): the official writer's fixture imports, planguard's own executions go out and come
//! back bit for bit through the built-in mapping (from a folder without assets/), and bad input
//! exits non-zero naming the file, writing nothing. The format itself is checked in
//! crates/data/tests/mcap.rs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_planguard");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-mcap-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/tests/fixtures/mcap")
        .join(name)
        .display()
        .to_string()
}

fn run_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(BIN)
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn the_official_writers_file_imports_and_bad_input_is_refused() {
    let d = scratch("fixture");
    let (mcap, map) = (fixture("robot.mcap"), fixture("robot.toml"));
    let o = run_in(
        &d,
        &[
            "data",
            "import",
            "--mcap",
            &mcap,
            "--mapping",
            &map,
            "--fps",
            "10",
            "--kind",
            "random",
            "--out",
            "ds",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("imported 1 episodes (20 frames)"),
        "{}",
        text(&o)
    );
    let o = run_in(&d, &["data", "info", "ds"]);
    assert!(text(&o).contains("state 14 values"), "{}", text(&o));

    let o = run_in(
        &d,
        &[
            "data",
            "import",
            "--mcap",
            &mcap,
            "--mapping",
            &map,
            "--out",
            "x",
        ],
    );
    assert!(
        !o.status.success() && text(&o).contains("--fps"),
        "{}",
        text(&o)
    );
    let o = run_in(
        &d,
        &[
            "data", "import", "--mcap", &mcap, "--fps", "10", "--out", "x",
        ],
    );
    assert!(
        !o.status.success() && text(&o).contains("--mapping"),
        "{}",
        text(&o)
    );
    std::fs::write(
        d.join("bad.toml"),
        "state = [{ name = \"a\", topic = \"/gone\" }]\n",
    )
    .unwrap();
    let o = run_in(
        &d,
        &[
            "data",
            "import",
            "--mcap",
            &mcap,
            "--mapping",
            "bad.toml",
            "--fps",
            "10",
            "--out",
            "x",
        ],
    );
    assert!(
        !o.status.success() && text(&o).contains("/gone") && text(&o).contains("robot.mcap"),
        "{}",
        text(&o)
    );
    let o = run_in(
        &d,
        &[
            "data",
            "import",
            "--mcap",
            &map,
            "--mapping",
            &map,
            "--fps",
            "10",
            "--out",
            "x",
        ],
    );
    assert!(
        !o.status.success() && text(&o).contains("not an MCAP file"),
        "{}",
        text(&o)
    );
    assert!(!d.join("x").exists(), "a refused import writes nothing");
}

#[test]
fn planguard_executions_go_out_and_come_back_through_the_built_in_mapping() {
    let d = scratch("roundtrip");
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    let (s, t) = (
        assets.join("scenarios/random.toml"),
        assets.join("tasks/pick_place.toml"),
    );
    let o = run_in(
        &d,
        &[
            "collect",
            "--scenario",
            s.to_str().unwrap(),
            "--task",
            t.to_str().unwrap(),
            "--episodes",
            "2",
            "--seed",
            "0",
            "--out",
            "dm",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = run_in(&d, &["data", "export", "dm", "--mcap", "dm.mcap"]);
    assert!(
        o.status.success() && text(&o).contains("/planguard/odom"),
        "{}",
        text(&o)
    );
    let o = run_in(
        &d,
        &[
            "data",
            "export",
            "dm",
            "--mcap",
            "dm.mcap",
            "--episode",
            "0",
        ],
    );
    assert!(!o.status.success(), "--episode is CSV only: {}", text(&o));
    // No assets/ folder here: the mapping is the built-in copy.
    assert!(!d.join("assets").exists());
    let o = run_in(
        &d,
        &[
            "data",
            "import",
            "--mcap",
            "dm.mcap",
            "--mapping",
            "assets/mcap/planguard.toml",
            "--fps",
            "50",
            "--kind",
            "random",
            "--robot",
            "fetch",
            "--out",
            "back",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    for ds in ["dm", "back"] {
        let o = run_in(&d, &["data", "export", ds, "--out", &format!("{ds}.csv")]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let (a, b) = (
        std::fs::read(d.join("dm.csv")).unwrap(),
        std::fs::read(d.join("back.csv")).unwrap(),
    );
    assert!(
        a.len() > 1000 && a == b,
        "states, commands, labels and stages come back bit for bit"
    );
}
