//! LeRobot v3.0 feature statistics: the per-episode `stats/<feature>/<stat>` columns of
//! `meta/episodes/` and their aggregate in `meta/stats.json`.
//!
//! Policies normalise their inputs with these numbers, so they follow LeRobot's own code
//! (`src/lerobot/datasets/compute_stats.py` at v0.4.4, commit
//! 8fff0fde7c79f23a93d845d1a50e985de01f8b8a): min, max, mean, std (population), count, and the
//! quantiles q01, q10, q50, q90 and q99 estimated from a 5000-bin histogram over
//! `[min - 1e-10, max + 1e-10]` with linear interpolation inside a bin. Episodes of fewer than
//! two frames get quantiles equal to the mean, as LeRobot's `_compute_basic_stats` does.
//!
//! One deliberate difference: LeRobot computes float32 features' mean and std in float32 with
//! `E[x^2] - E[x]^2`; here everything is computed in f64 (two-pass), which agrees with it to
//! float32 rounding on well-scaled data and stays exact where float32 loses digits (large
//! offsets).

use serde_json::{json, Value};

use super::Ordered;

/// The quantiles LeRobot writes (`DEFAULT_QUANTILES`), with their keys.
pub(crate) const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];

/// The statistic names in the order LeRobot writes them.
pub(crate) const STAT_NAMES: [&str; 10] = [
    "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99",
];

/// Histogram bins of LeRobot's quantile estimate (`RunningQuantileStats`).
const QUANTILE_BINS: usize = 5000;

/// Padding LeRobot adds around the range before binning.
const EDGE_PAD: f64 = 1e-10;

/// The statistics of one feature over some frames, one value per feature entry.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FeatureStats {
    /// Integer features write min and max as integers (int64 lists, JSON integers).
    pub integer: bool,
    /// Per entry.
    pub min: Vec<f64>,
    /// Per entry.
    pub max: Vec<f64>,
    /// Per entry.
    pub mean: Vec<f64>,
    /// Population standard deviation, per entry.
    pub std: Vec<f64>,
    /// Number of frames.
    pub count: u64,
    /// Per quantile of [`QUANTILES`], per entry.
    pub quantiles: [Vec<f64>; 5],
}

impl FeatureStats {
    /// The statistics of `n` frames of `dim` entries each, row-major in `values`.
    pub fn of_frames(values: &[f64], dim: usize, integer: bool) -> FeatureStats {
        let n = values.len().checked_div(dim).unwrap_or(0);
        let column = |d: usize| -> Vec<f64> { (0..n).map(|t| values[t * dim + d]).collect() };
        let cols: Vec<Vec<f64>> = (0..dim).map(column).collect();
        let min: Vec<f64> = cols
            .iter()
            .map(|c| c.iter().copied().fold(f64::INFINITY, f64::min))
            .collect();
        let max: Vec<f64> = cols
            .iter()
            .map(|c| c.iter().copied().fold(f64::NEG_INFINITY, f64::max))
            .collect();
        let mean: Vec<f64> = cols
            .iter()
            .map(|c| c.iter().sum::<f64>() / n as f64)
            .collect();
        let std = cols
            .iter()
            .zip(&mean)
            .map(|(c, m)| (c.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n as f64).sqrt())
            .collect();
        let per_dim: Vec<[f64; 5]> = cols
            .iter()
            .zip(&mean)
            .zip(min.iter().zip(&max))
            .map(|((c, &m), (&lo, &hi))| {
                if n < 2 {
                    [m; 5]
                } else {
                    histogram_quantiles(c, lo, hi)
                }
            })
            .collect();
        let quantiles = std::array::from_fn(|k| per_dim.iter().map(|q| q[k]).collect());
        FeatureStats {
            integer,
            min,
            max,
            mean,
            std,
            count: n as u64,
            quantiles,
        }
    }

