//! The whole learning pipeline on synthetic pick-and-place-like data, at the project's sizes:
//! Action Model segmentation of demos, MAML pre-training of the Detect Model (second and first
//! order), and per-action fine-tuning from the meta-learned weights versus from random weights.
//! Prints one JSON document (segmentation scores, meta-validation curves, fine-tuning curves).
//!
//! The data are not the simulator's: four actions (move, pick, transport, place) with
//! action-specific signals over 12 features; a failed action leaves its "effect" features unset
//! at its end. It shows that every piece works together and how fast it is; the paper's figures
//! come from the simulator's datasets through the `planguard train` commands.
//!
//! Example: `cargo run --release -p planguard-nn --example synthetic_pipeline -- --iterations 300 --demos 5`

use candle_core::DType;
use planguard_nn::*;
use std::time::Instant;

const F: usize = 12;
const C: usize = 4;

/// One step of action `a` at progress `u`; `ok` says whether the action will succeed.
fn step(a: usize, u: f64, t: usize, ok: bool, carried: bool, rng: &mut Rng) -> [f32; F] {
    let mut x = [0f32; F];
    let n = |rng: &mut Rng, s: f64| (s * rng.normal()) as f32;
    // base motion (move, transport), arm motion (pick, place)
    let base_speed = if a == 0 || a == 2 {
        (std::f64::consts::PI * u).sin()
    } else {
        0.0
    };
    let arm = if a == 1 || a == 3 {
        (std::f64::consts::PI * u).sin()
    } else {
        0.0
    };
    x[0] = (base_speed + n(rng, 0.05) as f64) as f32;
    x[1] = (arm + n(rng, 0.05) as f64) as f32;
    x[2] = ((0.2 * t as f64).sin() * 0.3) as f32 + n(rng, 0.05);
    // gripper opening closes during pick, opens during place
    let grip = match a {
        1 => 1.0 - u * if ok { 1.0 } else { 0.3 },
        3 => u,
        _ => {
            if carried {
                0.0
            } else {
                1.0
            }
        }
    };
    x[3] = grip as f32 + n(rng, 0.03);
    // object-in-hand flag (effect of pick), object-on-target flag (effect of place)
    let in_hand = match a {
        1 => ok && u > 0.7,
        2 => carried,
        3 => !(ok && u > 0.7) && carried,
        _ => false,
    };
    x[4] = f32::from(u8::from(in_hand)) + n(rng, 0.05);
    x[5] = f32::from(u8::from(a == 3 && ok && u > 0.7)) + n(rng, 0.05);
    // distance to goal of move/transport shrinks only if it succeeds
    x[6] = match a {
        0 | 2 => (1.0 - u * if ok { 1.0 } else { 0.5 }) as f32,
        _ => 0.0,
    } + n(rng, 0.03);
    for (k, v) in x.iter_mut().enumerate().skip(7) {
        *v = n(rng, 0.3) + 0.1 * k as f32;
    }
    x
}

/// An episode of the four actions with random durations; each action fails with `p_fail`.
fn episode(rng: &mut Rng, p_fail: f64) -> (LabeledSequence, Vec<Fragment>) {
    let mut data = Vec::new();
    let mut labels = Vec::new();
    let mut frags = Vec::new();
    let mut t = 0;
    let mut carried = false;
    for a in 0..C {
        let len = 30 + rng.below(30);
        let ok = rng.uniform() >= p_fail;
        let mut fd = Vec::new();
        for k in 0..len {
            let u = k as f64 / (len - 1) as f64;
            fd.extend(step(a, u, t, ok, carried, rng));
            t += 1;
        }
        if a == 1 {
            carried = ok;
        }
        if a == 3 {
            carried = false;
        }
        data.extend_from_slice(&fd);
        labels.extend(std::iter::repeat_n(a, len));
        frags.push(Fragment {
            action: a,
            seq: Sequence::new(fd, F).unwrap(),
            success: ok,
        });
    }
    (
        LabeledSequence {
            seq: Sequence::new(data, F).unwrap(),
            labels,
        },
        frags,
    )
}

