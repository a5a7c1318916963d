//! planguard-experiments: the paper's experiments, from nothing to the report.
//!
//! [`reproduce`] is `planguard reproduce`: it collects D_M, records demonstrations, learns the
//! plans (Ours with 1/5/10/20 demos, Ours without fine-tuning, the rule-based baseline and the
//! same network trained from scratch on rule-labelled windows), runs every row of the paper's
//! Tables 1-3 and Figure 3 (plus recovery and online monitoring), fills a
//! [`planguard_eval::Results`] and writes the report. Every intermediate is cached under the
//! output folder, keyed by the settings it was made from, so a rerun resumes and a settings
//! change recomputes only what it affects. [`rebuild_report`] is `planguard report`.
//! The protocol, the settings and the cache layout are in `docs/reproduce.md`.
//!
//! ```no_run
//! use planguard_experiments::{reproduce, ReproduceConfig};
//! let cfg = ReproduceConfig::quick("report-quick");
//! let (results, files) = reproduce(&cfg, vec!["example".into()], &mut |line| eprintln!("{line}"))?;
//! println!("{} Table 1 rows, report at {}", results.table1.len(), files.html.display());
//! # Ok::<(), planguard_experiments::ExperimentError>(())
//! ```

mod anomaly;
mod cache;
mod config;
mod error;
mod pipeline;

pub use anomaly::{AnomalyChecker, ANOMALY_ALPHA};
pub use cache::PIPELINE_REVISION;
pub use config::{ours_plus_settings, AssetPaths, LongTask, ReproduceConfig};
pub use error::{ExperimentError, Result};
pub use pipeline::{rebuild_report, reproduce, RowResult};
