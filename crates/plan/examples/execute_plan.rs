//! Load a failure-aware plan bundle, check one window with one of its Detectors, and execute the
//! plan a few times in a scenario: the library side of `planguard run`.
//!
//! ```text
//! cargo run --release -p planguard-plan --example execute_plan -- PLAN [SCENARIO] [RUNS]
//! ```

use planguard_plan::end_window;
use planguard_plan::FailureAwarePlan;
use planguard_sim::{ActionKind, RobotModel, Scenario, DEFAULT_ROBOT};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args
        .next()
        .ok_or("usage: execute_plan PLAN [SCENARIO] [RUNS]")?;
    let scenario = args
        .next()
        .unwrap_or_else(|| "assets/scenarios/ser.toml".into());
    let runs: usize = args.next().map_or(Ok(5), |r| r.parse())?;

    // Loading checks the format version, every checksum and the feature layout.
    let plan = FailureAwarePlan::load(&dir)?;
    print!("{}", plan.describe());

    // One Detector on its own: a window of constant states (here all zeros) is most likely
    // judged a failure of `pick`; a real window is the end stage of an action's states.
    let states = vec![vec![0.0; plan.manifest().features.len()]; 30];
    let window = end_window(&states, plan.manifest().window_len)?;
    if let Some(d) = plan.detector(ActionKind::Pick) {
        let v = d.check(&window)?;
        println!(
            "Detector_pick on a still robot: success = {}, p = {:.3}",
            v.success, v.probability
        );
    }

    // Executions: each action is judged when it ends; a failure stops the execution.
    let robot = RobotModel::load(DEFAULT_ROBOT)?;
    let scenario = Scenario::load(&scenario)?;
    // The executor sets the world as the plan's detectors read it (object perception).
    let report = plan.executor().runs(runs).seed(0).run(&robot, &scenario)?;
    let c = &report.row.counts;
    println!(
        "{} executions: cnt {} TP {} TN {} FP {} FN {} accuracy {:.1}% #ES {} #EF {}",
        runs,
        c.cnt(),
        c.tp,
        c.tn,
        c.fp,
        c.fn_,
        100.0 * c.accuracy().unwrap_or(0.0),
        report.row.es,
        report.row.ef
    );
    for t in &report.traces {
        let steps: Vec<String> = t
            .checks
            .iter()
            .map(|c| {
                format!(
                    "{}:{}({:.2})",
                    c.action,
                    if c.verdict { "ok" } else { "FAIL" },
                    c.probability
                )
            })
            .collect();
        println!("  run {}: {} -> {:?}", t.run, steps.join(" "), t.stop);
    }
    Ok(())
}
