//! Integration tests of the report writer on synthetic results.

#[path = "common/synthetic.rs"]
mod synthetic;

use std::path::{Path, PathBuf};

use planguard_eval::{
    paper, write_report, ConfusionCounts, EvalError, RequestType, Results, TableRow,
};

/// A fresh scratch folder, removed when the test ends (they piled up in /tmp, one set per run).
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn fresh_dir(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("planguard-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap()
}

/// Wilson 95% interval, written out independently of the library's.
fn wilson(k: u64, n: u64) -> (f64, f64) {
    let (k, n, z) = (k as f64, n as f64, 1.96f64);
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}

fn line_with<'a>(md: &'a str, parts: &[&str]) -> &'a str {
    md.lines()
        .find(|l| parts.iter().all(|p| l.contains(p)))
        .unwrap_or_else(|| panic!("no line with {parts:?}"))
}

#[test]
fn every_section_and_the_papers_numbers_are_present() {
    let dir = fresh_dir("sections");
    let r = synthetic::synthetic_results_with_map(3, false, &dir);
    let files = write_report(&r, &dir).unwrap();
    let md = read(&files.markdown);
    let html = read(&files.html);
    for h in [
        "What ran",
        "Summary against the paper",
        "Table 1 (RQ1)",
        "Table 2 (RQ2)",
        "Figure 3 (RQ2)",
        "Table 3 (RQ3)",
        "Beyond the paper",
        "Recovery",
        "Online monitoring",
        "Feature-group ablation",
        "Where the errors are",
        "Traces",
        "Provenance",
        "Time per stage",
        "How to rerun",
        "Notes on the paper's numbers",
    ] {
        assert!(md.contains(h), "markdown lacks {h}");
        assert!(html.contains(&h.replace('\'', "&#39;")), "html lacks {h}");
    }
    // Every printed paper row appears as a "paper" row with its printed accuracy and counts.
    for p in &paper::TABLE1 {
        let row = line_with(
            &md,
            &[
                &format!("| *{}* |", p.approach),
                &format!("*{}*", p.request),
                "*paper*",
                &format!("*{:.1}%*", p.row.accuracy_percent),
            ],
        );
        assert!(row.contains(&format!("*{}*", p.row.ef)), "{row}");
        // The raw counts are in the folded counts table, on the row's own line.
        line_with(
            &md,
            &[&format!(
                "| *{}* | *{}* | *paper* | *{}* | *{}* | *{}* | *{}* | *{}* |",
                p.approach, p.request, p.row.cnt, p.row.tp, p.row.tn, p.row.fp, p.row.fn_
            )],
        );
    }
    for (d, p) in &paper::TABLE2 {
        line_with(
            &md,
            &[
                &format!("| *{d}* |"),
                "*paper*",
                &format!("*{:.1}%*", p.accuracy_percent),
            ],
        );
    }
    line_with(&md, &["*8-step*", "*paper*", "*88.0%*"]);
    line_with(&md, &["*8-step*", "*paper*", "*259*"]);
    for inc in paper::PAPER_INCONSISTENCIES {
        assert!(md.contains(inc));
    }
    // One figure file per figure, each referenced from the Markdown and embedded in the HTML.
    assert_eq!(files.figures.len(), 3 + 6);
    for f in &files.figures {
        let name = f.file_name().unwrap().to_string_lossy();
        assert!(md.contains(&format!("](figures/{name})")), "{name}");
        assert!(html.contains(&format!("alt=\"{name}\"")), "{name}");
        assert!(read(f).contains("<svg"), "{name}");
    }
    // The seeds and the rerun command are shown.
    assert!(md.contains("reproduce = 3") && md.contains("--seed 3"));
    assert!(
        md.contains("'report dir'"),
        "arguments with spaces are quoted"
    );
}

