//! ROS 2 logs: MCAP files written by the official Python writers (mcap 1.6 and
//! mcap-ros2-support 0.6, scripts/make_mcap_fixture.py) import as the script computed; bad
//! mappings and files are refused by name; export then import gives the same dataset.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use planguard_data::*;
use serde_json::Value;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/mcap")
        .join(name)
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixture("expected.json")).unwrap()).unwrap()
}

fn import(
    files: &[PathBuf],
    mapping: &McapMapping,
    opts: &McapImport,
    out: &Path,
) -> Result<ImportReport> {
    import_mcap(files, mapping, opts, out)
}

#[test]
fn the_official_writers_file_imports_as_the_script_resampled_it() {
    let exp = expected();
    let mapping = McapMapping::read(&fixture("robot.toml")).unwrap();
    let out = tmp("mcap-fixture").join("ds");
    let opts = McapImport {
        kind: EpisodeKind::Random,
        ..McapImport::new(exp["fps"].as_f64().unwrap())
    };
    let rep = import(&[fixture("robot.mcap")], &mapping, &opts, &out).unwrap();
    let ds = Dataset::open(&out).unwrap();
    let names: Vec<&str> = exp["state_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(ds.info().state_names, names);
    let ep = ds.read_episode(rep.episodes[0]).unwrap();
    let rows = exp["states"].as_array().unwrap();
    assert_eq!(ep.len(), rows.len());
    assert!(ep.len() >= 19, "2 s at 10 Hz");
    for (t, row) in rows.iter().enumerate() {
        for (j, v) in row.as_array().unwrap().iter().enumerate() {
            let want = v.as_f64().unwrap() as f32;
            let got = ep.state(t)[j];
            assert!(
                (got - want).abs() <= 1e-6 * want.abs().max(1.0),
                "frame {t} {}: {got} vs {want}",
                names[j]
            );
        }
        assert!((ep.timestamps[t] - t as f32 / 10.0).abs() < 1e-6);
    }
    let labels: Vec<i32> = exp["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| match l.as_str().unwrap() {
            "" => UNLABELLED,
            n => ds.info().label_index(n).unwrap() as i32,
        })
        .collect();
    assert_eq!(ep.labels, labels);
    assert!(
        labels.contains(&UNLABELLED) && labels.contains(&1),
        "the fixture has both"
    );
    assert_eq!(
        ep.meta.extra["source"],
        fixture("robot.mcap").display().to_string()
    );
    assert!(validate(&out).is_valid());
}

#[test]
fn demos_keep_the_labels_as_hidden_truth() {
    let mapping = McapMapping::read(&fixture("robot.toml")).unwrap();
    let out = tmp("mcap-demo").join("ds");
    let opts = McapImport {
        verdict: Some(DemoVerdict::Success),
        ..McapImport::new(10.0)
    };
    import(&[fixture("robot.mcap")], &mapping, &opts, &out).unwrap();
    let ep = Dataset::open(&out).unwrap().read_episode(0).unwrap();
    assert!(ep.labels.iter().all(|&l| l == UNLABELLED));
    assert!(ep.truth_labels.unwrap().contains(&1));
    assert_eq!(ep.meta.verdict, Some(DemoVerdict::Success));
}

fn err_of(mapping_text: &str, file: &Path, name: &str) -> String {
    let dir = tmp(name);
    let map_path = dir.join("map.toml");
    std::fs::write(&map_path, mapping_text).unwrap();
    let out = dir.join("ds");
    let e = McapMapping::read(&map_path)
        .and_then(|m| import(&[file.to_path_buf()], &m, &McapImport::new(10.0), &out))
        .unwrap_err()
        .to_string();
    assert!(!out.exists(), "{name}: a failed import must write nothing");
    e
}

#[test]
fn bad_mappings_are_refused_naming_the_file_and_key() {
    let robot = fixture("robot.mcap");
    let e = err_of(
        "state = [{ name = \"a\", topic = \"/nope\" }]",
        &robot,
        "mcap-topic",
    );
    assert!(
        e.contains("robot.mcap") && e.contains("/nope") && e.contains("/joint_states"),
        "{e}"
    );
    let e = err_of(
        "state = [{ name = \"a\", topic = \"/joint_states\", joint = \"wrist\" }]",
        &robot,
        "mcap-joint",
    );
    assert!(
        e.contains("state[0] (\"a\")")
            && e.contains("\"wrist\"")
            && e.contains("elbow, gripper, shoulder"),
        "{e}"
    );
    let e = err_of(
        "state = [{ name = \"a\", topic = \"/odom\", field = \"pose.roll\" }]",
        &robot,
        "mcap-field",
    );
    assert!(
        e.contains("map.toml")
            && e.contains("state[0]")
            && e.contains("pose.roll")
            && e.contains("pose.yaw"),
        "{e}"
    );
    let e = err_of(
        "state = [{ name = \"a\", topic = \"/tf\", parent = \"map\", child = \"hand\", field = \"x\" }]",
        &robot,
        "mcap-tf",
    );
    assert!(
        e.contains("map -> hand") && e.contains("map -> odom"),
        "{e}"
    );
    let e = err_of(
        "state = [{ name = \"a\", topik = \"/odom\" }]",
        &robot,
        "mcap-key",
    );
    assert!(e.contains("map.toml") && e.contains("topik"), "{e}");
    let e = err_of(
        "state = [{ name = \"a\", topic = \"/odom\", field = \"pose.x\" }]\n[label]\ntopic = \"/odom\"",
        &robot,
        "mcap-label",
    );
    assert!(
        e.contains("[label]") && e.contains("std_msgs/msg/String"),
        "{e}"
    );
}

