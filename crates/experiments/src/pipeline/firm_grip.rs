//! Beyond the paper (issue 13): the main plan learned again from demos that grip firmly.
//!
//! The learned controllers grip as their demos did, and the detectors learn what that grip
//! looks like. A firmer grip given to the controllers alone made the detectors judge successful
//! transports failed (docs/controllers.md, "A firmer grip"), so the firmer grip is taught where
//! both learn it: the demos. The same operators (same seeds) record the main plan's demo pool
//! again with the close key's force drawn from another range; Ours (main) is learned from them
//! with the main plan's Action Model and Detect Model, and runs its own controllers on the
//! Table 1 seeds.

use std::path::Path;

use planguard_collect::DEFAULT_GRIP_RANGE;
use planguard_eval::{GripRow, RequestType, Results};
use planguard_plan::{ActionChecker, AlwaysSuccess, ExecuteOptions, Recovery};
use planguard_sim::{Scenario, Task};

use super::{learn_plan, record_demo_set, Ctx, PlanSpec, Seeds, StageStart};
use crate::error::Result;

/// What the firm-grip plan is learned from and run on: the main plan's world and settings.
pub(super) struct FirmGripRuns<'a> {
    /// The grip range of the firm demos (N).
    pub grip: [f64; 2],
    pub ser: &'a (std::path::PathBuf, Scenario),
    pub ver: &'a (std::path::PathBuf, Scenario),
    pub task: &'a Task,
    pub random_dir: &'a Path,
    /// The main plan's Action Model and Detect Model (shared: only the demos differ).
    pub models: (&'a Path, &'a Path),
    /// The Detect Model Ours+ pre-trained through its view (None: Ours+ not run).
    pub plus_detect_model: Option<&'a Path>,
    /// The main plan's demo pool size (plan demos and held-out demos).
    pub demo_count: usize,
    pub base_opts: &'a ExecuteOptions,
    pub seeds: &'a Seeds,
}

