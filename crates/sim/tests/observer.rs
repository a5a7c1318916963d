//! The episode observer: per-action judgement, stopping and retrying (what a failure-aware
//! plan's executor builds on).

use planguard_sim::*;
use std::path::{Path, PathBuf};

fn asset(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets")
        .join(p)
}

fn move_move_task() -> Task {
    Task::from_toml_str(
        "name = \"mm\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableB\"\n",
        Path::new("mm.toml"),
    )
    .unwrap()
}

/// Records what it saw, then answers with a scripted sequence of decisions.
struct Scripted {
    answers: Vec<AfterAction>,
    seen: Vec<(usize, usize, usize)>,
    steps: usize,
}

impl EpisodeObserver for Scripted {
    fn on_step(&mut self, _view: &StepView) -> StepDecision {
        self.steps += 1;
        StepDecision::Continue
    }
    fn on_action_end(&mut self, outcome: &ActionRecord, record: &EpisodeRecord) -> AfterAction {
        assert!(outcome.end_step <= record.states.len());
        self.seen
            .push((outcome.index, outcome.start_step, outcome.end_step));
        if self.answers.is_empty() {
            AfterAction::Continue
        } else {
            self.answers.remove(0)
        }
    }
}

fn run_with(answers: Vec<AfterAction>) -> (EpisodeRecord, Scripted) {
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let m = RobotModel::load(asset("robots/fetch.urdf")).unwrap();
    let t = move_move_task();
    let cfg = EpisodeConfig::default();
    let draw = s.draw(3);
    let mut f = ScriptedFactory::new(
        m.clone(),
        cfg.skills.clone(),
        0.0,
        3,
        cfg.world.control_dt(),
    );
    let mut obs = Scripted {
        answers,
        seen: Vec::new(),
        steps: 0,
    };
    let rec = run_draw_observed(&m, draw, &t, &cfg, &mut f, &mut obs).unwrap();
    (rec, obs)
}

#[test]
fn observer_sees_every_action_end_with_its_steps() {
    let (rec, obs) = run_with(vec![]);
    assert_eq!(rec.actions.len(), 2);
    assert_eq!(obs.seen.len(), 2);
    assert_eq!(obs.steps, rec.steps);
    assert_eq!(obs.seen[0].0, 0);
    assert_eq!(obs.seen[1].0, 1);
    assert_eq!(obs.seen[0].2, obs.seen[1].1, "actions are contiguous");
    assert_eq!(obs.seen[1].2, rec.states.len());
}

#[test]
fn observer_can_stop_after_the_first_action() {
    let (rec, obs) = run_with(vec![AfterAction::StopEpisode]);
    assert_eq!(rec.actions.len(), 1);
    assert_eq!(obs.seen.len(), 1);
}

#[test]
fn observer_can_retry_an_action() {
    let (rec, obs) = run_with(vec![AfterAction::Retry]);
    let indices: Vec<usize> = rec.actions.iter().map(|a| a.index).collect();
    assert_eq!(indices, vec![0, 0, 1]);
    assert_eq!(obs.seen.len(), 3);
}
