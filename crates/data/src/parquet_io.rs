//! Encoding and decoding of the two Parquet tables: per-episode data files and
//! `meta/episodes.parquet`.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Int32Array, Int64Array,
    RecordBatch, StringArray, UInt64Array,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use crate::checksum::fnv1a64;
use crate::episode::{
    stage_column, stage_of_column, ActionOutcome, DemoVerdict, Episode, EpisodeKind, EpisodeMeta,
};
use crate::error::{DataError, Result};
use crate::fsutil;
use crate::info::DatasetInfo;

/// Parquet key-value metadata key holding an episode's [`EpisodeMeta`] as JSON inside its data
/// file, so a data file is self-describing and a crashed writer's episodes can be recovered.
pub const EPISODE_META_KEY: &str = "planguard.episode_meta";

/// Data file column names, in file order.
pub mod columns {
    /// Episode index (int64), the same in every row of a file.
    pub const EPISODE_INDEX: &str = "episode_index";
    /// Frame index within the episode (int64), 0, 1, 2, ...
    pub const FRAME_INDEX: &str = "frame_index";
    /// Seconds since the episode start (float32).
    pub const TIMESTAMP: &str = "timestamp";
    /// The state vector (fixed-size list of float32).
    pub const STATE: &str = "observation.state";
    /// The command vector sent (fixed-size list of float32).
    pub const ACTION: &str = "action";
    /// Visible action label index (int32, -1 = unlabelled).
    pub const ACTION_LABEL: &str = "action_label";
    /// Stage index (int32, -1 = unlabelled).
    pub const STAGE: &str = "stage";
    /// Hidden true label index (int32), demos only.
    pub const TRUTH_LABEL: &str = "truth.action_label";
}

fn list_type(dim: usize) -> DataType {
    DataType::FixedSizeList(
        Arc::new(Field::new("item", DataType::Float32, false)),
        dim as i32,
    )
}

/// The Arrow schema of a data file for `info`.
pub fn data_schema(info: &DatasetInfo) -> Schema {
    let mut fields = vec![
        Field::new(columns::EPISODE_INDEX, DataType::Int64, false),
        Field::new(columns::FRAME_INDEX, DataType::Int64, false),
        Field::new(columns::TIMESTAMP, DataType::Float32, false),
        Field::new(columns::STATE, list_type(info.state_dim()), false),
        Field::new(columns::ACTION, list_type(info.command_dim()), false),
        Field::new(columns::ACTION_LABEL, DataType::Int32, false),
        Field::new(columns::STAGE, DataType::Int32, false),
    ];
    if info.truth_labels {
        fields.push(Field::new(columns::TRUTH_LABEL, DataType::Int32, false));
    }
    Schema::new(fields)
}

fn props(kv: Vec<KeyValue>) -> WriterProperties {
    let mut b = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_key_value_metadata(Some(kv))
        .set_created_by("planguard-data".to_string());
    // Sensor floats rarely repeat, so dictionaries only waste time; splitting their bytes into
    // streams lets Snappy find the slowly changing exponent and high mantissa bytes.
    let leaf = |parts: &[&str]| {
        parquet::schema::types::ColumnPath::new(parts.iter().map(|p| p.to_string()).collect())
    };
    for path in [
        leaf(&[columns::STATE, "list", "item"]),
        leaf(&[columns::ACTION, "list", "item"]),
        leaf(&[columns::TIMESTAMP]),
    ] {
        b = b
            .set_column_dictionary_enabled(path.clone(), false)
            .set_column_encoding(path, parquet::basic::Encoding::BYTE_STREAM_SPLIT);
    }
    b.build()
}

/// Writes `batch` to `path` atomically; returns the file's checksum ([`fnv1a64`]).
fn write_batch(path: &Path, batch: &RecordBatch, kv: Vec<KeyValue>) -> Result<String> {
    let mut w = ArrowWriter::try_new(Vec::new(), batch.schema(), Some(props(kv)))
        .map_err(|e| DataError::corrupt(path, e))?;
    w.write(batch).map_err(|e| DataError::corrupt(path, e))?;
    let bytes = w.into_inner().map_err(|e| DataError::corrupt(path, e))?;
    fsutil::write_atomic(path, &bytes)?;
    Ok(fnv1a64(&bytes))
}

