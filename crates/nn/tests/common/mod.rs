//! Synthetic data with known structure for the integration tests.
#![allow(dead_code)]

use planguard_nn::{Fragment, LabeledSequence, Rng, Sequence};

/// Features per step of the synthetic trajectories.
pub const DIM: usize = 4;

/// One step of action `a` at progress `u` in [0, 1]: a ramp, an action level, an action-specific
/// oscillation and a "grasp" flag that is 1 at the end of a successful action.
fn step(a: usize, u: f64, t: usize, success: bool, rng: &mut Rng) -> [f32; DIM] {
    let level = [0.0, 1.5, -1.5][a % 3];
    let freq = [0.3, 0.7, 1.3][a % 3];
    let flag = if success && u > 0.7 { 1.0 } else { 0.0 };
    [
        (u + 0.05 * rng.normal()) as f32,
        (level + 0.2 * rng.normal()) as f32,
        ((freq * t as f64).sin() + 0.1 * rng.normal()) as f32,
        (flag + 0.1 * rng.normal()) as f32,
    ]
}

/// A fragment of action `a` of `len` steps.
pub fn fragment(a: usize, len: usize, success: bool, rng: &mut Rng) -> Fragment {
    let mut data = Vec::with_capacity(len * DIM);
    for t in 0..len {
        let u = t as f64 / (len - 1).max(1) as f64;
        data.extend(step(a, u, t, success, rng));
    }
    Fragment {
        action: a,
        seq: Sequence::new(data, DIM).unwrap(),
        success,
    }
}

/// A demonstration: actions 0, 1, 2 in order with random durations, and its per-step labels.
pub fn demo(rng: &mut Rng) -> (LabeledSequence, Vec<Fragment>) {
    let mut data = Vec::new();
    let mut labels = Vec::new();
    let mut frags = Vec::new();
    for a in 0..3 {
        let len = 20 + rng.below(16);
        let f = fragment(a, len, true, rng);
        data.extend_from_slice(&f.seq.data);
        labels.extend(std::iter::repeat_n(a, len));
        frags.push(f);
    }
    (
        LabeledSequence {
            seq: Sequence::new(data, DIM).unwrap(),
            labels,
        },
        frags,
    )
}
