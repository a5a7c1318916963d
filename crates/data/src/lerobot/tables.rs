//! The Arrow tables of the LeRobot v3.0 export: data files, `meta/episodes/`, and
//! `meta/tasks.parquet`, with the types LeRobot's own writer produces (checked against a
//! dataset recorded by lerobot 0.4.4 with pyarrow 26: every column nullable, list children
//! named `element`).

use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray,
    UInt64Array,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use super::features::{Dtype, Feature};
use super::stats::{FeatureStats, STAT_NAMES};
use crate::episode::{DemoVerdict, EpisodeMeta};
use crate::error::{DataError, Result};

/// The name pyarrow (and so LeRobot) gives list children.
const LIST_ITEM: &str = "element";

/// One feature's values for the frames of one episode, row-major.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Values {
    /// A float32 feature.
    F32(Vec<f32>),
    /// An int64 feature.
    I64(Vec<i64>),
}

impl Values {
    /// The values as f64, for statistics.
    pub fn to_f64(&self) -> Vec<f64> {
        match self {
            Values::F32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            Values::I64(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }
}

fn arrow_type(f: &Feature) -> DataType {
    let scalar = match f.dtype {
        Dtype::Float32 => DataType::Float32,
        Dtype::Int64 => DataType::Int64,
    };
    if f.is_list() {
        DataType::FixedSizeList(Arc::new(Field::new(LIST_ITEM, scalar, true)), f.dim as i32)
    } else {
        scalar
    }
}

/// The Arrow schema of a data file: one column per feature, in feature order.
pub fn data_schema(features: &[Feature]) -> Schema {
    Schema::new(
        features
            .iter()
            .map(|f| Field::new(f.name, arrow_type(f), true))
            .collect::<Vec<_>>(),
    )
}

fn bad(e: impl std::fmt::Display) -> DataError {
    DataError::InvalidArgument(format!("building a LeRobot table: {e}"))
}

fn column(f: &Feature, v: &Values, rows: usize) -> Result<ArrayRef> {
    let flat: ArrayRef = match v {
        Values::F32(x) => Arc::new(Float32Array::from(x.clone())),
        Values::I64(x) => Arc::new(Int64Array::from(x.clone())),
    };
    if !f.is_list() {
        return Ok(flat);
    }
    let DataType::FixedSizeList(item, _) = arrow_type(f) else {
        return Err(bad("a list feature without a list type"));
    };
    FixedSizeListArray::try_new_with_length(item, f.dim as i32, flat, None, rows)
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(bad)
}

/// One episode's rows of a data file.
pub fn data_batch(features: &[Feature], values: &[Values], rows: usize) -> Result<RecordBatch> {
    let cols = features
        .iter()
        .zip(values)
        .map(|(f, v)| column(f, v, rows))
        .collect::<Result<Vec<_>>>()?;
    RecordBatch::try_new(Arc::new(data_schema(features)), cols).map_err(bad)
}

/// Snappy, as LeRobot writes (`compression="snappy"`, dictionaries on).
fn props() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_created_by("planguard-data (LeRobot v3.0 export)".to_string())
        .build()
}

/// A Parquet file being filled in memory, batch by batch.
pub(crate) struct ParquetBuffer {
    writer: ArrowWriter<Vec<u8>>,
}

impl ParquetBuffer {
    /// Starts a file of `schema` with key-value metadata `kv`. The metadata goes into the
    /// Arrow schema (the file's `ARROW:schema`), where pyarrow looks for it (the `pandas` and
    /// `huggingface` keys).
    pub fn new(schema: Schema, kv: Vec<(String, String)>) -> Result<ParquetBuffer> {
        let map: std::collections::HashMap<String, String> = kv.into_iter().collect();
        let schema = schema.with_metadata(map);
        let writer =
            ArrowWriter::try_new(Vec::new(), Arc::new(schema), Some(props())).map_err(bad)?;
        Ok(ParquetBuffer { writer })
    }

