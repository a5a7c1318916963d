//! Step 8: beyond the paper. Held-out scenes, the controllers' task completion, recovery, the
//! firm-grip plan, a longer task, online monitoring and the feature ablation.

use planguard_eval::{ErrorCount, MonitoringRow, ProbabilityTrace, RequestType, Results, SceneRow};
use planguard_plan::{ActionChecker, ExecuteOptions, Monitor, Recovery};
use planguard_sim::ActionKind;

use super::inputs::{DataDirs, Inputs};
use super::plans::Plans;
use super::tables::{Table1, Table3};
use super::{ablation, firm_grip, recovery_row, AblationRuns, Ctx, Runs, COMPLETED};
use std::path::PathBuf;

use planguard_eval::CompletionRow;
use planguard_plan::{AlwaysSuccess, Controllers, FailureAwarePlan};
use planguard_sim::{Scenario, Task};

use super::load_scenario;
use crate::config::LongTask;
use crate::error::{stage, Result};

/// A checker of the beyond-the-paper rows: (approach, row id, checker).
pub(super) type Judge<'p> = (String, String, &'p dyn ActionChecker);

/// The beyond-the-paper rows are judged by the paper's detectors and by Ours+ (when run).
pub(super) fn judges_of(plans: &Plans, main_n: usize) -> Vec<Judge<'_>> {
    let (main_plan, plus_plan) = (&plans.main, &plans.plus);
    let mut judges: Vec<Judge<'_>> = vec![(
        format!("Ours ({main_n})"),
        format!("ours-{main_n}"),
        main_plan.detectors(),
    )];
    if let Some(p) = &plus_plan {
        judges.push((
            format!("Ours+ ({main_n})"),
            format!("ours-plus-{main_n}"),
            p.detectors(),
        ));
    }
    judges
}

