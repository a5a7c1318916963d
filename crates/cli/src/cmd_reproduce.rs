//! `planguard reproduce` (the paper's experiments from nothing to the report) and
//! `planguard report` (rebuild a report from results.json). Thin wrappers over
//! `planguard_experiments`.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use planguard_experiments::{rebuild_report, reproduce, ReproduceConfig};

/// Arguments of `planguard reproduce`.
#[derive(Args, Debug)]
#[command(after_help = "\
Examples:
  planguard reproduce --out report                # the paper's protocol (40-50 min on 2 shared cores)
  planguard reproduce --out report-quick --quick  # the same pipeline, reduced counts (< 5 min)
  planguard reproduce --out report-paper --no-ours-plus  # without the beyond-the-paper Ours+ rows
  planguard reproduce --out report --alpha 0.2    # conformal rows at a 20% false-alarm rate
  planguard reproduce --out report --seed 1 --jobs 2

Stages: collect D_M (DIR/data/random), record demos (DIR/data/demos, DIR/data/demos-baseline),
learn Ours (N) for every demo count (DIR/plans/ours-N, with the Action Model and the Detect
Model in DIR/plans/ours-5.cache), baselines (DIR/plans/baseline-N), every table row
(DIR/rows/<row>.json), Figure 3 (DIR/rows/figure3.json), report (DIR/report.md, DIR/index.html,
DIR/results.json). A rerun reuses everything whose settings did not change; delete a row's JSON
to rerun that row. See docs/reproduce.md.")]
pub struct ReproduceArgs {
    /// Output folder (created): caches, results.json and the report.
    #[arg(long)]
    out: PathBuf,
    /// Reduced counts (10 executions per row, fewer demos and seeds, small models); every table
    /// says so.
    #[arg(long)]
    quick: bool,
    /// Base seed of every stage.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (0 = all cores). Results do not depend on it.
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Skip the "Ours+" rows of Tables 1 and 3 (beyond the paper: Ours with the improved
    /// detector options; one more learn and three more rows).
    #[arg(long)]
    no_ours_plus: bool,
    /// Beyond the paper: the false-alarm rate of the conformal rows ("Ours (5), alpha A" and
    /// "Ours+ (5), alpha A": the same detectors with thresholds from the held-out demos, see
    /// `planguard learn --alpha`), in (0, 1).
    #[arg(long, default_value_t = 0.1, value_parser = crate::cmd_plan::parse_alpha)]
    alpha: f64,
    /// Skip the conformal rows (two more learns of thresholds and four more rows).
    #[arg(long)]
    no_alpha: bool,
}

/// Arguments of `planguard report`.
#[derive(Args, Debug)]
#[command(after_help = "\
Examples:
  planguard report --results report/results.json --out report
  planguard report --results report/results.json --out /tmp/report-copy
  planguard report --fill RESULTS.md          # regenerate its blocks from results/*.json
  planguard report --fill RESULTS.md --check  # exit 1 if a block differs (CI runs this)

Writes report.md, index.html, results.json and figures/ into --out from the numbers in
--results, without rerunning anything.

--fill regenerates the blocks of a Markdown document that start with
`<!-- planguard report: KIND FILE... -->` and end with `<!-- end of planguard report -->`
(KIND: runs, accuracy, completion or tables; FILEs relative to the document), and leaves the
prose around them alone. It also says, in a git checkout, which files that compute results
changed since the commit each results file was run at.")]
pub struct ReportArgs {
    /// A results.json written by `planguard reproduce`.
    #[arg(long, required_unless_present = "fill", conflicts_with = "fill")]
    results: Option<PathBuf>,
    /// Output folder of the report.
    #[arg(long, required_unless_present = "fill", conflicts_with = "fill")]
    out: Option<PathBuf>,
    /// A Markdown document whose generated blocks to regenerate in place (e.g. RESULTS.md).
    #[arg(long, value_name = "DOC")]
    fill: Option<PathBuf>,
    /// With --fill: change nothing; exit 1 if a block differs from what its results give.
    #[arg(long, requires = "fill")]
    check: bool,
}

/// Runs `planguard reproduce`.
pub fn run_reproduce(a: ReproduceArgs) -> anyhow::Result<()> {
    planguard_nn::runtime::set_single_threaded();
    planguard_nn::runtime::tune_allocator();
    let mut cfg = if a.quick {
        ReproduceConfig::quick(&a.out)
    } else {
        ReproduceConfig::full(&a.out)
    };
    cfg.seed = a.seed;
    cfg.jobs = a.jobs;
    if a.no_ours_plus {
        cfg.ours_plus = None;
    }
    cfg.alpha = (!a.no_alpha).then_some(a.alpha);
    let cmd: Vec<String> = std::env::args().collect();
    let (results, files) = reproduce(&cfg, cmd, &mut |line| eprintln!("{line}"))
        .with_context(|| format!("reproducing into {}", a.out.display()))?;
    println!(
        "wrote {} and {} ({} Table 1 rows, {} Table 2 rows, {} Figure 3 curves; {:.0} s)",
        files.markdown.display(),
        files.html.display(),
        results.table1.len(),
        results.table2.len(),
        results.figure3.len(),
        results.provenance.total_wall_seconds
    );
    Ok(())
}

/// Runs `planguard report`.
pub fn run_report(a: ReportArgs) -> anyhow::Result<()> {
    if let Some(doc) = &a.fill {
        return crate::cmd_report_fill::run(doc, a.check);
    }
    let (Some(results), Some(out)) = (&a.results, &a.out) else {
        anyhow::bail!("--results and --out are needed (or --fill DOC)");
    };
    let files = rebuild_report(results, out)
        .with_context(|| format!("rebuilding the report from {}", results.display()))?;
    println!(
        "wrote {} and {}",
        files.markdown.display(),
        files.html.display()
    );
    Ok(())
}
