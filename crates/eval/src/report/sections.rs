//! The report's content: which sections, tables and words, built from [`Results`].

use super::doc::{Block, Row};
use super::shared::{count_with_ci, opt_pct, pct, quick, QUICK_TABLE_BANNER};
use super::Figure;
use crate::paper::{self, PaperRow, PAPER_INCONSISTENCIES};
use crate::results::{RequestType, Results};
use planguard_metrics::{ConfusionCounts, TableRow};

const QUICK_BANNER: &str = "Quick mode: reduced counts. These numbers come from a shortened run \
     (fewer executions, demos or seeds than the paper's protocol) and are not comparable with \
     the paper's.";
const SYNTHETIC_BANNER: &str = "SYNTHETIC RESULTS: every number below is made up to show the \
     report's layout. Nothing was measured.";

/// The report title: the results' own, prefixed "SYNTHETIC" for synthetic results that do not
/// say so already.
pub(crate) fn title(r: &Results) -> String {
    if r.synthetic && !r.title.to_lowercase().contains("synthetic") {
        format!("SYNTHETIC: {}", r.title)
    } else {
        r.title.clone()
    }
}

fn ci(c: &ConfusionCounts) -> String {
    c.accuracy_interval()
        .map(|(lo, hi)| format!("[{:.1}, {:.1}]", lo * 100.0, hi * 100.0))
        .unwrap_or_else(|| "n/a".into())
}

