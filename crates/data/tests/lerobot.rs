//! The LeRobot v3.0 export, checked field by field against the layout LeRobot 0.4.4 writes
//! (the reference: a dataset recorded with `LeRobotDataset.create` + `save_episode`, see
//! docs/dataset.md "LeRobot export"), and its values against the source dataset.

mod common;

use std::path::Path;
use std::sync::Arc;

use arrow_array::{
    Array, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray, RecordBatch,
    StringArray,
};
use arrow_schema::{DataType, Field};
use common::*;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use planguard_data::*;
use serde_json::{json, Value};

/// Episodes 0, 2 and 5 (a gap, as an interrupted collection leaves), of 17, 23 and 31 frames,
/// with hidden truth labels; episode 5 has another task.
fn source(dir: &Path) -> Dataset {
    let w = DatasetWriter::open_or_create(dir, info(true)).unwrap();
    for (i, n) in [(0u64, 17usize), (2, 23), (5, 31)] {
        let mut ep = episode(i, n, true);
        if i == 5 {
            ep.meta.task = "stack two cubes".into();
        }
        w.write_episode(&ep).unwrap();
    }
    w.finish().unwrap();
    Dataset::open(dir).unwrap()
}

/// A whole Parquet file as one batch, and its Arrow schema metadata.
fn read(path: &Path) -> (RecordBatch, std::collections::HashMap<String, String>) {
    let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let b = ParquetRecordBatchReaderBuilder::try_new(f)
        .unwrap()
        .with_batch_size(1 << 22);
    let meta = b
        .schema()
        .metadata()
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let mut batches: Vec<RecordBatch> = b.build().unwrap().map(|r| r.unwrap()).collect();
    assert_eq!(batches.len(), 1, "{}", path.display());
    (batches.remove(0), meta)
}

fn ints(b: &RecordBatch, name: &str) -> Vec<i64> {
    let c = b
        .column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"));
    c.as_any()
        .downcast_ref::<Int64Array>()
        .unwrap_or_else(|| panic!("{name} is {:?}, not int64", c.data_type()))
        .values()
        .to_vec()
}

fn floats_of_list(b: &RecordBatch, name: &str) -> Vec<f32> {
    let c = b.column_by_name(name).unwrap();
    let l = c.as_any().downcast_ref::<FixedSizeListArray>().unwrap();
    l.values()
        .as_any()
        .downcast_ref::<Float32Array>()
        .unwrap()
        .values()
        .to_vec()
}

fn list_of_f64(b: &RecordBatch, name: &str, row: usize) -> Vec<f64> {
    let c = b
        .column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"));
    let l = c.as_any().downcast_ref::<ListArray>().unwrap();
    let v = l.value(row);
    v.as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .values()
        .to_vec()
}

fn fsl(item: DataType, n: i32) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("element", item, true)), n)
}

fn list(item: DataType) -> DataType {
    DataType::List(Arc::new(Field::new("element", item, true)))
}

const FEATURES: [&str; 10] = [
    "observation.state",
    "action",
    "planguard.action_label",
    "planguard.stage",
    "planguard.truth.action_label",
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];

