//! CSV import and export, so users can bring logs from their own robot and take data out.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::dataset::Dataset;
use crate::episode::{DemoVerdict, Episode, EpisodeKind, EpisodeMeta, Stage, UNLABELLED};
use crate::error::{DataError, Result};
use crate::fsutil;
use crate::import::{build_episode, parse_label, write_episodes, ImportReport, ImportRow};
use crate::info::{DatasetInfo, DEFAULT_ACTION_LABELS};
use crate::parquet_io::columns;

/// Options of [`import_csv`]. Build with `CsvImport::new(features)` and struct update syntax.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvImport {
    /// CSV columns that form `observation.state`, in order (required, at least one).
    pub features: Vec<String>,
    /// CSV columns that form `action` (the commands), in order; may be empty.
    pub commands: Vec<String>,
    /// Column holding the action label per row: a label name, an index into `action_labels`,
    /// or empty/-1 for unlabelled. For `kind = Demo` these become the hidden truth labels.
    pub label_column: Option<String>,
    /// Column whose value changes between episodes. `None`: use `episode_index` or `episode`
    /// if the header has one, else each file is one episode.
    pub episode_column: Option<String>,
    /// Column of timestamps in seconds. `None`: use `timestamp` if present, else `frame / fps`.
    pub timestamp_column: Option<String>,
    /// Frames per second of the log.
    pub fps: f64,
    /// Robot name recorded in `meta/info.json`.
    pub robot: String,
    /// Task name recorded per episode.
    pub task: String,
    /// Scenario name recorded per episode.
    pub scenario: String,
    /// Random executions (labels visible) or demonstrations (labels hidden as truth).
    pub kind: EpisodeKind,
    /// Verdict given to every imported episode (demos).
    pub verdict: Option<DemoVerdict>,
    /// The action label set.
    pub action_labels: Vec<String>,
}

impl CsvImport {
    /// Options for state columns `features`, with defaults for the rest: no commands, no labels,
    /// 10 fps, robot `imported`, demo episodes, the paper's label set.
    pub fn new(features: Vec<String>) -> Self {
        CsvImport {
            features,
            commands: Vec::new(),
            label_column: None,
            episode_column: None,
            timestamp_column: None,
            fps: 10.0,
            robot: "imported".into(),
            task: "imported".into(),
            scenario: "imported".into(),
            kind: EpisodeKind::Demo,
            verdict: None,
            action_labels: DEFAULT_ACTION_LABELS
                .iter()
                .map(|s| s.to_string())
                .collect(),
        }
    }

    /// The dataset description an import with these options writes.
    pub fn info(&self) -> DatasetInfo {
        DatasetInfo::new(
            self.robot.clone(),
            self.fps,
            self.features.clone(),
            self.commands.clone(),
        )
        .with_action_labels(self.action_labels.clone())
        .with_truth_labels(self.kind == EpisodeKind::Demo && self.label_column.is_some())
    }
}

/// Splits one CSV line into fields (RFC 4180 quoting: `"a,b"` and `""` inside quotes).
fn split_line(line: &str) -> std::result::Result<Vec<String>, String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            (true, '"') => quoted = false,
            (false, '"') if cur.is_empty() => quoted = true,
            (false, ',') => out.push(std::mem::take(&mut cur)),
            (_, c) => cur.push(c),
        }
    }
    if quoted {
        return Err("unterminated quoted field".into());
    }
    out.push(cur);
    Ok(out)
}

fn quote(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", field.replace('"', "\"\""))
    } else {
        field.to_string()
    }
}

struct Parsed {
    /// (episode key, steps).
    episodes: Vec<(String, Vec<ImportRow>)>,
}

