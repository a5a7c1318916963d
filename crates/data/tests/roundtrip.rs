//! Writing and reading back: bit-exact round trips, appending, resuming, parallel writers.

mod common;

use common::*;
use planguard_data::*;

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn roundtrip_is_bit_exact() {
    for truth in [false, true] {
        let dir = tmp(&format!("roundtrip-{truth}"));
        write_dataset(&dir, 3, 17, truth);
        let ds = Dataset::open(&dir).unwrap();
        assert_eq!(ds.len(), 3);
        assert_eq!(ds.total_frames(), 51);
        assert_eq!(ds.info().total_episodes, 3);
        for i in 0..3 {
            let want = episode(i, 17, truth);
            let got = ds.read_episode(i).unwrap();
            assert_eq!(bits(&got.states), bits(&want.states));
            assert_eq!(bits(&got.commands), bits(&want.commands));
            assert_eq!(bits(&got.timestamps), bits(&want.timestamps));
            assert_eq!(got, want);
        }
        assert!(validate(&dir).is_valid(), "{:?}", validate(&dir));
    }
}

#[test]
fn demo_labels_stay_hidden_and_stages_follow_visible_labels() {
    let dir = tmp("demo-hidden");
    write_dataset(&dir, 1, 12, true);
    let ep = Dataset::open(&dir).unwrap().read_episode(0).unwrap();
    assert!(ep.labels.iter().all(|&l| l == UNLABELLED));
    assert!(ep.stages.iter().all(|s| s.is_none()));
    assert_eq!(ep.truth_labels.as_ref().unwrap()[11], 3);
}

#[test]
fn append_resumes_with_missing_indices() {
    let dir = tmp("append");
    write_dataset(&dir, 3, 8, false);
    let w = DatasetWriter::open_or_create(&dir, info(false)).unwrap();
    assert_eq!(w.existing_indices(), vec![0, 1, 2]);
    assert_eq!(w.missing_indices(0..5), vec![3, 4]);
    for i in w.missing_indices(0..5) {
        w.write_episode(&episode(i, 8, false)).unwrap();
    }
    let info = w.finish().unwrap();
    assert_eq!((info.total_episodes, info.total_frames), (5, 40));
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.read_episode(4).unwrap(), episode(4, 8, false));
    assert!(validate(&dir).is_valid());
}

#[test]
fn resume_recovers_episodes_written_after_the_last_flush() {
    let dir = tmp("crash");
    let w = DatasetWriter::open_or_create(&dir, info(false)).unwrap();
    w.set_flush_every(1000);
    for i in 0..3 {
        w.write_episode(&episode(i, 6, false)).unwrap();
    }
    // Simulate a crash: no flush, no Drop, and the lock left behind by a process that is gone.
    std::mem::forget(w);
    let dead = LockHolder {
        pid: 4_000_000_000,
        command: "planguard collect (killed)".into(),
        started: 0,
        token: "crashed".into(),
    };
    std::fs::write(dir.join(LOCK_FILE), serde_json::to_vec(&dead).unwrap()).unwrap();
    assert_eq!(Dataset::open(&dir).unwrap().len(), 0);
    let stale = dir.join("meta").join(".episodes.parquet.tmp.999");
    std::fs::write(&stale, b"half").unwrap();
    let w = DatasetWriter::open_or_create(&dir, info(false)).unwrap();
    assert_eq!(w.existing_indices(), vec![0, 1, 2]);
    assert!(!stale.exists(), "stale temp files are cleaned on open");
    drop(w);
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.episodes()[2], episode(2, 6, false).meta);
    assert!(validate(&dir).is_valid());
}

