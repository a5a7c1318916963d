//! Merging shards and CSV import/export.

mod common;

use std::path::PathBuf;

use common::*;
use planguard_data::*;

#[test]
fn merge_reindexes_and_keeps_provenance() {
    let root = tmp("merge");
    let (a, b) = (root.join("a"), root.join("b"));
    write_dataset(&a, 2, 6, false);
    // Shard b holds indices 10 and 11 (a cluster shard's seed range).
    let w = DatasetWriter::open_or_create(&b, info(false)).unwrap();
    for i in [10, 11] {
        w.write_episode(&episode(i, 5, false)).unwrap();
    }
    w.finish().unwrap();
    let out = root.join("out");
    let rep = merge(&[a.clone(), b.clone()], &out).unwrap();
    assert_eq!((rep.episodes, rep.frames), (4, 22));
    let ds = Dataset::open(&out).unwrap();
    let idx: Vec<u64> = ds.episodes().iter().map(|m| m.episode_index).collect();
    assert_eq!(idx, vec![0, 1, 2, 3]);
    let third = ds.read_episode(2).unwrap();
    let orig = episode(10, 5, false);
    assert_eq!(third.states, orig.states);
    assert_eq!(third.meta.seed, orig.meta.seed);
    assert_eq!(third.meta.extra["merged_from"]["episode_index"], 10);
    assert!(validate(&out).is_valid(), "{:#?}", validate(&out));
    // No staging folder is left next to the output.
    let names: Vec<String> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 3, "{names:?}");
    // Merging again into the same --out is refused.
    assert!(matches!(
        merge(&[a, b], &out),
        Err(DataError::OutputExists { .. })
    ));
}

#[test]
fn merge_refuses_incompatible_inputs_and_writes_nothing() {
    let root = tmp("merge-bad");
    let (a, b) = (root.join("a"), root.join("b"));
    write_dataset(&a, 1, 4, false);
    let mut other = info(false);
    other.action_labels.push("push".into());
    let w = DatasetWriter::open_or_create(&b, other).unwrap();
    w.finish().unwrap();
    let out = root.join("out");
    match merge(&[a, b.clone()], &out) {
        Err(DataError::Incompatible { path, field, .. }) => {
            assert_eq!(path, b);
            assert_eq!(field, "action_labels");
        }
        r => panic!("expected Incompatible, got {r:?}"),
    }
    assert!(!out.exists());
    assert!(matches!(
        merge(&[], &out),
        Err(DataError::InvalidArgument(_))
    ));
}

#[test]
fn merging_a_dataset_with_itself_is_refused() {
    let root = tmp("merge-self");
    let a = root.join("a");
    write_dataset(&a, 2, 4, false);
    let out = root.join("out");
    // `merge A A` and `merge A A/.` name one folder twice: every episode would be duplicated.
    for twice in [vec![a.clone(), a.clone()], vec![a.clone(), a.join(".")]] {
        match merge(&twice, &out) {
            Err(DataError::InvalidArgument(m)) => {
                assert!(
                    m.contains("same dataset") && m.contains(&a.display().to_string()),
                    "{m}"
                )
            }
            r => panic!("expected InvalidArgument, got {r:?}"),
        }
    }
    assert!(!out.exists());
}

#[test]
fn merge_of_demos_and_random_fills_unknown_truth() {
    let root = tmp("merge-truth");
    let (a, b) = (root.join("a"), root.join("b"));
    write_dataset(&a, 1, 4, false);
    write_dataset(&b, 1, 4, true);
    let out = root.join("out");
    merge(&[a, b], &out).unwrap();
    let ds = Dataset::open(&out).unwrap();
    assert!(ds.info().truth_labels);
    assert_eq!(
        ds.read_episode(0).unwrap().truth_labels,
        Some(vec![UNLABELLED; 4])
    );
    assert_eq!(ds.read_episode(1).unwrap().truth_labels.unwrap()[3], 3);
}

fn import_opts(kind: EpisodeKind, label: &str) -> CsvImport {
    CsvImport {
        commands: vec!["cmd_v".into(), "cmd_w".into()],
        label_column: Some(label.into()),
        robot: "fetch".into(),
        kind,
        ..CsvImport::new(vec!["base_x".into(), "base_y".into(), "grip".into()])
    }
}