#[test]
fn accuracies_carry_correct_wilson_intervals_and_precision_recall() {
    let dir = fresh_dir("intervals");
    let r = synthetic::synthetic_results(5, false);
    let files = write_report(&r, &dir).unwrap();
    let md = read(&files.markdown);
    for row in &r.table1 {
        let c = row.row.counts;
        let (lo, hi) = wilson(c.tp + c.tn, c.cnt());
        let lead = format!("| {} | {} | ours |", row.approach, row.request);
        line_with(
            &md,
            &[&format!(
                "{lead} {} | {} | {} | {} | {} |",
                c.cnt(),
                c.tp,
                c.tn,
                c.fp,
                c.fn_
            )],
        );
        let acc = 100.0 * (c.tp + c.tn) as f64 / c.cnt() as f64;
        let line = line_with(&md, &[&format!("{lead} {acc:.1}% |")]);
        assert!(
            line.contains(&format!("[{:.1}, {:.1}]", lo * 100.0, hi * 100.0)),
            "{line} lacks [{lo}, {hi}]"
        );
        if c.tn + c.fn_ > 0 {
            let recall = 100.0 * c.tn as f64 / (c.tn + c.fn_) as f64;
            assert!(line.contains(&format!("| {recall:.1}% |")), "{line}");
        }
    }
    // The paper's Ours (5) SeR: 138 of 152 -> Wilson [85.1, 94.4].
    let (lo, hi) = wilson(138, 152);
    assert_eq!(
        format!("[{:.1}, {:.1}]", lo * 100.0, hi * 100.0),
        "[85.1, 94.4]"
    );
    line_with(
        &md,
        &["| *Ours (5)* | *SeR* |", "*90.8%*", "*[85.1, 94.4]*"],
    );
}

#[test]
fn quick_banner_on_every_table_only_when_quick() {
    let banner = "Quick mode: reduced counts";
    let dir = fresh_dir("quick");
    let r = synthetic::synthetic_results(1, true);
    let md = read(&write_report(&r, &dir).unwrap().markdown);
    // Top of the report + summary, Tables 1, 2, 3, Figure 3, recovery, monitoring, ablation,
    // errors.
    assert_eq!(md.matches(banner).count(), 10, "{md}");
    // Each table section's heading is followed by the banner before its table.
    for h in ["## Table 1", "## Table 2", "## Table 3", "## Figure 3"] {
        let at = md.find(h).unwrap();
        let next_table = at + md[at..].find("\n|").unwrap();
        assert!(md[at..next_table].contains(banner), "{h}");
    }
    let dir = fresh_dir("not-quick");
    let r = synthetic::synthetic_results(1, false);
    let files = write_report(&r, &dir).unwrap();
    assert!(!read(&files.markdown).contains(banner));
    assert!(!read(&files.html).contains(banner));
}

#[test]
fn synthetic_results_are_marked_in_the_title_and_a_banner() {
    let dir = fresh_dir("synthetic");
    let mut r = synthetic::synthetic_results(2, false);
    r.title = "planguard reproduction".into();
    let files = write_report(&r, &dir).unwrap();
    let md = read(&files.markdown);
    assert!(
        md.starts_with("# SYNTHETIC: planguard reproduction\n"),
        "{}",
        &md[..80]
    );
    assert!(md.contains("SYNTHETIC RESULTS: every number below is made up"));
    assert!(read(&files.html).contains("<title>SYNTHETIC: planguard reproduction</title>"));
}

#[test]
fn same_results_give_the_same_bytes() {
    let a = fresh_dir("det-a");
    let b = fresh_dir("det-b");
    let fa = write_report(&synthetic::synthetic_results_with_map(9, false, &a), &a).unwrap();
    let fb = write_report(&synthetic::synthetic_results_with_map(9, false, &b), &b).unwrap();
    let pairs = [
        (fa.markdown, fb.markdown),
        (fa.html, fb.html),
        (fa.results_json, fb.results_json),
    ];
    for (x, y) in pairs
        .iter()
        .cloned()
        .chain(fa.figures.into_iter().zip(fb.figures))
    {
        assert_eq!(
            std::fs::read(&x).unwrap(),
            std::fs::read(&y).unwrap(),
            "{x:?}"
        );
    }
    // A rewrite into the same directory is byte-identical too.
    let again = write_report(&synthetic::synthetic_results_with_map(9, false, &a), &a).unwrap();
    assert_eq!(read(&again.markdown), read(&pairs[0].1));
}

