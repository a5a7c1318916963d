//! Integration tests of the random-execution collector (D_M): determinism across thread counts
//! and resume, shards and merge, validation, both outcomes per action, bad input.

use std::path::{Path, PathBuf};

use planguard_collect::{
    collect, dataset_info, label_of, record_to_episode, AfterFailure, CollectConfig, CollectError,
    RecordSource, Shard,
};
use planguard_data::{merge, merge_shards, validate, Dataset, EpisodeKind, UNLABELLED};
use planguard_sim::{
    episode_seed, run_episode, FeatureLayout, RobotModel, Scenario, ScriptedFactory, Task,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-collect-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn setup() -> (RobotModel, Scenario, Task) {
    let r = root();
    let model = RobotModel::load(r.join("assets/robots/fetch.urdf")).unwrap();
    let scenario = Scenario::load(r.join("assets/scenarios/ser.toml")).unwrap();
    let task = Task::load_for(r.join("assets/tasks/pick_place.toml"), &scenario).unwrap();
    (model, scenario, task)
}

/// A one-action task (drive to TableA): short episodes for the mechanism tests.
fn move_task(scenario: &Scenario) -> Task {
    let t = Task::from_toml_str(
        "name = \"move_only\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n",
        Path::new("move_only.toml"),
    )
    .unwrap();
    t.validate(scenario).unwrap();
    t
}

fn data_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let data = dir.join("data/chunk-000");
    let mut names: Vec<_> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    for p in names {
        out.push((
            p.file_name().unwrap().to_string_lossy().into_owned(),
            std::fs::read(&p).unwrap(),
        ));
    }
    out
}

fn cfg(episodes: u64, jobs: usize) -> CollectConfig {
    CollectConfig {
        episodes,
        seed: 11,
        jobs,
        ..Default::default()
    }
}

