//! Steps 4 to 7: the baselines' judges, and the rows of the paper's Tables 1, 2 and 3.

use std::collections::BTreeMap;

use planguard_eval::{
    ErrorCount, ProbabilityTrace, RequestType, Results, Table1Row, Table2Row, Table3Row, TableRow,
};
use planguard_nn as nn;
use planguard_plan::{ActionChecker, DetectorSet, FailureAwarePlan, IntervalChecker};

use super::inputs::DataDirs;
use super::plans::Shared;
use super::{anomaly_baseline, baseline, failed_demos_of, kinds_of, Ctx, RowResult, Runs};
use crate::anomaly::AnomalyChecker;
use crate::error::{stage, Result};

/// The checkers that are not plans: the baselines, the anomaly baseline and Ours (no-ft).
pub(super) struct Judges {
    /// Per baseline demo count: its networks and its rules.
    pub baselines: Vec<(usize, DetectorSet, IntervalChecker)>,
    /// The anomaly baseline, unless it could not be trained.
    pub anomaly: Option<AnomalyChecker>,
    /// The meta-learned Detect Model without fine-tuning.
    pub noft: DetectorSet,
}

/// Step 4: trains (or reuses) the baselines and the anomaly baseline, and builds Ours (no-ft).
/// A baseline that cannot be trained is left out with a note.
pub(super) fn judges(
    cx: &mut Ctx<'_>,
    data: &DataDirs,
    shared: &Shared,
    task: &planguard_sim::Task,
) -> Result<Judges> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let (base_dir, random_dir, demos_dir) = (&data.baseline, &data.random, &data.demos);
    let Shared {
        action_model,
        meta,
        plan_demos,
        names,
        task_labels,
        ..
    } = shared;
    // 4. Baselines and Ours(no-ft).
    let mut baselines: Vec<(usize, DetectorSet, IntervalChecker)> = Vec::new();
    for &n in &cfg.baseline_demos {
        match baseline(
            cx,
            base_dir,
            n,
            action_model,
            meta,
            names,
            task,
            task_labels,
        ) {
            Ok(b) => baselines.push((n, b.0, b.1)),
            Err(e) => {
                let msg = format!("baseline ({n}) not run: {e}");
                cx.say(&msg);
                cx.notes.push(msg);
            }
        }
    }
    // Beyond the paper: the anomaly baseline (successful ends only, conformal thresholds).
    let anomaly = match anomaly_baseline(
        cx,
        random_dir,
        demos_dir,
        plan_demos,
        action_model,
        names,
        task,
        task_labels,
        meta.model.config.window_len,
    ) {
        Ok(a) => Some(a),
        Err(e) => {
            let msg = format!("anomaly ({main_n}) not run: {e}");
            cx.say(&msg);
            cx.notes.push(msg);
            None
        }
    };
    let noft = {
        let mut d = BTreeMap::new();
        for k in kinds_of(task) {
            d.insert(
                k,
                nn::Detector::new(
                    k.label(),
                    meta.model.clone(),
                    meta.params.clone(),
                    meta.norm.clone(),
                    cfg.fine_tune.threshold,
                )
                .map_err(stage("Ours (no-ft) detectors"))?,
            );
        }
        DetectorSet::new(d).map_err(stage("Ours (no-ft) detectors"))?
    };

    Ok(Judges {
        baselines,
        anomaly,
        noft,
    })
}

/// What Table 1 passes on: the main plan's rows and traces, and every row's task completions
/// (the recovery rows' baseline).
pub(super) struct Table1 {
    /// Ours (main) in SeR (also Table 2's row for the main demo count).
    pub main_ser: RowResult,
    /// Ours (main)'s rows, per request (the feature ablation's baseline).
    pub main_rows: Vec<(RequestType, TableRow)>,
    /// Ours (main)'s probability traces.
    pub main_traces: Vec<ProbabilityTrace>,
    /// Task completions per (approach, request).
    pub completed: BTreeMap<(String, RequestType), u64>,
}

