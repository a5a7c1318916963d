//! The episode runner: executes a task's actions with given controllers in a fresh world and
//! records, per control step, the state vector, the command vector, the active action and
//! ground-truth traces; per action, the supervisor's verdict.

use crate::error::Result;
use crate::rng::{derive_seed, Rng};
use crate::robot::RobotModel;
use crate::scenario::{EpisodeDraw, Scenario};
use crate::sensors::{FeatureLayout, Observation};
use crate::skills::{ActionController, ActionTargets, ScriptedController, SkillParams};
use crate::supervisor::{ActionMonitor, FailureReason, Tolerances};
use crate::task::{ActionKind, Task};
use crate::world::{RobotCommand, Truth, World, WorldConfig};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How episodes are run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeConfig {
    /// World settings.
    pub world: WorldConfig,
    /// Nominal skill parameters.
    pub skills: SkillParams,
    /// Perturbation scale of the skill parameters (0 = nominal; see [`SkillParams::perturbed`]).
    pub perturb_scale: f64,
    /// Supervisor tolerances.
    pub tolerances: Tolerances,
    /// Stop the episode after the first failed action (else continue with the next action).
    pub stop_on_failure: bool,
    /// Record the per-step state and command vectors (off for benchmarks).
    pub record_steps: bool,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            world: WorldConfig::default(),
            skills: SkillParams::default(),
            perturb_scale: 0.0,
            tolerances: Tolerances::default(),
            stop_on_failure: false,
            record_steps: true,
        }
    }
}

/// The outcome of one action of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionRecord {
    /// Index in the task.
    pub index: usize,
    /// Display name (`move`, `pick_2`, ...).
    pub name: String,
    /// Kind.
    pub kind: ActionKind,
    /// Supervisor verdict.
    pub success: bool,
    /// Failure reason.
    pub reason: Option<FailureReason>,
    /// First control step of the action (index into the step records).
    pub start_step: usize,
    /// One past the last step.
    pub end_step: usize,
    /// Simulated time at the start (s).
    pub start_time: f64,
    /// Simulated time at the end (s).
    pub end_time: f64,
    /// When the cube was lost mid-action (s), if it was.
    pub lost_at: Option<f64>,
    /// When the base first collided during the action (s).
    pub collision_at: Option<f64>,
    /// What the base first collided with (a wall or table name), if it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision_with: Option<String>,
    /// The controller timed out.
    pub timed_out: bool,
    /// Ended early by the step hook.
    pub aborted: bool,
    /// The targets the action was given.
    pub targets: ActionTargets,
}

/// Everything recorded about one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Episode seed.
    pub seed: u64,
    /// Task name.
    pub task: String,
    /// The draw (scene and physical parameters).
    pub draw: EpisodeDraw,
    /// Feature names of `states`.
    pub feature_names: Vec<String>,
    /// Per step: time (s).
    pub time: Vec<f64>,
    /// Per step: the state vector (observation before the command).
    pub states: Vec<Vec<f64>>,
    /// Per step: the command vector sent (layout [`RobotCommand::NAMES`]).
    pub commands: Vec<Vec<f64>>,
    /// Per step: index of the active action.
    pub action_index: Vec<usize>,
    /// Per step: true base pose (x, y, yaw) — ground truth, for maps only.
    pub truth_base: Vec<[f64; 3]>,
    /// Per step: true centre of each cube — ground truth, for maps only.
    pub truth_cubes: Vec<Vec<[f64; 3]>>,
    /// Per step: index of the cube held (ground truth), if any.
    pub truth_held: Vec<Option<usize>>,
    /// Per action outcomes (only the actions that ran).
    pub actions: Vec<ActionRecord>,
    /// Set when the episode could not complete (e.g. exploding physics), with the reason.
    pub invalid: Option<String>,
    /// Simulated seconds.
    pub sim_seconds: f64,
    /// Control steps.
    pub steps: usize,
}

impl EpisodeRecord {
    /// Whether any action failed (or the episode is invalid).
    pub fn any_failure(&self) -> bool {
        self.invalid.is_some() || self.actions.iter().any(|a| !a.success)
    }
}

