//! The stages of [`crate::learn`], one module each, in the order they run. Each is a function
//! `run(&mut Run, inputs...) -> Result<Output>`: it says on `Run::on` when it starts and ends,
//! reuses its cached result when its key matches, and records its time.

use std::collections::BTreeMap;
use std::path::Path;

use planguard_util::cache::Lookup;

use crate::Result;
use planguard_data::Episode;
use planguard_nn as nn;

use crate::{episode_sequence, goal_sequence, Cache, GoalContext, LearnConfig, LearnEvent};

pub(crate) mod action_model;
pub(crate) mod bundle;
pub(crate) mod controllers;
pub(crate) mod detect_model;
pub(crate) mod detectors;
pub(crate) mod monitors;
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

/// Where a cached stage's result comes from ([`Run::source`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Source<'p> {
    /// A folder the user gave (`--action-model`, `--detect-model`): loaded, never computed.
    Given(&'p Path),
    /// The cache holds a finished result with this run's key: loaded.
    Cached,
    /// Computed now; `resume` when the cache holds an unfinished one with this run's key.
    Compute {
        /// Start from the unfinished result's last checkpoint.
        resume: bool,
    },
}

impl Run<'_> {
    /// Where stage `name` (cache entry `entry`, keyed by `key`) gets its result, decided once
    /// for every cached stage: the folder `given` if any, else the cache if it holds a finished
    /// result with this key, else a computation. Says which on [`Run::on`] (a stale key's reason
    /// first), records a reused stage in [`Run::cached`], and marks a stage about to be computed
    /// as unfinished, so a run stopped mid-way resumes or recomputes it, never reuses it.
    pub fn source<'p>(
        &mut self,
        name: &'static str,
        entry: &str,
        key: &serde_json::Value,
        given: Option<&'p Path>,
    ) -> Result<Source<'p>> {
        if let Some(p) = given {
            (self.on)(&LearnEvent::Stage { name, cached: true });
            self.cached.push(format!("{name} (given)"));
            return Ok(Source::Given(p));
        }
        let state = self.cache.state(entry, key);
        if state == Lookup::Hit(()) {
            (self.on)(&LearnEvent::Stage { name, cached: true });
            self.cached.push(name.to_string());
            return Ok(Source::Cached);
        }
        if let Lookup::Stale(reason) = &state {
            (self.on)(&LearnEvent::Stale {
                stage: name,
                reason: reason.clone(),
            });
        }
        (self.on)(&LearnEvent::Stage {
            name,
            cached: false,
        });
        self.cache.mark(entry, key, false)?;
        Ok(Source::Compute {
            resume: state == Lookup::Unfinished,
        })
    }
}

/// The sequence a Detector (and the Detect Model) reads of an episode: its state, then the
/// action's goal in the robot's frame when `cfg.fine_tune.goal_features` asks for it.
pub(crate) fn detector_sequence(
    cfg: &LearnConfig,
    names: &[String],
    ep: &Episode,
    labels: &[usize],
) -> Result<nn::Sequence> {
    if cfg.fine_tune.goal_features {
        let g = GoalContext {
            task: &cfg.task,
            robot: &cfg.robot,
            names,
        };
        goal_sequence(ep, labels, &g)
    } else {
        episode_sequence(ep, false)
    }
}