fn parse_file(path: &Path, opts: &CsvImport) -> Result<Parsed> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let csv_err = |line: usize, problem: String| DataError::Csv {
        path: path.to_path_buf(),
        line,
        problem,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| DataError::EmptyDataset {
        path: path.to_path_buf(),
        detail: "the CSV file has no header line".into(),
    })?;
    let header: Vec<String> = split_line(header.trim_start_matches('\u{feff}'))
        .map_err(|p| csv_err(1, p))?
        .into_iter()
        .map(|h| h.trim().to_string())
        .collect();
    let find = |name: &str, what: &str| -> Result<usize> {
        header.iter().position(|h| h == name).ok_or_else(|| {
            csv_err(
                1,
                format!(
                    "{what} column {name:?} is not in the header ({})",
                    header.join(",")
                ),
            )
        })
    };
    let feat: Vec<usize> = opts
        .features
        .iter()
        .map(|f| find(f, "feature"))
        .collect::<Result<_>>()?;
    let cmd: Vec<usize> = opts
        .commands
        .iter()
        .map(|f| find(f, "command"))
        .collect::<Result<_>>()?;
    let label = opts
        .label_column
        .as_deref()
        .map(|c| find(c, "label"))
        .transpose()?;
    let pick_default =
        |explicit: &Option<String>, defaults: &[&str], what: &str| -> Result<Option<usize>> {
            match explicit {
                Some(c) => find(c, what).map(Some),
                None => Ok(defaults
                    .iter()
                    .find_map(|d| header.iter().position(|h| h == d))),
            }
        };
    let episode = pick_default(
        &opts.episode_column,
        &["episode_index", "episode"],
        "episode",
    )?;
    let timestamp = pick_default(&opts.timestamp_column, &["timestamp"], "timestamp")?;
    let mut parsed = Parsed {
        episodes: Vec::new(),
    };
    let mut seen_keys = std::collections::BTreeSet::new();
    for (ln, line) in lines {
        let line_no = ln + 1;
        let fields = split_line(line).map_err(|p| csv_err(line_no, p))?;
        if fields.len() != header.len() {
            return Err(csv_err(
                line_no,
                format!(
                    "{} fields but the header has {}",
                    fields.len(),
                    header.len()
                ),
            ));
        }
        let num = |i: usize| -> Result<f32> {
            let s = fields[i].trim();
            let v: f32 = s.parse().map_err(|_| {
                csv_err(
                    line_no,
                    format!("column {:?}: {s:?} is not a number", header[i]),
                )
            })?;
            if !v.is_finite() {
                return Err(csv_err(
                    line_no,
                    format!("column {:?} is {v} (NaN and inf are refused)", header[i]),
                ));
            }
            Ok(v)
        };
        let state = feat.iter().map(|&i| num(i)).collect::<Result<Vec<_>>>()?;
        let command = cmd.iter().map(|&i| num(i)).collect::<Result<Vec<_>>>()?;
        let label = match label {
            None => UNLABELLED,
            Some(i) => parse_label(&fields[i], &opts.action_labels, path, line_no)?,
        };
        let timestamp = timestamp.map(num).transpose()?;
        let key = episode.map_or(String::new(), |i| fields[i].trim().to_string());
        let new_episode = parsed.episodes.last().is_none_or(|(k, _)| *k != key);
        if new_episode {
            if !seen_keys.insert(key.clone()) {
                return Err(csv_err(
                    line_no,
                    format!(
                        "rows of episode {key:?} are not contiguous (sort the file by episode)"
                    ),
                ));
            }
            parsed.episodes.push((key, Vec::new()));
        }
        parsed
            .episodes
            .last_mut()
            .expect("pushed above")
            .1
            .push(ImportRow {
                state,
                command,
                label,
                timestamp,
            });
    }
    if parsed.episodes.is_empty() {
        return Err(DataError::EmptyDataset {
            path: path.to_path_buf(),
            detail: "the CSV file has a header but no rows".into(),
        });
    }
    Ok(parsed)
}

/// Imports CSV logs into the dataset at `out` (created, or appended to if compatible). Every
/// file is parsed and every episode checked before anything is written, so bad input leaves
/// `out` untouched.
pub fn import_csv(files: &[PathBuf], opts: &CsvImport, out: &Path) -> Result<ImportReport> {
    let episodes = read_csv(files, opts)?;
    write_episodes(out, opts.info(), episodes)
}

