//! The reproduction's inputs: the scenes and tasks it reads, its cache key, and its data (D_M
//! and the demonstrations).

use std::path::PathBuf;

use planguard_sim::{Scenario, Task};

use super::{
    assets_fingerprint, collect_dm, load_scenario, record_demo_set, Ctx, Seeds, StageStart,
};
use crate::cache::code_version;
use crate::config::ReproduceConfig;
use crate::error::{stage, Result};

/// The scenes and tasks every step reads, loaded once.
pub(super) struct Inputs {
    /// The paper's SeR world.
    pub ser: (PathBuf, Scenario),
    /// The paper's VeR world.
    pub ver: (PathBuf, Scenario),
    /// Where D_M is collected: the random world, or SeR.
    pub dm_world: (PathBuf, Scenario),
    /// Scenes no option was chosen on.
    pub heldout: Vec<(PathBuf, Scenario)>,
    /// The paper's 4-step pick-and-place task.
    pub task: Task,
    /// Table 3's 8-step task.
    pub task8: Task,
}

impl Inputs {
    /// Loads the scenario and task files `cfg.assets` names.
    pub fn load(cfg: &ReproduceConfig) -> Result<Inputs> {
        let ser = load_scenario(&cfg.assets.ser)?;
        let ver = load_scenario(&cfg.assets.ver)?;
        let dm_world = if cfg.dm_random_world {
            load_scenario(&cfg.assets.random)?
        } else {
            ser.clone()
        };
        let heldout: Vec<(PathBuf, Scenario)> = cfg
            .assets
            .heldout
            .iter()
            .map(|p| load_scenario(p))
            .collect::<Result<_>>()?;
        let task = Task::load_for(&cfg.assets.task, &ser.1)
            .map_err(stage(format!("loading task {}", cfg.assets.task.display())))?;
        let task8 = Task::load_for(&cfg.assets.task8, &ser.1).map_err(stage(format!(
            "loading task {}",
            cfg.assets.task8.display()
        )))?;
        // Every cache key holds the settings and the code version (crate version and pipeline
        Ok(Inputs {
            ser,
            ver,
            dm_world,
            heldout,
            task,
            task8,
        })
    }
}

/// The key every cache entry of the run holds (settings, code version, the asset files'
/// fingerprint and the controllers' defaults), and that fingerprint.
pub(super) fn upstream_key(cfg: &ReproduceConfig) -> Result<(serde_json::Value, String)> {
    // revision), so folders made by other settings or older code are recomputed. The learned
    // controllers' settings are the library's defaults: they are in the key of everything
    // learned or executed (not of D_M and the demos, which the scripted skills make), so a
    // change to a default relearns the plans and reruns the rows without a revision bump.
    let assets = assets_fingerprint(cfg)?;
    let key = serde_json::json!({
        "settings": serde_json::to_value(cfg).map_err(stage("settings key"))?,
        "code": code_version(),
        "assets": assets,
        "controllers": planguard_controllers::ControllersConfig::default(),
    });
    Ok((key, assets))
}

/// The datasets the plans and the baselines learn from.
pub(super) struct DataDirs {
    /// D_M.
    pub random: PathBuf,
    /// The plans' demo pool (and the held-out demos).
    pub demos: PathBuf,
    /// The baselines' demos.
    pub baseline: PathBuf,
    /// How many demos the plans' pool holds (with the held-out ones).
    pub plan_demos: usize,
}

/// Steps 1 and 2: collects (or reuses) D_M and records (or reuses) the demonstrations.
pub(super) fn collect_data(cx: &mut Ctx<'_>, inputs: &Inputs, seeds: &Seeds) -> Result<DataDirs> {
    let cfg = cx.cfg;
    let out = cx.out.clone();
    let Inputs {
        ser,
        dm_world,
        task,
        ..
    } = inputs;
    // 1. D_M.
    let t0 = StageStart::now();
    let random_dir = out.join("data").join("random");
    collect_dm(
        cx,
        &random_dir,
        dm_world,
        task,
        seeds.random,
        "collect D_M",
        t0,
    )?;

    // 2. Demonstrations: the plans' pool (+ held out) and the baselines' set (same seed, so
    // its first demos are the same demos).
    let t0 = StageStart::now();
    let n_plan = cfg.plan_demo_pool() + cfg.heldout_demos;
    // A demo still failed after every redo does not count towards "baseline (N)"'s N
    // successful demos: a tenth more demos, and two, make up for them (measured: 2 of 100
    // failed all 4 attempts at seed 10).
    let n_base = cfg
        .baseline_demos
        .iter()
        .copied()
        .max()
        .map_or(0, |n| n + n / 10 + 2);
    let demos_dir = out.join("data").join("demos");
    let base_dir = out.join("data").join("demos-baseline");
    let mut written = 0;
    let mut demo_summary = Vec::new();
    for (dir, count) in [(&demos_dir, n_plan), (&base_dir, n_base)] {
        if count == 0 {
            continue;
        }
        let r = record_demo_set(cx, ser, task, dir, count, seeds.demos, None)?;
        written += r.written;
        demo_summary.push(format!(
            "{}: {} episodes ({} successful demos, {} failed attempts)",
            dir.file_name().unwrap_or_default().to_string_lossy(),
            r.episodes,
            r.successful_demos,
            r.episodes - r.successful_demos
        ));
    }
    cx.done("record demos", t0, written == 0, &demo_summary.join("; "));

    Ok(DataDirs {
        random: random_dir,
        demos: demos_dir,
        baseline: base_dir,
        plan_demos: n_plan,
    })
}