fn fixed_list(values: &[f32], dim: usize, rows: usize) -> Result<ArrayRef> {
    let field = Arc::new(Field::new("item", DataType::Float32, false));
    let child: ArrayRef = Arc::new(Float32Array::from(values.to_vec()));
    // With an explicit length so that zero-width lists (no commands) keep their row count.
    FixedSizeListArray::try_new_with_length(field, dim as i32, child, None, rows)
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(|e| DataError::InvalidArgument(format!("building a list column: {e}")))
}

/// Writes an episode's data file at `path` (atomically), after checking it against `info`;
/// returns the file's checksum ([`fnv1a64`]), which `meta/episodes.parquet` records.
pub fn write_episode_file(path: &Path, info: &DatasetInfo, ep: &Episode) -> Result<String> {
    ep.check(info, Path::new("<memory>"))?;
    if ep.truth_labels.is_some() != info.truth_labels {
        return Err(DataError::InvalidEpisode {
            path: path.to_path_buf(),
            episode: ep.meta.episode_index,
            row: None,
            problem: format!(
                "episode {} truth labels but the dataset is declared with truth_labels = {}",
                if ep.truth_labels.is_some() {
                    "has"
                } else {
                    "lacks"
                },
                info.truth_labels
            ),
        });
    }
    let n = ep.len();
    let idx = ep.meta.episode_index as i64;
    let mut cols: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from(vec![idx; n])),
        Arc::new(Int64Array::from((0..n as i64).collect::<Vec<_>>())),
        Arc::new(Float32Array::from(ep.timestamps.clone())),
        fixed_list(&ep.states, ep.state_dim, n)?,
        fixed_list(&ep.commands, ep.command_dim, n)?,
        Arc::new(Int32Array::from(ep.labels.clone())),
        Arc::new(Int32Array::from(
            ep.stages
                .iter()
                .map(|&s| stage_column(s))
                .collect::<Vec<_>>(),
        )),
    ];
    if let Some(t) = &ep.truth_labels {
        cols.push(Arc::new(Int32Array::from(t.clone())));
    }
    let batch = RecordBatch::try_new(Arc::new(data_schema(info)), cols)
        .map_err(|e| DataError::InvalidArgument(format!("building the data table: {e}")))?;
    let meta = serde_json::to_string(&ep.meta).map_err(|e| DataError::Json {
        path: path.to_path_buf(),
        row: None,
        message: e.to_string(),
    })?;
    write_batch(
        path,
        &batch,
        vec![KeyValue::new(EPISODE_META_KEY.to_string(), meta)],
    )
}

/// Reads a whole file (a missing one is [`DataError::MissingFile`]).
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>> {
    match std::fs::read(path) {
        Ok(b) => Ok(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(DataError::MissingFile {
            path: path.to_path_buf(),
            what: "Parquet table".into(),
        }),
        Err(e) => Err(DataError::io(path, e)),
    }
}

/// Opens a Parquet file, returning its batches and key-value metadata.
fn read_batches(path: &Path) -> Result<(Vec<RecordBatch>, Vec<KeyValue>)> {
    batches_of(read_file(path)?, path)
}

/// The batches and key-value metadata of a Parquet file's bytes (read from `path`).
///
/// The Parquet decoders can panic on damaged bytes (seen: a flipped bit in a
/// byte-stream-split page); that is caught and reported as [`DataError::CorruptParquet`], so
/// bad input never aborts the program.
fn batches_of(bytes: Vec<u8>, path: &Path) -> Result<(Vec<RecordBatch>, Vec<KeyValue>)> {
    std::panic::catch_unwind(|| decode(bytes, path)).unwrap_or_else(|panic| {
        let why = panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "no message".into());
        Err(DataError::CorruptParquet {
            path: path.to_path_buf(),
            message: format!("the Parquet decoder failed on damaged bytes ({why})"),
        })
    })
}