#[test]
fn info_json_has_lerobots_keys_and_features() {
    let dir = tmp("lerobot-info");
    let ds = source(&dir.join("src"));
    let out = dir.join("out");
    let rep = export_lerobot(&ds, &out, &LeRobotOptions::default()).unwrap();
    assert_eq!((rep.episodes, rep.frames, rep.tasks), (3, 71, 2));
    assert_eq!(rep.data_files, ["data/chunk-000/file-000.parquet"]);
    assert_eq!(rep.off_grid_frames, 0);

    let text = std::fs::read_to_string(out.join("meta/info.json")).unwrap();
    let info: Value = serde_json::from_str(&text).unwrap();
    // Keys in the order LeRobot's create_empty_dataset_info writes them.
    let keys = [
        "codebase_version",
        "robot_type",
        "total_episodes",
        "total_frames",
        "total_tasks",
        "chunks_size",
        "data_files_size_in_mb",
        "video_files_size_in_mb",
        "fps",
        "splits",
        "data_path",
        "video_path",
        "features",
    ];
    assert_eq!(info.as_object().unwrap().len(), keys.len());
    let pos: Vec<usize> = keys
        .iter()
        .map(|k| text.find(&format!("\n    \"{k}\":")).unwrap())
        .collect();
    assert!(pos.windows(2).all(|w| w[0] < w[1]), "key order {pos:?}");
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["robot_type"], "fetch");
    assert_eq!(info["total_episodes"], 3);
    assert_eq!(info["total_frames"], 71);
    assert_eq!(info["total_tasks"], 2);
    assert_eq!(info["chunks_size"], 1000);
    assert_eq!(info["data_files_size_in_mb"], 100);
    assert_eq!(info["video_files_size_in_mb"], 200);
    assert!(
        info["fps"].is_u64() && info["fps"] == 10,
        "fps must be an integer"
    );
    assert_eq!(info["splits"], json!({"train": "0:3"}));
    assert_eq!(
        info["data_path"],
        "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    );
    assert!(info["video_path"].is_null());
    assert!(text.starts_with("{\n    \"codebase_version\": \"v3.0\",\n"));

    let f = info["features"].as_object().unwrap();
    let order: Vec<usize> = FEATURES
        .iter()
        .map(|k| text.find(&format!("\"{k}\": {{")).unwrap())
        .collect();
    assert!(order.windows(2).all(|w| w[0] < w[1]), "feature order");
    assert_eq!(f.len(), FEATURES.len());
    let want = |name: &str, dtype: &str, shape: usize, names: Value| {
        assert_eq!(
            f[name],
            json!({"dtype": dtype, "shape": [shape], "names": names}),
            "{name}"
        );
    };
    want(
        "observation.state",
        "float32",
        3,
        json!(["base_x", "base_y", "grip"]),
    );
    want("action", "float32", 2, json!(["cmd_v", "cmd_w"]));
    for n in [
        "planguard.action_label",
        "planguard.stage",
        "planguard.truth.action_label",
    ] {
        want(n, "int64", 1, Value::Null);
    }
    want("timestamp", "float32", 1, Value::Null);
    for n in ["frame_index", "episode_index", "index", "task_index"] {
        want(n, "int64", 1, Value::Null);
    }
    let side: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/planguard.json")).unwrap())
            .unwrap();
    assert_eq!(side["action_labels"], json!(DEFAULT_ACTION_LABELS));
    assert_eq!(side["source_fingerprint"], ds.fingerprint().unwrap());
}