/// What the per-step hook sees.
pub struct StepView<'a> {
    /// Control step index.
    pub step: usize,
    /// Simulated time.
    pub time: f64,
    /// Active action index.
    pub action_index: usize,
    /// The action's targets.
    pub targets: &'a ActionTargets,
    /// The observation of this step.
    pub observation: &'a Observation,
    /// The state vector of this step.
    pub state: &'a [f64],
    /// The command just computed.
    pub command: &'a RobotCommand,
    /// Ground truth (evaluation code only; a detector must not read it).
    pub truth: &'a Truth,
}

/// What the hook asks the runner to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepDecision {
    /// Keep going.
    Continue,
    /// End the current action now (it is judged as it stands).
    EndAction,
    /// End the episode now (after judging the current action).
    StopEpisode,
}

/// Makes the controller for each action.
pub trait ControllerFactory {
    /// The controller for action `index` with `targets`.
    fn make(
        &mut self,
        index: usize,
        targets: &ActionTargets,
        draw: &EpisodeDraw,
    ) -> Box<dyn ActionController>;

    /// Asks the controllers made from now on to grip `factor` times as firmly as they would
    /// (recovery's firmer re-grasps; 1 = as made). Returns whether this factory does it
    /// itself; when it returns `false` (the default) the caller scales the close commands.
    /// Why a factory may need to: a controller that servos its grip to a measured effort
    /// would read a force scaled after it as a stronger finger and take the scaling back.
    fn set_grip_factor(&mut self, _factor: f64) -> bool {
        false
    }
}

/// The scripted skills, optionally perturbed per action from a seeded stream.
pub struct ScriptedFactory {
    model: RobotModel,
    params: SkillParams,
    scale: f64,
    rng: Rng,
    dt: f64,
}

impl ScriptedFactory {
    /// Scripted skills with `params`, perturbed with `scale` from the episode `seed`.
    pub fn new(model: RobotModel, params: SkillParams, scale: f64, seed: u64, dt: f64) -> Self {
        Self {
            model,
            params,
            scale,
            rng: Rng::new(derive_seed(seed, "skills")),
            dt,
        }
    }
}

impl ControllerFactory for ScriptedFactory {
    fn make(
        &mut self,
        _index: usize,
        targets: &ActionTargets,
        draw: &EpisodeDraw,
    ) -> Box<dyn ActionController> {
        let p = self.params.perturbed(&mut self.rng, self.scale);
        Box::new(ScriptedController::new(
            targets.kind,
            p,
            self.model.clone(),
            draw.clone(),
            self.dt,
        ))
    }
}

/// Skill parameters of action `index` as the factory will use them (the targets depend on
/// the goal offsets).
fn targets_for(
    task: &Task,
    index: usize,
    draw: &EpisodeDraw,
    model: &RobotModel,
    params: &SkillParams,
) -> ActionTargets {
    ActionTargets::compute(task, index, draw, model, params)
}

/// Runs one episode of `task` in the world drawn from `scenario` with `seed`, using
/// `factory`'s controllers; `hook` (if any) sees every step and may end actions early.
pub fn run_episode(
    model: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    seed: u64,
    cfg: &EpisodeConfig,
    factory: &mut dyn ControllerFactory,
    hook: Option<&mut dyn FnMut(&StepView) -> StepDecision>,
) -> Result<EpisodeRecord> {
    task.validate(scenario)?;
    let draw = scenario.draw(seed);
    run_draw(model, draw, task, cfg, factory, hook)
}

/// What an [`EpisodeObserver`] asks the runner to do once an action has ended.
#[derive(Debug, Clone, PartialEq)]
pub enum AfterAction {
    /// Go on with the next action (or stop if [`EpisodeConfig::stop_on_failure`] says so).
    /// After a recovery action: the next pending recovery action, or else the task action
    /// that failed, again.
    Continue,
    /// End the episode here.
    StopEpisode,
    /// Run the same action again, with a new controller from the factory (recovery).
    Retry,
    /// Run the same action again with these targets instead of the task's (recovery: a
    /// re-grasp aimed at the cube where the sensors now see it, not where the map had it).
    RetryWith(ActionTargets),
    /// Recovery: run these actions (each with a controller from the factory for its targets'
    /// kind), then the task action whose index the ended action had, again. They replace any
    /// recovery actions still pending. Their outcomes carry that index, so per-index scoring
    /// (the last attempt of each index) still works; the observer judges them like any other.
    /// Why targets and not kinds: a dropped cube is picked where it now lies, which only the
    /// observer (from the robot's sensors) knows, not the task's map.
    Recover(Vec<ActionTargets>),
}

