//! Judging executions after the fact: one simulation of each execution, many checkers.
//!
//! Without recovery and with end checks only, a checker cannot change what the robot does
//! before the execution stops: the world runs the same until the first detected failure, and
//! the stop only cuts the rest off. So the executions of a row can be simulated once, with
//! nothing stopping them ([`record_executions`]), and every checker's row judged from those
//! records ([`judge_recorded`]) as [`execute`] would have judged it live, bit for bit: the same
//! checks on the same windows, the same stop, the same record up to the stop. `planguard
//! reproduce` judges its Table 1-3 rows, the held-out scenes' rows and the controllers'
//! completion rows this way (about a quarter of its CPU time was these rows' simulations).
//!
//! Recovery and online monitoring change what happens after a check, so their rows still run
//! live; [`judge_recorded`] refuses them.

use rayon::prelude::*;

use planguard_sim::{
    episode_seed, AfterAction, EpisodeObserver, EpisodeRecord, RobotModel, Scenario, Task,
};

use crate::checks::{ActionChecker, AlwaysSuccess};
use crate::controllers::Controllers;
use crate::error::{PlanError, Result};
use crate::executor::{execute, finish, gather, observer, One};
use crate::options::{ExecuteOptions, Monitor, Recovery};
use crate::trace::ExecutionReport;

/// Runs `options.runs` executions of `task` with nothing stopping them (every check says
/// "success") and returns their simulator records, in run order: the input of
/// [`judge_recorded`]. `options.recover` and `options.monitor` are ignored (none, end checks).
pub fn record_executions(
    robot: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    controllers: &Controllers,
    options: &ExecuteOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>> {
    let mut opts = options.clone().keep_records(true);
    opts.recover = Recovery::None;
    opts.monitor = Monitor::End;
    // A one-step window: the checker is never read, and no action is too short for it.
    let always = AlwaysSuccess { window_len: 1 };
    let report = execute(robot, scenario, task, controllers, &always, &opts, progress)?;
    Ok(report.records)
}

/// The report [`execute`] gives with `checker` and `options`, from `records` of the same
/// executions run with nothing stopping them ([`record_executions`] with the same options).
///
/// Errors on options with recovery or online monitoring (a checker changes what happens next
/// there), and on records that are not `options`' executions (a count or a seed that differs).
pub fn judge_recorded(
    robot: &RobotModel,
    task: &Task,
    checker: &dyn ActionChecker,
    options: &ExecuteOptions,
    records: &[EpisodeRecord],
) -> Result<ExecutionReport> {
    options.validate()?;
    if options.recover != Recovery::None || options.monitor != Monitor::End {
        return Err(PlanError::Stage {
            stage: "judging recorded executions".into(),
            message: "recovery and online monitoring change the execution after a check: \
                      run them live (execute)"
                .into(),
        });
    }
    if records.len() != options.runs {
        return Err(PlanError::Stage {
            stage: "judging recorded executions".into(),
            message: format!("{} records for {} executions", records.len(), options.runs),
        });
    }
    let results: Vec<Result<One>> = records
        .par_iter()
        .enumerate()
        .map(|(run, rec)| judge_one(robot, task, checker, options, run, rec))
        .collect();
    gather(results, task, options, checker)
}

/// Execution `run` judged from its record: its actions' ends shown to the observer in order,
/// as the runner shows them, until the observer stops the execution.
fn judge_one(
    robot: &RobotModel,
    task: &Task,
    checker: &dyn ActionChecker,
    opts: &ExecuteOptions,
    run: usize,
    rec: &EpisodeRecord,
) -> Result<One> {
    let seed = episode_seed(opts.seed, run);
    if rec.seed != seed || rec.task != task.name {
        return Err(PlanError::Stage {
            stage: "judging recorded executions".into(),
            message: format!(
                "record {run} is of task `{}` with seed {}, not of `{}` with seed {seed}",
                rec.task, rec.seed, task.name
            ),
        });
    }
    let grip = std::rc::Rc::new(std::cell::Cell::new(1.0));
    let mut obs = observer(robot, checker, opts, &opts.episode, &rec.draw, grip)?;
    // End checks read only the action's own steps (`action_states`), so the whole record
    // shows each observer call what the record so far showed live.
    let mut stopped = None;
    for (k, a) in rec.actions.iter().enumerate() {
        if obs.on_action_end(a, rec) == AfterAction::StopEpisode {
            stopped = Some(k);
            break;
        }
    }
    let rec = match (stopped, opts.keep_records) {
        (Some(k), keep) => rec.stopped_after(k, keep),
        (None, true) => rec.clone(),
        (None, false) => rec.without_steps(),
    };
    finish(obs, rec, task, opts, run, seed)
}
