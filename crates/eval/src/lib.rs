//! planguard-eval: the paper's metrics, baselines, experiments and report.
//!
//! The metrics follow the paper's own vocabulary (section 4.2), which differs from the usual
//! binary-classification one: a *positive* verdict is the detector saying "the action
//! succeeded". See [`Judgement`] for the exact mapping.
//!
//! The report side: an experiment runner fills a [`Results`] (the schema of `results.json`),
//! and [`write_report`] writes `report.md`, a self-contained `index.html` and the figures, each
//! table beside the paper's printed numbers ([`paper`]).

mod baseline;
mod metrics;
pub mod paper;
pub mod plots;
mod report;
mod results;

pub use baseline::{BaselineError, IntervalOptions, IntervalPostcondition};
pub use metrics::{wilson_interval, ConfusionCounts, ExecutionSummary, Judgement, TableRow};
pub use paper::{PaperRow, PaperTable1Row, PAPER_INCONSISTENCIES};
pub use plots::{
    convergence_bands, errors_svg, figure3_svg, probability_svg, segmentation_svg, ConvergenceBand,
    DETECTOR_ORDER,
};
pub use report::{render_report, write_report, Figure, RenderedReport, ReportFiles};
pub use results::{
    AblationRow, ActionSegment, ConvergenceCurve, DelayStats, ErrorCount, EvalError, MapFigure,
    MonitoringRow, NamedSeed, ProbabilityTrace, Provenance, RecoveryRow, RequestType, Results,
    SegmentationTrace, StageTiming, Table1Row, Table2Row, Table3Row, Traces,
    RESULTS_FORMAT_VERSION,
};