/// Watches an episode as it runs: every control step, and the end of every action.
///
/// This is how a failure-aware plan executes: its executor judges each finished action from the
/// recorded sensor states (never from the truth that [`StepView`] also carries) and decides
/// whether the plan goes on. Both methods default to "keep going".
pub trait EpisodeObserver {
    /// Called every control step, before the command is applied.
    fn on_step(&mut self, _view: &StepView) -> StepDecision {
        StepDecision::Continue
    }
    /// Called when an action has ended, with its supervisor outcome (for evaluation) and the
    /// record so far (`record.states[outcome.start_step..outcome.end_step]` are its states when
    /// steps are recorded).
    fn on_action_end(&mut self, _outcome: &ActionRecord, _record: &EpisodeRecord) -> AfterAction {
        AfterAction::Continue
    }
}

/// The plain per-step hook of [`run_draw`] as an observer.
struct StepHook<'a, 'b>(&'a mut (dyn FnMut(&StepView) -> StepDecision + 'b));

impl EpisodeObserver for StepHook<'_, '_> {
    fn on_step(&mut self, view: &StepView) -> StepDecision {
        (self.0)(view)
    }
}

/// Observes nothing.
struct NoObserver;

impl EpisodeObserver for NoObserver {}

/// Like [`run_episode`], for an explicit draw (to replay a recorded episode).
pub fn run_draw(
    model: &RobotModel,
    draw: EpisodeDraw,
    task: &Task,
    cfg: &EpisodeConfig,
    factory: &mut dyn ControllerFactory,
    hook: Option<&mut (dyn FnMut(&StepView) -> StepDecision + '_)>,
) -> Result<EpisodeRecord> {
    match hook {
        Some(h) => run_draw_observed(model, draw, task, cfg, factory, &mut StepHook(h)),
        None => run_draw_observed(model, draw, task, cfg, factory, &mut NoObserver),
    }
}

/// Like [`run_draw`], with an [`EpisodeObserver`] that sees every step and judges every action's
/// end (it may stop the episode or retry the action).
pub fn run_draw_observed(
    model: &RobotModel,
    draw: EpisodeDraw,
    task: &Task,
    cfg: &EpisodeConfig,
    factory: &mut dyn ControllerFactory,
    observer: &mut dyn EpisodeObserver,
) -> Result<EpisodeRecord> {
    let mut world = World::new(model.clone(), draw.clone(), cfg.world.clone())?;
    let layout: FeatureLayout = world.layout().clone();
    let mut rec = EpisodeRecord::empty(draw.clone(), task, &layout);
    if let Some(why) = crate::skills::unreachable_target(task, &draw, model, &cfg.skills) {
        rec.invalid = Some(why);
        return Ok(rec);
    }
    let mut obs = world.observe();
    let mut truth = world.truth();
    let max_steps = (cfg.skills.timeout * cfg.world.control_hz * 1.5) as usize + 100;
    let mut index = 0usize;
    // Recovery actions asked for by the observer, run before task action `index` again.
    let mut pending: std::collections::VecDeque<ActionTargets> = Default::default();
    // Targets the observer gave for the next run of task action `index` (AfterAction::RetryWith).
    let mut retry_targets: Option<ActionTargets> = None;
    'actions: while index < task.actions.len() {
        let (targets, recovery) = match pending.pop_front() {
            Some(t) => (t, true),
            None => (
                retry_targets
                    .take()
                    .unwrap_or_else(|| targets_for(task, index, &draw, model, &cfg.skills)),
                false,
            ),
        };
        if let Some(cube) = &targets.cube {
            // The camera follows the cube this action is about (the first cube until then).
            world.track_cube(cube);
        }
        let mut ctrl = factory.make(index, &targets, &draw);
        let mut monitor = ActionMonitor::begin(&targets, &draw, &truth, cfg.tolerances.clone());
        let start_step = rec.steps;
        let start_time = world.time();
        ctrl.start(&obs, &targets);
        let mut timed_out = false;
        let mut aborted = false;
        let mut stop = false;
        let mut n = 0usize;
        loop {
            let out = ctrl.step(&obs);
            if out.done {
                break;
            }
            n += 1;
            if n as f64 * cfg.world.control_dt() > cfg.skills.timeout || n > max_steps {
                timed_out = true;
                break;
            }
            let state = obs.to_vec(&layout);
            let view = StepView {
                step: rec.steps,
                time: world.time(),
                action_index: index,
                targets: &targets,
                observation: &obs,
                state: &state,
                command: &out.command,
                truth: &truth,
            };
            match observer.on_step(&view) {
                StepDecision::Continue => {}
                StepDecision::EndAction => {
                    aborted = true;
                }
                StepDecision::StopEpisode => {
                    aborted = true;
                    stop = true;
                }
            }
            if cfg.record_steps {
                rec.push_step(world.time(), state, &out.command, index, &truth);
            }
            rec.steps += 1;
            if aborted {
                break;
            }
            if let Err(e) = world.step(&out.command) {
                rec.invalid = Some(e.to_string());
                break 'actions;
            }
            obs = world.observe();
            truth = world.truth();
            monitor.update(&truth);
        }
        let v = monitor.verdict(&truth, timed_out);
        rec.actions.push(ActionRecord {
            index,
            name: targets.name.clone(),
            kind: targets.kind,
            success: v.success,
            reason: v.reason,
            start_step,
            end_step: rec.steps,
            start_time,
            end_time: world.time(),
            lost_at: monitor.lost_at,
            collision_at: monitor.collision_at,
            collision_with: monitor.collision_with.clone(),
            timed_out,
            aborted,
            targets,
        });
        let outcome = rec.actions.last().expect("an outcome was just pushed");
        let after = observer.on_action_end(outcome, &rec);
        if stop || after == AfterAction::StopEpisode {
            break;
        }
        match after {
            AfterAction::Retry => {
                if recovery {
                    let again = outcome.targets.clone();
                    pending.push_front(again);
                }
                continue;
            }
            AfterAction::RetryWith(again) => {
                if recovery {
                    pending.push_front(again);
                } else {
                    retry_targets = Some(again);
                }
                continue;
            }
            AfterAction::Recover(actions) => {
                pending = actions.into();
                continue;
            }
            AfterAction::Continue | AfterAction::StopEpisode => {}
        }
        if cfg.stop_on_failure && !v.success {
            break;
        }
        if !recovery {
            index += 1;
        }
    }
    rec.sim_seconds = world.time();
    Ok(rec)
}

