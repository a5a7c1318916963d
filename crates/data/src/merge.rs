//! Joining datasets (for example shards collected by cluster array jobs) into one.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::dataset::Dataset;
use crate::error::{DataError, Result};
use crate::fsutil;
use crate::writer::DatasetWriter;

/// What [`merge`] did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MergeReport {
    /// The merged dataset.
    pub out: PathBuf,
    /// Episodes taken from each input, in input order.
    pub per_input: Vec<(PathBuf, u64)>,
    /// Total episodes written.
    pub episodes: u64,
    /// Total frames written.
    pub frames: u64,
}

/// Merges `inputs` into a new dataset at `out`, re-indexing episodes 0, 1, 2, ... in input
/// order (then original index order). Each episode's `extra` gains `merged_from` =
/// `{"dataset": <input path>, "episode_index": <old index>}`.
///
/// Inputs must agree on fps, robot, state and command names, labels, stages and chunk size.
/// If only some inputs carry truth labels, episodes without them get `-1` (unknown) truth.
/// The result is built in a hidden sibling folder and renamed to `out` at the end, so an
/// interrupted merge leaves no half-merged `out`.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<MergeReport> {
    if inputs.is_empty() {
        return Err(DataError::InvalidArgument(
            "merge needs at least one input dataset".into(),
        ));
    }
    if out.exists() {
        let non_empty = std::fs::read_dir(out)
            .map_err(|e| DataError::io(out, e))?
            .next()
            .is_some();
        if non_empty {
            return Err(DataError::OutputExists {
                path: out.to_path_buf(),
            });
        }
    }
    // The same folder twice (`merge A A`, or `A` and `./A`) would duplicate every episode.
    let mut seen: Vec<(PathBuf, &PathBuf)> = Vec::new();
    for p in inputs {
        let canon = std::fs::canonicalize(p).map_err(|e| DataError::io(p, e))?;
        if let Some((_, first)) = seen.iter().find(|(c, _)| *c == canon) {
            return Err(DataError::InvalidArgument(format!(
                "{} and {} are the same dataset: merging it twice would duplicate every episode",
                first.display(),
                p.display()
            )));
        }
        seen.push((canon, p));
    }
    let sets: Vec<Dataset> = inputs.iter().map(Dataset::open).collect::<Result<_>>()?;
    let first = sets[0].info().clone();
    for (d, p) in sets.iter().zip(inputs).skip(1) {
        first.compatible_with(d.info(), p)?;
    }
    let truth = sets.iter().any(|d| d.info().truth_labels);
    let mut info = first.with_truth_labels(truth);
    info.total_episodes = 0;
    info.total_frames = 0;

    let staging = fsutil::temp_path(&out.with_file_name(format!(
        "{}.merge",
        out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
    )));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| DataError::io(&staging, e))?;
    }
    let result = (|| {
        let writer = DatasetWriter::open_or_create(&staging, info)?;
        let mut next = 0u64;
        let mut per_input = Vec::new();
        for (d, p) in sets.iter().zip(inputs) {
            for m in d.episodes() {
                let mut ep = d.read_episode(m.episode_index)?;
                ep.meta.extra.insert(
                    "merged_from".into(),
                    serde_json::json!({"dataset": p.display().to_string(), "episode_index": m.episode_index}),
                );
                ep.meta.episode_index = next;
                if truth && ep.truth_labels.is_none() {
                    ep.truth_labels = Some(vec![crate::episode::UNLABELLED; ep.len()]);
                }
                writer.write_episode(&ep)?;
                next += 1;
            }
            per_input.push((p.clone(), d.len() as u64));
        }
        let info = writer.finish()?;
        Ok::<_, DataError>((per_input, info))
    })();
    let (per_input, info) = match result {
        Ok(v) => v,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
    };
    if out.exists() {
        std::fs::remove_dir(out).map_err(|e| DataError::io(out, e))?;
    }
    std::fs::rename(&staging, out).map_err(|e| DataError::io(out, e))?;
    Ok(MergeReport {
        out: out.to_path_buf(),
        per_input,
        episodes: info.total_episodes,
        frames: info.total_frames,
    })
}
