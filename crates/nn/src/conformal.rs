//! Split-conformal thresholds: from the scores of `n` held-out *successful* windows, a
//! threshold that a new, exchangeable successful window crosses with probability at most
//! `alpha`. One rule serves both directions: a detector alarms when its success probability is
//! low ([`conformal_threshold`]), an anomaly model when its score is high
//! ([`conformal_score_threshold`]).

/// The split-conformal threshold for a false-alarm rate of at most `alpha` on successful
/// windows, from the success probabilities `scores` of `n` held-out successful windows: the
/// `k`-th smallest score with `k = floor(alpha (n + 1))`. A window alarms when its probability
/// is below the threshold, so a new exchangeable successful window alarms with probability at
/// most `k / (n + 1) <= alpha`. `None` when `k` is 0: too few windows to bound the rate at
/// `alpha` (at least `1 / alpha - 1` are needed).
pub fn conformal_threshold(scores: &[f64], alpha: f64) -> Option<f64> {
    let n = scores.len();
    let k = (alpha * (n as f64 + 1.0)).floor() as usize;
    if k == 0 || n == 0 {
        return None;
    }
    let mut v = scores.to_vec();
    v.sort_by(f64::total_cmp);
    Some(v[k.min(n) - 1])
}

/// [`conformal_threshold`] for scores that are *high* on failures (anomaly scores): the
/// `ceil((1 - alpha) (n + 1))`-th smallest of the `n` held-out successful windows' scores. A
/// window alarms when its score is above it. `None` when that rank exceeds `n` (fewer than
/// `1 / alpha - 1` windows).
pub fn conformal_score_threshold(scores: &[f64], alpha: f64) -> Option<f64> {
    let negated: Vec<f64> = scores.iter().map(|s| -s).collect();
    conformal_threshold(&negated, alpha).map(|t| -t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conformal_threshold_bounds_false_alarms_on_successes() {
        // 19 scores: k = floor(0.1 * 20) = 2, the second smallest.
        let s: Vec<f64> = (1..=19).map(|i| i as f64 / 20.0).collect();
        assert_eq!(conformal_threshold(&s, 0.1), Some(0.1));
        // Exchangeable successes alarm at most alpha of the time (here: 1 of 19 below 0.1).
        let t = conformal_threshold(&s, 0.1).unwrap();
        assert!(s.iter().filter(|&&x| x < t).count() as f64 / 19.0 <= 0.1);
        // Too few windows for the rate: no threshold.
        assert_eq!(conformal_threshold(&s[..8], 0.1), None);
        assert_eq!(conformal_threshold(&[], 0.5), None);
        assert_eq!(conformal_threshold(&[0.7, 0.2, 0.9], 0.5), Some(0.7));
    }

    #[test]
    fn conformal_score_threshold_takes_the_upper_rank() {
        let s: Vec<f64> = (1..=19).map(f64::from).collect();
        // ceil(0.9 * 20) = 18: the 18th smallest.
        assert_eq!(conformal_score_threshold(&s, 0.1), Some(18.0));
        assert_eq!(conformal_score_threshold(&s[..5], 0.1), None);
        assert_eq!(conformal_score_threshold(&[], 0.1), None);
    }
}
