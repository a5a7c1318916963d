//! Several runs side by side (RESULTS.md's "Both seeds" tables): one row per measured row of
//! the first run, one column per run, so a reader sees at once which results hold across
//! seeds. Rows are matched by name; a row one run lacks shows `-`.

use crate::results::Results;
use planguard_metrics::TableRow;

use super::completion::first_failures_of;
use super::shared::opt_pct;

/// `acc% [lo, hi] (TN n, FP n, FN n; caught k/n)`: the accuracy with its Wilson interval, the
/// failures caught (true negatives), false alarms and missed failures.
fn accuracy_cell(row: &TableRow) -> String {
    let c = &row.counts;
    let acc = opt_pct(c.accuracy());
    let ci = c.accuracy_interval().map_or(String::new(), |(lo, hi)| {
        format!(" [{:.1}, {:.1}]", lo * 100.0, hi * 100.0)
    });
    format!(
        "{acc}{ci} (TN {}, FP {}, FN {}; caught {}/{})",
        c.tn,
        c.fp,
        c.fn_,
        c.tn,
        c.tn + c.fn_
    )
}

/// The named accuracy rows of one run, in its own order.
fn accuracy_rows(r: &Results) -> Vec<(String, String)> {
    let mut rows = Vec::new();
    for t in &r.table1 {
        let name = format!("Table 1 {} {}", t.approach, t.request.label());
        rows.push((name, accuracy_cell(&t.row)));
    }
    for t in &r.table2 {
        let failed = format!(" (+{} failed)", t.failed_demos.unwrap_or(0));
        rows.push((
            format!("Table 2, {} demos", t.demos),
            format!("{}{failed}: {}", t.demos, accuracy_cell(&t.row)),
        ));
    }
    if let Some(t) = &r.table3 {
        rows.push(("table3".into(), accuracy_cell(&t.row)));
    }
    if let Some(t) = &r.table3_plus {
        rows.push(("table3_plus".into(), accuracy_cell(&t.row)));
    }
    for s in &r.heldout_scenes {
        let name = format!("held-out {} {}", s.scene, s.approach);
        rows.push((name, accuracy_cell(&s.row)));
    }
    for x in &r.recovery {
        rows.push((
            format!("recovery {} {} {}", x.approach, x.request.label(), x.task),
            format!(
                "{} -> {} of {}",
                x.completed_without_recovery, x.completed_with_recovery, x.executions
            ),
        ));
    }
    for m in &r.monitoring {
        let delay = m.delay_stats().map_or("no delays".into(), |d| {
            format!("median delay {:.2} s", d.median)
        });
        let rate = m
            .false_alarms_per_action_second()
            .map_or("n/a".into(), |x| format!("{x:.4}/s"));
        rows.push((
            format!("monitoring {} {}", m.approach, m.request.label()),
            format!(
                "{}/{} alarmed, {delay}, {} false alarms in {:.0} action-s ({rate})",
                m.detected_failures, m.physical_failures, m.false_alarms, m.action_seconds
            ),
        ));
    }
    rows
}

/// The completion rows of one run: `completed: first failures`, keyed by scene and task.
fn completion_rows(r: &Results) -> Vec<(String, String)> {
    r.completion
        .iter()
        .map(|c| {
            let failures = if c.first_failures.is_empty() {
                String::new()
            } else {
                format!(": {}", first_failures_of(&c.first_failures))
            };
            (
                format!("{} {}", c.scene, c.task),
                format!("{}{failures}", c.completed),
            )
        })
        .collect()
}

/// A Markdown table with the first run's row names and one column per run.
fn side_by_side(head: &str, names: &[&str], cols: &[Vec<(String, String)>]) -> String {
    let mut md = format!("| {head} |");
    for n in names {
        md.push_str(&format!(" {n} |"));
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(names.len()));
    md.push('\n');
    for (name, _) in cols.first().into_iter().flatten() {
        md.push_str(&format!("| {name} |"));
        for col in cols {
            let cell = col.iter().find(|(n, _)| n == name).map_or("-", |(_, c)| c);
            md.push_str(&format!(" {cell} |"));
        }
        md.push('\n');
    }
    md
}

/// The accuracy table of several runs side by side (`runs`: column name and results), rows in
/// the first run's order: Table 1 to 3, held-out scenes, recovery and online monitoring.
pub fn seeds_accuracy_markdown(runs: &[(&str, &Results)]) -> String {
    let names: Vec<&str> = runs.iter().map(|(n, _)| *n).collect();
    let cols: Vec<_> = runs.iter().map(|(_, r)| accuracy_rows(r)).collect();
    side_by_side("row", &names, &cols)
}

/// The completion table of several runs side by side: completed executions and each failed
/// execution's first true failure, per scene and task.
pub fn seeds_completion_markdown(runs: &[(&str, &Results)]) -> String {
    let names: Vec<&str> = runs.iter().map(|(n, _)| *n).collect();
    let cols: Vec<_> = runs.iter().map(|(_, r)| completion_rows(r)).collect();
    side_by_side("scene, task", &names, &cols)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{Provenance, RequestType, Table1Row};
    use planguard_metrics::Judgement;

    fn run(tn: usize) -> Results {
        let mut r = Results::new("t", Provenance::default());
        let mut row = TableRow::default();
        let mut judged = vec![Judgement::Tp; 3];
        judged.extend(std::iter::repeat_n(Judgement::Tn, tn));
        row.add_execution(&judged, 4);
        r.table1.push(Table1Row {
            approach: "Ours (5)".into(),
            request: RequestType::SeR,
            row,
            failed_demos: None,
        });
        r
    }

    #[test]
    fn runs_stand_side_by_side_by_row_name() {
        let (a, b) = (run(1), run(0));
        let md = seeds_accuracy_markdown(&[("seed 0", &a), ("seed 1", &b)]);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "| row | seed 0 | seed 1 |");
        assert!(
            lines[2].starts_with("| Table 1 Ours (5) SeR | 100.0% [51.0, 100.0] (TN 1, FP 0, FN 0; caught 1/1) | 100.0%"),
            "{md}"
        );
        assert!(
            lines[2].ends_with("(TN 0, FP 0, FN 0; caught 0/0) |"),
            "{md}"
        );
        let mut c = run(1);
        c.table1[0].approach = "other".into();
        let md = seeds_accuracy_markdown(&[("a", &a), ("c", &c)]);
        assert!(md.lines().nth(2).unwrap().ends_with("| - |"), "{md}");
    }
}