    /// Aggregates per-episode statistics as LeRobot's `aggregate_stats` (v0.4.4) does: min of
    /// mins, max of maxes, count-weighted mean, the pooled variance
    /// `sum(c_i (std_i^2 + (mean_i - mean)^2)) / sum(c_i)`, and count-weighted quantiles.
    pub fn aggregate(parts: &[FeatureStats]) -> Option<FeatureStats> {
        let first = parts.first()?;
        let dim = first.mean.len();
        let total: u64 = parts.iter().map(|p| p.count).sum();
        let weighted = |f: &dyn Fn(&FeatureStats, usize) -> f64, d: usize| -> f64 {
            parts.iter().map(|p| f(p, d) * p.count as f64).sum::<f64>() / total as f64
        };
        let mean: Vec<f64> = (0..dim).map(|d| weighted(&|p, d| p.mean[d], d)).collect();
        let std = (0..dim)
            .map(|d| {
                let m = mean[d];
                weighted(&|p, d| p.std[d] * p.std[d] + (p.mean[d] - m).powi(2), d).sqrt()
            })
            .collect();
        let fold = |f: fn(f64, f64) -> f64, pick: fn(&FeatureStats) -> &Vec<f64>| -> Vec<f64> {
            (0..dim)
                .map(|d| {
                    parts
                        .iter()
                        .map(|p| pick(p)[d])
                        .reduce(f)
                        .unwrap_or(f64::NAN)
                })
                .collect()
        };
        Some(FeatureStats {
            integer: first.integer,
            min: fold(f64::min, |p| &p.min),
            max: fold(f64::max, |p| &p.max),
            mean,
            std,
            count: total,
            quantiles: std::array::from_fn(|k| {
                (0..dim)
                    .map(|d| weighted(&|p, d| p.quantiles[k][d], d))
                    .collect()
            }),
        })
    }

    /// The values of one statistic (one of [`STAT_NAMES`]) as a JSON list: integers for an
    /// integer feature's min and max and for count, floats otherwise.
    pub fn json_values(&self, stat: &str) -> Value {
        let floats = |v: &[f64]| json!(v);
        let ints = |v: &[f64]| json!(v.iter().map(|&x| x as i64).collect::<Vec<_>>());
        match stat {
            "min" if self.integer => ints(&self.min),
            "max" if self.integer => ints(&self.max),
            "min" => floats(&self.min),
            "max" => floats(&self.max),
            "mean" => floats(&self.mean),
            "std" => floats(&self.std),
            "count" => json!([self.count]),
            q => {
                let k = QUANTILES.iter().position(|(_, name)| *name == q);
                k.map_or(Value::Null, |k| floats(&self.quantiles[k]))
            }
        }
    }

    /// Whether a statistic is written as integers (see [`FeatureStats::json_values`]).
    pub fn is_integer_stat(&self, stat: &str) -> bool {
        stat == "count" || (self.integer && (stat == "min" || stat == "max"))
    }

    /// The statistic as f64 values (integers converted), for the Parquet columns.
    pub fn values(&self, stat: &str) -> Vec<f64> {
        match stat {
            "min" => self.min.clone(),
            "max" => self.max.clone(),
            "mean" => self.mean.clone(),
            "std" => self.std.clone(),
            "count" => vec![self.count as f64],
            q => QUANTILES
                .iter()
                .position(|(_, name)| *name == q)
                .map_or_else(Vec::new, |k| self.quantiles[k].clone()),
        }
    }

    /// The JSON object of `meta/stats.json` for this feature, keys in LeRobot's order.
    pub fn to_json(&self) -> Ordered<Value> {
        Ordered(
            STAT_NAMES
                .iter()
                .map(|s| (s.to_string(), self.json_values(s)))
                .collect(),
        )
    }
}

/// The histogram bin edges LeRobot uses: `np.linspace(lo - 1e-10, hi + 1e-10, 5001)`, computed
/// the way numpy does (`start + i * step`, the last edge set to `stop`).
fn bin_edges(lo: f64, hi: f64) -> Vec<f64> {
    let (start, stop) = (lo - EDGE_PAD, hi + EDGE_PAD);
    let step = (stop - start) / QUANTILE_BINS as f64;
    let mut e: Vec<f64> = (0..=QUANTILE_BINS)
        .map(|i| i as f64 * step + start)
        .collect();
    e[QUANTILE_BINS] = stop;
    e
}

