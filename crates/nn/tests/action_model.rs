//! The Action Model learns to segment synthetic demonstrations with known boundaries, and the
//! same seed gives the same weights bit for bit.

mod common;

use planguard_nn::{
    flatten, segmentation_scores, train_action_model, ActionModelConfig, ActionTrainConfig, Rng,
};

fn config() -> ActionModelConfig {
    ActionModelConfig {
        input_dim: common::DIM,
        hidden: 8,
        num_classes: 3,
        window_len: 10,
        stride: 3,
        inference_stride: 1,
    }
}

fn train_cfg() -> ActionTrainConfig {
    ActionTrainConfig {
        epochs: 12,
        batch_size: 16,
        lr: 1e-2,
        val_fraction: 0.25,
        patience: 4,
        seed: 5,
    }
}

#[test]
fn segments_held_out_demos_with_high_frame_accuracy() {
    let mut rng = Rng::new(1);
    let train: Vec<_> = (0..8).map(|_| common::demo(&mut rng).0).collect();
    let test: Vec<_> = (0..4).map(|_| common::demo(&mut rng).0).collect();
    let (model, reports) =
        train_action_model(config(), &train, &train_cfg(), None, &mut |_, _| {}).unwrap();
    assert!(!reports.is_empty());
    let mut acc = 0.0;
    let mut f1 = 0.0;
    for d in &test {
        let pred = model.label_steps(&d.seq).unwrap();
        assert_eq!(pred.len(), d.seq.len());
        let s = segmentation_scores(&pred, &d.labels).unwrap();
        acc += s.frame_accuracy;
        f1 += s.f1_50;
    }
    acc /= test.len() as f64;
    f1 /= test.len() as f64;
    eprintln!(
        "held-out frame accuracy {acc:.3}, F1@50 {f1:.3}, epochs {}",
        reports.len()
    );
    assert!(acc > 0.9, "frame accuracy {acc}");
    assert!(f1 > 0.6, "F1@50 {f1}");
}

#[test]
fn same_seed_gives_identical_weights() {
    let mut rng = Rng::new(2);
    let train: Vec<_> = (0..3).map(|_| common::demo(&mut rng).0).collect();
    let tc = ActionTrainConfig {
        epochs: 2,
        ..train_cfg()
    };
    let (a, _) = train_action_model(config(), &train, &tc, None, &mut |_, _| {}).unwrap();
    let (b, _) = train_action_model(config(), &train, &tc, None, &mut |_, _| {}).unwrap();
    let fa = flatten(&a.params.tensors).unwrap();
    let fb = flatten(&b.params.tensors).unwrap();
    assert!(fa.iter().zip(&fb).all(|(x, y)| x.to_bits() == y.to_bits()));
    let tc2 = ActionTrainConfig { seed: 6, ..tc };
    let (c, _) = train_action_model(config(), &train, &tc2, None, &mut |_, _| {}).unwrap();
    assert_ne!(flatten(&c.params.tensors).unwrap(), fa);
}

#[test]
fn bad_labels_and_shapes_are_errors_not_panics() {
    let mut rng = Rng::new(3);
    let mut d = common::demo(&mut rng).0;
    d.labels[0] = 7;
    let err =
        train_action_model(config(), &[d.clone()], &train_cfg(), None, &mut |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("label 7"), "{err}");
    d.labels.pop();
    assert!(train_action_model(config(), &[d], &train_cfg(), None, &mut |_, _| {}).is_err());
    assert!(train_action_model(config(), &[], &train_cfg(), None, &mut |_, _| {}).is_err());
}

#[test]
fn sequences_shorter_than_a_window_and_bad_values_are_handled() {
    let mut rng = Rng::new(4);
    let train: Vec<_> = (0..3).map(|_| common::demo(&mut rng).0).collect();
    let tc = ActionTrainConfig {
        epochs: 1,
        ..train_cfg()
    };
    let (m, _) = train_action_model(config(), &train, &tc, None, &mut |_, _| {}).unwrap();
    // 3 steps with a window of 10: padded internally, one label per real step.
    let short = train[0].seq.slice(0, 3);
    assert_eq!(m.label_steps(&short).unwrap().len(), 3);
    let mut bad = train[0].seq.clone();
    bad.data[5] = f32::NAN;
    let err = m.label_steps(&bad).unwrap_err();
    assert!(
        matches!(err, planguard_nn::NnError::NonFinite { index: 5, .. }),
        "{err}"
    );
    let wrong = planguard_nn::Sequence::new(vec![0.0; 10], 2).unwrap();
    assert!(m.label_steps(&wrong).is_err());
}

#[test]
fn a_validation_share_of_one_or_more_is_a_config_error() {
    let mut rng = Rng::new(1);
    let train: Vec<_> = (0..4).map(|_| common::demo(&mut rng).0).collect();
    for bad in [1.0, 1.5, -0.1, f64::NAN] {
        let tc = ActionTrainConfig {
            val_fraction: bad,
            ..train_cfg()
        };
        let e = train_action_model(config(), &train, &tc, None, &mut |_, _| {})
            .err()
            .unwrap_or_else(|| panic!("val_fraction {bad} was accepted"))
            .to_string();
        assert!(e.contains("val_fraction"), "{e}");
    }
}
