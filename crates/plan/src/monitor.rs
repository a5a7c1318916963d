//! A plan's checks on a stream of states from a robot outside the simulator.
//!
//! The executor judges the actions it runs itself. A real robot runs its own controllers and
//! only needs the judging: it says when an action starts, sends one state row per control
//! step, and says when the action ends. [`StreamMonitor`] gives back what the executor would
//! have decided from the same rows: the end check of the action's Detector ([`end_window`] of
//! its rows, as in fine-tuning) and, with [`Monitor::Online`], alarms during the action from
//! the same [`OnlineWindow`] the executor uses. `planguard monitor` and the Python package
//! are thin front ends of it.

use std::sync::Arc;

use planguard_nn::{resample, DetectorVerdict, Sequence, Window};
use planguard_sim::ActionKind;
use serde::Serialize;

use crate::bundle::FailureAwarePlan;
use crate::checks::{end_window, ActionChecker};
use crate::error::{PlanError, Result};
use crate::options::{ExecuteOptions, Monitor};

/// The online half of monitoring, shared by the executor and [`StreamMonitor`]: every
/// `period` rows of an action (once it has `width` of them), the last `width` rows resampled
/// to the detector's window; `confirm` consecutive failing checks make an alarm.
///
/// It keeps only the rows a window can still need, so a long action costs no more per row
/// than a short one.
#[derive(Debug, Clone)]
pub struct OnlineWindow {
    period: usize,
    width: usize,
    window_len: usize,
    confirm: u32,
    dim: usize,
    /// Rows pushed since the action started.
    rows: usize,
    /// The most recent rows (at most `2 * width`), row-major.
    recent: Vec<f32>,
    failing: u32,
}

impl OnlineWindow {
    /// A check every `period_s` on the last `window_s` seconds of rows at `rate_hz`, on
    /// windows of `window_len` steps; an alarm after `confirm` failing checks in a row.
    pub fn new(
        period_s: f64,
        window_s: f64,
        rate_hz: f64,
        window_len: usize,
        confirm: u32,
    ) -> Result<Self> {
        let bad = |what: &str, v: f64| PlanError::InvalidArgument {
            what: what.into(),
            problem: format!("{v} is not a positive finite number"),
        };
        for (what, v) in [
            ("online period (s)", period_s),
            ("online window (s)", window_s),
            ("rate (Hz)", rate_hz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(what, v));
            }
        }
        if confirm == 0 || window_len == 0 {
            return Err(PlanError::InvalidArgument {
                what: "online monitoring".into(),
                problem: "the confirmation count and the window length must be >= 1".into(),
            });
        }
        Ok(Self {
            period: ((period_s * rate_hz).round() as usize).max(1),
            width: ((window_s * rate_hz).round() as usize).max(2),
            window_len,
            confirm,
            dim: 0,
            rows: 0,
            recent: Vec::new(),
            failing: 0,
        })
    }

    /// Forgets the action's rows and failing checks (a new action starts).
    pub fn reset(&mut self) {
        self.rows = 0;
        self.dim = 0;
        self.recent.clear();
        self.failing = 0;
    }

    /// Adds one row of the running action; returns the window to check when a check is due.
    pub fn push(&mut self, row: &[f32]) -> Result<Option<Window>> {
        if self.rows == 0 {
            self.dim = row.len();
        } else if row.len() != self.dim {
            return Err(PlanError::InvalidArgument {
                what: "state row".into(),
                problem: format!(
                    "{} values, but the action's first row had {}",
                    row.len(),
                    self.dim
                ),
            });
        }
        self.rows += 1;
        self.recent.extend_from_slice(row);
        let keep = self.width * self.dim;
        if self.recent.len() >= 2 * keep {
            self.recent.drain(..self.recent.len() - keep);
        }
        if self.rows < self.width || !self.rows.is_multiple_of(self.period) {
            return Ok(None);
        }
        let last = &self.recent[self.recent.len() - keep..];
        let seq = Sequence::new(last.to_vec(), self.dim)
            .map_err(|e| PlanError::nn("online window", e))?;
        resample(&seq, 0, self.width, self.window_len)
            .map(Some)
            .map_err(|e| PlanError::nn("online window", e))
    }

    /// Records the verdict of the due check (`None`: the checker does not monitor this kind);
    /// true when it completes an alarm.
    pub fn record(&mut self, verdict: Option<&DetectorVerdict>) -> bool {
        match verdict {
            Some(v) if !v.success => {
                self.failing += 1;
                self.failing >= self.confirm
            }
            _ => {
                self.failing = 0;
                false
            }
        }
    }

    /// Rows between two checks.
    pub fn period_rows(&self) -> usize {
        self.period
    }

    /// Rows in each window before resampling.
    pub fn width_rows(&self) -> usize {
        self.width
    }
}

