//! Writing datasets: create, append, resume; safe to share between parallel workers.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use crate::checksum::fnv1a64;
use crate::episode::{Episode, EpisodeMeta};
use crate::error::{DataError, Result};
use crate::fsutil;
use crate::info::DatasetInfo;
use crate::lock::{FolderLock, LOCK_FILE};
use crate::parquet_io::{
    read_episode_file, read_episodes_table, read_file, write_episode_file, write_episodes_table,
};

/// How many finished episodes may be pending before `meta/` is rewritten automatically.
pub const DEFAULT_FLUSH_EVERY: usize = 64;

/// Writes episodes into a dataset folder, creating it or appending to it.
///
/// Each episode goes to its own data file, written to a temp file and renamed, so a crash never
/// leaves a half-written file; the episode's metadata is also stored inside that file, so
/// episodes written after the last `meta/` rewrite are recovered the next time the folder is
/// opened. [`DatasetWriter::write_episode`] takes `&self`: rayon workers can call it directly
/// (encoding happens in the calling thread; only bookkeeping is serialised).
///
/// ```no_run
/// # use planguard_data::*;
/// let info = DatasetInfo::new("fetch", 10.0, vec!["x".into()], vec!["v".into()]);
/// let writer = DatasetWriter::open_or_create("out/dm", info)?;
/// for i in writer.missing_indices(0..100) {
///     // simulate episode `i` with seed i, then:
///     # let ep: Episode = unimplemented!();
///     writer.write_episode(&ep)?;
/// }
/// writer.finish()?;
/// # Ok::<(), DataError>(())
/// ```
#[derive(Debug)]
pub struct DatasetWriter {
    dir: PathBuf,
    state: Mutex<WriterState>,
    /// Held while the writer lives: one writer per folder.
    _lock: FolderLock,
}

#[derive(Debug)]
struct WriterState {
    info: DatasetInfo,
    metas: BTreeMap<u64, EpisodeMeta>,
    /// Each data file's checksum, by episode index.
    checksums: BTreeMap<u64, String>,
    reserved: BTreeSet<u64>,
    pending: usize,
    flush_every: usize,
}

