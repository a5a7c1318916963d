//! Bad input gives a clear error naming the file and the problem, never a panic, and nothing
//! half-written.

mod common;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{
    ArrayRef, FixedSizeListArray, Float32Array, Int32Array, Int64Array, RecordBatch,
};
use arrow_schema::{DataType, Field};
use common::*;
use planguard_data::*;

/// Raw columns of a data file, to forge files the writer would refuse.
struct Raw {
    frames: Vec<i64>,
    states: Vec<f32>,
    state_dim: usize,
    labels: Vec<i32>,
    stages: Vec<i32>,
}

impl Raw {
    fn of(ep: &Episode) -> Raw {
        Raw {
            frames: (0..ep.len() as i64).collect(),
            states: ep.states.clone(),
            state_dim: ep.state_dim,
            labels: ep.labels.clone(),
            stages: ep
                .stages
                .iter()
                .map(|s| s.map_or(-1, |s| s.index() as i32))
                .collect(),
        }
    }

    fn write(self, path: &Path, index: i64, commands: &[f32]) {
        let n = self.frames.len();
        let list = |v: &[f32], d: usize| -> ArrayRef {
            let f = Arc::new(Field::new("item", DataType::Float32, false));
            Arc::new(
                FixedSizeListArray::try_new(
                    f,
                    d as i32,
                    Arc::new(Float32Array::from(v.to_vec())),
                    None,
                )
                .unwrap(),
            )
        };
        let mut i = info(false);
        i.state_names = (0..self.state_dim).map(|k| format!("s{k}")).collect();
        let cols: Vec<ArrayRef> = vec![
            Arc::new(Int64Array::from(vec![index; n])),
            Arc::new(Int64Array::from(self.frames)),
            Arc::new(Float32Array::from(
                (0..n).map(|t| t as f32 / 10.0).collect::<Vec<_>>(),
            )),
            list(&self.states, self.state_dim),
            list(commands, 2),
            Arc::new(Int32Array::from(self.labels)),
            Arc::new(Int32Array::from(self.stages)),
        ];
        let batch = RecordBatch::try_new(Arc::new(data_schema(&i)), cols).unwrap();
        let file = std::fs::File::create(path).unwrap();
        let mut w = parquet::arrow::ArrowWriter::try_new(file, batch.schema(), None).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();
    }
}

fn forge(name: &str, tweak: impl FnOnce(&mut Raw)) -> (PathBuf, PathBuf) {
    let dir = tmp(name);
    write_dataset(&dir, 2, 8, false);
    let ep = episode(1, 8, false);
    let mut raw = Raw::of(&ep);
    tweak(&mut raw);
    let path = dir.join("data/chunk-000/episode_000001.parquet");
    raw.write(&path, 1, &ep.commands);
    // As a file written by another tool: its bytes accepted, its content still checked.
    let w = DatasetWriter::open_or_create(&dir, info(false)).unwrap();
    assert_eq!(w.reseal().unwrap(), 1);
    (dir, path)
}

fn only_problem_mentions(dir: &Path, file: &Path, needle: &str) {
    let r = validate(dir);
    assert_eq!(r.problems.len(), 1, "{:#?}", r.problems);
    assert_eq!(r.problems[0].path, file);
    assert!(
        r.problems[0].message.contains(needle),
        "{:?} lacks {needle:?}",
        r.problems[0].message
    );
    assert_eq!(r.episodes_checked, 1, "the good episode is still checked");
}

#[test]
fn truncated_parquet_names_the_file() {
    let dir = tmp("truncated");
    write_dataset(&dir, 2, 8, false);
    let path = dir.join("data/chunk-000/episode_000001.parquet");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    // Its recorded checksum no longer matches: refused before decoding.
    let err = Dataset::open(&dir).unwrap().read_episode(1).unwrap_err();
    assert!(
        matches!(&err, DataError::Checksum { path: p, .. } if *p == path),
        "{err}"
    );
    only_problem_mentions(&dir, &path, "checksum mismatch");
    // Without a recorded checksum (a file another tool wrote), the decoder names the damage.
    DatasetWriter::open_or_create(&dir, info(false))
        .unwrap()
        .reseal()
        .unwrap();
    let err = Dataset::open(&dir).unwrap().read_episode(1).unwrap_err();
    assert!(
        matches!(&err, DataError::CorruptParquet { path: p, .. } if *p == path),
        "{err}"
    );
    assert!(err.to_string().contains("episode_000001.parquet"));
    only_problem_mentions(&dir, &path, "corrupt or truncated");
}

