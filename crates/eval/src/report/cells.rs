//! The report's table cells and rows: counts with their intervals, the paper's numbers beside
//! ours, the delta between them, and the table layouts every section uses.

use super::doc::{Block, Row};
use super::shared::opt_pct;
use crate::paper::PaperRow;
use planguard_metrics::{ConfusionCounts, TableRow};

pub(super) fn ci(c: &ConfusionCounts) -> String {
    c.accuracy_interval()
        .map(|(lo, hi)| format!("[{:.1}, {:.1}]", lo * 100.0, hi * 100.0))
        .unwrap_or_else(|| "n/a".into())
}

/// The numeric columns shared by Tables 1-3 and the ablation.
pub(super) const COUNT_HEAD: [&str; 12] = [
    "cnt",
    "#TP",
    "#TN",
    "#FP",
    "#FN",
    "Accuracy",
    "95% CI",
    "Fail. precision",
    "Fail. recall",
    "#ES",
    "#EF",
    "executions",
];

pub(super) fn count_cells(row: &TableRow) -> Vec<String> {
    let c = &row.counts;
    vec![
        c.cnt().to_string(),
        c.tp.to_string(),
        c.tn.to_string(),
        c.fp.to_string(),
        c.fn_.to_string(),
        opt_pct(c.accuracy()),
        ci(c),
        opt_pct(c.failure_precision()),
        opt_pct(c.failure_recall()),
        row.es.to_string(),
        row.ef.to_string(),
        row.executions.to_string(),
    ]
}

pub(super) fn paper_cells(p: &PaperRow) -> Vec<String> {
    let c = p.counts();
    vec![
        p.cnt.to_string(),
        p.tp.to_string(),
        p.tn.to_string(),
        p.fp.to_string(),
        p.fn_.to_string(),
        format!("{:.1}%", p.accuracy_percent),
        ci(&c),
        opt_pct(c.failure_precision()),
        opt_pct(c.failure_recall()),
        p.es.to_string(),
        p.ef.to_string(),
        PaperRow::EXECUTIONS.to_string(),
    ]
}

/// The count cells of a row that did not run: "not run" under cnt and under Accuracy, so
/// both halves of a split table ([`count_tables`]) say so.
pub(super) fn not_run_cells() -> Vec<String> {
    (0..COUNT_HEAD.len())
        .map(|i| {
            if i == 0 || i == 5 {
                "not run".into()
            } else {
                String::new()
            }
        })
        .collect()
}

/// Which columns of a full count table (`lead` text columns, [`COUNT_HEAD`], then `Δ` when
/// `delta`) go into the main table: the text, Accuracy, 95% CI, Δ, failure precision and
/// recall, #ES, #EF and executions.
pub(super) fn main_columns(lead: usize, delta: bool) -> Vec<usize> {
    let mut v: Vec<usize> = (0..lead).collect();
    v.extend([lead + 5, lead + 6]);
    if delta {
        v.push(lead + COUNT_HEAD.len());
    }
    v.extend((7..12).map(|i| lead + i));
    v
}

/// The columns of the folded counts table: the text, then cnt, #TP, #TN, #FP, #FN.
pub(super) fn count_columns(lead: usize) -> Vec<usize> {
    (0..lead).chain((0..5).map(|i| lead + i)).collect()
}

pub(super) fn pick(cells: &[String], cols: &[usize]) -> Vec<String> {
    cols.iter()
        .map(|&i| cells.get(i).cloned().unwrap_or_default())
        .collect()
}

/// A full count table split in two so that it fits a 1280-px window: the main table
/// ([`main_columns`]) and, folded under it, the raw counts ([`count_columns`]). No number is
/// dropped; each row keeps its text columns in both halves.
pub(super) fn count_tables(head: Vec<String>, rows: Vec<Row>, left: usize) -> Vec<Block> {
    let delta = head.len() > left + COUNT_HEAD.len();
    let half = |cols: &[usize]| Block::Table {
        head: pick(&head, cols),
        rows: rows
            .iter()
            .map(|r| Row {
                cells: pick(&r.cells, cols),
                paper: r.paper,
            })
            .collect(),
        left,
    };
    vec![
        half(&main_columns(left, delta)),
        Block::Details {
            summary: "Counts: cnt, #TP, #TN, #FP, #FN per row".into(),
            blocks: vec![half(&count_columns(left))],
        },
    ]
}