impl EpisodeRecord {
    /// The record [`run_draw_observed`] would have returned had its observer stopped the
    /// episode at the end of `self.actions[action]` (`AfterAction::StopEpisode`): the outcomes
    /// up to that one, the steps up to its end, the time at its end, and no physics error (one
    /// in this record came later). With `steps` false the per-step vectors are left empty (the
    /// outcomes alone, for judging). For an `action` past the last, the record as it is.
    pub fn stopped_after(&self, action: usize, steps: bool) -> EpisodeRecord {
        let mut r = if steps {
            self.clone()
        } else {
            self.without_steps()
        };
        let Some(last) = self.actions.get(action) else {
            return r;
        };
        let end = last.end_step;
        r.time.truncate(end);
        r.states.truncate(end);
        r.commands.truncate(end);
        r.action_index.truncate(end);
        r.truth_base.truncate(end);
        r.truth_cubes.truncate(end);
        r.truth_held.truncate(end);
        r.actions.truncate(action + 1);
        r.invalid = None;
        r.sim_seconds = last.end_time;
        r.steps = end;
        r
    }

    /// This record without its per-step vectors (times, states, commands, ground-truth
    /// paths): its outcomes, seed, draw and totals.
    pub fn without_steps(&self) -> EpisodeRecord {
        EpisodeRecord {
            seed: self.seed,
            task: self.task.clone(),
            draw: self.draw.clone(),
            feature_names: self.feature_names.clone(),
            time: Vec::new(),
            states: Vec::new(),
            commands: Vec::new(),
            action_index: Vec::new(),
            truth_base: Vec::new(),
            truth_cubes: Vec::new(),
            truth_held: Vec::new(),
            actions: self.actions.clone(),
            invalid: self.invalid.clone(),
            sim_seconds: self.sim_seconds,
            steps: self.steps,
        }
    }

