//! Detector thresholds beyond the fine-tuning's default: calibrated on D_M, or conformal.

use crate::*;

/// A detector whose held-out balanced accuracy at its chosen step is at most this is warned
/// about in the plan's notes and the learning log: it is no better than a coin, and would
/// false-alarm or miss on most executions.
pub const CHANCE_WARNING: f64 = 0.6;

/// What the conformal calibration of one detector or online monitor did
/// ([`FineTuneSettings::alpha`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConformalCalibration {
    /// The asked false-alarm rate.
    pub alpha: f64,
    /// Held-out successful windows scored (a detector's end windows, a monitor's healthy ones).
    pub windows: usize,
    /// The threshold set (`None`: the detector's threshold was kept, see `why`).
    pub threshold: Option<f64>,
    /// Of the held-out successful windows, the share that alarm at the threshold in force.
    pub heldout_false_alarm_rate: f64,
    /// Why no threshold was set (empty when one was).
    pub why: String,
}

/// The end windows of the successful fragments of action `act` in `frags`: what a detector's
/// threshold is calibrated on.
pub(crate) fn successful_end_windows(
    frags: &[nn::Fragment],
    act: usize,
    wl: usize,
) -> std::result::Result<Vec<nn::Window>, nn::NnError> {
    frags
        .iter()
        .filter(|f| f.action == act && f.success)
        .map(|f| nn::stage_window(&f.seq, nn::Stage::End, wl))
        .collect()
}

/// Calibrates `det` (a detector or an online monitor) on `windows`, successful windows it was
/// not trained on, described by `what` in messages ([`conformal_threshold`]); `held_out` says
/// whether they really were held out (if not, nothing is set: the rate would not be bounded),
/// and the threshold in force is left to the caller to set from the result.
pub(crate) fn conformal_calibration(
    det: &nn::Detector,
    windows: &[nn::Window],
    what: &str,
    alpha: f64,
    held_out: bool,
) -> std::result::Result<ConformalCalibration, nn::NnError> {
    let p: Vec<f64> = if windows.is_empty() {
        Vec::new()
    } else {
        det.check_many(windows)?
            .iter()
            .map(|v| v.probability)
            .collect()
    };
    let threshold = if held_out {
        conformal_threshold(&p, alpha)
    } else {
        None
    };
    let t = threshold.unwrap_or(det.threshold);
    let alarms = p.iter().filter(|&&x| x < t).count();
    let why = match (held_out, threshold) {
        (false, _) => "no held-out demos (the demos after --demos-used) to calibrate on".into(),
        (true, None) => format!(
            "{} {what} cannot bound the false-alarm rate at alpha {alpha} (at least {} are needed)",
            p.len(),
            ((1.0 / alpha).ceil() as usize).saturating_sub(1)
        ),
        (true, Some(_)) => String::new(),
    };
    Ok(ConformalCalibration {
        alpha,
        windows: p.len(),
        threshold,
        heldout_false_alarm_rate: if p.is_empty() {
            0.0
        } else {
            alarms as f64 / p.len() as f64
        },
        why,
    })
}

/// The threshold on the success probability that maximises the balanced accuracy of
/// successful (`pos`) against failed (`neg`) end windows: the midpoint of the best gap between
/// consecutive probabilities (the widest one among equally good gaps). `None` if either
/// group is empty.
pub fn calibrate_threshold(pos: &[f64], neg: &[f64]) -> Option<f64> {
    if pos.is_empty() || neg.is_empty() {
        return None;
    }
    let mut all: Vec<(f64, bool)> = pos
        .iter()
        .map(|&p| (p, true))
        .chain(neg.iter().map(|&p| (p, false)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (np, nn_) = (pos.len() as f64, neg.len() as f64);
    // Threshold between all[i-1] and all[i]: everything from i on is judged a success.
    let mut best: Option<(f64, f64, f64)> = None; // (balanced accuracy, gap, threshold)
    let mut neg_below = 0usize;
    let mut pos_below = 0usize;
    for i in 0..=all.len() {
        if i > 0 {
            if all[i - 1].1 {
                pos_below += 1;
            } else {
                neg_below += 1;
            }
        }
        let lo = if i == 0 { 0.0 } else { all[i - 1].0 };
        let hi = if i == all.len() { 1.0 } else { all[i].0 };
        if hi <= lo && i > 0 && i < all.len() {
            continue;
        }
        let bal = 0.5 * (neg_below as f64 / nn_ + (np - pos_below as f64) / np);
        let gap = hi - lo;
        let t = 0.5 * (lo + hi);
        let better = match best {
            None => true,
            Some((b, g, _)) => bal > b + 1e-12 || ((bal - b).abs() <= 1e-12 && gap > g),
        };
        if better {
            best = Some((bal, gap, t));
        }
    }
    best.map(|(_, _, t)| t)
}
