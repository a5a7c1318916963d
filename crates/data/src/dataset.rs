//! Reading datasets: open, list, read episodes, summarise, validate.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::checksum::Fnv1a64;
use crate::episode::{Episode, EpisodeMeta, UNLABELLED};
use crate::error::{DataError, Result};
use crate::fsutil;
use crate::info::DatasetInfo;
use crate::parquet_io::{read_episode_verified, read_episodes_table, read_file};
use crate::writer::list_data_files;

/// An opened dataset folder: its description and episode list, with episodes read on demand.
#[derive(Debug, Clone)]
pub struct Dataset {
    dir: PathBuf,
    info: DatasetInfo,
    episodes: Vec<EpisodeMeta>,
    /// Each data file's checksum as recorded when written, by episode index.
    checksums: BTreeMap<u64, String>,
}

impl Dataset {
    /// Opens the dataset at `dir`: reads `meta/info.json` and `meta/episodes.parquet`.
    /// Data files are only read by [`Dataset::read_episode`] and friends.
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset> {
        let dir = dir.as_ref().to_path_buf();
        let info = DatasetInfo::read(&dir)?;
        let table = dir.join("meta").join("episodes.parquet");
        let (episodes, checksums) = read_episodes_table(&table)?;
        for w in episodes.windows(2) {
            if w[1].episode_index <= w[0].episode_index {
                return Err(DataError::Schema {
                    path: table.clone(),
                    column: "episode_index".into(),
                    problem: format!(
                        "not strictly increasing ({} after {})",
                        w[1].episode_index, w[0].episode_index
                    ),
                });
            }
        }
        Ok(Dataset {
            dir,
            info,
            episodes,
            checksums,
        })
    }

    /// The dataset folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The dataset description (`meta/info.json`).
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    /// Metadata of every episode, sorted by index.
    pub fn episodes(&self) -> &[EpisodeMeta] {
        &self.episodes
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Whether the dataset holds no episodes.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// Total number of frames over all episodes.
    pub fn total_frames(&self) -> u64 {
        self.episodes.iter().map(|m| m.length as u64).sum()
    }

    /// Metadata of episode `index`, if present.
    pub fn episode_meta(&self, index: u64) -> Option<&EpisodeMeta> {
        self.episodes
            .binary_search_by_key(&index, |m| m.episode_index)
            .ok()
            .map(|i| &self.episodes[i])
    }

    /// The data file of episode `index`.
    pub fn episode_path(&self, index: u64) -> PathBuf {
        self.dir.join(self.info.episode_path(index))
    }

    /// The checksum of episode `index`'s data file as recorded when it was written (`None`
    /// for datasets written before checksums were recorded).
    pub fn data_checksum(&self, index: u64) -> Option<&str> {
        self.checksums.get(&index).map(String::as_str)
    }

    /// A fingerprint of the dataset's content (FNV-1a 64, hex): its description, every
    /// episode's metadata and every data file's checksum (read from the file when none is
    /// recorded). Another dataset at the same path, or a changed file, gives another
    /// fingerprint, so caches keyed by it are not reused for data that is no longer there.
    pub fn fingerprint(&self) -> Result<String> {
        let mut h = Fnv1a64::new();
        h.write(&read_file(&self.dir.join("meta").join("info.json"))?);
        for m in &self.episodes {
            let meta = serde_json::to_vec(m).map_err(|e| DataError::Json {
                path: self.dir.join("meta").join("episodes.parquet"),
                row: None,
                message: e.to_string(),
            })?;
            h.write(&meta);
            let sum = match self.data_checksum(m.episode_index) {
                Some(s) => s.to_string(),
                None => crate::fnv1a64(&read_file(&self.episode_path(m.episode_index))?),
            };
            h.write(sum.as_bytes());
        }
        Ok(h.hex())
    }

    /// Reads and checks episode `index` (shapes, NaN, labels, stages, frame order, length).
    pub fn read_episode(&self, index: u64) -> Result<Episode> {
        let meta = self
            .episode_meta(index)
            .ok_or_else(|| DataError::NoSuchEpisode {
                path: self.dir.clone(),
                episode: index,
            })?;
        let path = self.episode_path(index);
        let mut ep = read_episode_verified(&path, &self.info, index, self.data_checksum(index))?;
        ep.meta = meta.clone();
        ep.check(&self.info, &path)?;
        Ok(ep)
    }

    /// Reads every episode in index order.
    pub fn iter(&self) -> impl Iterator<Item = Result<Episode>> + '_ {
        self.episodes
            .iter()
            .map(|m| self.read_episode(m.episode_index))
    }