    /// Appends rows.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<()> {
        self.writer.write(batch).map_err(bad)
    }

    /// Finishes the file and writes it to `path`.
    pub fn finish_to(self, path: &Path) -> Result<()> {
        let bytes = self.writer.into_inner().map_err(bad)?;
        crate::fsutil::write_atomic(path, &bytes)
    }
}

/// Writes one batch as a whole Parquet file.
pub fn write_table(path: &Path, batch: &RecordBatch, kv: Vec<(String, String)>) -> Result<()> {
    let mut b = ParquetBuffer::new(batch.schema().as_ref().clone(), kv)?;
    b.write(batch)?;
    b.finish_to(path)
}

/// What `meta/episodes/` records of one exported episode.
pub(crate) struct EpisodeRow<'a> {
    /// The source episode's metadata.
    pub source: &'a EpisodeMeta,
    /// The episode's `tasks` (its one task).
    pub task: String,
    /// Data file of the episode.
    pub chunk_index: i64,
    /// Data file of the episode.
    pub file_index: i64,
    /// Global index of its first frame.
    pub from_index: i64,
    /// One past the global index of its last frame.
    pub to_index: i64,
    /// One per feature, in feature order.
    pub stats: Vec<FeatureStats>,
}

fn int_col(v: impl Iterator<Item = i64>) -> ArrayRef {
    Arc::new(Int64Array::from(v.collect::<Vec<_>>()))
}

fn str_col<'a>(v: impl Iterator<Item = &'a str>) -> ArrayRef {
    Arc::new(StringArray::from(v.collect::<Vec<_>>()))
}

fn list_col(rows: &[EpisodeRow], k: usize, stat: &str) -> ArrayRef {
    let integer = rows
        .first()
        .is_some_and(|r| r.stats[k].is_integer_stat(stat));
    if integer {
        let mut b = ListBuilder::new(Int64Builder::new()).with_field(Field::new(
            LIST_ITEM,
            DataType::Int64,
            true,
        ));
        for r in rows {
            for x in r.stats[k].values(stat) {
                b.values().append_value(x as i64);
            }
            b.append(true);
        }
        Arc::new(b.finish())
    } else {
        let mut b = ListBuilder::new(Float64Builder::new()).with_field(Field::new(
            LIST_ITEM,
            DataType::Float64,
            true,
        ));
        for r in rows {
            b.values().append_slice(&r.stats[k].values(stat));
            b.append(true);
        }
        Arc::new(b.finish())
    }
}

fn to_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// The planguard columns appended to `meta/episodes/` (LeRobot keeps unknown columns).
fn planguard_columns(rows: &[EpisodeRow]) -> Vec<(&'static str, ArrayRef)> {
    let m = || rows.iter().map(|r| r.source);
    let success = m()
        .map(|s| s.outcomes.iter().all(|o| o.success) && s.verdict != Some(DemoVerdict::Failure));
    vec![
        (
            "planguard.episode_index",
            int_col(m().map(|s| s.episode_index as i64)),
        ),
        ("planguard.kind", str_col(m().map(|s| s.kind.name()))),
        (
            "planguard.scenario",
            str_col(m().map(|s| s.scenario.as_str())),
        ),
        (
            "planguard.scenario_draw",
            Arc::new(StringArray::from(
                m().map(|s| to_json(&s.scenario_draw)).collect::<Vec<_>>(),
            )),
        ),
        (
            "planguard.seed",
            Arc::new(UInt64Array::from(m().map(|s| s.seed).collect::<Vec<_>>())),
        ),
        (
            "planguard.outcomes",
            Arc::new(StringArray::from(
                m().map(|s| to_json(&s.outcomes)).collect::<Vec<_>>(),
            )),
        ),
        (
            "planguard.n_actions",
            int_col(m().map(|s| s.outcomes.len() as i64)),
        ),
        (
            "planguard.n_failed",
            int_col(m().map(|s| s.outcomes.iter().filter(|o| !o.success).count() as i64)),
        ),
        (
            "planguard.success",
            Arc::new(BooleanArray::from(success.collect::<Vec<_>>())),
        ),
        (
            "planguard.verdict",
            Arc::new(StringArray::from(
                m().map(|s| s.verdict.map(DemoVerdict::name))
                    .collect::<Vec<_>>(),
            )),
        ),
        (
            "planguard.extra",
            Arc::new(StringArray::from(
                m().map(|s| to_json(&s.extra)).collect::<Vec<_>>(),
            )),
        ),
    ]
}

