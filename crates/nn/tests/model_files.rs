//! Saved models round-trip exactly; corrupt, truncated, mismatched or missing files are clear
//! errors naming the file.

use candle_core::DType;
use planguard_nn::io::{CONFIG_FILE, WEIGHTS_FILE};
use planguard_nn::{
    flatten, init_params, load_action_model, load_detect_model, load_detector, save_action_model,
    save_detect_model, save_detector, ActionModel, ActionModelConfig, DetectModel,
    DetectModelConfig, Detector, InputView, MamlConfig, MetaDetectModel, NnError, Normalizer, Rng,
    TrainedActionModel, Window,
};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-nn-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn detector() -> Detector {
    let cfg = DetectModelConfig {
        input_dim: 3,
        window_len: 4,
        d_model: 8,
        heads: 2,
        layers: 1,
        ff_dim: 8,
        num_classes: 2,
    };
    let model = DetectModel::new(cfg, DType::F32).unwrap();
    let params = init_params(&model.specs(), DType::F32, &mut Rng::new(4)).unwrap();
    let norm = Normalizer {
        mean: vec![0.5, -1.0, 2.0],
        std: vec![1.0, 2.0, 0.5],
    };
    Detector::new("pick", model, params, norm, 0.6).unwrap()
}

#[test]
fn detector_round_trips_bit_for_bit() {
    let dir = tmp("det");
    let d = detector();
    save_detector(&d, &dir).unwrap();
    let e = load_detector(&dir).unwrap();
    assert_eq!(e.action, "pick");
    assert_eq!(e.threshold, 0.6);
    assert_eq!(e.norm(), d.norm());
    assert_eq!(
        flatten(&e.params().tensors).unwrap(),
        flatten(&d.params().tensors).unwrap()
    );
    let w = Window::new((0..12).map(|v| v as f32 * 0.1).collect(), 4, 3).unwrap();
    assert_eq!(d.check(&w).unwrap(), e.check(&w).unwrap());
    // The single-window fast path agrees with the batched candle path.
    let one = d.check(&w).unwrap().probability;
    let many = d.check_many(&[w.clone(), w.clone()]).unwrap();
    assert!(
        many.iter().all(|v| (v.probability - one).abs() < 1e-5),
        "{one} vs {many:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn detector_view_is_saved_applied_and_translation_invariant() {
    let dir = tmp("det-view");
    // Feature 0 relative to the window's end, feature 2 not seen.
    let view = InputView {
        dropped: vec![2],
        ..InputView::relative(vec![0], vec![])
    }
    .appending(vec!["extra".into()]);
    let d = detector().with_view(view.clone()).unwrap();
    save_detector(&d, &dir).unwrap();
    let e = load_detector(&dir).unwrap();
    assert_eq!(e.view(), &view);
    let w = Window::new((0..12).map(|v| v as f32 * 0.1).collect(), 4, 3).unwrap();
    assert_eq!(d.check(&w).unwrap(), e.check(&w).unwrap());
    // Shifting feature 0 and changing feature 2 do not change the verdict of the viewed
    // detector, but they do change the raw detector's.
    let moved = Window::new(
        w.data
            .chunks(3)
            .flat_map(|r| [r[0] + 3.0, r[1], r[2] * -7.0 + 1.0])
            .collect(),
        4,
        3,
    )
    .unwrap();
    let (a, b) = (e.check(&w).unwrap(), e.check(&moved).unwrap());
    assert!((a.probability - b.probability).abs() < 1e-5, "{a:?} {b:?}");
    let raw = detector();
    assert_ne!(raw.check(&w).unwrap(), raw.check(&moved).unwrap());
    // The batched path applies the view too.
    let many = e.check_many(&[moved]).unwrap();
    assert!((many[0].probability - a.probability).abs() < 1e-5);
    // A view naming a feature the detector does not have is refused.
    assert!(detector().with_view(InputView::dropping(vec![3])).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn action_and_meta_models_round_trip() {
    let dir = tmp("act");
    let cfg = ActionModelConfig {
        input_dim: 3,
        hidden: 4,
        num_classes: 3,
        window_len: 5,
        stride: 2,
        inference_stride: 1,
    };
    let model = ActionModel::new(cfg, DType::F32).unwrap();
    let params = init_params(&model.specs(), DType::F32, &mut Rng::new(1)).unwrap();
    let m = TrainedActionModel {
        model,
        params,
        norm: Normalizer::identity(3),
    };
    save_action_model(&m, &dir).unwrap();
    let l = load_action_model(&dir).unwrap();
    assert_eq!(l.model.config, m.model.config);
    assert_eq!(
        flatten(&l.params.tensors).unwrap(),
        flatten(&m.params.tensors).unwrap()
    );
    // An action model directory is not a detector.
    let err = load_detector(&dir).unwrap_err();
    assert!(err.to_string().contains("action_model"), "{err}");

    let d = detector();
    let meta = MetaDetectModel {
        model: d.model().clone(),
        params: d.params().clone(),
        norm: d.norm().clone(),
        maml: MamlConfig::default(),
        iteration: 17,
        optimizer: None,
    };
    let mdir = tmp("meta");
    save_detect_model(&meta, &mdir).unwrap();
    let back = load_detect_model(&mdir).unwrap();
    assert_eq!(back.iteration, 17);
    assert_eq!(back.maml, meta.maml);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&mdir);
}

#[test]
fn corrupt_truncated_and_mismatched_files_are_errors() {
    let dir = tmp("bad");
    save_detector(&detector(), &dir).unwrap();
    let w = dir.join(WEIGHTS_FILE);
    let good = std::fs::read(&w).unwrap();

    // Truncated weights.
    std::fs::write(&w, &good[..good.len() / 2]).unwrap();
    let err = load_detector(&dir).unwrap_err();
    assert!(matches!(err, NnError::ModelFile { .. }), "{err}");
    assert!(err.to_string().contains(WEIGHTS_FILE), "{err}");

    // One flipped byte in the tensor data.
    let mut flipped = good.clone();
    let n = flipped.len();
    flipped[n - 3] ^= 0x40;
    std::fs::write(&w, &flipped).unwrap();
    assert!(matches!(
        load_detector(&dir),
        Err(NnError::ModelFile { .. })
    ));
    std::fs::write(&w, &good).unwrap();
    assert!(load_detector(&dir).is_ok());

    // Future format version.
    let c = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&c).unwrap();
    std::fs::write(
        &c,
        text.replace("\"format_version\": 1", "\"format_version\": 9"),
    )
    .unwrap();
    assert!(matches!(
        load_detector(&dir),
        Err(NnError::FormatVersion {
            found: 9,
            expected: 1,
            ..
        })
    ));

    // Config that does not match the weights (another d_model).
    std::fs::write(&c, text.replace("\"d_model\": 8", "\"d_model\": 16")).unwrap();
    let err = load_detector(&dir).unwrap_err();
    assert!(err.to_string().contains("shape"), "{err}");

    // Not JSON at all; then missing.
    std::fs::write(&c, b"{ not json").unwrap();
    assert!(matches!(
        load_detector(&dir),
        Err(NnError::ModelFile { .. })
    ));
    std::fs::remove_file(&c).unwrap();
    let err = load_detector(&dir).unwrap_err();
    assert!(
        matches!(err, NnError::Io { .. }) && err.to_string().contains(CONFIG_FILE),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
