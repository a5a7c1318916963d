//! The LeRobot v3.0 `features` of an exported planguard dataset, and `meta/info.json`.
//!
//! LeRobot describes every data column in `meta/info.json` (`dtype`, `shape`, `names`) and
//! builds its Hugging Face `datasets` schema from that: a feature of shape `[1]` is a scalar
//! column, a feature of shape `[n]` a fixed-size list (`get_hf_features_from_features` in
//! `src/lerobot/datasets/utils.py`). The recorder puts the user's features first and then
//! `timestamp, frame_index, episode_index, index, task_index` (`DEFAULT_FEATURES`).

use serde::Serialize;
use serde_json::{json, Value};

use super::Ordered;
use crate::info::DatasetInfo;

/// The `codebase_version` LeRobot writes and checks.
pub const LEROBOT_CODEBASE_VERSION: &str = "v3.0";

/// `info.json`'s `data_path` (`DEFAULT_DATA_PATH`).
pub const LEROBOT_DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";

/// Where the per-episode metadata lives (`DEFAULT_EPISODES_PATH`, chunk 0 file 0).
pub const LEROBOT_EPISODES_FILE: &str = "meta/episodes/chunk-000/file-000.parquet";

/// LeRobot's default `video_files_size_in_mb` (written although no video is exported).
const VIDEO_FILES_SIZE_IN_MB: u64 = 200;

/// Feature (and data column) names of the export.
pub mod names {
    /// The state vector (planguard's `observation.state`).
    pub const STATE: &str = "observation.state";
    /// The commands sent (planguard's `action`); absent when the dataset has no commands.
    pub const ACTION: &str = "action";
    /// planguard's visible `action_label`: an index into the source's `action_labels`, -1 =
    /// unlabelled.
    pub const ACTION_LABEL: &str = "planguard.action_label";
    /// planguard's `stage`: 0 start, 1 middle, 2 end, -1 unlabelled.
    pub const STAGE: &str = "planguard.stage";
    /// planguard's hidden `truth.action_label` (demos only): for scoring, never a model input.
    pub const TRUTH_LABEL: &str = "planguard.truth.action_label";
    /// Seconds since the episode start.
    pub const TIMESTAMP: &str = "timestamp";
    /// Frame within the episode.
    pub const FRAME_INDEX: &str = "frame_index";
    /// The episode's index in the export (0..N, in the source's index order).
    pub const EPISODE_INDEX: &str = "episode_index";
    /// The frame's index in the whole export (0..total_frames).
    pub const INDEX: &str = "index";
    /// Index into `meta/tasks.parquet`.
    pub const TASK_INDEX: &str = "task_index";
}

/// How a feature's values are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// `float32`.
    Float32,
    /// `int64`.
    Int64,
}

impl Dtype {
    /// The name LeRobot (and numpy) use.
    pub fn name(self) -> &'static str {
        match self {
            Dtype::Float32 => "float32",
            Dtype::Int64 => "int64",
        }
    }
}

/// One entry of `info.json`'s `features`.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    /// The feature and column name.
    pub name: &'static str,
    /// Storage type.
    pub dtype: Dtype,
    /// Entries per frame (`shape` is `[dim]`).
    pub dim: usize,
    /// Names of the entries, or `None` (`null`) for the index-like scalars.
    pub names: Option<Vec<String>>,
}

impl Feature {
    /// Whether the column is a fixed-size list (shape `[n]`, n != 1) rather than a scalar.
    pub fn is_list(&self) -> bool {
        self.dim != 1
    }

    fn scalar(name: &'static str, dtype: Dtype) -> Feature {
        Feature {
            name,
            dtype,
            dim: 1,
            names: None,
        }
    }
}

/// The features of the export of a dataset described by `info`, in column order.
pub fn features(info: &DatasetInfo) -> Vec<Feature> {
    let mut f = vec![Feature {
        name: names::STATE,
        dtype: Dtype::Float32,
        dim: info.state_dim(),
        names: Some(info.state_names.clone()),
    }];
    if info.command_dim() > 0 {
        f.push(Feature {
            name: names::ACTION,
            dtype: Dtype::Float32,
            dim: info.command_dim(),
            names: Some(info.command_names.clone()),
        });
    }
    f.push(Feature::scalar(names::ACTION_LABEL, Dtype::Int64));
    f.push(Feature::scalar(names::STAGE, Dtype::Int64));
    if info.truth_labels {
        f.push(Feature::scalar(names::TRUTH_LABEL, Dtype::Int64));
    }
    f.push(Feature::scalar(names::TIMESTAMP, Dtype::Float32));
    for n in [
        names::FRAME_INDEX,
        names::EPISODE_INDEX,
        names::INDEX,
        names::TASK_INDEX,
    ] {
        f.push(Feature::scalar(n, Dtype::Int64));
    }
    f
}

