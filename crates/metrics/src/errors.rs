//! Table 3's error counts: each detector's false alarms and missed failures, by failure
//! reason.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::Judgement;

/// How many errors one detector made on one kind of case, in one experiment.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorCount {
    /// The experiment (e.g. `Ours (5) SeR`).
    pub experiment: String,
    /// The detector (action) that judged.
    pub detector: String,
    /// The supervisor's failure reason for missed failures (FN); `None` for false alarms on
    /// actions that truly succeeded (FP have no failure reason).
    pub reason: Option<String>,
    /// False alarms (FP).
    pub fp: u64,
    /// Missed failures (FN).
    pub fn_: u64,
}

impl ErrorCount {
    /// Tallies the errors among `checks` (detector, judgement, the supervisor's failure reason
    /// of the action if it failed) into rows: one per detector and reason for missed failures
    /// (FN), one per detector for false alarms (FP, reason `None`). Correct verdicts are
    /// skipped. Rows come in a fixed order (detectors in [`crate::DETECTOR_ORDER`], then by
    /// reason), so the same checks give the same rows whatever order they arrive in.
    pub fn tally<'a>(
        experiment: &str,
        checks: impl IntoIterator<Item = (&'a str, Judgement, Option<&'a str>)>,
    ) -> Vec<ErrorCount> {
        let mut map: BTreeMap<(usize, String, Option<String>), (u64, u64)> = BTreeMap::new();
        for (det, j, reason) in checks {
            let order = crate::DETECTOR_ORDER
                .iter()
                .position(|d| *d == det)
                .unwrap_or(crate::DETECTOR_ORDER.len());
            match j {
                Judgement::Fp => map.entry((order, det.to_string(), None)).or_default().0 += 1,
                Judgement::Fn => {
                    map.entry((
                        order,
                        det.to_string(),
                        Some(reason.unwrap_or("unknown").to_string()),
                    ))
                    .or_default()
                    .1 += 1
                }
                Judgement::Tp | Judgement::Tn => {}
            }
        }
        map.into_iter()
            .map(|((_, detector, reason), (fp, fn_))| ErrorCount {
                experiment: experiment.to_string(),
                detector,
                reason,
                fp,
                fn_,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_tally_is_ordered_and_skips_correct_verdicts() {
        use Judgement::*;
        let checks = [
            ("transport", Fn, Some("slipped")),
            ("move", Fp, None),
            ("transport", Fn, Some("dropped")),
            ("move", Tp, None),
            ("pick", Tn, Some("missed")),
            ("transport", Fn, Some("slipped")),
            ("move", Fp, None),
        ];
        let rows = ErrorCount::tally("x", checks);
        let got: Vec<(&str, Option<&str>, u64, u64)> = rows
            .iter()
            .map(|r| (r.detector.as_str(), r.reason.as_deref(), r.fp, r.fn_))
            .collect();
        assert_eq!(
            got,
            vec![
                ("move", None, 2, 0),
                ("transport", Some("dropped"), 0, 1),
                ("transport", Some("slipped"), 0, 2),
            ]
        );
        let mut rev = checks;
        rev.reverse();
        assert_eq!(ErrorCount::tally("x", rev), rows);
    }
}
