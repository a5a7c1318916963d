//! Export to the LeRobot v3.0 dataset layout (`planguard data export DIR --lerobot OUT`), so
//! a planguard dataset loads with `lerobot.datasets.lerobot_dataset.LeRobotDataset`.
//!
//! The layout, schemas and statistics follow LeRobot's source, read at the v0.4.4 release
//! (commit 8fff0fde7c79f23a93d845d1a50e985de01f8b8a: `src/lerobot/datasets/utils.py`,
//! `lerobot_dataset.py`, `compute_stats.py`, `v30/convert_dataset_v21_to_v30.py`) and checked
//! against main at 7427f31801f944f5ec9ce53cda02862ce7d1638b (2026-08-23), which has the same
//! layout. docs/dataset.md ("LeRobot export") lists every file and the mapping of planguard's
//! labels and outcomes.
//!
//! ```text
//! OUT/meta/info.json                              codebase_version v3.0, features, totals
//! OUT/meta/stats.json                             per feature: min max mean std count q01..q99
//! OUT/meta/tasks.parquet                          task_index, the task strings as pandas index
//! OUT/meta/episodes/chunk-000/file-000.parquet    one row per episode, with per-episode stats
//! OUT/meta/planguard.json                         the source's info and fingerprint
//! OUT/data/chunk-000/file-000.parquet             many episodes per file, ...
//! ```

mod features;
mod stats;
mod tables;

use std::path::{Path, PathBuf};

use serde::{Serialize, Serializer};

pub use self::features::{
    features, names, Dtype, Feature, LEROBOT_CODEBASE_VERSION, LEROBOT_DATA_PATH,
    LEROBOT_EPISODES_FILE,
};
use self::features::{hf_metadata, InfoJson, InfoTotals};
use self::stats::FeatureStats;
use self::tables::{EpisodeRow, ParquetBuffer, Values};
use crate::dataset::Dataset;
use crate::episode::{stage_column, Episode};
use crate::error::{DataError, Result};
use crate::fsutil;

/// LeRobot's default timestamp tolerance (`tolerance_s`): frames whose timestamp is further
/// than this from `frame_index / fps` are counted in [`LeRobotReport::off_grid_frames`].
pub const LEROBOT_TOLERANCE_S: f64 = 1e-4;

/// A JSON object whose keys keep their insertion order (serde_json's map sorts them), so the
/// written files read like LeRobot's.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Ordered<T>(pub Vec<(String, T)>);

impl<T: Serialize> Serialize for Ordered<T> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// Settings of the export that LeRobot records in `info.json`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeRobotOptions {
    /// A data file is closed before it would pass this size (`data_files_size_in_mb`,
    /// LeRobot's default 100), estimated from the uncompressed row size.
    pub data_files_size_in_mb: u64,
    /// Files per `data/chunk-NNN/` folder (`chunks_size`, LeRobot's default 1000).
    pub chunks_size: u64,
}

impl Default for LeRobotOptions {
    fn default() -> Self {
        LeRobotOptions {
            data_files_size_in_mb: 100,
            chunks_size: 1000,
        }
    }
}

/// What [`export_lerobot`] wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct LeRobotReport {
    /// The export folder.
    pub out: PathBuf,
    /// Episodes written (all of the source's).
    pub episodes: u64,
    /// Frames written.
    pub frames: u64,
    /// Distinct tasks (`meta/tasks.parquet` rows).
    pub tasks: u64,
    /// The data files, relative to `out`, in order.
    pub data_files: Vec<String>,
    /// Frames whose timestamp is not `frame_index / fps` within [`LEROBOT_TOLERANCE_S`]
    /// (imported logs with their own clock); LeRobot's `delta_timestamps` assume the grid.
    pub off_grid_frames: u64,
}

/// Writes `ds` in the LeRobot v3.0 layout into the new folder `out`.
///
/// `out` must not exist or be empty ([`DataError::ExportExists`] otherwise). Everything is
/// written into a hidden sibling folder that is renamed to `out` at the end, so an interrupted
/// or failed export leaves no partial `out`. Episodes are renumbered 0..N in the source's
/// index order (LeRobot looks episodes up by position); the source index is kept in
/// `planguard.episode_index`. The output depends only on the source's content: the same
/// dataset gives the same bytes.
pub fn export_lerobot(ds: &Dataset, out: &Path, opts: &LeRobotOptions) -> Result<LeRobotReport> {
    check_output(out)?;
    let fps = integer_fps(ds)?;
    if ds.is_empty() {
        return Err(DataError::EmptyDataset {
            path: ds.dir().to_path_buf(),
            detail: "no episodes to export".into(),
        });
    }
    if opts.data_files_size_in_mb == 0 || opts.chunks_size == 0 {
        return Err(DataError::InvalidArgument(
            "data_files_size_in_mb and chunks_size must be at least 1".into(),
        ));
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "lerobot".into());
    let staged = fsutil::staged_dir(out, &format!("{name}.lerobot"))?;
    let mut report = write_export(ds, staged.path(), fps, opts)?;
    staged.commit()?;
    report.out = out.to_path_buf();
    Ok(report)
}