/// How a [`StreamMonitor`] judges. `Default`: end checks only, at the world's 50 Hz, an alarm
/// after 2 failing online checks (the executor's defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSettings {
    /// End checks only, or online checks as well.
    pub monitor: Monitor,
    /// Rows per second (the robot's control rate): turns the online period and window from
    /// seconds into rows.
    pub rate_hz: f64,
    /// Consecutive failing online checks that raise an alarm.
    pub confirm: u32,
    /// Monitor only these kinds online (`None`: every kind).
    pub online_kinds: Option<Vec<ActionKind>>,
}

impl Default for StreamSettings {
    fn default() -> Self {
        let opts = ExecuteOptions::default();
        Self {
            monitor: Monitor::End,
            rate_hz: opts.episode.world.control_hz,
            confirm: opts.online_confirm,
            online_kinds: None,
        }
    }
}

/// An online alarm: the running action is judged failing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OnlineAlarm {
    /// The action's name.
    pub action: String,
    /// The row of the action (0-based) whose check completed the alarm.
    pub row: usize,
    /// The last check's success probability.
    pub probability: f64,
}

/// The end check of one action.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EndCheck {
    /// The action's name (as given to [`StreamMonitor::start`]).
    pub action: String,
    /// Its kind (whose Detector judged it).
    pub kind: ActionKind,
    /// Judged successful.
    pub success: bool,
    /// The Detector's success probability.
    pub probability: f64,
    /// The Detector's threshold.
    pub threshold: f64,
    /// Rows the action had.
    pub rows: usize,
    /// The online alarm during the action, if one was raised (at most one per action).
    pub alarm: Option<OnlineAlarm>,
}

#[derive(Debug)]
struct Running {
    name: String,
    kind: ActionKind,
    rows: Vec<Vec<f64>>,
    alarm: Option<OnlineAlarm>,
}

/// Judges a stream of state rows with a plan's Detectors: [`StreamMonitor::start`] an action,
/// [`StreamMonitor::push`] its rows, [`StreamMonitor::end`] it for the verdict.
///
/// Rows are the plan's detector inputs: its state features, then any columns its detectors
/// read after them (the action's goal, see [`StreamMonitor::input_names`]).
#[derive(Debug)]
pub struct StreamMonitor {
    plan: Arc<FailureAwarePlan>,
    settings: StreamSettings,
    online: Option<OnlineWindow>,
    running: Option<Running>,
    /// Values per row (the plan's inputs), fixed with the plan.
    width: usize,
}

impl StreamMonitor {
    /// A monitor of `plan` with `settings`.
    pub fn new(plan: Arc<FailureAwarePlan>, settings: StreamSettings) -> Result<Self> {
        let online = match settings.monitor {
            Monitor::End => None,
            Monitor::Online { period_s, window_s } => Some(OnlineWindow::new(
                period_s,
                window_s,
                settings.rate_hz,
                plan.manifest().window_len,
                settings.confirm,
            )?),
        };
        Ok(Self {
            width: plan.input_names().len(),
            plan,
            settings,
            online,
            running: None,
        })
    }

    /// The plan.
    pub fn plan(&self) -> &FailureAwarePlan {
        &self.plan
    }

    /// The names of a row's values ([`FailureAwarePlan::input_names`]).
    pub fn input_names(&self) -> Vec<String> {
        self.plan.input_names()
    }

    /// The running action's name, if one is running.
    pub fn running(&self) -> Option<&str> {
        self.running.as_ref().map(|r| r.name.as_str())
    }

    /// Starts an action (an action name of the plan's task, or a kind); the previous one must
    /// have ended.
    pub fn start(&mut self, action: &str) -> Result<()> {
        if let Some(r) = &self.running {
            return Err(PlanError::InvalidArgument {
                what: "action start".into(),
                problem: format!("`{}` is still running: end it first", r.name),
            });
        }
        let kind = self.plan.action_kind(action)?;
        if let Some(o) = &mut self.online {
            o.reset();
        }
        self.running = Some(Running {
            name: action.to_string(),
            kind,
            rows: Vec::new(),
            alarm: None,
        });
        Ok(())
    }