#[test]
fn garbage_episode_table_is_refused_on_open() {
    let dir = tmp("garbage-table");
    write_dataset(&dir, 1, 4, false);
    let table = dir.join("meta/episodes.parquet");
    std::fs::write(&table, b"PAR1 this is not parquet").unwrap();
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(&err, DataError::CorruptParquet { path, .. } if *path == table),
        "{err}"
    );
    assert!(!validate(&dir).is_valid());
    // A writer must not resume on top of it either.
    assert!(DatasetWriter::open_or_create(&dir, info(false)).is_err());
}

#[test]
fn feature_count_disagreeing_with_info_json() {
    let dir = tmp("features");
    write_dataset(&dir, 2, 8, false);
    let info_path = dir.join("meta/info.json");
    let mut i: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&info_path).unwrap()).unwrap();
    i["state_names"]
        .as_array_mut()
        .unwrap()
        .push("extra".into());
    std::fs::write(&info_path, i.to_string()).unwrap();
    let err = Dataset::open(&dir).unwrap().read_episode(0).unwrap_err();
    match err {
        DataError::FeatureCount {
            expected,
            found,
            column,
            ..
        } => {
            assert_eq!(
                (expected, found, column.as_str()),
                (4, 3, "observation.state")
            )
        }
        e => panic!("expected FeatureCount, got {e}"),
    }
    let r = validate(&dir);
    assert_eq!(
        r.problems.len(),
        2,
        "both episodes are wrong: {:#?}",
        r.problems
    );
}

#[test]
fn nan_in_states_is_found_with_frame_and_feature() {
    let (dir, path) = forge("nan", |r| r.states[3 * 5 + 1] = f32::NAN);
    let err = Dataset::open(&dir).unwrap().read_episode(1).unwrap_err();
    match &err {
        DataError::NonFinite {
            frame,
            feature,
            episode,
            ..
        } => {
            assert_eq!((*frame, feature.as_str(), *episode), (5, "base_y", 1))
        }
        e => panic!("expected NonFinite, got {e}"),
    }
    only_problem_mentions(&dir, &path, "frame 5");
    // And the writer refuses such an episode outright.
    let mut ep = episode(7, 8, false);
    ep.states[0] = f32::INFINITY;
    let w = DatasetWriter::open_or_create(&dir, info(false)).unwrap();
    assert!(matches!(
        w.write_episode(&ep),
        Err(DataError::NonFinite { .. })
    ));
    assert!(!w.contains(7));
    assert!(!dir.join("data/chunk-000/episode_000007.parquet").exists());
}

#[test]
fn unknown_label_index_in_a_data_file() {
    let (dir, path) = forge("label", |r| {
        r.labels[6] = 9;
        r.labels[7] = 9;
        r.stages[6] = 0;
        r.stages[7] = 2;
    });
    let err = Dataset::open(&dir).unwrap().read_episode(1).unwrap_err();
    assert!(
        matches!(&err, DataError::UnknownLabel { row: Some(6), label, .. } if label == "9"),
        "{err}"
    );
    only_problem_mentions(&dir, &path, "unknown action label");
}

#[test]
fn frames_out_of_order() {
    let (dir, path) = forge("frames", |r| r.frames.swap(2, 3));
    let err = Dataset::open(&dir).unwrap().read_episode(1).unwrap_err();
    assert!(
        matches!(&err, DataError::InvalidEpisode { row: Some(2), .. }),
        "{err}"
    );
    only_problem_mentions(&dir, &path, "frame_index");
}

#[test]
fn stages_disagreeing_with_labels() {
    let (dir, path) = forge("stages", |r| r.stages[0] = 2);
    only_problem_mentions(&dir, &path, "stage");
}

#[test]
fn empty_dataset_is_a_problem() {
    let dir = tmp("empty");
    DatasetWriter::open_or_create(&dir, info(false))
        .unwrap()
        .finish()
        .unwrap();
    let r = validate(&dir);
    assert!(!r.is_valid());
    assert!(
        r.problems[0].message.contains("empty dataset"),
        "{:?}",
        r.problems
    );
}