/// Reads CSV logs into checked episodes without writing anything: what [`import_csv`] writes,
/// numbered from 0. Useful to look at a log before importing it, and cheap enough to fuzz.
pub fn read_csv(files: &[PathBuf], opts: &CsvImport) -> Result<Vec<Episode>> {
    if files.is_empty() {
        return Err(DataError::InvalidArgument(
            "import needs at least one CSV file".into(),
        ));
    }
    let info = opts.info();
    info.check(Path::new("<import options>"))?;
    let mut episodes: Vec<Episode> = Vec::new();
    for f in files {
        let parsed = parse_file(f, opts)?;
        for (key, rows) in parsed.episodes {
            let mut extra = serde_json::Map::new();
            extra.insert("source".into(), f.display().to_string().into());
            if !key.is_empty() {
                extra.insert("source_episode".into(), key.into());
            }
            let meta = EpisodeMeta {
                episode_index: episodes.len() as u64,
                task: opts.task.clone(),
                scenario: opts.scenario.clone(),
                kind: opts.kind,
                verdict: opts.verdict,
                extra,
                ..Default::default()
            };
            episodes.push(build_episode(&info, &rows, meta, f)?);
        }
    }
    Ok(episodes)
}

/// Exports a dataset (or one episode of it) to one CSV file: `episode_index, frame_index,
/// timestamp`, the state names, the command names, `action_label` and `stage` as names
/// (empty when unlabelled) and `truth.action_label` if present. Written atomically.
/// Returns the number of rows written.
pub fn export_csv(dataset: &Dataset, out: &Path, episode: Option<u64>) -> Result<u64> {
    let info = dataset.info();
    let mut header: Vec<String> = vec![
        columns::EPISODE_INDEX.into(),
        columns::FRAME_INDEX.into(),
        columns::TIMESTAMP.into(),
    ];
    header.extend(info.state_names.iter().cloned());
    header.extend(info.command_names.iter().cloned());
    header.push(columns::ACTION_LABEL.into());
    header.push(columns::STAGE.into());
    if info.truth_labels {
        header.push(columns::TRUTH_LABEL.into());
    }
    let mut sorted = header.clone();
    sorted.sort();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(DataError::InvalidArgument(format!(
            "column name {:?} appears twice (a state or command is named like another column); \
             CSV export needs distinct names",
            w[0]
        )));
    }
    let indices: Vec<u64> = match episode {
        Some(i) => {
            if dataset.episode_meta(i).is_none() {
                return Err(DataError::NoSuchEpisode {
                    path: dataset.dir().to_path_buf(),
                    episode: i,
                });
            }
            vec![i]
        }
        None => dataset.episodes().iter().map(|m| m.episode_index).collect(),
    };
    if indices.is_empty() {
        return Err(DataError::EmptyDataset {
            path: dataset.dir().to_path_buf(),
            detail: "no episodes to export".into(),
        });
    }
    let label = |l: i32| {
        if l == UNLABELLED {
            String::new()
        } else {
            quote(&info.action_labels[l as usize])
        }
    };
    let mut rows = 0u64;
    fsutil::write_with(out, |file, tmp| {
        let mut w = std::io::BufWriter::new(file);
        let io = |e| DataError::io(tmp, e);
        writeln!(
            w,
            "{}",
            header
                .iter()
                .map(|h| quote(h))
                .collect::<Vec<_>>()
                .join(",")
        )
        .map_err(io)?;
        let mut line = String::new();
        for &i in &indices {
            let ep = dataset.read_episode(i)?;
            for t in 0..ep.len() {
                line.clear();
                let _ = write!(line, "{},{},{}", i, t, ep.timestamps[t]);
                for v in ep.state(t).iter().chain(ep.command(t)) {
                    let _ = write!(line, ",{v}");
                }
                let _ = write!(
                    line,
                    ",{},{}",
                    label(ep.labels[t]),
                    ep.stages[t].map_or("", Stage::name)
                );
                if let Some(truth) = &ep.truth_labels {
                    let _ = write!(line, ",{}", label(truth[t]));
                }
                writeln!(w, "{line}").map_err(io)?;
                rows += 1;
            }
        }
        let file = w
            .into_inner()
            .map_err(|e| DataError::io(tmp, e.into_error()))?;
        file.sync_all().map_err(io)
    })?;
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_handles_quotes() {
        assert_eq!(
            split_line(r#"a,"b,c","d""e",,"#).unwrap(),
            vec!["a", "b,c", "d\"e", "", ""]
        );
        assert!(split_line(r#"a,"b"#).is_err());
        assert_eq!(quote("x,y"), "\"x,y\"");
    }
}
