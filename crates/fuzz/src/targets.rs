//! The fuzz targets: one per kind of input file, each with its seed inputs and a run that
//! parses a mutated input and uses it a little.

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use candle_core::DType;
use planguard_data::{
    import_csv, read_csv, read_episode_file, validate, CsvImport, Dataset, DatasetInfo,
    DatasetWriter, EpisodeBuilder, EpisodeKind, EpisodeMeta,
};
use planguard_dmp::{Dmp, DmpConfig, RolloutSpec, Trajectory};
use planguard_nn::{
    init_params, load_detector, DetectModel, DetectModelConfig, Detector, Normalizer,
};
use planguard_plan::Controllers;
use planguard_plan::{FailureAwarePlan, PlanProvenance, PLAN_FILE};
use planguard_sim::{
    ActionKind, FeatureLayout, KinematicChain, RobotModel, Scenario, SkillParams, Task,
};

use crate::assets;

/// One kind of input.
pub struct Target {
    /// Its name (`scenario`, `urdf`, ...).
    pub name: &'static str,
    /// What it is, for the report.
    pub about: &'static str,
    /// Valid inputs to start from; may write helper files under the work folder.
    pub seeds: fn(&Path) -> io::Result<Vec<Vec<u8>>>,
    /// Parses (and uses) one input; `true` if it was accepted. Must never panic.
    pub run: fn(&[u8], &Path) -> bool,
}

/// Every target.
pub const TARGETS: &[Target] = &[
    Target {
        name: "scenario",
        about: "scenario TOML (Scenario::from_toml_str, then a draw)",
        seeds: scenario_seeds,
        run: run_scenario,
    },
    Target {
        name: "task",
        about: "task TOML (Task::from_toml_str, then checked against SeR)",
        seeds: task_seeds,
        run: run_task,
    },
    Target {
        name: "urdf",
        about: "robot description (RobotModel::from_urdf_str, then forward kinematics)",
        seeds: urdf_seeds,
        run: run_urdf,
    },
    Target {
        name: "urdf_chain",
        about: "any robot's chain (KinematicChain::from_urdf_str on a Panda to its mimic finger, then forward kinematics)",
        seeds: urdf_chain_seeds,
        run: run_urdf_chain,
    },
    Target {
        name: "dmp_model",
        about: "DMP model JSON (Dmp::from_json_str, then a 1 s rollout)",
        seeds: dmp_seeds,
        run: run_dmp,
    },
    Target {
        name: "trajectory_csv",
        about: "DMP trajectory CSV (Trajectory::parse_csv)",
        seeds: trajectory_seeds,
        run: run_trajectory,
    },
    Target {
        name: "dataset_info",
        about: "dataset meta/info.json (Dataset::open, validate)",
        seeds: info_seeds,
        run: run_info,
    },
    Target {
        name: "episodes_table",
        about: "dataset meta/episodes.parquet (Dataset::open, read every episode, validate)",
        seeds: table_seeds,
        run: run_table,
    },
    Target {
        name: "episode_file",
        about: "an episode's data Parquet file (read_episode_file without a checksum, validate)",
        seeds: episode_seeds,
        run: run_episode,
    },
    Target {
        name: "csv_import",
        about: "CSV logs (import_csv into a new dataset)",
        seeds: csv_seeds,
        run: run_csv,
    },
    Target {
        name: "plan_json",
        about: "a plan bundle's plan.json without its own checksum (FailureAwarePlan::load)",
        seeds: plan_seeds,
        run: run_plan,
    },
    Target {
        name: "controllers",
        about:
            "learned controllers JSON (LearnedControllers::from_json_str, checked against the task)",
        seeds: controllers_seeds,
        run: run_controllers,
    },
    Target {
        name: "action_model_config",
        about: "an Action Model folder's config.json (load_action_model, then labelling steps)",
        seeds: action_seeds,
        run: run_action,
    },
    Target {
        name: "detector_config",
        about: "a detector folder's config.json (load_detector)",
        seeds: detector_config_seeds,
        run: run_detector_config,
    },
    Target {
        name: "detector_weights",
        about: "a detector folder's weights.safetensors (load_detector)",
        seeds: detector_weights_seeds,
        run: run_detector_weights,
    },
];

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn read_all(dir: &Path) -> io::Result<Vec<Vec<u8>>> {
    let mut v = Vec::new();
    let mut names: Vec<PathBuf> = std::fs::read_dir(dir)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    names.sort();
    for p in names {
        v.push(std::fs::read(p)?);
    }
    Ok(v)
}

