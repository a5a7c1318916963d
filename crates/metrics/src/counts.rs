//! TP/TN/FP/FN counting with the paper's meanings, accuracy, #ES/#EF and Wilson intervals.

use serde::{Deserialize, Serialize};

/// One detector verdict set beside the supervisor's ground truth, classified the paper's way
/// (section 4.2):
///
/// | detector says | action truly | class |
/// | --- | --- | --- |
/// | success | succeeded | [`Judgement::Tp`] |
/// | failure | failed | [`Judgement::Tn`] (a failure correctly detected) |
/// | failure | succeeded | [`Judgement::Fp`] (a false alarm) |
/// | success | failed | [`Judgement::Fn`] (a missed failure) |
///
/// Accuracy is `(TP + TN) / cnt`. Seen as a *failure* detector, TN are its hits, FP its false
/// alarms and FN its misses; [`ConfusionCounts::failure_precision`] and
/// [`ConfusionCounts::failure_recall`] report it that way.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Judgement {
    /// Judged success, truly succeeded.
    Tp,
    /// Judged failure, truly failed: the execution rightly stops here.
    Tn,
    /// Judged failure, truly succeeded: the plan stops for nothing.
    Fp,
    /// Judged success, truly failed: the plan goes on after a broken action.
    Fn,
}

impl Judgement {
    /// Classifies a verdict against the truth.
    pub fn classify(judged_success: bool, truly_success: bool) -> Self {
        match (judged_success, truly_success) {
            (true, true) => Judgement::Tp,
            (false, false) => Judgement::Tn,
            (false, true) => Judgement::Fp,
            (true, false) => Judgement::Fn,
        }
    }

    /// True where the verdict matches the truth (TP or TN).
    pub fn is_correct(self) -> bool {
        matches!(self, Judgement::Tp | Judgement::Tn)
    }
}

/// Counts of each [`Judgement`] over many checks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConfusionCounts {
    /// Judged success, truly succeeded.
    pub tp: u64,
    /// Judged failure, truly failed.
    pub tn: u64,
    /// Judged failure, truly succeeded.
    pub fp: u64,
    /// Judged success, truly failed.
    pub fn_: u64,
}

impl ConfusionCounts {
    /// Adds one judgement.
    pub fn add(&mut self, j: Judgement) {
        match j {
            Judgement::Tp => self.tp += 1,
            Judgement::Tn => self.tn += 1,
            Judgement::Fp => self.fp += 1,
            Judgement::Fn => self.fn_ += 1,
        }
    }

    /// Adds all counts of `other`.
    pub fn merge(&mut self, other: &ConfusionCounts) {
        self.tp += other.tp;
        self.tn += other.tn;
        self.fp += other.fp;
        self.fn_ += other.fn_;
    }

    /// Total number of checks (the paper's `cnt`).
    pub fn cnt(&self) -> u64 {
        self.tp + self.tn + self.fp + self.fn_
    }

    /// `(TP + TN) / cnt`, or `None` when nothing was checked.
    pub fn accuracy(&self) -> Option<f64> {
        ratio(self.tp + self.tn, self.cnt())
    }

    /// Of the alarms raised, the share that were real failures: `TN / (TN + FP)`.
    pub fn failure_precision(&self) -> Option<f64> {
        ratio(self.tn, self.tn + self.fp)
    }

    /// Of the real failures, the share that raised an alarm: `TN / (TN + FN)`.
    pub fn failure_recall(&self) -> Option<f64> {
        ratio(self.tn, self.tn + self.fn_)
    }

    /// 95% Wilson score interval of the accuracy, or `None` when nothing was checked.
    pub fn accuracy_interval(&self) -> Option<(f64, f64)> {
        wilson_interval(self.tp + self.tn, self.cnt(), 1.959_963_984_540_054)
    }
}

fn ratio(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

/// The Wilson score interval for `successes` out of `n` at normal quantile `z`
/// (1.96 for 95%). Unlike the normal approximation it stays inside [0, 1] and behaves at
/// 0% and 100%, which matter here: a good detector often scores near 100% on a few dozen checks.
pub fn wilson_interval(successes: u64, n: u64, z: f64) -> Option<(f64, f64)> {
    if n == 0 || successes > n {
        return None;
    }
    let n_f = n as f64;
    let p = successes as f64 / n_f;
    let z2 = z * z;
    let denom = 1.0 + z2 / n_f;
    let centre = (p + z2 / (2.0 * n_f)) / denom;
    let half = z * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt() / denom;
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// How one plan execution ended, from its sequence of judgements (one per executed action, in
/// order; the executor stops at the first verdict "failure").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExecutionSummary {
    /// Every action of the plan executed, truly succeeded and was judged so (the paper's #ES).
    Success,
    /// Stopped by a correctly detected failure (a TN; the paper's #EF).
    StoppedByDetectedFailure,
    /// Stopped by a false alarm (an FP).
    StoppedByFalseAlarm,
    /// Ran to the end, but some action had failed unnoticed (an FN).
    CompletedWithMissedFailure,
    /// Ended before the plan's last action for another reason (e.g. invalid physics).
    Incomplete,
}

impl ExecutionSummary {
    /// Summarises the judgements of one execution of a plan with `plan_len` actions.
    pub fn from_judgements(judgements: &[Judgement], plan_len: usize) -> Self {
        match judgements.last() {
            Some(Judgement::Tn) => ExecutionSummary::StoppedByDetectedFailure,
            Some(Judgement::Fp) => ExecutionSummary::StoppedByFalseAlarm,
            _ if judgements.len() < plan_len => ExecutionSummary::Incomplete,
            _ if judgements.contains(&Judgement::Fn) => {
                ExecutionSummary::CompletedWithMissedFailure
            }
            _ => ExecutionSummary::Success,
        }
    }
}

/// One row of the paper's Tables 1-3: counts over all checks of all executions, plus #ES and #EF.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TableRow {
    /// Confusion counts over every check of every execution.
    pub counts: ConfusionCounts,
    /// Number of executions.
    pub executions: u64,
    /// Executions that succeeded with every action judged so (#ES).
    pub es: u64,
    /// Executions stopped by a correctly detected failure (#EF).
    pub ef: u64,
}

