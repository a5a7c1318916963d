//! The results schema: every number the report shows, written as `DIR/results.json`.
//!
//! The experiment runner fills a [`Results`]; [`crate::write_report`] turns it into Markdown,
//! HTML and figures. Scripts read the JSON directly, so the schema is versioned
//! ([`RESULTS_FORMAT_VERSION`]) and every field is documented here. Lists keep the order in
//! which they were filled (no maps), so the same run gives the same bytes.
//!
//! Why one file this long (about 1000 lines of code, 185 of tests): it is the results.json schema,
//! one documented type per report section, kept together so the schema reads as one document under
//! one `RESULTS_FORMAT_VERSION`.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use planguard_metrics::{ErrorCount, TableRow};

/// Version of the `results.json` layout. Bump it when a field changes meaning or is removed;
/// [`Results::load`] refuses other versions rather than misreading them.
pub const RESULTS_FORMAT_VERSION: u32 = 1;

/// Errors of the report side of the crate: reading/writing results and reports, and invalid
/// results. Every variant names the file or field concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A file or directory could not be read, written, created or renamed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done ("writing", "reading", "creating directory", ...).
        action: &'static str,
        /// The file or directory concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A results file is not valid JSON of the expected shape.
    #[error("{path}: not a valid results file: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the JSON parser said (with line and column).
        message: String,
    },
    /// A results file of a layout version this build does not understand.
    #[error("{path}: results format_version {found}, this build reads version {expected}")]
    Version {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
        /// The version this build reads.
        expected: u32,
    },
    /// A value inside the results is unusable (NaN, out of range, inconsistent lengths, ...).
    #[error("invalid results: {field}: {problem}")]
    Invalid {
        /// Where, as a path into the results (e.g. `figure3[2].accuracy[5]`).
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A figure could not be drawn.
    #[error("drawing figure {figure}: {message}")]
    Plot {
        /// The figure's file name.
        figure: String,
        /// The plotting library's message.
        message: String,
    },
    /// A document's generated block ([`crate::fill_document`]) is malformed or names a
    /// results file that cannot be used.
    #[error("{path}, line {line}: {problem}")]
    Document {
        /// The document (e.g. RESULTS.md).
        path: PathBuf,
        /// The 1-based line of the block's start.
        line: usize,
        /// What is wrong.
        problem: String,
    },
}

/// The two request types of the paper's section 4.3.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum RequestType {
    /// Stationary-environmental request: tables and cube where they were in the demos.
    SeR,
    /// Variable-environmental request: tables and cube moved for every execution.
    VeR,
}

impl RequestType {
    /// The paper's abbreviation (`SeR`, `VeR`).
    pub fn label(self) -> &'static str {
        match self {
            RequestType::SeR => "SeR",
            RequestType::VeR => "VeR",
        }
    }
}

impl fmt::Display for RequestType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

/// Everything the report shows. Fill it from real runs (or synthetic data for tests), then
/// call [`crate::write_report`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// Layout version, [`RESULTS_FORMAT_VERSION`] when written by this build.
    pub format_version: u32,
    /// The report's title. Synthetic results must say so here (the report also shows a banner).
    pub title: String,
    /// True when the numbers are made up (tests, layout demos), not measured.
    pub synthetic: bool,
    /// True for `--quick` runs: reduced counts, shown as a banner on every table.
    pub quick: bool,
    /// How the numbers were produced.
    pub provenance: Provenance,
    /// The paper's Table 1 (RQ1): approaches x request types.
    pub table1: Vec<Table1Row>,
    /// The paper's Table 2 (RQ2): Ours with different demo counts, SeR.
    pub table2: Vec<Table2Row>,
    /// The paper's Table 3 (RQ3): the 8-step two-cube task with the 4-step detectors.
    pub table3: Option<Table3Row>,
    /// Beyond the paper: Table 3 with the "Ours+" detectors (the improved detector options)
    /// on the same executions; compared with the paper's Ours row.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table3_plus: Option<Table3Row>,
    /// Beyond the paper: task completion with and without recovery.
    pub recovery: Vec<RecoveryRow>,
    /// Beyond the paper: online monitoring (detection delay, false alarms per action-second).
    pub monitoring: Vec<MonitoringRow>,
    /// Beyond the paper: feature-group ablation.
    pub ablation: Vec<AblationRow>,
    /// Beyond the paper: held-out scenes (scenario files never used to learn or tune).
    #[serde(default)]
    pub heldout_scenes: Vec<SceneRow>,
    /// Beyond the paper: task completion of the learned controllers alone (no detector stops
    /// an execution), per scene and task, with the first physical failure of each failed one.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub completion: Vec<CompletionRow>,
    /// Beyond the paper: the main plan beside one learned from demos that grip firmly, per
    /// request type: completion alone, its detectors on its own executions, and with recovery.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grip: Vec<GripRow>,
    /// Beyond the paper: plans whose thresholds were set conformally at a false-alarm rate
    /// alpha (`--alpha`), with each detector's calibration on the held-out demos; their
    /// executions are Table 1 rows of the same approach name.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub alpha: Vec<AlphaRow>,
    /// The paper's Figure 3: held-out accuracy per fine-tuning step, per detector, demo count
    /// and seed.
    pub figure3: Vec<ConvergenceCurve>,
    /// Which detector erred on which failure reason, per experiment.
    pub errors: Vec<ErrorCount>,
    /// Optional per-frame traces for the figures.
    pub traces: Traces,
    /// Free-form remarks the runner wants in the report (e.g. known deviations).
    pub notes: Vec<String>,
}