    /// Adds one row to the running action; returns an alarm when an online check completes
    /// one. An action raises at most one alarm (kept in its [`EndCheck`] too): after it, no
    /// more online checks run until the next action.
    pub fn push(&mut self, row: &[f64]) -> Result<Option<OnlineAlarm>> {
        let want = self.width;
        let r = self
            .running
            .as_mut()
            .ok_or_else(|| PlanError::InvalidArgument {
                what: "state row".into(),
                problem: "no action is running: start one first".into(),
            })?;
        if row.len() != want {
            let m = self.plan.manifest();
            let appended = &m.detector_view.appended;
            return Err(PlanError::FeatureLayout {
                context: format!("state row {} of `{}`", r.rows.len(), r.name),
                message: format!(
                    "{} values, but the plan reads {want}: its {} state features{}",
                    row.len(),
                    m.features.len(),
                    if appended.is_empty() {
                        String::new()
                    } else {
                        format!(", then {}", appended.join(", "))
                    }
                ),
            });
        }
        if let Some(i) = row.iter().position(|v| !v.is_finite()) {
            return Err(PlanError::InvalidArgument {
                what: format!("state row {} of `{}`", r.rows.len(), r.name),
                problem: format!("value {i} is {}", row[i]),
            });
        }
        r.rows.push(row.to_vec());
        // One alarm per action: the executor ends the action at its alarm; a robot that goes
        // on gets the end check as usual, without an alarm at every later check.
        let Some(online) = self.online.as_mut().filter(|_| r.alarm.is_none()) else {
            return Ok(None);
        };
        if let Some(kinds) = &self.settings.online_kinds {
            if !kinds.contains(&r.kind) {
                return Ok(None);
            }
        }
        let row32: Vec<f32> = row.iter().map(|v| *v as f32).collect();
        let Some(w) = online.push(&row32)? else {
            return Ok(None);
        };
        let verdict = self.plan.detectors().check_online(r.kind, &w)?;
        if !online.record(verdict.as_ref()) {
            return Ok(None);
        }
        let alarm = OnlineAlarm {
            action: r.name.clone(),
            row: r.rows.len() - 1,
            probability: verdict.map_or(f64::NAN, |v| v.probability),
        };
        r.alarm.get_or_insert_with(|| alarm.clone());
        Ok(Some(alarm))
    }

    /// Ends the running action and judges it with its kind's Detector.
    pub fn end(&mut self) -> Result<EndCheck> {
        let r = self
            .running
            .take()
            .ok_or_else(|| PlanError::InvalidArgument {
                what: "action end".into(),
                problem: "no action is running".into(),
            })?;
        if r.rows.is_empty() {
            return Err(PlanError::InvalidArgument {
                what: format!("action `{}`", r.name),
                problem: "it ended before any state row".into(),
            });
        }
        let checker = self.plan.detectors();
        let w = end_window(&r.rows, checker.window_len())?;
        let v = checker.check(r.kind, &w)?;
        let threshold = self.plan.detector(r.kind).map_or(f64::NAN, |d| d.threshold);
        Ok(EndCheck {
            action: r.name,
            kind: r.kind,
            success: v.success,
            probability: v.probability,
            threshold,
            rows: r.rows.len(),
            alarm: r.alarm,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn verdict(success: bool) -> DetectorVerdict {
        DetectorVerdict {
            success,
            probability: if success { 0.9 } else { 0.1 },
        }
    }

    #[test]
    fn a_check_is_due_every_period_once_the_window_is_full() {
        // 10 Hz: a check every 0.2 s (2 rows) on the last 0.5 s (5 rows).
        let mut o = OnlineWindow::new(0.2, 0.5, 10.0, 3, 1).unwrap();
        let due: Vec<usize> = (1..=12)
            .filter(|&k| o.push(&[k as f32, -(k as f32)]).unwrap().is_some())
            .collect();
        assert_eq!(due, vec![6, 8, 10, 12]);
    }

    #[test]
    fn the_window_is_the_last_rows_resampled() {
        let mut o = OnlineWindow::new(0.1, 0.3, 10.0, 3, 1).unwrap();
        let mut last = None;
        // Many rows, so old ones are dropped from the buffer on the way.
        for k in 1..=40 {
            last = o.push(&[k as f32]).unwrap().or(last);
        }
        assert_eq!(last.unwrap().data, vec![38.0, 39.0, 40.0]);
    }

    #[test]
    fn an_alarm_needs_confirm_failing_checks_in_a_row() {
        let mut o = OnlineWindow::new(0.1, 0.2, 10.0, 2, 2).unwrap();
        assert!(!o.record(Some(&verdict(false))));
        assert!(!o.record(Some(&verdict(true))));
        assert!(!o.record(Some(&verdict(false))));
        assert!(o.record(Some(&verdict(false))));
        o.reset();
        assert!(!o.record(Some(&verdict(false))));
        assert!(!o.record(None));
        assert!(!o.record(Some(&verdict(false))));
    }

    #[test]
    fn a_row_of_another_width_or_bad_settings_are_errors() {
        let mut o = OnlineWindow::new(0.1, 0.2, 10.0, 2, 1).unwrap();
        o.push(&[1.0, 2.0]).unwrap();
        let e = o.push(&[1.0]).unwrap_err().to_string();
        assert!(e.contains("first row had 2"), "{e}");
        assert!(OnlineWindow::new(0.0, 1.0, 10.0, 2, 1).is_err());
        assert!(OnlineWindow::new(0.1, 1.0, f64::NAN, 2, 1).is_err());
        assert!(OnlineWindow::new(0.1, 1.0, 10.0, 2, 0).is_err());
    }
}
