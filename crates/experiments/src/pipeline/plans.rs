//! Step 3: the plans. Ours (main) trains the Action Model and the Detect Model; the other
//! demo counts, Ours+, the learning ablations and the conformal variants reuse them.

use std::collections::BTreeMap;
use std::path::PathBuf;

use planguard_eval::AlphaRow;
use planguard_learn::{open_dataset, FineTuneSettings};
use planguard_nn as nn;
use planguard_plan::FailureAwarePlan;

use super::inputs::{DataDirs, Inputs};
use super::{collect_dm, learn_plan, Ctx, PlanSpec, Seeds, StageStart};
use crate::error::{stage, Result};

/// Every plan the run learned, and where the shared models are.
pub(super) struct Plans {
    /// Ours (main): the paper's method on `main_demos` demos.
    pub main: FailureAwarePlan,
    /// Ours (N) for the other demo counts of Table 2.
    pub by_count: BTreeMap<usize, FailureAwarePlan>,
    /// Ours+ (main), when run.
    pub plus: Option<FailureAwarePlan>,
    /// The learning ablations and conformal variants: (approach, row id, plan).
    pub ablated: Vec<(String, String, FailureAwarePlan)>,
    /// The conformal variants' calibration, for the report.
    pub alpha_rows: Vec<AlphaRow>,
    /// The main plan's Action Model folder.
    pub am_dir: PathBuf,
    /// The main plan's Detect Model folder.
    pub dm_dir: PathBuf,
}

/// Learns (or reuses) every plan.
pub(super) fn learn_plans(
    cx: &mut Ctx<'_>,
    inputs: &Inputs,
    data: &DataDirs,
    seeds: &Seeds,
) -> Result<Plans> {
    let cfg = cx.cfg;
    let out = cx.out.clone();
    let task = &inputs.task;
    let random_dir = &data.random;
    let demos_dir = &data.demos;
    // 3. Plans: Ours(main) trains the Action Model and the Detect Model; the others reuse them.
    let main_n = cfg.main_demos;
    let main_plan = learn_plan(
        cx,
        random_dir,
        demos_dir,
        task,
        PlanSpec {
            main: true,
            ..PlanSpec::of(
                main_n,
                format!("ours-{main_n}"),
                format!("learn Ours ({main_n})"),
            )
        },
    )?
    .expect("the main plan either learns or errors");
    let main_cache = out.join("plans").join(format!("ours-{main_n}.cache"));
    let am_dir = main_cache.join("action_model");
    let dm_dir = main_cache.join("detect_model");
    let mut plans: BTreeMap<usize, FailureAwarePlan> = BTreeMap::new();
    for &n in &cfg.demo_counts {
        if n == main_n {
            continue;
        }
        if let Some(p) = learn_plan(
            cx,
            random_dir,
            demos_dir,
            task,
            PlanSpec {
                shared: Some((&am_dir, &dm_dir)),
                ..PlanSpec::of(n, format!("ours-{n}"), format!("learn Ours ({n})"))
            },
        )? {
            plans.insert(n, p);
        }
    }
    // Beyond the paper: Ours+ (main), the same Action Model and demos with the improved
    // detector options (its Detect Model pre-trained again through their view).
    let plus_plan = match &cfg.ours_plus {
        Some(ft) => learn_plan(
            cx,
            random_dir,
            demos_dir,
            task,
            PlanSpec {
                share_action: Some(&am_dir),
                fine_tune: Some(ft),
                ..PlanSpec::of(
                    main_n,
                    format!("ours-plus-{main_n}"),
                    format!("learn Ours+ ({main_n})"),
                )
            },
        )?,
        None => None,
    };
    let mut ablated = learning_ablations(cx, inputs, data, seeds, &am_dir, &dm_dir)?;
    let alpha_rows = alpha_plans(
        cx,
        data,
        task,
        plus_plan.is_some(),
        &am_dir,
        &dm_dir,
        &mut ablated,
    )?;
    Ok(Plans {
        main: main_plan,
        by_count: plans,
        plus: plus_plan,
        ablated,
        alpha_rows,
        am_dir,
        dm_dir,
    })
}

/// Beyond the paper: the main plan's learning choices, ablated. Each judges the Table 1
/// executions (the main plan's controllers).
fn learning_ablations(
    cx: &mut Ctx<'_>,
    inputs: &Inputs,
    data: &DataDirs,
    seeds: &Seeds,
    am_dir: &std::path::Path,
    dm_dir: &std::path::Path,
) -> Result<Vec<(String, String, FailureAwarePlan)>> {
    let cfg = cx.cfg;
    let out = cx.out.clone();
    let main_n = cfg.main_demos;
    let (ser, task) = (&inputs.ser, &inputs.task);
    let random_dir = &data.random;
    let demos_dir = &data.demos;
    let mut ablated: Vec<(String, String, FailureAwarePlan)> = Vec::new();
    if cfg.learning_ablations {
        let id = format!("ours-{main_n}-successful-only");
        let approach = format!("Ours ({main_n}), successful demos only");
        let spec = PlanSpec {
            shared: Some((am_dir, dm_dir)),
            successful_only: true,
            ..PlanSpec::of(main_n, &id, format!("learn {approach}"))
        };
        if let Some(p) = learn_plan(cx, random_dir, demos_dir, task, spec)? {
            ablated.push((approach, id, p));
        }
        if cfg.dm_random_world {
            let t0 = StageStart::now();
            let ser_dm = out.join("data").join("random-ser");
            collect_dm(
                cx,
                &ser_dm,
                ser,
                task,
                seeds.random,
                "collect D_M in SeR",
                t0,
            )?;
            let id = format!("ours-{main_n}-dm-ser");
            let approach = format!("Ours ({main_n}), D_M in SeR only");
            let spec = PlanSpec::of(main_n, &id, format!("learn {approach}"));
            if let Some(p) = learn_plan(cx, &ser_dm, demos_dir, task, spec)? {
                ablated.push((approach, id, p));
            }
        }
    }
    Ok(ablated)
}

