//! What `planguard replay INPUT --episode N` reads: a dataset, a report folder, a plan bundle
//! (run again) or execution recordings.

use crate::error::{invalid, ReplayError, Result};
use crate::recording::{execute_run, ExecutionRecording};
use crate::replay::Replay;
use planguard_data::Dataset;
use planguard_plan::{ExecuteOptions, FailureAwarePlan};
use planguard_sim::{RobotModel, Scenario};
use std::path::{Path, PathBuf};

/// The kinds of input replay understands.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Input {
    /// A planguard dataset folder (`meta/info.json`): D_M or demonstrations.
    Dataset(PathBuf),
    /// A `planguard reproduce` report folder: its dataset `data/SOURCE` and, if present, the
    /// plan `plans/ours-5` for detector probabilities.
    Report(PathBuf),
    /// A plan bundle (`plan.json`): execution N is run again (needs a scenario).
    Plan(PathBuf),
    /// One execution recording file (`*.json`).
    Recording(PathBuf),
    /// A folder of recordings (`run_NNNNNN.json`): execution N is `run_N`.
    Recordings(PathBuf),
}

impl Input {
    /// Finds out what `path` is; anything else is [`ReplayError::UnknownInput`].
    pub fn classify(path: &Path) -> Result<Input> {
        let unknown = |problem: &str| ReplayError::UnknownInput {
            path: path.to_path_buf(),
            problem: problem.into(),
        };
        if path.is_file() {
            return if path.extension().is_some_and(|e| e == "json") {
                Ok(Input::Recording(path.to_path_buf()))
            } else {
                Err(unknown("a file that is not .json"))
            };
        }
        if !path.is_dir() {
            return Err(unknown("it does not exist"));
        }
        if path.join("meta").join("info.json").is_file() {
            return Ok(Input::Dataset(path.to_path_buf()));
        }
        if path.join("plan.json").is_file() {
            return Ok(Input::Plan(path.to_path_buf()));
        }
        if path.join("data").is_dir() {
            return Ok(Input::Report(path.to_path_buf()));
        }
        let has_runs = std::fs::read_dir(path)
            .map_err(crate::error::io(path))?
            .filter_map(|e| e.ok())
            .any(|e| {
                let n = e.file_name().to_string_lossy().to_string();
                n.starts_with("run_") && n.ends_with(".json")
            });
        if has_runs {
            return Ok(Input::Recordings(path.to_path_buf()));
        }
        Err(unknown("a folder with none of these"))
    }
}

/// Everything `planguard replay` needs besides the output file. `Default`: episode 0, the
/// default robot, the `random` dataset of a report, detector probabilities every 5 steps,
/// random executions re-simulated for their truth.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayRequest {
    /// The input path (see [`Input`]).
    pub input: PathBuf,
    /// The dataset episode index, or the execution's run index.
    pub episode: u64,
    /// The robot description (URDF).
    pub robot: PathBuf,
    /// For a report folder: which dataset under `data/` (`random`, `demos`, ...).
    pub source: String,
    /// A plan bundle whose detectors judge a dataset episode's fragments (a report folder
    /// defaults to its `plans/ours-5`); ignored for executions, which carry their own verdicts.
    pub plan: Option<PathBuf>,
    /// Do not add detector probabilities to a dataset episode.
    pub no_detectors: bool,
    /// For a plan bundle: the scenario to execute it in.
    pub scenario: Option<PathBuf>,
    /// For a plan bundle: how `planguard run` was called (its seed, recovery, monitoring).
    pub execute: ExecuteOptions,
    /// Detector probabilities of a dataset episode every this many steps.
    pub every: usize,
    /// Re-simulate a random execution of D_M for the true base and cube paths (see
    /// [`crate::replay::resimulate_random`]).
    pub resimulate: bool,
}

impl Default for ReplayRequest {
    fn default() -> Self {
        ReplayRequest {
            input: PathBuf::new(),
            episode: 0,
            robot: PathBuf::from(planguard_sim::DEFAULT_ROBOT),
            source: "random".into(),
            plan: None,
            no_detectors: false,
            scenario: None,
            execute: ExecuteOptions::default(),
            every: 5,
            resimulate: true,
        }
    }
}

fn load_plan(dir: &Path) -> Result<FailureAwarePlan> {
    FailureAwarePlan::load(dir).map_err(|e| ReplayError::Plan {
        context: format!("{}: load plan", dir.display()),
        err: e,
    })
}

