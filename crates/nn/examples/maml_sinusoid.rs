//! Finn et al. 2017 sinusoid regression, the public sanity check of the MAML implementation.
//!
//! Amplitude U[0.1, 5], phase U[0, pi], x U[-5, 5]; K = 10 shots; a 1-40-40-1 ReLU network; one
//! inner SGD step alpha = 0.01; meta-batch 25; Adam 1e-3. A baseline with the same network and
//! budget is pre-trained jointly on all tasks. Both are evaluated on the same 100 fixed test tasks
//! (10 support points, 100 query points) after 0, 1 and 10 SGD steps of rate 0.01; prints JSON.
//!
//! Example: `cargo run --release -p planguard-nn --example maml_sinusoid -- --iterations 10000 --seed 0`
//! Options: `--iterations N` (default 10000), `--seed S` (0), `--first-order` (also run FOMAML),
//! `--test-tasks N` (100).

use candle_core::{DType, Device, Tensor};
use planguard_nn::layers::{Activation, Mlp};
use planguard_nn::maml::{adapt_path, task_loss};
use planguard_nn::{
    init_params, value_and_grad, Adam, Loss, MamlConfig, MamlTrainer, MetaGradient, Rng, Task,
};
use std::time::Instant;

const K: usize = 10;
const ALPHA: f64 = 0.01;
const META_BATCH: usize = 25;

fn points(rng: &mut Rng, amp: f64, phase: f64, n: usize, grid: bool) -> (Tensor, Tensor) {
    let xs: Vec<f32> = (0..n)
        .map(|i| {
            if grid {
                -5.0 + 10.0 * i as f64 / (n - 1) as f64
            } else {
                rng.range(-5.0, 5.0)
            }
        })
        .map(|x| x as f32)
        .collect();
    let ys: Vec<f32> = xs
        .iter()
        .map(|&x| (amp * (x as f64 - phase).sin()) as f32)
        .collect();
    (
        Tensor::from_vec(xs, (n, 1), &Device::Cpu).unwrap(),
        Tensor::from_vec(ys, (n, 1), &Device::Cpu).unwrap(),
    )
}

fn task(rng: &mut Rng, query_grid: bool) -> Task {
    let amp = rng.range(0.1, 5.0);
    let phase = rng.range(0.0, std::f64::consts::PI);
    let (sx, sy) = points(rng, amp, phase, K, false);
    let (qx, qy) = if query_grid {
        points(rng, amp, phase, 100, true)
    } else {
        points(rng, amp, phase, K, false)
    };
    Task {
        support_x: sx,
        support_y: sy,
        query_x: qx,
        query_y: qy,
    }
}

fn evaluate(net: &Mlp, params: &[Tensor], tests: &[Task]) -> serde_json::Value {
    let steps = [0usize, 1, 10];
    let mut sums = [0.0f64; 3];
    let mut sq = [0.0f64; 3];
    for t in tests {
        let path = adapt_path(
            net,
            params,
            &t.support_x,
            &t.support_y,
            Loss::Mse,
            10,
            ALPHA,
        )
        .unwrap();
        for (i, &s) in steps.iter().enumerate() {
            let l = task_loss(net, &path[s], &t.query_x, &t.query_y, Loss::Mse).unwrap();
            sums[i] += l;
            sq[i] += l * l;
        }
    }
    let n = tests.len() as f64;
    let mut out = serde_json::Map::new();
    for (i, &s) in steps.iter().enumerate() {
        let mean = sums[i] / n;
        let sd = (sq[i] / n - mean * mean).max(0.0).sqrt();
        out.insert(
            format!("mse_after_{s}_steps"),
            serde_json::json!({"mean": mean, "ci95": 1.96 * sd / n.sqrt()}),
        );
    }
    serde_json::Value::Object(out)
}

fn main() {
    planguard_nn::runtime::set_single_threaded();
    planguard_nn::runtime::tune_allocator();
    let args: Vec<String> = std::env::args().collect();
    let get = |name: &str, default: u64| -> u64 {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .map(|v| {
                v.parse()
                    .unwrap_or_else(|_| panic!("{name} needs a number, got {v}"))
            })
            .unwrap_or(default)
    };
    let iterations = get("--iterations", 10000) as usize;
    let seed = get("--seed", 0);
    let n_test = get("--test-tasks", 100) as usize;
    let first_order = args.iter().any(|a| a == "--first-order");

    let net = Mlp {
        widths: vec![1, 40, 40, 1],
        activation: Activation::Relu,
        dtype: DType::F32,
    };
    let init = init_params(&net.specs(), DType::F32, &mut Rng::new(seed)).unwrap();
    let mut trng = Rng::new(seed ^ 0x7E57);
    let tests: Vec<Task> = (0..n_test).map(|_| task(&mut trng, true)).collect();

    let mut results = serde_json::Map::new();
    let mut modes = vec![("maml", MetaGradient::SecondOrder)];
    if first_order {
        modes.push(("first_order_maml", MetaGradient::FirstOrder));
    }
    for (name, mode) in modes {
        let cfg = MamlConfig {
            inner_steps: 1,
            inner_lr: ALPHA,
            outer_lr: 1e-3,
            meta_batch: META_BATCH,
            mode,
            loss: Loss::Mse,
            ..Default::default()
        };
        let mut tr = MamlTrainer::new(init.tensors.clone(), cfg, 0).unwrap();
        let mut rng = Rng::new(seed ^ 0x1234);
        let t0 = Instant::now();
        for _ in 0..iterations {
            let tasks: Vec<Task> = (0..META_BATCH).map(|_| task(&mut rng, false)).collect();
            tr.step(&net, &tasks).unwrap();
        }
        let secs = t0.elapsed().as_secs_f64();
        eprintln!("{name}: {iterations} iterations in {secs:.1} s");
        let mut r = evaluate(&net, &tr.params, &tests);
        r["train_seconds"] = serde_json::json!(secs);
        results.insert(name.to_string(), r);
    }

    // Baseline: joint pre-training on the same task distribution and budget.
    let mut params = init.tensors.clone();
    let mut adam = Adam::new(1e-3);
    let mut rng = Rng::new(seed ^ 0x1234);
    for _ in 0..iterations {
        let mut xs = Vec::new();
        let mut ys = Vec::new();
        for _ in 0..META_BATCH {
            let t = task(&mut rng, false);
            xs.push(t.support_x);
            ys.push(t.support_y);
        }
        let x = Tensor::cat(&xs, 0).unwrap();
        let y = Tensor::cat(&ys, 0).unwrap();
        let (_, g) = value_and_grad(&params, |p| {
            Loss::Mse.compute(&planguard_nn::Functional::forward(&net, p, &x)?, &y)
        })
        .unwrap();
        adam.step(&mut params, &g).unwrap();
    }
    results.insert(
        "pretrained_baseline".into(),
        evaluate(&net, &params, &tests),
    );
    let out = serde_json::json!({
        "protocol": {
            "amplitude": [0.1, 5.0], "phase": [0.0, std::f64::consts::PI], "x": [-5.0, 5.0],
            "shots": K, "network": "1-40-40-1 ReLU", "inner_steps": 1, "inner_lr": ALPHA,
            "meta_batch": META_BATCH, "outer": "Adam 1e-3", "iterations": iterations,
            "test_tasks": n_test, "query_points": 100, "eval_lr": ALPHA, "seed": seed,
            "second_order": "finite-difference Hessian-vector products"
        },
        "results": results,
    });
    println!("{}", serde_json::to_string_pretty(&out).unwrap());
}