/// Step 5: Table 1, every approach in SeR and VeR on the main plan's controllers.
pub(super) fn table1(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    judges: &Judges,
    results: &mut Results,
    errors: &mut Vec<ErrorCount>,
) -> Result<Table1> {
    let main_n = cx.cfg.main_demos;
    let Runs {
        inputs,
        plans: p,
        controllers,
        base_opts,
        seeds,
    } = *runs;
    let (ser, ver, task) = (&inputs.ser, &inputs.ver, &inputs.task);
    let (main_plan, ablated, plus_plan) = (&p.main, &p.ablated, &p.plus);
    let (baselines, anomaly, noft) = (&judges.baselines, &judges.anomaly, &judges.noft);
    let mut main_ser: Option<RowResult> = None;
    let mut main_rows: Vec<(RequestType, TableRow)> = Vec::new();
    let mut main_traces: Vec<ProbabilityTrace> = Vec::new();
    // Task completions of each Table 1 row (approach, request): the recovery rows' baseline.
    let mut completed: BTreeMap<(String, RequestType), u64> = BTreeMap::new();
    for (req, scen, seed) in [
        (RequestType::SeR, ser, seeds.ser),
        (RequestType::VeR, ver, seeds.ver),
    ] {
        let opts = base_opts.clone().seed(seed);
        // (approach, row id, judge, failed demo attempts its detectors learned from)
        let mut rows: Vec<(String, String, &dyn ActionChecker, Option<u32>)> = Vec::new();
        for (i, (n, net, rules)) in baselines.iter().enumerate() {
            rows.push((
                format!("baseline ({n})"),
                format!("baseline-{n}"),
                net,
                None,
            ));
            if i == 0 {
                rows.push((
                    format!("baseline-rules ({n})"),
                    format!("baseline-rules-{n}"),
                    rules,
                    None,
                ));
            }
        }
        if let Some(a) = &anomaly {
            rows.push((
                format!("anomaly ({main_n})"),
                format!("anomaly-{main_n}"),
                a,
                None,
            ));
        }
        rows.push(("Ours (no-ft)".into(), "ours-noft".into(), noft, None));
        let plans_judging = std::iter::once((
            format!("Ours ({main_n})"),
            format!("ours-{main_n}"),
            main_plan,
        ))
        .chain(ablated.iter().map(|(a, id, p)| (a.clone(), id.clone(), p)))
        .chain(plus_plan.iter().map(|p| {
            (
                format!("Ours+ ({main_n})"),
                format!("ours-plus-{main_n}"),
                p,
            )
        }));
        for (approach, id, p) in plans_judging {
            rows.push((approach, id, p.detectors(), failed_demos_of(p)));
        }
        for (approach, id, checker, failed_demos) in rows {
            let experiment = format!("Table 1 {approach} {req}");
            let r = cx.row(
                &format!("table1-{id}-{}", req.label().to_lowercase()),
                scen,
                task,
                controllers,
                checker,
                opts.clone(),
                &experiment,
                approach == format!("Ours ({main_n})"),
            )?;
            errors.extend(r.errors.iter().cloned());
            completed.insert((approach.clone(), req), r.task_completed);
            if approach == format!("Ours ({main_n})") {
                results.traces.maps.extend(r.maps.iter().cloned());
                main_traces.extend(r.probability.iter().cloned());
                main_rows.push((req, r.row.clone()));
                if req == RequestType::SeR {
                    main_ser = Some(r.clone());
                }
            }
            results.upsert_table1(Table1Row {
                approach,
                request: req,
                row: r.row,
                failed_demos,
            });
        }
    }
    let main_ser = main_ser.expect("the main SeR row always runs");

    Ok(Table1 {
        main_ser,
        main_rows,
        main_traces,
        completed,
    })
}