/// Beyond the paper: the same plans with conformal thresholds at alpha (added to `ablated`).
#[allow(clippy::too_many_arguments)]
fn alpha_plans(
    cx: &mut Ctx<'_>,
    data: &DataDirs,
    task: &planguard_sim::Task,
    plus_learned: bool,
    am_dir: &std::path::Path,
    dm_dir: &std::path::Path,
    ablated: &mut Vec<(String, String, FailureAwarePlan)>,
) -> Result<Vec<AlphaRow>> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let random_dir = &data.random;
    let demos_dir = &data.demos;
    let mut alpha_rows: Vec<AlphaRow> = Vec::new();
    if let Some(alpha) = cfg.alpha {
        let ours = FineTuneSettings {
            alpha: Some(alpha),
            ..cfg.fine_tune.clone()
        };
        let plus = cfg
            .ours_plus
            .as_ref()
            .filter(|_| plus_learned)
            .map(|f| FineTuneSettings {
                alpha: Some(alpha),
                ..f.clone()
            });
        let variants = [
            (
                format!("Ours ({main_n})"),
                format!("ours-{main_n}"),
                Some(&ours),
                true,
            ),
            (
                format!("Ours+ ({main_n})"),
                format!("ours-plus-{main_n}"),
                plus.as_ref(),
                false,
            ),
        ];
        for (base, base_id, ft, shared) in variants {
            let Some(ft) = ft else { continue };
            let approach = format!("{base}, alpha {alpha}");
            let id = format!("{base_id}-alpha-{alpha}");
            // Ours shares the main plan's models; Ours+ pre-trains its Detect Model through its
            // view again (same seed and settings as Ours+, so the same weights).
            let spec = PlanSpec {
                shared: shared.then_some((am_dir, dm_dir)),
                share_action: (!shared).then_some(am_dir),
                fine_tune: Some(ft),
                no_monitors: true,
                ..PlanSpec::of(main_n, &id, format!("learn {approach}"))
            };
            if let Some(p) = learn_plan(cx, random_dir, demos_dir, task, spec)? {
                let detectors =
                    serde_json::from_value(p.manifest().provenance.learning["conformal"].clone())
                        .map_err(stage(format!(
                        "{approach}: the conformal calibration in {}/plan.json",
                        id
                    )))?;
                alpha_rows.push(AlphaRow {
                    approach: approach.clone(),
                    base,
                    alpha,
                    detectors,
                });
                ablated.push((approach, id, p));
            }
        }
    }
    Ok(alpha_rows)
}

/// What the baselines, Figure 3 and the segmentation trace share: the main plan's models, its
/// demos and the label names.
pub(super) struct Shared {
    /// The main plan's Action Model.
    pub action_model: nn::TrainedActionModel,
    /// The main plan's meta-learned Detect Model.
    pub meta: nn::MetaDetectModel,
    /// Whether the main plan's detectors read the objects' poses.
    pub op: bool,
    /// The demos of the plans' pool.
    pub plan_demos: Vec<planguard_data::Episode>,
    /// D_M's action label names.
    pub names: Vec<String>,
    /// The task's actions as label indices.
    pub task_labels: Vec<usize>,
}

impl Shared {
    /// Loads the shared models and the demos.
    pub fn load(plans: &Plans, data: &DataDirs, task: &planguard_sim::Task) -> Result<Shared> {
        let (am_dir, dm_dir) = (&plans.am_dir, &plans.dm_dir);
        let main_plan = &plans.main;
        let (demos_dir, random_dir) = (&data.demos, &data.random);
        let action_model = nn::load_action_model(am_dir)
            .map_err(stage(format!("loading {}", am_dir.display())))?;
        let meta = nn::load_detect_model(dm_dir)
            .map_err(stage(format!("loading {}", dm_dir.display())))?;
        let op = main_plan.manifest().object_perception;
        let (_, plan_demos) = open_dataset(demos_dir).map_err(stage("reading the demos"))?;
        let (rds, _) = planguard_learn::open_dataset(random_dir).map_err(stage("reading D_M"))?;
        let names = rds.info().action_labels.clone();
        let task_labels: Vec<usize> = task
            .actions
            .iter()
            .filter_map(|a| names.iter().position(|n| n == a.kind.label()))
            .collect();

        Ok(Shared {
            action_model,
            meta,
            op,
            plan_demos,
            names,
            task_labels,
        })
    }
}
