//! The paper's printed numbers (Tables 1, 2 and 3), so the report can put ours beside them.
//!
//! Copied exactly as printed in /work/shared/reference/paper.md, including the one
//! inconsistency we found (see [`PAPER_INCONSISTENCIES`]). Accuracies are kept as the printed
//! percentages; [`PaperRow::computed_accuracy`] recomputes them from the counts.

use crate::results::RequestType;
use planguard_metrics::ConfusionCounts;

/// One printed row of the paper's tables.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    /// `cnt`: detector checks over the 50 executions.
    pub cnt: u64,
    /// `#TP`: judged success, truly succeeded.
    pub tp: u64,
    /// `#TN`: judged failure, truly failed (a failure correctly detected).
    pub tn: u64,
    /// `#FP`: judged failure, truly succeeded (false alarm).
    pub fp: u64,
    /// `#FN`: judged success, truly failed (missed failure).
    pub fn_: u64,
    /// The printed accuracy, percent (e.g. 90.8).
    pub accuracy_percent: f64,
    /// `#ES`: executions that succeeded.
    pub es: u64,
    /// `#EF`: executions stopped by a TN.
    pub ef: u64,
}

impl PaperRow {
    /// The counts as [`ConfusionCounts`], for intervals and precision/recall.
    pub fn counts(&self) -> ConfusionCounts {
        ConfusionCounts {
            tp: self.tp,
            tn: self.tn,
            fp: self.fp,
            fn_: self.fn_,
        }
    }

    /// `(TP + TN) / cnt` from the printed counts (a fraction, not percent).
    pub fn computed_accuracy(&self) -> f64 {
        (self.tp + self.tn) as f64 / self.cnt as f64
    }

    /// Executions per row in the paper's protocol (section 4.3: "executed 50 times").
    pub const EXECUTIONS: u64 = 50;
}

/// One printed row of Table 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperTable1Row {
    /// The approach as the report names it (`baseline (5)`, `baseline (100)`, `Ours (no-ft)`,
    /// `Ours (5)`).
    pub approach: &'static str,
    /// The label printed in the table (the 5-demo baseline is printed as just `baseline`).
    pub printed_label: &'static str,
    /// SeR or VeR.
    pub request: RequestType,
    /// The numbers.
    pub row: PaperRow,
}

/// Builds a row from `[cnt, TP, TN, FP, FN]`, the printed accuracy and `[#ES, #EF]`, in the
/// order the paper prints them.
const fn row(c: [u64; 5], accuracy_percent: f64, e: [u64; 2]) -> PaperRow {
    PaperRow {
        cnt: c[0],
        tp: c[1],
        tn: c[2],
        fp: c[3],
        fn_: c[4],
        accuracy_percent,
        es: e[0],
        ef: e[1],
    }
}

const fn t1(
    approach: &'static str,
    printed_label: &'static str,
    request: RequestType,
    row: PaperRow,
) -> PaperTable1Row {
    PaperTable1Row {
        approach,
        printed_label,
        request,
        row,
    }
}

/// Table 1 (RQ1), in printed order.
pub const TABLE1: [PaperTable1Row; 8] = [
    t1(
        "baseline (5)",
        "baseline",
        RequestType::SeR,
        row([137, 95, 12, 30, 0], 78.0, [2, 14]),
    ),
    t1(
        "baseline (5)",
        "baseline",
        RequestType::VeR,
        row([79, 29, 3, 47, 0], 40.5, [0, 3]),
    ),
    t1(
        "baseline (100)",
        "baseline (100)",
        RequestType::SeR,
        row([182, 153, 12, 10, 7], 90.7, [21, 12]),
    ),
    t1(
        "baseline (100)",
        "baseline (100)",
        RequestType::VeR,
        row([78, 32, 6, 40, 0], 48.7, [4, 6]),
    ),
    t1(
        "Ours (no-ft)",
        "Ours (no-ft)",
        RequestType::SeR,
        row([121, 71, 5, 42, 3], 62.8, [0, 5]),
    ),
    t1(
        "Ours (no-ft)",
        "Ours (no-ft)",
        RequestType::VeR,
        row([80, 30, 8, 39, 3], 47.5, [0, 8]),
    ),
    t1(
        "Ours (5)",
        "Ours (5)",
        RequestType::SeR,
        row([152, 130, 8, 8, 6], 90.8, [28, 8]),
    ),
    t1(
        "Ours (5)",
        "Ours (5)",
        RequestType::VeR,
        row([151, 120, 11, 15, 5], 86.8, [19, 11]),
    ),
];

/// Table 2 (RQ2, SeR): `(demonstrations, row)` in printed order.
pub const TABLE2: [(u32, PaperRow); 4] = [
    (1, row([140, 100, 13, 19, 8], 80.7, [10, 13])),
    (5, row([152, 130, 8, 8, 6], 90.8, [28, 8])),
    (10, row([169, 148, 11, 10, 0], 94.1, [29, 11])),
    (20, row([159, 136, 15, 4, 4], 95.0, [27, 15])),
];