#[derive(Serialize)]
struct FeatureJson {
    dtype: &'static str,
    shape: [usize; 1],
    names: Option<Vec<String>>,
}

/// `meta/info.json`, keys in the order LeRobot's `create_empty_dataset_info` writes them.
#[derive(Serialize)]
pub(crate) struct InfoJson {
    codebase_version: &'static str,
    robot_type: String,
    total_episodes: u64,
    total_frames: u64,
    total_tasks: u64,
    chunks_size: u64,
    data_files_size_in_mb: u64,
    video_files_size_in_mb: u64,
    fps: u64,
    splits: Ordered<String>,
    data_path: &'static str,
    video_path: Option<&'static str>,
    features: Ordered<FeatureJson>,
}

/// The totals and settings `info.json` records besides the features.
pub(crate) struct InfoTotals {
    pub robot_type: String,
    pub fps: u64,
    pub episodes: u64,
    pub frames: u64,
    pub tasks: u64,
    pub chunks_size: u64,
    pub data_files_size_in_mb: u64,
}

impl InfoJson {
    /// `info.json` for `features` and `t`; `video_path` is null (no videos are exported) and
    /// the one split is `train` = all episodes, as LeRobot's recorder writes.
    pub fn new(features: &[Feature], t: InfoTotals) -> InfoJson {
        InfoJson {
            codebase_version: LEROBOT_CODEBASE_VERSION,
            robot_type: t.robot_type,
            total_episodes: t.episodes,
            total_frames: t.frames,
            total_tasks: t.tasks,
            chunks_size: t.chunks_size,
            data_files_size_in_mb: t.data_files_size_in_mb,
            video_files_size_in_mb: VIDEO_FILES_SIZE_IN_MB,
            fps: t.fps,
            splits: Ordered(vec![("train".into(), format!("0:{}", t.episodes))]),
            data_path: LEROBOT_DATA_PATH,
            video_path: None,
            features: Ordered(
                features
                    .iter()
                    .map(|f| {
                        let j = FeatureJson {
                            dtype: f.dtype.name(),
                            shape: [f.dim],
                            names: f.names.clone(),
                        };
                        (f.name.to_string(), j)
                    })
                    .collect(),
            ),
        }
    }
}

/// The `huggingface` key-value metadata of a data file: the `datasets` features (format of
/// datasets 4, which LeRobot 0.4.4 requires), so `datasets.load_dataset("parquet", ...)` gets
/// the same schema LeRobot does.
pub fn hf_metadata(features: &[Feature]) -> String {
    let f = Ordered(
        features
            .iter()
            .map(|f| {
                let value = json!({"dtype": f.dtype.name(), "_type": "Value"});
                let v: Value = if f.is_list() {
                    // serde_json sorts object keys; the order does not matter to `datasets`.
                    json!({"feature": value, "length": f.dim, "_type": "List"})
                } else {
                    value
                };
                (f.name.to_string(), v)
            })
            .collect(),
    );
    let wrapped = Ordered(vec![(
        "info".to_string(),
        Ordered(vec![("features".to_string(), f)]),
    )]);
    serde_json::to_string(&wrapped).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(commands: usize, truth: bool) -> DatasetInfo {
        DatasetInfo::new(
            "fetch",
            10.0,
            vec!["x".into(), "y".into()],
            (0..commands).map(|i| format!("c{i}")).collect(),
        )
        .with_truth_labels(truth)
    }

    #[test]
    fn user_features_come_first_then_lerobots_defaults() {
        let f = features(&info(2, true));
        let n: Vec<&str> = f.iter().map(|f| f.name).collect();
        assert_eq!(
            n,
            [
                "observation.state",
                "action",
                "planguard.action_label",
                "planguard.stage",
                "planguard.truth.action_label",
                "timestamp",
                "frame_index",
                "episode_index",
                "index",
                "task_index"
            ]
        );
        assert!(f[0].is_list() && !f[5].is_list());
    }

    #[test]
    fn no_commands_means_no_action_feature() {
        let f = features(&info(0, false));
        assert!(f.iter().all(|f| f.name != names::ACTION));
        assert!(f.iter().all(|f| f.name != names::TRUTH_LABEL));
    }

    #[test]
    fn one_entry_features_are_scalar_columns_as_in_lerobot() {
        let mut i = info(1, false);
        i.state_names = vec!["only".into()];
        let f = features(&i);
        assert!(!f[0].is_list() && !f[1].is_list());
        assert!(
            hf_metadata(&f).contains(r#""observation.state":{"_type":"Value","dtype":"float32"}"#)
        );
    }
}