fn ser() -> &'static Scenario {
    static SER: OnceLock<Scenario> = OnceLock::new();
    SER.get_or_init(|| Scenario::load(assets().join("scenarios/ser.toml")).expect("SeR loads"))
}

fn scenario_seeds(_: &Path) -> io::Result<Vec<Vec<u8>>> {
    let mut v = read_all(&assets().join("scenarios"))?;
    v.extend(read_all(&assets().join("scenarios/heldout"))?);
    Ok(v)
}

fn run_scenario(b: &[u8], _: &Path) -> bool {
    match Scenario::from_toml_str(&text(b), Path::new("fuzz.toml")) {
        Ok(s) => {
            let d = s.draw(1);
            let _ = d.validate();
            true
        }
        Err(_) => false,
    }
}

fn task_seeds(_: &Path) -> io::Result<Vec<Vec<u8>>> {
    read_all(&assets().join("tasks"))
}

fn run_task(b: &[u8], _: &Path) -> bool {
    match Task::from_toml_str(&text(b), Path::new("fuzz.toml")) {
        Ok(t) => t.validate(ser()).is_ok(),
        Err(_) => false,
    }
}

fn urdf_seeds(_: &Path) -> io::Result<Vec<Vec<u8>>> {
    Ok(vec![std::fs::read(assets().join("robots/fetch.urdf"))?])
}

fn run_urdf(b: &[u8], _: &Path) -> bool {
    match RobotModel::from_urdf_str(&text(b), Path::new("fuzz.urdf")) {
        Ok(m) => {
            let _ = m.fk(0.3, &[0.1; 7]);
            true
        }
        Err(_) => false,
    }
}

fn urdf_chain_seeds(_: &Path) -> io::Result<Vec<Vec<u8>>> {
    Ok(vec![std::fs::read(
        assets().join("robots/third_party/franka_panda/panda.urdf"),
    )?])
}

fn run_urdf_chain(b: &[u8], _: &Path) -> bool {
    match KinematicChain::from_urdf_str(&text(b), Path::new("fuzz.urdf"), None, "panda_rightfinger")
    {
        Ok(c) => {
            let q = vec![0.1; c.inputs.len()];
            let _ = c.fk(&q);
            let _ = c.limit_warnings(&q);
            true
        }
        Err(_) => false,
    }
}

fn demo_trajectory() -> Trajectory {
    let times: Vec<f64> = (0..50).map(|i| i as f64 * 0.02).collect();
    let samples = times
        .iter()
        .map(|t| vec![t.sin(), (2.0 * t).cos(), 0.5 * t])
        .collect();
    Trajectory::new(vec!["x".into(), "y".into(), "yaw".into()], times, samples)
        .expect("a valid trajectory")
}

fn dmp_seeds(_: &Path) -> io::Result<Vec<Vec<u8>>> {
    let d = Dmp::fit(&DmpConfig::default(), &[demo_trajectory()]).map_err(io::Error::other)?;
    Ok(vec![d.to_json_string().into_bytes()])
}

fn run_dmp(b: &[u8], _: &Path) -> bool {
    match Dmp::from_json_str(&text(b), Path::new("fuzz.json")) {
        Ok(d) => {
            let spec = RolloutSpec {
                duration: Some(1.0),
                ..RolloutSpec::new()
            };
            let _ = d.rollout(&spec);
            true
        }
        Err(_) => false,
    }
}

fn trajectory_seeds(_: &Path) -> io::Result<Vec<Vec<u8>>> {
    let t = demo_trajectory();
    let mut s = String::from("t,x,y,yaw\n");
    for (i, time) in t.times().iter().enumerate() {
        let r = &t.samples()[i];
        s.push_str(&format!("{time},{},{},{}\n", r[0], r[1], r[2]));
    }
    Ok(vec![s.into_bytes()])
}

fn run_trajectory(b: &[u8], _: &Path) -> bool {
    Trajectory::parse_csv(&text(b), Path::new("fuzz.csv")).is_ok()
}

