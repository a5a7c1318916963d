//! Running a batch of episodes into a dataset, shared by random executions and demonstrations:
//! the parallel pool, resume checks (same collection, counts), the per-file extras and the
//! report of what was written.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use planguard_data::{Dataset, DatasetWriter, DemoVerdict, Episode, EpisodeKind};
use planguard_sim::EpisodeRecord;
use rayon::prelude::*;

use crate::error::{CollectError, Result};
use serde::{Deserialize, Serialize};

/// Per-action counts of a dataset's supervisor outcomes.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActionCounts {
    /// The action label.
    pub action: String,
    /// Executions.
    pub attempts: u64,
    /// Failed executions.
    pub failures: u64,
    /// Failures by reason (sorted by reason).
    pub reasons: std::collections::BTreeMap<String, u64>,
}

impl ActionCounts {
    /// Failure rate in [0, 1] (0 for no attempts).
    pub fn failure_rate(&self) -> f64 {
        if self.attempts == 0 {
            0.0
        } else {
            self.failures as f64 / self.attempts as f64
        }
    }
}

/// What a collection did, and the outcome counts of the whole dataset afterwards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectReport {
    /// The dataset folder.
    pub out: PathBuf,
    /// Episodes simulated and written by this run.
    pub written: u64,
    /// Episodes of this shard that were already present (resume).
    pub skipped: u64,
    /// Episodes simulated but not written (impossible scenes with no step).
    pub not_written: Vec<NotWritten>,
    /// Episodes in the dataset now.
    pub episodes: u64,
    /// Frames in the dataset now.
    pub frames: u64,
    /// Simulated seconds of the episodes written by this run.
    pub sim_seconds: f64,
    /// Per action label, over the whole dataset.
    pub actions: Vec<ActionCounts>,
    /// Demos with a success verdict (demo datasets; 0 otherwise).
    pub successful_demos: u64,
}

/// Per-action outcome counts of the episodes of a dataset (from `meta/episodes.parquet`).
pub fn outcome_counts(dataset: &Dataset) -> Vec<ActionCounts> {
    let mut out: Vec<ActionCounts> = dataset
        .info()
        .action_labels
        .iter()
        .map(|l| ActionCounts {
            action: l.clone(),
            ..Default::default()
        })
        .collect();
    for m in dataset.episodes() {
        for o in &m.outcomes {
            if let Some(c) = out.iter_mut().find(|c| c.action == o.action) {
                c.attempts += 1;
                if !o.success {
                    c.failures += 1;
                    let r = o.reason.clone().unwrap_or_else(|| "unknown".into());
                    *c.reasons.entry(r).or_insert(0) += 1;
                }
            }
        }
    }
    out
}

/// An episode that was simulated but not written: the scene made the task impossible before the
/// first step (the sim marks it invalid, e.g. a cube out of the arm's reach), so there is no step
/// to record. Rerunning simulates it again (instantly) and skips it again.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NotWritten {
    /// The episode index.
    pub episode: u64,
    /// Why (the sim's message).
    pub reason: String,
}

/// What `make` returns for one index: the episode and its simulated seconds, or why none.
pub(crate) type Made = std::result::Result<(Episode, f64), NotWritten>;

/// Runs `make(i)` for every index in parallel on a pool of `jobs` threads and writes the
/// episodes it makes (in the order given: a demo's failed attempts before the attempt kept) as
/// soon as they are made; `progress` is called with the count of indices done.
/// Returns the simulated seconds of the episodes written and the ones not written.
pub(crate) fn run_parallel(
    writer: &DatasetWriter,
    indices: &[u64],
    jobs: usize,
    progress: &(dyn Fn(u64) + Sync),
    make: &(dyn Fn(u64) -> Result<Vec<Made>> + Sync),
) -> Result<(f64, Vec<NotWritten>)> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| CollectError::Pool {
            jobs,
            message: e.to_string(),
        })?;
    let done = AtomicU64::new(0);
    let sim_ms = AtomicU64::new(0);
    let skipped = std::sync::Mutex::new(Vec::new());
    pool.install(|| {
        indices.par_iter().with_max_len(1).try_for_each(|&i| {
            for made in make(i)? {
                match made {
                    Ok((ep, sim)) => {
                        writer.write_episode(&ep)?;
                        sim_ms.fetch_add((sim * 1000.0).round() as u64, Ordering::Relaxed);
                    }
                    Err(nw) => skipped.lock().unwrap_or_else(|p| p.into_inner()).push(nw),
                }
            }
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            progress(n);
            Ok::<(), CollectError>(())
        })
    })?;
    let mut skipped = skipped.into_inner().unwrap_or_else(|p| p.into_inner());
    skipped.sort_by_key(|n| n.episode);
    Ok((sim_ms.load(Ordering::Relaxed) as f64 / 1000.0, skipped))
}

