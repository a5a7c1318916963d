//! Plan executions as replayable files, and re-running one execution of `planguard run`.
//!
//! A dataset keeps no ground truth and no detector probabilities; a plan execution has both in
//! the executor's [`ExecutionTrace`] and the simulator's [`EpisodeRecord`]. Two ways to get
//! them: [`execute_run`] runs execution N of `planguard run --plan P --scenario S --seed K`
//! again (the same world and noise, bit for bit: everything in an execution derives from its
//! episode seed), and [`ExecutionRecording`] keeps one on disk (JSON) for a later replay.

use crate::error::{invalid, io, ReplayError, Result};
use planguard_plan::ExecutionTrace;
use planguard_plan::{ExecuteOptions, FailureAwarePlan};
use planguard_sim::{episode_seed, ActionKind, EpisodeRecord, RobotModel, Scenario};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The `format` of an [`ExecutionRecording`] file.
pub const RECORDING_FORMAT: &str = "planguard-execution/1";

/// One plan execution, kept for replay: the executor's trace (verdicts, probabilities) and the
/// simulator's record (states, true base and cube paths, the drawn scene).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecutionRecording {
    /// Always [`RECORDING_FORMAT`]; other values are refused on load.
    pub format: String,
    /// The plan bundle that ran (as given).
    pub plan: String,
    /// Each detector's decision threshold, by action kind label.
    pub thresholds: BTreeMap<String, f64>,
    /// The executor's trace.
    pub trace: ExecutionTrace,
    /// The simulator's record.
    pub record: EpisodeRecord,
    /// With online monitoring: every online check's `[time (s), success probability]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub online_probability: Vec<[f64; 2]>,
}

impl ExecutionRecording {
    /// A recording of one execution of `plan` (its thresholds are copied from the plan).
    pub fn new(
        plan_name: &str,
        plan: &FailureAwarePlan,
        trace: ExecutionTrace,
        record: EpisodeRecord,
    ) -> Self {
        let thresholds = ActionKind::ALL
            .into_iter()
            .filter_map(|k| {
                plan.detector(k)
                    .map(|d| (k.label().to_string(), d.threshold))
            })
            .collect();
        ExecutionRecording {
            format: RECORDING_FORMAT.into(),
            plan: plan_name.into(),
            thresholds,
            trace,
            record,
            online_probability: Vec::new(),
        }
    }

    /// The threshold of `kind`'s detector (0.5, the fine-tuning default, if not recorded).
    pub fn threshold(&self, kind: ActionKind) -> f64 {
        self.thresholds.get(kind.label()).copied().unwrap_or(0.5)
    }

    /// Writes the recording as JSON through a temp file and a rename.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string(self)
            .map_err(|e| invalid(path, format!("cannot encode the recording: {e}")))?;
        planguard_util::write_atomic(path, text.as_bytes())?;
        Ok(())
    }

    /// Reads a recording; a corrupt file or another format is an error naming the file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| invalid(path, format!("invalid JSON: {e}")))?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(RECORDING_FORMAT) => {}
            Some(other) => {
                return Err(invalid(
                    path,
                    format!("format `{other}`, expected `{RECORDING_FORMAT}`"),
                ))
            }
            None => return Err(invalid(path, "no `format` key: not an execution recording")),
        }
        serde_json::from_value(value).map_err(|e| invalid(path, format!("recording: {e}")))
    }

    /// The file name of run `run` in a recording folder (`run_000003.json`).
    pub fn file_name(run: usize) -> String {
        format!("run_{run:06}.json")
    }
}

/// The base seed whose execution 0 is execution `run` of a batch started with `seed`:
/// `episode_seed(single_run_seed(seed, run), 0) == episode_seed(seed, run)`, so one execution
/// can be run again alone. (1,000,003, the seed multiplier, is odd, hence invertible modulo
/// 2^64.)
pub fn single_run_seed(seed: u64, run: usize) -> u64 {
    const M: u64 = 1_000_003;
    // Newton's iteration for the inverse modulo 2^64: each step doubles the correct bits.
    let mut inv: u64 = M;
    for _ in 0..6 {
        inv = inv.wrapping_mul(2u64.wrapping_sub(M.wrapping_mul(inv)));
    }
    episode_seed(seed, run).wrapping_mul(inv)
}

/// Runs execution `run` of `planguard run --plan PLAN --scenario S --seed options.seed` again,
/// alone, keeping the simulator's record; the trace's `run` is set to `run`.
pub fn execute_run(
    plan_name: &str,
    plan: &FailureAwarePlan,
    robot: &RobotModel,
    scenario: &Scenario,
    options: &ExecuteOptions,
    run: usize,
) -> Result<ExecutionRecording> {
    // The world must give the plan's detectors the features they were trained on, as
    // `planguard run` sets it.
    let mut episode = options.episode.clone();
    episode.world.object_perception = plan.manifest().object_perception;
    let opts = options
        .clone()
        .episode(episode)
        .runs(1)
        .seed(single_run_seed(options.seed, run))
        .keep_records(true);
    let mut report = plan
        .execute(robot, scenario, &opts)
        .map_err(|e| ReplayError::Plan {
            context: format!("{plan_name}: execution {run}"),
            err: e,
        })?;
    let (Some(mut trace), Some(record)) = (report.traces.pop(), report.records.pop()) else {
        return Err(invalid(
            plan_name,
            "the executor returned no trace or record",
        ));
    };
    debug_assert_eq!(trace.seed, episode_seed(options.seed, run));
    trace.run = run;
    let mut rec = ExecutionRecording::new(plan_name, plan, trace, record);
    rec.online_probability = report.online_probability.pop().unwrap_or_default();
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_run_seed_gives_the_same_episode_seed() {
        for seed in [0u64, 1, 7, 100, u64::MAX, 123_456_789_012] {
            for run in [0usize, 1, 3, 49, 1000] {
                assert_eq!(
                    episode_seed(single_run_seed(seed, run), 0),
                    episode_seed(seed, run),
                    "seed {seed} run {run}"
                );
            }
        }
    }

    #[test]
    fn file_names_sort_by_run() {
        assert_eq!(ExecutionRecording::file_name(3), "run_000003.json");
        assert!(ExecutionRecording::file_name(10) > ExecutionRecording::file_name(9));
    }
}