/// A two-episode dataset at `dir` (made once per work folder).
fn seed_dataset(dir: &Path) -> io::Result<()> {
    if dir.join("meta/info.json").is_file() {
        return Ok(());
    }
    let info = DatasetInfo::new(
        "fetch",
        10.0,
        vec!["x".into(), "y".into(), "grip".into()],
        vec!["v".into()],
    );
    let w = DatasetWriter::open_or_create(dir, info).map_err(io::Error::other)?;
    for index in 0..2u64 {
        let mut b = EpisodeBuilder::new(3, 1);
        for t in 0..12 {
            let x = t as f32 * 0.1 + index as f32;
            b.push(&[x, -x, 0.5], &[0.2], t / 3)
                .map_err(io::Error::other)?;
        }
        let meta = EpisodeMeta {
            episode_index: index,
            task: "pick_place".into(),
            scenario: "ser".into(),
            seed: index,
            kind: EpisodeKind::Random,
            ..Default::default()
        };
        w.write_episode(&b.finish(meta, 10.0))
            .map_err(io::Error::other)?;
    }
    w.finish().map_err(io::Error::other)?;
    Ok(())
}

/// Copies the seed dataset to `work/run` (fresh), replacing `rel` with `bytes`.
fn dataset_with(work: &Path, rel: &str, bytes: &[u8]) -> PathBuf {
    let seed = work.join("seed");
    let run = work.join("run");
    let _ = std::fs::remove_dir_all(&run);
    for f in [
        "meta/info.json",
        "meta/episodes.parquet",
        "data/chunk-000/episode_000000.parquet",
        "data/chunk-000/episode_000001.parquet",
    ] {
        let to = run.join(f);
        let _ = std::fs::create_dir_all(to.parent().expect("a parent"));
        let _ = std::fs::copy(seed.join(f), &to);
    }
    let _ = std::fs::write(run.join(rel), bytes);
    run
}

fn use_dataset(dir: &Path) -> bool {
    let _ = validate(dir);
    match Dataset::open(dir) {
        Ok(ds) => {
            let all = ds.read_all().is_ok();
            let _ = ds.summary();
            all
        }
        Err(_) => false,
    }
}

fn info_seeds(work: &Path) -> io::Result<Vec<Vec<u8>>> {
    seed_dataset(&work.join("seed"))?;
    Ok(vec![std::fs::read(work.join("seed/meta/info.json"))?])
}

fn run_info(b: &[u8], work: &Path) -> bool {
    use_dataset(&dataset_with(work, "meta/info.json", b))
}

fn table_seeds(work: &Path) -> io::Result<Vec<Vec<u8>>> {
    seed_dataset(&work.join("seed"))?;
    Ok(vec![std::fs::read(
        work.join("seed/meta/episodes.parquet"),
    )?])
}

fn run_table(b: &[u8], work: &Path) -> bool {
    use_dataset(&dataset_with(work, "meta/episodes.parquet", b))
}

fn episode_seeds(work: &Path) -> io::Result<Vec<Vec<u8>>> {
    seed_dataset(&work.join("seed"))?;
    Ok(vec![std::fs::read(
        work.join("seed/data/chunk-000/episode_000001.parquet"),
    )?])
}

fn run_episode(b: &[u8], work: &Path) -> bool {
    let rel = "data/chunk-000/episode_000001.parquet";
    let dir = dataset_with(work, rel, b);
    let Ok(info) = DatasetInfo::read(&dir) else {
        return false;
    };
    // Decoded without the recorded checksum (as a file another tool wrote), then validated
    // (which refuses it by its checksum first).
    let ok = read_episode_file(&dir.join(rel), &info, Some(1)).is_ok();
    let _ = validate(&dir);
    ok
}

fn csv_seeds(_: &Path) -> io::Result<Vec<Vec<u8>>> {
    let mut s = String::from("episode,timestamp,x,y,action\n");
    for e in 0..2 {
        for t in 0..8 {
            s.push_str(&format!(
                "{e},{},{},{},{}\n",
                t as f64 * 0.1,
                t as f64 * 0.5,
                -(t as f64),
                ["move", "pick", "transport", "place"][t / 2]
            ));
        }
    }
    Ok(vec![s.into_bytes()])
}

/// Reads every input ([`read_csv`]: parse, build and check, in memory) and imports one
/// accepted input in [`CSV_WRITE_EVERY`] into a new dataset too, so the writer is fuzzed as well
/// without a dataset per input (which bound the million-input run at about 2 ms per input).
fn run_csv(b: &[u8], work: &Path) -> bool {
    let file = work.join("in.csv");
    if std::fs::write(&file, b).is_err() {
        return false;
    }
    let mut opts = CsvImport::new(vec!["x".into(), "y".into()]);
    opts.label_column = Some("action".into());
    opts.kind = EpisodeKind::Random;
    let files = [file];
    let Ok(episodes) = read_csv(&files, &opts) else {
        return false;
    };
    if !crate::fnv(b).is_multiple_of(CSV_WRITE_EVERY) {
        return true;
    }
    let out = work.join("csv-out");
    let _ = std::fs::remove_dir_all(&out);
    let report = import_csv(&files, &opts, &out).expect("read_csv accepted this input");
    assert_eq!(
        report.episodes.len(),
        episodes.len(),
        "import_csv and read_csv disagree"
    );
    true
}