#[test]
fn missing_info_json_says_so() {
    let dir = tmp("noinfo");
    let err = Dataset::open(&dir).unwrap_err();
    assert!(matches!(err, DataError::MissingFile { .. }));
    assert!(err.to_string().contains("info.json"));
}

#[test]
fn mismatched_out_is_refused_and_left_untouched() {
    let dir = tmp("mismatch");
    write_dataset(&dir, 2, 8, false);
    let before = std::fs::read(dir.join("meta/episodes.parquet")).unwrap();
    let mut other = info(false);
    other.state_names[2] = "gripper_width".into();
    match DatasetWriter::open_or_create(&dir, other) {
        Err(DataError::Incompatible { field, .. }) => assert_eq!(field, "state_names"),
        r => panic!("expected Incompatible, got {r:?}"),
    }
    let mut fps = info(false);
    fps.fps = 30.0;
    assert!(matches!(
        DatasetWriter::open_or_create(&dir, fps),
        Err(DataError::Incompatible { .. })
    ));
    assert!(matches!(
        DatasetWriter::open_or_create(&dir, info(true)),
        Err(DataError::Incompatible { .. })
    ));
    assert_eq!(
        std::fs::read(dir.join("meta/episodes.parquet")).unwrap(),
        before
    );

    let stranger = tmp("stranger");
    std::fs::write(stranger.join("notes.txt"), b"mine").unwrap();
    assert!(matches!(
        DatasetWriter::open_or_create(&stranger, info(false)),
        Err(DataError::NotADataset { .. })
    ));
    assert_eq!(std::fs::read_dir(&stranger).unwrap().count(), 1);
}

#[test]
fn duplicate_episode_is_refused() {
    let dir = tmp("dup");
    write_dataset(&dir, 1, 4, false);
    let w = DatasetWriter::open_or_create(&dir, info(false)).unwrap();
    assert!(matches!(
        w.write_episode(&episode(0, 4, false)),
        Err(DataError::DuplicateEpisode { episode: 0, .. })
    ));
}

#[test]
fn unlisted_data_file_and_wrong_totals_are_reported() {
    let dir = tmp("unlisted");
    write_dataset(&dir, 2, 4, false);
    std::fs::copy(
        dir.join("data/chunk-000/episode_000001.parquet"),
        dir.join("data/chunk-000/episode_000005.parquet"),
    )
    .unwrap();
    let info_path = dir.join("meta/info.json");
    let text = std::fs::read_to_string(&info_path)
        .unwrap()
        .replace("\"total_frames\": 8", "\"total_frames\": 9");
    std::fs::write(&info_path, text).unwrap();
    let r = validate(&dir);
    assert_eq!(r.problems.len(), 2, "{:#?}", r.problems);
    assert!(r.problems.iter().any(|p| p.message.contains("not listed")));
    assert!(r.problems.iter().any(|p| p.message.contains("totals")));
}

#[test]
fn wrong_column_type_is_a_schema_error() {
    let dir = tmp("coltype");
    write_dataset(&dir, 1, 4, false);
    let path = dir.join("data/chunk-000/episode_000000.parquet");
    let schema = Arc::new(arrow_schema::Schema::new(vec![Field::new(
        "episode_index",
        DataType::Utf8,
        false,
    )]));
    let batch = RecordBatch::try_new(
        schema.clone(),
        vec![Arc::new(arrow_array::StringArray::from(vec!["a"; 4]))],
    )
    .unwrap();
    let mut w =
        parquet::arrow::ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), schema, None)
            .unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    DatasetWriter::open_or_create(&dir, info(false))
        .unwrap()
        .reseal()
        .unwrap();
    let err = Dataset::open(&dir).unwrap().read_episode(0).unwrap_err();
    assert!(
        matches!(&err, DataError::Schema { column, .. } if column == "episode_index"),
        "{err}"
    );
}