    /// Reads every episode into memory; fails on the first bad one.
    pub fn read_all(&self) -> Result<Vec<Episode>> {
        self.iter().collect()
    }

    /// Counts for `planguard data info`: kinds, verdicts, label steps, outcomes. Reads all data.
    pub fn summary(&self) -> Result<DatasetSummary> {
        let mut s = DatasetSummary {
            dir: self.dir.clone(),
            robot: self.info.robot.clone(),
            fps: self.info.fps,
            state_dim: self.info.state_dim(),
            command_dim: self.info.command_dim(),
            action_labels: self.info.action_labels.clone(),
            episodes: self.len() as u64,
            frames: self.total_frames(),
            ..Default::default()
        };
        let name = |l: i32| {
            if l == UNLABELLED {
                "unlabelled".to_string()
            } else {
                self.info.action_labels[l as usize].clone()
            }
        };
        for m in &self.episodes {
            *s.kinds.entry(m.kind.name().into()).or_default() += 1;
            *s.tasks.entry(m.task.clone()).or_default() += 1;
            *s.scenarios.entry(m.scenario.clone()).or_default() += 1;
            if let Some(v) = m.verdict {
                *s.verdicts.entry(v.name().into()).or_default() += 1;
            }
            for o in &m.outcomes {
                let c = s.outcomes.entry(o.action.clone()).or_default();
                if o.success {
                    c.success += 1;
                } else {
                    c.failure += 1;
                    let r = o.reason.clone().unwrap_or_else(|| "unspecified".into());
                    *c.reasons.entry(r).or_default() += 1;
                }
            }
        }
        for ep in self.iter() {
            let ep = ep?;
            for &l in &ep.labels {
                *s.label_steps.entry(name(l)).or_default() += 1;
            }
            if let Some(t) = &ep.truth_labels {
                for &l in t {
                    *s.truth_label_steps.entry(name(l)).or_default() += 1;
                }
            }
        }
        Ok(s)
    }
}

/// Success and failure counts of one action over a dataset.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct OutcomeCounts {
    /// Executions that succeeded.
    pub success: u64,
    /// Executions that failed.
    pub failure: u64,
    /// Failure counts per reason.
    pub reasons: BTreeMap<String, u64>,
}

/// What `planguard data info` prints: the shape and balance of a dataset.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DatasetSummary {
    /// The dataset folder.
    pub dir: PathBuf,
    /// Robot name.
    pub robot: String,
    /// Frames per second.
    pub fps: f64,
    /// Width of `observation.state`.
    pub state_dim: usize,
    /// Width of `action`.
    pub command_dim: usize,
    /// The action label set.
    pub action_labels: Vec<String>,
    /// Number of episodes.
    pub episodes: u64,
    /// Number of frames.
    pub frames: u64,
    /// Episodes per kind (random, demo).
    pub kinds: BTreeMap<String, u64>,
    /// Episodes per task.
    pub tasks: BTreeMap<String, u64>,
    /// Episodes per scenario.
    pub scenarios: BTreeMap<String, u64>,
    /// Demo verdict counts.
    pub verdicts: BTreeMap<String, u64>,
    /// Steps per visible label (including `unlabelled`).
    pub label_steps: BTreeMap<String, u64>,
    /// Steps per hidden true label (demos only).
    pub truth_label_steps: BTreeMap<String, u64>,
    /// Outcome counts per action.
    pub outcomes: BTreeMap<String, OutcomeCounts>,
}

/// One problem found by [`validate`]: the file it is in and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Problem {
    /// The file (or folder) concerned.
    pub path: PathBuf,
    /// The episode concerned, when there is one.
    pub episode: Option<u64>,
    /// What is wrong, naming the row or column where known.
    pub message: String,
}