#[test]
fn csv_export_import_roundtrip_is_bit_exact() {
    for truth in [false, true] {
        let root = tmp(&format!("csv-rt-{truth}"));
        let src = root.join("src");
        write_dataset(&src, 3, 9, truth);
        let csv = root.join("all.csv");
        let rows = export_csv(&Dataset::open(&src).unwrap(), &csv, None).unwrap();
        assert_eq!(rows, 27);
        let (kind, col) = if truth {
            (EpisodeKind::Demo, "truth.action_label")
        } else {
            (EpisodeKind::Random, "action_label")
        };
        let dst = root.join("dst");
        let rep = import_csv(&[csv], &import_opts(kind, col), &dst).unwrap();
        assert_eq!(rep.episodes, vec![0, 1, 2]);
        let (a, b) = (Dataset::open(&src).unwrap(), Dataset::open(&dst).unwrap());
        for i in 0..3 {
            let (x, y) = (a.read_episode(i).unwrap(), b.read_episode(i).unwrap());
            let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&x.states), bits(&y.states));
            assert_eq!(bits(&x.commands), bits(&y.commands));
            assert_eq!(bits(&x.timestamps), bits(&y.timestamps));
            assert_eq!(x.labels, y.labels);
            assert_eq!(x.stages, y.stages);
            assert_eq!(x.truth_labels, y.truth_labels);
        }
        assert!(validate(&dst).is_valid());
    }
}

#[test]
fn csv_one_episode_per_file_without_labels_and_append() {
    let root = tmp("csv-files");
    let f1 = root.join("run1.csv");
    let f2 = root.join("run2.csv");
    std::fs::write(&f1, "t,x,y,z\n0,1,2,3\n1,1.5,2,3\n2,2,2,3\n").unwrap();
    std::fs::write(&f2, "t,x,y,z\n0,0,0,0\n1,0,0,1\n").unwrap();
    let opts = CsvImport {
        fps: 20.0,
        ..CsvImport::new(vec!["x".into(), "z".into()])
    };
    let out = root.join("ds");
    import_csv(std::slice::from_ref(&f1), &opts, &out).unwrap();
    let rep = import_csv(&[f2], &opts, &out).unwrap();
    assert_eq!(rep.episodes, vec![1]);
    let ds = Dataset::open(&out).unwrap();
    let ep = ds.read_episode(0).unwrap();
    assert_eq!(ep.states, vec![1.0, 3.0, 1.5, 3.0, 2.0, 3.0]);
    assert_eq!(ep.timestamps[1], 0.05);
    assert_eq!(ep.command_dim, 0);
    assert_eq!(ep.meta.kind, EpisodeKind::Demo);
    assert!(validate(&out).is_valid(), "{:#?}", validate(&out));
    // Exporting a single episode gives just its rows.
    let one = root.join("one.csv");
    assert_eq!(export_csv(&ds, &one, Some(1)).unwrap(), 2);
    assert!(matches!(
        export_csv(&ds, &one, Some(9)),
        Err(DataError::NoSuchEpisode { .. })
    ));
}

fn import_err(name: &str, text: &str, opts: &CsvImport) -> (DataError, PathBuf) {
    let root = tmp(name);
    let f = root.join("in.csv");
    std::fs::write(&f, text).unwrap();
    let out = root.join("out");
    let err = import_csv(std::slice::from_ref(&f), opts, &out).unwrap_err();
    assert!(!out.exists(), "bad input must leave no output");
    assert!(err.to_string().contains("in.csv"), "{err}");
    (err, f)
}

#[test]
fn csv_bad_input_is_reported_with_line_numbers() {
    let opts = CsvImport {
        label_column: Some("label".into()),
        kind: EpisodeKind::Random,
        ..CsvImport::new(vec!["x".into()])
    };
    let (e, _) = import_err("csv-label", "x,label\n1,move\n2,jump\n", &opts);
    assert!(
        matches!(&e, DataError::UnknownLabel { row: Some(3), label, .. } if label == "jump"),
        "{e}"
    );
    let (e, _) = import_err("csv-range", "x,label\n1,7\n", &opts);
    assert!(matches!(e, DataError::UnknownLabel { .. }), "{e}");
    let (e, _) = import_err("csv-nan", "x,label\n1,move\nNaN,move\n", &opts);
    assert!(matches!(e, DataError::Csv { line: 3, .. }), "{e}");
    let (e, _) = import_err("csv-col", "y,label\n1,move\n", &opts);
    assert!(matches!(e, DataError::Csv { line: 1, .. }), "{e}");
    let (e, _) = import_err("csv-empty", "x,label\n", &opts);
    assert!(matches!(e, DataError::EmptyDataset { .. }), "{e}");
    let (e, _) = import_err("csv-ragged", "x,label\n1\n", &opts);
    assert!(matches!(e, DataError::Csv { line: 2, .. }), "{e}");
    let by_ep = CsvImport {
        episode_column: Some("ep".into()),
        ..opts.clone()
    };
    let (e, _) = import_err(
        "csv-split",
        "ep,x,label\n0,1,move\n1,1,move\n0,2,move\n",
        &by_ep,
    );
    assert!(e.to_string().contains("not contiguous"), "{e}");
}