/// Held-out scenes: the same plan in scenario files no option was chosen on.
pub(super) fn heldout_rows(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    judges: &[Judge<'_>],
    results: &mut Results,
    errors: &mut Vec<ErrorCount>,
) -> Result<()> {
    let Runs {
        inputs,
        controllers,
        base_opts,
        seeds,
        ..
    } = *runs;
    let (task, heldout) = (&inputs.task, &inputs.heldout);
    for (scen_path, scen) in heldout {
        for (approach, id, checker) in judges.iter().cloned() {
            let r = cx.row(
                &format!("{}-{id}", scen.name),
                &(scen_path.clone(), scen.clone()),
                task,
                controllers,
                checker,
                base_opts.clone().seed(seeds.heldout),
                &format!("Held-out {} {approach}", scen.name),
                false,
            )?;
            errors.extend(r.errors.iter().cloned());
            results.heldout_scenes.push(SceneRow {
                scene: scen.name.clone(),
                file: scen_path.display().to_string(),
                approach,
                row: r.row,
            });
        }
    }
    Ok(())
}

/// Task completion of the learned controllers alone, in every scene and task.
pub(super) fn completion(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    t3: &Table3,
    results: &mut Results,
) -> Result<()> {
    let Runs {
        inputs,
        plans: p,
        controllers,
        base_opts,
        seeds,
        ..
    } = *runs;
    let Inputs {
        ser,
        ver,
        task,
        task8,
        heldout,
        ..
    } = inputs;
    let main_plan = &p.main;
    let plan8 = &t3.plan8;
    completion_rows(
        cx,
        results,
        main_plan.detectors().window_len(),
        [
            (Some(RequestType::SeR), ser, task, controllers, seeds.ser),
            (Some(RequestType::VeR), ver, task, controllers, seeds.ver),
            (
                Some(RequestType::SeR),
                ser,
                task8,
                plan8.controllers(),
                seeds.task8,
            ),
        ]
        .into_iter()
        .chain(
            heldout
                .iter()
                .map(|s| (None, s, task, controllers, seeds.heldout)),
        ),
        base_opts,
    )?;
    Ok(())
}

/// Recovery rows: the 4-step task in SeR and VeR, and the 8-step task, with the retry policy.
pub(super) fn recovery_rows(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    judges: &[Judge<'_>],
    t1: &Table1,
    t3: &Table3,
    results: &mut Results,
) -> Result<()> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let Runs {
        inputs,
        controllers,
        base_opts,
        seeds,
        ..
    } = *runs;
    let Inputs {
        ser,
        ver,
        task,
        task8,
        ..
    } = inputs;
    let (completed, completed8) = (&t1.completed, &t3.completed8);
    let (plan8, plus8) = (&t3.plan8, &t3.plus8);
    // Both the paper's detectors and Ours+ (when run): recovery can only follow a failure the
    // detectors see, and SeR's slips are seen mostly by Ours+.
    if let Some(n) = cfg.recovery_retries {
        let rec = Recovery::Retry(n);
        for (approach, id, checker) in judges.iter().cloned() {
            for (req, scen, seed) in [
                (RequestType::SeR, ser, seeds.ser),
                (RequestType::VeR, ver, seeds.ver),
            ] {
                let r = cx.row(
                    &format!("recovery-retry{n}-{id}-{}", req.label().to_lowercase()),
                    scen,
                    task,
                    controllers,
                    checker,
                    base_opts.clone().seed(seed).recover(rec.clone()),
                    &format!("Recovery {rec} {approach} {req}"),
                    false,
                )?;
                let without = completed
                    .get(&(approach.clone(), req))
                    .copied()
                    .unwrap_or_default();
                results.recovery.push(recovery_row(
                    approach.clone(),
                    req,
                    &task.name,
                    &rec,
                    without,
                    &r,
                ));
            }
        }
    }
    // The 8-step task with recovery (issue 13): Table 3's executions (same seeds, composed plans)
    // with the retry policy.
    if let Some(n) = cfg.recovery_retries {
        let rec = Recovery::Retry(n);
        let mut judges8: Vec<(String, &str, &dyn ActionChecker)> =
            vec![(format!("Ours ({main_n})"), "ours", plan8.detectors())];
        if let Some(p8) = &plus8 {
            judges8.push((format!("Ours+ ({main_n})"), "ours-plus", p8.detectors()));
        }
        for (approach, tag, checker) in judges8 {
            let r = cx.row(
                &format!("recovery-retry{n}-{tag}-{main_n}-{}-ser", task8.name),
                ser,
                task8,
                plan8.controllers(),
                checker,
                base_opts.clone().seed(seeds.task8).recover(rec.clone()),
                &format!("Recovery {rec} {approach} {}", task8.name),
                false,
            )?;
            let without = completed8.get(&approach).copied().unwrap_or_default();
            results.recovery.push(recovery_row(
                approach,
                RequestType::SeR,
                &task8.name,
                &rec,
                without,
                &r,
            ));
        }
    }
    Ok(())
}

/// The firm-grip plan and the longer task (issue 13).
pub(super) fn firm_grip_and_long_task(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    data: &DataDirs,
    results: &mut Results,
) -> Result<()> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let Runs {
        inputs,
        plans: p,
        base_opts,
        seeds,
        ..
    } = *runs;
    let Inputs { ser, ver, task, .. } = inputs;
    let (main_plan, plus_plan) = (&p.main, &p.plus);
    let out = cx.out.clone();
    let (random_dir, n_plan) = (&data.random, data.plan_demos);
    let (am_dir, dm_dir) = (&p.am_dir, &p.dm_dir);
    // Beyond the paper: the main plan learned again from demos that grip firmly (issue 13).
    if let Some(grip) = cfg.firm_grip {
        let plus_dm_dir = out
            .join("plans")
            .join(format!("ours-plus-{main_n}.cache"))
            .join("detect_model");
        firm_grip::firm_grip_rows(
            cx,
            results,
            firm_grip::FirmGripRuns {
                grip,
                ser,
                ver,
                task,
                random_dir,
                models: (am_dir, dm_dir),
                plus_detect_model: plus_plan.as_ref().map(|_| plus_dm_dir.as_path()),
                demo_count: n_plan,
                base_opts,
                seeds,
            },
        )?;
    }
    // Beyond the paper: a longer task of our own (issue 13), composed from the main plan as the
    // 8-step one is.
    if let Some(long) = &cfg.assets.long_task {
        long_task_rows(
            cx,
            results,
            long,
            [Some(main_plan), plus_plan.as_ref()],
            main_n,
            base_opts,
            seeds.long_task,
        )?;
    }
    Ok(())
}

