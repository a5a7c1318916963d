//! planguard-eval: the paper's metrics, baselines, experiments and report.
//!
//! The metrics follow the paper's own vocabulary (section 4.2), which differs from the usual
//! binary-classification one: a *positive* verdict is the detector saying "the action
//! succeeded". See [`Judgement`] for the exact mapping.

mod baseline;
mod metrics;

pub use baseline::{BaselineError, IntervalOptions, IntervalPostcondition};
pub use metrics::{wilson_interval, ConfusionCounts, ExecutionSummary, Judgement, TableRow};
