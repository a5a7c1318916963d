//! The stages of [`crate::learn`], one module each, in the order they run. Each is a function
//! `run(&mut Run, inputs...) -> Result<Output>`: it says on `Run::on` when it starts and ends,
//! reuses its cached result when its key matches, and records its time.

use std::collections::BTreeMap;

use planguard_data::Episode;
use planguard_nn as nn;
use planguard_plan::Result;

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
