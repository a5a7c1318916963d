//! Recording demos: the demo settings, the seeds of each attempt, and the session that turns
//! teleoperated episodes into a dataset.

use super::*;

/// The time limit of one teleoperated action (s): people are slower than scripts.
pub const DEMO_ACTION_TIMEOUT: f64 = 150.0;

/// Settings of `planguard demo` (use `Default` and struct update syntax).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoConfig {
    /// Number of demos (indices `0..count`).
    pub count: u64,
    /// Base seed: demo `i` uses `episode_seed(seed, i)` for its scene and its operator.
    pub seed: u64,
    /// World and supervisor settings (the skill timeout is raised to [`DEMO_ACTION_TIMEOUT`]).
    pub episode: EpisodeConfig,
    /// Worker threads (0 = all cores).
    pub jobs: usize,
    /// Scenario file, recorded in each demo's `extra`.
    pub scenario_file: Option<PathBuf>,
    /// Task file, recorded in each demo's `extra`.
    pub task_file: Option<PathBuf>,
    /// How many times the operator redoes a failed demo (0: every demo is kept as it came out,
    /// the default). A person recording demonstrations watches the robot and does a failed one
    /// again; attempt `k > 0` of demo `i` draws its physics and its operator from
    /// `derive_seed(episode_seed(seed, i), "redo-k")`, so demo `i` still depends only on
    /// `(seed, i, redo_failed)`. Every attempt is kept (unless `drop_failed_attempts`): the
    /// failed ones are data too, labelled *failure* with the action that failed (the paper's
    /// demos are "labeled as either success or failure"), and the attempt that ended the demo
    /// follows them. With redos and failed attempts kept, attempt `k` of demo `i` is episode
    /// `i * (redo_failed + 1) + k` ([`demo_episode_index`]); otherwise demo `i` is episode `i`.
    pub redo_failed: u32,
    /// Keep only the attempt that ended each demo (the behaviour before failed attempts were
    /// kept; an ablation).
    pub drop_failed_attempts: bool,
    /// The range the operators' grip force is drawn from (N, lower and upper bound, within
    /// the fingers' 60 N); `None` is [`DEFAULT_GRIP_RANGE`]. The learned controllers grip as
    /// the demos did, so this is how a plan is taught a firmer grip (see [`FIRM_GRIP_RANGE`]).
    pub grip_force: Option<[f64; 2]>,
}

impl Default for DemoConfig {
    fn default() -> Self {
        DemoConfig {
            count: 10,
            seed: 0,
            episode: EpisodeConfig::default(),
            jobs: 0,
            scenario_file: None,
            task_file: None,
            redo_failed: 0,
            drop_failed_attempts: false,
            grip_force: None,
        }
    }
}

pub use planguard_data::demo_episode_index;

/// The seed of attempt `attempt` of the demo whose first attempt has seed `seed`
/// ([`DemoConfig::redo_failed`]).
pub fn demo_attempt_seed(seed: u64, attempt: u32) -> u64 {
    if attempt == 0 {
        seed
    } else {
        derive_seed(seed, &format!("redo-{attempt}"))
    }
}

/// The episode configuration of a demo.
pub fn demo_episode_config(base: &EpisodeConfig) -> EpisodeConfig {
    let mut e = base.clone();
    e.record_steps = true;
    e.perturb_scale = 0.0;
    e.stop_on_failure = false;
    e.skills.timeout = e.skills.timeout.max(DEMO_ACTION_TIMEOUT);
    e
}

/// The grip range of a recording: `grip` checked (finite, `0 < lower <= upper <= 60` N, the
/// fingers' limit), or [`DEFAULT_GRIP_RANGE`].
fn check_grip_range(grip: Option<[f64; 2]>) -> Result<[f64; 2]> {
    let Some([lo, hi]) = grip else {
        return Ok(DEFAULT_GRIP_RANGE);
    };
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= MAX_GRIP_FORCE) {
        return Err(CollectError::InvalidArgument {
            what: "--grip-force".into(),
            problem: format!(
                "must be two forces LOW,HIGH in newtons with 0 < LOW <= HIGH <= \
                 {MAX_GRIP_FORCE} (the fingers' limit), got {lo},{hi}"
            ),
        });
    }
    Ok([lo, hi])
}

