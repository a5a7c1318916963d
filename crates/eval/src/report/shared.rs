//! What several report sections print the same way: shares, counts with their confidence
//! interval, and the quick-mode banner over a table.

use super::doc::Block;
use crate::results::Results;
use planguard_metrics::wilson_interval;

pub(super) const QUICK_TABLE_BANNER: &str =
    "Quick mode: reduced counts (a shortened run; not comparable with the paper's numbers).";

/// `x` as a percentage with one decimal (`0.74` -> `74.0%`).
pub(super) fn pct(x: f64) -> String {
    format!("{:.1}%", x * 100.0)
}

/// [`pct`], or `n/a` when there is no share (nothing counted).
pub(super) fn opt_pct(x: Option<f64>) -> String {
    x.map(pct).unwrap_or_else(|| "n/a".into())
}

/// `k (share% [95% Wilson interval])` of `n` executions, e.g. `37 (74.0% [60.4, 84.1])`.
pub(super) fn count_with_ci(k: u64, n: u64) -> String {
    let ci = wilson_interval(k, n, 1.959_963_984_540_054)
        .map(|(lo, hi)| format!(" [{:.1}, {:.1}]", lo * 100.0, hi * 100.0))
        .unwrap_or_default();
    format!(
        "{k} ({}{ci})",
        opt_pct((n > 0).then(|| k as f64 / n as f64))
    )
}

/// The quick-mode banner over a table, when the results come from a shortened run.
pub(super) fn quick(r: &Results, blocks: &mut Vec<Block>) {
    if r.quick {
        blocks.push(Block::Banner(QUICK_TABLE_BANNER.into()));
    }
}