impl Results {
    /// Empty results with the given title and provenance: nothing ran yet.
    pub fn new(title: impl Into<String>, provenance: Provenance) -> Self {
        Results {
            format_version: RESULTS_FORMAT_VERSION,
            title: title.into(),
            synthetic: false,
            quick: false,
            provenance,
            table1: Vec::new(),
            table2: Vec::new(),
            table3: None,
            table3_plus: None,
            recovery: Vec::new(),
            monitoring: Vec::new(),
            ablation: Vec::new(),
            heldout_scenes: Vec::new(),
            completion: Vec::new(),
            grip: Vec::new(),
            alpha: Vec::new(),
            figure3: Vec::new(),
            errors: Vec::new(),
            traces: Traces::default(),
            notes: Vec::new(),
        }
    }

    /// Puts `row` into Table 1, replacing an earlier row of the same approach and request in
    /// place (so a resumed run that recomputes a row does not list it twice).
    pub fn upsert_table1(&mut self, row: Table1Row) {
        match self
            .table1
            .iter_mut()
            .find(|r| r.approach == row.approach && r.request == row.request)
        {
            Some(old) => *old = row,
            None => self.table1.push(row),
        }
    }

    /// Puts `row` into Table 2, replacing an earlier row with the same demo count in place.
    pub fn upsert_table2(&mut self, row: Table2Row) {
        match self.table2.iter_mut().find(|r| r.demos == row.demos) {
            Some(old) => *old = row,
            None => self.table2.push(row),
        }
    }

    /// Puts a Figure 3 curve in, replacing an earlier one of the same detector, demo count and
    /// seed in place.
    pub fn upsert_curve(&mut self, curve: ConvergenceCurve) {
        match self.figure3.iter_mut().find(|c| {
            c.detector == curve.detector && c.demos == curve.demos && c.seed == curve.seed
        }) {
            Some(old) => *old = curve,
            None => self.figure3.push(curve),
        }
    }

