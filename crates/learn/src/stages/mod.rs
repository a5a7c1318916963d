//! The stages of [`crate::learn`], one module each, in the order they run. Each is a function
//! `run(&mut Run, inputs...) -> Result<Output>`: it says on `Run::on` when it starts and ends,
//! reuses its cached result when its key matches, and records its time.

use std::collections::BTreeMap;

use crate::{Cache, LearnConfig, LearnEvent};

pub(crate) mod action_model;
pub(crate) mod controllers;
pub(crate) mod detect_model;
pub(crate) mod segment;

/// What every stage of one learning run shares.
pub(crate) struct Run<'a> {
    /// The run's settings.
    pub cfg: &'a LearnConfig,
    /// The stages' cache folder.
    pub cache: Cache,
    /// Where the stages report progress.
    pub on: &'a mut dyn FnMut(&LearnEvent),
    /// Seconds per stage, by its key in plan.json.
    pub timings: BTreeMap<String, f64>,
    /// The stages reused from the cache (or given).
    pub cached: Vec<String>,
    /// Notes for plan.json's provenance.
    pub notes: Vec<String>,
}