/// Issue 16: bytes flipped inside a data file went undetected (`data validate` reported no
/// problem, and training read the changed values).
#[test]
fn regression_flipped_bytes_in_a_data_file_went_undetected() {
    let dir = tmp("flipped");
    write_dataset(&dir, 2, 40, false);
    let before = Dataset::open(&dir).unwrap();
    let print = before.fingerprint().unwrap();
    assert!(before.data_checksum(1).is_some());
    // An identical copy elsewhere has the same fingerprint.
    let copy = tmp("flipped-copy");
    for rel in [
        "meta/info.json",
        "meta/episodes.parquet",
        "data/chunk-000/episode_000000.parquet",
        "data/chunk-000/episode_000001.parquet",
    ] {
        std::fs::create_dir_all(copy.join(rel).parent().unwrap()).unwrap();
        std::fs::copy(dir.join(rel), copy.join(rel)).unwrap();
    }
    assert_eq!(Dataset::open(&copy).unwrap().fingerprint().unwrap(), print);
    // Flip one bit so the file still parses and passes every content check, with other
    // values (each byte is tried until one does).
    let path = dir.join("data/chunk-000/episode_000001.parquet");
    let good = std::fs::read(&path).unwrap();
    let original = before.read_episode(1).unwrap();
    let mut flipped = None;
    let mut decoder_panics = 0;
    for at in 4..good.len() - 8 {
        let mut b = good.clone();
        b[at] ^= 0x04;
        std::fs::write(&path, &b).unwrap();
        let read = planguard_data::read_episode_file(&path, before.info(), Some(1));
        if let Err(DataError::CorruptParquet { message, .. }) = &read {
            decoder_panics += message.contains("decoder failed on damaged bytes") as usize;
        }
        if let Ok(ep) = read {
            let changed = ep.states != original.states
                || ep.commands != original.commands
                || ep.timestamps != original.timestamps;
            let finite = ep.states.iter().chain(&ep.commands).all(|x| x.is_finite());
            if changed && finite && ep.check(before.info(), &path).is_ok() {
                flipped = Some(at);
                break;
            }
        }
    }
    assert!(flipped.is_some(), "no byte flip kept the file readable");
    // regression_a_flipped_bit_panicked_the_parquet_decoder: some flips make the `parquet`
    // crate's decoders panic; each is a corrupt-file error now (a panic would fail this test).
    assert!(decoder_panics > 0, "no flip reached a decoder panic");
    let ds = Dataset::open(&dir).unwrap();
    let err = ds.read_episode(1).unwrap_err();
    assert!(
        matches!(&err, DataError::Checksum { path: p, .. } if *p == path),
        "{err}"
    );
    assert!(err.to_string().contains("episode_000001.parquet"), "{err}");
    only_problem_mentions(&dir, &path, "checksum mismatch");
    // The fingerprint is of the recorded content (cheap: no data file is read); a file that
    // no longer matches it is refused when read, as above.
    assert_eq!(ds.fingerprint().unwrap(), print);
    // Episode 0 is untouched and still reads.
    assert!(ds.read_episode(0).is_ok());
}

/// Issue 16: a stray file in `data/` (not an episode's name) and a stale temp file there got no
/// word from `data validate`.
#[test]
fn stray_and_stale_temp_files_are_warned_about() {
    let dir = tmp("stray");
    write_dataset(&dir, 1, 4, false);
    let chunk = dir.join("data/chunk-000");
    std::fs::write(chunk.join("stray.parquet"), b"x").unwrap();
    std::fs::write(chunk.join(".episode_000001.parquet.tmp.999"), b"x").unwrap();
    std::fs::write(dir.join("data/notes.txt"), b"x").unwrap();
    std::fs::write(dir.join("meta/.episodes.parquet.tmp.999"), b"x").unwrap();
    let r = validate(&dir);
    assert!(r.is_valid(), "warnings only: {:#?}", r.problems);
    let warned = |name: &str, needle: &str| {
        r.warnings
            .iter()
            .any(|w| w.path.ends_with(name) && w.message.contains(needle))
    };
    assert!(
        warned("stray.parquet", "not part of the dataset format"),
        "{:#?}",
        r.warnings
    );
    assert!(
        warned("notes.txt", "not part of the dataset format"),
        "{:#?}",
        r.warnings
    );
    assert!(
        warned(".episode_000001.parquet.tmp.999", "stale temp"),
        "{:#?}",
        r.warnings
    );
    assert!(
        warned(".episodes.parquet.tmp.999", "stale temp"),
        "{:#?}",
        r.warnings
    );
    assert_eq!(r.warnings.len(), 4, "{:#?}", r.warnings);
}