/// Everything [`validate`] found. A dataset is valid when `problems` is empty; warnings are
/// worth knowing but harmless (for example gaps in episode indices left by an interrupted run).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct ValidationReport {
    /// The dataset folder.
    pub dir: PathBuf,
    /// Episodes whose data file was read and checked.
    pub episodes_checked: u64,
    /// Frames in those episodes.
    pub frames_checked: u64,
    /// Errors: the dataset must not be used as is.
    pub problems: Vec<Problem>,
    /// Harmless oddities.
    pub warnings: Vec<Problem>,
}

impl ValidationReport {
    /// Whether no problem was found.
    pub fn is_valid(&self) -> bool {
        self.problems.is_empty()
    }

    fn problem(&mut self, path: &Path, episode: Option<u64>, message: impl std::fmt::Display) {
        self.problems.push(Problem {
            path: path.to_path_buf(),
            episode,
            message: message.to_string(),
        });
    }

    fn warning(&mut self, path: &Path, episode: Option<u64>, message: impl std::fmt::Display) {
        self.warnings.push(Problem {
            path: path.to_path_buf(),
            episode,
            message: message.to_string(),
        });
    }
}

/// Whether `m` is an attempt of a demo recorded with redos and its failed attempts kept, at
/// the index [`crate::demo_episode_index`] gives it.
fn redo_indexed_demo(m: &EpisodeMeta) -> bool {
    let num = |k: &str| m.extra.get(k).and_then(|v| v.as_u64());
    m.extra.get("failed_attempts_kept") == Some(&serde_json::json!(true))
        && match (num("demo"), num("redo_attempt"), num("redo_failed")) {
            (Some(d), Some(k), Some(r)) => u32::try_from(k)
                .ok()
                .zip(u32::try_from(r).ok())
                .is_some_and(|(k, r)| m.episode_index == crate::demo_episode_index(d, k, r)),
            _ => false,
        }
}

/// Checks a whole dataset folder and reports every problem instead of stopping at the first:
/// description, episode table, totals, and for every episode its data file's schema, widths,
/// NaN/inf values, label and stage ranges, stage consistency, frame order and length; data files
/// not listed anywhere; an empty dataset.
pub fn validate(dir: impl AsRef<Path>) -> ValidationReport {
    let dir = dir.as_ref();
    let mut r = ValidationReport {
        dir: dir.to_path_buf(),
        ..Default::default()
    };
    let info_path = dir.join("meta").join("info.json");
    let info = match DatasetInfo::read(dir) {
        Ok(i) => i,
        Err(e) => {
            r.problem(&info_path, None, e);
            return r;
        }
    };
    let table = dir.join("meta").join("episodes.parquet");
    let (metas, checksums) = match read_episodes_table(&table) {
        Ok(m) => m,
        Err(e) => {
            r.problem(&table, None, e);
            return r;
        }
    };
    if metas.is_empty() {
        r.problem(
            dir,
            None,
            DataError::EmptyDataset {
                path: dir.to_path_buf(),
                detail: "meta/episodes.parquet lists no episodes".into(),
            },
        );
    }
    let mut seen = std::collections::BTreeSet::new();
    for m in &metas {
        if !seen.insert(m.episode_index) {
            r.problem(&table, Some(m.episode_index), "episode listed twice");
        }
    }
    let frames: u64 = metas.iter().map(|m| m.length as u64).sum();
    if info.total_episodes != metas.len() as u64 || info.total_frames != frames {
        r.problem(
            &info_path,
            None,
            format!(
                "totals say {} episodes / {} frames but meta/episodes.parquet lists {} / {}",
                info.total_episodes,
                info.total_frames,
                metas.len(),
                frames
            ),
        );
    }
    // Demos recorded with redos and their failed attempts kept are indexed by
    // `demo_episode_index`: their gaps are by design, not an interrupted run.
    let redo_indexed = !metas.is_empty() && metas.iter().all(redo_indexed_demo);
    if let (Some(first), Some(last), false) = (seen.first(), seen.last(), redo_indexed) {
        let span = last - first + 1;
        if span != seen.len() as u64 || *first != 0 {
            r.warning(
                &table,
                None,
                format!(
                    "episode indices are not 0..{} ({} episodes between {first} and {last}); \
                     `planguard data merge` re-indexes",
                    seen.len(),
                    seen.len()
                ),
            );
        }
    }
    for m in &metas {
        let path = dir.join(info.episode_path(m.episode_index));
        let recorded = checksums.get(&m.episode_index).map(String::as_str);
        let ep = read_episode_verified(&path, &info, m.episode_index, recorded).and_then(|mut ep| {
            let kv_len = ep.meta.length;
            ep.meta = m.clone();
            if ep.len() != m.length {
                return Err(DataError::InvalidEpisode {
                    path: path.clone(),
                    episode: m.episode_index,
                    row: None,
                    problem: format!(
                        "meta/episodes.parquet says length {} but the file has {} rows (file metadata says {kv_len})",
                        m.length,
                        ep.len()
                    ),
                });
            }
            ep.check(&info, &path)?;
            Ok(ep)
        });
        match ep {
            Ok(ep) => {
                r.episodes_checked += 1;
                r.frames_checked += ep.len() as u64;
                if ep.meta.kind == crate::episode::EpisodeKind::Demo && ep.meta.verdict.is_none() {
                    r.warning(&path, Some(m.episode_index), "demo without a verdict");
                }
                let unlabelled = ep.labels.iter().filter(|&&l| l == UNLABELLED).count();
                if ep.meta.kind == crate::episode::EpisodeKind::Random && unlabelled > 0 {
                    r.warning(
                        &path,
                        Some(m.episode_index),
                        format!(
                            "random execution with {unlabelled} unlabelled steps (D_M should be \
                             labelled by the supervisor)"
                        ),
                    );
                }
            }
            Err(e) => r.problem(&path, Some(m.episode_index), e),
        }
    }
    match list_data_files(dir, false) {
        Ok(files) => {
            for (i, p) in files {
                if !seen.contains(&i) {
                    r.problem(
                        &p,
                        Some(i),
                        "data file not listed in meta/episodes.parquet (opening the folder with a \
                         writer re-lists it)",
                    );
                } else if p != dir.join(info.episode_path(i)) {
                    r.problem(&p, Some(i), "data file in the wrong chunk folder");
                }
            }
        }
        Err(e) => r.problem(&dir.join("data"), None, e),
    }
    for (path, what) in stray_files(dir) {
        r.warning(&path, None, what);
    }
    r
}