fn decode(bytes: Vec<u8>, path: &Path) -> Result<(Vec<RecordBatch>, Vec<KeyValue>)> {
    let builder = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(bytes))
        .map_err(|e| DataError::corrupt(path, e))?;
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .cloned()
        .unwrap_or_default();
    let reader = builder.build().map_err(|e| DataError::corrupt(path, e))?;
    let mut batches = Vec::new();
    for b in reader {
        batches.push(b.map_err(|e| DataError::corrupt(path, e))?);
    }
    Ok((batches, kv))
}

fn schema_err(path: &Path, column: &str, problem: impl Into<String>) -> DataError {
    DataError::Schema {
        path: path.to_path_buf(),
        column: column.to_string(),
        problem: problem.into(),
    }
}

fn column<'a, T: Array + 'static>(
    batch: &'a RecordBatch,
    name: &str,
    path: &Path,
    type_name: &str,
) -> Result<&'a T> {
    let col = batch
        .column_by_name(name)
        .ok_or_else(|| schema_err(path, name, "missing"))?;
    if col.null_count() > 0 {
        return Err(schema_err(
            path,
            name,
            format!("{} null values", col.null_count()),
        ));
    }
    col.as_any().downcast_ref::<T>().ok_or_else(|| {
        schema_err(
            path,
            name,
            format!("has type {} but {type_name} is required", col.data_type()),
        )
    })
}

fn optional_column<'a, T: Array + 'static>(
    batch: &'a RecordBatch,
    name: &str,
    path: &Path,
    type_name: &str,
) -> Result<Option<&'a T>> {
    if batch.column_by_name(name).is_none() {
        return Ok(None);
    }
    column(batch, name, path, type_name).map(Some)
}

fn list_values(
    batch: &RecordBatch,
    name: &str,
    dim: usize,
    path: &Path,
    out: &mut Vec<f32>,
) -> Result<()> {
    let list: &FixedSizeListArray = column(batch, name, path, "fixed-size list of float32")?;
    if list.value_length() as usize != dim {
        return Err(DataError::FeatureCount {
            path: path.to_path_buf(),
            column: name.to_string(),
            expected: dim,
            found: list.value_length() as usize,
        });
    }
    let values = list
        .values()
        .as_any()
        .downcast_ref::<Float32Array>()
        .ok_or_else(|| {
            schema_err(
                path,
                name,
                format!(
                    "list items are {} but float32 is required",
                    list.value_type()
                ),
            )
        })?;
    if values.null_count() > 0 {
        return Err(schema_err(path, name, "null list items"));
    }
    if values.len() != list.len() * dim {
        return Err(schema_err(
            path,
            name,
            "list values do not match the row count",
        ));
    }
    out.extend_from_slice(values.values());
    Ok(())
}

/// Reads an episode's data file. The metadata comes from the file's own key-value metadata
/// (callers holding `meta/episodes.parquet` replace it); `expected_index` is checked if given.
///
/// Structural problems (corrupt file, wrong columns or widths, frame order, a different
/// episode index) are errors; content checks are left to [`Episode::check`].
pub fn read_episode_file(
    path: &Path,
    info: &DatasetInfo,
    expected_index: Option<u64>,
) -> Result<Episode> {
    read_episode_bytes(read_file(path)?, path, info, expected_index)
}