#[test]
fn files_planguard_cannot_read_are_refused_by_name() {
    let map = "state = [{ name = \"a\", topic = \"/joint_states\", joint = \"shoulder\" }]";
    let dir = tmp("mcap-notmcap");
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "timestamp,x\n0,1\n").unwrap();
    let e = err_of(map, &text, "mcap-notmcap-run");
    assert!(
        e.contains("notes.mcap") && e.contains("not an MCAP file"),
        "{e}"
    );
    let e = err_of(map, &fixture("json_encoding.mcap"), "mcap-json");
    assert!(
        e.contains("json_encoding.mcap") && e.contains("\"json\"") && e.contains("cdr"),
        "{e}"
    );
    let e = err_of(map, &fixture("lz4.mcap"), "mcap-lz4");
    assert!(
        e.contains("lz4.mcap") && e.contains("lz4") && e.contains("zstd"),
        "{e}"
    );
    let bytes = std::fs::read(fixture("robot.mcap")).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = err_of(map, &cut, "mcap-cut");
    assert!(e.contains("cut.mcap"), "{e}");
}

/// A mapping that reads every state and command of an export back by name.
fn mapping_for(info: &DatasetInfo) -> McapMapping {
    let entries = |names: &[String], topic: &str| {
        names
            .iter()
            .map(|n| format!("{{ name = {n:?}, topic = {topic:?} }}"))
            .collect::<Vec<_>>()
            .join(",\n")
    };
    let text = format!(
        "state = [{}]\ncommand = [{}]\n[label]\ntopic = \"/planguard/action_label\"\n[episode]\ntopic = \"/planguard/episode\"\n",
        entries(&info.state_names, "/planguard/state"),
        entries(&info.command_names, "/planguard/command")
    );
    McapMapping::parse(&text, Path::new("<test mapping>")).unwrap()
}

#[test]
fn export_then_import_gives_the_same_episodes() {
    for truth in [false, true] {
        let dir = tmp(&format!("mcap-roundtrip-{truth}"));
        let src = dir.join("src");
        write_dataset(&src, 3, 17, truth);
        let ds = Dataset::open(&src).unwrap();
        let file = dir.join("out.mcap");
        let rep = export_mcap(&ds, &file).unwrap();
        assert_eq!((rep.episodes, rep.frames), (3, 51));
        let again = dir.join("again.mcap");
        export_mcap(&ds, &again).unwrap();
        assert_eq!(
            std::fs::read(&file).unwrap(),
            std::fs::read(&again).unwrap(),
            "same bytes"
        );
        let opts = McapImport {
            robot: "fetch".into(),
            kind: if truth {
                EpisodeKind::Demo
            } else {
                EpisodeKind::Random
            },
            ..McapImport::new(10.0)
        };
        let back = dir.join("back");
        import(&[file], &mapping_for(ds.info()), &opts, &back).unwrap();
        let back = Dataset::open(&back).unwrap();
        assert_eq!(back.len(), 3);
        for m in ds.episodes() {
            let a = ds.read_episode(m.episode_index).unwrap();
            let b = back.read_episode(m.episode_index).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.states), bits(&b.states), "states bit for bit");
            assert_eq!(bits(&a.commands), bits(&b.commands));
            assert_eq!(a.labels, b.labels);
            assert_eq!(a.truth_labels, b.truth_labels);
            assert_eq!(a.timestamps, b.timestamps);
            assert_eq!(a.meta.outcomes, b.meta.outcomes);
            assert_eq!(
                (a.meta.seed, &a.meta.scenario_draw),
                (b.meta.seed, &b.meta.scenario_draw)
            );
            assert_eq!(
                (&a.meta.task, a.meta.verdict),
                (&b.meta.task, b.meta.verdict)
            );
        }
        let tmp_left = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .contains(".tmp.")
            })
            .count();
        assert_eq!(tmp_left, 0, "the export renames its temp file into place");
    }
}