/// Table 3 (RQ3, the 8-step task, SeR): `(demonstrations, row)`.
pub const TABLE3: (u32, PaperRow) = (5, row([259, 213, 15, 14, 17], 88.0, [4, 15]));

/// Where the paper's printed numbers disagree with themselves; the report lists these so a
/// reader does not mistake them for our errors.
pub const PAPER_INCONSISTENCIES: &[&str] = &[
    "Table 1, baseline (5), SeR: the printed accuracy is 78.0%, but (95 + 12) / 137 = 78.1%.",
    "Table 1, baseline (5), SeR: #EF = 14 exceeds #TN = 12, although every execution counted in \
     #EF is stopped by one TN (so #EF <= #TN must hold, as it does in every other row).",
    "Table 1 prints the 5-demonstration baseline as just \"baseline\"; the text calls it \
     'baseline (5)'.",
];

/// The paper's Table 1 row for an approach name and request type, if the paper has one.
pub fn table1_row(approach: &str, request: RequestType) -> Option<&'static PaperTable1Row> {
    TABLE1
        .iter()
        .find(|r| r.approach == approach && r.request == request)
}

/// The paper's Table 2 row for a demo count, if printed.
pub fn table2_row(demos: u32) -> Option<&'static PaperRow> {
    TABLE2.iter().find(|(d, _)| *d == demos).map(|(_, r)| r)
}

/// The paper's Table 3 row if the demo count matches the printed one (5).
pub fn table3_row(demos: u32) -> Option<&'static PaperRow> {
    (TABLE3.0 == demos).then_some(&TABLE3.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_rows() -> Vec<(String, PaperRow)> {
        let mut v: Vec<(String, PaperRow)> = TABLE1
            .iter()
            .map(|r| (format!("table1 {} {}", r.approach, r.request), r.row))
            .collect();
        v.extend(TABLE2.iter().map(|(d, r)| (format!("table2 {d}"), *r)));
        v.push(("table3".into(), TABLE3.1));
        v
    }

    #[test]
    fn cnt_is_the_sum_of_the_four_counts() {
        for (name, r) in all_rows() {
            assert_eq!(r.tp + r.tn + r.fp + r.fn_, r.cnt, "{name}");
        }
    }

    #[test]
    fn printed_accuracies_match_the_counts_except_one() {
        // Rounded to one decimal, every printed accuracy equals (TP+TN)/cnt except Table 1
        // baseline (5) SeR, printed 78.0 for 78.10 (listed in PAPER_INCONSISTENCIES).
        let mut mismatched = Vec::new();
        for (name, r) in all_rows() {
            let computed = (r.computed_accuracy() * 1000.0).round() / 10.0;
            if (computed - r.accuracy_percent).abs() > 1e-9 {
                mismatched.push((name, computed, r.accuracy_percent));
            }
        }
        assert_eq!(
            mismatched,
            vec![("table1 baseline (5) SeR".to_string(), 78.1, 78.0)]
        );
        // Even that one is within 0.15 points: a rounding/typing slip, not a different count.
        for (_, r) in all_rows() {
            assert!((r.computed_accuracy() * 100.0 - r.accuracy_percent).abs() < 0.15);
        }
    }

    #[test]
    fn ef_never_exceeds_tn_except_one() {
        let bad: Vec<String> = all_rows()
            .into_iter()
            .filter(|(_, r)| r.ef > r.tn)
            .map(|(n, _)| n)
            .collect();
        assert_eq!(bad, vec!["table1 baseline (5) SeR".to_string()]);
    }

    #[test]
    fn stopped_executions_fit_in_fifty() {
        // Every FP stops an execution, as does every TN counted in #EF: #ES + #EF + #FP <= 50.
        for (name, r) in all_rows() {
            assert!(r.es + r.ef + r.fp <= PaperRow::EXECUTIONS, "{name}");
        }
    }

    #[test]
    fn table1_ours_equals_table2_five_demos() {
        let t1 = table1_row("Ours (5)", RequestType::SeR).unwrap().row;
        assert_eq!(Some(&t1), table2_row(5));
    }

    #[test]
    fn lookups() {
        assert_eq!(
            table1_row("baseline (5)", RequestType::VeR)
                .unwrap()
                .row
                .cnt,
            79
        );
        assert!(table1_row("baseline-rules (5)", RequestType::SeR).is_none());
        assert_eq!(table2_row(20).unwrap().accuracy_percent, 95.0);
        assert!(table2_row(3).is_none());
        assert_eq!(table3_row(5).unwrap().cnt, 259);
        assert!(table3_row(1).is_none());
    }
}