/// [`read_episode_file`] on the file's bytes, already read from `path`.
fn read_episode_bytes(
    bytes: Vec<u8>,
    path: &Path,
    info: &DatasetInfo,
    expected_index: Option<u64>,
) -> Result<Episode> {
    let (batches, kv) = batches_of(bytes, path)?;
    let meta_json = kv
        .iter()
        .find(|k| k.key == EPISODE_META_KEY)
        .and_then(|k| k.value.clone());
    let mut meta: EpisodeMeta = match meta_json {
        Some(j) => serde_json::from_str(&j).map_err(|e| DataError::Json {
            path: path.to_path_buf(),
            row: None,
            message: format!("key-value metadata {EPISODE_META_KEY}: {e}"),
        })?,
        None => EpisodeMeta::default(),
    };
    let (sd, cd) = (info.state_dim(), info.command_dim());
    let mut ep = Episode {
        meta: EpisodeMeta::default(),
        state_dim: sd,
        states: Vec::new(),
        command_dim: cd,
        commands: Vec::new(),
        timestamps: Vec::new(),
        labels: Vec::new(),
        stages: Vec::new(),
        truth_labels: None,
    };
    let mut truth: Option<Vec<i32>> = None;
    let mut episode_index: Option<u64> = expected_index;
    let mut row = 0usize;
    for batch in &batches {
        let eidx: &Int64Array = column(batch, columns::EPISODE_INDEX, path, "int64")?;
        let fidx: &Int64Array = column(batch, columns::FRAME_INDEX, path, "int64")?;
        let ts: &Float32Array = column(batch, columns::TIMESTAMP, path, "float32")?;
        let labels: &Int32Array = column(batch, columns::ACTION_LABEL, path, "int32")?;
        let stages: &Int32Array = column(batch, columns::STAGE, path, "int32")?;
        let t: Option<&Int32Array> = optional_column(batch, columns::TRUTH_LABEL, path, "int32")?;
        list_values(batch, columns::STATE, sd, path, &mut ep.states)?;
        list_values(batch, columns::ACTION, cd, path, &mut ep.commands)?;
        for i in 0..batch.num_rows() {
            let e = eidx.value(i);
            let e_u = u64::try_from(e).map_err(|_| DataError::InvalidEpisode {
                path: path.to_path_buf(),
                episode: 0,
                row: Some(row + i),
                problem: format!("negative episode_index {e}"),
            })?;
            let want = *episode_index.get_or_insert(e_u);
            if e_u != want {
                return Err(DataError::InvalidEpisode {
                    path: path.to_path_buf(),
                    episode: want,
                    row: Some(row + i),
                    problem: format!("episode_index {e_u} in the file of episode {want}"),
                });
            }
            if fidx.value(i) != (row + i) as i64 {
                return Err(DataError::InvalidEpisode {
                    path: path.to_path_buf(),
                    episode: want,
                    row: Some(row + i),
                    problem: format!(
                        "frame_index {} where {} was expected (frames must be 0, 1, 2, ... in order)",
                        fidx.value(i),
                        row + i
                    ),
                });
            }
        }
        ep.timestamps.extend_from_slice(ts.values());
        ep.labels.extend_from_slice(labels.values());
        for &s in stages.values() {
            ep.stages.push(stage_of_column(s));
            if s != -1 && stage_of_column(s).is_none() {
                return Err(DataError::InvalidEpisode {
                    path: path.to_path_buf(),
                    episode: episode_index.unwrap_or(0),
                    row: Some(ep.stages.len() - 1),
                    problem: format!("stage {s} is not -1, 0, 1 or 2"),
                });
            }
        }
        match (t, &mut truth) {
            (Some(t), Some(v)) => v.extend_from_slice(t.values()),
            (Some(t), None) if row == 0 => truth = Some(t.values().to_vec()),
            (None, None) => {}
            _ => {
                return Err(schema_err(
                    path,
                    columns::TRUTH_LABEL,
                    "present in only some row groups",
                ))
            }
        }
        row += batch.num_rows();
    }
    if truth.is_some() != info.truth_labels {
        return Err(schema_err(
            path,
            columns::TRUTH_LABEL,
            if info.truth_labels {
                "missing but meta/info.json declares truth_labels = true"
            } else {
                "present but meta/info.json declares truth_labels = false"
            },
        ));
    }
    ep.truth_labels = truth;
    let index = episode_index.ok_or_else(|| DataError::InvalidEpisode {
        path: path.to_path_buf(),
        episode: expected_index.unwrap_or(0),
        row: None,
        problem: "data file holds no rows".into(),
    })?;
    meta.episode_index = index;
    ep.meta = meta;
    Ok(ep)
}

/// [`read_episode_file`] of a dataset's file whose checksum `meta/episodes.parquet` records
/// as `recorded`: a file changed since it was written (a flipped byte) is refused before any
/// of its values is decoded.
pub(crate) fn read_episode_verified(
    path: &Path,
    info: &DatasetInfo,
    index: u64,
    recorded: Option<&str>,
) -> Result<Episode> {
    let bytes = read_file(path)?;
    check_checksum(path, recorded, &bytes)?;
    read_episode_bytes(bytes, path, info, Some(index))
}