#[test]
fn same_episodes_whatever_the_thread_count_and_resume() {
    let (model, scenario, _) = setup();
    let task = move_task(&scenario);
    let a = tmp("jobs1");
    let b = tmp("resume");
    let r = collect(&model, &scenario, &task, &a, &cfg(3, 1), &|_, _| {}).unwrap();
    assert_eq!((r.written, r.skipped, r.episodes), (3, 0, 3));
    // Two threads, first 2 episodes, then resumed to 3: only the missing one is simulated.
    let r = collect(&model, &scenario, &task, &b, &cfg(2, 2), &|_, _| {}).unwrap();
    assert_eq!(r.written, 2);
    let r = collect(&model, &scenario, &task, &b, &cfg(3, 2), &|_, _| {}).unwrap();
    assert_eq!((r.written, r.skipped, r.episodes), (1, 2, 3));
    let fa = data_files(&a);
    let fb = data_files(&b);
    assert_eq!(fa.len(), 3);
    for ((na, ba), (nb, bb)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(
            ba == bb,
            "{na} differs between 1 thread and 2 threads + resume"
        );
    }
    let da = Dataset::open(&a).unwrap();
    let db = Dataset::open(&b).unwrap();
    assert_eq!(da.episodes(), db.episodes());
    // Episode i's seed is the batch seed of i, whatever N was.
    for m in da.episodes() {
        assert_eq!(m.seed, episode_seed(11, m.episode_index as usize));
        assert_eq!(m.kind, EpisodeKind::Random);
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn shards_are_disjoint_and_merge_into_the_whole() {
    let (model, scenario, _) = setup();
    let task = move_task(&scenario);
    let whole = tmp("whole");
    collect(&model, &scenario, &task, &whole, &cfg(4, 2), &|_, _| {}).unwrap();
    let mut shards = Vec::new();
    for i in 0..2 {
        let d = tmp(&format!("shard{i}"));
        let c = CollectConfig {
            shard: Shard { index: i, count: 2 },
            ..cfg(4, 1)
        };
        let r = collect(&model, &scenario, &task, &d, &c, &|_, _| {}).unwrap();
        assert_eq!(r.episodes, 2);
        let ds = Dataset::open(&d).unwrap();
        let idx: Vec<u64> = ds.episodes().iter().map(|m| m.episode_index).collect();
        assert_eq!(
            idx,
            vec![i, i + 2],
            "shard {i} holds its interleaved indices"
        );
        shards.push(d);
    }
    let merged = tmp("merged");
    merge(&shards, &merged).unwrap();
    assert!(validate(&merged).is_valid());
    let w = Dataset::open(&whole).unwrap();
    let m = Dataset::open(&merged).unwrap();
    assert_eq!(m.len(), 4);
    // Same set of episodes (by seed), same steps.
    let mut seeds_w: Vec<u64> = w.episodes().iter().map(|e| e.seed).collect();
    let mut seeds_m: Vec<u64> = m.episodes().iter().map(|e| e.seed).collect();
    seeds_w.sort();
    seeds_m.sort();
    assert_eq!(seeds_w, seeds_m);
    for e in m.episodes() {
        let orig = w.episodes().iter().find(|o| o.seed == e.seed).unwrap();
        let a = m.read_episode(e.episode_index).unwrap();
        let b = w.read_episode(orig.episode_index).unwrap();
        assert_eq!(a.states, b.states);
        assert_eq!(a.labels, b.labels);
    }
    for d in shards.iter().chain([&whole, &merged]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// Every file of a dataset folder (relative path, bytes), sorted.
fn all_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().to_string_lossy().into_owned();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

#[test]
fn four_shards_merge_into_the_bytes_of_one_run() {
    // Issue 15, item 6: a large D_M runs as an array job (`collect --shard k/4`), then
    // `data merge --shards`; the result must be the dataset one machine would have written.
    let (model, scenario, _) = setup();
    let task = move_task(&scenario);
    let whole = tmp("whole8");
    collect(&model, &scenario, &task, &whole, &cfg(8, 2), &|_, _| {}).unwrap();
    let shards: Vec<PathBuf> = (0..4)
        .map(|k| {
            let d = tmp(&format!("shard8-{k}"));
            let c = CollectConfig {
                shard: Shard { index: k, count: 4 },
                ..cfg(8, 1)
            };
            collect(&model, &scenario, &task, &d, &c, &|_, _| {}).unwrap();
            d
        })
        .collect();
    let merged = tmp("merged8");
    // Given in any order: the episodes go in index order.
    let shuffled = vec![
        shards[2].clone(),
        shards[0].clone(),
        shards[3].clone(),
        shards[1].clone(),
    ];
    let r = merge_shards(&shuffled, &merged).unwrap();
    assert_eq!((r.episodes, r.missing.len()), (8, 0));
    let (a, b) = (all_files(&whole), all_files(&merged));
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (x, y) in a.iter().zip(&b) {
        assert!(x.1 == y.1, "{} differs from the one-run dataset's", x.0);
    }
    // A shard missing: merged with a gap, and the gap is reported (7, beyond the largest
    // index held, cannot be known to be missing).
    let three = tmp("merged8-three");
    let r = merge_shards(&shards[..3], &three).unwrap();
    assert_eq!(r.missing, vec![3]);
    // The same shard twice, or shards of another collection (another seed), are refused.
    let again = tmp("merged8-again");
    let other = tmp("shard8-other-seed");
    collect(
        &model,
        &scenario,
        &task,
        &other,
        &CollectConfig {
            shard: Shard { index: 1, count: 4 },
            seed: 99,
            ..cfg(8, 1)
        },
        &|_, _| {},
    )
    .unwrap();
    let e = merge_shards(&[shards[1].clone(), whole.clone()], &again)
        .unwrap_err()
        .to_string();
    assert!(e.contains("both hold episode 1"), "{e}");
    let e = merge_shards(&[shards[0].clone(), other.clone()], &again)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("not shards of one collection") && e.contains("base_seed"),
        "{e}"
    );
    assert!(!again.exists(), "a refused merge writes nothing");
    for d in shards.iter().chain([&whole, &merged, &three, &other]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn full_task_collection_validates_and_has_both_outcomes_for_every_action() {
    let (model, scenario, task) = setup();
    let out = tmp("full");
    let r = collect(&model, &scenario, &task, &out, &cfg(12, 2), &|_, _| {}).unwrap();
    let v = validate(&out);
    assert!(v.is_valid(), "{:?}", v.problems);
    assert!(v.warnings.is_empty(), "{:?}", v.warnings);
    for a in &r.actions {
        assert!(a.attempts > 0, "{} never ran", a.action);
        assert!(
            a.failures > 0 && a.failures < a.attempts,
            "{}: {} failures of {} attempts: need both outcomes",
            a.action,
            a.failures,
            a.attempts
        );
    }
    // Every step carries its action's label; fragments follow the outcomes.
    let ds = Dataset::open(&out).unwrap();
    for m in ds.episodes() {
        let ep = ds.read_episode(m.episode_index).unwrap();
        assert!(ep.labels.iter().all(|&l| l != UNLABELLED));
        assert!(ep.truth_labels.is_none());
        for o in &m.outcomes {
            let l = ds.info().label_index(&o.action).unwrap() as i32;
            assert!(ep.labels[o.span.start..o.span.end].iter().all(|&x| x == l));
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn stop_after_failure_ends_episodes_at_the_first_failure() {
    let (model, scenario, task) = setup();
    let out = tmp("stop");
    let c = CollectConfig {
        after_failure: AfterFailure::Stop,
        ..cfg(6, 2)
    };
    collect(&model, &scenario, &task, &out, &c, &|_, _| {}).unwrap();
    let ds = Dataset::open(&out).unwrap();
    let mut stopped = 0;
    for m in ds.episodes() {
        if let Some(k) = m.outcomes.iter().position(|o| !o.success) {
            assert_eq!(
                k + 1,
                m.outcomes.len(),
                "episode {} went on",
                m.episode_index
            );
            stopped += 1;
        }
    }
    assert!(stopped > 0, "no episode failed: the test shows nothing");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn record_conversion_keeps_sensor_states_only_and_labels_by_action() {
    let (model, scenario, task) = setup();
    let ecfg = planguard_sim::EpisodeConfig::default();
    let mut f = ScriptedFactory::new(
        model.clone(),
        ecfg.skills.clone(),
        0.0,
        5,
        ecfg.world.control_dt(),
    );
    let rec = run_episode(&model, &scenario, &task, 5, &ecfg, &mut f, None).unwrap();
    let info = dataset_info(&FeatureLayout::new(false), 50.0, false);
    let ep = record_to_episode(
        &rec,
        &task,
        &info,
        RecordSource {
            episode_index: 7,
            kind: EpisodeKind::Random,
            scenario: "SeR".into(),
            extra: Default::default(),
        },
    )
    .unwrap();
    assert_eq!(ep.len(), rec.states.len());
    assert_eq!(ep.state_dim, 40);
    assert_eq!(ep.meta.episode_index, 7);
    assert_eq!(ep.meta.seed, 5);
    assert_eq!(ep.meta.outcomes.len(), rec.actions.len());
    for t in 0..ep.len() {
        let kind = task.actions[rec.action_index[t]].kind;
        assert_eq!(ep.labels[t], label_of(kind));
        assert_eq!(ep.state(t)[0], rec.states[t][0] as f32);
    }
    assert_eq!(ep.meta.scenario_draw["seed"], serde_json::json!(5));
    ep.check(&info, Path::new("<memory>")).unwrap();
    // A record from a layout with object perception does not fit a dataset without it.
    let mut wide = rec.clone();
    wide.states[0].push(0.0);
    let e = record_to_episode(
        &wide,
        &task,
        &info,
        RecordSource {
            episode_index: 0,
            kind: EpisodeKind::Random,
            scenario: "SeR".into(),
            extra: Default::default(),
        },
    )
    .unwrap_err();
    assert!(matches!(e, CollectError::Shape { .. }), "{e}");
}

#[test]
fn bad_input_is_a_clear_error() {
    let (model, scenario, task) = setup();
    // Unknown scenario file: the error names it.
    let e = Scenario::load("no/such/scenario.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("no/such/scenario.toml"), "{e}");
    // Bad shards.
    for s in ["2/2", "x/3", "1-2"] {
        let e = s.parse::<Shard>().unwrap_err().to_string();
        assert!(e.contains(s) && e.contains("i/n"), "{e}");
    }
    // Zero episodes.
    let out = tmp("zero");
    let e = collect(&model, &scenario, &task, &out, &cfg(0, 1), &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("--episodes"), "{e}");
    assert!(!out.exists(), "nothing is created for a refused run");
    // An --out holding a different dataset (a demo dataset with truth labels) is refused.
    let other = tmp("other");
    let info = dataset_info(&FeatureLayout::new(false), 50.0, true);
    planguard_data::DatasetWriter::open_or_create(&other, info)
        .unwrap()
        .finish()
        .unwrap();
    let small = move_task(&scenario);
    let e = collect(&model, &scenario, &small, &other, &cfg(1, 1), &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("truth_labels"), "{e}");
    // A folder that is not a dataset is refused.
    let junk = tmp("junk");
    std::fs::create_dir_all(&junk).unwrap();
    std::fs::write(junk.join("notes.txt"), "hello").unwrap();
    assert!(collect(&model, &scenario, &small, &junk, &cfg(1, 1), &|_, _| {}).is_err());
    for d in [other, junk] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn regression_unreachable_scene_is_reported_not_fatal() {
    // A scene whose cube the arm cannot reach has no step to record: the collection goes on
    // and reports the episode instead of failing on an empty episode.
    let (model, _, task) = setup();
    let text = std::fs::read_to_string(root().join("assets/scenarios/ser.toml")).unwrap();
    let high = text.replacen("height = 0.72", "height = 1.9", 1);
    assert_ne!(high, text);
    let scenario = Scenario::from_toml_str(&high, Path::new("high.toml")).unwrap();
    let out = tmp("unreachable");
    let r = collect(&model, &scenario, &task, &out, &cfg(2, 1), &|_, _| {}).unwrap();
    assert_eq!(r.written, 0);
    assert_eq!(r.not_written.len(), 2);
    assert!(
        r.not_written[0].reason.contains("reach"),
        "{:?}",
        r.not_written
    );
    assert_eq!(Dataset::open(&out).unwrap().len(), 0);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn resuming_with_other_settings_is_refused() {
    let (model, scenario, _) = setup();
    let task = move_task(&scenario);
    let out = tmp("other-settings");
    collect(&model, &scenario, &task, &out, &cfg(1, 1), &|_, _| {}).unwrap();
    let other_seed = CollectConfig {
        seed: 12,
        ..cfg(2, 1)
    };
    let e = collect(&model, &scenario, &task, &out, &other_seed, &|_, _| {}).unwrap_err();
    assert!(
        matches!(e, CollectError::OtherCollection { ref field, .. } if field == "base_seed"),
        "{e}"
    );
    let stop = CollectConfig {
        after_failure: AfterFailure::Stop,
        ..cfg(2, 1)
    };
    let e = collect(&model, &scenario, &task, &out, &stop, &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("after_failure"), "{e}");
    assert_eq!(Dataset::open(&out).unwrap().len(), 1, "nothing was added");
    let _ = std::fs::remove_dir_all(&out);
}
