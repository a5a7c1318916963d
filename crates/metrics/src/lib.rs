//! The paper's metrics with the paper's meanings (section 4.2): a *positive* verdict says "the
//! action succeeded", so TN is a failure correctly detected.
//!
//! - [`Judgement`]: one check beside the supervisor's truth (TP, TN, FP, FN);
//! - [`ConfusionCounts`], [`TableRow`]: Tables 1 and 2's rows (cnt, accuracy, #ES, #EF);
//! - [`ErrorCount`]: Table 3's false alarms and missed failures by reason;
//! - [`wilson_interval`]: the confidence interval beside every rate.
//!
//! Its own crate, with serde as its only dependency, so that the plan executor scores its
//! checks without building the report and its plots (`planguard-eval` re-exports all of it).

mod counts;
mod errors;

pub use counts::{wilson_interval, ConfusionCounts, ExecutionSummary, Judgement, TableRow};
pub use errors::ErrorCount;

/// The paper's detectors, in plan order: panels, bars and Table 3's rows follow this order,
/// other detector names come after, alphabetically.
pub const DETECTOR_ORDER: [&str; 4] = ["move", "pick", "transport", "place"];