/// A data file whose bytes do not give the `recorded` checksum is [`DataError::Checksum`];
/// no recorded checksum (older datasets, files written by other tools) passes.
fn check_checksum(path: &Path, recorded: Option<&str>, bytes: &[u8]) -> Result<()> {
    let Some(expected) = recorded else {
        return Ok(());
    };
    let found = fnv1a64(bytes);
    if found != expected {
        return Err(DataError::Checksum {
            path: path.to_path_buf(),
            expected: expected.to_string(),
            found,
        });
    }
    Ok(())
}

/// The Arrow schema of `meta/episodes.parquet`.
pub fn episodes_schema() -> Schema {
    Schema::new(vec![
        Field::new("episode_index", DataType::Int64, false),
        Field::new("length", DataType::Int64, false),
        Field::new("task", DataType::Utf8, false),
        Field::new("scenario", DataType::Utf8, false),
        Field::new("scenario_draw", DataType::Utf8, false),
        Field::new("seed", DataType::UInt64, false),
        Field::new("kind", DataType::Utf8, false),
        Field::new("outcomes", DataType::Utf8, false),
        Field::new("n_actions", DataType::Int64, false),
        Field::new("n_failed", DataType::Int64, false),
        Field::new("success", DataType::Boolean, false),
        Field::new("verdict", DataType::Utf8, true),
        Field::new("extra", DataType::Utf8, false),
        Field::new("data_path", DataType::Utf8, false),
        Field::new("data_checksum", DataType::Utf8, true),
    ])
}

/// Writes `meta/episodes.parquet` (atomically); `metas` must be sorted by index. `checksums`
/// holds each data file's checksum by episode index (an episode without one gets a null).
pub fn write_episodes_table(
    path: &Path,
    info: &DatasetInfo,
    metas: &[EpisodeMeta],
    checksums: &BTreeMap<u64, String>,
) -> Result<()> {
    let outcomes: Vec<String> = metas.iter().map(|m| to_json(&m.outcomes)).collect();
    let draws: Vec<String> = metas.iter().map(|m| to_json(&m.scenario_draw)).collect();
    let extras: Vec<String> = metas.iter().map(|m| to_json(&m.extra)).collect();
    let paths: Vec<String> = metas
        .iter()
        .map(|m| {
            info.episode_path(m.episode_index)
                .to_string_lossy()
                .replace('\\', "/")
        })
        .collect();
    let cols: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from(
            metas
                .iter()
                .map(|m| m.episode_index as i64)
                .collect::<Vec<_>>(),
        )),
        Arc::new(Int64Array::from(
            metas.iter().map(|m| m.length as i64).collect::<Vec<_>>(),
        )),
        Arc::new(StringArray::from(
            metas.iter().map(|m| m.task.as_str()).collect::<Vec<_>>(),
        )),
        Arc::new(StringArray::from(
            metas
                .iter()
                .map(|m| m.scenario.as_str())
                .collect::<Vec<_>>(),
        )),
        Arc::new(StringArray::from(draws)),
        Arc::new(UInt64Array::from(
            metas.iter().map(|m| m.seed).collect::<Vec<_>>(),
        )),
        Arc::new(StringArray::from(
            metas.iter().map(|m| m.kind.name()).collect::<Vec<_>>(),
        )),
        Arc::new(StringArray::from(outcomes)),
        Arc::new(Int64Array::from(
            metas
                .iter()
                .map(|m| m.outcomes.len() as i64)
                .collect::<Vec<_>>(),
        )),
        Arc::new(Int64Array::from(
            metas
                .iter()
                .map(|m| m.outcomes.iter().filter(|o| !o.success).count() as i64)
                .collect::<Vec<_>>(),
        )),
        Arc::new(BooleanArray::from(
            metas
                .iter()
                .map(|m| {
                    m.outcomes.iter().all(|o| o.success) && m.verdict != Some(DemoVerdict::Failure)
                })
                .collect::<Vec<_>>(),
        )),
        Arc::new(StringArray::from(
            metas
                .iter()
                .map(|m| m.verdict.map(DemoVerdict::name))
                .collect::<Vec<_>>(),
        )),
        Arc::new(StringArray::from(extras)),
        Arc::new(StringArray::from(paths)),
        Arc::new(StringArray::from(
            metas
                .iter()
                .map(|m| checksums.get(&m.episode_index).map(String::as_str))
                .collect::<Vec<_>>(),
        )),
    ];
    let batch = RecordBatch::try_new(Arc::new(episodes_schema()), cols)
        .map_err(|e| DataError::InvalidArgument(format!("building the episodes table: {e}")))?;
    write_batch(path, &batch, Vec::new()).map(|_| ())
}

