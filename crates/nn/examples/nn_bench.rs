//! Timings of the three operations at B=32, S=40, F=24 (median of repeated runs):
//! a BiLSTM training step (hidden 64), a transformer training step (2 layers, d_model 64, 4 heads,
//! ff 128), each forward + backward + Adam, and a single-window Detector check.
//!
//! Example: `RAYON_NUM_THREADS=1 cargo run --release -p planguard-nn --example nn_bench`
//! (candle reads RAYON_NUM_THREADS for its matmuls; on 2 shared cores one thread is fastest.)
//! Options: `--reps N` (default 30), `--only lstm|transformer|check`, `--threads N` (the worker
//! pool the nets' own parallel parts run on: the BiLSTM's two directions; default 1).
//! Reports the median wall time and the mean on-CPU time of the (single) compute thread; on a
//! loaded machine the CPU time is the fairer figure.

use candle_core::{DType, Device, Tensor};
use planguard_nn::{
    init_params, value_and_grad, ActionModel, ActionModelConfig, Adam, DetectModel,
    DetectModelConfig, Detector, Functional, Loss, Normalizer, Rng, Window,
};
use std::time::Instant;

const B: usize = 32;
const S: usize = 40;
const F: usize = 24;

/// CPU time of this thread in ns (Linux `/proc/thread-self/schedstat`), robust to other
/// processes competing for the cores; None elsewhere.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// (median wall ms, mean on-CPU ms of this thread) over `reps` runs after 3 warm-ups.
fn median_ms(mut f: impl FnMut(), reps: usize) -> (f64, Option<f64>) {
    for _ in 0..3 {
        f();
    }
    let c0 = thread_cpu_ns();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let cpu = c0
        .zip(thread_cpu_ns())
        .map(|(a, b)| (b - a) as f64 / 1e6 / reps as f64);
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (t[t.len() / 2], cpu)
}

fn train_step_ms<M: Functional>(
    model: &M,
    specs: &[planguard_nn::ParamSpec],
    classes: u32,
    reps: usize,
) -> (f64, Option<f64>) {
    let mut rng = Rng::new(0);
    let mut params = init_params(specs, DType::F32, &mut rng).unwrap().tensors;
    let x: Vec<f32> = (0..B * S * F).map(|_| rng.normal() as f32).collect();
    let x = Tensor::from_vec(x, (B, S, F), &Device::Cpu).unwrap();
    let y: Vec<u32> = (0..B as u32).map(|i| i % classes).collect();
    let y = Tensor::from_vec(y, B, &Device::Cpu).unwrap();
    let mut opt = Adam::new(1e-3);
    median_ms(
        || {
            let (_, g) = value_and_grad(&params, |p| {
                Loss::CrossEntropy.compute(&model.forward(p, &x)?, &y)
            })
            .unwrap();
            opt.step(&mut params, &g).unwrap();
        },
        reps,
    )
}

fn main() {
    planguard_nn::set_single_threaded();
    planguard_nn::tune_allocator();
    let args: Vec<String> = std::env::args().collect();
    let reps = args
        .iter()
        .position(|a| a == "--reps")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(30usize);
    let only = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1))
        .cloned()
        .unwrap_or_default();
    let threads = args
        .iter()
        .position(|a| a == "--threads")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(1usize);
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| bench(reps, &only, threads));
}

fn bench(reps: usize, only: &str, threads: usize) {
    let want = |k: &str| only.is_empty() || only == k;
    let skip = (f64::NAN, None);

    let lstm = ActionModel::new(
        ActionModelConfig {
            input_dim: F,
            hidden: 64,
            num_classes: 5,
            window_len: S,
            stride: 5,
            inference_stride: 1,
        },
        DType::F32,
    )
    .unwrap();
    let lstm_ms = if want("lstm") {
        train_step_ms(&lstm, &lstm.specs(), 5, reps)
    } else {
        skip
    };

    let dcfg = DetectModelConfig {
        input_dim: F,
        window_len: S,
        ..Default::default()
    };
    let tf = DetectModel::new(dcfg, DType::F32).unwrap();
    let tf_ms = if want("transformer") {
        train_step_ms(&tf, &tf.specs(), 2, reps)
    } else {
        skip
    };

    let params = init_params(&tf.specs(), DType::F32, &mut Rng::new(1)).unwrap();
    let det = Detector::new("bench", tf, params, Normalizer::identity(F), 0.5).unwrap();
    let mut rng = Rng::new(2);
    let w = Window::new((0..S * F).map(|_| rng.normal() as f32).collect(), S, F).unwrap();
    let batch_ms = if want("check") {
        let ws = vec![w.clone(); B];
        median_ms(
            || {
                det.check_many(&ws).unwrap();
            },
            reps,
        )
    } else {
        skip
    };
    let check_candle_ms = if want("check") {
        let one = [w.clone()];
        median_ms(
            || {
                det.check_many(&one).unwrap();
            },
            reps * 20,
        )
    } else {
        skip
    };
    let check_ms = if want("check") {
        median_ms(
            || {
                det.check(&w).unwrap();
            },
            reps * 20,
        )
    } else {
        skip
    };

    let out = serde_json::json!({
        "batch": B, "steps": S, "features": F,
        "pool_threads": threads,
        "rayon_num_threads": std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
        "bilstm_train_step_ms": {"wall_median": lstm_ms.0, "cpu_mean": lstm_ms.1},
        "transformer_train_step_ms": {"wall_median": tf_ms.0, "cpu_mean": tf_ms.1},
        "detector_check_ms": {"wall_median": check_ms.0, "cpu_mean": check_ms.1},
        "detector_check_one_window_through_candle_ms": {"wall_median": check_candle_ms.0, "cpu_mean": check_candle_ms.1},
        "detector_check_many_32_ms": {"wall_median": batch_ms.0, "cpu_mean": batch_ms.1},
        "reference_pytorch_2_threads_ms": {"bilstm": 8.6, "transformer": 11.2, "check": 0.40},
    });
    println!("{}", serde_json::to_string_pretty(&out).unwrap());
}