/// Online monitoring, with the paper plan's monitors and with Ours+'s (whose no-pose view
/// does not false-alarm on a transport path the random executions never drove). The
/// probability traces come from the last row (Ours+ when run).
pub(super) fn monitoring_rows(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    judges: &[Judge<'_>],
    results: &mut Results,
) -> Result<()> {
    let cfg = cx.cfg;
    let Runs {
        inputs,
        controllers,
        base_opts,
        seeds,
        ..
    } = *runs;
    let Inputs { ser, task, .. } = inputs;
    if let Some(period_s) = cfg.monitor_period_s {
        for (approach, id, checker) in judges.iter().cloned() {
            let r = cx.row(
                &format!("monitor-online-{id}-ser"),
                ser,
                task,
                controllers,
                checker,
                ExecuteOptions {
                    // The actions that carry the cube, where a mid-action failure (a drop, a
                    // cube lost while placing) is worth stopping at once; a pick's own middle
                    // looks like a failed grasp until the fingers close, so monitoring it
                    // online only raises false alarms (docs/plan.md).
                    online_kinds: Some(vec![ActionKind::Transport, ActionKind::Place]),
                    ..base_opts.clone().seed(seeds.ser).monitor(Monitor::Online {
                        period_s,
                        window_s: 1.0,
                    })
                },
                &format!("Online monitoring {approach} SeR"),
                false,
            )?;
            if let Some(m) = &r.monitoring {
                results.monitoring.push(MonitoringRow {
                    approach: approach.clone(),
                    request: RequestType::SeR,
                    period_s: m.period_s,
                    executions: r.row.executions,
                    physical_failures: m.physical_failures,
                    detected_failures: m.detected_failures,
                    delays_s: m.delays_s.clone(),
                    false_alarms: m.false_alarms,
                    action_seconds: m.action_seconds,
                    row: Some(r.row.clone()),
                });
            }
            results.traces.probability = r.probability.clone();
        }
    }
    Ok(())
}

/// A failed and a completed execution's traces: the monitoring row's, else the end checks
/// of such a Table 1 execution of the main plan (a false-alarm trace, if any, stays).
pub(super) fn fill_traces(results: &mut Results, main_traces: &[ProbabilityTrace]) {
    let probs = &mut results.traces.probability;
    if !probs.iter().any(|p| p.failed) {
        if let Some(p) = main_traces.iter().find(|p| p.failed) {
            probs.insert(0, p.clone());
        }
    }
    if !probs
        .iter()
        .any(|p| !p.failed && p.title.contains(COMPLETED))
    {
        if let Some(p) = main_traces
            .iter()
            .find(|p| !p.failed && p.title.contains(COMPLETED))
        {
            probs.push(p.clone());
        }
    }
}

/// The feature ablation: the main plan's learning with the other state features.
pub(super) fn feature_ablation(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    op: bool,
    main_rows: &[(RequestType, planguard_eval::TableRow)],
    results: &mut Results,
) -> Result<()> {
    let cfg = cx.cfg;
    let Runs {
        inputs,
        controllers,
        base_opts,
        seeds,
        ..
    } = *runs;
    let Inputs {
        ser,
        ver,
        task,
        dm_world,
        ..
    } = inputs;
    if cfg.feature_ablation {
        let runs = AblationRuns {
            dm: dm_world,
            ser,
            ver,
            task,
            controllers,
            base_opts,
            seeds,
            op,
            main_rows,
        };
        results.ablation = ablation(cx, runs)?;
    }

    Ok(())
}

/// A scene and task whose completion is measured: the request type (`None` for a held-out
/// scene), the scenario, the task, the controllers and the executions' seed.
pub(super) type CompletionScene<'s> = (
    Option<RequestType>,
    &'s (PathBuf, Scenario),
    &'s Task,
    &'s Controllers,
    u64,
);

