//! Recovery of a dropped or misplaced cube (issue 6, item 4): real physics, scripted
//! controllers, a checker that reports failure, one execution each (a few seconds in release).

mod common;
use common::world;
use std::sync::atomic::{AtomicU32, Ordering};

use planguard_metrics::Judgement;
use planguard_nn::{DetectorVerdict, Window};
use planguard_plan::Result;
use planguard_plan::{
    execute, ActionChecker, AlwaysSuccess, Controllers, ExecuteOptions, Recovery, RecoveryDecision,
    StopReason,
};
use planguard_sim::{ActionKind, SkillParams};

/// Says "failure" for the first `n` checks of `kind`, "success" otherwise.
struct FailFirst(ActionKind, u32, AtomicU32);

impl FailFirst {
    fn new(kind: ActionKind, n: u32) -> Self {
        Self(kind, n, AtomicU32::new(0))
    }
}

impl ActionChecker for FailFirst {
    fn window_len(&self) -> usize {
        8
    }
    fn check(&self, kind: ActionKind, _window: &Window) -> Result<DetectorVerdict> {
        let fail = kind == self.0 && self.2.fetch_add(1, Ordering::SeqCst) < self.1;
        Ok(DetectorVerdict {
            success: !fail,
            probability: if fail { 0.1 } else { 0.9 },
        })
    }
}

fn with_perception(opts: ExecuteOptions) -> ExecuteOptions {
    let mut o = opts;
    o.episode.world.object_perception = true;
    o
}

/// `action#attempt:truth` of every check of a trace.
fn checks_summary(tr: &planguard_plan::ExecutionTrace) -> Vec<String> {
    tr.checks
        .iter()
        .map(|c| {
            format!(
                "{}#{}:{}",
                c.action,
                c.attempt,
                c.truth_reason.as_deref().unwrap_or("ok")
            )
        })
        .collect()
}

/// [`checks_summary`] of the first execution.
fn summary(r: &planguard_plan::ExecutionReport) -> Vec<String> {
    checks_summary(&r.traces[0])
}

/// `runs` executions (seed 0) with a weak scripted grip (7 N) kept at the plan's own force
/// (recovery_grip 1), object perception on, records kept, and every transport check failing:
/// the cube slips out by physics and recovery goes after it until the attempts run out.
fn weak_grip_lost_cube(runs: usize) -> planguard_plan::ExecutionReport {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams {
        grip_force: 7.0,
        ..Default::default()
    });
    let opts = with_perception(ExecuteOptions::default().runs(runs).seed(0))
        .recover(Recovery::Retry(2))
        .recovery_grip(1.0)
        .keep_records(true);
    let fail_transport = FailFirst::new(ActionKind::Transport, u32::MAX);
    execute(&robot, &s, &t, &c, &fail_transport, &opts, &|| {}).unwrap()
}

#[test]
fn recovery_stops_when_its_time_limit_has_passed() {
    // The same lost cube as above, with a 1 s bound: the first failure is recovered (the
    // fetch starts at once), the next one comes later than 1 s after it and stops the
    // execution with the reason, instead of a second fetch.
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams {
        grip_force: 7.0,
        ..Default::default()
    });
    let opts = with_perception(ExecuteOptions::default().runs(1).seed(0))
        .recover(Recovery::Retry(2))
        .recovery_grip(1.0)
        .recovery_time_limit(1.0);
    let fail_transport = FailFirst::new(ActionKind::Transport, u32::MAX);
    let r = execute(&robot, &s, &t, &c, &fail_transport, &opts, &|| {}).unwrap();
    let tr = &r.traces[0];
    assert_eq!(tr.stop, StopReason::RecoveryTimeUp, "{:?}", summary(&r));
    let d: Vec<RecoveryDecision> = r.recovery[0].iter().map(|n| n.decision).collect();
    assert_eq!(d, vec![RecoveryDecision::Fetch, RecoveryDecision::TimeUp]);
    assert!(
        r.recovery[0][1].detail.contains("limit 1 s"),
        "{:?}",
        r.recovery
    );
    // A bound that is not a time is refused.
    let bad = ExecuteOptions::default().recovery_time_limit(-1.0);
    assert!(execute(&robot, &s, &t, &c, &fail_transport, &bad, &|| {}).is_err());
}

