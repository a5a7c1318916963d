//! What every importer shares once its input is parsed into rows: turning rows into checked
//! episodes, reading a label cell, and appending the episodes to a dataset. The CSV and the
//! MCAP importers differ only in how they get the rows.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::episode::{Episode, EpisodeBuilder, EpisodeMeta, UNLABELLED};
use crate::error::{DataError, Result};
use crate::info::DatasetInfo;
use crate::writer::DatasetWriter;

/// What an import wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImportReport {
    /// The dataset folder.
    pub out: PathBuf,
    /// Indices of the new episodes.
    pub episodes: Vec<u64>,
    /// Frames imported.
    pub frames: u64,
}

/// One parsed step of an imported episode.
pub(crate) struct ImportRow {
    /// The state, in `state_names` order.
    pub state: Vec<f32>,
    /// The command, in `command_names` order.
    pub command: Vec<f32>,
    /// The label read from the input ([`UNLABELLED`] if none): visible for random executions,
    /// hidden truth for demos (`info.truth_labels`).
    pub label: i32,
    /// The input's own timestamp, if it has one.
    pub timestamp: Option<f32>,
}

/// Builds and checks one episode from its rows; `source` names the input file in errors.
pub(crate) fn build_episode(
    info: &DatasetInfo,
    rows: &[ImportRow],
    meta: EpisodeMeta,
    source: &Path,
) -> Result<Episode> {
    let mut b = EpisodeBuilder::for_info(info);
    for r in rows {
        if info.truth_labels {
            b.push_with_truth(&r.state, &r.command, UNLABELLED, r.label)?;
        } else {
            b.push(&r.state, &r.command, r.label)?;
        }
    }
    let mut ep = b.finish(meta, info.fps);
    if rows.iter().any(|r| r.timestamp.is_some()) {
        ep.timestamps = rows.iter().map(|r| r.timestamp.unwrap_or(0.0)).collect();
    }
    ep.check(info, source)?;
    Ok(ep)
}

/// Reads one label cell: a name from `labels`, a 0-based index, or empty / `-1` for
/// unlabelled. `path` and `row` locate it in errors.
pub(crate) fn parse_label(s: &str, labels: &[String], path: &Path, row: usize) -> Result<i32> {
    let s = s.trim();
    if s.is_empty() || s == "-1" {
        return Ok(UNLABELLED);
    }
    let unknown = || DataError::UnknownLabel {
        path: path.to_path_buf(),
        episode: None,
        row: Some(row),
        label: s.to_string(),
        known: labels.join(","),
    };
    if let Ok(n) = s.parse::<i64>() {
        return if (0..labels.len() as i64).contains(&n) {
            Ok(n as i32)
        } else {
            Err(unknown())
        };
    }
    labels
        .iter()
        .position(|l| l == s)
        .map(|i| i as i32)
        .ok_or_else(unknown)
}

/// Appends checked episodes to the dataset at `out` (created, or appended to if compatible),
/// numbering them after its last episode.
pub(crate) fn write_episodes(
    out: &Path,
    info: DatasetInfo,
    episodes: Vec<Episode>,
) -> Result<ImportReport> {
    let writer = DatasetWriter::open_or_create(out, info)?;
    let start = writer.next_index();
    let mut report = ImportReport {
        out: out.to_path_buf(),
        episodes: Vec::new(),
        frames: 0,
    };
    for (i, mut ep) in episodes.into_iter().enumerate() {
        ep.meta.episode_index = start + i as u64;
        writer.write_episode(&ep)?;
        report.episodes.push(ep.meta.episode_index);
        report.frames += ep.len() as u64;
    }
    writer.finish()?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_are_names_indices_or_empty() {
        let labels: Vec<String> = ["move", "pick"].map(String::from).to_vec();
        let p = Path::new("x.csv");
        assert_eq!(parse_label("pick", &labels, p, 2).unwrap(), 1);
        assert_eq!(parse_label(" 0 ", &labels, p, 2).unwrap(), 0);
        assert_eq!(parse_label("", &labels, p, 2).unwrap(), UNLABELLED);
        assert_eq!(parse_label("-1", &labels, p, 2).unwrap(), UNLABELLED);
        let e = parse_label("fly", &labels, p, 7).unwrap_err().to_string();
        assert!(
            e.contains("x.csv") && e.contains("row 7") && e.contains("fly"),
            "{e}"
        );
        assert!(parse_label("2", &labels, p, 2).is_err());
    }
}
