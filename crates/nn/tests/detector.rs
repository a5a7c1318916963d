//! MAML pre-training on stage categories, then fine-tuning into a Detector that separates
//! successful end stages of one action from everything else on held-out synthetic demos.

mod common;

use candle_core::DType;
use planguard_nn::{
    fine_tune, fine_tune_set, pretrain_detect_model, stage_window, DetectModelConfig,
    FineTuneConfig, MamlConfig, MetaGradient, PretrainConfig, Rng, Stage, StageCategories,
};

fn tiny() -> DetectModelConfig {
    DetectModelConfig {
        input_dim: common::DIM,
        window_len: 8,
        d_model: 16,
        heads: 2,
        layers: 1,
        ff_dim: 16,
        num_classes: 2,
    }
}

#[test]
fn pretrain_then_fine_tune_gives_an_accurate_detector() {
    let mut rng = Rng::new(11);
    // D_M: random executions, successful or not.
    let mut dm = Vec::new();
    for _ in 0..30 {
        let a = rng.below(3);
        let len = 15 + rng.below(20);
        let ok = rng.uniform() < 0.6;
        dm.push(common::fragment(a, len, ok, &mut rng));
    }
    let cats = StageCategories::from_fragments(&dm, 3, 8, 1, &mut rng).unwrap();
    let maml = MamlConfig {
        inner_steps: 1,
        inner_lr: 0.1,
        outer_lr: 3e-3,
        meta_batch: 2,
        mode: MetaGradient::SecondOrder,
        ..Default::default()
    };
    let pc = PretrainConfig {
        iterations: 30,
        shots: 3,
        queries: 3,
        val_tasks: 6,
        val_every: 15,
        seed: 1,
    };
    let (meta, hist) =
        pretrain_detect_model(&cats, None, tiny(), maml, &pc, None, &mut |_, _| Ok(())).unwrap();
    assert_eq!(hist.len(), 2);
    assert_eq!(meta.iteration, 30);

    // D_N: a few demonstrations (action 1 = "transport"), one failed.
    let mut demos = Vec::new();
    for _ in 0..3 {
        demos.extend(common::demo(&mut rng).1);
    }
    demos.push(common::fragment(1, 25, false, &mut rng));
    let train = fine_tune_set(&demos, 1, 8, 3, &mut rng).unwrap();
    let mut held = Vec::new();
    for _ in 0..4 {
        held.extend(common::demo(&mut rng).1);
    }
    held.push(common::fragment(1, 30, false, &mut rng));
    held.push(common::fragment(1, 22, false, &mut rng));
    let heldout = fine_tune_set(&held, 1, 8, 1, &mut rng).unwrap();
    let cfg = FineTuneConfig {
        steps: 15,
        lr: 0.1,
        threshold: 0.5,
        keep_best: false,
    };
    let (det, curve) = fine_tune(
        &meta.model,
        &meta.params,
        &meta.norm,
        &train,
        &heldout,
        &cfg,
        "transport",
    )
    .unwrap();
    assert_eq!(curve.balanced_accuracy.len(), 16);
    let last = *curve.balanced_accuracy.last().unwrap();
    eprintln!("balanced accuracy per step: {:?}", curve.balanced_accuracy);
    assert!(last >= 0.9, "held-out balanced accuracy {last}");

    let ok = common::fragment(1, 28, true, &mut rng);
    let bad = common::fragment(1, 28, false, &mut rng);
    let v_ok = det
        .check(&stage_window(&ok.seq, Stage::End, 8).unwrap())
        .unwrap();
    let v_bad = det
        .check(&stage_window(&bad.seq, Stage::End, 8).unwrap())
        .unwrap();
    assert!(
        v_ok.success && v_ok.probability > v_bad.probability,
        "{v_ok:?} {v_bad:?}"
    );
    assert!(!v_bad.success, "{v_bad:?}");

    // Bad input is an error, not a panic.
    let short = stage_window(&ok.seq, Stage::End, 5).unwrap();
    assert!(det.check(&short).is_err());
    let _ = DType::F32;
}

#[test]
fn resumed_pretraining_equals_an_uninterrupted_run_bit_for_bit() {
    let mut rng = Rng::new(12);
    let dm: Vec<_> = (0..12)
        .map(|i| common::fragment(i % 3, 15 + rng.below(10), i % 4 != 0, &mut rng))
        .collect();
    let cats = StageCategories::from_fragments(&dm, 3, 8, 1, &mut rng).unwrap();
    let maml = MamlConfig {
        inner_lr: 0.1,
        outer_lr: 3e-3,
        meta_batch: 2,
        ..Default::default()
    };
    let pc = |iterations| PretrainConfig {
        iterations,
        shots: 2,
        queries: 2,
        val_tasks: 2,
        val_every: 3,
        seed: 3,
    };
    let run = |iters, init| {
        pretrain_detect_model(
            &cats,
            None,
            tiny(),
            maml.clone(),
            &pc(iters),
            init,
            &mut |_, _| Ok(()),
        )
        .unwrap()
    };
    let (full, _) = run(6, None);
    let (half, _) = run(3, None);
    let dir = std::env::temp_dir().join(format!("planguard-nn-resume-{}", std::process::id()));
    planguard_nn::save_detect_model(&half, &dir).unwrap();
    let loaded = planguard_nn::load_detect_model(&dir).unwrap();
    assert_eq!(loaded.optimizer.as_ref().unwrap().t, 3);
    let (resumed, hist) = run(6, Some(loaded));
    // It really continued from step 3 (one validation, at step 6), not from scratch.
    assert_eq!(
        hist.iter().map(|v| v.iteration).collect::<Vec<_>>(),
        vec![6]
    );
    let _ = std::fs::remove_dir_all(&dir);
    let a = planguard_nn::flatten(&full.params.tensors).unwrap();
    let b = planguard_nn::flatten(&resumed.params.tensors).unwrap();
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
        "resumed run differs"
    );
}
