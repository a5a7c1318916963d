//! How the learned controllers grip, shared by `planguard learn` and `planguard controllers
//! fit` (one flag set, one default, one meaning).

use clap::Args;
use planguard_controllers::{ControllersConfig, GRIP_FEEDBACK_QUANTILE};

/// The grip's force factor, effort feedback and re-grasps.
#[derive(Args, Debug, Clone)]
pub(crate) struct GripArgs {
    /// Learned controllers grip with this factor times the demos' force (at most the fingers'
    /// 60 N; docs/controllers.md: 2 avoids most slips, but the detectors, which learned the
    /// demos' grip, then judge successful transports failed; demos recorded with `demo
    /// --grip-force 32,44` teach both the firmer grip).
    #[arg(long, default_value_t = 1.0, value_name = "FACTOR")]
    pub grip_margin: f64,
    /// Servo each close command until the finger effort sensors read this quantile of the
    /// demos' holding efforts (0 to 1), which makes up for a weak finger gain without leaving
    /// the efforts the detectors learned; `off` runs the learned force as it is
    /// (docs/controllers.md, "Grip-effort feedback").
    #[arg(long, default_value_t = GRIP_FEEDBACK_QUANTILE.to_string(), value_name = "QUANTILE|off", value_parser = parse_grip_feedback)]
    pub grip_feedback: String,
    /// Times a learned pick grasps again, firmer, after the cube slid out of its fingers
    /// during the lift (0: never).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub regrasps: usize,
}

fn parse_grip_feedback(s: &str) -> Result<String, String> {
    if s == "off" {
        return Ok(s.into());
    }
    match s.parse::<f64>() {
        Ok(q) if (0.0..=1.0).contains(&q) => Ok(s.into()),
        _ => Err(format!("expected a quantile in [0, 1] or `off`, got `{s}`")),
    }
}

impl GripArgs {
    /// The default controllers configuration with these grip settings.
    pub fn config(&self) -> ControllersConfig {
        ControllersConfig {
            grip_margin: self.grip_margin,
            grip_feedback: self.grip_feedback.parse().ok(),
            regrasps: self.regrasps,
            ..ControllersConfig::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grip_feedback_takes_a_quantile_or_off_and_names_a_bad_value() {
        assert_eq!(parse_grip_feedback("0.5").as_deref(), Ok("0.5"));
        assert_eq!(parse_grip_feedback("off").as_deref(), Ok("off"));
        for bad in ["1.5", "-0.1", "median", "NaN"] {
            let e = parse_grip_feedback(bad).unwrap_err();
            assert!(e.contains(bad) && e.contains("[0, 1]"), "{e}");
        }
        let args = |fb: &str| GripArgs {
            grip_margin: 1.0,
            grip_feedback: fb.into(),
            regrasps: 0,
        };
        assert_eq!(args("0.75").config().grip_feedback, Some(0.75));
        assert_eq!(args("off").config().grip_feedback, None);
        assert_eq!(args("off").config().regrasps, 0);
    }
}