    /// Pretty JSON, newline-terminated; the exact bytes of `results.json`.
    pub fn to_json(&self) -> String {
        // Serialising plain data structs cannot fail (no maps with non-string keys).
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Parses results JSON; `path` only names the source in errors.
    pub fn from_json(text: &str, path: &Path) -> Result<Self, EvalError> {
        #[derive(Deserialize)]
        struct VersionOnly {
            format_version: u32,
        }
        let parse_err = |e: serde_json::Error| EvalError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let v: VersionOnly = serde_json::from_str(text).map_err(parse_err)?;
        if v.format_version != RESULTS_FORMAT_VERSION {
            return Err(EvalError::Version {
                path: path.to_path_buf(),
                found: v.format_version,
                expected: RESULTS_FORMAT_VERSION,
            });
        }
        let r: Results = serde_json::from_str(text).map_err(parse_err)?;
        r.validate()?;
        Ok(r)
    }

    /// Reads and validates a `results.json`.
    pub fn load(path: &Path) -> Result<Self, EvalError> {
        let text = std::fs::read_to_string(path).map_err(|source| EvalError::Io {
            action: "reading",
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json(&text, path)
    }

    /// Validates, then writes the JSON atomically (temp file + rename).
    pub fn save(&self, path: &Path) -> Result<(), EvalError> {
        self.validate()?;
        write_atomic(path, self.to_json().as_bytes())
    }

    /// Checks that every number is usable: finite, inside its range, with consistent lengths.
    /// [`crate::write_report`] calls this first, so bad results never produce a half report.
    pub fn validate(&self) -> Result<(), EvalError> {
        let bad = |field: String, problem: &str| {
            Err(EvalError::Invalid {
                field,
                problem: problem.to_string(),
            })
        };
        if self.format_version != RESULTS_FORMAT_VERSION {
            return bad(
                "format_version".into(),
                &format!(
                    "is {}, expected {RESULTS_FORMAT_VERSION}",
                    self.format_version
                ),
            );
        }
        if self.title.trim().is_empty() {
            return bad("title".into(), "is empty");
        }
        let p = &self.provenance;
        for (i, s) in p.stages.iter().enumerate() {
            if !(s.wall_seconds.is_finite() && s.wall_seconds >= 0.0) {
                return bad(
                    format!("provenance.stages[{i}].wall_seconds"),
                    "must be finite and >= 0",
                );
            }
        }
        if !(p.total_wall_seconds.is_finite() && p.total_wall_seconds >= 0.0) {
            return bad(
                "provenance.total_wall_seconds".into(),
                "must be finite and >= 0",
            );
        }
        for (i, r) in self.table1.iter().enumerate() {
            check_row(&format!("table1[{i}]"), &r.row)?;
            if r.approach.trim().is_empty() {
                return bad(format!("table1[{i}].approach"), "is empty");
            }
        }
        for (i, r) in self.table2.iter().enumerate() {
            check_row(&format!("table2[{i}]"), &r.row)?;
        }
        if let Some(r) = &self.table3 {
            check_row("table3", &r.row)?;
        }
        if let Some(r) = &self.table3_plus {
            check_row("table3_plus", &r.row)?;
        }
        for (i, r) in self.recovery.iter().enumerate() {
            let f = format!("recovery[{i}]");
            if r.completed_without_recovery > r.executions
                || r.completed_with_recovery > r.executions
            {
                return bad(f, "more completed tasks than executions");
            }
            if r.successful_recoveries > r.recovery_attempts {
                return bad(f, "more successful recoveries than attempts");
            }
        }
        for (i, r) in self.monitoring.iter().enumerate() {
            let f = format!("monitoring[{i}]");
            if !(r.action_seconds.is_finite() && r.action_seconds >= 0.0) {
                return bad(f + ".action_seconds", "must be finite and >= 0");
            }
            if r.detected_failures > r.physical_failures {
                return bad(f, "more detected failures than physical failures");
            }
            if r.delays_s.len() as u64 != r.detected_failures {
                return bad(
                    f + ".delays_s",
                    "needs one delay per detected failure (detected_failures)",
                );
            }
            if let Some(k) = r.delays_s.iter().position(|d| !d.is_finite()) {
                return bad(format!("{f}.delays_s[{k}]"), "is not finite");
            }
            if let Some(row) = &r.row {
                check_row(&f, row)?;
            }
        }
        for (i, r) in self.ablation.iter().enumerate() {
            check_row(&format!("ablation[{i}]"), &r.row)?;
        }
        for (i, c) in self.figure3.iter().enumerate() {
            let f = format!("figure3[{i}]");
            if c.detector.trim().is_empty() {
                return bad(f + ".detector", "is empty");
            }
            if c.accuracy.is_empty() {
                return bad(f + ".accuracy", "is empty");
            }
            if let Some(k) = c
                .accuracy
                .iter()
                .position(|a| !(a.is_finite() && (0.0..=1.0).contains(a)))
            {
                return bad(format!("{f}.accuracy[{k}]"), "must be in [0, 1]");
            }
        }
        let t = &self.traces;
        if let Some(s) = &t.segmentation {
            s.check("traces.segmentation")?;
        }
        for (i, p) in t.probability.iter().enumerate() {
            p.check(&format!("traces.probability[{i}]"))?;
        }
        for (i, m) in t.maps.iter().enumerate() {
            if m.path.as_os_str().is_empty() {
                return bad(format!("traces.maps[{i}].path"), "is empty");
            }
        }
        Ok(())
    }
}

fn check_row(field: &str, row: &TableRow) -> Result<(), EvalError> {
    if row.es + row.ef > row.executions {
        return Err(EvalError::Invalid {
            field: field.to_string(),
            problem: format!(
                "#ES {} + #EF {} exceed the {} executions",
                row.es, row.ef, row.executions
            ),
        });
    }
    if row.ef > row.counts.tn {
        return Err(EvalError::Invalid {
            field: field.to_string(),
            problem: format!(
                "#EF {} exceeds #TN {}: each execution stopped by a detected failure has one TN",
                row.ef, row.counts.tn
            ),
        });
    }
    Ok(())
}

/// How the numbers were produced: enough to rerun them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The command line that produced these results, one argument per entry.
    pub command_line: Vec<String>,
    /// Every seed used, by name (e.g. `reproduce`, `table1.ser`).
    pub seeds: Vec<NamedSeed>,
    /// planguard's version (`CARGO_PKG_VERSION` of the CLI).
    pub tool_version: String,
    /// The git commit of the source tree, if known.
    pub git_commit: Option<String>,
    /// Wall time of each pipeline stage, in order.
    pub stages: Vec<StageTiming>,
    /// Wall time of the whole run, seconds.
    pub total_wall_seconds: f64,
    /// Logical cores of the machine the run used.
    pub machine_cores: usize,
    /// Worker threads the run's pool had (`--jobs`, 0 resolved to the cores); 0 in results
    /// written before it was kept.
    #[serde(default)]
    pub worker_threads: usize,
    /// Commands that rerun (parts of) the experiment, shown under "How to rerun".
    pub rerun_commands: Vec<String>,
}

impl Provenance {
    /// Provenance of the running process: `command_line` and `tool_version` as given, the
    /// machine's logical cores and the git commit of the enclosing work tree of the current
    /// directory (read from `.git`, no `git` process; `None` outside a repository).
    pub fn current(command_line: Vec<String>, tool_version: &str) -> Self {
        Provenance {
            command_line,
            tool_version: tool_version.to_string(),
            git_commit: std::env::current_dir().ok().and_then(|d| git_commit_of(&d)),
            machine_cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            ..Default::default()
        }
    }

    /// Runs `f`, records its wall time as a stage named `name`, adds it to the total and
    /// returns its result. `cached` says the stage only loaded an earlier result. The CPU time is
    /// left out (callers that read it record their own [`StageTiming`]).
    pub fn record_stage<T>(&mut self, name: &str, cached: bool, f: impl FnOnce() -> T) -> T {
        let start = std::time::Instant::now();
        let out = f();
        let wall_seconds = start.elapsed().as_secs_f64();
        self.total_wall_seconds += wall_seconds;
        self.stages.push(StageTiming {
            name: name.to_string(),
            wall_seconds,
            cached,
            cpu_seconds: None,
        });
        out
    }
}

/// The commit checked out in the git work tree containing `dir` (searching upwards), read
/// from `.git/HEAD`, the ref file or `packed-refs`; `None` if there is none or it is unreadable.
/// A linked work tree (`git worktree add`) has a `.git` file naming its own git folder, which
/// holds HEAD, while the refs live in the repository's common folder (its `commondir` file).
pub fn git_commit_of(dir: &Path) -> Option<String> {
    let is_hash = |s: &str| s.len() == 40 && s.bytes().all(|b| b.is_ascii_hexdigit());
    let dot_git = dir
        .ancestors()
        .map(|d| d.join(".git"))
        .find(|g| g.exists())?;
    let git = if dot_git.is_dir() {
        dot_git
    } else {
        let text = std::fs::read_to_string(&dot_git).ok()?;
        let target = Path::new(text.trim().strip_prefix("gitdir:")?.trim());
        dot_git.parent()?.join(target)
    };
    let common = match std::fs::read_to_string(git.join("commondir")) {
        Ok(c) => git.join(c.trim()),
        Err(_) => git.clone(),
    };
    let head = std::fs::read_to_string(git.join("HEAD")).ok()?;
    let head = head.trim();
    let Some(reference) = head.strip_prefix("ref: ") else {
        return is_hash(head).then(|| head.to_string());
    };
    for folder in [&git, &common] {
        if let Ok(h) = std::fs::read_to_string(folder.join(reference)) {
            let h = h.trim();
            return is_hash(h).then(|| h.to_string());
        }
    }
    let packed = std::fs::read_to_string(common.join("packed-refs")).ok()?;
    packed.lines().find_map(|l| {
        let (hash, name) = l.split_once(' ')?;
        (name == reference && is_hash(hash)).then(|| hash.to_string())
    })
}

/// One named seed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NamedSeed {
    /// What the seed drives.
    pub name: String,
    /// The seed.
    pub seed: u64,
}

/// Wall time of one pipeline stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageTiming {
    /// The stage (e.g. `collect D_M`, `learn plan (5 demos)`, `table 1`).
    pub name: String,
    /// Wall time, seconds.
    pub wall_seconds: f64,
    /// True when the stage's output came from the cache (so its time is only the load).
    pub cached: bool,
    /// CPU time (user + system, all threads) the process spent in the stage, seconds; divided
    /// by `wall_seconds`, the cores it kept busy. Absent where the OS does not say (or in
    /// results written before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_seconds: Option<f64>,
}