/// The numeric columns shared by Tables 1-3 and the ablation.
const COUNT_HEAD: [&str; 12] = [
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

fn count_cells(row: &TableRow) -> Vec<String> {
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

fn paper_cells(p: &PaperRow) -> Vec<String> {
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
fn not_run_cells() -> Vec<String> {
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
fn main_columns(lead: usize, delta: bool) -> Vec<usize> {
    let mut v: Vec<usize> = (0..lead).collect();
    v.extend([lead + 5, lead + 6]);
    if delta {
        v.push(lead + COUNT_HEAD.len());
    }
    v.extend((7..12).map(|i| lead + i));
    v
}

/// The columns of the folded counts table: the text, then cnt, #TP, #TN, #FP, #FN.
fn count_columns(lead: usize) -> Vec<usize> {
    (0..lead).chain((0..5).map(|i| lead + i)).collect()
}

fn pick(cells: &[String], cols: &[usize]) -> Vec<String> {
    cols.iter()
        .map(|&i| cells.get(i).cloned().unwrap_or_default())
        .collect()
}

/// A full count table split in two so that it fits a 1280-px window: the main table
/// ([`main_columns`]) and, folded under it, the raw counts ([`count_columns`]). No number is
/// dropped; each row keeps its text columns in both halves.
fn count_tables(head: Vec<String>, rows: Vec<Row>, left: usize) -> Vec<Block> {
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
fn delta(ours: &TableRow, paper: Option<&PaperRow>) -> String {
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
    fn word(self) -> &'static str {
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

/// The summary: the forest plots (`summary_table*.svg`) first, then one line per row.
fn summary(r: &Results, figures: &[Figure], b: &mut Vec<Block>) {
    let mut items = Vec::new();
    let mut say = |name: String, row: &TableRow, p: Option<&PaperRow>| {
        if let (Some(p), Some(c), Some(a)) = (p, comparison(row, p), row.counts.accuracy()) {
            items.push(format!(
                "{name}: accuracy {} {} over {} checks vs the paper's {:.1}%: {} the paper; \
                 #ES {} of {} executions (paper {} of 50).",
                pct(a),
                ci(&row.counts),
                row.counts.cnt(),
                p.accuracy_percent,
                c.word(),
                row.es,
                row.executions,
                p.es,
            ));
        }
    };
    for t in &r.table1 {
        let name = if is_beyond_paper(&t.approach) {
            format!(
                "Table 1, {} {} (beyond the paper; against the paper's {})",
                t.approach,
                t.request,
                paper_approach(&t.approach)
            )
        } else {
            format!("Table 1, {} {}", t.approach, t.request)
        };
        say(
            name,
            &t.row,
            paper::table1_row(&paper_approach(&t.approach), t.request).map(|p| &p.row),
        );
    }
    for t in &r.table2 {
        say(
            format!("Table 2, {} demos", t.demos),
            &t.row,
            paper::table2_row(t.demos),
        );
    }
    if let Some(t) = &r.table3 {
        say(
            format!("Table 3, {} demos", t.demos),
            &t.row,
            paper::table3_row(t.demos),
        );
    }
    if let Some(t) = &r.table3_plus {
        say(
            format!(
                "Table 3, Ours+ {} demos (beyond the paper; against the paper's Ours)",
                t.demos
            ),
            &t.row,
            paper::table3_row(t.demos),
        );
    }
    let charts: Vec<usize> = (0..figures.len())
        .filter(|&i| figures[i].file.starts_with("summary_table"))
        .collect();
    if items.is_empty() && charts.is_empty() {
        return;
    }
    b.push(Block::Heading(2, "Summary against the paper".into()));
    if r.quick {
        b.push(Block::Banner(QUICK_TABLE_BANNER.into()));
    }
    b.extend(charts.into_iter().map(Block::Figure));
    b.push(Block::Para(
        "\"Matches\" means the paper's printed accuracy lies inside our 95% interval; \
         \"beats\" or \"misses\" that it lies below or above it."
            .into(),
    ));
    b.push(Block::List(items));
}

/// Whether a Table 1 approach is one of ours beyond the paper ("Ours+ (5)": the paper's
/// method with the improved detector options), compared against the paper's own row.
pub(crate) fn is_beyond_paper(approach: &str) -> bool {
    approach.starts_with("Ours+ ")
}

/// The paper's approach a Table 1 row is compared with: "Ours+ (N)" against the paper's
/// "Ours (N)" (the same plan and executions, only the detectors differ); others themselves.
pub(crate) fn paper_approach(approach: &str) -> String {
    match approach.strip_prefix("Ours+ ") {
        Some(rest) => format!("Ours {rest}"),
        None => approach.to_string(),
    }
}

/// `, +K failed demos` when an approach also learned from K failed demo attempts.
fn failed_note(failed: Option<u32>) -> String {
    match failed {
        Some(k) if k > 0 => format!(", +{k} failed demos"),
        _ => String::new(),
    }
}

fn head(lead: &[&str]) -> Vec<String> {
    lead.iter()
        .chain(COUNT_HEAD.iter())
        .chain(std::iter::once(&"Δ vs paper"))
        .map(|s| s.to_string())
        .collect()
}

fn ours_row(lead: Vec<String>, row: &TableRow, paper: Option<&PaperRow>) -> Row {
    let mut cells = lead;
    cells.extend(count_cells(row));
    cells.push(delta(row, paper));
    Row {
        cells,
        paper: false,
    }
}

fn paper_row(lead: Vec<String>, p: &PaperRow) -> Row {
    let mut cells = lead;
    cells.extend(paper_cells(p));
    cells.push(String::new());
    Row { cells, paper: true }
}

/// A count table without the "Δ vs paper" column, for rows the paper does not have
/// (split as [`count_tables`]).
fn table_without_delta(lead: &[&str], rows: Vec<Row>) -> Vec<Block> {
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
fn push_comparison(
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

fn not_run_row(lead: Vec<String>) -> Row {
    let mut cells = lead;
    cells.extend(not_run_cells());
    cells.push(String::new());
    Row {
        cells,
        paper: false,
    }
}

fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// Builds every section of the report.
pub(crate) fn build(r: &Results, figures: &[Figure]) -> Vec<Block> {
    let mut b = Vec::new();
    if r.synthetic {
        b.push(Block::Banner(SYNTHETIC_BANNER.into()));
    }
    if r.quick {
        b.push(Block::Banner(QUICK_BANNER.into()));
    }
    summary(r, figures, &mut b);
    what_ran(r, &mut b);
    table1(r, &mut b);
    table2(r, &mut b);
    figure3(r, figures, &mut b);
    table3(r, &mut b);
    beyond(r, &mut b);
    errors(r, figures, &mut b);
    traces(figures, &mut b);
    provenance(r, &mut b);
    rerun(r, &mut b);
    definitions(&mut b);
    paper_notes(&mut b);
    if !r.notes.is_empty() {
        b.push(Block::Heading(2, "Notes from the run".into()));
        b.push(Block::List(r.notes.clone()));
    }
    b
}

fn what_ran(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(2, "What ran".into()));
    let mut items = Vec::new();
    let mut say = |name: &str, n: usize, unit: (&str, &str)| {
        items.push(if n == 0 {
            format!("{name}: not run.")
        } else {
            format!("{name}: {}.", plural(n, unit.0, unit.1))
        });
    };
    say("Table 1 (RQ1)", r.table1.len(), ("row", "rows"));
    say("Table 2 (RQ2)", r.table2.len(), ("row", "rows"));
    say(
        "Figure 3 (RQ2)",
        r.figure3.len(),
        ("fine-tuning curve", "fine-tuning curves"),
    );
    say(
        "Table 3 (RQ3)",
        usize::from(r.table3.is_some()) + usize::from(r.table3_plus.is_some()),
        ("row", "rows"),
    );
    say("Recovery", r.recovery.len(), ("row", "rows"));
    say("Online monitoring", r.monitoring.len(), ("row", "rows"));
    say("Feature ablation", r.ablation.len(), ("row", "rows"));
    let executions: u64 = r
        .table1
        .iter()
        .map(|x| x.row.executions)
        .chain(r.table2.iter().map(|x| x.row.executions))
        .chain(r.table3.iter().map(|x| x.row.executions))
        .chain(r.table3_plus.iter().map(|x| x.row.executions))
        .chain(r.ablation.iter().map(|x| x.row.executions))
        .sum();
    let mut text = format!(
        "{} of the tables' rows were measured in {:.1} s of wall time on {} cores{}.",
        plural(executions as usize, "plan execution", "plan executions"),
        r.provenance.total_wall_seconds,
        r.provenance.machine_cores,
        if r.quick { " in quick mode" } else { "" }
    );
    if r.synthetic {
        text = "These are synthetic results: nothing was executed.".into();
    }
    b.push(Block::Para(text));
    b.push(Block::List(items));
    b.push(Block::Para(
        "Rows marked \"paper\" are the numbers printed in the paper, shown for comparison; \
         their intervals are computed here from the printed counts."
            .into(),
    ));
}

/// Table 1's approaches in table order: the paper's, each variant right after the last
/// approach sharing its first word.
pub(crate) fn table1_approaches(r: &Results) -> Vec<String> {
    let mut approaches: Vec<String> = Vec::new();
    for p in &paper::TABLE1 {
        if !approaches.iter().any(|a| a == p.approach) {
            approaches.push(p.approach.to_string());
        }
    }
    // Other variants go right after the last approach sharing their first word (so
    // `baseline-rules (5)` sits with the baselines).
    for row in &r.table1 {
        if !approaches.contains(&row.approach) {
            let family = |a: &str| {
                a.split(|c: char| !c.is_alphanumeric())
                    .next()
                    .unwrap_or("")
                    .to_lowercase()
            };
            let f = family(&row.approach);
            match approaches.iter().rposition(|a| family(a) == f) {
                Some(k) => approaches.insert(k + 1, row.approach.clone()),
                None => approaches.push(row.approach.clone()),
            }
        }
    }
    approaches
}

fn table1(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(
        2,
        "Table 1 (RQ1): accuracy of failure detection".into(),
    ));
    quick(r, b);
    b.push(Block::Para(
        "Each approach on stationary (SeR) and variable (VeR) requests. baseline = the paper's \
         rule-based baseline (postconditions learned by rules, a network trained from scratch \
         on the rule-labelled windows); baseline-rules = the bare interval postconditions; \
         Ours (no-ft) = the pre-trained Detect Model without fine-tuning. Ours+ (beyond the \
         paper, when run) = Ours with the improved detector options (no-pose view, D_M \
         fragments in fine-tuning, failed-end weighting, calibrated thresholds), judging the \
         same executions; its Δ compares with the paper's Ours row."
            .into(),
    ));
    let approaches = table1_approaches(r);
    let mut rows = Vec::new();
    for a in &approaches {
        for req in [RequestType::SeR, RequestType::VeR] {
            if is_beyond_paper(a) {
                // Compared with the paper's Ours row (shown beside Ours), not repeated here.
                let p = paper::table1_row(&paper_approach(a), req).map(|p| &p.row);
                for x in r
                    .table1
                    .iter()
                    .filter(|x| &x.approach == a && x.request == req)
                {
                    rows.push(ours_row(
                        vec![
                            a.clone(),
                            req.label().to_string(),
                            format!("ours (beyond the paper){}", failed_note(x.failed_demos)),
                        ],
                        &x.row,
                        p,
                    ));
                }
                continue;
            }
            let p = paper::table1_row(a, req).map(|p| &p.row);
            let ours: Vec<_> = r
                .table1
                .iter()
                .filter(|x| &x.approach == a && x.request == req)
                .collect();
            if ours.is_empty() && p.is_none() {
                continue;
            }
            let failed = ours.first().and_then(|o| o.failed_demos);
            let lead = |src: &str| {
                let src = if src == "paper" {
                    src.to_string()
                } else {
                    format!("{src}{}", failed_note(failed))
                };
                vec![a.clone(), req.label().to_string(), src]
            };
            let ours: Vec<&TableRow> = ours.iter().map(|o| &o.row).collect();
            push_comparison(&mut rows, lead, &ours, p);
        }
    }
    b.extend(count_tables(
        head(&["Approach", "Request", "Source"]),
        rows,
        3,
    ));
}

fn table2(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(
        2,
        "Table 2 (RQ2): number of demonstrations (SeR)".into(),
    ));
    quick(r, b);
    let mut demos: Vec<u32> = paper::TABLE2.iter().map(|(d, _)| *d).collect();
    demos.extend(r.table2.iter().map(|x| x.demos));
    demos.sort_unstable();
    demos.dedup();
    let mut rows = Vec::new();
    for d in demos {
        let p = paper::table2_row(d);
        let failed = r
            .table2
            .iter()
            .find(|x| x.demos == d)
            .and_then(|x| x.failed_demos);
        let lead = |src: &str| {
            let label = if src == "paper" {
                d.to_string()
            } else {
                crate::results::demos_label(d, failed)
            };
            vec![label, src.to_string()]
        };
        let ours: Vec<&TableRow> = r
            .table2
            .iter()
            .filter(|x| x.demos == d)
            .map(|x| &x.row)
            .collect();
        push_comparison(&mut rows, lead, &ours, p);
    }
    b.extend(count_tables(head(&["#demos", "Source"]), rows, 2));
}

fn table3(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(
        2,
        "Table 3 (RQ3): the 8-step two-cube task".into(),
    ));
    quick(r, b);
    b.push(Block::Para(
        "The detectors learned on the 4-step task are reused, without retraining, for \
         <move1, pick1, transport1, place1, move2, pick2, transport2, place2> (SeR)."
            .into(),
    ));
    let (pd, pr) = paper::TABLE3;
    let mut rows = Vec::new();
    match &r.table3 {
        Some(t) => rows.push(ours_row(
            vec![
                crate::results::demos_label(t.demos, t.failed_demos),
                t.task.clone(),
                "ours".into(),
            ],
            &t.row,
            paper::table3_row(t.demos),
        )),
        None => rows.push(not_run_row(vec![
            pd.to_string(),
            "8-step".into(),
            "ours".into(),
        ])),
    }
    if let Some(t) = &r.table3_plus {
        rows.push(ours_row(
            vec![
                crate::results::demos_label(t.demos, t.failed_demos),
                t.task.clone(),
                "Ours+ (beyond the paper)".into(),
            ],
            &t.row,
            paper::table3_row(t.demos),
        ));
    }
    rows.push(paper_row(
        vec![pd.to_string(), "8-step".into(), "paper".into()],
        &pr,
    ));
    b.extend(count_tables(head(&["#demos", "Task", "Source"]), rows, 3));
}

fn figure3(r: &Results, figures: &[Figure], b: &mut Vec<Block>) {
    b.push(Block::Heading(
        2,
        "Figure 3 (RQ2): fine-tuning convergence".into(),
    ));
    quick(r, b);
    match figures.iter().position(|f| f.file == "figure3.svg") {
        Some(i) => {
            b.push(Block::Figure(i));
            let bands = crate::plots::convergence_bands(&r.figure3);
            let rows = bands
                .iter()
                .map(|band| {
                    let last = band.mean.len().saturating_sub(1);
                    let first = |v: &[f64]| v.first().copied().map(pct).unwrap_or_default();
                    let end = |v: &[f64]| v.get(last).copied().map(pct).unwrap_or_default();
                    // First step at which the mean is within 1 point of its final value.
                    let settle = band
                        .mean
                        .iter()
                        .position(|m| (band.mean[last] - m).abs() <= 0.01)
                        .map(|k| k.to_string())
                        .unwrap_or_default();
                    Row {
                        cells: vec![
                            band.detector.clone(),
                            band.demos.to_string(),
                            band.seeds.to_string(),
                            last.to_string(),
                            first(&band.mean),
                            end(&band.mean),
                            format!("{} .. {}", end(&band.min), end(&band.max)),
                            settle,
                        ],
                        paper: false,
                    }
                })
                .collect();
            b.push(Block::Table {
                head: [
                    "Detector",
                    "#demos",
                    "seeds",
                    "steps",
                    "mean acc. at step 0",
                    "mean acc. at last step",
                    "min .. max at last step",
                    "step within 1 pt of final",
                ]
                .iter()
                .map(|s| s.to_string())
                .collect(),
                rows,
                left: 1,
            });
            b.push(Block::Para(
                "Paper: move, pick and place converge by about 10 gradient steps, transport by \
                 about 15; pick and place reach about 90%, move and transport less."
                    .into(),
            ));
        }
        None => b.push(Block::Para("Not run.".into())),
    }
}

fn beyond(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(2, "Beyond the paper".into()));
    recovery(r, b);
    monitoring(r, b);
    heldout_scenes(r, b);
    super::completion::section(r, b);
    super::grip::section(r, b);
    alpha_rows(r, b);
    feature_ablation(r, b);
}

/// Recovery rows: completion without and with the retry policy.
fn recovery(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(3, "Recovery (--recover)".into()));
    if r.recovery.is_empty() {
        b.push(Block::Para("Not run.".into()));
    } else {
        quick(r, b);
        let rows = r
            .recovery
            .iter()
            .map(|x| {
                let rate = |k: u64| count_with_ci(k, x.executions);
                Row {
                    cells: vec![
                        if x.approach.is_empty() {
                            "Ours".into()
                        } else {
                            x.approach.clone()
                        },
                        x.request.label().into(),
                        if x.task.is_empty() {
                            "(main task)".into()
                        } else {
                            x.task.clone()
                        },
                        x.policy.clone(),
                        x.executions.to_string(),
                        rate(x.completed_without_recovery),
                        rate(x.completed_with_recovery),
                        x.recovery_attempts.to_string(),
                        x.successful_recoveries.to_string(),
                    ],
                    paper: false,
                }
            })
            .collect();
        b.push(Block::Table {
            head: [
                "Approach",
                "Request",
                "Task",
                "Policy",
                "executions",
                "completed, no recovery [95% CI]",
                "completed, with recovery [95% CI]",
                "recovery attempts",
                "successful recoveries",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            rows,
            left: 4,
        });
    }
}

/// Online monitoring: detection delays and false alarms, then the same executions counted the
/// paper's way.
fn monitoring(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(
        3,
        "Online monitoring (--monitor online)".into(),
    ));
    if r.monitoring.is_empty() {
        b.push(Block::Para("Not run.".into()));
    } else {
        quick(r, b);
        let rows = r
            .monitoring
            .iter()
            .map(|m| {
                let d = m.delay_stats();
                let f = |g: fn(&crate::results::DelayStats) -> f64| {
                    d.as_ref()
                        .map(|s| format!("{:.2}", g(s)))
                        .unwrap_or("n/a".into())
                };
                Row {
                    cells: vec![
                        if m.approach.is_empty() {
                            "Ours".into()
                        } else {
                            m.approach.clone()
                        },
                        m.request.label().into(),
                        format!("{:.2}", m.period_s),
                        m.executions.to_string(),
                        m.physical_failures.to_string(),
                        format!(
                            "{} ({})",
                            m.detected_failures,
                            opt_pct((m.physical_failures > 0).then(|| {
                                m.detected_failures as f64 / m.physical_failures as f64
                            }))
                        ),
                        f(|s| s.mean),
                        f(|s| s.median),
                        f(|s| s.p90),
                        f(|s| s.max),
                        m.false_alarms.to_string(),
                        format!("{:.1}", m.action_seconds),
                        m.false_alarms_per_action_second()
                            .map(|x| format!("{x:.4}"))
                            .unwrap_or("n/a".into()),
                    ],
                    paper: false,
                }
            })
            .collect();
        b.push(Block::Table {
            head: [
                "Approach",
                "Request",
                "period (s)",
                "executions",
                "physical failures",
                "alarmed online",
                "delay mean (s)",
                "median (s)",
                "p90 (s)",
                "max (s)",
                "false alarms",
                "action-seconds",
                "false alarms / action-s",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            rows,
            left: 2,
        });
        let end_rows: Vec<Row> = r
            .monitoring
            .iter()
            .filter_map(|m| {
                m.row.as_ref().map(|row| {
                    let who = if m.approach.is_empty() {
                        "Ours".to_string()
                    } else {
                        m.approach.clone()
                    };
                    ours_row(
                        vec![who, m.request.label().into(), "online".into()],
                        row,
                        None,
                    )
                })
            })
            .collect();
        if !end_rows.is_empty() {
            b.push(Block::Para(
                "The same executions counted the paper's way (verdicts at the end of each \
                 action and online alarms):"
                    .into(),
            ));
            b.extend(table_without_delta(
                &["Approach", "Request", "Monitor"],
                end_rows,
            ));
        }
    }
}

/// The feature-group ablation's rows.
fn feature_ablation(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(3, "Feature-group ablation".into()));
    if r.ablation.is_empty() {
        b.push(Block::Para("Not run.".into()));
    } else {
        quick(r, b);
        let rows = r
            .ablation
            .iter()
            .map(|a| {
                ours_row(
                    vec![
                        a.features.clone(),
                        a.request.label().into(),
                        a.demos.to_string(),
                    ],
                    &a.row,
                    None,
                )
            })
            .collect();
        b.extend(table_without_delta(
            &["Features", "Request", "#demos"],
            rows,
        ));
    }
}

/// Held-out scenes: each approach's row per scene, beside its VeR row of Table 1.
fn heldout_scenes(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(3, "Held-out scenes".into()));
    if r.heldout_scenes.is_empty() {
        b.push(Block::Para("Not run.".into()));
        return;
    }
    quick(r, b);
    b.push(Block::Para(
        "Scenario files never used to learn a model or to choose an option (assets/scenarios/heldout/), with the main plan's controllers and each approach's detectors; Δ compares the accuracy with the same approach's VeR row of Table 1."
            .into(),
    ));
    let mut h = head(&["Scene", "Approach"]);
    h.pop();
    h.push("Δ acc. vs its VeR row".into());
    let rows = r
        .heldout_scenes
        .iter()
        .map(|s| {
            let mut cells = vec![s.scene.clone(), s.approach.clone()];
            cells.extend(count_cells(&s.row));
            let ver = r
                .table1
                .iter()
                .find(|t| t.approach == s.approach && t.request == RequestType::VeR)
                .and_then(|t| t.row.counts.accuracy());
            cells.push(match (s.row.counts.accuracy(), ver) {
                (Some(a), Some(v)) => format!("{:+.1} pp", 100.0 * (a - v)),
                _ => "n/a".into(),
            });
            Row {
                cells,
                paper: false,
            }
        })
        .collect();
    b.extend(count_tables(h, rows, 2));
}

/// Conformal thresholds: the false-alarm rate asked (alpha), what the calibration achieved on
/// the held-out demos, and what the executions saw (successful actions judged failed).
fn alpha_rows(r: &Results, b: &mut Vec<Block>) {
    if r.alpha.is_empty() {
        return;
    }
    b.push(Block::Heading(3, "False alarms against alpha".into()));
    quick(r, b);
    b.push(Block::Para(
        "Plans whose thresholds were set conformally (`--alpha`): each threshold is the quantile of its detector's success probabilities on the held-out demos' successful end windows, so that at most alpha of those alarm (split conformal: a bound in expectation for windows exchangeable with them). Same weights as the approach it varies. First per detector on the held-out demos, then per request on the executions of Table 1: the share of truly successful actions judged failed, beside the same approach without alpha. The executions are not exchangeable with the SeR demos (VeR moves the tables), so the bound need not hold there."
            .into(),
    ));
    let pct = |x: f64| format!("{:.1}%", 100.0 * x);
    let mut rows = Vec::new();
    for a in &r.alpha {
        for (kind, c) in &a.detectors {
            rows.push(Row {
                cells: vec![
                    a.approach.clone(),
                    format!("{}", a.alpha),
                    kind.clone(),
                    c.windows.to_string(),
                    c.threshold
                        .map_or_else(|| "kept".into(), |t| format!("{t:.3}")),
                    pct(c.heldout_false_alarm_rate),
                    c.why.clone(),
                ],
                paper: false,
            });
        }
    }
    b.push(Block::Table {
        head: [
            "Approach",
            "alpha",
            "Detector",
            "held-out windows",
            "threshold",
            "held-out false alarms",
            "note",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows,
        left: 3,
    });
    let rate = |approach: &str, req: RequestType| {
        r.table1
            .iter()
            .find(|t| t.approach == approach && t.request == req)
            .map(|t| {
                let c = &t.row.counts;
                let ok = c.tp + c.fp;
                (
                    c.fp,
                    ok,
                    (ok > 0).then(|| c.fp as f64 / ok as f64),
                    c.accuracy(),
                )
            })
    };
    let mut rows = Vec::new();
    for a in &r.alpha {
        for req in [RequestType::SeR, RequestType::VeR] {
            let Some((fp, ok, fa, acc)) = rate(&a.approach, req) else {
                continue;
            };
            let base = rate(&a.base, req);
            let opt = |x: Option<f64>| x.map_or_else(|| "n/a".into(), pct);
            rows.push(Row {
                cells: vec![
                    a.approach.clone(),
                    req.label().into(),
                    format!("{}", a.alpha),
                    format!("{fp} of {ok}"),
                    opt(fa),
                    opt(acc),
                    base.map_or_else(
                        || "n/a".into(),
                        |(bfp, bok, bfa, bacc)| {
                            format!("{bfp} of {bok} ({}), accuracy {}", opt(bfa), opt(bacc))
                        },
                    ),
                ],
                paper: false,
            });
        }
    }
    b.push(Block::Table {
        head: [
            "Approach",
            "Request",
            "alpha",
            "false alarms of successful actions",
            "rate",
            "accuracy",
            "the same without alpha",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows,
        left: 3,
    });
}

fn errors(r: &Results, figures: &[Figure], b: &mut Vec<Block>) {
    b.push(Block::Heading(2, "Where the errors are".into()));
    if r.errors.is_empty() {
        b.push(Block::Para(
            "No per-detector error breakdown recorded.".into(),
        ));
        return;
    }
    quick(r, b);
    let rows = r
        .errors
        .iter()
        .map(|e| Row {
            cells: vec![
                e.experiment.clone(),
                e.detector.clone(),
                crate::plots::error_category(e),
                e.fp.to_string(),
                e.fn_.to_string(),
            ],
            paper: false,
        })
        .collect();
    b.push(Block::Table {
        head: ["Experiment", "Detector", "Case", "#FP", "#FN"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        rows,
        left: 3,
    });
    for (i, f) in figures.iter().enumerate() {
        if f.file.starts_with("errors_") {
            b.push(Block::Figure(i));
        }
    }
}

fn traces(figures: &[Figure], b: &mut Vec<Block>) {
    b.push(Block::Heading(2, "Traces".into()));
    let mut any = false;
    for (i, f) in figures.iter().enumerate() {
        if f.file == "segmentation.svg"
            || f.file.starts_with("probability_")
            || f.file.starts_with("map_")
        {
            b.push(Block::Figure(i));
            any = true;
        }
    }
    if !any {
        b.push(Block::Para("No traces recorded.".into()));
    }
}

/// Quotes one shell argument when it needs it, so a printed command can be pasted back.
fn shell_quote(a: &str) -> String {
    if !a.is_empty()
        && a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

fn provenance(r: &Results, b: &mut Vec<Block>) {
    let p = &r.provenance;
    b.push(Block::Heading(2, "Provenance".into()));
    let kv = |k: &str, v: String| Row {
        cells: vec![k.to_string(), v],
        paper: false,
    };
    let rows = vec![
        kv(
            "command",
            p.command_line
                .iter()
                .map(|a| shell_quote(a))
                .collect::<Vec<_>>()
                .join(" "),
        ),
        kv("tool version", p.tool_version.clone()),
        kv(
            "git commit",
            p.git_commit.clone().unwrap_or_else(|| "unknown".into()),
        ),
        kv("machine cores", p.machine_cores.to_string()),
        kv(
            "worker threads",
            if p.worker_threads == 0 {
                "not recorded".into()
            } else {
                p.worker_threads.to_string()
            },
        ),
        kv("quick mode", if r.quick { "yes" } else { "no" }.into()),
        kv("synthetic", if r.synthetic { "yes" } else { "no" }.into()),
        kv("total wall time", format!("{:.1} s", p.total_wall_seconds)),
        kv("results format", r.format_version.to_string()),
    ];
    b.push(Block::Table {
        head: vec!["Item".into(), "Value".into()],
        rows,
        left: 2,
    });
    b.push(Block::Heading(3, "Seeds".into()));
    if p.seeds.is_empty() {
        b.push(Block::Para("No seeds recorded.".into()));
    } else {
        b.push(Block::List(
            p.seeds
                .iter()
                .map(|s| format!("{}: {}", s.name, s.seed))
                .collect(),
        ));
    }
    b.push(Block::Heading(3, "Time per stage".into()));
    if p.stages.is_empty() {
        b.push(Block::Para("No stage timings recorded.".into()));
    } else {
        // CPU time over wall time: the cores a stage kept busy (1.0 is one core).
        let cpu = |c: Option<f64>| c.map_or("-".to_string(), |c| format!("{c:.1}"));
        let busy = |c: Option<f64>, w: f64| match c {
            Some(c) if w > 0.05 => format!("{:.2}", c / w),
            _ => "-".into(),
        };
        let mut rows: Vec<Row> = p
            .stages
            .iter()
            .map(|s| Row {
                cells: vec![
                    s.name.clone(),
                    if s.cached { "cached" } else { "computed" }.into(),
                    format!("{:.1}", s.wall_seconds),
                    cpu(s.cpu_seconds),
                    busy(s.cpu_seconds, s.wall_seconds),
                ],
                paper: false,
            })
            .collect();
        let total_cpu: Option<f64> = p.stages.iter().map(|s| s.cpu_seconds).sum();
        rows.push(Row {
            cells: vec![
                "total".into(),
                String::new(),
                format!("{:.1}", p.total_wall_seconds),
                cpu(total_cpu),
                busy(total_cpu, p.total_wall_seconds),
            ],
            paper: false,
        });
        b.push(Block::Table {
            head: vec![
                "Stage".into(),
                "".into(),
                "wall time (s)".into(),
                "CPU time (s)".into(),
                "cores busy".into(),
            ],
            rows,
            left: 2,
        });
    }
}

fn rerun(r: &Results, b: &mut Vec<Block>) {
    let p = &r.provenance;
    b.push(Block::Heading(2, "How to rerun".into()));
    let mut lines: Vec<String> = p.rerun_commands.clone();
    if lines.is_empty() && !p.command_line.is_empty() {
        lines.push(
            p.command_line
                .iter()
                .map(|a| shell_quote(a))
                .collect::<Vec<_>>()
                .join(" "),
        );
    }
    if lines.is_empty() {
        b.push(Block::Para("No command recorded.".into()));
    } else {
        b.push(Block::Para(
            "From the repository root; the same seeds give the same numbers, bit for bit. \
             Intermediate results are cached under the output directory, so a rerun resumes."
                .into(),
        ));
        b.push(Block::Code(lines));
    }
    if !p.seeds.is_empty() {
        b.push(Block::Para(format!(
            "Seeds used: {}.",
            p.seeds
                .iter()
                .map(|s| format!("{} = {}", s.name, s.seed))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
}

fn definitions(b: &mut Vec<Block>) {
    b.push(Block::Heading(2, "How to read the tables".into()));
    b.push(Block::List(vec![
        "The paper's meanings (section 4.2): TP = judged success, truly succeeded; TN = judged \
         failure, truly failed (a failure correctly detected); FP = judged failure, truly \
         succeeded (a false alarm); FN = judged success, truly failed (a missed failure)."
            .into(),
        "cnt = checks over all executions; accuracy = (TP + TN) / cnt; 95% CI = Wilson score \
         interval of the accuracy over the cnt checks (checks within one execution are not \
         independent, so the interval is optimistic)."
            .into(),
        "Fail. precision = TN / (TN + FP): the share of alarms that were real failures. \
         Fail. recall = TN / (TN + FN): the share of real failures that raised an alarm."
            .into(),
        "#ES = executions in which every action succeeded and was judged so; #EF = executions \
         stopped by a correctly detected failure (a TN). Δ acc. = our accuracy minus the \
         paper's printed one, in percentage points."
            .into(),
    ]));
}

fn paper_notes(b: &mut Vec<Block>) {
    b.push(Block::Heading(2, "Notes on the paper's numbers".into()));
    b.push(Block::Para(
        "The paper's rows are copied as printed. Checking them against their own definitions \
         finds:"
            .into(),
    ));
    b.push(Block::List(
        PAPER_INCONSISTENCIES
            .iter()
            .map(|s| s.to_string())
            .collect(),
    ));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comparison_uses_our_interval() {
        let row = |tp, tn, fp, fn_| TableRow {
            counts: ConfusionCounts { tp, tn, fp, fn_ },
            executions: 50,
            es: 0,
            ef: 0,
        };
        let p = paper::table2_row(5); // 90.8%
                                      // 138 of 152 = 90.8%: inside.
        assert_eq!(comparison(&row(130, 8, 8, 6), p), Some(Comparison::Matches));
        // 199 of 200 = 99.5%, interval [97.2, 99.9]: beats.
        assert_eq!(comparison(&row(190, 9, 1, 0), p), Some(Comparison::Beats));
        // 150 of 200 = 75%, interval [68.6, 80.5]: misses.
        assert_eq!(
            comparison(&row(140, 10, 40, 10), p),
            Some(Comparison::Misses)
        );
        assert_eq!(comparison(&row(0, 0, 0, 0), p), None);
        assert_eq!(comparison(&row(1, 0, 0, 0), None), None);
    }

    #[test]
    fn ours_plus_is_beyond_the_paper_and_compared_with_ours() {
        assert!(is_beyond_paper("Ours+ (5)"));
        assert!(!is_beyond_paper("Ours (5)"));
        assert!(!is_beyond_paper("Ours (no-ft)"));
        assert_eq!(paper_approach("Ours+ (5)"), "Ours (5)");
        assert_eq!(paper_approach("baseline (5)"), "baseline (5)");
        assert!(paper::table1_row(&paper_approach("Ours+ (5)"), RequestType::SeR).is_some());
    }

    #[test]
    fn shell_quoting() {
        assert_eq!(shell_quote("--out"), "--out");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }
}
