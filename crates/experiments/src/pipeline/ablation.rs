//! Beyond the paper: the feature-group ablation.

use super::{learn_plan, Ctx, PlanSpec, Seeds, StageStart};
use crate::cache;
use crate::cache::code_version;
use crate::error::Result;
use crate::error::{stage, ExperimentError};
use planguard_collect::{collect, record_demos, CollectConfig, DemoConfig};
use planguard_eval::{AblationRow, RequestType, TableRow};
use planguard_plan::{Controllers, ExecuteOptions};
use planguard_sim::{Scenario, Task};
use std::path::PathBuf;

/// What the feature-group ablation runs on: the main plan's world, controllers and rows.
pub(super) struct AblationRuns<'a> {
    /// The world D_M is collected in.
    pub(super) dm: &'a (PathBuf, Scenario),
    pub(super) ser: &'a (PathBuf, Scenario),
    pub(super) ver: &'a (PathBuf, Scenario),
    pub(super) task: &'a Task,
    pub(super) controllers: &'a Controllers,
    pub(super) base_opts: &'a ExecuteOptions,
    pub(super) seeds: &'a Seeds,
    /// The main plans' object-perception setting.
    pub(super) op: bool,
    /// The main plan's Table 1 rows per request type.
    pub(super) main_rows: &'a [(RequestType, TableRow)],
}

/// The feature groups a plan with object perception `op` reads, as the report names them.
pub(super) fn features_label(op: bool) -> &'static str {
    if op {
        "proprioception + object perception"
    } else {
        "proprioception only"
    }
}

/// Beyond the paper: the feature-group ablation. D_M and the main plan's demos are recorded
/// again with the other feature layout (same seeds, so the same worlds), Ours (main) is learned
/// from them (its own Action Model and Detect Model), and its detectors judge the Table 1
/// executions (same controllers, same execution seeds). Returns the main rows and the
/// ablation rows, per request type; a plan that cannot be learned leaves a note.
pub(super) fn ablation(cx: &mut Ctx<'_>, a: AblationRuns<'_>) -> Result<Vec<AblationRow>> {
    let cfg = cx.cfg;
    let main_n = cfg.main_demos;
    let other = !a.op;
    let tag = if other { "objects" } else { "proprio" };
    let label = features_label(other);
    let t0 = StageStart::now();
    let ecfg = cx.episode_cfg(other);
    let data = cx.out.join("data");
    let random_dir = data.join(format!("random-{tag}"));
    let demos_dir = data.join(format!("demos-{tag}"));
    cx.say(&format!(
        "[ablation data] {} random executions and {main_n} demos with {label} ...",
        cfg.random_episodes
    ));
    let rkey = serde_json::json!({"episodes": cfg.random_episodes, "seed": a.seeds.random,
        "scenario": a.dm.0, "task": cfg.assets.task, "object_perception": other,
        "redo_failed": cfg.demo_redos, "code": code_version(), "assets": cx.assets});
    cache::keyed_dir(&random_dir, &rkey)?;
    let ccfg = CollectConfig {
        episodes: cfg.random_episodes,
        seed: a.seeds.random,
        jobs: cfg.jobs,
        episode: ecfg.clone(),
        scenario_file: Some(a.dm.0.clone()),
        task_file: Some(cfg.assets.task.clone()),
        ..CollectConfig::default()
    };
    let rep = collect(&cx.robot, &a.dm.1, a.task, &random_dir, &ccfg, &|_, _| {})
        .map_err(stage(format!("ablation: collect D_M with {label}")))?;
    // Two demos more than the plan's count: a demo still failed after every redo does not
    // count towards the successful demos the plan learns from.
    let n_demos = main_n + 2;
    let dkey = serde_json::json!({"count": n_demos, "seed": a.seeds.demos,
        "scenario": cfg.assets.ser, "task": cfg.assets.task, "object_perception": other,
        "redo_failed": cfg.demo_redos, "code": code_version(), "assets": cx.assets});
    cache::keyed_dir(&demos_dir, &dkey)?;
    let dcfg = DemoConfig {
        count: n_demos as u64,
        seed: a.seeds.demos,
        jobs: cfg.jobs,
        episode: ecfg.clone(),
        scenario_file: Some(cfg.assets.ser.clone()),
        task_file: Some(cfg.assets.task.clone()),
        redo_failed: cfg.demo_redos,
        drop_failed_attempts: false,
        grip_force: None,
    };
    let d = record_demos(&cx.robot, &a.ser.1, a.task, &demos_dir, &dcfg, &|_, _| {})
        .map_err(stage(format!("ablation: record demos with {label}")))?;
    cx.done(
        "ablation data",
        t0,
        rep.written == 0 && d.written == 0,
        &format!(
            "{} random executions, {} demos ({} successful), {label}",
            rep.episodes, d.episodes, d.successful_demos
        ),
    );
    let Some(plan) = learn_plan(
        cx,
        &random_dir,
        &demos_dir,
        a.task,
        PlanSpec::of(
            main_n,
            format!("ours-{main_n}-{tag}"),
            format!("learn Ours ({main_n}) {label}"),
        ),
    )?
    else {
        return Ok(Vec::new());
    };
    if plan.manifest().object_perception != other {
        return Err(ExperimentError::Stage {
            stage: "ablation".into(),
            message: format!(
                "the plan learned from {} reads object perception {}, expected {other}",
                demos_dir.display(),
                plan.manifest().object_perception
            ),
        });
    }
    let mut rows = Vec::new();
    for (req, scen, seed) in [
        (RequestType::SeR, a.ser, a.seeds.ser),
        (RequestType::VeR, a.ver, a.seeds.ver),
    ] {
        let Some((_, main_row)) = a.main_rows.iter().find(|(r, _)| *r == req) else {
            continue;
        };
        // Live: no other row runs this feature layout's world.
        let r = cx.row_with(
            &format!(
                "ablation-ours-{main_n}-{tag}-{}",
                req.label().to_lowercase()
            ),
            scen,
            a.task,
            a.controllers,
            plan.detectors(),
            a.base_opts.clone().seed(seed).episode(ecfg.clone()),
            &format!("Ablation Ours ({main_n}) {label} {req}"),
            false,
            false,
        )?;
        rows.push(AblationRow {
            features: features_label(a.op).into(),
            request: req,
            demos: main_n as u32,
            row: main_row.clone(),
        });
        rows.push(AblationRow {
            features: label.into(),
            request: req,
            demos: main_n as u32,
            row: r.row,
        });
    }
    Ok(rows)
}