/// Records `cfg.count` scripted-teleoperator demos into the demo dataset at `out` (created or
/// resumed). Visible labels are unlabelled, truth labels come from the runner's action index,
/// and each demo carries the supervisor's verdict as the user's. A failed demo is redone up to
/// [`DemoConfig::redo_failed`] times, and each failed attempt is kept before the attempt that
/// ended the demo (labelled *failure*, with `failed_action` in its `extra`); one still failed
/// after the last redo is kept as a failure.
pub fn record_demos(
    model: &RobotModel,
    scenario: &Scenario,
    task: &Task,
    out: &Path,
    cfg: &DemoConfig,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<CollectReport> {
    check_count("--count", cfg.count)?;
    let grip = check_grip_range(cfg.grip_force)?;
    task.validate(scenario)?;
    let ecfg = demo_episode_config(&cfg.episode);
    let layout = FeatureLayout::new(ecfg.world.object_perception);
    let info = dataset_info(&layout, ecfg.world.control_hz, true);
    let writer = DatasetWriter::open_or_create(out, info.clone())?;
    let keep_failed = cfg.redo_failed > 0 && !cfg.drop_failed_attempts;
    check_same_collection(
        out,
        &writer,
        &task.name,
        &scenario.name,
        &[
            ("collector", serde_json::json!("scripted_teleoperator")),
            ("base_seed", serde_json::json!(cfg.seed)),
            // Absent (null) in demos recorded without redos, as before this setting existed.
            (
                "redo_failed",
                if cfg.redo_failed > 0 {
                    serde_json::json!(cfg.redo_failed)
                } else {
                    serde_json::Value::Null
                },
            ),
            // Absent (null) at the default grip, as before this setting existed.
            (
                "grip_force",
                cfg.grip_force
                    .map_or(serde_json::Value::Null, |g| serde_json::json!(g)),
            ),
            (
                "failed_attempts_kept",
                if cfg.redo_failed > 0 {
                    serde_json::json!(keep_failed)
                } else {
                    serde_json::Value::Null
                },
            ),
        ],
    )?;
    let index_of = |i: u64, k: u32| {
        if keep_failed {
            demo_episode_index(i, k, cfg.redo_failed)
        } else {
            i
        }
    };
    // A demo is done when the attempt that ended it is written: a successful one, or the last.
    let ended = |i: u64| {
        if !keep_failed {
            return writer.contains(i);
        }
        (0..=cfg.redo_failed).any(|k| {
            writer.episode_meta(index_of(i, k)).is_some_and(|m| {
                m.verdict == Some(planguard_data::DemoVerdict::Success) || k == cfg.redo_failed
            })
        })
    };
    let todo: Vec<u64> = (0..cfg.count).filter(|&i| !ended(i)).collect();
    let total = todo.len() as u64;
    let (sim, not_written) =
        run_parallel(&writer, &todo, cfg.jobs, &|n| progress(n, total), &|i| {
            let first = episode_seed(cfg.seed, i as usize);
            let mut made_all = Vec::new();
            for attempt in 0..=cfg.redo_failed {
                let seed = demo_attempt_seed(first, attempt);
                let mut f =
                    TeleopFactory::with_grip(model.clone(), seed, ecfg.world.control_dt(), grip);
                let style = serde_json::to_value(f.style()).unwrap_or_default();
                let rec = run_episode(model, scenario, task, seed, &ecfg, &mut f, None)?;
                let failed = rec.any_failure() || rec.actions.len() < task.actions.len();
                let last = !failed || attempt >= cfg.redo_failed;
                let index = index_of(i, attempt);
                if (last || keep_failed) && !writer.contains(index) {
                    made_all.push(made(&rec, index, || {
                        demo_episode(&rec, task, &info, cfg, scenario, i, index, attempt, style)
                    })?);
                }
                if last {
                    break;
                }
            }
            Ok(made_all)
        })?;
    writer.finish()?;
    report(out, total, cfg.count - total, sim, not_written)
}

/// The episode of one attempt of demo `demo` (see [`record_demos`]).
#[allow(clippy::too_many_arguments)]
fn demo_episode(
    rec: &planguard_sim::EpisodeRecord,
    task: &Task,
    info: &planguard_data::DatasetInfo,
    cfg: &DemoConfig,
    scenario: &Scenario,
    demo: u64,
    index: u64,
    attempt: u32,
    style: serde_json::Value,
) -> Result<planguard_data::Episode> {
    let mut extra = serde_json::Map::new();
    extra.insert(
        "collector".into(),
        serde_json::json!("scripted_teleoperator"),
    );
    extra.insert("base_seed".into(), serde_json::json!(cfg.seed));
    extra.insert("teleop_style".into(), style);
    extra.insert("verdict_source".into(), serde_json::json!("supervisor"));
    if let Some(g) = cfg.grip_force {
        extra.insert("grip_force".into(), serde_json::json!(g));
    }
    if cfg.redo_failed > 0 {
        extra.insert("redo_failed".into(), serde_json::json!(cfg.redo_failed));
        extra.insert("redo_attempt".into(), serde_json::json!(attempt));
        extra.insert("demo".into(), serde_json::json!(demo));
        extra.insert(
            "failed_attempts_kept".into(),
            serde_json::json!(!cfg.drop_failed_attempts),
        );
    }
    // What a person watching would say failed: the first action that did not work.
    if let Some(a) = rec.actions.iter().find(|a| !a.success) {
        extra.insert("failed_action".into(), serde_json::json!(a.name));
    }
    file_extra(&mut extra, &cfg.scenario_file, &cfg.task_file);
    record_to_episode(
        rec,
        task,
        info,
        RecordSource {
            episode_index: index,
            kind: EpisodeKind::Demo,
            scenario: scenario.name.clone(),
            extra,
        },
    )
}
