//! The meta-gradient must equal the derivative of the full outer loss (query loss after K inner
//! SGD steps), checked by central finite differences on a small Detect Model; first-order MAML
//! must be measurably different (otherwise the "second-order" path would be untested).

use candle_core::{DType, Device, Tensor};
use planguard_nn::maml::{meta_gradient, outer_loss};
use planguard_nn::{
    flatten, init_params, DetectModel, DetectModelConfig, Loss, MamlConfig, MetaGradient, ParamSet,
    Rng, Task,
};

fn tiny() -> DetectModelConfig {
    DetectModelConfig {
        input_dim: 2,
        window_len: 3,
        d_model: 4,
        heads: 2,
        layers: 1,
        ff_dim: 4,
        num_classes: 2,
    }
}

fn task(dtype: DType, rng: &mut Rng) -> Task {
    let n = 6;
    let mk = |rng: &mut Rng, shift: f64| -> (Tensor, Tensor) {
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..n {
            let c = (i % 2) as f64;
            for _ in 0..6 {
                x.push(rng.normal() + shift * c);
            }
            y.push((i % 2) as u32);
        }
        (
            Tensor::from_vec(x, (n, 3, 2), &Device::Cpu)
                .unwrap()
                .to_dtype(dtype)
                .unwrap(),
            Tensor::from_vec(y, n, &Device::Cpu).unwrap(),
        )
    };
    let (sx, sy) = mk(rng, 1.0);
    let (qx, qy) = mk(rng, 1.0);
    Task {
        support_x: sx,
        support_y: sy,
        query_x: qx,
        query_y: qy,
    }
}

fn task_to(t: &Task, dtype: DType) -> Task {
    Task {
        support_x: t.support_x.to_dtype(dtype).unwrap(),
        support_y: t.support_y.clone(),
        query_x: t.query_x.to_dtype(dtype).unwrap(),
        query_y: t.query_y.clone(),
    }
}

/// Central differences of the outer loss, one coordinate at a time, in f64.
fn finite_difference(
    model: &DetectModel,
    params: &ParamSet,
    task: &Task,
    cfg: &MamlConfig,
) -> Vec<f64> {
    let h = 1e-5;
    let mut out = Vec::new();
    for (i, t) in params.tensors.iter().enumerate() {
        let shape = t.dims().to_vec();
        let base = t.flatten_all().unwrap().to_vec1::<f64>().unwrap();
        for j in 0..base.len() {
            let eval = |delta: f64| {
                let mut v = base.clone();
                v[j] += delta;
                let mut ps = params.tensors.clone();
                ps[i] = Tensor::from_vec(v, shape.as_slice(), &Device::Cpu).unwrap();
                outer_loss(model, &ps, task, cfg).unwrap()
            };
            out.push((eval(h) - eval(-h)) / (2.0 * h));
        }
    }
    out
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt();
    let den: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    num / den
}

fn check(k: usize) {
    let mut rng = Rng::new(42 + k as u64);
    let model64 = DetectModel::new(tiny(), DType::F64).unwrap();
    let params64 = init_params(&model64.specs(), DType::F64, &mut rng).unwrap();
    let task64 = task(DType::F64, &mut rng);
    let cfg = MamlConfig {
        inner_steps: k,
        inner_lr: 0.5,
        mode: MetaGradient::SecondOrder,
        loss: Loss::CrossEntropy,
        ..Default::default()
    };
    let reference = finite_difference(&model64, &params64, &task64, &cfg);

    let (_, g64) = meta_gradient(&model64, &params64.tensors, &task64, &cfg).unwrap();
    let e64 = rel_err(&flatten(&g64).unwrap(), &reference);

    let model32 = DetectModel::new(tiny(), DType::F32).unwrap();
    let params32 = params64.to_dtype(DType::F32).unwrap();
    let task32 = task_to(&task64, DType::F32);
    let (_, g32) = meta_gradient(&model32, &params32.tensors, &task32, &cfg).unwrap();
    let e32 = rel_err(&flatten(&g32).unwrap(), &reference);

    let fo = MamlConfig {
        mode: MetaGradient::FirstOrder,
        ..cfg.clone()
    };
    let (_, gfo) = meta_gradient(&model64, &params64.tensors, &task64, &fo).unwrap();
    let efo = rel_err(&flatten(&gfo).unwrap(), &reference);

    eprintln!("K={k}: rel err f64 {e64:.2e}, f32 {e32:.2e}, first-order {efo:.2e}");
    assert!(e64 < 1e-6, "K={k}: f64 second-order relative error {e64}");
    assert!(e32 < 1e-3, "K={k}: f32 second-order relative error {e32}");
    assert!(
        efo > 1e-2,
        "K={k}: first-order should differ, relative error only {efo}"
    );
}

#[test]
fn second_order_meta_gradient_matches_finite_differences_k1() {
    check(1);
}

#[test]
fn second_order_meta_gradient_matches_finite_differences_k3() {
    check(3);
}