/// One row of Table 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1Row {
    /// The approach, with the paper's names where the paper has the row: `baseline (5)`,
    /// `baseline (100)`, `Ours (no-ft)`, `Ours (5)`; other variants free-form (e.g.
    /// `baseline-rules (5)` for the bare interval postconditions).
    pub approach: String,
    /// SeR or VeR.
    pub request: RequestType,
    /// The counts.
    pub row: TableRow,
    /// Failed demo attempts the detectors also learned from, beyond the approach's successful
    /// demos (absent: none, or results written before they were kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed_demos: Option<u32>,
}

/// One row of Table 2 (SeR).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table2Row {
    /// Successful demonstrations used to fine-tune the detectors.
    pub demos: u32,
    /// The counts.
    pub row: TableRow,
    /// Failed demo attempts recorded on the way to those demos, also used (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed_demos: Option<u32>,
}

/// How a demo count reads in a table: `5`, or `5 (+2 failed)` when failed attempts were used.
pub fn demos_label(demos: u32, failed: Option<u32>) -> String {
    match failed {
        Some(f) if f > 0 => format!("{demos} (+{f} failed)"),
        _ => demos.to_string(),
    }
}

/// One row of a held-out scene: an approach's detectors on executions in a scenario file that
/// no option was chosen on (beyond the paper).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneRow {
    /// The scene's name (the scenario's `name`, e.g. `heldout-layout`).
    pub scene: String,
    /// Its scenario file, as given.
    pub file: String,
    /// Whose detectors judge (`Ours (5)`, `Ours+ (5)`).
    pub approach: String,
    /// The counts.
    pub row: TableRow,
}

/// Task completion of a plan's learned controllers in one scene (beyond the paper): its
/// executions run with every check judged a success, so none stops before the task's end.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompletionRow {
    /// The scene's name (the scenario's `name`).
    pub scene: String,
    /// Its scenario file, as given.
    pub file: String,
    /// The task executed.
    pub task: String,
    /// The request type for the paper's scenes (SeR, VeR); `None` for a held-out scene (never
    /// used to learn a model).
    pub request: Option<RequestType>,
    /// The executions' base seed.
    pub seed: u64,
    /// Executions run.
    pub executions: u64,
    /// Executions whose task truly completed.
    pub completed: u64,
    /// The first truly failed action of each failed execution, counted by action and the
    /// supervisor's reason (most frequent first).
    pub first_failures: Vec<FirstFailure>,
}

