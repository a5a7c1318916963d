//! Judging recorded executions gives the live executor's report bit for bit: the same checks,
//! stops, traces, rows and (kept) records, whichever action a checker stops at. Scripted
//! controllers, three short executions (a few seconds in release).

mod common;
use common::{tiny_plan, world};

use planguard_nn::{DetectorVerdict, Window};
use planguard_plan::{
    execute, judge_recorded, record_executions, ActionChecker, AlwaysSuccess, Controllers,
    ExecuteOptions, ExecutionReport, Recovery, Result,
};
use planguard_sim::{ActionKind, EpisodeRecord, RobotModel, Scenario, SkillParams, Task};

/// Says "failure" for the given kinds, "success" otherwise.
struct FailOn(Vec<ActionKind>);

impl ActionChecker for FailOn {
    fn window_len(&self) -> usize {
        8
    }
    fn check(&self, kind: ActionKind, _window: &Window) -> Result<DetectorVerdict> {
        let fail = self.0.contains(&kind);
        Ok(DetectorVerdict {
            success: !fail,
            probability: if fail { 0.1 } else { 0.9 },
        })
    }
}

/// A verdict that depends on every bit of the window: stops some executions early, some late,
/// some never, as a learned Detector does.
struct ByBits;

impl ActionChecker for ByBits {
    fn window_len(&self) -> usize {
        5
    }
    fn check(&self, _kind: ActionKind, window: &Window) -> Result<DetectorVerdict> {
        let h = window
            .data
            .iter()
            .fold(0u64, |h, v| h.rotate_left(5) ^ v.to_bits() as u64);
        Ok(DetectorVerdict {
            success: h % 3 != 0,
            probability: (h % 1000) as f64 / 1000.0,
        })
    }
}

fn both(
    (robot, s, t): &(RobotModel, Scenario, Task),
    c: &Controllers,
    checker: &dyn ActionChecker,
    opts: &ExecuteOptions,
    records: &[EpisodeRecord],
) -> (ExecutionReport, ExecutionReport) {
    let live = execute(robot, s, t, c, checker, opts, &|| {}).unwrap();
    let judged = judge_recorded(robot, t, checker, opts, records).unwrap();
    (live, judged)
}

#[test]
fn judged_from_records_every_checker_gives_the_live_report_bit_for_bit() {
    let w = world();
    let c = Controllers::Scripted(SkillParams::default());
    let opts = ExecuteOptions::default().runs(3).seed(11);
    let records = record_executions(&w.0, &w.1, &w.2, &c, &opts, &|| {}).unwrap();
    assert_eq!(records.len(), 3);
    let plan = tiny_plan(&ActionKind::ALL);
    let (on_move, on_pick, on_place) = (
        FailOn(vec![ActionKind::Move]),
        FailOn(vec![ActionKind::Pick]),
        FailOn(vec![ActionKind::Place]),
    );
    let checkers: Vec<(&str, &dyn ActionChecker)> = vec![
        ("always", &AlwaysSuccess { window_len: 8 }),
        ("fail on move", &on_move),
        ("fail on pick", &on_pick),
        ("fail on place", &on_place),
        ("by bits", &ByBits),
        ("tiny detectors", plan.detectors()),
    ];
    let mut stops = std::collections::BTreeSet::new();
    for (name, checker) in checkers {
        for keep in [false, true] {
            let o = opts.clone().keep_records(keep);
            let (live, judged) = both(&w, &c, checker, &o, &records);
            assert_eq!(
                serde_json::to_string(&live).unwrap(),
                serde_json::to_string(&judged).unwrap(),
                "{name}, records kept: {keep}"
            );
            assert_eq!(live, judged, "{name}, records kept: {keep}");
            for t in &live.traces {
                stops.insert((t.checks.len(), t.task_completed));
            }
        }
    }
    // The checkers stopped executions after every one of the four actions, and let some run
    // to the end: the comparison covered each cut of the record.
    for n in 1..=4 {
        assert!(
            stops.iter().any(|s| s.0 == n),
            "no stop after {n} checks: {stops:?}"
        );
    }
}

#[test]
fn recovery_and_foreign_records_are_refused() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    let opts = ExecuteOptions::default().runs(1).seed(2);
    let records = record_executions(&robot, &s, &t, &c, &opts, &|| {}).unwrap();
    let always = AlwaysSuccess { window_len: 8 };
    let e = judge_recorded(
        &robot,
        &t,
        &always,
        &opts.clone().recover(Recovery::Retry(1)),
        &records,
    )
    .unwrap_err();
    assert!(e.to_string().contains("run them live"), "{e}");
    let e = judge_recorded(&robot, &t, &always, &opts.clone().runs(2), &records).unwrap_err();
    assert!(e.to_string().contains("1 records for 2 executions"), "{e}");
    let e = judge_recorded(&robot, &t, &always, &opts.clone().seed(3), &records).unwrap_err();
    assert!(e.to_string().contains("not of `"), "{e}");
}