#[test]
fn a_misplaced_cube_is_picked_up_where_it_lies_and_placed_again() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    // At the plan's own grip force (recovery_grip 1): with the default doubled grip this
    // re-placed cube ends off the place point (`off_target`).
    let opts = with_perception(ExecuteOptions::default().runs(1).seed(3))
        .recover(Recovery::Retry(2))
        .recovery_grip(1.0)
        .keep_records(true);
    let r = execute(
        &robot,
        &s,
        &t,
        &c,
        &FailFirst::new(ActionKind::Place, 1),
        &opts,
        &|| {},
    )
    .unwrap();
    let tr = &r.traces[0];
    let seen = summary(&r);
    let names: Vec<(&str, u32)> = tr
        .checks
        .iter()
        .map(|c| (c.action.as_str(), c.attempt))
        .collect();
    assert_eq!(
        names,
        vec![
            ("move", 0),
            ("pick", 0),
            ("transport", 0),
            ("place", 0),
            ("recover_pick", 1),
            ("place", 1)
        ],
        "{seen:?}"
    );
    // The cube was really lifted off the target table again and placed again.
    let pick = &tr.checks[4];
    assert!(pick.truth_success, "{seen:?} {:?}", r.recovery);
    assert_eq!(pick.kind, ActionKind::Pick);
    assert_eq!(tr.stop, StopReason::Completed);
    assert!(tr.task_completed, "{seen:?}");
    assert_eq!(tr.retries, 1);
    assert_eq!(tr.successful_retries, 1);
    let notes = &r.recovery[0];
    assert_eq!(notes.len(), 1);
    assert_eq!(notes[0].decision, RecoveryDecision::Fetch);
    assert!(notes[0].detail.contains("TableB"), "{:?}", notes[0]);
    // The pick went where the camera saw the cube, within 3 cm of where it truly was.
    let rec = &r.records[0];
    let out = &rec.actions[4];
    let truth = rec.truth_cubes[out.start_step][0];
    let p = out.targets.cube_pos.unwrap();
    assert!(
        (p[0] - truth[0]).hypot(p[1] - truth[1]) < 0.03,
        "perceived {p:?}, truth {truth:?}"
    ); // Same seed, same recovery, bit for bit.
    let again = execute(
        &robot,
        &s,
        &t,
        &c,
        &FailFirst::new(ActionKind::Place, 1),
        &opts,
        &|| {},
    )
    .unwrap();
    assert_eq!(again.traces, r.traces);
    assert_eq!(again.recovery, r.recovery);
}

