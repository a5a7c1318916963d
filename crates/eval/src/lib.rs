//! planguard-eval: the paper's metrics, baselines, experiments and report.
//!
//! The metrics follow the paper's own vocabulary (section 4.2), which differs from the usual
//! binary-classification one: a *positive* verdict is the detector saying "the action
//! succeeded". See [`Judgement`] for the exact mapping.
//!
//! The report side: an experiment runner fills a [`Results`] (the schema of `results.json`),
//! and [`write_report`] writes `report.md`, a self-contained `index.html` and the figures, each
//! table beside the paper's printed numbers ([`paper`]). The layout and every field of
//! `results.json` are described in `docs/report.md`.
//!
//! ```
//! use planguard_eval::{write_report, Judgement, Provenance, RequestType, Results, Table1Row, TableRow};
//! # fn main() -> Result<(), planguard_eval::EvalError> {
//! let mut results = Results::new("planguard reproduction", Provenance {
//!     command_line: vec!["planguard".into(), "reproduce".into()],
//!     machine_cores: 2,
//!     ..Default::default()
//! });
//! let mut row = TableRow::default();
//! row.add_execution(&[Judgement::Tp; 4], 4); // all four actions succeeded, judged so
//! row.add_execution(&[Judgement::Tp, Judgement::Tn], 4); // pick failed, detected
//! results.table1.push(Table1Row { approach: "Ours (5)".into(), request: RequestType::SeR, row, failed_demos: None });
//! let dir = std::env::temp_dir().join(format!("planguard-eval-doc-{}", std::process::id()));
//! let files = write_report(&results, &dir)?;
//! let md = std::fs::read_to_string(&files.markdown).unwrap();
//! assert!(md.contains("| Ours (5) | SeR | ours | 100.0% |")); // accuracy, 95% CI, ...
//! assert!(md.contains("| Ours (5) | SeR | ours | 6 | 5 | 1 | 0 | 0 |")); // the counts
//! assert!(md.contains("](figures/summary_table1.svg)")); // the summary chart
//! assert!(md.contains("*90.8%*")); // the paper's row beside it
//! # std::fs::remove_dir_all(&dir).ok();
//! # Ok(())
//! # }
//! ```

pub mod paper;
pub mod plots;
mod report;
mod results;

pub use paper::{PaperRow, PaperTable1Row, PAPER_INCONSISTENCIES};
pub use planguard_metrics::{
    wilson_interval, ConfusionCounts, ErrorCount, ExecutionSummary, Judgement, TableRow,
    DETECTOR_ORDER,
};
pub use plots::{
    convergence_bands, errors_svg, figure3_svg, forest_svg, probability_svg, segmentation_svg,
    ConvergenceBand, ForestLayout, ForestMark, ForestRow,
};
pub use report::{
    fill_document, render_report, seeds_accuracy_markdown, seeds_completion_markdown, write_report,
    Figure, FilledDocument, RenderedReport, ReportFiles, SourceRun, BLOCK_END, BLOCK_START,
};
pub use results::{
    demos_label, git_commit_of, AblationRow, ActionInterval, AlphaCalibration, AlphaRow,
    CompletionRow, ConvergenceCurve, DelayStats, EvalError, FirstFailure, GripRow, MapFigure,
    MonitoringRow, NamedSeed, ProbabilityTrace, Provenance, RecoveryRow, RequestType, Results,
    SceneRow, SegmentationTrace, StageTiming, Table1Row, Table2Row, Table3Row, Traces,
    RESULTS_FORMAT_VERSION,
};