fn arg(args: &[String], name: &str, default: usize) -> usize {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> Result<()> {
    planguard_nn::runtime::set_single_threaded();
    planguard_nn::runtime::tune_allocator();
    let args: Vec<String> = std::env::args().collect();
    let iterations = arg(&args, "--iterations", 300);
    let n_demos = arg(&args, "--demos", 5);
    let seed = arg(&args, "--seed", 0) as u64;
    let mut rng = Rng::new(seed);
    let names = ["move", "pick", "transport", "place"];

    // D_M: random executions with failures; demos: mostly successful.
    let dm: Vec<_> = (0..150).map(|_| episode(&mut rng, 0.3)).collect();
    let demos: Vec<_> = (0..n_demos).map(|_| episode(&mut rng, 0.1)).collect();
    let test: Vec<_> = (0..30).map(|_| episode(&mut rng, 0.3)).collect();

    // 1. Action Model.
    let t0 = Instant::now();
    let acfg = ActionModelConfig {
        input_dim: F,
        num_classes: C,
        ..Default::default()
    };
    let dm_seqs: Vec<LabeledSequence> = dm.iter().map(|e| e.0.clone()).collect();
    let tc = ActionTrainConfig {
        epochs: 15,
        ..Default::default()
    };
    let (am, reports) = train_action_model(acfg, &dm_seqs, &tc, None, &mut |r, _| {
        eprintln!(
            "action model epoch {} loss {:.4} val frame acc {:.4}",
            r.epoch, r.train_loss, r.val_frame_accuracy
        );
    })?;
    let am_secs = t0.elapsed().as_secs_f64();
    let mut pred_all = Vec::new();
    let mut truth_all = Vec::new();
    let mut seg_demo_frags = Vec::new();
    let mut edit = 0.0;
    let mut f1 = [0.0; 3];
    for (ls, frags) in &demos {
        let pred = am.label_steps(&ls.seq)?;
        let s = segmentation_scores(&pred, &ls.labels)?;
        edit += s.edit;
        f1[0] += s.f1_10;
        f1[1] += s.f1_25;
        f1[2] += s.f1_50;
        // D_N from the predicted segmentation; success from the true fragment it overlaps most.
        for seg in label_runs(&pred) {
            let mut t = 0;
            let mut success = true;
            let mut best = 0;
            for f in frags {
                let (s0, s1) = (t, t + f.seq.len());
                let ov = seg.end().min(s1).saturating_sub(seg.start().max(s0));
                if ov > best && f.action == seg.label {
                    best = ov;
                    success = f.success;
                }
                t = s1;
            }
            seg_demo_frags.push(Fragment {
                action: seg.label,
                seq: ls.seq.slice(seg.start(), seg.end()),
                success,
            });
        }
        pred_all.extend(pred);
        truth_all.extend_from_slice(&ls.labels);
    }
    let nd = demos.len() as f64;
    let segmentation = serde_json::json!({
        "demos": demos.len(), "frame_accuracy": frame_accuracy(&pred_all, &truth_all)?,
        "edit": edit / nd, "f1_10": f1[0] / nd, "f1_25": f1[1] / nd, "f1_50": f1[2] / nd,
        "epochs": reports.len(), "train_seconds": am_secs,
    });
    eprintln!("segmentation: {segmentation}");

    // 2. MAML pre-training, second and first order.
    let dm_frags: Vec<Fragment> = dm.iter().flat_map(|e| e.1.clone()).collect();
    let (tr_frags, val_frags) = dm_frags.split_at(dm_frags.len() * 4 / 5);
    let wl = 40;
    let cats = StageCategories::from_fragments(tr_frags, C, wl, 1, &mut rng)?;
    let vcats = StageCategories::from_fragments(val_frags, C, wl, 1, &mut rng)?;
    let mcfg = DetectModelConfig {
        input_dim: F,
        window_len: wl,
        ..Default::default()
    };
    let pc = PretrainConfig {
        iterations,
        val_every: (iterations / 6).max(1),
        val_tasks: 30,
        seed,
        ..Default::default()
    };
    let mut meta_curves = serde_json::Map::new();
    let mut metas = Vec::new();
    for (name, mode) in [
        ("second_order", MetaGradient::SecondOrder),
        ("first_order", MetaGradient::FirstOrder),
    ] {
        let maml = MamlConfig {
            inner_steps: 1,
            inner_lr: 0.05,
            outer_lr: 1e-3,
            meta_batch: 4,
            mode,
            clip_norm: Some(10.0),
            ..Default::default()
        };
        let t0 = Instant::now();
        let (meta, hist) = pretrain_detect_model(
            &cats,
            Some(&vcats),
            mcfg.clone(),
            maml,
            &pc,
            None,
            &mut |v, _| {
                eprintln!(
                    "{name} it {} loss {:.4} acc {:?}",
                    v.iteration, v.train_query_loss, v.accuracy_after_steps
                );
                Ok(())
            },
        )?;
        meta_curves.insert(
            name.into(),
            serde_json::json!({"validation": hist, "train_seconds": t0.elapsed().as_secs_f64()}),
        );
        metas.push((name, meta));
    }

    // 3. Fine-tuning per action: meta-learned init (both) versus random init.
    let held_frags: Vec<Fragment> = test.iter().flat_map(|e| e.1.clone()).collect();
    let random = {
        let m = DetectModel::new(mcfg.clone(), DType::F32)?;
        let p = init_params(&m.specs(), DType::F32, &mut Rng::new(seed + 99))?;
        (m, p)
    };
    let ft = FineTuneConfig {
        steps: 20,
        lr: 0.05,
        threshold: 0.5,
        keep_best: false,
    };
    let mut fine = serde_json::Map::new();
    for (a, name) in names.iter().enumerate() {
        let train = fine_tune_set(&seg_demo_frags, a, wl, 5, &mut rng)?;
        let held = fine_tune_set(&held_frags, a, wl, 1, &mut rng)?;
        let mut per = serde_json::Map::new();
        for (mname, meta) in &metas {
            let (_, curve) = fine_tune(
                &meta.model,
                &meta.params,
                &meta.norm,
                &train,
                &held,
                &ft,
                name,
            )?;
            per.insert(
                format!("maml_{mname}"),
                serde_json::to_value(&curve.balanced_accuracy).unwrap(),
            );
        }
        let (_, curve) = fine_tune(
            &random.0,
            &random.1,
            &metas[0].1.norm,
            &train,
            &held,
            &ft,
            name,
        )?;
        per.insert(
            "random_init".into(),
            serde_json::to_value(&curve.balanced_accuracy).unwrap(),
        );
        per.insert(
            "train_windows".into(),
            serde_json::json!([train.len(), train.iter().filter(|w| w.success).count()]),
        );
        per.insert(
            "heldout_windows".into(),
            serde_json::json!([held.len(), held.iter().filter(|w| w.success).count()]),
        );
        fine.insert(name.to_string(), serde_json::Value::Object(per));
    }
    let out = serde_json::json!({
        "seed": seed, "meta_iterations": iterations, "demos": n_demos,
        "segmentation": segmentation, "maml": meta_curves,
        "fine_tuning_balanced_accuracy_per_step": fine,
    });
    println!("{}", serde_json::to_string_pretty(&out).unwrap());
    Ok(())
}