/// The `meta/episodes/` table: LeRobot's columns in its recorder's order (`episode_index`,
/// `tasks`, `length`, the data file and global frame range, `stats/<feature>/<stat>`, the
/// metadata file), then the planguard columns.
pub fn episodes_batch(features: &[Feature], rows: &[EpisodeRow]) -> Result<RecordBatch> {
    let mut cols: Vec<(String, ArrayRef)> = Vec::new();
    let mut push = |name: &str, a: ArrayRef| cols.push((name.to_string(), a));
    push("episode_index", int_col(0..rows.len() as i64));
    let mut tasks = ListBuilder::new(StringBuilder::new()).with_field(Field::new(
        LIST_ITEM,
        DataType::Utf8,
        true,
    ));
    for r in rows {
        tasks.values().append_value(&r.task);
        tasks.append(true);
    }
    push("tasks", Arc::new(tasks.finish()));
    push(
        "length",
        int_col(rows.iter().map(|r| r.to_index - r.from_index)),
    );
    push(
        "data/chunk_index",
        int_col(rows.iter().map(|r| r.chunk_index)),
    );
    push(
        "data/file_index",
        int_col(rows.iter().map(|r| r.file_index)),
    );
    push(
        "dataset_from_index",
        int_col(rows.iter().map(|r| r.from_index)),
    );
    push("dataset_to_index", int_col(rows.iter().map(|r| r.to_index)));
    for (k, f) in features.iter().enumerate() {
        for stat in STAT_NAMES {
            push(&format!("stats/{}/{stat}", f.name), list_col(rows, k, stat));
        }
    }
    push("meta/episodes/chunk_index", int_col(rows.iter().map(|_| 0)));
    push("meta/episodes/file_index", int_col(rows.iter().map(|_| 0)));
    for (name, a) in planguard_columns(rows) {
        push(name, a);
    }
    batch_of(cols)
}

fn batch_of(cols: Vec<(String, ArrayRef)>) -> Result<RecordBatch> {
    let fields: Vec<Field> = cols
        .iter()
        .map(|(n, a)| Field::new(n, a.data_type().clone(), true))
        .collect();
    let arrays = cols.into_iter().map(|(_, a)| a).collect();
    RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays).map_err(bad)
}

/// The pandas metadata that makes `pd.read_parquet` restore the task strings as the index,
/// as `pd.DataFrame({"task_index": ...}, index=tasks).to_parquet()` writes it (LeRobot looks
/// tasks up with `tasks.loc[task]` and `tasks.iloc[i].name`).
const TASKS_PANDAS_METADATA: &str = r#"{"index_columns": ["__index_level_0__"], "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}], "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null}, {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}], "creator": {"library": "pyarrow", "version": "planguard-data"}, "pandas_version": "2.2.3"}"#;

/// Writes `meta/tasks.parquet`: `task_index` and the task strings as the pandas index.
pub fn write_tasks(path: &Path, tasks: &[String]) -> Result<()> {
    let batch = batch_of(vec![
        ("task_index".into(), int_col(0..tasks.len() as i64)),
        (
            "__index_level_0__".into(),
            str_col(tasks.iter().map(String::as_str)),
        ),
    ])?;
    write_table(
        path,
        &batch,
        vec![("pandas".into(), TASKS_PANDAS_METADATA.to_string())],
    )
}