#[test]
fn a_cube_lost_from_the_gripper_is_fetched_from_the_table_it_fell_on() {
    // A weak grip (7 N): in this world the cube slips out of the fingers while lifting and
    // falls back onto TableA (the pick's check misses it); the transport's check reports the
    // failure. Recovery finds the cube on TableA with the camera, drives back and picks it
    // again: at the plan's own force (recovery_grip 1) it slips again, twice, and the
    // attempts run out.
    let r = weak_grip_lost_cube(1);
    let tr = &r.traces[0];
    let seen = summary(&r);
    assert_eq!(
        seen[..3],
        ["move#0:ok", "pick#0:slipped", "transport#0:not_held"],
        "{seen:?}"
    );
    assert_eq!(tr.checks[2].judgement, Judgement::Tn);
    let kinds: Vec<(ActionKind, u32)> =
        tr.checks[3..].iter().map(|c| (c.kind, c.attempt)).collect();
    assert_eq!(
        kinds,
        vec![
            (ActionKind::Move, 1),
            (ActionKind::Pick, 1),
            (ActionKind::Transport, 1),
            (ActionKind::Move, 2),
            (ActionKind::Pick, 2),
            (ActionKind::Transport, 2)
        ],
        "{seen:?}"
    );
    assert_eq!(tr.stop, StopReason::RetriesExhausted);
    assert!(!tr.task_completed);
    let d: Vec<RecoveryDecision> = r.recovery[0].iter().map(|n| n.decision).collect();
    assert_eq!(
        d,
        vec![
            RecoveryDecision::Fetch,
            RecoveryDecision::Fetch,
            RecoveryDecision::Exhausted
        ]
    );
    assert!(
        r.recovery[0][0].detail.contains("TableA"),
        "{:?}",
        r.recovery
    );
    // Each recovery pick aimed where the cube truly lay (within 3 cm).
    let rec = &r.records[0];
    for a in rec.actions.iter().filter(|a| a.name == "recover_pick") {
        let truth = rec.truth_cubes[a.start_step][0];
        let p = a.targets.cube_pos.unwrap();
        assert!(
            (p[0] - truth[0]).hypot(p[1] - truth[1]) < 0.03,
            "{p:?} {truth:?}"
        );
    }
}

/// A plan whose state has no object perception (the paper's features) still finds a lost cube:
/// recovery reads the head camera outside the state. Before, it stopped as `cannot_recover`.
#[test]
fn regression_without_object_perception_a_lost_cube_could_not_be_recovered() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    let opts = ExecuteOptions::default()
        .runs(1)
        .seed(3)
        .recover(Recovery::Retry(2));
    assert!(!opts.episode.world.object_perception);
    let r = execute(
        &robot,
        &s,
        &t,
        &c,
        &FailFirst::new(ActionKind::Place, 1),
        &opts,
        &|| {},
    )
    .unwrap();
    let tr = &r.traces[0];
    let s = summary(&r);
    assert_eq!(
        s,
        [
            "move#0:ok",
            "pick#0:ok",
            "transport#0:ok",
            "place#0:ok",
            "recover_pick#1:ok",
            "place#1:ok"
        ],
        "the placed cube is picked up again where the camera sees it and placed again"
    );
    assert_eq!(r.recovery[0][0].decision, RecoveryDecision::Fetch);
    assert!(
        r.recovery[0][0].detail.contains("seen at rest"),
        "{:?}",
        r.recovery
    );
    assert_eq!(tr.stop, StopReason::Completed);
}

#[test]
fn without_recovery_nothing_changes() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    let base = ExecuteOptions::default().runs(1).seed(3);
    // Nothing detected: the recovery machinery is inert, the traces are identical.
    let ok = AlwaysSuccess { window_len: 8 };
    let plain = execute(&robot, &s, &t, &c, &ok, &base, &|| {}).unwrap();
    let armed = base.clone().recover(Recovery::Retry(2));
    let with = execute(&robot, &s, &t, &c, &ok, &armed, &|| {}).unwrap();
    assert_eq!(plain.traces, with.traces);
    assert!(plain.recovery.is_empty());
    assert!(with.recovery[0].is_empty());
    // A detected place failure without recovery stops there, as the paper's executor does,
    // with the same checks as the recovering run up to that point.
    let fail = FailFirst::new(ActionKind::Place, 1);
    let stop = execute(&robot, &s, &t, &c, &fail, &base, &|| {}).unwrap();
    assert_eq!(stop.traces[0].stop, StopReason::DetectedFailure);
    let truth = |cs: &[planguard_plan::CheckRecord]| -> Vec<_> {
        cs.iter()
            .map(|c| {
                (
                    c.action.clone(),
                    c.truth_success,
                    c.truth_reason.clone(),
                    c.steps,
                )
            })
            .collect()
    };
    assert_eq!(
        truth(&stop.traces[0].checks),
        truth(&plain.traces[0].checks[..4])
    );
    assert!(!stop.traces[0].checks[3].verdict);
}

