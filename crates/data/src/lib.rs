//! Episode datasets for planguard: a LeRobot-style Parquet folder layout, its reader, writer,
//! validator and merger, and CSV import/export.
//!
//! The paper learns from random robot executions labelled per step by a supervisor (D_M) and
//! from a few user demonstrations (unlabelled until segmented into D_N). Both live in the same
//! format, documented in `docs/dataset.md`:
//!
//! ```text
//! DIR/meta/info.json                               DatasetInfo
//! DIR/meta/episodes.parquet                        one EpisodeMeta per row
//! DIR/data/chunk-000/episode_000000.parquet        one step per row
//! ```
//!
//! Writing is streaming and resumable ([`DatasetWriter`]), reading is lazy ([`Dataset`]),
//! [`validate`] lists every problem, [`merge`] joins shards, [`import_csv`] / [`export_csv`]
//! connect to other tools, [`import_mcap`] / [`export_mcap`] read and write ROS 2 logs (MCAP),
//! [`export_lerobot`] writes the LeRobot v3.0 layout. The crate does
//! not know the simulator or any ML library.

mod checksum;
mod csv;
mod dataset;
mod episode;
mod error;
mod fsutil;
mod import;
mod info;
mod lerobot;
mod lock;
mod merge;
mod parquet_io;
mod process;
mod ros2;
mod writer;

pub use crate::checksum::fnv1a64;
pub use crate::csv::{export_csv, import_csv, read_csv, CsvImport};
pub use crate::dataset::{
    validate, Dataset, DatasetSummary, OutcomeCounts, Problem, ValidationReport,
};
pub use crate::episode::{
    compute_stages, demo_episode_index, label_runs, ActionOutcome, DemoVerdict, Episode,
    EpisodeBuilder, EpisodeKind, EpisodeMeta, LabeledSpan, Span, Stage, UNLABELLED,
};
pub use crate::error::{DataError, Result};
pub use crate::import::ImportReport;
pub use crate::info::{
    DatasetInfo, DEFAULT_ACTION_LABELS, DEFAULT_CHUNKS_SIZE, FORMAT_VERSION, STAGE_NAMES,
};
pub use crate::lerobot::{
    export_lerobot, features as lerobot_features, names as lerobot_names, Dtype as LeRobotDtype,
    Feature as LeRobotFeature, LeRobotOptions, LeRobotReport, LEROBOT_CODEBASE_VERSION,
    LEROBOT_DATA_PATH, LEROBOT_EPISODES_FILE, LEROBOT_TOLERANCE_S,
};
pub use crate::lock::{is_running as process_running, FolderLock, LockHolder, LOCK_FILE};
pub use crate::merge::{merge, merge_shards, MergeReport};
pub use crate::parquet_io::{
    columns, data_schema, episodes_schema, read_episode_file, EPISODE_META_KEY,
};
pub use crate::process::cpu_seconds as process_cpu_seconds;
pub use crate::ros2::{
    export_mcap, import_mcap, MappingEntry, McapExportReport, McapImport, McapMapping,
};
pub use crate::writer::{DatasetWriter, DEFAULT_FLUSH_EVERY};
