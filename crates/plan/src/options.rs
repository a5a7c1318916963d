//! How to execute a plan ([`ExecuteOptions`]): the runs, what happens after a detected failure
//! ([`Recovery`]) and when the detectors judge ([`Monitor`]). Its own module so that the stream
//! monitor and the executor share the settings without importing each other.

use planguard_sim::{ActionKind, EpisodeConfig};
use serde::{Deserialize, Serialize};

use crate::error::{PlanError, Result};

/// What happens after a detected failure.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Recovery {
    /// Stop the execution (the paper's behaviour).
    #[default]
    None,
    /// Re-attempt a failed retryable action up to this many times, then stop.
    Retry(u32),
}

impl std::str::FromStr for Recovery {
    type Err = PlanError;
    /// `none` or `retry:N`.
    fn from_str(s: &str) -> Result<Self> {
        let bad = || PlanError::InvalidArgument {
            what: "recovery".into(),
            problem: format!("`{s}`: expected `none` or `retry:N` (N >= 1)"),
        };
        if s == "none" {
            return Ok(Recovery::None);
        }
        let n = s.strip_prefix("retry:").ok_or_else(bad)?;
        match n.parse::<u32>() {
            Ok(n) if n >= 1 => Ok(Recovery::Retry(n)),
            _ => Err(bad()),
        }
    }
}

impl std::fmt::Display for Recovery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Recovery::None => f.write_str("none"),
            Recovery::Retry(n) => write!(f, "retry:{n}"),
        }
    }
}

/// When the detectors judge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Monitor {
    /// Once, at the end of each action (the paper).
    #[default]
    End,
    /// Also during each action: every `period_s`, on the last `window_s` seconds of states.
    Online {
        /// Seconds between two online checks.
        period_s: f64,
        /// Seconds of states in each online window.
        window_s: f64,
    },
}

impl std::str::FromStr for Monitor {
    type Err = PlanError;
    /// `end`, `online` (every 0.1 s on the last 1 s) or `online:SECONDS`.
    fn from_str(s: &str) -> Result<Self> {
        let bad = || PlanError::InvalidArgument {
            what: "monitor".into(),
            problem: format!("`{s}`: expected `end`, `online` or `online:SECONDS` (> 0)"),
        };
        match s {
            "end" => Ok(Monitor::End),
            "online" => Ok(Monitor::Online {
                period_s: 0.1,
                window_s: 1.0,
            }),
            _ => {
                let p = s.strip_prefix("online:").ok_or_else(bad)?;
                match p.parse::<f64>() {
                    Ok(p) if p.is_finite() && p > 0.0 => Ok(Monitor::Online {
                        period_s: p,
                        window_s: 1.0,
                    }),
                    _ => Err(bad()),
                }
            }
        }
    }
}

/// How to execute a plan. `Default`: 50 runs, seed 0, no recovery, end-of-action checks, the
/// default world and skills, every kind retryable (`move`, `pick`, `transport`, `place`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecuteOptions {
    /// Number of executions.
    pub runs: usize,
    /// Base seed: execution `i` draws its world and controller noise from `episode_seed(seed, i)`.
    pub seed: u64,
    /// Recovery policy.
    pub recover: Recovery,
    /// When the detectors judge.
    pub monitor: Monitor,
    /// World, skills and supervisor settings (`stop_on_failure` is forced off: the detector
    /// decides, not the truth).
    pub episode: EpisodeConfig,
    /// Action kinds that [`Recovery::Retry`] re-attempts (a detected failure of another kind
    /// stops with [`StopReason::CannotRecover`]).
    pub retryable: Vec<ActionKind>,
    /// Online monitoring raises an alarm after this many consecutive failing checks (>= 1):
    /// a debounce against single noisy windows, at the cost of `(n - 1) * period_s` delay.
    #[serde(default = "default_confirm")]
    pub online_confirm: u32,
    /// Monitor only these kinds online (`None`: every kind the checker monitors).
    #[serde(default)]
    pub online_kinds: Option<Vec<ActionKind>>,
    /// Recovery: once a pick is re-attempted or a lost cube is fetched, every later action of
    /// the execution closes the gripper with this factor on its controller's force (at most
    /// 60 N), the one change recovery makes to the plan's controllers: a cube that
    /// slipped out once slips again at the same force (measured in docs/plan.md: with 1, 0 of
    /// 23 SeR recovery attempts succeeded). Each further re-grasp multiplies it again (2, 4,
    /// ... of the plan's force): with a fixed factor a cube too heavy for twice the force slipped
    /// on every attempt (4 of 11 failed SeR recoveries, docs/plan.md). Default 2; 1 keeps the
    /// plan's own force. Without recovery it has no effect.
    #[serde(default = "default_grip", skip_serializing_if = "is_default_grip")]
    pub recovery_grip: f64,
    /// Recovery: the longest an execution may go on after its first detected failure (s of
    /// execution time; `None`: no bound). Checked at each recovery decision: a detected
    /// failure later than this stops with [`StopReason::RecoveryTimeUp`] rather than trying
    /// again, so a robot that cannot fix its task stops in bounded time, saying why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recovery_time_limit: Option<f64>,
    /// Keep the simulator's record of every execution in [`ExecutionReport::records`], so a
    /// caller can draw maps of chosen executions (`planguard_sim::render_map`) without running
    /// them again. Off by default: a record holds every step's state (about 1-2 MB each).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_records: bool,
}

