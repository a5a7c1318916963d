//! The experiment report: `report.md`, a self-contained `index.html`, `results.json` and the
//! figures, from one [`Results`].
//!
//! The report is built once as a small document model ([`doc`]) and rendered twice (Markdown
//! and HTML), so both always show the same numbers. Everything is rendered in memory first;
//! only then are the files written, each through a temp file and a rename, so an error never
//! leaves a half-written file behind.

mod beyond;
mod cells;
mod completion;
mod doc;
mod fill;
mod grip;
mod sections;
mod seeds;
mod shared;
mod summary;

use std::path::{Path, PathBuf};

pub use fill::{fill_document, FilledDocument, SourceRun, BLOCK_END, BLOCK_START};
pub use seeds::{seeds_accuracy_markdown, seeds_completion_markdown};

use crate::plots;
use crate::results::{write_atomic, EvalError, Results};

/// The files [`write_report`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReportFiles {
    /// `DIR/report.md`.
    pub markdown: PathBuf,
    /// `DIR/index.html` (figures embedded; opens without network or other files).
    pub html: PathBuf,
    /// `DIR/results.json`, every number for scripts.
    pub results_json: PathBuf,
    /// The figure files under `DIR/figures/`, in report order.
    pub figures: Vec<PathBuf>,
}

/// One rendered figure: its file name under `figures/`, caption and SVG text.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File name under `DIR/figures/` (e.g. `figure3.svg`).
    pub file: String,
    /// Caption shown under it.
    pub caption: String,
    /// The SVG document.
    pub svg: String,
}

/// The report in memory: the Markdown and HTML texts and the figures, before anything is
/// written. [`write_report`] is `render_report` followed by the writes.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedReport {
    /// The text of `report.md`.
    pub markdown: String,
    /// The text of `index.html`.
    pub html: String,
    /// The text of `results.json`.
    pub results_json: String,
    /// The figures, in report order.
    pub figures: Vec<Figure>,
}

/// Renders the whole report in memory. `dir` is only used to resolve relative map paths
/// ([`crate::MapFigure::path`]); nothing is written.
pub fn render_report(results: &Results, dir: &Path) -> Result<RenderedReport, EvalError> {
    results.validate()?;
    let figures = make_figures(results, dir)?;
    let blocks = sections::build(results, &figures);
    let title = sections::title(results);
    Ok(RenderedReport {
        markdown: doc::to_markdown(&title, &blocks, &figures),
        html: doc::to_html(&title, &blocks, &figures),
        results_json: results.to_json(),
        figures,
    })
}

/// Writes `DIR/report.md`, `DIR/index.html`, `DIR/results.json` and `DIR/figures/*.svg`.
///
/// The results are validated and everything is rendered before the first write; each file is
/// written to a temp file and renamed, so readers see either the old or the new file, never a
/// part. Errors name the file or field concerned.
pub fn write_report(results: &Results, dir: &Path) -> Result<ReportFiles, EvalError> {
    let rendered = render_report(results, dir)?;
    let fig_dir = dir.join("figures");
    std::fs::create_dir_all(&fig_dir).map_err(|source| EvalError::Io {
        action: "creating directory",
        path: fig_dir.clone(),
        source,
    })?;
    let mut figures = Vec::new();
    for f in &rendered.figures {
        let p = fig_dir.join(&f.file);
        write_atomic(&p, f.svg.as_bytes())?;
        figures.push(p);
    }
    let files = ReportFiles {
        markdown: dir.join("report.md"),
        html: dir.join("index.html"),
        results_json: dir.join("results.json"),
        figures,
    };
    write_atomic(&files.results_json, rendered.results_json.as_bytes())?;
    write_atomic(&files.markdown, rendered.markdown.as_bytes())?;
    write_atomic(&files.html, rendered.html.as_bytes())?;
    Ok(files)
}

/// Draws every figure the results have data for (the summary charts first), and reads the simulator's map SVGs.
fn make_figures(results: &Results, dir: &Path) -> Result<Vec<Figure>, EvalError> {
    let mut figs = summary::figures(results)?;
    if !results.figure3.is_empty() {
        figs.push(Figure {
            file: "figure3.svg".into(),
            caption: "Figure 3: held-out accuracy of each detector against the fine-tuning \
                      gradient step; one colour per demonstration count, line = mean over \
                      seeds, band = min..max over seeds."
                .into(),
            svg: plots::figure3_svg(&results.figure3)?,
        });
    }
    if let Some(s) = &results.traces.segmentation {
        figs.push(Figure {
            file: "segmentation.svg".into(),
            caption: format!(
                "Segmentation of demonstration {} by the Action Model: true labels (top), \
                 predicted labels (middle), frames where they differ (bottom, red).",
                s.episode
            ),
            svg: plots::segmentation_svg(s)?,
        });
    }
    for (i, p) in results.traces.probability.iter().enumerate() {
        let file = format!("probability_{i}.svg");
        figs.push(Figure {
            caption: format!(
                "Detector probability trace ({}): {}. Background green/red = the action \
                 truly succeeded/failed; dashed red = threshold.",
                if p.failed {
                    "an execution with a true failure"
                } else {
                    "an execution without a true failure"
                },
                p.title
            ),
            svg: plots::probability_svg(p, &file)?,
            file,
        });
    }
    let mut experiments: Vec<&str> = Vec::new();
    for e in &results.errors {
        if !experiments.contains(&e.experiment.as_str()) {
            experiments.push(&e.experiment);
        }
    }
    for (i, exp) in experiments.iter().enumerate() {
        let mine: Vec<_> = results
            .errors
            .iter()
            .filter(|e| e.experiment == *exp)
            .cloned()
            .collect();
        let file = format!("errors_{i}.svg");
        figs.push(Figure {
            caption: format!(
                "Errors per detector in {exp}: false alarms (FP) and missed failures (FN) by \
                 the supervisor's failure reason."
            ),
            svg: plots::errors_svg(&mine, &format!("Errors per detector: {exp}"), &file)?,
            file,
        });
    }
    for (i, m) in results.traces.maps.iter().enumerate() {
        let path = if m.path.is_absolute() {
            m.path.clone()
        } else {
            dir.join(&m.path)
        };
        let svg = std::fs::read_to_string(&path).map_err(|source| EvalError::Io {
            action: "reading map",
            path: path.clone(),
            source,
        })?;
        if !svg.contains("<svg") {
            return Err(EvalError::Invalid {
                field: format!("traces.maps[{i}].path"),
                problem: format!("{} is not an SVG file", path.display()),
            });
        }
        figs.push(Figure {
            file: format!("map_{i}.svg"),
            caption: format!("Top-down map: {}", m.caption),
            svg,
        });
    }
    Ok(figs)
}
