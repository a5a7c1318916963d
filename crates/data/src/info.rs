//! `meta/info.json`: what a dataset holds and how its files are laid out.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// The format version written by this crate. Readers refuse other major versions.
pub const FORMAT_VERSION: &str = "planguard-dataset/1.0";

/// The paper's four action labels of the pick-and-place task (section 4.1).
pub const DEFAULT_ACTION_LABELS: [&str; 4] = ["move", "pick", "transport", "place"];

/// Stage names in stage-index order: the thirds of every action fragment.
pub const STAGE_NAMES: [&str; 3] = planguard_vocab::Stage::NAMES;

/// How many episodes share one `data/chunk-NNN/` folder (as in LeRobot v2).
pub const DEFAULT_CHUNKS_SIZE: u64 = 1000;

/// The contents of `meta/info.json`.
///
/// It fixes everything that two datasets must share to be appended to or merged with each other
/// (fps, robot, state and command names in order, action labels, stages), and records totals so
/// that `planguard data validate` can detect missing or extra episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    /// Always [`FORMAT_VERSION`] for datasets written by this crate.
    pub format_version: String,
    /// Frames per second: `timestamp = frame_index / fps` for recorded data.
    pub fps: f64,
    /// Free-form robot name (for example `fetch`), so data from different robots is not mixed.
    pub robot: String,
    /// Names of the `observation.state` entries, in column order.
    pub state_names: Vec<String>,
    /// Names of the `action` entries (the commands sent to the robot), in column order.
    pub command_names: Vec<String>,
    /// The action label set; `action_label` values index into it.
    pub action_labels: Vec<String>,
    /// Stage names; `stage` values index into it. Always [`STAGE_NAMES`].
    pub stages: Vec<String>,
    /// Whether data files carry the `truth.action_label` column (demonstration datasets).
    pub truth_labels: bool,
    /// Number of episodes listed in `meta/episodes.parquet`.
    pub total_episodes: u64,
    /// Sum of all episode lengths.
    pub total_frames: u64,
    /// Episodes per `data/chunk-NNN/` folder.
    pub chunks_size: u64,
    /// Where an episode's data file lives, relative to the dataset folder (documentation only;
    /// the layout is fixed: `data/chunk-{chunk:03}/episode_{episode_index:06}.parquet`).
    pub data_path: String,
}

impl DatasetInfo {
    /// Starts the description of a new, empty dataset with the paper's label set and stages.
    ///
    /// Use struct update syntax or the `with_*` methods for the rest.
    pub fn new(
        robot: impl Into<String>,
        fps: f64,
        state_names: Vec<String>,
        command_names: Vec<String>,
    ) -> Self {
        DatasetInfo {
            format_version: FORMAT_VERSION.to_string(),
            fps,
            robot: robot.into(),
            state_names,
            command_names,
            action_labels: DEFAULT_ACTION_LABELS
                .iter()
                .map(|s| s.to_string())
                .collect(),
            stages: STAGE_NAMES.iter().map(|s| s.to_string()).collect(),
            truth_labels: false,
            total_episodes: 0,
            total_frames: 0,
            chunks_size: DEFAULT_CHUNKS_SIZE,
            data_path: "data/chunk-{chunk:03}/episode_{episode_index:06}.parquet".to_string(),
        }
    }

    /// Replaces the action label set (for tasks other than the paper's pick-and-place).
    pub fn with_action_labels(mut self, labels: Vec<String>) -> Self {
        self.action_labels = labels;
        self
    }

    /// Declares whether episodes carry hidden ground-truth labels (`truth.action_label`).
    pub fn with_truth_labels(mut self, truth: bool) -> Self {
        self.truth_labels = truth;
        self
    }

    /// Width of `observation.state`.
    pub fn state_dim(&self) -> usize {
        self.state_names.len()
    }

    /// Width of `action`.
    pub fn command_dim(&self) -> usize {
        self.command_names.len()
    }

    /// Index of a label name in the label set, if it is known.
    pub fn label_index(&self, name: &str) -> Option<usize> {
        self.action_labels.iter().position(|l| l == name)
    }

    /// The name of a label index (`None` for [`crate::UNLABELLED`] or an index out of range).
    pub fn label_name(&self, label: i32) -> Option<&str> {
        usize::try_from(label)
            .ok()
            .and_then(|i| self.action_labels.get(i))
            .map(String::as_str)
    }

    /// The data file of an episode, relative to the dataset folder.
    pub fn episode_path(&self, episode_index: u64) -> std::path::PathBuf {
        let chunk = episode_index / self.chunks_size.max(1);
        Path::new("data")
            .join(format!("chunk-{chunk:03}"))
            .join(format!("episode_{episode_index:06}.parquet"))
    }