/// Records the firm demos, learns the plan (and Ours+ from them, when Ours+ runs) and runs
/// their rows. Pushes, per request type and approach (Ours, then Ours+), a [`GripRow`] for the
/// main plan (from its completion, Table 1 and recovery rows) and one for the firm-grip plan;
/// each approach's detectors judge the executions of its demos' controllers.
pub(super) fn firm_grip_rows(
    cx: &mut Ctx<'_>,
    results: &mut Results,
    a: FirmGripRuns<'_>,
) -> Result<()> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let [lo, hi] = a.grip;
    let tag = format!("firm-grip-{lo}-{hi}");
    let t0 = StageStart::now();
    let demos_dir = cx.out.join("data").join(format!("demos-{tag}"));
    let d = record_demo_set(
        cx,
        a.ser,
        a.task,
        &demos_dir,
        a.demo_count,
        a.seeds.demos,
        Some(a.grip),
    )?;
    cx.done(
        "record firm-grip demos",
        t0,
        d.written == 0,
        &format!(
            "{} episodes ({} successful demos), grip {lo}-{hi} N",
            d.episodes, d.successful_demos
        ),
    );
    let approach = format!("Ours ({main_n}), firm-grip demos");
    let plan = learn_plan(
        cx,
        a.random_dir,
        &demos_dir,
        a.task,
        PlanSpec {
            main: true,
            shared: Some(a.models),
            no_monitors: true,
            ..PlanSpec::of(
                main_n,
                format!("ours-{main_n}-{tag}"),
                format!("learn {approach}"),
            )
        },
    )?
    .expect("a plan with learned controllers either learns or errors");
    // Ours+ learned from the same demos, with the Detect Model that Ours+ pre-trained through
    // its view; it judges the firm-grip plan's executions, as Ours+ judges the main plan's.
    let plus_approach = format!("Ours+ ({main_n}), firm-grip demos");
    let plus = match (&cfg.ours_plus, a.plus_detect_model) {
        (Some(ft), Some(dm)) => learn_plan(
            cx,
            a.random_dir,
            &demos_dir,
            a.task,
            PlanSpec {
                shared: Some((a.models.0, dm)),
                fine_tune: Some(ft),
                no_monitors: true,
                ..PlanSpec::of(
                    main_n,
                    format!("ours-plus-{main_n}-{tag}"),
                    format!("learn {plus_approach}"),
                )
            },
        )?,
        _ => None,
    };
    let always = AlwaysSuccess {
        window_len: plan.detectors().window_len(),
    };
    let mut judges: Vec<(String, String, &dyn ActionChecker, String)> = vec![(
        format!("Ours ({main_n})"),
        approach.clone(),
        plan.detectors(),
        format!("ours-{main_n}-{tag}"),
    )];
    if let Some(p) = &plus {
        judges.push((
            format!("Ours+ ({main_n})"),
            plus_approach,
            p.detectors(),
            format!("ours-plus-{main_n}-{tag}"),
        ));
    }
    for (req, scen, seed) in [
        (RequestType::SeR, a.ser, a.seeds.ser),
        (RequestType::VeR, a.ver, a.seeds.ver),
    ] {
        let r = req.label().to_lowercase();
        let opts = a.base_opts.clone().seed(seed);
        let alone = cx.row(
            &format!("completion-{tag}-{r}"),
            scen,
            a.task,
            plan.controllers(),
            &always,
            opts.clone(),
            &format!("Completion {approach} {req}"),
            false,
        )?;
        for (main, firm, checker, id) in &judges {
            if let Some(row) = main_grip_row(results, main, req, a.task, &scen.1.name, seed) {
                results.grip.push(row);
            }
            let judged = cx.row(
                &format!("table1-{id}-{r}"),
                scen,
                a.task,
                plan.controllers(),
                *checker,
                opts.clone(),
                &format!("{firm} {req}"),
                false,
            )?;
            let (policy, with_recovery) = match cfg.recovery_retries {
                Some(n) => {
                    let rec = Recovery::Retry(n);
                    let rr = cx.row(
                        &format!("recovery-retry{n}-{id}-{r}"),
                        scen,
                        a.task,
                        plan.controllers(),
                        *checker,
                        opts.clone().recover(rec.clone()),
                        &format!("Recovery {rec} {firm} {req}"),
                        false,
                    )?;
                    (Some(rec.to_string()), Some(rr.task_completed))
                }
                None => (None, None),
            };
            results.grip.push(GripRow {
                approach: firm.clone(),
                grip_range: a.grip,
                request: req,
                seed,
                executions: alone.row.executions,
                completed_alone: alone.task_completed,
                first_failures: alone.first_failures.clone(),
                row: judged.row,
                policy,
                completed_with_recovery: with_recovery,
            });
        }
    }
    Ok(())
}

/// The main plan's grip row for `req`, from the rows already run: its completion row (the
/// controllers alone), its Table 1 row and its recovery row (when run). `None` when the
/// completion or Table 1 row is missing.
fn main_grip_row(
    results: &Results,
    approach: &str,
    req: RequestType,
    task: &Task,
    scene: &str,
    seed: u64,
) -> Option<GripRow> {
    let alone = results
        .completion
        .iter()
        .find(|c| c.request == Some(req) && c.task == task.name && c.scene == scene)?;
    let judged = results
        .table1
        .iter()
        .find(|t| t.approach == approach && t.request == req)?;
    let recovery = results
        .recovery
        .iter()
        .find(|r| r.approach == approach && r.request == req && r.task == task.name);
    Some(GripRow {
        approach: approach.into(),
        grip_range: DEFAULT_GRIP_RANGE,
        request: req,
        seed,
        executions: alone.executions,
        completed_alone: alone.completed,
        first_failures: alone.first_failures.clone(),
        row: judged.row.clone(),
        policy: recovery.map(|r| r.policy.clone()),
        completed_with_recovery: recovery.map(|r| r.completed_with_recovery),
    })
}