/// Serialises a metadata value to a JSON string (these types cannot fail to serialise).
fn to_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "null".to_string())
}

/// Reads `meta/episodes.parquet`: the episodes' metadata and the data files' checksums by
/// episode index (none in tables written before checksums were recorded).
pub fn read_episodes_table(path: &Path) -> Result<(Vec<EpisodeMeta>, BTreeMap<u64, String>)> {
    let (batches, _) = read_batches(path)?;
    let mut out = Vec::new();
    let mut checksums = BTreeMap::new();
    let mut row = 0usize;
    for batch in &batches {
        let idx: &Int64Array = column(batch, "episode_index", path, "int64")?;
        let len: &Int64Array = column(batch, "length", path, "int64")?;
        let task: &StringArray = column(batch, "task", path, "utf8")?;
        let scen: &StringArray = column(batch, "scenario", path, "utf8")?;
        let draw: &StringArray = column(batch, "scenario_draw", path, "utf8")?;
        let seed: &UInt64Array = column(batch, "seed", path, "uint64")?;
        let kind: &StringArray = column(batch, "kind", path, "utf8")?;
        let outc: &StringArray = column(batch, "outcomes", path, "utf8")?;
        let extra: &StringArray = column(batch, "extra", path, "utf8")?;
        let sums: Option<&StringArray> = optional_column(batch, "data_checksum", path, "utf8")?;
        let verdict = batch
            .column_by_name("verdict")
            .ok_or_else(|| schema_err(path, "verdict", "missing"))?
            .as_any()
            .downcast_ref::<StringArray>()
            .ok_or_else(|| schema_err(path, "verdict", "utf8 is required"))?;
        for i in 0..batch.num_rows() {
            let r = row + i;
            let bad = |column: &str, problem: String| DataError::Schema {
                path: path.to_path_buf(),
                column: column.to_string(),
                problem: format!("row {r}: {problem}"),
            };
            let json_err = |column: &str, e: serde_json::Error| DataError::Json {
                path: path.to_path_buf(),
                row: Some(r),
                message: format!("column {column}: {e}"),
            };
            let episode_index = u64::try_from(idx.value(i))
                .map_err(|_| bad("episode_index", format!("negative value {}", idx.value(i))))?;
            let length = usize::try_from(len.value(i))
                .map_err(|_| bad("length", format!("negative value {}", len.value(i))))?;
            let kind = EpisodeKind::from_name(kind.value(i))
                .ok_or_else(|| bad("kind", format!("{:?} is not random or demo", kind.value(i))))?;
            let verdict = if verdict.is_null(i) {
                None
            } else {
                Some(DemoVerdict::from_name(verdict.value(i)).ok_or_else(|| {
                    bad(
                        "verdict",
                        format!("{:?} is not success or failure", verdict.value(i)),
                    )
                })?)
            };
            let outcomes: Vec<ActionOutcome> =
                serde_json::from_str(outc.value(i)).map_err(|e| json_err("outcomes", e))?;
            let scenario_draw =
                serde_json::from_str(draw.value(i)).map_err(|e| json_err("scenario_draw", e))?;
            let extra = serde_json::from_str(extra.value(i)).map_err(|e| json_err("extra", e))?;
            if let Some(c) = sums.filter(|c| !c.is_null(i)) {
                checksums.insert(episode_index, c.value(i).to_string());
            }
            out.push(EpisodeMeta {
                episode_index,
                length,
                task: task.value(i).to_string(),
                scenario: scen.value(i).to_string(),
                scenario_draw,
                seed: seed.value(i),
                kind,
                outcomes,
                verdict,
                extra,
            });
        }
        row += batch.num_rows();
    }
    Ok((out, checksums))
}
