//! Beyond the paper: the anomaly-detection baseline, from the line of work that needs no
//! failure data (Park et al. 2018; FAIL-Detect, RSS 2025). Per action kind an autoencoder
//! learns the end windows of *successful* fragments only (the plan's demos and D_M's
//! successes; no failed example is ever seen), and the threshold on its reconstruction error
//! is the split-conformal quantile of the scores of the held-out demos' successful ends, for a
//! false-alarm rate of at most [`ANOMALY_ALPHA`] (`planguard_nn::conformal_score_threshold`).

use std::collections::BTreeMap;

use planguard_nn::{self as nn, AnomalyConfig, AnomalyModel, DetectorVerdict, Window};
use planguard_plan::PlanError;
use planguard_plan::{kinds_list, ActionChecker};
use planguard_sim::ActionKind;

use crate::error::{ExperimentError, Result};

/// The false-alarm rate the anomaly baseline's thresholds are set for.
pub const ANOMALY_ALPHA: f64 = 0.05;

/// One autoencoder and threshold per action kind ([`ActionChecker`]).
#[derive(Debug, Clone)]
pub struct AnomalyChecker {
    models: BTreeMap<ActionKind, (AnomalyModel, f64)>,
    window_len: usize,
}

/// The successful end windows of each kind's fragments in `frags` (action index -> kind).
pub(crate) fn successful_ends(
    frags: &[&nn::Fragment],
    act: usize,
    window_len: usize,
) -> Result<Vec<Window>> {
    frags
        .iter()
        .filter(|f| f.action == act && f.success)
        .map(|f| {
            nn::stage_window(&f.seq, nn::Stage::End, window_len).map_err(|e| {
                ExperimentError::Stage {
                    stage: "anomaly baseline".into(),
                    message: e.to_string(),
                }
            })
        })
        .collect()
}

impl AnomalyChecker {
    /// Trains one kind's model on `train` and sets its threshold on `held` (both successful
    /// end windows). Returns the threshold, the held-out windows' false-alarm rate and the
    /// bound on the rate: [`ANOMALY_ALPHA`], or `1 / (n + 1)` when the `n` held-out windows are
    /// too few to bound it at that (the threshold is then their largest score).
    pub fn add(
        &mut self,
        kind: ActionKind,
        train: &[Window],
        held: &[Window],
        cfg: &AnomalyConfig,
    ) -> Result<(f64, f64, f64)> {
        let st = |e: nn::NnError| ExperimentError::Stage {
            stage: format!("anomaly baseline `{kind}`"),
            message: e.to_string(),
        };
        let m = nn::train_anomaly_model(train, cfg).map_err(st)?;
        let scores = m.scores(held).map_err(st)?;
        if scores.is_empty() {
            return Err(ExperimentError::Stage {
                stage: format!("anomaly baseline `{kind}`"),
                message: "no held-out successful end window to set the threshold on".into(),
            });
        }
        let (t, alpha) = match nn::conformal_score_threshold(&scores, ANOMALY_ALPHA) {
            Some(t) => (t, ANOMALY_ALPHA),
            None => (
                scores.iter().copied().fold(f64::MIN, f64::max),
                1.0 / (scores.len() as f64 + 1.0),
            ),
        };
        let fa = scores.iter().filter(|&&s| s > t).count() as f64 / scores.len() as f64;
        self.models.insert(kind, (m, t));
        Ok((t, fa, alpha))
    }

    /// Each kind's model as plain data with its threshold (for the cache).
    pub(crate) fn to_data(&self) -> Result<Vec<(ActionKind, nn::AnomalyModelData, f64)>> {
        self.models
            .iter()
            .map(|(k, (m, t))| {
                Ok((
                    *k,
                    m.to_data().map_err(|e| ExperimentError::Stage {
                        stage: "anomaly baseline".into(),
                        message: e.to_string(),
                    })?,
                    *t,
                ))
            })
            .collect()
    }

    /// A checker from [`AnomalyChecker::to_data`]'s output.
    pub(crate) fn from_data(
        window_len: usize,
        data: &[(ActionKind, nn::AnomalyModelData, f64)],
    ) -> Result<Self> {
        let mut c = Self::new(window_len);
        for (k, d, t) in data {
            let m = AnomalyModel::from_data(d).map_err(|e| ExperimentError::Stage {
                stage: "anomaly baseline".into(),
                message: e.to_string(),
            })?;
            c.models.insert(*k, (m, *t));
        }
        Ok(c)
    }

    /// An empty checker for windows of `window_len` steps.
    pub fn new(window_len: usize) -> Self {
        Self {
            models: BTreeMap::new(),
            window_len,
        }
    }
}

impl ActionChecker for AnomalyChecker {
    fn window_len(&self) -> usize {
        self.window_len
    }

    /// Success when the reconstruction error is at most the threshold; the "probability" is
    /// `t / (t + score)`, 0.5 at the threshold.
    fn check(&self, kind: ActionKind, window: &Window) -> planguard_plan::Result<DetectorVerdict> {
        let (m, t) = self
            .models
            .get(&kind)
            .ok_or_else(|| PlanError::UnknownKind {
                context: "anomaly baseline".into(),
                what: "model".into(),
                kind: kind.label().into(),
                available: kinds_list(self.models.keys()),
            })?;
        let s = m
            .scores(std::slice::from_ref(window))
            .map_err(|e| PlanError::nn("anomaly score", e))?[0];
        Ok(DetectorVerdict {
            success: s <= *t,
            probability: t / (t + s.max(0.0)).max(f64::MIN_POSITIVE),
        })
    }

    fn check_online(
        &self,
        _kind: ActionKind,
        _window: &Window,
    ) -> planguard_plan::Result<Option<DetectorVerdict>> {
        // Trained on end windows only: a running action's window is no end.
        Ok(None)
    }

    fn detector_name(&self, kind: ActionKind) -> String {
        format!("{kind} (anomaly)")
    }
}