    /// Checks that the description is usable; `path` is only used in the error message.
    pub fn check(&self, path: &Path) -> Result<()> {
        let bad = |problem: String| DataError::InvalidInfo {
            path: path.to_path_buf(),
            problem,
        };
        let major = |v: &str| v.split('.').next().unwrap_or("").to_string();
        if major(&self.format_version) != major(FORMAT_VERSION) {
            return Err(bad(format!(
                "format_version {:?} is not supported (this build reads {FORMAT_VERSION:?})",
                self.format_version
            )));
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(bad(format!(
                "fps must be a positive number, got {}",
                self.fps
            )));
        }
        if self.state_names.is_empty() {
            return Err(bad(
                "state_names is empty: a dataset needs at least one state feature".into(),
            ));
        }
        if self.action_labels.is_empty() {
            return Err(bad("action_labels is empty".into()));
        }
        if self.chunks_size == 0 {
            return Err(bad("chunks_size must be at least 1".into()));
        }
        if self.stages != STAGE_NAMES {
            return Err(bad(format!(
                "stages must be {STAGE_NAMES:?}, got {:?}",
                self.stages
            )));
        }
        for (what, names) in [
            ("state_names", &self.state_names),
            ("command_names", &self.command_names),
            ("action_labels", &self.action_labels),
        ] {
            let mut sorted: Vec<&String> = names.iter().collect();
            sorted.sort();
            if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
                return Err(bad(format!("{what} lists {:?} twice", w[0])));
            }
            if let Some(n) = names.iter().find(|n| n.is_empty()) {
                return Err(bad(format!("{what} holds an empty name {n:?}")));
            }
        }
        Ok(())
    }

    /// Returns the first field in which `other` (found at `other_path`) differs from `self` in a
    /// way that forbids appending or merging; totals and the truth flag may differ.
    pub fn compatible_with(&self, other: &DatasetInfo, other_path: &Path) -> Result<()> {
        let diff = |field: &str, expected: String, found: String| DataError::Incompatible {
            path: other_path.to_path_buf(),
            field: field.to_string(),
            expected,
            found,
        };
        if self.fps.to_bits() != other.fps.to_bits() {
            return Err(diff("fps", self.fps.to_string(), other.fps.to_string()));
        }
        if self.robot != other.robot {
            return Err(diff("robot", self.robot.clone(), other.robot.clone()));
        }
        for (field, a, b) in [
            ("state_names", &self.state_names, &other.state_names),
            ("command_names", &self.command_names, &other.command_names),
            ("action_labels", &self.action_labels, &other.action_labels),
            ("stages", &self.stages, &other.stages),
        ] {
            if a != b {
                // The first difference, not both whole lists (forty-odd names each).
                let i = a.iter().zip(b).take_while(|(x, y)| x == y).count();
                let at = |v: &[String]| {
                    format!(
                        "{} names, at position {} {}",
                        v.len(),
                        i + 1,
                        v.get(i).map_or("none".to_string(), |n| format!("`{n}`"))
                    )
                };
                return Err(diff(field, at(a), at(b)));
            }
        }
        if self.chunks_size != other.chunks_size {
            return Err(diff(
                "chunks_size",
                self.chunks_size.to_string(),
                other.chunks_size.to_string(),
            ));
        }
        Ok(())
    }

    /// Reads and checks `meta/info.json` of the dataset folder `dir`.
    pub fn read(dir: &Path) -> Result<DatasetInfo> {
        let path = dir.join("meta").join("info.json");
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(DataError::MissingFile {
                    path,
                    what: "dataset description; is this a dataset folder?".into(),
                })
            }
            Err(e) => return Err(DataError::io(path, e)),
        };
        let info: DatasetInfo = serde_json::from_str(&text).map_err(|e| DataError::Json {
            path: path.clone(),
            row: None,
            message: e.to_string(),
        })?;
        info.check(&path)?;
        Ok(info)
    }

    /// Writes `meta/info.json` of the dataset folder `dir` atomically (temp file and rename).
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join("meta").join("info.json");
        let mut text = serde_json::to_string_pretty(self).map_err(|e| DataError::Json {
            path: path.clone(),
            row: None,
            message: e.to_string(),
        })?;
        text.push('\n');
        crate::fsutil::write_atomic(&path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> DatasetInfo {
        DatasetInfo::new(
            "fetch",
            10.0,
            vec!["x".into(), "y".into()],
            vec!["v".into()],
        )
    }

    #[test]
    fn check_rejects_duplicate_and_bad_fps() {
        let p = Path::new("meta/info.json");
        assert!(info().check(p).is_ok());
        let mut dup = info();
        dup.state_names.push("x".into());
        assert!(matches!(dup.check(p), Err(DataError::InvalidInfo { .. })));
        let mut fps = info();
        fps.fps = f64::NAN;
        assert!(fps.check(p).is_err());
    }

    #[test]
    fn compatibility_names_the_field() {
        let mut other = info();
        other.fps = 20.0;
        match info().compatible_with(&other, Path::new("out")) {
            Err(DataError::Incompatible { field, .. }) => assert_eq!(field, "fps"),
            r => panic!("expected Incompatible, got {r:?}"),
        }
        let mut totals = info();
        totals.total_frames = 99;
        totals.truth_labels = true;
        assert!(info().compatible_with(&totals, Path::new("out")).is_ok());
    }

    #[test]
    fn label_names_round_trip() {
        let i = info();
        assert_eq!(i.label_name(2), Some("transport"));
        assert_eq!(i.label_name(-1), None);
        assert_eq!(i.label_name(4), None);
        assert_eq!(i.label_index("place"), Some(3));
    }

    #[test]
    fn episode_paths_are_chunked() {
        let i = info();
        assert_eq!(
            i.episode_path(1234),
            Path::new("data/chunk-001/episode_001234.parquet")
        );
    }
}