/// One plan in one scene, learned from demos whose operators gripped with a force drawn from
/// `grip_range` (beyond the paper, issue 13). The learned controllers grip as their demos did
/// and the detectors learn what that grip looks like, so the two change together: this row
/// holds the plan's completion with its controllers alone, its detectors judging its own
/// executions (counted as Table 1 counts), and its completion with recovery.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripRow {
    /// The plan, e.g. `Ours (5)` or `Ours (5), firm-grip demos`.
    pub approach: String,
    /// The range the demo operators' grip force was drawn from (N, lower and upper bound).
    pub grip_range: [f64; 2],
    /// The request type (its scene).
    pub request: RequestType,
    /// The executions' base seed (the scene's Table 1 seed).
    pub seed: u64,
    /// Executions per row.
    pub executions: u64,
    /// Executions that truly completed the task with no detector stopping anything.
    pub completed_alone: u64,
    /// The first true failure of each execution that did not complete (controllers alone).
    pub first_failures: Vec<FirstFailure>,
    /// The plan's detectors judging its controllers' executions, stopping at the first failure
    /// they see (the paper's protocol).
    pub row: TableRow,
    /// The recovery policy of `completed_with_recovery` (e.g. `retry:2`), when run.
    pub policy: Option<String>,
    /// Executions that truly completed with that recovery, when run.
    pub completed_with_recovery: Option<u64>,
}

/// How many executions' first true failure was `action` failing for `reason`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FirstFailure {
    /// The action's name in the task (e.g. `pick`, `move_2`).
    pub action: String,
    /// The supervisor's failure reason (e.g. `slipped`, `off_target`, `collision`).
    pub reason: String,
    /// Executions.
    pub executions: u64,
}

/// A plan learned with conformal thresholds at `alpha` (beyond the paper): what each detector's
/// calibration achieved on the held-out demos. The executions' false alarms are in the Table 1
/// rows named `approach`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlphaRow {
    /// The approach (a Table 1 row name, e.g. `Ours (5), alpha 0.1`).
    pub approach: String,
    /// The approach it is a variant of, with the paper's thresholds (e.g. `Ours (5)`).
    pub base: String,
    /// The false-alarm rate asked for.
    pub alpha: f64,
    /// Each detector's calibration, by action kind.
    pub detectors: BTreeMap<String, AlphaCalibration>,
}

/// One detector's conformal calibration (as the plan records it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlphaCalibration {
    /// Held-out successful end windows scored.
    pub windows: usize,
    /// The threshold set (`None`: the detector kept its threshold, see `why`).
    pub threshold: Option<f64>,
    /// The share of those windows that alarm at the threshold in force.
    pub heldout_false_alarm_rate: f64,
    /// Why no threshold was set (empty when one was).
    #[serde(default)]
    pub why: String,
}

/// The row of Table 3 (SeR, 8-step task).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table3Row {
    /// Demonstrations of the 4-step task the detectors were learned from.
    pub demos: u32,
    /// The longer task's name (e.g. `two_cubes_8`).
    pub task: String,
    /// The counts.
    pub row: TableRow,
    /// Failed demo attempts also used (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed_demos: Option<u32>,
}

/// Task completion with and without recovery (`--recover retry:N`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecoveryRow {
    /// Whose detectors judge (e.g. `Ours (5)`, `Ours+ (5)`); empty in results written before
    /// this field existed (they were always the main plan's).
    #[serde(default)]
    pub approach: String,
    /// SeR or VeR.
    pub request: RequestType,
    /// The task executed; empty in results written before this field existed (the main
    /// 4-step task, the only one with recovery rows then).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub task: String,
    /// The recovery policy as given on the command line (e.g. `retry:2`).
    pub policy: String,
    /// Executions in each arm.
    pub executions: u64,
    /// Executions whose task truly completed with the paper's stop-on-failure behaviour.
    pub completed_without_recovery: u64,
    /// Executions whose task truly completed with recovery.
    pub completed_with_recovery: u64,
    /// Recovery attempts made (over all executions).
    pub recovery_attempts: u64,
    /// Attempts after which the retried action truly succeeded.
    pub successful_recoveries: u64,
}

/// Online monitoring (`--monitor online`): delay from a physical failure to the alarm, and
/// false alarms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MonitoringRow {
    /// Whose monitors judge (e.g. `Ours (5)`, `Ours+ (5)`); empty in results written before
    /// this field existed (they were always the main plan's).
    #[serde(default)]
    pub approach: String,
    /// SeR or VeR.
    pub request: RequestType,
    /// How often the detector was evaluated during an action, seconds (e.g. 0.1).
    pub period_s: f64,
    /// Executions.
    pub executions: u64,
    /// Physical failures the supervisor saw during actions.
    pub physical_failures: u64,
    /// Of those, how many raised an online alarm.
    pub detected_failures: u64,
    /// Delay from each detected physical failure to its alarm, seconds (one per detected
    /// failure; negative if the alarm preceded the supervisor's event).
    pub delays_s: Vec<f64>,
    /// Alarms raised while the action was still truly fine.
    pub false_alarms: u64,
    /// Total time actions ran under monitoring, seconds (the denominator of the false-alarm
    /// rate).
    pub action_seconds: f64,
    /// The end-of-action table row of the same executions, if measured.
    pub row: Option<TableRow>,
}