/// Refuses an existing non-empty (or non-folder) `out`.
fn check_output(out: &Path) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    let mut entries = std::fs::read_dir(out).map_err(|e| DataError::io(out, e))?;
    if entries.next().is_some() {
        return Err(DataError::ExportExists {
            path: out.to_path_buf(),
        });
    }
    Ok(())
}

/// LeRobot stores `fps` as an integer (`int(info["fps"])` in its converter).
fn integer_fps(ds: &Dataset) -> Result<u64> {
    let fps = ds.info().fps;
    if fps.is_finite() && fps >= 1.0 && fps.fract() == 0.0 && fps <= u32::MAX as f64 {
        return Ok(fps as u64);
    }
    Err(DataError::LeRobotExport {
        path: ds.dir().join("meta").join("info.json"),
        problem: format!(
            "fps is {fps}, but LeRobot v3.0 records fps as a whole number of frames per second"
        ),
    })
}

/// The data files being written: which one is open and how full it is.
struct DataFiles<'a> {
    root: &'a Path,
    features: &'a [Feature],
    opts: &'a LeRobotOptions,
    /// (chunk, file) of the open file.
    at: (u64, u64),
    open: Option<ParquetBuffer>,
    bytes: u64,
    written: Vec<String>,
}

impl<'a> DataFiles<'a> {
    fn relative(&self) -> String {
        format!("data/chunk-{:03}/file-{:03}.parquet", self.at.0, self.at.1)
    }

    /// Bytes of one frame in memory (the size estimate).
    fn frame_bytes(&self) -> u64 {
        self.features
            .iter()
            .map(|f| {
                let w = match f.dtype {
                    Dtype::Float32 => 4,
                    Dtype::Int64 => 8,
                };
                (w * f.dim) as u64
            })
            .sum()
    }

    /// Where the next episode of `frames` frames goes: the open file, unless it would reach
    /// the size limit (then the next file, the next chunk after `chunks_size` files), as
    /// LeRobot's `_save_episode_data` decides.
    fn place(&mut self, frames: usize) -> Result<(u64, u64)> {
        let add = self.frame_bytes() * frames as u64;
        let limit = self.opts.data_files_size_in_mb * 1024 * 1024;
        if self.open.is_some() && self.bytes + add >= limit {
            self.close()?;
            self.at = if self.at.1 + 1 == self.opts.chunks_size {
                (self.at.0 + 1, 0)
            } else {
                (self.at.0, self.at.1 + 1)
            };
        }
        if self.open.is_none() {
            let kv = vec![("huggingface".to_string(), hf_metadata(self.features))];
            self.open = Some(ParquetBuffer::new(tables::data_schema(self.features), kv)?);
            self.bytes = 0;
        }
        self.bytes += add;
        Ok(self.at)
    }

    fn write(&mut self, batch: &arrow_array::RecordBatch) -> Result<()> {
        match &mut self.open {
            Some(b) => b.write(batch),
            None => Err(DataError::InvalidArgument("no open data file".into())),
        }
    }

    fn close(&mut self) -> Result<()> {
        if let Some(b) = self.open.take() {
            let rel = self.relative();
            b.finish_to(&self.root.join(&rel))?;
            self.written.push(rel);
        }
        Ok(())
    }
}

/// One episode's columns, in feature order.
fn episode_values(
    ep: &Episode,
    features: &[Feature],
    episode_index: i64,
    first_index: i64,
    task_index: i64,
) -> Vec<Values> {
    let n = ep.len() as i64;
    let labels = |v: &[i32]| Values::I64(v.iter().map(|&l| i64::from(l)).collect());
    features
        .iter()
        .map(|f| match f.name {
            names::STATE => Values::F32(ep.states.clone()),
            names::ACTION => Values::F32(ep.commands.clone()),
            names::ACTION_LABEL => labels(&ep.labels),
            names::STAGE => Values::I64(
                ep.stages
                    .iter()
                    .map(|&s| i64::from(stage_column(s)))
                    .collect(),
            ),
            names::TRUTH_LABEL => labels(ep.truth_labels.as_deref().unwrap_or(&[])),
            names::TIMESTAMP => Values::F32(ep.timestamps.clone()),
            names::FRAME_INDEX => Values::I64((0..n).collect()),
            names::EPISODE_INDEX => Values::I64(vec![episode_index; n as usize]),
            names::INDEX => Values::I64((first_index..first_index + n).collect()),
            _ => Values::I64(vec![task_index; n as usize]),
        })
        .collect()
}

fn off_grid(ep: &Episode, fps: u64) -> u64 {
    ep.timestamps
        .iter()
        .enumerate()
        .filter(|(t, &ts)| (f64::from(ts) - *t as f64 / fps as f64).abs() > LEROBOT_TOLERANCE_S)
        .count() as u64
}