/// One accepted CSV input in this many (chosen by the input's hash, so a seed reproduces it)
/// is also written as a dataset.
const CSV_WRITE_EVERY: u64 = 32;

fn tiny_detector(kind: ActionKind, dim: usize, seed: u64) -> io::Result<Detector> {
    let cfg = DetectModelConfig {
        input_dim: dim,
        window_len: 6,
        d_model: 8,
        heads: 2,
        layers: 1,
        ff_dim: 16,
        num_classes: 2,
    };
    let m = DetectModel::new(cfg, DType::F32).map_err(io::Error::other)?;
    let p = init_params(&m.specs(), DType::F32, &mut planguard_nn::Rng::new(seed))
        .map_err(io::Error::other)?;
    Detector::new(kind.label(), m, p, Normalizer::identity(dim), 0.5).map_err(io::Error::other)
}

/// A small plan bundle at `work/plan` (once per work folder).
fn seed_plan(work: &Path) -> io::Result<PathBuf> {
    let dir = work.join("plan");
    if dir.join(PLAN_FILE).is_file() {
        return Ok(dir);
    }
    let dim = FeatureLayout::new(false).len();
    let task =
        Task::load_for(assets().join("tasks/pick_place.toml"), ser()).map_err(io::Error::other)?;
    let mut dets = BTreeMap::new();
    for (i, k) in ActionKind::ALL.into_iter().enumerate() {
        dets.insert(k, tiny_detector(k, dim, i as u64)?);
    }
    let plan = FailureAwarePlan::new(
        task,
        dets,
        Controllers::Scripted(SkillParams::default()),
        false,
        PlanProvenance {
            tool_version: "fuzz".into(),
            ..Default::default()
        },
    )
    .map_err(io::Error::other)?;
    plan.save(&dir).map_err(io::Error::other)?;
    Ok(dir)
}

fn plan_seeds(work: &Path) -> io::Result<Vec<Vec<u8>>> {
    let dir = seed_plan(work)?;
    // Without the manifest's own checksum (as older bundles), so mutations reach the checks
    // behind it instead of all stopping at it.
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join(PLAN_FILE))?).map_err(io::Error::other)?;
    if let Some(o) = v.as_object_mut() {
        o.remove("checksum");
    }
    Ok(vec![
        serde_json::to_vec_pretty(&v).map_err(io::Error::other)?
    ])
}

fn run_plan(b: &[u8], work: &Path) -> bool {
    let dir = work.join("plan");
    if std::fs::write(dir.join(PLAN_FILE), b).is_err() {
        return false;
    }
    FailureAwarePlan::load(&dir).is_ok()
}

/// A detector folder at `work/detector` (once per work folder).
fn seed_detector(work: &Path) -> io::Result<PathBuf> {
    let dir = work.join("detector");
    if !dir.join("config.json").is_file() {
        let d = tiny_detector(ActionKind::Pick, 5, 3)?;
        planguard_nn::save_detector(&d, &dir).map_err(io::Error::other)?;
        std::fs::copy(dir.join("config.json"), work.join("detector-config.json"))?;
        std::fs::copy(
            dir.join("weights.safetensors"),
            work.join("detector-weights.safetensors"),
        )?;
    }
    Ok(dir)
}

fn detector_config_seeds(work: &Path) -> io::Result<Vec<Vec<u8>>> {
    let dir = seed_detector(work)?;
    Ok(vec![std::fs::read(dir.join("config.json"))?])
}

fn run_detector_config(b: &[u8], work: &Path) -> bool {
    let dir = work.join("detector");
    let _ = std::fs::copy(
        work.join("detector-weights.safetensors"),
        dir.join("weights.safetensors"),
    );
    std::fs::write(dir.join("config.json"), b).is_ok() && use_detector(&dir)
}

fn detector_weights_seeds(work: &Path) -> io::Result<Vec<Vec<u8>>> {
    let dir = seed_detector(work)?;
    Ok(vec![std::fs::read(dir.join("weights.safetensors"))?])
}