impl MonitoringRow {
    /// False alarms per action-second, or `None` when no action time was monitored.
    pub fn false_alarms_per_action_second(&self) -> Option<f64> {
        (self.action_seconds > 0.0).then(|| self.false_alarms as f64 / self.action_seconds)
    }

    /// Summary of [`MonitoringRow::delays_s`].
    pub fn delay_stats(&self) -> Option<DelayStats> {
        DelayStats::from_delays(&self.delays_s)
    }
}

/// Summary statistics of detection delays, seconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DelayStats {
    /// Number of delays.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Median (mean of the two middle values for an even count).
    pub median: f64,
    /// 90th percentile (nearest rank).
    pub p90: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

impl DelayStats {
    /// Statistics of `delays`, or `None` if it is empty or holds a non-finite value.
    pub fn from_delays(delays: &[f64]) -> Option<Self> {
        if delays.is_empty() || delays.iter().any(|d| !d.is_finite()) {
            return None;
        }
        let mut v = delays.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        let rank = ((0.9 * n as f64).ceil() as usize).clamp(1, n);
        Some(DelayStats {
            count: n,
            mean: v.iter().sum::<f64>() / n as f64,
            median,
            p90: v[rank - 1],
            min: v[0],
            max: v[n - 1],
        })
    }
}

/// One row of the feature-group ablation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AblationRow {
    /// The feature groups the detectors saw (e.g. `proprioception only`,
    /// `proprioception + object perception`).
    pub features: String,
    /// SeR or VeR.
    pub request: RequestType,
    /// Demonstrations used.
    pub demos: u32,
    /// The counts.
    pub row: TableRow,
}

/// One fine-tuning run of Figure 3: held-out accuracy after each gradient step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvergenceCurve {
    /// The detector (`move`, `pick`, `transport`, `place`).
    pub detector: String,
    /// Demonstrations used to fine-tune.
    pub demos: u32,
    /// The seed of this run.
    pub seed: u64,
    /// Held-out accuracy in [0, 1]; entry `k` is after `k` gradient steps (entry 0 is the
    /// pre-trained model before fine-tuning).
    pub accuracy: Vec<f64>,
}

/// Per-frame traces for the figures; all optional.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Traces {
    /// A segmented demonstration against its true labels.
    pub segmentation: Option<SegmentationTrace>,
    /// Detector probability traces (e.g. one failed and one successful execution).
    pub probability: Vec<ProbabilityTrace>,
    /// Top-down maps written by the simulator.
    pub maps: Vec<MapFigure>,
}

/// A demonstration's predicted action labels per frame beside the truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SegmentationTrace {
    /// Which demonstration (e.g. `demos/episode_000003`).
    pub episode: String,
    /// Label names; `truth` and `predicted` index into this.
    pub labels: Vec<String>,
    /// True label per frame.
    pub truth: Vec<u32>,
    /// Predicted label per frame (same length as `truth`).
    pub predicted: Vec<u32>,
    /// Seconds per frame.
    pub frame_dt: f64,
}

impl SegmentationTrace {
    /// Share of frames whose predicted label equals the truth, or `None` for no frames.
    pub fn frame_accuracy(&self) -> Option<f64> {
        let n = self.truth.len();
        (n > 0).then(|| {
            let ok = self
                .truth
                .iter()
                .zip(&self.predicted)
                .filter(|(a, b)| a == b)
                .count();
            ok as f64 / n as f64
        })
    }

    fn check(&self, field: &str) -> Result<(), EvalError> {
        let bad = |problem: String| {
            Err(EvalError::Invalid {
                field: field.to_string(),
                problem,
            })
        };
        if self.truth.is_empty() {
            return bad("has no frames".into());
        }
        if self.truth.len() != self.predicted.len() {
            return bad(format!(
                "truth has {} frames, predicted {}",
                self.truth.len(),
                self.predicted.len()
            ));
        }
        let n = self.labels.len() as u32;
        if let Some(x) = self.truth.iter().chain(&self.predicted).find(|&&x| x >= n) {
            return bad(format!("label index {x} but only {n} labels"));
        }
        if !(self.frame_dt.is_finite() && self.frame_dt > 0.0) {
            return bad("frame_dt must be finite and > 0".into());
        }
        Ok(())
    }
}

/// A detector's success probability over one execution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbabilityTrace {
    /// Caption (e.g. `SeR execution 17: cube slipped in transport`).
    pub title: String,
    /// True when the execution truly failed somewhere.
    pub failed: bool,
    /// Times at which a detector was evaluated, seconds from the start of the execution.
    pub times: Vec<f64>,
    /// The running action's detector's probability of success at each time, in [0, 1].
    pub probability: Vec<f64>,
    /// The decision threshold (below it, the verdict is "failure").
    pub threshold: f64,
    /// The actions of the execution, in order.
    pub segments: Vec<ActionInterval>,
    /// When the supervisor saw the physical failure, if any.
    pub failure_time: Option<f64>,
}