/// Files in `meta/`, `data/` and its chunk folders that are not part of the format: temp files
/// of an interrupted write (a writer opening the folder removes them) and anything else (not
/// read, so possibly misplaced data).
fn stray_files(dir: &Path) -> Vec<(PathBuf, &'static str)> {
    const TEMP: &str =
        "stale temp file from an interrupted write (a writer opening the folder removes it)";
    const OTHER: &str = "not part of the dataset format, so never read (misplaced data?)";
    let names = |d: &Path| -> Vec<(PathBuf, String, bool)> {
        let Ok(entries) = std::fs::read_dir(d) else {
            return Vec::new();
        };
        let mut v: Vec<_> = entries
            .flatten()
            .map(|e| {
                let p = e.path();
                let is_dir = p.is_dir();
                (p, e.file_name().to_string_lossy().into_owned(), is_dir)
            })
            .collect();
        v.sort();
        v
    };
    let mut out = Vec::new();
    for (p, name, is_dir) in names(&dir.join("meta")) {
        if fsutil::is_temp_name(&name) {
            out.push((p, TEMP));
        } else if is_dir || !(name == "info.json" || name == "episodes.parquet") {
            out.push((p, OTHER));
        }
    }
    for (chunk, cname, is_dir) in names(&dir.join("data")) {
        if !is_dir || !cname.starts_with("chunk-") {
            out.push((
                chunk,
                if fsutil::is_temp_name(&cname) {
                    TEMP
                } else {
                    OTHER
                },
            ));
            continue;
        }
        for (p, name, is_dir) in names(&chunk) {
            let episode = !is_dir
                && name
                    .strip_prefix("episode_")
                    .and_then(|r| r.strip_suffix(".parquet"))
                    .is_some_and(|d| d.parse::<u64>().is_ok());
            if fsutil::is_temp_name(&name) {
                out.push((p, TEMP));
            } else if !episode {
                out.push((p, OTHER));
            }
        }
    }
    out
}
