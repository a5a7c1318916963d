//! The checks a plan runs after (or during) an action: the [`ActionChecker`] seam, the plan's
//! Detectors ([`DetectorSet`]), the rule-based baseline ([`IntervalChecker`]) and the window
//! they judge ([`end_window`]). The bundle, the executor and the stream monitor all use them.

use std::collections::BTreeMap;

use crate::baseline::IntervalPostcondition;
use planguard_nn::{stage_window, Detector, DetectorVerdict, Sequence, Stage, Window};
use planguard_sim::{ActionKind, ActionTargets, FeatureLayout, GOAL_FEATURES};

use crate::error::{PlanError, Result};

/// Judges an action from a window of its sensor states: the plan's Detectors, or a baseline.
///
/// This is the seam where the paper's detectors, the rule-based baseline and debugging checkers
/// plug into the same executor.
pub trait ActionChecker: Send + Sync {
    /// The steps per window this checker expects.
    fn window_len(&self) -> usize;
    /// Judges a window of an action of `kind`.
    fn check(&self, kind: ActionKind, window: &Window) -> Result<DetectorVerdict>;
    /// Judges a window taken *during* an action of `kind` (online monitoring); `None` when
    /// this checker does not monitor `kind` online. Defaults to [`ActionChecker::check`].
    fn check_online(&self, kind: ActionKind, window: &Window) -> Result<Option<DetectorVerdict>> {
        self.check(kind, window).map(Some)
    }
    /// The name of the detector that judges `kind` (for the per-detector breakdown).
    fn detector_name(&self, kind: ActionKind) -> String {
        kind.label().to_string()
    }
    /// Whether the windows this checker judges carry the action's goal after the state
    /// ([`planguard_sim::GOAL_FEATURES`], computed by the executor from the action's targets
    /// and each row's localisation). Default: no, the state alone.
    fn goal_features(&self) -> bool {
        false
    }
}

/// The rows of `states` (the world's feature layout) with the goal features of `targets`
/// appended to each, from that row's localisation (see [`ActionChecker::goal_features`]).
pub fn with_goal_features(states: &[Vec<f64>], targets: &ActionTargets) -> Result<Vec<Vec<f64>>> {
    let loc = loc_indices()?;
    Ok(states
        .iter()
        .map(|r| {
            let mut row = r.clone();
            row.extend(targets.goal_features(loc.map(|i| r[i])));
            row
        })
        .collect())
}

/// The localisation features' indices in the world's layout (the same with or without object
/// perception, which comes last).
pub(crate) fn loc_indices() -> Result<[usize; 3]> {
    FeatureLayout::new(false)
        .localization()
        .ok_or_else(|| PlanError::FeatureLayout {
            context: "goal features".into(),
            message: "the world's layout has no loc_x, loc_y, loc_yaw".into(),
        })
}

/// The paper's checker: one fine-tuned [`Detector`] per action kind (`Detector_move` serves
/// every move action of the plan, and so on).
#[derive(Debug, Clone)]
pub struct DetectorSet {
    detectors: BTreeMap<ActionKind, Detector>,
    monitors: BTreeMap<ActionKind, Detector>,
    window_len: usize,
    /// The detectors read the goal features after the state.
    goal: bool,
}

/// Whether all `detectors` append the goal features (they must agree, and append nothing else:
/// the goal is the only column the executor knows how to add).
fn common_appended<'a>(
    detectors: impl Iterator<Item = (&'a ActionKind, &'a Detector)>,
) -> Result<bool> {
    let goal: Vec<String> = GOAL_FEATURES.iter().map(|s| s.to_string()).collect();
    let mut first: Option<(ActionKind, bool)> = None;
    for (k, d) in detectors {
        let a = &d.view().appended;
        if !a.is_empty() && *a != goal {
            return Err(PlanError::FeatureLayout {
                context: format!("detector `{k}`"),
                message: format!(
                    "it reads the appended columns {}; the executor can append only the goal ({})",
                    a.join(", "),
                    goal.join(", ")
                ),
            });
        }
        let has = !a.is_empty();
        match first {
            None => first = Some((*k, has)),
            Some((k0, h0)) if h0 != has => {
                return Err(PlanError::FeatureLayout {
                    context: format!("detector `{k}`"),
                    message: format!(
                        "it {} the goal features, detector `{k0}` {}",
                        if has { "reads" } else { "does not read" },
                        if h0 { "does" } else { "does not" }
                    ),
                })
            }
            _ => {}
        }
    }
    Ok(first.is_some_and(|(_, h)| h))
}