impl ProbabilityTrace {
    fn check(&self, field: &str) -> Result<(), EvalError> {
        let bad = |problem: String| {
            Err(EvalError::Invalid {
                field: field.to_string(),
                problem,
            })
        };
        if self.times.is_empty() {
            return bad("has no samples".into());
        }
        if self.times.len() != self.probability.len() {
            return bad(format!(
                "{} times but {} probabilities",
                self.times.len(),
                self.probability.len()
            ));
        }
        if self.times.iter().any(|t| !t.is_finite()) {
            return bad("a time is not finite".into());
        }
        if self.times.windows(2).any(|w| w[1] < w[0]) {
            return bad("times are not in increasing order".into());
        }
        if let Some(k) = self
            .probability
            .iter()
            .position(|p| !(p.is_finite() && (0.0..=1.0).contains(p)))
        {
            return bad(format!("probability[{k}] must be in [0, 1]"));
        }
        if !(self.threshold.is_finite() && (0.0..=1.0).contains(&self.threshold)) {
            return bad("threshold must be in [0, 1]".into());
        }
        for (k, s) in self.segments.iter().enumerate() {
            if !(s.start.is_finite() && s.end.is_finite() && s.end >= s.start) {
                return bad(format!("segments[{k}] needs finite start <= end"));
            }
        }
        if self.failure_time.is_some_and(|t| !t.is_finite()) {
            return bad("failure_time is not finite".into());
        }
        Ok(())
    }
}

/// One action inside a [`ProbabilityTrace`], in seconds of simulated time (a plot's x axis;
/// the steps of an action are a `planguard_data::Span`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionInterval {
    /// The action (e.g. `transport`).
    pub action: String,
    /// Start, seconds.
    pub start: f64,
    /// End, seconds.
    pub end: f64,
    /// The supervisor's truth for the action.
    pub truly_succeeded: bool,
    /// The detector's end-of-action verdict (`None` if it was not judged).
    pub judged_success: Option<bool>,
}

/// A top-down map of an execution, drawn by the simulator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapFigure {
    /// Caption (e.g. `typical failure: cube dropped during transport`).
    pub caption: String,
    /// Path to the SVG file; relative paths are relative to the report directory.
    pub path: PathBuf,
}

