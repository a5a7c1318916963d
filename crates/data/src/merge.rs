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
    /// [`merge_shards`]: the indices below the largest that no input holds (a shard missing,
    /// or episodes not written); empty for [`merge`].
    pub missing: Vec<u64>,
}

/// How [`merge_inputs`] numbers the episodes.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Indices {
    /// 0, 1, 2, ... in input order, with `merged_from` in `extra`.
    Renumber,
    /// Each episode keeps its index (shards of one collection), written in index order.
    Keep,
}

/// Merges the shards of one collection (`planguard collect --shard i/n` or `demo --shard`)
/// into the dataset one unsharded run would have written: every episode keeps its global
/// index and its `extra` untouched, so the data files, `meta/episodes.parquet` and
/// `meta/info.json` are the same bytes as the single run's.
///
/// Besides [`merge`]'s checks, the inputs must be of one collection (the same task, scenario,
/// episode kind and, where the collector recorded them, `extra.collector` and
/// `extra.base_seed`) and must not share an episode index. Gaps are allowed (a shard still
/// running) and reported in [`MergeReport::missing`].
pub fn merge_shards(inputs: &[PathBuf], out: &Path) -> Result<MergeReport> {
    merge_inputs(inputs, out, Indices::Keep)
}

/// The first difference between two episodes' collection identity, as (field, a, b).
fn collection_difference(
    a: &crate::EpisodeMeta,
    b: &crate::EpisodeMeta,
) -> Option<(&'static str, String, String)> {
    let pairs = [
        ("task", a.task.clone(), b.task.clone()),
        ("scenario", a.scenario.clone(), b.scenario.clone()),
        ("kind", format!("{:?}", a.kind), format!("{:?}", b.kind)),
    ];
    if let Some(d) = pairs.into_iter().find(|(_, x, y)| x != y) {
        return Some(d);
    }
    ["collector", "base_seed"].into_iter().find_map(|k| {
        let (x, y) = (a.extra.get(k), b.extra.get(k));
        (x != y).then(|| {
            let show = |v: Option<&serde_json::Value>| v.map_or("absent".into(), |v| v.to_string());
            (k, show(x), show(y))
        })
    })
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
    merge_inputs(inputs, out, Indices::Renumber)
}

fn merge_inputs(inputs: &[PathBuf], out: &Path, indices: Indices) -> Result<MergeReport> {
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
    // Shards: one collection, disjoint indices; the episodes in index order.
    let mut order: Vec<(usize, u64)> = Vec::new();
    let mut missing = Vec::new();
    if indices == Indices::Keep {
        let firsts: Vec<(usize, &crate::EpisodeMeta)> = sets
            .iter()
            .enumerate()
            .filter_map(|(k, d)| d.episodes().first().map(|m| (k, m)))
            .collect();
        if let Some(&(k0, m0)) = firsts.first() {
            for &(k, m) in &firsts[1..] {
                if let Some((field, a, b)) = collection_difference(m0, m) {
                    return Err(DataError::InvalidArgument(format!(
                        "{} and {} are not shards of one collection: their {field} is {a} and {b} (merge them without --shards to renumber)",
                        inputs[k0].display(),
                        inputs[k].display()
                    )));
                }
            }
        }
        for (k, d) in sets.iter().enumerate() {
            order.extend(d.episodes().iter().map(|m| (k, m.episode_index)));
        }
        order.sort_by_key(|&(k, i)| (i, k));
        if let Some(w) = order.windows(2).find(|w| w[0].1 == w[1].1) {
            return Err(DataError::InvalidArgument(format!(
                "{} and {} both hold episode {}: shards of one collection are disjoint (another --seed or --shard?)",
                inputs[w[0].0].display(),
                inputs[w[1].0].display(),
                w[0].1
            )));
        }
        let mut next = 0;
        for &(_, i) in &order {
            missing.extend(next..i);
            next = i + 1;
        }
    }
    let truth = sets.iter().any(|d| d.info().truth_labels);
    let mut info = first.with_truth_labels(truth);
    info.total_episodes = 0;
    info.total_frames = 0;

    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let staged = fsutil::staged_dir(out, &format!("{name}.merge"))?;
    let staging = staged.path();
    let result = (|| {
        let writer = DatasetWriter::open_or_create(staging, info)?;
        let fill_truth = |ep: &mut crate::Episode| {
            if truth && ep.truth_labels.is_none() {
                ep.truth_labels = Some(vec![crate::episode::UNLABELLED; ep.len()]);
            }
        };
        if indices == Indices::Keep {
            for &(k, i) in &order {
                let mut ep = sets[k].read_episode(i)?;
                fill_truth(&mut ep);
                writer.write_episode(&ep)?;
            }
            let per_input = sets
                .iter()
                .zip(inputs)
                .map(|(d, p)| (p.clone(), d.len() as u64))
                .collect();
            let info = writer.finish()?;
            return Ok::<_, DataError>((per_input, info));
        }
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
                fill_truth(&mut ep);
                writer.write_episode(&ep)?;
                next += 1;
            }
            per_input.push((p.clone(), d.len() as u64));
        }
        let info = writer.finish()?;
        Ok::<_, DataError>((per_input, info))
    })();
    let (per_input, info) = result?;
    staged.commit()?;
    Ok(MergeReport {
        out: out.to_path_buf(),
        per_input,
        episodes: info.total_episodes,
        frames: info.total_frames,
        missing,
    })
}