/// Issue 16: two `collect` runs into one folder both exited 0, leaving a dataset of mixed
/// seeds whose metadata disagreed with its files. The second writer is refused now, naming
/// the first, and the folder is left as the first writes it.
#[test]
fn regression_two_writers_of_one_folder_mixed_their_episodes() {
    let dir = tmp("two-writers");
    let first = DatasetWriter::open_or_create(&dir, info(false)).unwrap();
    first.write_episode(&episode(0, 6, false)).unwrap();
    let e = DatasetWriter::open_or_create(&dir, info(false)).unwrap_err();
    assert!(matches!(e, DataError::Locked { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains(&std::process::id().to_string()) && msg.contains(LOCK_FILE),
        "{msg}"
    );
    first.write_episode(&episode(1, 6, false)).unwrap();
    first.finish().unwrap();
    assert!(!dir.join(LOCK_FILE).exists(), "released with the writer");
    assert!(validate(&dir).is_valid());
    // A folder that did not exist is not left behind by a refused writer.
    let fresh = dir.join("sub");
    let holder = {
        std::fs::create_dir_all(&fresh).unwrap();
        FolderLock::acquire(&fresh).unwrap()
    };
    assert!(DatasetWriter::open_or_create(&fresh, info(false)).is_err());
    drop(holder);
    let _w = DatasetWriter::open_or_create(&fresh, info(false)).unwrap();
}

#[test]
fn parallel_writers_give_the_same_bytes_as_a_sequential_one() {
    let seq = tmp("seq");
    write_dataset(&seq, 6, 9, false);
    let par = tmp("par");
    let w = DatasetWriter::open_or_create(&par, info(false)).unwrap();
    w.set_flush_every(2);
    std::thread::scope(|s| {
        for k in 0..3u64 {
            let w = &w;
            s.spawn(move || {
                for i in [5 - k, k] {
                    w.write_episode(&episode(i, 9, false)).unwrap();
                }
            });
        }
    });
    w.finish().unwrap();
    for rel in [
        "meta/info.json",
        "meta/episodes.parquet",
        "data/chunk-000/episode_000004.parquet",
    ] {
        assert_eq!(
            std::fs::read(seq.join(rel)).unwrap(),
            std::fs::read(par.join(rel)).unwrap(),
            "{rel} differs"
        );
    }
}

#[test]
fn summary_counts_labels_and_outcomes() {
    let dir = tmp("summary");
    write_dataset(&dir, 4, 8, false);
    let s = Dataset::open(&dir).unwrap().summary().unwrap();
    assert_eq!(s.episodes, 4);
    assert_eq!(s.label_steps["move"], 8);
    assert_eq!(s.outcomes["pick"].success, 2);
    assert_eq!(s.outcomes["pick"].failure, 2);
    assert_eq!(s.outcomes["pick"].reasons["cube slipped"], 2);
    assert_eq!(s.kinds["random"], 4);
}

#[test]
fn episode_chunks_follow_chunks_size() {
    let dir = tmp("chunks");
    let mut i = info(false);
    i.chunks_size = 2;
    let w = DatasetWriter::open_or_create(&dir, i).unwrap();
    for k in 0..3 {
        w.write_episode(&episode(k, 4, false)).unwrap();
    }
    w.finish().unwrap();
    assert!(dir.join("data/chunk-001/episode_000002.parquet").exists());
    assert!(validate(&dir).is_valid());
}

/// Regression: a dataset without commands (zero-width `action` lists) lost its row count when
/// the list column was built from its (empty) values alone.
#[test]
fn regression_zero_width_command_list_keeps_row_count() {
    let dir = tmp("zero-width");
    let info = DatasetInfo::new("arm", 5.0, vec!["q".into()], Vec::new());
    let w = DatasetWriter::open_or_create(&dir, info.clone()).unwrap();
    let mut b = EpisodeBuilder::for_info(&info);
    for t in 0..4 {
        b.push(&[t as f32], &[], 0).unwrap();
    }
    w.write_episode(&b.finish(EpisodeMeta::default(), 5.0))
        .unwrap();
    w.finish().unwrap();
    let ep = Dataset::open(&dir).unwrap().read_episode(0).unwrap();
    assert_eq!((ep.len(), ep.command_dim, ep.commands.len()), (4, 0, 0));
    assert!(validate(&dir).is_valid());
}

#[test]
fn validate_warns_about_gaps_and_unverdicted_demos_but_accepts_them() {
    let dir = tmp("gaps");
    let w = DatasetWriter::open_or_create(&dir, info(true)).unwrap();
    let mut ep = episode(3, 6, true);
    ep.meta.verdict = None;
    w.write_episode(&ep).unwrap();
    w.finish().unwrap();
    let r = validate(&dir);
    assert!(r.is_valid(), "{:#?}", r.problems);
    assert_eq!(r.warnings.len(), 2, "{:#?}", r.warnings);
    assert!(r.warnings.iter().any(|w| w.message.contains("not 0..1")));
    assert!(r.warnings.iter().any(|w| w.message.contains("verdict")));
}
