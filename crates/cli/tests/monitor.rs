//! `planguard monitor` (issue 17, item 2): JSON lines, CSV and a Unix socket give the verdicts
//! the library's StreamMonitor gives for the same rows; bad input names its line.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;

use candle_core::DType;
use planguard_nn::{init_params, DetectModel, DetectModelConfig, Detector, Normalizer, Rng};
use planguard_plan::PlanProvenance;
use planguard_plan::{Controllers, FailureAwarePlan, StreamMonitor, StreamSettings};
use planguard_sim::{ActionKind, FeatureLayout, Scenario, SkillParams, Task, WorldConfig};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pg-monitor-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A plan of the pick-and-place task with random-weight Detectors (window 6) for every kind.
fn tiny_plan(dir: &Path) -> FailureAwarePlan {
    let op = WorldConfig::default().object_perception;
    let dim = FeatureLayout::new(op).len();
    let s = Scenario::load(root().join("assets/scenarios/ser.toml")).unwrap();
    let task = Task::load_for(root().join("assets/tasks/pick_place.toml"), &s).unwrap();
    let dets = ActionKind::ALL
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let cfg = DetectModelConfig {
                input_dim: dim,
                window_len: 6,
                d_model: 8,
                heads: 2,
                layers: 1,
                ff_dim: 16,
                num_classes: 2,
            };
            let m = DetectModel::new(cfg, DType::F32).unwrap();
            let p = init_params(&m.specs(), DType::F32, &mut Rng::new(i as u64)).unwrap();
            (
                *k,
                Detector::new(k.label(), m, p, Normalizer::identity(dim), 0.5).unwrap(),
            )
        })
        .collect();
    let plan = FailureAwarePlan::new(
        task,
        dets,
        Controllers::Scripted(SkillParams::default()),
        op,
        PlanProvenance {
            tool_version: "test".into(),
            ..Default::default()
        },
    )
    .unwrap();
    plan.save(dir).unwrap();
    plan
}

/// Two actions of random rows: (name, rows).
fn actions(width: usize) -> Vec<(&'static str, Vec<Vec<f64>>)> {
    let mut rng = Rng::new(5);
    let mut rows = |n: usize| -> Vec<Vec<f64>> {
        (0..n)
            .map(|_| (0..width).map(|_| rng.normal()).collect())
            .collect()
    };
    vec![("move", rows(30)), ("pick", rows(17))]
}

fn jsonl(actions: &[(&str, Vec<Vec<f64>>)]) -> String {
    let mut s = String::new();
    for (name, rows) in actions {
        s += &format!("{{\"start\": \"{name}\"}}\n");
        for r in rows {
            s += &format!("{}\n", serde_json::json!({ "state": r }));
        }
        s += &format!("{{\"end\": \"{name}\"}}\n");
    }
    s
}

fn monitor(args: &[&str], stdin: &str) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_planguard"))
        .arg("monitor")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    c.stdin.take().unwrap().write_all(stdin.as_bytes()).unwrap();
    c.wait_with_output().unwrap()
}

fn verdicts(stdout: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn jsonl_csv_and_a_socket_give_the_librarys_verdicts() {
    let dir = scratch("formats");
    let plan = Arc::new(tiny_plan(&dir.join("plan")));
    let mut lib = StreamMonitor::new(plan.clone(), StreamSettings::default()).unwrap();
    let names = lib.input_names();
    let acts = actions(names.len());
    let mut want = Vec::new();
    for (name, rows) in &acts {
        lib.start(name).unwrap();
        for r in rows {
            lib.push(r).unwrap();
        }
        want.push(lib.end().unwrap());
    }
    let p = dir.join("plan");
    let p = p.to_str().unwrap();

    let out = monitor(&["--plan", p], &jsonl(&acts));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got = verdicts(&out.stdout);
    assert_eq!(got.len(), 2);
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g["event"], "verdict");
        assert_eq!(g["action"], w.action.as_str());
        assert_eq!(g["success"], w.success);
        assert_eq!(g["probability"].as_f64().unwrap(), w.probability);
        assert_eq!(g["rows"].as_u64().unwrap() as usize, w.rows);
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("2 actions") && stderr.contains("47 rows"),
        "{stderr}"
    );

    // CSV: columns in another order, an extra column, rows outside any action.
    let mut csv = format!(
        "t,action,{}\n",
        names.iter().rev().cloned().collect::<Vec<_>>().join(",")
    );
    csv += &format!("0,,{}\n", vec!["0"; names.len()].join(","));
    for (name, rows) in &acts {
        for r in rows {
            let vals: Vec<String> = r.iter().rev().map(|v| format!("{v:?}")).collect();
            csv += &format!("0,{name},{}\n", vals.join(","));
        }
    }
    std::fs::write(dir.join("log.csv"), csv).unwrap();
    let log = dir.join("log.csv");
    let out = monitor(&["--plan", p, "--input", log.to_str().unwrap()], "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(verdicts(&out.stdout), got);

    // A socket session: the same verdicts, and a bad line answered without ending it.
    let sock = dir.join("m.sock");
    let mut server = Command::new(env!("CARGO_BIN_EXE_planguard"))
        .args(["monitor", "--plan", p, "--socket", sock.to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut ready = String::new();
    BufReader::new(server.stderr.take().unwrap())
        .read_line(&mut ready)
        .unwrap();
    assert!(ready.contains("listening"), "{ready}");
    let mut conn = std::os::unix::net::UnixStream::connect(&sock).unwrap();
    let text = format!("{{\"stat\": 1}}\n{}", jsonl(&acts));
    conn.write_all(text.as_bytes()).unwrap();
    conn.shutdown(std::net::Shutdown::Write).unwrap();
    let lines: Vec<serde_json::Value> = BufReader::new(conn)
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect();
    server.kill().unwrap();
    let _ = server.wait();
    assert_eq!(lines[0]["event"], "error", "{lines:?}");
    assert_eq!(lines[0]["line"], 1);
    assert!(lines[0]["message"]
        .as_str()
        .unwrap()
        .contains("unknown key `stat`"));
    assert_eq!(lines[1..], got[..]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_names_its_line_and_fails() {
    let dir = scratch("bad");
    let plan = tiny_plan(&dir.join("plan"));
    let width = plan.manifest().features.len();
    let p = dir.join("plan");
    let p = p.to_str().unwrap();
    let row = serde_json::json!({ "state": vec![0.0; width] }).to_string();
    for (input, why) in [
        (
            format!("{{\"start\": \"move\"}}\n{row}\n{{\"state\": [1]}}\n"),
            "line 3",
        ),
        (
            format!("{{\"start\": \"move\"}}\n{row}\n"),
            "while `move` was running",
        ),
        (format!("{row}\n"), "no action is running"),
        (
            "{\"start\": \"fly\"}\n".to_string(),
            "`fly` is neither an action",
        ),
        (
            format!("{{\"start\": \"move\"}}\n{row}\n{{\"end\": \"pick\"}}\n"),
            "`move` is running",
        ),
    ] {
        let out = monitor(&["--plan", p], &input);
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{input}");
        assert!(e.contains("stdin") && e.contains(why), "{why}: {e}");
    }
    let out = monitor(&["--plan", p, "--window", "2"], "");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--window needs --monitor online"));
    let out = monitor(&["--plan", p, "--input", "missing.jsonl"], "");
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot open missing.jsonl"));
    let _ = std::fs::remove_dir_all(&dir);
}