#[test]
fn a_cube_dropped_on_the_floor_is_picked_up_with_the_torso_lowered() {
    // Weak grip (7 N, the plan's own force: recovery_grip 1), execution 3 of seed 0: the cube
    // slips out during the transport onto TableA, is fetched from there, drops to the floor
    // on the second transport, and is picked up from the floor (the plan's pick with the
    // torso down); the weak grip loses it again on the third transport and the attempts run
    // out.
    let r = weak_grip_lost_cube(4);
    let tr = &r.traces[3];
    let seen = checks_summary(tr);
    assert_eq!(
        seen,
        [
            "move#0:ok",
            "pick#0:ok",
            "transport#0:slipped",
            "recover_move#1:ok",
            "recover_pick#1:ok",
            "transport#1:dropped",
            "recover_move#2:ok",
            "recover_floor_pick#2:ok",
            "transport#2:dropped"
        ]
    );
    assert_eq!(tr.stop, StopReason::RetriesExhausted);
    let notes = &r.recovery[3];
    assert!(notes[1].detail.contains("on the floor"), "{notes:?}");
    let rec = &r.records[3];
    let floor = rec
        .actions
        .iter()
        .find(|a| a.name == "recover_floor_pick")
        .unwrap();
    // Where the camera saw it is where it lay, and the torso went (nearly) all the way down.
    let truth = rec.truth_cubes[floor.start_step][0];
    let p = floor.targets.cube_pos.unwrap();
    assert!(
        (p[0] - truth[0]).hypot(p[1] - truth[1]) < 0.03,
        "{p:?} {truth:?}"
    );
    assert!(truth[2] < 0.05, "on the floor: {truth:?}");
    let torso = rec
        .feature_names
        .iter()
        .position(|n| n == "torso_lift")
        .unwrap();
    let low = rec.states[floor.start_step..floor.end_step]
        .iter()
        .map(|s| s[torso])
        .fold(f64::INFINITY, f64::min);
    assert!(low < 0.02, "torso lowest {low}");
    let end = rec.states[floor.end_step - 1][torso];
    assert!(end > 0.28, "torso raised back: {end}");
}

/// One execution with a scripted grip of `force` N, the first transport check failing.
fn fetched(force: f64, seed: u64) -> planguard_plan::ExecutionReport {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams {
        grip_force: force,
        ..Default::default()
    });
    let opts =
        with_perception(ExecuteOptions::default().runs(1).seed(seed)).recover(Recovery::Retry(2));
    execute(
        &robot,
        &s,
        &t,
        &c,
        &FailFirst::new(ActionKind::Transport, 1),
        &opts,
        &|| {},
    )
    .unwrap()
}

#[test]
fn a_fetched_cube_is_carried_and_placed_and_the_task_completes() {
    // Dropped on the floor during the transport (6 N grip, seed 6): picked up from the floor
    // with the torso down and the default doubled grip, carried and placed.
    let r = fetched(6.0, 6);
    assert_eq!(
        summary(&r),
        [
            "move#0:ok",
            "pick#0:ok",
            "transport#0:dropped",
            "recover_move#1:ok",
            "recover_floor_pick#1:ok",
            "transport#1:ok",
            "place#0:ok"
        ]
    );
    assert!(r.traces[0].task_completed);
    assert_eq!(r.traces[0].stop, StopReason::Completed);
    assert_eq!(r.traces[0].successful_retries, 1);
    // Slipped out while lifting (8 N, seed 4), missed by the pick's check, seen lying on
    // TableA after the transport: fetched from there. The failed pick is stood in for by the
    // recovery pick, so the task counts as completed.
    let r = fetched(8.0, 4);
    assert_eq!(
        summary(&r),
        [
            "move#0:ok",
            "pick#0:slipped",
            "transport#0:not_held",
            "recover_move#1:ok",
            "recover_pick#1:ok",
            "transport#1:ok",
            "place#0:ok"
        ]
    );
    assert!(r.traces[0].task_completed);
}