/// Step 6: Table 2, Ours (N) in SeR with the same controllers and executions as Ours (main).
pub(super) fn table2(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    main_ser: &RowResult,
    results: &mut Results,
    errors: &mut Vec<ErrorCount>,
) -> Result<()> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let Runs {
        inputs,
        plans: p,
        controllers,
        base_opts,
        seeds,
    } = *runs;
    let (ser, task) = (&inputs.ser, &inputs.task);
    let (main_plan, plans) = (&p.main, &p.by_count);
    for &n in &cfg.demo_counts {
        let failed_demos = if n == main_n {
            failed_demos_of(main_plan)
        } else {
            plans.get(&n).and_then(failed_demos_of)
        };
        let row = if n == main_n {
            main_ser.row.clone()
        } else if let Some(p) = plans.get(&n) {
            let r = cx.row(
                &format!("table2-ours-{n}-ser"),
                ser,
                task,
                controllers,
                p.detectors(),
                base_opts.clone().seed(seeds.ser),
                &format!("Table 2 Ours ({n}) SeR"),
                false,
            )?;
            errors.extend(r.errors.iter().cloned());
            r.row
        } else {
            continue;
        };
        results.upsert_table2(Table2Row {
            demos: n as u32,
            row,
            failed_demos,
        });
    }

    Ok(())
}

/// What Table 3 passes on: the composed 8-step plans and their task completions.
pub(super) struct Table3 {
    /// The main plan composed for the 8-step task.
    pub plan8: FailureAwarePlan,
    /// Ours+ composed for it, when run.
    pub plus8: Option<FailureAwarePlan>,
    /// Task completions per approach label.
    pub completed8: BTreeMap<String, u64>,
}

/// Step 7: Table 3, the 8-step task with the 4-step plan's detectors and controllers.
pub(super) fn table3(
    cx: &mut Ctx<'_>,
    runs: &Runs<'_>,
    results: &mut Results,
    errors: &mut Vec<ErrorCount>,
) -> Result<Table3> {
    let main_n = cx.cfg.main_demos;
    let out = cx.out.clone();
    let Runs {
        inputs,
        plans: p,
        base_opts,
        seeds,
        ..
    } = *runs;
    let (ser, task8) = (&inputs.ser, &inputs.task8);
    let (main_plan, plus_plan) = (&p.main, &p.plus);
    let plan8_dir = out
        .join("plans")
        .join(format!("ours-{main_n}-{}", task8.name));
    let plan8 = main_plan
        .compose(task8, &format!("plans/ours-{main_n}"))
        .map_err(stage("composing the 8-step plan"))?;
    plan8
        .save(&plan8_dir)
        .map_err(stage(format!("saving {}", plan8_dir.display())))?;
    // Beyond the paper: the Ours+ detectors on the same 8-step executions (the main plan's
    // composed controllers and seeds).
    let plus8 = match &plus_plan {
        Some(p) => Some(
            p.compose(task8, &format!("plans/ours-plus-{main_n}"))
                .map_err(stage("composing the 8-step Ours+ plan"))?,
        ),
        None => None,
    };
    let mut table3_rows = vec![(
        "ours",
        "Ours",
        plan8.detectors(),
        failed_demos_of(main_plan),
        &mut results.table3,
    )];
    if let Some(p8) = &plus8 {
        table3_rows.push((
            "ours-plus",
            "Ours+",
            p8.detectors(),
            plus_plan.as_ref().and_then(failed_demos_of),
            &mut results.table3_plus,
        ));
    }
    // Task completions of each Table 3 row, by approach label: the 8-step recovery rows' baseline.
    let mut completed8: BTreeMap<String, u64> = BTreeMap::new();
    for (tag, label, detectors, failed_demos, slot) in table3_rows {
        let r = cx.row(
            &format!("table3-{tag}-{main_n}-{}-ser", task8.name),
            ser,
            task8,
            plan8.controllers(),
            detectors,
            base_opts.clone().seed(seeds.task8),
            &format!("Table 3 {label} ({main_n}) {}", task8.name),
            false,
        )?;
        errors.extend(r.errors.iter().cloned());
        completed8.insert(format!("{label} ({main_n})"), r.task_completed);
        *slot = Some(Table3Row {
            demos: main_n as u32,
            task: task8.name.clone(),
            row: r.row,
            failed_demos,
        });
    }

    Ok(Table3 {
        plan8,
        plus8,
        completed8,
    })
}