#[test]
fn html_has_no_external_references() {
    let dir = fresh_dir("external");
    let r = synthetic::synthetic_results_with_map(4, false, &dir);
    let html = read(&write_report(&r, &dir).unwrap().html);
    let lower = html.to_lowercase();
    for bad in ["http://", "https://", "@import", "url(", "<script", "<link"] {
        assert!(!lower.contains(bad), "html contains {bad}");
    }
    // Every src is an embedded data: URI, every href an in-page anchor.
    for (attr, ok) in [("src=\"", "data:"), ("href=\"", "#")] {
        let mut n = 0;
        for (i, _) in html.match_indices(attr) {
            assert!(html[i + attr.len()..].starts_with(ok), "{attr} at {i}");
            n += 1;
        }
        assert!(n > 0, "no {attr}");
    }
}

#[test]
fn regression_results_json_floats_round_trip_exactly() {
    // serde_json's default float parser can be off by one ulp; results.json must reload to
    // the very same numbers (so a report rebuilt from the JSON is byte-identical).
    let dir = fresh_dir("json-floats");
    let r = synthetic::synthetic_results(6, true);
    let files = write_report(&r, &dir).unwrap();
    let back = Results::load(&files.results_json).unwrap();
    assert_eq!(back, r);
    let again = fresh_dir("json-floats-again");
    let files2 = write_report(&back, &again).unwrap();
    assert_eq!(read(&files.markdown), read(&files2.markdown));
    assert_eq!(read(&files.results_json), read(&files2.results_json));
}

#[test]
fn results_json_round_trips_and_bad_files_are_named() {
    let dir = fresh_dir("json");
    let r = synthetic::synthetic_results(6, true);
    let files = write_report(&r, &dir).unwrap();
    assert_eq!(Results::load(&files.results_json).unwrap(), r);

    let corrupt = dir.join("corrupt.json");
    std::fs::write(&corrupt, "{\"format_version\": 1, \"title\": ").unwrap();
    let e = Results::load(&corrupt).unwrap_err();
    assert!(matches!(e, EvalError::Parse { .. }), "{e}");
    assert!(e.to_string().contains("corrupt.json"), "{e}");

    let future = dir.join("future.json");
    std::fs::write(
        &future,
        r.to_json()
            .replacen("\"format_version\": 1", "\"format_version\": 99", 1),
    )
    .unwrap();
    let e = Results::load(&future).unwrap_err();
    assert!(
        matches!(
            e,
            EvalError::Version {
                found: 99,
                expected: 1,
                ..
            }
        ),
        "{e}"
    );

    let e = Results::load(&dir.join("missing.json")).unwrap_err();
    assert!(e.to_string().contains("missing.json"), "{e}");
}