    /// A record of no steps yet for an episode of `task` in `draw`, with `layout`'s features
    /// (the runner's, and a keyboard session's).
    pub fn empty(draw: EpisodeDraw, task: &Task, layout: &FeatureLayout) -> EpisodeRecord {
        EpisodeRecord {
            seed: draw.seed,
            task: task.name.clone(),
            draw,
            feature_names: layout.names(),
            time: Vec::new(),
            states: Vec::new(),
            commands: Vec::new(),
            action_index: Vec::new(),
            truth_base: Vec::new(),
            truth_cubes: Vec::new(),
            truth_held: Vec::new(),
            actions: Vec::new(),
            invalid: None,
            sim_seconds: 0.0,
            steps: 0,
        }
    }

    /// Records one control step: its time, state, command and action, and the truth beside
    /// them (kept for the supervisor and the replay, never shown to a model).
    pub fn push_step(
        &mut self,
        time: f64,
        state: Vec<f64>,
        command: &RobotCommand,
        index: usize,
        truth: &Truth,
    ) {
        self.time.push(time);
        self.states.push(state);
        self.commands.push(command.to_vec());
        self.action_index.push(index);
        self.truth_base
            .push([truth.base.x, truth.base.y, truth.base.yaw]);
        self.truth_cubes
            .push(truth.cubes.iter().map(|c| c.pos).collect());
        self.truth_held
            .push(truth.cubes.iter().position(|c| c.held()));
    }
}

/// Per-action failure statistics over many episodes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ActionStats {
    /// Action name.
    pub name: String,
    /// Times it was attempted.
    pub attempts: usize,
    /// Times it failed.
    pub failures: usize,
    /// Failures by reason.
    pub reasons: BTreeMap<String, usize>,
}

/// Summary of a batch of episodes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Episodes run.
    pub episodes: usize,
    /// Episodes with at least one failed action.
    pub episodes_with_failure: usize,
    /// Episodes marked invalid (physics error).
    pub invalid: usize,
    /// Per action, in task order.
    pub actions: Vec<ActionStats>,
    /// Total simulated seconds.
    pub sim_seconds: f64,
    /// Total control steps.
    pub steps: usize,
}

impl RunSummary {
    /// Summarises records (in task order of action names).
    pub fn from_records(task: &Task, records: &[EpisodeRecord]) -> Self {
        let mut actions: Vec<ActionStats> = task
            .labels()
            .into_iter()
            .map(|name| ActionStats {
                name,
                ..Default::default()
            })
            .collect();
        let mut s = RunSummary {
            episodes: records.len(),
            ..Default::default()
        };
        for r in records {
            s.sim_seconds += r.sim_seconds;
            s.steps += r.steps;
            if r.any_failure() {
                s.episodes_with_failure += 1;
            }
            if r.invalid.is_some() {
                s.invalid += 1;
            }
            for a in &r.actions {
                let st = &mut actions[a.index];
                st.attempts += 1;
                if !a.success {
                    st.failures += 1;
                    let key = a
                        .reason
                        .map_or("unknown".to_string(), |r| r.label().to_string());
                    *st.reasons.entry(key).or_insert(0) += 1;
                }
            }
        }
        s.actions = actions;
        s
    }
}

/// The seed of episode `i` of a batch started with `seed`.
pub fn episode_seed(seed: u64, i: usize) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(i as u64)
}

