//! The stream monitor gives, from an execution's recorded sensor rows, exactly the verdicts
//! and online alarms the executor gave while running it.

mod common;
use common::{tiny_plan, world};
use std::sync::Arc;

use planguard_plan::CheckRecord;
use planguard_plan::{ExecuteOptions, Monitor, StreamMonitor, StreamSettings};
use planguard_sim::ActionKind;

/// Replays every check of three executions through a stream monitor; returns (checks, alarms).
fn replay_checks(monitor: Monitor, confirm: u32) -> (usize, usize) {
    let (robot, scenario, task) = world();
    let plan = Arc::new(tiny_plan(&ActionKind::ALL));
    let mut opts = ExecuteOptions::default()
        .runs(3)
        .seed(11)
        .monitor(monitor.clone())
        .online_confirm(confirm);
    opts.keep_records = true;
    let report = plan
        .execute_task(&robot, &scenario, &task, &opts, &|| {})
        .unwrap();
    let settings = StreamSettings {
        monitor,
        confirm,
        ..StreamSettings::default()
    };
    let (mut compared, mut alarms) = (0, 0);
    for (trace, record) in report.traces.iter().zip(&report.records) {
        let mut m = StreamMonitor::new(plan.clone(), settings.clone()).unwrap();
        for c in &trace.checks {
            compared += 1;
            alarms += usize::from(c.online);
            check_one(&mut m, c, &record.states);
        }
    }
    (compared, alarms)
}

fn check_one(m: &mut StreamMonitor, c: &CheckRecord, states: &[Vec<f64>]) {
    m.start(&c.action).unwrap();
    let rows = &states[c.steps.0..c.steps.1];
    let mut alarm = None;
    for (k, row) in rows.iter().enumerate() {
        if let Some(a) = m.push(row).unwrap() {
            assert!(
                alarm.is_none(),
                "{}: the executor ends an action at its alarm",
                c.action
            );
            alarm = Some((k, a));
        }
    }
    let end = m.end().unwrap();
    if c.online {
        let (k, a) = alarm.unwrap_or_else(|| panic!("{}: no alarm from the stream", c.action));
        assert_eq!(k, rows.len() - 1, "{}: alarm at another row", c.action);
        assert_eq!(a.probability, c.probability, "{}", c.action);
        assert!(!c.verdict);
    } else {
        assert!(
            alarm.is_none(),
            "{}: an alarm the executor did not raise",
            c.action
        );
        assert_eq!(end.kind, c.kind);
        assert_eq!(end.success, c.verdict, "{}", c.action);
        assert_eq!(end.probability, c.probability, "{}", c.action);
        assert_eq!(end.rows, rows.len());
    }
}

#[test]
fn end_checks_of_a_stream_equal_the_executors() {
    let (checks, alarms) = replay_checks(Monitor::End, 1);
    assert!(
        checks >= 3 && alarms == 0,
        "{checks} checks, {alarms} alarms"
    );
}

#[test]
fn online_alarms_of_a_stream_equal_the_executors() {
    let (checks, alarms) = replay_checks(
        Monitor::Online {
            period_s: 0.1,
            window_s: 0.5,
        },
        1,
    );
    assert!(
        checks >= 3 && alarms >= 1,
        "{checks} checks, {alarms} alarms"
    );
}

#[test]
fn misuse_of_a_stream_is_a_clear_error() {
    let plan = Arc::new(tiny_plan(&ActionKind::ALL));
    let mut m = StreamMonitor::new(plan, StreamSettings::default()).unwrap();
    let width = m.input_names().len();
    let e = m.push(&vec![0.0; width]).unwrap_err().to_string();
    assert!(e.contains("no action is running"), "{e}");
    let e = m.start("fly").unwrap_err().to_string();
    assert!(e.contains("`fly` is neither an action of task"), "{e}");
    m.start("pick").unwrap();
    let e = m.start("place").unwrap_err().to_string();
    assert!(e.contains("`pick` is still running"), "{e}");
    let e = m.push(&vec![0.0; width - 1]).unwrap_err().to_string();
    assert!(e.contains(&format!("the plan reads {width}")), "{e}");
    let mut bad = vec![0.0; width];
    bad[3] = f64::NAN;
    let e = m.push(&bad).unwrap_err().to_string();
    assert!(e.contains("value 3 is NaN"), "{e}");
    let e = m.end().unwrap_err().to_string();
    assert!(e.contains("ended before any state row"), "{e}");
    assert!(m.running().is_none());
}