impl DatasetWriter {
    /// Opens `dir` for appending if it holds a dataset compatible with `info` (same fps, robot,
    /// state/command names, labels, stages, truth flag), or creates a new dataset there if the
    /// folder is missing or empty. Refuses a folder holding anything else.
    ///
    /// Resuming: episodes whose data files exist but are missing from `meta/episodes.parquet`
    /// (a crash between the file rename and the meta rewrite) are read back and re-listed;
    /// stale temp files are removed.
    ///
    /// The writer holds the folder's [`FolderLock`] until it is dropped: a second writer (in
    /// this process or another) is refused, naming the holder.
    pub fn open_or_create(dir: impl AsRef<Path>, info: DatasetInfo) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        info.check(Path::new("<dataset description>"))?;
        let created = !dir.exists();
        std::fs::create_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
        let r =
            FolderLock::acquire(&dir).and_then(|lock| Self::open_locked(dir.clone(), info, lock));
        if r.is_err() && created {
            // Nothing of ours is left behind (the lock went with the error).
            let _ = std::fs::remove_dir(&dir);
        }
        r
    }

    fn open_locked(dir: PathBuf, info: DatasetInfo, lock: FolderLock) -> Result<Self> {
        let info_path = dir.join("meta").join("info.json");
        let writer = if info_path.exists() {
            let existing = DatasetInfo::read(&dir)?;
            info.compatible_with(&existing, &dir)?;
            if existing.truth_labels != info.truth_labels {
                return Err(DataError::Incompatible {
                    path: dir.clone(),
                    field: "truth_labels".into(),
                    expected: info.truth_labels.to_string(),
                    found: existing.truth_labels.to_string(),
                });
            }
            Self::resume(dir, existing, lock)?
        } else {
            let mut entries = std::fs::read_dir(&dir).map_err(|e| DataError::io(&dir, e))?;
            if entries.any(|e| e.map_or(true, |e| e.file_name() != LOCK_FILE)) {
                return Err(DataError::NotADataset { path: dir });
            }
            std::fs::create_dir_all(dir.join("meta")).map_err(|e| DataError::io(&dir, e))?;
            let mut info = info;
            info.total_episodes = 0;
            info.total_frames = 0;
            let w = DatasetWriter {
                dir,
                state: Mutex::new(WriterState {
                    info,
                    metas: BTreeMap::new(),
                    checksums: BTreeMap::new(),
                    reserved: BTreeSet::new(),
                    pending: 0,
                    flush_every: DEFAULT_FLUSH_EVERY,
                }),
                _lock: lock,
            };
            w.flush()?;
            w
        };
        Ok(writer)
    }

    fn resume(dir: PathBuf, info: DatasetInfo, lock: FolderLock) -> Result<Self> {
        let meta_dir = dir.join("meta");
        fsutil::remove_stale_temps(&meta_dir)?;
        let table = meta_dir.join("episodes.parquet");
        let mut metas = BTreeMap::new();
        let mut checksums = BTreeMap::new();
        if table.exists() {
            let (listed, sums) = read_episodes_table(&table)?;
            checksums = sums;
            for m in listed {
                let i = m.episode_index;
                if metas.insert(i, m).is_some() {
                    return Err(DataError::DuplicateEpisode {
                        path: table.clone(),
                        episode: i,
                    });
                }
            }
        }
        for (index, path) in list_data_files(&dir, true)? {
            if let std::collections::btree_map::Entry::Vacant(slot) = metas.entry(index) {
                let ep = read_episode_file(&path, &info, Some(index))?;
                ep.check(&info, &path)?;
                slot.insert(ep.meta);
            }
            // Files written before checksums were recorded (or recovered above) get one now.
            if let std::collections::btree_map::Entry::Vacant(slot) = checksums.entry(index) {
                slot.insert(fnv1a64(&read_file(&path)?));
            }
        }
        for i in metas.keys() {
            let p = dir.join(info.episode_path(*i));
            if !p.exists() {
                return Err(DataError::MissingFile {
                    path: p,
                    what: format!("data file of episode {i}, listed in meta/episodes.parquet"),
                });
            }
        }
        let w = DatasetWriter {
            dir,
            state: Mutex::new(WriterState {
                info,
                metas,
                checksums,
                reserved: BTreeSet::new(),
                pending: 0,
                flush_every: DEFAULT_FLUSH_EVERY,
            }),
            _lock: lock,
        };
        w.flush()?;
        Ok(w)
    }

    fn lock(&self) -> MutexGuard<'_, WriterState> {
        // A worker that panicked mid-write cannot corrupt the bookkeeping (a map insert), so
        // recovering the guard is safe.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Sets how many episodes may be written between automatic `meta/` rewrites (at least 1).
    pub fn set_flush_every(&self, n: usize) {
        self.lock().flush_every = n.max(1);
    }

    /// The dataset folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The dataset description, with totals as of now.
    pub fn info(&self) -> DatasetInfo {
        let s = self.lock();
        let mut info = s.info.clone();
        info.total_episodes = s.metas.len() as u64;
        info.total_frames = s.metas.values().map(|m| m.length as u64).sum();
        info
    }

    /// Sorted indices of the episodes already in the dataset.
    pub fn existing_indices(&self) -> Vec<u64> {
        self.lock().metas.keys().copied().collect()
    }

    /// Whether episode `index` is already written.
    pub fn contains(&self, index: u64) -> bool {
        self.lock().metas.contains_key(&index)
    }

    /// The metadata of episode `index`, if it is written: what a resumed collector reads to
    /// tell whether a group of episodes (a demo's attempts) is complete.
    pub fn episode_meta(&self, index: u64) -> Option<EpisodeMeta> {
        self.lock().metas.get(&index).cloned()
    }

    /// The indices of `range` that are not written yet, in order: what a resumed collector
    /// still has to produce.
    pub fn missing_indices(&self, range: std::ops::Range<u64>) -> Vec<u64> {
        let s = self.lock();
        range.filter(|i| !s.metas.contains_key(i)).collect()
    }

    /// One past the largest index written (0 for an empty dataset): where an import appends.
    pub fn next_index(&self) -> u64 {
        let s = self.lock();
        let a = s.metas.keys().next_back().map_or(0, |i| i + 1);
        let b = s.reserved.iter().next_back().map_or(0, |i| i + 1);
        a.max(b)
    }

    /// Writes one episode (its `meta.episode_index` names it). Checks it first (shapes, NaN,
    /// labels, stages, truth flag); refuses an index that is already present.
    pub fn write_episode(&self, ep: &Episode) -> Result<()> {
        let index = ep.meta.episode_index;
        let rel = {
            let mut s = self.lock();
            if s.metas.contains_key(&index) || !s.reserved.insert(index) {
                return Err(DataError::DuplicateEpisode {
                    path: self.dir.clone(),
                    episode: index,
                });
            }
            s.info.episode_path(index)
        };
        let info = self.lock().info.clone();
        let result = write_episode_file(&self.dir.join(rel), &info, ep);
        let mut s = self.lock();
        s.reserved.remove(&index);
        let checksum = result?;
        s.metas.insert(index, ep.meta.clone());
        s.checksums.insert(index, checksum);
        s.pending += 1;
        if s.pending >= s.flush_every {
            self.flush_locked(&mut s)?;
        }
        Ok(())
    }

    fn flush_locked(&self, s: &mut WriterState) -> Result<()> {
        s.info.total_episodes = s.metas.len() as u64;
        s.info.total_frames = s.metas.values().map(|m| m.length as u64).sum();
        let metas: Vec<EpisodeMeta> = s.metas.values().cloned().collect();
        let meta_dir = self.dir.join("meta");
        write_episodes_table(
            &meta_dir.join("episodes.parquet"),
            &s.info,
            &metas,
            &s.checksums,
        )?;
        s.info.write(&self.dir)?;
        s.pending = 0;
        Ok(())
    }

    /// Records the checksum of every listed data file as it is now, accepting files that were
    /// changed on purpose after they were written (reading refuses a changed file otherwise);
    /// returns how many checksums changed. Only the bytes are accepted: reading still checks
    /// each episode's content (`planguard data validate` lists what is wrong).
    pub fn reseal(&self) -> Result<u64> {
        let mut s = self.lock();
        let mut changed = 0;
        let indices: Vec<u64> = s.metas.keys().copied().collect();
        for i in indices {
            let path = self.dir.join(s.info.episode_path(i));
            let sum = fnv1a64(&read_file(&path)?);
            if s.checksums.insert(i, sum.clone()).as_ref() != Some(&sum) {
                changed += 1;
            }
        }
        self.flush_locked(&mut s)?;
        Ok(changed)
    }

    /// Rewrites `meta/episodes.parquet` and `meta/info.json` (atomically) to list every episode
    /// written so far.
    pub fn flush(&self) -> Result<()> {
        let mut s = self.lock();
        self.flush_locked(&mut s)
    }

    /// Flushes and returns the final description.
    pub fn finish(self) -> Result<DatasetInfo> {
        self.flush()?;
        Ok(self.info())
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        let mut s = self.lock();
        if s.pending > 0 {
            // Best effort: the episodes are safe in their data files anyway and are re-listed
            // on the next open.
            let _ = self.flush_locked(&mut s);
        }
    }
}

/// Lists the episode data files under `dir/data/chunk-*/` as (index, path), sorted by index.
/// With `clean`, stale temp files found along the way are removed.
pub(crate) fn list_data_files(dir: &Path, clean: bool) -> Result<Vec<(u64, PathBuf)>> {
    let data = dir.join("data");
    let mut out = Vec::new();
    let chunks = match std::fs::read_dir(&data) {
        Ok(c) => c,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(DataError::io(&data, e)),
    };
    for chunk in chunks {
        let chunk = chunk.map_err(|e| DataError::io(&data, e))?.path();
        if !chunk.is_dir() {
            continue;
        }
        if clean {
            fsutil::remove_stale_temps(&chunk)?;
        }
        for f in std::fs::read_dir(&chunk).map_err(|e| DataError::io(&chunk, e))? {
            let p = f.map_err(|e| DataError::io(&chunk, e))?.path();
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if let Some(i) = name
                .strip_prefix("episode_")
                .and_then(|r| r.strip_suffix(".parquet"))
                .and_then(|d| d.parse::<u64>().ok())
            {
                out.push((i, p));
            }
        }
    }
    out.sort();
    Ok(out)
}
