//! The recovery measurement (a few minutes on 2 cores):
//! `PLAN=DIR SCENARIO=FILE [RUNS=50] [SEED=0] [RETRIES=2] [GRIP=1,2] cargo run --release -p
//! planguard-plan --example recovery_measure` executes the plan without
//! recovery and with `retry:RETRIES` at each grip factor ([`ExecuteOptions::recovery_grip`]) on
//! the same seeds and prints task completion, the detected transport/place failures, the
//! recovery decisions and what the recovery actions truly did. Only the detectors' verdicts and
//! the sensors decide; the truth is only counted.

use std::collections::BTreeMap;

use planguard_plan::FailureAwarePlan;
use planguard_plan::{ExecutionReport, Recovery};
use planguard_sim::{ActionKind, RobotModel, Scenario};

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn tally(label: &str, r: &ExecutionReport) {
    let c = &r.row.counts;
    println!(
        "{label}: completed {}/{}; checks TP {} TN {} FP {} FN {}; recovery attempts {}, truly successful re-attempts {}",
        r.task_completed,
        r.traces.len(),
        c.tp,
        c.tn,
        c.fp,
        c.fn_,
        r.recovery_attempts,
        r.successful_recoveries
    );
    let mut detected: BTreeMap<String, u32> = BTreeMap::new();
    let mut recovery: BTreeMap<String, u32> = BTreeMap::new();
    let mut again: BTreeMap<String, u32> = BTreeMap::new();
    for t in &r.traces {
        for ch in &t.checks {
            let truth = ch.truth_reason.clone().unwrap_or_else(|| "ok".into());
            let judged = if ch.verdict {
                "judged ok"
            } else {
                "judged failed"
            };
            if ch.action.starts_with("recover_") {
                *recovery
                    .entry(format!("{} {truth} ({judged})", ch.action))
                    .or_default() += 1;
            } else if matches!(ch.kind, ActionKind::Transport | ActionKind::Place) {
                if ch.attempt == 0 && !ch.verdict {
                    *detected
                        .entry(format!("{} {truth}", ch.action))
                        .or_default() += 1;
                } else if ch.attempt > 0 {
                    *again
                        .entry(format!("{} {truth} ({judged})", ch.action))
                        .or_default() += 1;
                }
            }
        }
    }
    let mut decisions: BTreeMap<String, u32> = BTreeMap::new();
    for notes in &r.recovery {
        for n in notes {
            *decisions
                .entry(format!(
                    "{} after {}",
                    serde_json::to_string(&n.decision).unwrap(),
                    n.action
                ))
                .or_default() += 1;
        }
    }
    let mut stops: BTreeMap<String, u32> = BTreeMap::new();
    for t in &r.traces {
        *stops
            .entry(serde_json::to_string(&t.stop).unwrap())
            .or_default() += 1;
    }
    println!("  transport/place judged failed at the first attempt (truth): {detected:?}");
    println!("  recovery decisions: {decisions:?}");
    println!("  recovery actions (truth, verdict): {recovery:?}");
    println!("  re-attempted transport/place (truth, verdict): {again:?}");
    println!("  stops: {stops:?}");
    if std::env::var("VERBOSE").is_ok() {
        for (t, notes) in r.traces.iter().zip(&r.recovery) {
            if notes.is_empty() {
                continue;
            }
            let seq: Vec<String> = t
                .checks
                .iter()
                .map(|c| {
                    format!(
                        "{}#{}:{}{}",
                        c.action,
                        c.attempt,
                        c.truth_reason.as_deref().unwrap_or("ok"),
                        if c.verdict { "" } else { "(F)" }
                    )
                })
                .collect();
            println!(
                "  run {} {:?} completed {}: {}",
                t.run,
                t.stop,
                t.task_completed,
                seq.join(" ")
            );
            for n in notes {
                println!("      {:?}: {}", n.decision, n.detail);
            }
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (Ok(plan), Ok(scenario)) = (std::env::var("PLAN"), std::env::var("SCENARIO")) else {
        return Err("set PLAN=DIR and SCENARIO=FILE".into());
    };
    let plan = FailureAwarePlan::load(&plan)?;
    let scenario = Scenario::load(&scenario)?;
    let robot = RobotModel::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/fetch.urdf"),
    )?;
    let opts = plan
        .executor()
        .runs(env("RUNS", 50))
        .seed(env("SEED", 0))
        .options()
        .clone();
    let none = plan.execute(&robot, &scenario, &opts)?;
    tally("without recovery", &none);
    let grips: String = env("GRIP", "1".to_string());
    for g in grips.split(',') {
        let g: f64 = g.parse()?;
        let o = opts
            .clone()
            .recover(Recovery::Retry(env("RETRIES", 2)))
            .recovery_grip(g);
        let r = plan.execute(&robot, &scenario, &o)?;
        tally(&format!("with recovery, grip x{g}"), &r);
    }
    Ok(())
}