impl DetectorSet {
    /// A set from detectors by kind; all must share one window length and input size.
    pub fn new(detectors: BTreeMap<ActionKind, Detector>) -> Result<Self> {
        let mut shape = None;
        for (k, d) in &detectors {
            let c = &d.model().config;
            let s = (c.window_len, c.input_dim);
            match shape {
                None => shape = Some(s),
                Some(s0) if s0 != s => {
                    return Err(PlanError::FeatureLayout {
                        context: format!("detector `{k}`"),
                        message: format!(
                            "window {} x {} features, other detectors use {} x {}",
                            s.0, s.1, s0.0, s0.1
                        ),
                    })
                }
                _ => {}
            }
        }
        let (window_len, _) = shape.ok_or_else(|| PlanError::InvalidArgument {
            what: "detectors".into(),
            problem: "a plan needs at least one detector".into(),
        })?;
        let goal = common_appended(detectors.iter())?;
        Ok(Self {
            detectors,
            monitors: BTreeMap::new(),
            window_len,
            goal,
        })
    }

    /// Adds online monitors: per kind, a Detector fine-tuned to tell a healthy running action
    /// from one that has physically failed (see `learn`). With monitors, online checks use them
    /// (kinds without a monitor are not checked online); without, online checks use the
    /// end-stage detectors, which also flag an action that is simply not finished yet.
    pub fn with_monitors(mut self, monitors: BTreeMap<ActionKind, Detector>) -> Result<Self> {
        let dim = self.input_dim();
        if !monitors.is_empty() && common_appended(monitors.iter())? != self.goal {
            return Err(PlanError::FeatureLayout {
                context: "online monitors".into(),
                message: format!(
                    "they {} the goal features, the detectors {}",
                    if self.goal { "do not read" } else { "read" },
                    if self.goal { "do" } else { "do not" }
                ),
            });
        }
        for (k, d) in &monitors {
            let c = &d.model().config;
            if c.window_len != self.window_len || c.input_dim != dim {
                return Err(PlanError::FeatureLayout {
                    context: format!("online monitor `{k}`"),
                    message: format!(
                        "window {} x {} features, the detectors use {} x {}",
                        c.window_len, c.input_dim, self.window_len, dim
                    ),
                });
            }
        }
        self.monitors = monitors;
        Ok(self)
    }

    /// The online monitors by kind.
    pub fn monitors(&self) -> &BTreeMap<ActionKind, Detector> {
        &self.monitors
    }

    /// The detector of `kind`.
    pub fn get(&self, kind: ActionKind) -> Option<&Detector> {
        self.detectors.get(&kind)
    }

    /// All detectors by kind.
    pub fn detectors(&self) -> &BTreeMap<ActionKind, Detector> {
        &self.detectors
    }

    /// Sets the decision threshold of the detector of `kind` (a probability in [0, 1]);
    /// `false` when the set has no detector of that kind.
    pub fn set_threshold(&mut self, kind: ActionKind, threshold: f64) -> bool {
        match self.detectors.get_mut(&kind) {
            Some(d) => {
                d.threshold = threshold;
                true
            }
            None => false,
        }
    }

    /// The number of state features the detectors read.
    pub fn input_dim(&self) -> usize {
        self.detectors
            .values()
            .next()
            .map_or(0, |d| d.model().config.input_dim)
    }
}

impl ActionChecker for DetectorSet {
    fn window_len(&self) -> usize {
        self.window_len
    }
    fn check(&self, kind: ActionKind, window: &Window) -> Result<DetectorVerdict> {
        let d = self
            .detectors
            .get(&kind)
            .ok_or_else(|| PlanError::UnknownKind {
                context: "plan".into(),
                what: "detector".into(),
                kind: kind.label().into(),
                available: kinds_list(self.detectors.keys()),
            })?;
        d.check(window)
            .map_err(|e| PlanError::nn(format!("detector `{kind}`"), e))
    }
    fn check_online(&self, kind: ActionKind, window: &Window) -> Result<Option<DetectorVerdict>> {
        if self.monitors.is_empty() {
            return self.check(kind, window).map(Some);
        }
        match self.monitors.get(&kind) {
            Some(m) => m
                .check(window)
                .map(Some)
                .map_err(|e| PlanError::nn(format!("online monitor `{kind}`"), e)),
            None => Ok(None),
        }
    }
    fn goal_features(&self) -> bool {
        self.goal
    }
}