/// [`planguard_util::write_atomic`] with this crate's error: readers never see a half-written
/// file, and a failed write leaves none behind.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EvalError> {
    planguard_util::write_atomic(path, bytes).map_err(|e| {
        let (action, path, source) = e.into_parts();
        EvalError::Io {
            action,
            path,
            source,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn git_commit_from_ref_file_packed_refs_and_detached_head() {
        let root = std::env::temp_dir().join(format!("planguard-eval-git-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let git = root.join(".git");
        std::fs::create_dir_all(git.join("refs/heads")).unwrap();
        std::fs::create_dir_all(root.join("a/b")).unwrap();
        let h1 = "0123456789abcdef0123456789abcdef01234567";
        let h2 = "89abcdef0123456789abcdef0123456789abcdef";
        std::fs::write(git.join("HEAD"), "ref: refs/heads/main\n").unwrap();
        std::fs::write(git.join("refs/heads/main"), format!("{h1}\n")).unwrap();
        assert_eq!(git_commit_of(&root.join("a/b")).as_deref(), Some(h1));
        std::fs::remove_file(git.join("refs/heads/main")).unwrap();
        std::fs::write(
            git.join("packed-refs"),
            format!("# pack-refs with: peeled\n{h2} refs/heads/main\n"),
        )
        .unwrap();
        assert_eq!(git_commit_of(&root).as_deref(), Some(h2));
        std::fs::write(git.join("HEAD"), format!("{h1}\n")).unwrap();
        assert_eq!(git_commit_of(&root).as_deref(), Some(h1));
        std::fs::write(git.join("HEAD"), "garbage").unwrap();
        assert_eq!(git_commit_of(&root), None);
        std::fs::remove_dir_all(&root).unwrap();
    }

    /// A run in a linked work tree (`git worktree add`) recorded no commit: there `.git` is a
    /// file, and only a `.git` folder was looked for.
    #[test]
    fn regression_a_linked_work_tree_recorded_no_commit() {
        let root =
            std::env::temp_dir().join(format!("planguard-eval-worktree-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let main_git = root.join("main/.git");
        let wt_git = main_git.join("worktrees/wt");
        std::fs::create_dir_all(main_git.join("refs/heads")).unwrap();
        std::fs::create_dir_all(&wt_git).unwrap();
        std::fs::create_dir_all(root.join("wt/sub")).unwrap();
        let h = "0123456789abcdef0123456789abcdef01234567";
        std::fs::write(root.join("wt/.git"), "gitdir: ../main/.git/worktrees/wt\n").unwrap();
        std::fs::write(wt_git.join("commondir"), "../..\n").unwrap();
        std::fs::write(wt_git.join("HEAD"), "ref: refs/heads/split\n").unwrap();
        std::fs::write(main_git.join("refs/heads/split"), format!("{h}\n")).unwrap();
        assert_eq!(git_commit_of(&root.join("wt/sub")).as_deref(), Some(h));
        std::fs::remove_file(main_git.join("refs/heads/split")).unwrap();
        std::fs::write(
            main_git.join("packed-refs"),
            format!("{h} refs/heads/split\n"),
        )
        .unwrap();
        assert_eq!(git_commit_of(&root.join("wt")).as_deref(), Some(h));
        std::fs::write(root.join("wt/.git"), "not a gitdir line").unwrap();
        assert_eq!(git_commit_of(&root.join("wt")), None);
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn record_stage_adds_up() {
        let mut p = Provenance::current(vec!["x".into()], "0.1.0");
        assert!(p.machine_cores >= 1);
        let v = p.record_stage("a", false, || 41 + 1);
        p.record_stage("b", true, || ());
        assert_eq!(v, 42);
        assert_eq!(p.stages.len(), 2);
        assert!(p.stages[1].cached && !p.stages[0].cached);
        let sum: f64 = p.stages.iter().map(|s| s.wall_seconds).sum();
        assert!((p.total_wall_seconds - sum).abs() < 1e-12);
    }

    #[test]
    fn upserts_replace_in_place() {
        let mut r = Results::new("t", Provenance::default());
        let row = |tp| Table1Row {
            approach: "Ours (5)".into(),
            request: RequestType::SeR,
            row: TableRow {
                counts: crate::ConfusionCounts {
                    tp,
                    ..Default::default()
                },
                ..Default::default()
            },
            failed_demos: None,
        };
        r.upsert_table1(row(1));
        r.upsert_table1(Table1Row {
            request: RequestType::VeR,
            ..row(2)
        });
        r.upsert_table1(row(3));
        assert_eq!(r.table1.len(), 2);
        assert_eq!(r.table1[0].row.counts.tp, 3);
        assert_eq!(r.table1[1].request, RequestType::VeR);
        let t2 = |demos, es| Table2Row {
            demos,
            row: TableRow {
                es,
                ..Default::default()
            },
            failed_demos: None,
        };
        r.upsert_table2(t2(5, 1));
        r.upsert_table2(t2(1, 1));
        r.upsert_table2(t2(5, 2));
        assert_eq!(
            r.table2
                .iter()
                .map(|t| (t.demos, t.row.es))
                .collect::<Vec<_>>(),
            vec![(5, 2), (1, 1)]
        );
        let c = |seed, a| ConvergenceCurve {
            detector: "move".into(),
            demos: 5,
            seed,
            accuracy: vec![a],
        };
        r.upsert_curve(c(0, 0.1));
        r.upsert_curve(c(1, 0.2));
        r.upsert_curve(c(0, 0.3));
        assert_eq!(r.figure3.len(), 2);
        assert_eq!(r.figure3[0].accuracy, vec![0.3]);
    }

    #[test]
    fn delay_stats_odd_and_even() {
        let s = DelayStats::from_delays(&[0.3, 0.1, 0.2]).unwrap();
        assert_eq!(s.count, 3);
        assert!((s.mean - 0.2).abs() < 1e-12);
        assert_eq!(s.median, 0.2);
        assert_eq!(s.min, 0.1);
        assert_eq!(s.max, 0.3);
        assert_eq!(s.p90, 0.3);
        let s = DelayStats::from_delays(&[0.4, 0.1, 0.2, 0.3]).unwrap();
        assert!((s.median - 0.25).abs() < 1e-12);
        assert_eq!(DelayStats::from_delays(&[]), None);
        assert_eq!(DelayStats::from_delays(&[f64::NAN]), None);
    }

    #[test]
    fn false_alarm_rate_needs_time() {
        let mut m = MonitoringRow {
            approach: String::new(),
            request: RequestType::SeR,
            period_s: 0.1,
            executions: 10,
            physical_failures: 2,
            detected_failures: 1,
            delays_s: vec![0.2],
            false_alarms: 3,
            action_seconds: 150.0,
            row: None,
        };
        assert!((m.false_alarms_per_action_second().unwrap() - 0.02).abs() < 1e-12);
        m.action_seconds = 0.0;
        assert_eq!(m.false_alarms_per_action_second(), None);
    }

    #[test]
    fn request_type_serialises_as_the_papers_abbreviation() {
        assert_eq!(serde_json::to_string(&RequestType::VeR).unwrap(), "\"VeR\"");
    }

    #[test]
    fn segmentation_frame_accuracy() {
        let s = SegmentationTrace {
            episode: "e".into(),
            labels: vec!["move".into(), "pick".into()],
            truth: vec![0, 0, 1, 1],
            predicted: vec![0, 1, 1, 1],
            frame_dt: 0.1,
        };
        assert_eq!(s.frame_accuracy(), Some(0.75));
        assert!(s.check("s").is_ok());
        let mut bad = s.clone();
        bad.predicted.push(0);
        assert!(bad.check("s").is_err());
        let mut bad = s;
        bad.truth[0] = 2;
        assert!(bad.check("s").is_err());
    }
}