fn report_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|it| {
            it.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn unwritable_directory_is_an_error_and_leaves_no_files() {
    let base = fresh_dir("unwritable");
    let blocker = base.join("a_file");
    std::fs::write(&blocker, "not a directory").unwrap();
    let dir = blocker.join("report");
    let e = write_report(&synthetic::synthetic_results(1, false), &dir).unwrap_err();
    assert!(matches!(e, EvalError::Io { .. }), "{e}");
    assert!(e.to_string().contains("a_file"), "{e}");
    assert_eq!(report_files(&base), vec!["a_file".to_string()]);

    // A file where the figures folder should be: error before any report file is written.
    let dir = fresh_dir("figures-blocked");
    std::fs::write(dir.join("figures"), "x").unwrap();
    let e = write_report(&synthetic::synthetic_results(1, false), &dir).unwrap_err();
    assert!(e.to_string().contains("figures"), "{e}");
    assert_eq!(report_files(&dir), vec!["figures".to_string()]);
}

#[test]
fn invalid_results_leave_an_existing_report_untouched() {
    let dir = fresh_dir("invalid");
    let good = synthetic::synthetic_results(1, false);
    let files = write_report(&good, &dir).unwrap();
    let before_md = read(&files.markdown);
    let before_json = read(&files.results_json);

    let mut bad = good.clone();
    bad.figure3[3].accuracy[2] = f64::NAN;
    let e = write_report(&bad, &dir).unwrap_err();
    assert!(e.to_string().contains("figure3[3].accuracy[2]"), "{e}");

    let mut bad = good.clone();
    bad.table1[0].row.ef = bad.table1[0].row.counts.tn + 1;
    let e = write_report(&bad, &dir).unwrap_err();
    assert!(e.to_string().contains("table1[0]"), "{e}");

    let mut bad = good.clone();
    bad.traces.maps.push(planguard_eval::MapFigure {
        caption: "gone".into(),
        path: "maps/does_not_exist.svg".into(),
    });
    let e = write_report(&bad, &dir).unwrap_err();
    assert!(e.to_string().contains("does_not_exist.svg"), "{e}");

    assert_eq!(read(&files.markdown), before_md);
    assert_eq!(read(&files.results_json), before_json);
    assert!(
        !report_files(&dir).iter().any(|f| f.contains(".tmp")),
        "temp files left behind"
    );
}

#[test]
fn empty_results_say_not_run_and_still_show_the_paper() {
    let dir = fresh_dir("empty");
    let mut r = Results::new("planguard reproduction", Default::default());
    r.table1.push(planguard_eval::Table1Row {
        approach: "Ours (5)".into(),
        request: RequestType::SeR,
        row: TableRow {
            counts: ConfusionCounts {
                tp: 10,
                tn: 2,
                fp: 0,
                fn_: 0,
            },
            executions: 4,
            es: 2,
            ef: 2,
        },
        failed_demos: None,
    });
    let files = write_report(&r, &dir).unwrap();
    let md = read(&files.markdown);
    // Only the summary chart of Table 1, the one table with a measured row.
    let names: Vec<_> = files
        .figures
        .iter()
        .map(|f| f.file_name().unwrap())
        .collect();
    assert_eq!(names, ["summary_table1.svg"]);
    assert!(md.contains("Table 3 (RQ3): not run."));
    assert!(md.contains("Recovery: not run."));
    // The measured row, with its difference to the paper's 90.8%: 100.0 - 90.8 = +9.2 pp.
    line_with(
        &md,
        &["| Ours (5) | SeR | ours |", "100.0%", "+9.2 pp (matches)"],
    );
    // 12 of 12 checks: Wilson [75.8, 100.0] holds the paper's 90.8%, so the summary says so.
    assert!(
        md.contains(
            "Table 1, Ours (5) SeR: accuracy 100.0% [75.8, 100.0] over 12 checks vs the paper's \
         90.8%: matches the paper; #ES 2 of 4 executions (paper 28 of 50)."
        ),
        "{md}"
    );
    // Rows the run did not produce are marked, not invented.
    line_with(&md, &["| Ours (5) | VeR | ours | not run |"]);
    line_with(&md, &["| baseline (100) | SeR | ours | not run |"]);
    assert!(!md.contains("SYNTHETIC"));
}

#[test]
fn the_summary_charts_come_first_before_any_table() {
    let dir = fresh_dir("summary_first");
    let r = synthetic::synthetic_results(5, false);
    let rendered = planguard_eval::render_report(&r, &dir).unwrap();
    let names: Vec<&str> = rendered.figures.iter().map(|f| f.file.as_str()).collect();
    assert_eq!(
        names[..3],
        [
            "summary_table1.svg",
            "summary_table2.svg",
            "summary_table3.svg"
        ]
    );
    for (text, table1, what_ran, first_table) in [
        (
            &rendered.html,
            "<h2 id=\"table-1-rq1-accuracy-of-failure-detection\">",
            "<h2 id=\"what-ran\">",
            "<table>",
        ),
        (
            &rendered.markdown,
            "## Table 1 (RQ1)",
            "## What ran",
            "\n| ",
        ),
    ] {
        let charts: Vec<usize> = names[..3]
            .iter()
            .map(|n| text.find(*n).unwrap_or_else(|| panic!("{n} missing")))
            .collect();
        let last_chart = *charts.iter().max().unwrap();
        assert!(charts.windows(2).all(|w| w[0] < w[1]), "in table order");
        for later in [table1, what_ran, first_table] {
            let at = text
                .find(later)
                .unwrap_or_else(|| panic!("{later} missing"));
            assert!(last_chart < at, "the summary charts come before {later:?}");
        }
    }
    // One dot per measured Table 1 row (plus held-out scenes) and one or two in the legend.
    let t1 = &rendered.figures[0].svg;
    let legend = 1 + usize::from(!r.heldout_scenes.is_empty());
    assert_eq!(
        t1.matches("<circle").count(),
        r.table1.len() + r.heldout_scenes.len() + legend
    );
}
