//! The summary charts at the top of the report: one forest plot per paper table (our accuracy
//! and 95% interval per row beside the paper's printed accuracy), built from the rows'
//! counts in [`Results`].

use super::sections::{is_beyond_paper, paper_approach, table1_approaches};
use super::Figure;
use crate::paper::{self, PaperRow};
use crate::plots::{forest_svg, ForestRow};
use crate::results::{demos_label, EvalError, RequestType, Results};
use planguard_metrics::TableRow;

/// How the whiskers are computed, said in every caption: results.json stores counts, not
/// intervals.
const INTERVAL_NOTE: &str = "whisker = 95% Wilson score interval, computed here from the row's \
     counts (results.json stores the counts, not intervals)";

/// One forest row for `row`, or none when it has no checks (not run, or empty).
fn forest_row(
    label: String,
    row: &TableRow,
    paper: Option<&PaperRow>,
    heldout: bool,
) -> Option<ForestRow> {
    Some(ForestRow {
        label,
        accuracy: row.counts.accuracy()?,
        interval: row.counts.accuracy_interval()?,
        paper: paper.map(|p| p.accuracy_percent / 100.0),
        heldout,
    })
}

/// Table 1's rows, SeR then VeR, in table order; then the held-out scenes, compared with the
/// paper's VeR row of the same approach (the paper has no held-out scenes; VeR is the
/// paper's request with moved furniture).
pub(crate) fn table1_rows(r: &Results) -> Vec<ForestRow> {
    let approaches = table1_approaches(r);
    let mut rows = Vec::new();
    for req in [RequestType::SeR, RequestType::VeR] {
        for a in &approaches {
            let p = paper::table1_row(&paper_approach(a), req).map(|p| &p.row);
            for t in r
                .table1
                .iter()
                .filter(|t| &t.approach == a && t.request == req)
            {
                let label = if is_beyond_paper(a) && p.is_some() {
                    format!("{a} · {req} (vs the paper's {})", paper_approach(a))
                } else {
                    format!("{a} · {req}")
                };
                rows.extend(forest_row(label, &t.row, p, false));
            }
        }
    }
    for s in &r.heldout_scenes {
        let p = paper::table1_row(&paper_approach(&s.approach), RequestType::VeR).map(|p| &p.row);
        let scene = s.scene.strip_prefix("heldout-").unwrap_or(&s.scene);
        let label = format!("held-out: {scene} · {}", s.approach);
        rows.extend(forest_row(label, &s.row, p, true));
    }
    rows
}

/// Table 2's rows by demo count.
pub(crate) fn table2_rows(r: &Results) -> Vec<ForestRow> {
    let mut t2: Vec<_> = r.table2.iter().collect();
    t2.sort_by_key(|t| t.demos);
    t2.iter()
        .filter_map(|t| {
            let unit = if t.demos == 1 { "demo" } else { "demos" };
            let label = format!("{} {unit} · SeR", demos_label(t.demos, t.failed_demos));
            forest_row(label, &t.row, paper::table2_row(t.demos), false)
        })
        .collect()
}

/// Table 3's rows: Ours, then Ours+ (compared with the paper's Ours).
pub(crate) fn table3_rows(r: &Results) -> Vec<ForestRow> {
    let ours = r
        .table3
        .iter()
        .map(|t| (format!("Ours · {} demos · {}", t.demos, t.task), t));
    let plus = r.table3_plus.iter().map(|t| {
        (
            format!(
                "Ours+ · {} demos · {} (vs the paper's Ours)",
                t.demos, t.task
            ),
            t,
        )
    });
    ours.chain(plus)
        .filter_map(|(label, t)| forest_row(label, &t.row, paper::table3_row(t.demos), false))
        .collect()
}