/// The episode of a record, or why it cannot be one (no step recorded).
pub(crate) fn made(
    rec: &EpisodeRecord,
    index: u64,
    convert: impl FnOnce() -> Result<Episode>,
) -> Result<Made> {
    if rec.states.is_empty() {
        return Ok(Err(NotWritten {
            episode: index,
            reason: rec
                .invalid
                .clone()
                .unwrap_or_else(|| "no step was recorded".into()),
        }));
    }
    Ok(Ok((convert()?, rec.sim_seconds)))
}

/// Refuses to resume into a dataset whose episodes were made with other settings: `settings` are
/// `(field, value)` pairs compared with the first episode's `extra` (and `task`, `scenario`).
pub(crate) fn check_same_collection(
    out: &Path,
    writer: &DatasetWriter,
    task: &str,
    scenario: &str,
    settings: &[(&str, serde_json::Value)],
) -> Result<()> {
    let Some(&first) = writer.existing_indices().first() else {
        return Ok(());
    };
    let ds = Dataset::open(out)?;
    let Some(m) = ds.episode_meta(first) else {
        return Ok(());
    };
    let differ = |field: &str, expected: String, found: String| CollectError::OtherCollection {
        path: out.to_path_buf(),
        field: field.to_string(),
        expected,
        found,
    };
    if m.task != task {
        return Err(differ("task", task.into(), m.task.clone()));
    }
    if m.scenario != scenario {
        return Err(differ("scenario", scenario.into(), m.scenario.clone()));
    }
    for (field, value) in settings {
        let found = m
            .extra
            .get(*field)
            .cloned()
            .unwrap_or(serde_json::Value::Null);
        if &found != value {
            return Err(differ(field, value.to_string(), found.to_string()));
        }
    }
    Ok(())
}

pub(crate) fn check_count(what: &str, n: u64) -> Result<()> {
    if n == 0 {
        return Err(CollectError::InvalidArgument {
            what: what.into(),
            problem: "must be at least 1".into(),
        });
    }
    Ok(())
}

pub(crate) fn file_extra(
    extra: &mut serde_json::Map<String, serde_json::Value>,
    scenario: &Option<PathBuf>,
    task: &Option<PathBuf>,
) {
    if let Some(p) = scenario {
        extra.insert(
            "scenario_file".into(),
            serde_json::json!(p.display().to_string()),
        );
    }
    if let Some(p) = task {
        extra.insert(
            "task_file".into(),
            serde_json::json!(p.display().to_string()),
        );
    }
}

/// The report of a run that wrote `simulated` episodes into `out` (re-reads the dataset's counts).
pub(crate) fn report(
    out: &Path,
    simulated: u64,
    skipped: u64,
    sim: f64,
    not_written: Vec<NotWritten>,
) -> Result<CollectReport> {
    let ds = Dataset::open(out)?;
    let successful_demos = ds
        .episodes()
        .iter()
        .filter(|m| m.kind == EpisodeKind::Demo && m.verdict == Some(DemoVerdict::Success))
        .count() as u64;
    Ok(CollectReport {
        out: out.to_path_buf(),
        written: simulated - not_written.len() as u64,
        skipped,
        not_written,
        episodes: ds.len() as u64,
        frames: ds.total_frames(),
        sim_seconds: sim,
        actions: outcome_counts(&ds),
        successful_demos,
    })
}
