//! The report's content: which sections, tables and words, built from [`Results`].

use super::cells::{
    ci, comparison, count_tables, failed_note, head, not_run_row, ours_row, paper_row, plural,
    push_comparison,
};
use super::doc::{Block, Row};
use super::shared::{pct, quick, QUICK_TABLE_BANNER};
use super::Figure;
use crate::paper::{self, PaperRow, PAPER_INCONSISTENCIES};
use crate::results::{RequestType, Results};
use planguard_metrics::TableRow;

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
    super::beyond::section(r, &mut b);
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
    use crate::report::cells::Comparison;
    use planguard_metrics::ConfusionCounts;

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