/// Difference of our accuracy to the paper's printed one, in percentage points.
pub(super) fn delta(ours: &TableRow, paper: Option<&PaperRow>) -> String {
    match (ours.counts.accuracy(), paper, comparison(ours, paper)) {
        (Some(a), Some(p), Some(c)) => {
            format!("{:+.1} pp ({})", a * 100.0 - p.accuracy_percent, c.word())
        }
        _ => String::new(),
    }
}

/// How our accuracy compares with the paper's printed one, judged by our 95% interval.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Comparison {
    /// The paper's accuracy lies below our interval.
    Beats,
    /// The paper's accuracy lies inside our interval.
    Matches,
    /// The paper's accuracy lies above our interval.
    Misses,
}

impl Comparison {
    pub(super) fn word(self) -> &'static str {
        match self {
            Comparison::Beats => "beats",
            Comparison::Matches => "matches",
            Comparison::Misses => "misses",
        }
    }
}

/// Compares with the paper's printed accuracy: inside our Wilson interval counts as a match
/// (the difference is within our sampling noise), outside as beating or missing it.
pub(crate) fn comparison(ours: &TableRow, paper: Option<&PaperRow>) -> Option<Comparison> {
    let p = paper?.accuracy_percent / 100.0;
    let (lo, hi) = ours.counts.accuracy_interval()?;
    Some(if p < lo {
        Comparison::Beats
    } else if p > hi {
        Comparison::Misses
    } else {
        Comparison::Matches
    })
}

/// `, +K failed demos` when an approach also learned from K failed demo attempts.
pub(super) fn failed_note(failed: Option<u32>) -> String {
    match failed {
        Some(k) if k > 0 => format!(", +{k} failed demos"),
        _ => String::new(),
    }
}

pub(super) fn head(lead: &[&str]) -> Vec<String> {
    lead.iter()
        .chain(COUNT_HEAD.iter())
        .chain(std::iter::once(&"Δ vs paper"))
        .map(|s| s.to_string())
        .collect()
}

pub(super) fn ours_row(lead: Vec<String>, row: &TableRow, paper: Option<&PaperRow>) -> Row {
    let mut cells = lead;
    cells.extend(count_cells(row));
    cells.push(delta(row, paper));
    Row {
        cells,
        paper: false,
    }
}

pub(super) fn paper_row(lead: Vec<String>, p: &PaperRow) -> Row {
    let mut cells = lead;
    cells.extend(paper_cells(p));
    cells.push(String::new());
    Row { cells, paper: true }
}

/// A count table without the "Δ vs paper" column, for rows the paper does not have
/// (split as [`count_tables`]).
pub(super) fn table_without_delta(lead: &[&str], rows: Vec<Row>) -> Vec<Block> {
    let mut h = head(lead);
    h.pop();
    let rows = rows
        .into_iter()
        .map(|mut r| {
            r.cells.pop();
            r
        })
        .collect();
    count_tables(h, rows, lead.len())
}

/// Our rows for one table entry (or a "not run" row when there are none), then the paper's
/// row for the same entry when the paper has one; `lead` gives the leading cells for a source.
pub(super) fn push_comparison(
    rows: &mut Vec<Row>,
    lead: impl Fn(&str) -> Vec<String>,
    ours: &[&TableRow],
    paper: Option<&PaperRow>,
) {
    if ours.is_empty() {
        rows.push(not_run_row(lead("ours")));
    }
    for row in ours {
        rows.push(ours_row(lead("ours"), row, paper));
    }
    if let Some(p) = paper {
        rows.push(paper_row(lead("paper"), p));
    }
}

pub(super) fn not_run_row(lead: Vec<String>) -> Row {
    let mut cells = lead;
    cells.extend(not_run_cells());
    cells.push(String::new());
    Row {
        cells,
        paper: false,
    }
}

pub(super) fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}