/// The [`QUANTILES`] of `values` (within `[lo, hi]`) as LeRobot estimates them: a 5000-bin
/// histogram (`np.histogram`: bins closed on the left, the last also on the right), for each
/// `q` the first bin whose cumulative count reaches `q * n`, and linear interpolation inside
/// it; the first bin gives its left edge.
fn histogram_quantiles(values: &[f64], lo: f64, hi: f64) -> [f64; 5] {
    let edges = bin_edges(lo, hi);
    let mut hist = vec![0f64; QUANTILE_BINS];
    for &x in values {
        if x < edges[0] || x > edges[QUANTILE_BINS] {
            continue;
        }
        let b = edges.partition_point(|&e| e <= x).saturating_sub(1);
        hist[b.min(QUANTILE_BINS - 1)] += 1.0;
    }
    let cumsum: Vec<f64> = hist
        .iter()
        .scan(0.0, |acc, &h| {
            *acc += h;
            Some(*acc)
        })
        .collect();
    QUANTILES.map(|(q, _)| {
        let target = q * values.len() as f64;
        let idx = cumsum.partition_point(|&c| c < target);
        if idx == 0 {
            return edges[0];
        }
        if idx >= cumsum.len() {
            return edges[QUANTILE_BINS];
        }
        let before = cumsum[idx - 1];
        let in_bin = cumsum[idx] - before;
        if in_bin == 0.0 {
            return edges[idx];
        }
        edges[idx] + (target - before) / in_bin * (edges[idx + 1] - edges[idx])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values LeRobot 0.4.4 wrote for `frame_index` 0..5 of one episode (its own recorder, run
    /// once: `stats/frame_index/*` of meta/episodes/chunk-000/file-000.parquet).
    #[test]
    fn quantiles_match_lerobots_recorder_on_0_to_4() {
        let v: Vec<f64> = (0..5).map(f64::from).collect();
        let s = FeatureStats::of_frames(&v, 1, true);
        assert_eq!((s.min[0], s.max[0], s.mean[0], s.count), (0.0, 4.0, 2.0, 5));
        assert!((s.std[0] - std::f64::consts::SQRT_2).abs() < 1e-12);
        let want = [-1e-10, -1e-10, 2.0004, 3.9996, 3.99996];
        for (k, w) in want.iter().enumerate() {
            assert!(
                (s.quantiles[k][0] - w).abs() < 1e-9,
                "{}: {} vs {w}",
                QUANTILES[k].1,
                s.quantiles[k][0]
            );
        }
    }

    /// A constant feature (LeRobot wrote q01 = 4e-16, q50 = 2e-14 for five zeros).
    #[test]
    fn a_constant_feature_has_tiny_quantiles_around_it() {
        let s = FeatureStats::of_frames(&[0.0; 5], 1, true);
        assert_eq!(s.std[0], 0.0);
        assert!((s.quantiles[0][0] - 4e-16).abs() < 1e-17);
        assert!((s.quantiles[2][0] - 2e-14).abs() < 1e-16);
    }

    #[test]
    fn one_frame_gives_the_mean_as_every_quantile() {
        let s = FeatureStats::of_frames(&[1.5, -2.0], 2, false);
        assert_eq!(s.count, 1);
        assert_eq!(s.std, vec![0.0, 0.0]);
        for q in &s.quantiles {
            assert_eq!(q, &vec![1.5, -2.0]);
        }
    }

    #[test]
    fn aggregation_pools_the_variance() {
        let a: Vec<f64> = vec![1.0, 2.0, 3.0];
        let b: Vec<f64> = vec![10.0, 20.0];
        let all: Vec<f64> = a.iter().chain(&b).copied().collect();
        let agg = FeatureStats::aggregate(&[
            FeatureStats::of_frames(&a, 1, false),
            FeatureStats::of_frames(&b, 1, false),
        ])
        .unwrap();
        let direct = FeatureStats::of_frames(&all, 1, false);
        assert_eq!(agg.count, 5);
        assert_eq!((agg.min[0], agg.max[0]), (1.0, 20.0));
        assert!((agg.mean[0] - direct.mean[0]).abs() < 1e-12);
        assert!((agg.std[0] - direct.std[0]).abs() < 1e-12);
        assert_eq!(agg.json_values("count"), json!([5]));
    }

    #[test]
    fn integer_features_write_integer_bounds() {
        let s = FeatureStats::of_frames(&[3.0, 7.0], 1, true);
        assert_eq!(s.json_values("min"), json!([3]));
        assert_eq!(s.json_values("mean"), json!([5.0]));
        let json = s.to_json();
        let keys: Vec<&str> = json.0.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, STAT_NAMES);
    }
}