fn default_confirm() -> u32 {
    3
}

/// Largest grip-force factor repeated re-grasps reach ([`ExecuteOptions::recovery_grip`]
/// compounds): past it the fingers' 60 N cap holds anyway for any learned force of 6 N or more.
pub(crate) const MAX_GRIP_FACTOR: f64 = 10.0;

fn default_grip() -> f64 {
    2.0
}

fn is_default_grip(k: &f64) -> bool {
    *k == default_grip()
}

impl Default for ExecuteOptions {
    fn default() -> Self {
        Self {
            runs: 50,
            seed: 0,
            recover: Recovery::None,
            monitor: Monitor::End,
            episode: EpisodeConfig::default(),
            retryable: vec![
                ActionKind::Move,
                ActionKind::Pick,
                ActionKind::Transport,
                ActionKind::Place,
            ],
            online_confirm: default_confirm(),
            online_kinds: None,
            recovery_grip: default_grip(),
            recovery_time_limit: None,
            keep_records: false,
        }
    }
}

impl ExecuteOptions {
    /// Sets the number of executions.
    pub fn runs(mut self, runs: usize) -> Self {
        self.runs = runs;
        self
    }
    /// Sets the base seed.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Sets the recovery policy.
    pub fn recover(mut self, recover: Recovery) -> Self {
        self.recover = recover;
        self
    }
    /// Sets the monitoring mode.
    pub fn monitor(mut self, monitor: Monitor) -> Self {
        self.monitor = monitor;
        self
    }
    /// Sets how many consecutive failing online checks raise an alarm.
    pub fn online_confirm(mut self, n: u32) -> Self {
        self.online_confirm = n;
        self
    }
    /// Sets the world and skill settings.
    pub fn episode(mut self, episode: EpisodeConfig) -> Self {
        self.episode = episode;
        self
    }
    /// Bounds the time recovery may take ([`ExecuteOptions::recovery_time_limit`], seconds).
    pub fn recovery_time_limit(mut self, seconds: f64) -> Self {
        self.recovery_time_limit = Some(seconds);
        self
    }

    /// Sets the grip-force factor after a lost cube is fetched ([`ExecuteOptions::recovery_grip`]).
    pub fn recovery_grip(mut self, factor: f64) -> Self {
        self.recovery_grip = factor;
        self
    }
    /// Keeps (or not) every execution's simulator record in [`ExecutionReport::records`].
    pub fn keep_records(mut self, keep: bool) -> Self {
        self.keep_records = keep;
        self
    }

    pub(crate) fn validate(&self) -> Result<()> {
        if self.online_confirm == 0 {
            return Err(PlanError::InvalidArgument {
                what: "online_confirm".into(),
                problem: "must be at least 1".into(),
            });
        }
        if !(self.recovery_grip.is_finite() && (0.1..=10.0).contains(&self.recovery_grip)) {
            return Err(PlanError::InvalidArgument {
                what: "recovery_grip".into(),
                problem: format!("{} is not a factor in 0.1..=10", self.recovery_grip),
            });
        }
        if let Some(t) = self.recovery_time_limit {
            if !(t.is_finite() && t > 0.0) {
                return Err(PlanError::InvalidArgument {
                    what: "recovery_time_limit".into(),
                    problem: format!("{t} is not a time > 0 s"),
                });
            }
        }
        if self.runs == 0 {
            return Err(PlanError::InvalidArgument {
                what: "runs".into(),
                problem: "must be at least 1".into(),
            });
        }
        if self.online_kinds.is_some() && !matches!(self.monitor, Monitor::Online { .. }) {
            return Err(PlanError::InvalidArgument {
                what: "online_kinds".into(),
                problem: "chooses the kinds monitored online, but the monitoring is at the end \
                          of each action only (use the online monitor, `--monitor online`)"
                    .into(),
            });
        }
        if let Monitor::Online { period_s, window_s } = self.monitor {
            if !(period_s.is_finite() && period_s > 0.0 && window_s.is_finite() && window_s > 0.0) {
                return Err(PlanError::InvalidArgument {
                    what: "monitor".into(),
                    problem: format!(
                        "period {period_s} s and window {window_s} s must be positive"
                    ),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovery_and_monitor_parse() {
        assert_eq!("none".parse::<Recovery>().unwrap(), Recovery::None);
        assert_eq!("retry:2".parse::<Recovery>().unwrap(), Recovery::Retry(2));
        assert!("retry:0".parse::<Recovery>().is_err());
        assert!("again".parse::<Recovery>().is_err());
        assert_eq!("end".parse::<Monitor>().unwrap(), Monitor::End);
        assert_eq!(
            "online:0.2".parse::<Monitor>().unwrap(),
            Monitor::Online {
                period_s: 0.2,
                window_s: 1.0
            }
        );
        assert!("online:-1".parse::<Monitor>().is_err());
        assert!("online:nan".parse::<Monitor>().is_err());
    }
}
