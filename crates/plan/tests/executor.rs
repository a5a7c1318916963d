//! Executor semantics: verdicts beside the truth, stop on failure, retry, online alarms,
//! determinism. Scripted controllers, two short executions each (a few seconds in release).

mod common;
use common::world;

use planguard_metrics::Judgement;
use planguard_nn::{DetectorVerdict, Window};
use planguard_plan::Result;
use planguard_plan::{
    execute, ActionChecker, AlwaysSuccess, Controllers, ExecuteOptions, Monitor, Recovery,
    StopReason,
};
use planguard_sim::{ActionKind, SkillParams};

/// Says "failure" for the given kinds, "success" otherwise.
struct FailOn(Vec<ActionKind>);

impl ActionChecker for FailOn {
    fn window_len(&self) -> usize {
        8
    }
    fn check(&self, kind: ActionKind, window: &Window) -> Result<DetectorVerdict> {
        assert_eq!(window.len, 8);
        let fail = self.0.contains(&kind);
        Ok(DetectorVerdict {
            success: !fail,
            probability: if fail { 0.1 } else { 0.9 },
        })
    }
}

#[test]
fn always_success_checks_every_action_and_records_the_truth_beside_it() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    let opts = ExecuteOptions::default().runs(2).seed(3);
    let r = execute(
        &robot,
        &s,
        &t,
        &c,
        &AlwaysSuccess { window_len: 8 },
        &opts,
        &|| {},
    )
    .unwrap();
    assert_eq!(r.traces.len(), 2);
    let mut checks = 0;
    for tr in &r.traces {
        if tr.invalid.is_none() {
            assert_eq!(tr.checks.len(), 4, "every action judged: {:?}", tr.checks);
        }
        for c in &tr.checks {
            checks += 1;
            let expect = if c.truth_success {
                Judgement::Tp
            } else {
                Judgement::Fn
            };
            assert_eq!(c.judgement, expect);
            assert_eq!(c.truth_reason.is_some(), !c.truth_success);
        }
        assert_eq!(tr.stop == StopReason::Completed, tr.invalid.is_none());
    }
    assert_eq!(r.row.counts.cnt(), checks);
    assert_eq!(r.row.counts.tn + r.row.counts.fp, 0);
    // Same seed, same result.
    let r2 = execute(
        &robot,
        &s,
        &t,
        &c,
        &AlwaysSuccess { window_len: 8 },
        &opts,
        &|| {},
    )
    .unwrap();
    assert_eq!(r.traces, r2.traces);
}

#[test]
fn a_failure_verdict_stops_the_execution_and_retry_reattempts() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    let fail_pick = FailOn(vec![ActionKind::Pick]);
    let opts = ExecuteOptions::default().runs(1).seed(5);
    let r = execute(&robot, &s, &t, &c, &fail_pick, &opts, &|| {}).unwrap();
    let tr = &r.traces[0];
    assert_eq!(tr.checks.len(), 2, "move, then pick judged failed: stop");
    assert_eq!(tr.checks[1].kind, ActionKind::Pick);
    assert!(!tr.checks[1].verdict);
    assert!(matches!(
        tr.checks[1].judgement,
        Judgement::Fp | Judgement::Tn
    ));
    assert_eq!(tr.stop, StopReason::DetectedFailure);
    assert!(!tr.task_completed);

    let opts = opts.recover(Recovery::Retry(2));
    let r = execute(&robot, &s, &t, &c, &fail_pick, &opts, &|| {}).unwrap();
    let tr = &r.traces[0];
    let attempts: Vec<u32> = tr.checks.iter().map(|c| c.attempt).collect();
    assert_eq!(attempts, vec![0, 0, 1, 2], "{:?}", tr.checks);
    assert_eq!(tr.retries, 2);
    assert_eq!(tr.stop, StopReason::RetriesExhausted);

    // A failed transport with the cube gone cannot be fetched without object perception (this
    // world has none): the trace says it cannot recover.
    let r = execute(
        &robot,
        &s,
        &t,
        &c,
        &FailOn(vec![ActionKind::Transport]),
        &opts,
        &|| {},
    )
    .unwrap();
    let tr = &r.traces[0];
    if tr.checks.len() == 3 {
        assert_eq!(tr.stop, StopReason::CannotRecover);
        assert_eq!(tr.retries, 0);
    }
}

#[test]
fn online_alarm_ends_the_action_early() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    let opts = ExecuteOptions::default()
        .runs(1)
        .seed(1)
        .monitor(Monitor::Online {
            period_s: 0.1,
            window_s: 0.5,
        });
    let r = execute(
        &robot,
        &s,
        &t,
        &c,
        &FailOn(vec![ActionKind::Move]),
        &opts,
        &|| {},
    )
    .unwrap();
    let tr = &r.traces[0];
    assert_eq!(tr.checks.len(), 1);
    let ch = &tr.checks[0];
    assert!(ch.online && !ch.verdict);
    // The alarm came at the third failing online check (debounce): 0.7 s into the action.
    assert!(ch.time < 1.0, "alarm at {}", ch.time);
    let m = r.monitoring.as_ref().unwrap();
    assert_eq!(m.false_alarms + m.detected_failures, 1);
    assert!(m.action_seconds > 0.0 && m.action_seconds < 1.0);
    // Every online check's probability is kept, in time order, the last one the alarm's.
    let p = &r.online_probability[0];
    assert_eq!(p.len(), 3, "three failing checks raise the alarm: {p:?}");
    assert!(p.windows(2).all(|w| w[0][0] < w[1][0]));
    assert_eq!(p[2], [ch.time, ch.probability]);
    assert!(p.iter().all(|x| x[1] == 0.1), "FailOn's probability");
}