/// The summary figures, one per table that has measured rows, in table order.
pub(crate) fn figures(r: &Results) -> Result<Vec<Figure>, EvalError> {
    let t1_note = if r.heldout_scenes.is_empty() {
        "Ours+ rows are compared with the paper's Ours row."
    } else {
        "Ours+ rows are compared with the paper's Ours row; held-out scene rows (green) with \
         the paper's VeR row of the same approach, as the paper has no held-out scenes."
    };
    let tables = [
        ("Table 1 (RQ1)", table1_rows(r), t1_note),
        ("Table 2 (RQ2)", table2_rows(r), ""),
        (
            "Table 3 (RQ3)",
            table3_rows(r),
            "Ours+ is compared with the paper's Ours row.",
        ),
    ];
    let mut figs = Vec::new();
    for (k, (name, rows, note)) in tables.into_iter().enumerate() {
        if rows.is_empty() {
            continue;
        }
        let file = format!("summary_table{}.svg", k + 1);
        let title = format!("{name}: accuracy per row, ours against the paper");
        let caption = format!(
            "Summary of {name}: our accuracy per row (dot; {INTERVAL_NOTE}) and the paper's \
             printed accuracy (diamond). A diamond inside the whisker means the row matches \
             the paper; to the left, ours beats it; to the right, ours misses it.{}{note}",
            if note.is_empty() { "" } else { " " }
        );
        figs.push(Figure {
            svg: forest_svg(&rows, &title, &file)?,
            file,
            caption,
        });
    }
    Ok(figs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{Provenance, SceneRow, Table1Row, Table2Row};
    use planguard_metrics::ConfusionCounts;

    fn row(tp: u64, tn: u64, fp: u64, fn_: u64) -> TableRow {
        TableRow {
            counts: ConfusionCounts { tp, tn, fp, fn_ },
            executions: 50,
            es: 0,
            ef: 0,
        }
    }

    #[test]
    fn table1_rows_carry_our_interval_and_the_papers_value() {
        let mut r = Results::new("t", Provenance::default());
        r.table1.push(Table1Row {
            approach: "Ours (5)".into(),
            request: RequestType::VeR,
            row: row(80, 10, 5, 5),
            failed_demos: None,
        });
        r.table1.push(Table1Row {
            approach: "Ours+ (5)".into(),
            request: RequestType::SeR,
            row: row(90, 10, 0, 0),
            failed_demos: None,
        });
        r.table1.push(Table1Row {
            approach: "Ours (5)".into(),
            request: RequestType::SeR,
            row: row(0, 0, 0, 0),
            failed_demos: None,
        });
        r.heldout_scenes.push(SceneRow {
            scene: "heldout-noise".into(),
            file: "x.toml".into(),
            approach: "Ours+ (5)".into(),
            row: row(40, 5, 3, 2),
        });
        let rows = table1_rows(&r);
        // The empty Ours (5) SeR row has no accuracy and is left out; SeR before VeR.
        let labels: Vec<&str> = rows.iter().map(|r| r.label.as_str()).collect();
        assert_eq!(
            labels,
            [
                "Ours+ (5) · SeR (vs the paper's Ours (5))",
                "Ours (5) · VeR",
                "held-out: noise · Ours+ (5)"
            ]
        );
        let ours_ver = &rows[1];
        assert!((ours_ver.accuracy - 0.9).abs() < 1e-12);
        assert_eq!(
            Some(ours_ver.interval),
            planguard_metrics::wilson_interval(90, 100, 1.959_963_984_540_054)
        );
        let p = paper::table1_row("Ours (5)", RequestType::VeR).unwrap();
        assert_eq!(ours_ver.paper, Some(p.row.accuracy_percent / 100.0));
        let p = paper::table1_row("Ours (5)", RequestType::SeR).unwrap();
        assert_eq!(rows[0].paper, Some(p.row.accuracy_percent / 100.0));
        assert!(rows[2].heldout && !rows[0].heldout);
        assert!(rows
            .iter()
            .all(|r| r.interval.0 <= r.accuracy && r.accuracy <= r.interval.1));
    }

    #[test]
    fn one_figure_per_table_with_rows() {
        let mut r = Results::new("t", Provenance::default());
        assert!(figures(&r).unwrap().is_empty());
        r.table2.push(Table2Row {
            demos: 20,
            row: row(9, 1, 0, 0),
            failed_demos: None,
        });
        r.table2.push(Table2Row {
            demos: 5,
            row: row(8, 1, 1, 0),
            failed_demos: None,
        });
        let figs = figures(&r).unwrap();
        assert_eq!(figs.len(), 1);
        assert_eq!(figs[0].file, "summary_table2.svg");
        assert!(figs[0].caption.contains("Wilson"));
        let rows = table2_rows(&r);
        assert_eq!(rows[0].label, "5 demos · SeR");
        assert_eq!(
            rows[1].paper,
            paper::table2_row(20).map(|p| p.accuracy_percent / 100.0)
        );
    }
}