/// Builds the replay a request asks for.
pub fn build_replay(req: &ReplayRequest) -> Result<Replay> {
    let robot = RobotModel::load(&req.robot)?;
    let from_dataset = |dir: &Path, plan: Option<PathBuf>| -> Result<Replay> {
        let ds = Dataset::open(dir)?;
        let mut r = Replay::from_dataset(&ds, req.episode, &robot, req.resimulate)?;
        if let Some(p) = plan.filter(|_| !req.no_detectors) {
            let plan = load_plan(&p)?;
            r.add_detector_probabilities(&plan, &p, req.every)?;
        }
        Ok(r)
    };
    let from_recording = |title: &str, rec: &ExecutionRecording| {
        Replay::from_execution(
            title,
            &rec.record,
            &rec.trace,
            &|k| rec.threshold(k),
            &robot,
        )
    };
    // A recording's running probabilities come from --plan or, if it is still there, the plan
    // that ran.
    let with_running = |mut r: Replay, rec: &ExecutionRecording| -> Result<Replay> {
        r.add_online_probabilities(&rec.online_probability);
        let plan = req.plan.clone().or_else(|| {
            let p = PathBuf::from(&rec.plan);
            p.join("plan.json").is_file().then_some(p)
        });
        if let Some(p) = plan.filter(|_| !req.no_detectors) {
            r.add_detector_probabilities(&load_plan(&p)?, &p, req.every)?;
        }
        Ok(r)
    };
    match Input::classify(&req.input)? {
        Input::Dataset(dir) => from_dataset(&dir, req.plan.clone()),
        Input::Report(dir) => {
            let data = dir.join("data").join(&req.source);
            if !data.join("meta").join("info.json").is_file() {
                let have: Vec<String> = std::fs::read_dir(dir.join("data"))
                    .map_err(crate::error::io(dir.join("data")))?
                    .filter_map(|e| e.ok())
                    .filter(|e| e.path().join("meta").join("info.json").is_file())
                    .map(|e| e.file_name().to_string_lossy().to_string())
                    .collect::<std::collections::BTreeSet<_>>()
                    .into_iter()
                    .collect();
                return Err(invalid(
                    &data,
                    format!(
                        "no dataset `{}` in this report (datasets: {}); choose one with --source",
                        req.source,
                        if have.is_empty() {
                            "none".into()
                        } else {
                            have.join(", ")
                        }
                    ),
                ));
            }
            let plan = req.plan.clone().or_else(|| {
                let p = dir.join("plans").join("ours-5");
                p.join("plan.json").is_file().then_some(p)
            });
            from_dataset(&data, plan)
        }
        Input::Plan(dir) => {
            let scenario_path = req.scenario.as_ref().ok_or_else(|| {
                invalid(
                    &dir,
                    "a plan bundle is replayed by running it again: give --scenario (and the \
                     --seed of `planguard run`)",
                )
            })?;
            let scenario = Scenario::load(scenario_path)?;
            let plan = load_plan(&dir)?;
            let name = dir.display().to_string();
            let run = usize::try_from(req.episode)
                .map_err(|_| invalid(&dir, format!("execution {} is too large", req.episode)))?;
            let rec = execute_run(&name, &plan, &robot, &scenario, &req.execute, run)?;
            let title = format!(
                "{name} execution {run} ({}, seed {})",
                scenario.name, req.execute.seed
            );
            let mut r = from_recording(&title, &rec)?;
            r.add_online_probabilities(&rec.online_probability);
            if !req.no_detectors {
                r.add_detector_probabilities(&plan, &dir, req.every)?;
            }
            Ok(r)
        }
        Input::Recording(file) => {
            let rec = ExecutionRecording::load(&file)?;
            let r = from_recording(&file.display().to_string(), &rec)?;
            with_running(r, &rec)
        }
        Input::Recordings(dir) => {
            let run = usize::try_from(req.episode).unwrap_or(usize::MAX);
            let file = dir.join(ExecutionRecording::file_name(run));
            if !file.is_file() {
                let mut have: Vec<u64> = std::fs::read_dir(&dir)
                    .map_err(crate::error::io(&dir))?
                    .filter_map(|e| e.ok())
                    .filter_map(|e| {
                        let n = e.file_name().to_string_lossy().to_string();
                        n.strip_prefix("run_")?.strip_suffix(".json")?.parse().ok()
                    })
                    .collect();
                have.sort_unstable();
                return Err(ReplayError::UnknownEpisode {
                    path: dir,
                    episode: req.episode,
                    available: have
                        .iter()
                        .map(u64::to_string)
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
            let rec = ExecutionRecording::load(&file)?;
            let r = from_recording(&file.display().to_string(), &rec)?;
            with_running(r, &rec)
        }
    }
}