/// Writes the whole export into `root` (the staging folder).
fn write_export(
    ds: &Dataset,
    root: &Path,
    fps: u64,
    opts: &LeRobotOptions,
) -> Result<LeRobotReport> {
    let info = ds.info();
    let feats = features(info);
    let mut tasks: Vec<String> = Vec::new();
    for m in ds.episodes() {
        if !tasks.contains(&m.task) {
            tasks.push(m.task.clone());
        }
    }
    let mut files = DataFiles {
        root,
        features: &feats,
        opts,
        at: (0, 0),
        open: None,
        bytes: 0,
        written: Vec::new(),
    };
    let mut rows = Vec::with_capacity(ds.len());
    let (mut frames, mut off) = (0i64, 0u64);
    for (k, m) in ds.episodes().iter().enumerate() {
        let ep = ds.read_episode(m.episode_index)?;
        let task_index = tasks.iter().position(|t| *t == m.task).unwrap_or(0) as i64;
        let values = episode_values(&ep, &feats, k as i64, frames, task_index);
        let stats = feats
            .iter()
            .zip(&values)
            .map(|(f, v)| FeatureStats::of_frames(&v.to_f64(), f.dim, f.dtype == Dtype::Int64))
            .collect();
        let (chunk, file) = files.place(ep.len())?;
        files.write(&tables::data_batch(&feats, &values, ep.len())?)?;
        rows.push(EpisodeRow {
            source: m,
            task: m.task.clone(),
            chunk_index: chunk as i64,
            file_index: file as i64,
            from_index: frames,
            to_index: frames + ep.len() as i64,
            stats,
        });
        frames += ep.len() as i64;
        off += off_grid(&ep, fps);
    }
    files.close()?;
    let meta = root.join("meta");
    tables::write_table(
        &root.join(LEROBOT_EPISODES_FILE),
        &tables::episodes_batch(&feats, &rows)?,
        Vec::new(),
    )?;
    tables::write_tasks(&meta.join("tasks.parquet"), &tasks)?;
    write_stats(&meta.join("stats.json"), &feats, &rows)?;
    let totals = InfoTotals {
        robot_type: info.robot.clone(),
        fps,
        episodes: rows.len() as u64,
        frames: frames as u64,
        tasks: tasks.len() as u64,
        chunks_size: opts.chunks_size,
        data_files_size_in_mb: opts.data_files_size_in_mb,
    };
    write_json(&meta.join("info.json"), &InfoJson::new(&feats, totals))?;
    write_sidecar(&meta.join("planguard.json"), ds)?;
    Ok(LeRobotReport {
        out: root.to_path_buf(),
        episodes: rows.len() as u64,
        frames: frames as u64,
        tasks: tasks.len() as u64,
        data_files: files.written,
        off_grid_frames: off,
    })
}

/// `meta/stats.json`: each feature's per-episode statistics aggregated (see
/// [`stats`](self::stats)).
fn write_stats(path: &Path, feats: &[Feature], rows: &[EpisodeRow]) -> Result<()> {
    let all = Ordered(
        feats
            .iter()
            .enumerate()
            .filter_map(|(k, f)| {
                let parts: Vec<FeatureStats> = rows.iter().map(|r| r.stats[k].clone()).collect();
                FeatureStats::aggregate(&parts).map(|s| (f.name.to_string(), s.to_json()))
            })
            .collect(),
    );
    write_json(path, &all)
}

/// `meta/planguard.json`: what LeRobot has no place for (the label and stage names the
/// `planguard.*` features index into, the source's full `info.json`), and the source's content
/// fingerprint. LeRobot ignores the file.
fn write_sidecar(path: &Path, ds: &Dataset) -> Result<()> {
    #[derive(Serialize)]
    struct Sidecar<'a> {
        exported_by: String,
        lerobot_reference: &'static str,
        source_fingerprint: String,
        action_labels: &'a [String],
        stages: &'a [String],
        source_info: &'a crate::info::DatasetInfo,
    }
    write_json(
        path,
        &Sidecar {
            exported_by: format!("planguard-data {}", env!("CARGO_PKG_VERSION")),
            lerobot_reference: "huggingface/lerobot v0.4.4 (8fff0fde7c79f23a93d845d1a50e985de01f8b8a), codebase_version v3.0",
            source_fingerprint: ds.fingerprint()?,
            action_labels: &ds.info().action_labels,
            stages: &ds.info().stages,
            source_info: ds.info(),
        },
    )
}

/// Writes JSON indented by four spaces, as LeRobot's `write_json` (`json.dump(indent=4)`).
fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let mut buf = Vec::new();
    let fmt = serde_json::ser::PrettyFormatter::with_indent(b"    ");
    let mut ser = serde_json::Serializer::with_formatter(&mut buf, fmt);
    v.serialize(&mut ser).map_err(|e| DataError::Json {
        path: path.to_path_buf(),
        row: None,
        message: e.to_string(),
    })?;
    fsutil::write_atomic(path, &buf)
}