#[test]
fn bad_options_are_clear_errors() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    let refused = |opts: &ExecuteOptions| {
        let checker = AlwaysSuccess { window_len: 8 };
        execute(&robot, &s, &t, &c, &checker, opts, &|| {})
            .unwrap_err()
            .to_string()
    };
    let e = refused(&ExecuteOptions::default().runs(0));
    assert!(e.contains("runs"), "{e}");
    // Kinds to monitor online, with the monitoring at the end only: refused, not ignored.
    let e = refused(&ExecuteOptions {
        online_kinds: Some(vec![ActionKind::Transport]),
        ..ExecuteOptions::default()
    });
    assert!(
        e.contains("online_kinds") && e.contains("--monitor online"),
        "{e}"
    );
}

#[test]
fn kept_records_belong_to_their_traces_and_change_nothing_else() {
    let (robot, s, t) = world();
    let c = Controllers::Scripted(SkillParams::default());
    let fail_pick = FailOn(vec![ActionKind::Pick]);
    let opts = ExecuteOptions::default().runs(2).seed(7);
    let plain = execute(&robot, &s, &t, &c, &fail_pick, &opts, &|| {}).unwrap();
    assert!(plain.records.is_empty(), "records are kept only on request");
    let kept = execute(
        &robot,
        &s,
        &t,
        &c,
        &fail_pick,
        &opts.clone().keep_records(true),
        &|| {},
    )
    .unwrap();
    assert_eq!(
        kept.traces, plain.traces,
        "keeping records changes no verdict"
    );
    assert_eq!(kept.row, plain.row);
    assert_eq!(kept.records.len(), kept.traces.len());
    for (rec, tr) in kept.records.iter().zip(&kept.traces) {
        assert_eq!(rec.seed, tr.seed);
        // The execution stopped after the failed pick: the record holds move and pick only,
        // with the true paths a map draws.
        let names: Vec<&str> = rec.actions.iter().map(|a| a.name.as_str()).collect();
        let checked: Vec<&str> = tr.checks.iter().map(|c| c.action.as_str()).collect();
        assert_eq!(names, checked);
        assert_eq!(rec.truth_base.len(), rec.states.len());
        assert!(!rec.truth_cubes.is_empty());
        let svg = planguard_sim::render_map(std::slice::from_ref(rec), &robot);
        assert!(svg.starts_with("<svg") && svg.contains("pick"), "{svg}");
    }
    // Not serialised: a report read back has no records, and the options keep their old form.
    let json = serde_json::to_string(&kept).unwrap();
    assert!(!json.contains("truth_base"));
    assert!(!serde_json::to_string(&opts)
        .unwrap()
        .contains("keep_records"));
}

/// The executor builder sets the world as the plan's detectors read it: with plain
/// `ExecuteOptions` a plan whose detectors read the other object-perception layout is refused,
/// and callers copied `manifest().object_perception` into the options by hand.
#[test]
fn the_executor_takes_the_worlds_object_perception_from_the_plan() {
    let (robot, scenario, _) = world();
    let op = !planguard_sim::WorldConfig::default().object_perception;
    let plan = common::tiny_plan_with(&ActionKind::ALL, op);
    let e = plan
        .execute(&robot, &scenario, &ExecuteOptions::default().runs(1))
        .unwrap_err();
    assert!(e.to_string().contains("object perception"), "{e}");

    let mut episode = planguard_sim::EpisodeConfig::default();
    episode.world.object_perception = op;
    let by_hand = plan
        .execute(
            &robot,
            &scenario,
            &ExecuteOptions::default().runs(2).seed(3).episode(episode),
        )
        .unwrap();
    let executor = plan.executor().runs(2).seed(3);
    assert_eq!(executor.options().episode.world.object_perception, op);
    let built = executor.run(&robot, &scenario).unwrap();
    assert_eq!(built.traces, by_hand.traces);
    assert_eq!(built.row, by_hand.row);

    // Another task of the plan's kinds, and a world set against the plan, through the builder.
    let again = plan
        .executor()
        .runs(2)
        .seed(3)
        .task(plan.task().clone())
        .run(&robot, &scenario)
        .unwrap();
    assert_eq!(again.traces, by_hand.traces);
    let e = plan
        .executor()
        .runs(1)
        .episode(|e| e.world.object_perception = !op)
        .run(&robot, &scenario)
        .unwrap_err();
    assert!(e.to_string().contains("object perception"), "{e}");
}