/// Task completion of the learned controllers alone (issue 13): each scene's executions with
/// every check judged a success, so none stops before the task's end, on the seeds of the
/// scene's detection rows.
pub(super) fn completion_rows<'s>(
    cx: &mut Ctx<'_>,
    results: &mut Results,
    window_len: usize,
    scenes: impl Iterator<Item = CompletionScene<'s>>,
    base_opts: &ExecuteOptions,
) -> Result<()> {
    let always = AlwaysSuccess { window_len };
    for (request, scenario, task, controllers, seed) in scenes {
        let name = &scenario.1.name;
        let r = cx.row(
            &format!("completion-{name}-{}", task.name),
            scenario,
            task,
            controllers,
            &always,
            base_opts.clone().seed(seed),
            &format!("Completion {name} {}", task.name),
            false,
        )?;
        results.completion.push(CompletionRow {
            scene: name.clone(),
            file: scenario.0.display().to_string(),
            task: task.name.clone(),
            request,
            seed,
            executions: r.row.executions,
            completed: r.task_completed,
            first_failures: r.first_failures,
        });
    }
    Ok(())
}

/// The longer task's rows: its plan composed from the main plan (`plans[0]`) and saved; the
/// controllers' completion row; and, with recovery on, per approach (the main plan's detectors
/// and, when run, Ours+'s `plans[1]`) the executions with the paper's stop-on-failure and with
/// the retry policy.
pub(super) fn long_task_rows(
    cx: &mut Ctx<'_>,
    results: &mut Results,
    long: &LongTask,
    plans: [Option<&FailureAwarePlan>; 2],
    main_n: usize,
    base_opts: &ExecuteOptions,
    seed: u64,
) -> Result<()> {
    let scen = load_scenario(&long.scenario)?;
    let task = Task::load_for(&long.task, &scen.1)
        .map_err(stage(format!("loading task {}", long.task.display())))?;
    let mut composed = Vec::new();
    for (p, tag) in plans.iter().zip(["ours", "ours-plus"]) {
        if let Some(p) = p {
            let plan = p
                .compose(&task, &format!("plans/{tag}-{main_n}"))
                .map_err(stage(format!("composing the {} plan", task.name)))?;
            composed.push((tag, plan));
        }
    }
    let Some((_, main)) = composed.first() else {
        return Ok(());
    };
    let dir = cx
        .out
        .join("plans")
        .join(format!("ours-{main_n}-{}", task.name));
    main.save(&dir)
        .map_err(stage(format!("saving {}", dir.display())))?;
    let controllers = main.controllers();
    completion_rows(
        cx,
        results,
        main.detectors().window_len(),
        [(Some(RequestType::SeR), &scen, &task, controllers, seed)].into_iter(),
        base_opts,
    )?;
    let Some(n) = cx.cfg.recovery_retries else {
        return Ok(());
    };
    let rec = Recovery::Retry(n);
    for (tag, plan) in &composed {
        let approach = if *tag == "ours" {
            format!("Ours ({main_n})")
        } else {
            format!("Ours+ ({main_n})")
        };
        let id = format!("{tag}-{main_n}-{}-ser", task.name);
        let mut run = |row: String, opts: ExecuteOptions, what: String| {
            cx.row(
                &row,
                &scen,
                &task,
                controllers,
                plan.detectors(),
                opts,
                &what,
                false,
            )
        };
        let stop = run(
            format!("long-{id}"),
            base_opts.clone().seed(seed),
            format!("{approach} {}", task.name),
        )?;
        let r = run(
            format!("recovery-retry{n}-{id}"),
            base_opts.clone().seed(seed).recover(rec.clone()),
            format!("Recovery {rec} {approach} {}", task.name),
        )?;
        results.recovery.push(recovery_row(
            approach,
            RequestType::SeR,
            &task.name,
            &rec,
            stop.task_completed,
            &r,
        ));
    }
    Ok(())
}