#[test]
fn parquet_schemas_rows_indices_and_values() {
    let dir = tmp("lerobot-tables");
    let ds = source(&dir.join("src"));
    let out = dir.join("out");
    export_lerobot(&ds, &out, &LeRobotOptions::default()).unwrap();

    // Data: LeRobot's column order and types.
    let (data, meta) = read(&out.join("data/chunk-000/file-000.parquet"));
    let types: Vec<(String, DataType, bool)> = data
        .schema()
        .fields()
        .iter()
        .map(|f| (f.name().clone(), f.data_type().clone(), f.is_nullable()))
        .collect();
    let want: Vec<(String, DataType, bool)> = [
        ("observation.state", fsl(DataType::Float32, 3)),
        ("action", fsl(DataType::Float32, 2)),
        ("planguard.action_label", DataType::Int64),
        ("planguard.stage", DataType::Int64),
        ("planguard.truth.action_label", DataType::Int64),
        ("timestamp", DataType::Float32),
        ("frame_index", DataType::Int64),
        ("episode_index", DataType::Int64),
        ("index", DataType::Int64),
        ("task_index", DataType::Int64),
    ]
    .into_iter()
    .map(|(n, t)| (n.to_string(), t, true))
    .collect();
    assert_eq!(types, want);
    let hf: Value = serde_json::from_str(&meta["huggingface"]).unwrap();
    assert_eq!(
        hf["info"]["features"]["observation.state"],
        json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": 3, "_type": "List"})
    );
    assert_eq!(data.num_rows(), 71);
    assert_eq!(ints(&data, "index"), (0..71).collect::<Vec<i64>>());

    // Values: the source's, episode after episode, renumbered 0, 1, 2.
    let (mut at, states, cmds) = (
        0usize,
        floats_of_list(&data, "observation.state"),
        floats_of_list(&data, "action"),
    );
    let (ep_idx, frame, label, truth, task) = (
        ints(&data, "episode_index"),
        ints(&data, "frame_index"),
        ints(&data, "planguard.action_label"),
        ints(&data, "planguard.truth.action_label"),
        ints(&data, "task_index"),
    );
    let ts = data
        .column_by_name("timestamp")
        .unwrap()
        .as_any()
        .downcast_ref::<Float32Array>()
        .unwrap()
        .values()
        .to_vec();
    for (k, m) in ds.episodes().iter().enumerate() {
        let src = ds.read_episode(m.episode_index).unwrap();
        let n = src.len();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&states[at * 3..(at + n) * 3]), bits(&src.states));
        assert_eq!(bits(&cmds[at * 2..(at + n) * 2]), bits(&src.commands));
        assert_eq!(bits(&ts[at..at + n]), bits(&src.timestamps));
        assert!(ep_idx[at..at + n].iter().all(|&e| e == k as i64));
        assert_eq!(frame[at..at + n], (0..n as i64).collect::<Vec<_>>()[..]);
        let src_labels: Vec<i64> = src.labels.iter().map(|&l| l as i64).collect();
        assert_eq!(label[at..at + n], src_labels[..]);
        let src_truth: Vec<i64> = src
            .truth_labels
            .unwrap()
            .iter()
            .map(|&l| l as i64)
            .collect();
        assert_eq!(truth[at..at + n], src_truth[..]);
        assert!(task[at..at + n]
            .iter()
            .all(|&t| t == if k == 2 { 1 } else { 0 }));
        at += n;
    }

    // Episodes: LeRobot's columns first, in its recorder's order, then planguard's.
    let (eps, _) = read(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    let names: Vec<String> = eps
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    let mut want: Vec<String> = [
        "episode_index",
        "tasks",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let stats = [
        "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99",
    ];
    for f in FEATURES {
        want.extend(stats.iter().map(|s| format!("stats/{f}/{s}")));
    }
    want.push("meta/episodes/chunk_index".into());
    want.push("meta/episodes/file_index".into());
    assert_eq!(names[..want.len()], want[..]);
    assert!(names[want.len()..]
        .iter()
        .all(|n| n.starts_with("planguard.")));
    let ty = |n: &str| eps.schema().field_with_name(n).unwrap().data_type().clone();
    assert_eq!(ty("tasks"), list(DataType::Utf8));
    assert_eq!(ty("stats/observation.state/min"), list(DataType::Float64));
    assert_eq!(ty("stats/frame_index/min"), list(DataType::Int64));
    assert_eq!(ty("stats/frame_index/mean"), list(DataType::Float64));
    assert_eq!(ty("stats/timestamp/max"), list(DataType::Float64));
    assert_eq!(ty("stats/action/count"), list(DataType::Int64));
    for n in &want {
        if !n.starts_with("stats/") && n != "tasks" {
            assert_eq!(ty(n), DataType::Int64, "{n}");
        }
    }
    assert_eq!(eps.num_rows(), 3);
    assert_eq!(ints(&eps, "episode_index"), [0, 1, 2]);
    assert_eq!(ints(&eps, "length"), [17, 23, 31]);
    assert_eq!(ints(&eps, "dataset_from_index"), [0, 17, 40]);
    assert_eq!(ints(&eps, "dataset_to_index"), [17, 40, 71]);
    assert_eq!(ints(&eps, "planguard.episode_index"), [0, 2, 5]);
    let tasks = eps.column_by_name("tasks").unwrap();
    let tasks = tasks.as_any().downcast_ref::<ListArray>().unwrap();
    let task_of = |r: usize| {
        let v = tasks.value(r);
        v.as_any()
            .downcast_ref::<StringArray>()
            .unwrap()
            .value(0)
            .to_string()
    };
    assert_eq!(
        [task_of(0), task_of(1), task_of(2)],
        ["pick_place", "pick_place", "stack two cubes"]
    );
    let verdicts = eps.column_by_name("planguard.verdict").unwrap();
    let verdicts = verdicts.as_any().downcast_ref::<StringArray>().unwrap();
    assert_eq!(
        (verdicts.value(0), verdicts.value(1)),
        ("success", "success"),
        "episodes 0 and 2 of the fixture are successes"
    );
    assert_eq!(verdicts.value(2), "failure");

    // Tasks: task_index and the strings as the pandas index.
    let (tasks, meta) = read(&out.join("meta/tasks.parquet"));
    let f: Vec<(String, DataType)> = tasks
        .schema()
        .fields()
        .iter()
        .map(|f| (f.name().clone(), f.data_type().clone()))
        .collect();
    assert_eq!(
        f,
        [
            ("task_index".to_string(), DataType::Int64),
            ("__index_level_0__".to_string(), DataType::Utf8)
        ]
    );
    assert_eq!(ints(&tasks, "task_index"), [0, 1]);
    let pandas: Value = serde_json::from_str(&meta["pandas"]).unwrap();
    assert_eq!(pandas["index_columns"], json!(["__index_level_0__"]));
}

#[test]
fn stats_match_a_recomputation_from_the_source() {
    let dir = tmp("lerobot-stats");
    let ds = source(&dir.join("src"));
    let out = dir.join("out");
    export_lerobot(&ds, &out, &LeRobotOptions::default()).unwrap();
    let stats: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/stats.json")).unwrap())
            .unwrap();
    let names: Vec<&String> = stats.as_object().unwrap().keys().collect();
    assert_eq!(names.len(), FEATURES.len());
    let state = &stats["observation.state"];
    let keys = [
        "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99",
    ];
    assert_eq!(state.as_object().unwrap().len(), keys.len());
    for k in keys {
        let n = if k == "count" { 1 } else { 3 };
        assert_eq!(state[k].as_array().unwrap().len(), n, "{k}");
    }
    let eps = ds.read_all().unwrap();
    let all: Vec<f64> = eps
        .iter()
        .flat_map(|e| e.states.iter().map(|&x| f64::from(x)))
        .collect();
    let n = all.len() / 3;
    assert_eq!(state["count"], json!([n]));
    let (eps_table, _) = read(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    for d in 0..3 {
        let col: Vec<f64> = (0..n).map(|t| all[t * 3 + d]).collect();
        let mean = col.iter().sum::<f64>() / n as f64;
        let std = (col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        let min = col.iter().copied().fold(f64::INFINITY, f64::min);
        let max = col.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let close = |got: &Value, want: f64| {
            let g = got.as_f64().unwrap();
            assert!(
                (g - want).abs() <= 1e-12 * want.abs().max(1e-300) + 1e-18,
                "entry {d}: {g} vs {want}"
            );
        };
        close(&state["mean"][d], mean);
        close(&state["std"][d], std);
        assert_eq!(state["min"][d].as_f64().unwrap(), min);
        assert_eq!(state["max"][d].as_f64().unwrap(), max);
        for k in ["q01", "q10", "q50", "q90", "q99"] {
            let q = state[k][d].as_f64().unwrap();
            assert!(
                q >= min - 1e-9 && q <= max + 1e-9,
                "{k} {q} outside [{min}, {max}]"
            );
        }
        // The first episode's own statistics, in meta/episodes.
        let e0: Vec<f64> = eps[0]
            .states
            .iter()
            .skip(d)
            .step_by(3)
            .map(|&x| f64::from(x))
            .collect();
        let m0 = e0.iter().sum::<f64>() / e0.len() as f64;
        let got = list_of_f64(&eps_table, "stats/observation.state/mean", 0)[d];
        assert!((got - m0).abs() <= 1e-12 * m0.abs().max(1e-300) + 1e-18);
    }
    // Integer features: integer bounds, float means.
    assert_eq!(stats["index"]["min"], json!([0]));
    assert_eq!(stats["index"]["max"], json!([70]));
    assert_eq!(stats["episode_index"]["max"], json!([2]));
    assert!((stats["index"]["mean"][0].as_f64().unwrap() - 35.0).abs() < 1e-12);
}

#[test]
fn data_files_roll_over_by_size_and_chunk() {
    let dir = tmp("lerobot-roll");
    let src = dir.join("src");
    // 72 bytes a frame in memory (5 float32 entries, 6 int64, a float32 timestamp): an
    // episode of 5000 frames is 360 000 bytes, so a 1 MB file holds two and nine episodes
    // make five files, two per chunk.
    write_dataset(&src, 9, 5000, false);
    let ds = Dataset::open(&src).unwrap();
    let out = dir.join("out");
    let opts = LeRobotOptions {
        data_files_size_in_mb: 1,
        chunks_size: 2,
    };
    let rep = export_lerobot(&ds, &out, &opts).unwrap();
    assert_eq!(
        rep.data_files,
        [
            "data/chunk-000/file-000.parquet",
            "data/chunk-000/file-001.parquet",
            "data/chunk-001/file-000.parquet",
            "data/chunk-001/file-001.parquet",
            "data/chunk-002/file-000.parquet",
        ]
    );
    let (eps, _) = read(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    let (chunk, file) = (
        ints(&eps, "data/chunk_index"),
        ints(&eps, "data/file_index"),
    );
    let from = ints(&eps, "dataset_from_index");
    let mut next_index = 0i64;
    for p in &rep.data_files {
        let (b, _) = read(&out.join(p));
        let idx = ints(&b, "index");
        assert_eq!(idx[0], next_index, "{p} continues the global index");
        assert!(idx.windows(2).all(|w| w[1] == w[0] + 1));
        next_index = idx[idx.len() - 1] + 1;
        // Every episode in this file is listed with this file, whole.
        let e = ints(&b, "episode_index");
        for k in e[0]..=e[e.len() - 1] {
            let path = format!(
                "data/chunk-{:03}/file-{:03}.parquet",
                chunk[k as usize], file[k as usize]
            );
            assert_eq!(&path, p, "episode {k}");
            assert!(idx.contains(&from[k as usize]));
        }
        let bytes = std::fs::metadata(out.join(p)).unwrap().len();
        assert!(bytes < 1024 * 1024, "{p} is {bytes} bytes");
    }
    assert_eq!(next_index, 45000);
}

#[test]
fn refuses_a_non_empty_output_and_a_fractional_fps_leaving_nothing() {
    let dir = tmp("lerobot-refuse");
    let ds = source(&dir.join("src"));
    let busy = dir.join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    std::fs::write(busy.join("notes.txt"), "mine").unwrap();
    let e = export_lerobot(&ds, &busy, &LeRobotOptions::default()).unwrap_err();
    assert!(matches!(e, DataError::ExportExists { .. }), "{e}");
    assert!(e.to_string().contains("busy"), "{e}");
    assert_eq!(std::fs::read_dir(&busy).unwrap().count(), 1);

    // An empty folder is fine (and replaced by the export).
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    export_lerobot(&ds, &empty, &LeRobotOptions::default()).unwrap();
    assert!(empty.join("meta/info.json").exists());

    let odd = dir.join("odd");
    let mut i = info(false);
    i.fps = 12.5;
    let w = DatasetWriter::open_or_create(&odd, i).unwrap();
    w.write_episode(&episode(0, 5, false)).unwrap();
    w.finish().unwrap();
    let out = dir.join("odd-out");
    let e = export_lerobot(
        &Dataset::open(&odd).unwrap(),
        &out,
        &LeRobotOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("12.5"), "{e}");
    assert!(!out.exists());
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp.")), "{names:?}");
}

#[test]
fn the_same_dataset_gives_the_same_bytes() {
    let dir = tmp("lerobot-same");
    let ds = source(&dir.join("src"));
    let (a, b) = (dir.join("a"), dir.join("b"));
    export_lerobot(&ds, &a, &LeRobotOptions::default()).unwrap();
    export_lerobot(&ds, &b, &LeRobotOptions::default()).unwrap();
    for f in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/planguard.json",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
}