/// Runs `episodes` nominal (or perturbed) scripted episodes in parallel (rayon), in seed order.
pub fn run_batch(
    model: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    seed: u64,
    episodes: usize,
    cfg: &EpisodeConfig,
) -> Result<Vec<EpisodeRecord>> {
    use rayon::prelude::*;
    task.validate(scenario)?;
    (0..episodes)
        .into_par_iter()
        .map(|i| {
            let s = episode_seed(seed, i);
            let mut f = ScriptedFactory::new(
                model.clone(),
                cfg.skills.clone(),
                cfg.perturb_scale,
                s,
                cfg.world.control_dt(),
            );
            run_episode(model, scenario, task, s, cfg, &mut f, None)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn asset(p: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../assets")
            .join(p)
    }

    /// Answers a scripted sequence of decisions, recording (index, name) of every outcome.
    struct Answers(Vec<AfterAction>, Vec<(usize, String)>);

    impl EpisodeObserver for Answers {
        fn on_action_end(&mut self, o: &ActionRecord, _r: &EpisodeRecord) -> AfterAction {
            self.1.push((o.index, o.name.clone()));
            if self.0.is_empty() {
                AfterAction::Continue
            } else {
                self.0.remove(0)
            }
        }
    }

    /// The robot, a task of two moves (TableA, then TableB), the default settings, SeR's draw
    /// 3 and the scripted skills for it.
    fn two_moves() -> (
        RobotModel,
        Task,
        EpisodeConfig,
        EpisodeDraw,
        ScriptedFactory,
    ) {
        let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
        let m = RobotModel::load(asset("robots/fetch.urdf")).unwrap();
        let t = Task::from_toml_str(
            "name = \"mm\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableB\"\n",
            Path::new("mm.toml"),
        )
        .unwrap();
        let cfg = EpisodeConfig::default();
        let f = ScriptedFactory::new(
            m.clone(),
            cfg.skills.clone(),
            0.0,
            3,
            cfg.world.control_dt(),
        );
        (m, t, cfg, s.draw(3), f)
    }

    #[test]
    fn recover_runs_the_given_actions_then_the_same_index_again() {
        let (m, t, cfg, draw, mut f) = two_moves();
        let mut extra = ActionTargets::compute(&t, 1, &draw, &m, &cfg.skills);
        extra.name = "recover_move".into();
        // After move 0: recover with one extra move (to TableB); retry that extra move once.
        let mut obs = Answers(
            vec![AfterAction::Recover(vec![extra]), AfterAction::Retry],
            Vec::new(),
        );
        let rec = run_draw_observed(&m, draw, &t, &cfg, &mut f, &mut obs).unwrap();
        let seen: Vec<(usize, &str)> = obs.1.iter().map(|(i, n)| (*i, n.as_str())).collect();
        assert_eq!(
            seen,
            vec![
                (0, "move"),
                (0, "recover_move"),
                (0, "recover_move"),
                (0, "move"),
                (1, "move"),
            ]
        );
        assert_eq!(rec.actions.len(), 5);
        // The recovery moves drove to TableB's work pose and the retried task move back.
        assert_eq!(
            rec.actions[1].targets.base_goal,
            rec.actions[4].targets.base_goal
        );
        assert!(
            rec.action_index[rec.actions[1].start_step..rec.actions[3].end_step]
                .iter()
                .all(|i| *i == 0)
        );
    }

    #[test]
    fn retry_with_runs_the_same_index_once_with_the_given_targets() {
        let (m, t, cfg, draw, mut f) = two_moves();
        // Move 0 again, aimed at TableB's work pose instead of TableA's.
        let mut aimed = ActionTargets::compute(&t, 0, &draw, &m, &cfg.skills);
        aimed.base_goal = ActionTargets::compute(&t, 1, &draw, &m, &cfg.skills).base_goal;
        let mut obs = Answers(vec![AfterAction::RetryWith(aimed.clone())], Vec::new());
        let rec = run_draw_observed(&m, draw, &t, &cfg, &mut f, &mut obs).unwrap();
        let seen: Vec<(usize, &str)> = obs.1.iter().map(|(i, n)| (*i, n.as_str())).collect();
        assert_eq!(seen, vec![(0, "move"), (0, "move"), (1, "move")]);
        assert_eq!(rec.actions[1].targets, aimed);
        // Only that one run: the next task action has its own targets again.
        assert_ne!(rec.actions[0].targets, aimed);
        assert_eq!(rec.actions[2].targets.base_goal, aimed.base_goal);
    }
}