impl TableRow {
    /// Adds one execution given its judgements in order and the plan's length.
    pub fn add_execution(&mut self, judgements: &[Judgement], plan_len: usize) {
        for &j in judgements {
            self.counts.add(j);
        }
        self.executions += 1;
        match ExecutionSummary::from_judgements(judgements, plan_len) {
            ExecutionSummary::Success => self.es += 1,
            ExecutionSummary::StoppedByDetectedFailure => self.ef += 1,
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Judgement::*;

    #[test]
    fn classify_uses_the_papers_meanings() {
        assert_eq!(Judgement::classify(true, true), Tp);
        assert_eq!(Judgement::classify(false, false), Tn);
        assert_eq!(Judgement::classify(false, true), Fp);
        assert_eq!(Judgement::classify(true, false), Fn);
    }

    #[test]
    fn papers_table1_ours_ser_accuracy() {
        // Table 1, Ours (5), SeR: 130 TP, 8 TN, 8 FP, 6 FN -> 90.8%.
        let c = ConfusionCounts {
            tp: 130,
            tn: 8,
            fp: 8,
            fn_: 6,
        };
        assert_eq!(c.cnt(), 152);
        assert!((c.accuracy().unwrap() - 0.9079).abs() < 1e-3);
        assert!((c.failure_precision().unwrap() - 0.5).abs() < 1e-12);
        assert!((c.failure_recall().unwrap() - 8.0 / 14.0).abs() < 1e-12);
    }

    #[test]
    fn empty_counts_have_no_ratios() {
        let c = ConfusionCounts::default();
        assert_eq!(c.accuracy(), None);
        assert_eq!(c.accuracy_interval(), None);
        assert_eq!(c.failure_recall(), None);
    }

    #[test]
    fn wilson_matches_reference_values() {
        // 8 of 10 at 95%: (0.4902, 0.9433), the textbook example values.
        let (lo, hi) = wilson_interval(8, 10, 1.96).unwrap();
        assert!((lo - 0.4902).abs() < 1e-3, "{lo}");
        assert!((hi - 0.9433).abs() < 1e-3, "{hi}");
        let (lo, hi) = wilson_interval(10, 10, 1.96).unwrap();
        assert!(lo > 0.69 && lo < 0.73 && hi == 1.0, "{lo} {hi}");
        assert_eq!(wilson_interval(3, 2, 1.96), None);
    }

    #[test]
    fn execution_summaries() {
        assert_eq!(
            ExecutionSummary::from_judgements(&[Tp, Tp, Tp, Tp], 4),
            ExecutionSummary::Success
        );
        assert_eq!(
            ExecutionSummary::from_judgements(&[Tp, Tn], 4),
            ExecutionSummary::StoppedByDetectedFailure
        );
        assert_eq!(
            ExecutionSummary::from_judgements(&[Fp], 4),
            ExecutionSummary::StoppedByFalseAlarm
        );
        assert_eq!(
            ExecutionSummary::from_judgements(&[Tp, Fn, Tp, Tp], 4),
            ExecutionSummary::CompletedWithMissedFailure
        );
        assert_eq!(
            ExecutionSummary::from_judgements(&[Tp, Tp], 4),
            ExecutionSummary::Incomplete
        );
    }

    #[test]
    fn table_row_counts_es_and_ef() {
        let mut row = TableRow::default();
        row.add_execution(&[Tp, Tp, Tp, Tp], 4);
        row.add_execution(&[Tp, Tn], 4);
        row.add_execution(&[Fp], 4);
        row.add_execution(&[Tp, Fn, Tp, Tp], 4);
        assert_eq!(row.executions, 4);
        assert_eq!(row.es, 1);
        assert_eq!(row.ef, 1);
        assert_eq!(
            row.counts,
            ConfusionCounts {
                tp: 8,
                tn: 1,
                fp: 1,
                fn_: 1
            }
        );
    }
}