/// The rule-based baseline (after Konidaris et al. 2018): per kind, an interval postcondition on
/// the last state of the action.
#[derive(Debug, Clone)]
pub struct IntervalChecker {
    /// The postcondition of each kind.
    pub rules: BTreeMap<ActionKind, IntervalPostcondition>,
    /// Window length used to build the windows (only the last row is read).
    pub window_len: usize,
}

impl ActionChecker for IntervalChecker {
    fn window_len(&self) -> usize {
        self.window_len
    }
    fn check(&self, kind: ActionKind, window: &Window) -> Result<DetectorVerdict> {
        let rule = self
            .rules
            .get(&kind)
            .ok_or_else(|| PlanError::UnknownKind {
                context: "interval baseline".into(),
                what: "postcondition".into(),
                kind: kind.label().into(),
                available: kinds_list(self.rules.keys()),
            })?;
        let last = &window.data[(window.len - 1) * window.dim..window.len * window.dim];
        let ok = rule.holds(last);
        Ok(DetectorVerdict {
            success: ok,
            probability: if ok { 1.0 } else { 0.0 },
        })
    }
    fn detector_name(&self, kind: ActionKind) -> String {
        format!("{kind} (interval)")
    }
}

/// Says "success" to everything: for debugging the executor and for measuring what the plan
/// does without any failure detection.
#[derive(Debug, Clone, Copy)]
pub struct AlwaysSuccess {
    /// Window length to build.
    pub window_len: usize,
}

impl ActionChecker for AlwaysSuccess {
    fn window_len(&self) -> usize {
        self.window_len
    }
    fn check(&self, _kind: ActionKind, _window: &Window) -> Result<DetectorVerdict> {
        Ok(DetectorVerdict {
            success: true,
            probability: 1.0,
        })
    }
    fn detector_name(&self, kind: ActionKind) -> String {
        format!("{kind} (always success)")
    }
}

/// The labels of `k`, comma-separated ("none" when empty): the `available` list of a
/// [`PlanError::UnknownKind`] raised by a checker.
pub fn kinds_list<'a>(k: impl Iterator<Item = &'a ActionKind>) -> String {
    let v: Vec<&str> = k.map(|k| k.label()).collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// Converts recorded sensor rows to a sequence.
fn sequence_of(rows: &[Vec<f64>]) -> Result<Sequence> {
    let dim = rows.first().map_or(0, |r| r.len());
    let data: Vec<f32> = rows
        .iter()
        .flat_map(|r| r.iter().map(|v| *v as f32))
        .collect();
    Sequence::new(data, dim).map_err(|e| PlanError::nn("action states", e))
}

/// The end-stage window of an action's states, exactly as in fine-tuning
/// ([`planguard_nn::stage_window`] of the fragment with [`Stage::End`]).
pub fn end_window(states: &[Vec<f64>], window_len: usize) -> Result<Window> {
    let seq = sequence_of(states)?;
    stage_window(&seq, Stage::End, window_len).map_err(|e| PlanError::nn("end-stage window", e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn end_window_uses_the_last_third() {
        // 9 steps of a 1-feature signal 0..9: the end stage is steps 6..9.
        let states: Vec<Vec<f64>> = (0..9).map(|i| vec![i as f64]).collect();
        let w = end_window(&states, 3).unwrap();
        assert_eq!(w.data, vec![6.0, 7.0, 8.0]);
    }

    #[test]
    fn interval_checker_reads_the_last_row() {
        let rule = IntervalPostcondition {
            features: vec![0],
            lo: vec![0.0],
            hi: vec![1.0],
        };
        let c = IntervalChecker {
            rules: [(ActionKind::Pick, rule)].into_iter().collect(),
            window_len: 2,
        };
        let inside = Window::new(vec![5.0, 0.5], 2, 1).unwrap();
        let outside = Window::new(vec![0.5, 5.0], 2, 1).unwrap();
        assert!(c.check(ActionKind::Pick, &inside).unwrap().success);
        assert!(!c.check(ActionKind::Pick, &outside).unwrap().success);
        let e = c.check(ActionKind::Move, &inside).unwrap_err().to_string();
        assert!(e.contains("move") && e.contains("pick"), "{e}");
    }
}