fn run_detector_weights(b: &[u8], work: &Path) -> bool {
    let dir = work.join("detector");
    let _ = std::fs::copy(work.join("detector-config.json"), dir.join("config.json"));
    std::fs::write(dir.join("weights.safetensors"), b).is_ok() && use_detector(&dir)
}

fn use_detector(dir: &Path) -> bool {
    match load_detector(dir) {
        Ok(d) => {
            let c = &d.model().config;
            // (A window's size is the config's; a config within the weights' shapes is small.)
            if c.input_dim.saturating_mul(c.window_len) > 1 << 20 {
                return true;
            }
            if let Ok(w) = planguard_nn::Window::new(
                vec![0.1; c.input_dim * c.window_len],
                c.window_len,
                c.input_dim,
            ) {
                let _ = d.check(&w);
            }
            true
        }
        Err(_) => false,
    }
}

/// An Action Model folder at `work/action` (once per work folder).
fn seed_action(work: &Path) -> io::Result<PathBuf> {
    let dir = work.join("action");
    if !dir.join("config.json").is_file() {
        let cfg = planguard_nn::ActionModelConfig {
            input_dim: 3,
            hidden: 4,
            num_classes: 4,
            window_len: 6,
            stride: 3,
            inference_stride: 1,
        };
        let model = planguard_nn::ActionModel::new(cfg, DType::F32).map_err(io::Error::other)?;
        let params = init_params(&model.specs(), DType::F32, &mut planguard_nn::Rng::new(5))
            .map_err(io::Error::other)?;
        let m = planguard_nn::TrainedActionModel {
            model,
            params,
            norm: Normalizer::identity(3),
        };
        planguard_nn::save_action_model(&m, &dir).map_err(io::Error::other)?;
        std::fs::copy(
            dir.join("weights.safetensors"),
            work.join("action-weights.safetensors"),
        )?;
    }
    Ok(dir)
}

fn action_seeds(work: &Path) -> io::Result<Vec<Vec<u8>>> {
    let dir = seed_action(work)?;
    Ok(vec![std::fs::read(dir.join("config.json"))?])
}

fn run_action(b: &[u8], work: &Path) -> bool {
    let dir = work.join("action");
    let _ = std::fs::copy(
        work.join("action-weights.safetensors"),
        dir.join("weights.safetensors"),
    );
    if std::fs::write(dir.join("config.json"), b).is_err() {
        return false;
    }
    match planguard_nn::load_action_model(&dir) {
        Ok(m) => {
            let dim = m.model.config.input_dim;
            if let Ok(seq) = planguard_nn::Sequence::new(vec![0.2; dim * 20], dim) {
                let _ = m.label_steps(&seq);
            }
            true
        }
        Err(_) => false,
    }
}

/// Controllers fitted on a few of the scripted skills' successful SeR episodes.
fn controllers_seeds(_: &Path) -> io::Result<Vec<Vec<u8>>> {
    use planguard_controllers::{fragments_from_records, ControllersConfig, LearnedControllers};
    use planguard_sim::{run_episode, EpisodeConfig, ScriptedFactory};
    let model = RobotModel::load(assets().join("robots/fetch.urdf")).map_err(io::Error::other)?;
    let task =
        Task::load_for(assets().join("tasks/pick_place.toml"), ser()).map_err(io::Error::other)?;
    let cfg = EpisodeConfig::default();
    let dt = cfg.world.control_dt();
    let mut records = Vec::new();
    let mut seed = 10_000u64;
    while records.len() < 3 && seed < 10_050 {
        let mut f = ScriptedFactory::new(model.clone(), cfg.skills.clone(), 0.0, seed, dt);
        let r = run_episode(&model, ser(), &task, seed, &cfg, &mut f, None)
            .map_err(io::Error::other)?;
        if !r.any_failure() {
            records.push(r);
        }
        seed += 1;
    }
    let c = LearnedControllers::fit(
        &fragments_from_records(&records, true),
        &model,
        &ControllersConfig::default(),
    )
    .map_err(io::Error::other)?;
    Ok(vec![c.to_json_string().into_bytes()])
}

fn run_controllers(b: &[u8], _: &Path) -> bool {
    use planguard_controllers::LearnedControllers;
    static TASK: OnceLock<Task> = OnceLock::new();
    let task = TASK.get_or_init(|| {
        Task::load_for(assets().join("tasks/pick_place.toml"), ser()).expect("the task loads")
    });
    match LearnedControllers::from_json_str(&text(b), Path::new("fuzz.json")) {
        Ok(c) => c.check_task(task).is_ok(),
        Err(_) => false,
    }
}
