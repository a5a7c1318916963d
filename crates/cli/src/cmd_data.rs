//! `planguard data`: inspect, validate, import, export and merge episode datasets.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use planguard_data::{
    export_csv, export_lerobot, export_mcap, import_csv, import_mcap, merge, validate, CsvImport,
    Dataset, DatasetSummary, DemoVerdict, EpisodeKind, LeRobotOptions, McapImport, McapMapping,
    DEFAULT_ACTION_LABELS,
};

/// Prints a line to stdout; a closed pipe (`planguard data info x | head`) ends quietly instead
/// of panicking.
macro_rules! emit {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut out = std::io::stdout().lock();
        if let Err(e) = writeln!(out, $($arg)*) {
            if e.kind() != std::io::ErrorKind::BrokenPipe {
                return Err(e.into());
            }
        }
    }};
}

/// Arguments of `planguard data`.
#[derive(Args, Debug)]
#[command(after_help = DATA_EXAMPLES)]
pub struct DataArgs {
    #[command(subcommand)]
    command: DataCommand,
}

const DATA_EXAMPLES: &str = "\
Examples:
  planguard data info runs/dm
  planguard data validate runs/dm
  planguard data import --csv my_robot.csv --features x,y,yaw --label-column action --kind random --out runs/mine
  planguard data export runs/demos --out demos.csv
  planguard data export runs/dm --lerobot runs/dm-lerobot
  planguard data import --mcap run.mcap --mapping my_robot.toml --fps 20 --out runs/mine
  planguard data export runs/dm --mcap dm.mcap
  planguard data merge runs/dm-0 runs/dm-1 --out runs/dm

The format is documented in docs/dataset.md.";

#[derive(Subcommand, Debug)]
enum DataCommand {
    /// Print episodes, steps, per-label step counts, per-action outcomes and kinds.
    #[command(
        after_help = "Examples:\n  planguard data info runs/dm\n  planguard data info runs/dm --json > dm.json"
    )]
    Info(InfoArgs),
    /// Check a dataset thoroughly; exits non-zero and lists every problem if there are any.
    #[command(
        after_help = "Examples:\n  planguard data validate runs/dm\n  planguard data validate runs/demos --json"
    )]
    Validate(ValidateArgs),
    /// Import CSV logs (one row per step, with a header) or ROS 2 logs (MCAP) into a dataset.
    #[command(after_help = "\
Examples:
  # One episode per file, states from three columns, 20 Hz:
  planguard data import --csv run1.csv --csv run2.csv --features x,y,yaw --fps 20 --out runs/mine
  # Labelled random executions with an `episode` column and command columns:
  planguard data import --csv dm.csv --features x,y,yaw --commands v,w --label-column action \\
      --kind random --out runs/dm-mine
  # Demonstrations whose labels are only kept as hidden truth:
  planguard data import --csv demos.csv --features x,y,yaw --label-column action --kind demo \\
      --verdict success --out runs/demos-mine

  # ROS 2 logs: topics resampled at 20 Hz onto the state a mapping file names:
  planguard data import --mcap run1.mcap --mcap run2.mcap --mapping my_robot.toml --fps 20 \\
      --kind random --out runs/mine
  # A planguard export back into a dataset (assets/mcap/planguard.toml maps planguard's state):
  planguard data import --mcap dm.mcap --mapping assets/mcap/planguard.toml --fps 50 \\
      --kind random --robot fetch --out runs/dm-again

Labels may be names from --labels or 0-based indices; empty or -1 means unlabelled.
With --mcap, each file is one episode (or one per message on the mapping's [episode] topic);
each tick takes the last value logged at or before it (zero-order hold); docs/dataset.md,
\"ROS 2 logs (MCAP)\", documents the mapping file.
Appends to --out if it holds a compatible dataset; refuses a different one.")]
    Import(Box<ImportArgs>),
    /// Export a dataset to CSV (one row per step, states and commands by name), or the whole
    /// dataset to the LeRobot v3.0 layout (--lerobot).
    #[command(after_help = "\
Examples:
  planguard data export runs/demos --out demos.csv
  planguard data export runs/dm --episode 3 --out ep3.csv
  planguard data export runs/dm --lerobot runs/dm-lerobot
  planguard data export runs/dm --mcap dm.mcap
  python3 -c 'from lerobot.datasets.lerobot_dataset import LeRobotDataset as D; print(D(\"local/dm\", root=\"runs/dm-lerobot\"))'

--lerobot writes meta/info.json, meta/stats.json, meta/tasks.parquet, meta/episodes/ and
data/chunk-NNN/file-NNN.parquet as LeRobot v3.0 defines them; planguard's labels, stages and
outcomes become planguard.* features and columns (docs/dataset.md, \"LeRobot export\"). The
folder must not exist or be empty; it appears only when complete.
--mcap writes one ROS 2 log (ros2msg schemas, CDR, zstd) that Foxglove opens: the state and
commands as sensor_msgs/JointState by name, odometry, joints and wrench as typed topics where
the state names allow, labels and episode starts as std_msgs/String (docs/dataset.md,
\"ROS 2 logs (MCAP)\").")]
    Export(ExportArgs),
    /// Merge datasets into a new one, re-indexing episodes; with --shards, join the shards of
    /// one collection into the dataset one run would have written.
    #[command(
        after_help = "Examples:\n  planguard data merge runs/dm-a runs/dm-b --out runs/dm\n  planguard data merge --shards runs/dm-0 runs/dm-1 runs/dm-2 runs/dm-3 --out runs/dm\n\nWithout --shards the episodes are renumbered 0, 1, 2, ... in input order and each records where it came from (extra.merged_from). With --shards (the outputs of `collect --shard i/n` of one collection) every episode keeps its global index and is written in index order: the result is byte for byte the dataset an unsharded run writes. Shards of other collections, or sharing an index, are refused; missing indices (a shard not there yet) are reported."
    )]
    Merge(MergeArgs),
    /// Accept data files changed on purpose: record each listed file's checksum as it is now
    /// (reading refuses a file that changed since it was written).
    #[command(after_help = "\
Examples:
  planguard data reseal runs/demos

Only the bytes are accepted: `planguard data validate` still checks every episode's content.
Use it after editing a data file with another tool, never to silence a damaged copy (restore
or re-record that instead).")]
    Reseal(ResealArgs),
}

#[derive(Args, Debug)]
struct ResealArgs {
    /// The dataset folder.
    dir: PathBuf,
}

#[derive(Args, Debug)]
struct InfoArgs {
    /// The dataset folder.
    dir: PathBuf,
    /// Print the summary as JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct ValidateArgs {
    /// The dataset folder.
    dir: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum KindArg {
    Random,
    Demo,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum VerdictArg {
    Success,
    Failure,
}

#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["csv", "mcap"])))]
struct ImportArgs {
    /// CSV file(s) to import; repeat the flag for several files.
    #[arg(long = "csv")]
    csv: Vec<PathBuf>,
    /// MCAP file(s) (ROS 2 logs) to import, one episode each; repeat the flag for several.
    #[arg(long = "mcap", conflicts_with = "csv", requires = "mapping")]
    mcap: Vec<PathBuf>,
    /// With --mcap: the mapping file (TOML) saying which topic and field feeds each state
    /// feature (docs/dataset.md, "ROS 2 logs (MCAP)").
    #[arg(long, requires = "mcap")]
    mapping: Option<PathBuf>,
    /// Columns forming the state vector, in order (comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        required_unless_present = "mcap",
        conflicts_with = "mcap"
    )]
    features: Vec<String>,
    /// Columns forming the command vector, in order (comma-separated).
    #[arg(long, value_delimiter = ',', conflicts_with = "mcap")]
    commands: Vec<String>,
    /// The dataset folder to create or append to.
    #[arg(long)]
    out: PathBuf,
    /// Frames per second of the log (CSV; default 10), or the rate the MCAP topics are
    /// resampled at (required with --mcap).
    #[arg(long)]
    fps: Option<f64>,
    /// Column holding the action label of each row.
    #[arg(long, conflicts_with = "mcap")]
    label_column: Option<String>,
    /// Column separating episodes (default: `episode_index` or `episode` if present, else one
    /// episode per file).
    #[arg(long, conflicts_with = "mcap")]
    episode_column: Option<String>,
    /// Column of timestamps in seconds (default: `timestamp` if present, else frame / fps).
    #[arg(long, conflicts_with = "mcap")]
    timestamp_column: Option<String>,
    /// The action label set (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_ACTION_LABELS.map(String::from))]
    labels: Vec<String>,
    /// Random executions (labels visible) or demonstrations (labels kept as hidden truth).
    #[arg(long, value_enum, default_value_t = KindArg::Demo)]
    kind: KindArg,
    /// Verdict recorded for every imported episode (for demos).
    #[arg(long, value_enum)]
    verdict: Option<VerdictArg>,
    /// Robot name recorded in meta/info.json.
    #[arg(long, default_value = "imported")]
    robot: String,
    /// Task name recorded per episode.
    #[arg(long, default_value = "imported")]
    task: String,
    /// Scenario name recorded per episode.
    #[arg(long, default_value = "imported")]
    scenario: String,
}

#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("target").required(true).args(["out", "lerobot", "mcap"])))]
struct ExportArgs {
    /// The dataset folder.
    dir: PathBuf,
    /// The CSV file to write.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the whole dataset in the LeRobot v3.0 layout into this new folder instead.
    #[arg(long, value_name = "OUT_DIR")]
    lerobot: Option<PathBuf>,
    /// Write the whole dataset as one ROS 2 log (MCAP) that Foxglove opens instead.
    #[arg(long, value_name = "OUT.mcap")]
    mcap: Option<PathBuf>,
    /// Export only this episode (CSV only).
    #[arg(long, conflicts_with_all = ["lerobot", "mcap"])]
    episode: Option<u64>,
    /// With --lerobot: start a new data file before one would pass this size in MB
    /// (`data_files_size_in_mb`; default 100, LeRobot's).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    data_file_mb: Option<u64>,
}

#[derive(Args, Debug)]
struct MergeArgs {
    /// The datasets to merge, in order.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// The new dataset folder (must not exist or be empty).
    #[arg(long)]
    out: PathBuf,
    /// The inputs are shards of one collection: keep each episode's global index.
    #[arg(long)]
    shards: bool,
}

/// Runs `planguard data`.
pub fn run(args: DataArgs) -> anyhow::Result<()> {
    match args.command {
        DataCommand::Info(a) => info(a),
        DataCommand::Validate(a) => run_validate(a),
        DataCommand::Import(a) => import(*a),
        DataCommand::Export(a) => export(a),
        DataCommand::Reseal(a) => {
            let info = planguard_data::DatasetInfo::read(&a.dir)?;
            let w = planguard_data::DatasetWriter::open_or_create(&a.dir, info)?;
            let n = w.reseal()?;
            emit!("{}: {n} checksums changed", a.dir.display());
            Ok(())
        }
        DataCommand::Merge(a) => {
            let rep = if a.shards {
                planguard_data::merge_shards(&a.inputs, &a.out)?
            } else {
                merge(&a.inputs, &a.out)?
            };
            for (p, n) in &rep.per_input {
                emit!("{:>8} episodes from {}", n, p.display());
            }
            emit!(
                "merged {} episodes, {} frames into {}",
                rep.episodes,
                rep.frames,
                rep.out.display()
            );
            if !rep.missing.is_empty() {
                eprintln!(
                    "warning: {} episode indices below the largest are in no shard (first: {}): a shard is missing or unfinished",
                    rep.missing.len(),
                    rep.missing[0]
                );
            }
            Ok(())
        }
    }
}

fn info(a: InfoArgs) -> anyhow::Result<()> {
    let ds = Dataset::open(&a.dir)?;
    let s = ds.summary()?;
    if a.json {
        emit!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        emit!("{}", render_summary(&s).trim_end());
    }
    Ok(())
}

fn render_summary(s: &DatasetSummary) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let join = |m: &std::collections::BTreeMap<String, u64>| {
        m.iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(o, "dataset   {}", s.dir.display());
    let _ = writeln!(
        o,
        "robot     {} at {} fps, state {} values, command {} values",
        s.robot, s.fps, s.state_dim, s.command_dim
    );
    let _ = writeln!(o, "episodes  {} ({})", s.episodes, join(&s.kinds));
    let _ = writeln!(o, "frames    {}", s.frames);
    let _ = writeln!(o, "tasks     {}", join(&s.tasks));
    let _ = writeln!(o, "scenarios {}", join(&s.scenarios));
    if !s.verdicts.is_empty() {
        let _ = writeln!(o, "verdicts  {}", join(&s.verdicts));
    }
    let _ = writeln!(o, "steps per visible label:");
    for l in s
        .action_labels
        .iter()
        .chain(std::iter::once(&"unlabelled".to_string()))
    {
        if let Some(n) = s.label_steps.get(l) {
            let _ = writeln!(o, "  {l:<12} {n}");
        }
    }
    if !s.truth_label_steps.is_empty() {
        let _ = writeln!(o, "steps per true label (truth.action_label):");
        for (l, n) in &s.truth_label_steps {
            let _ = writeln!(o, "  {l:<12} {n}");
        }
    }
    if !s.outcomes.is_empty() {
        let _ = writeln!(o, "action outcomes:");
        let _ = writeln!(
            o,
            "  {:<12} {:>8} {:>8}  failure reasons",
            "action", "success", "failure"
        );
        let order: Vec<&String> = s
            .action_labels
            .iter()
            .filter(|l| s.outcomes.contains_key(*l))
            .collect();
        for l in order {
            let c = &s.outcomes[l];
            let _ = writeln!(
                o,
                "  {l:<12} {:>8} {:>8}  {}",
                c.success,
                c.failure,
                join(&c.reasons)
            );
        }
    }
    o
}

/// One problem as text, naming its file (the JSON output has it as a field; the text output
/// printed only the message, so an unlisted data file went unnamed).
fn problem_line(p: &planguard_data::Problem) -> String {
    let path = p.path.display().to_string();
    if p.message.contains(&path) {
        p.message.clone()
    } else {
        format!("{path}: {}", p.message)
    }
}

fn run_validate(a: ValidateArgs) -> anyhow::Result<()> {
    let r = validate(&a.dir);
    if a.json {
        emit!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        for w in &r.warnings {
            emit!("warning: {}: {}", w.path.display(), w.message);
        }
        for p in &r.problems {
            emit!("problem: {}", problem_line(p));
        }
        emit!(
            "{}: {} episodes, {} frames checked; {} problems, {} warnings",
            a.dir.display(),
            r.episodes_checked,
            r.frames_checked,
            r.problems.len(),
            r.warnings.len()
        );
    }
    if !r.is_valid() {
        anyhow::bail!(
            "{} is not a valid dataset ({} problems)",
            a.dir.display(),
            r.problems.len()
        );
    }
    Ok(())
}

fn export(a: ExportArgs) -> anyhow::Result<()> {
    let ds = Dataset::open(&a.dir)?;
    if let Some(out) = &a.lerobot {
        let opts = LeRobotOptions {
            data_files_size_in_mb: a
                .data_file_mb
                .unwrap_or(LeRobotOptions::default().data_files_size_in_mb),
            ..LeRobotOptions::default()
        };
        let rep = export_lerobot(&ds, out, &opts)
            .with_context(|| format!("exporting {} to LeRobot v3.0", a.dir.display()))?;
        emit!(
            "wrote {} episodes, {} frames, {} tasks in {} data files to {} (LeRobot {})",
            rep.episodes,
            rep.frames,
            rep.tasks,
            rep.data_files.len(),
            rep.out.display(),
            planguard_data::LEROBOT_CODEBASE_VERSION
        );
        if rep.off_grid_frames > 0 {
            eprintln!(
                "warning: {} frames have a timestamp off frame_index / fps by more than {} s; LeRobot's delta_timestamps assume the grid",
                rep.off_grid_frames,
                planguard_data::LEROBOT_TOLERANCE_S
            );
        }
        return Ok(());
    }
    if let Some(out) = &a.mcap {
        if a.data_file_mb.is_some() {
            anyhow::bail!(
                "--data-file-mb sizes the data files of --lerobot; an MCAP export is one file"
            );
        }
        let rep = export_mcap(&ds, out)
            .with_context(|| format!("exporting {} to MCAP", a.dir.display()))?;
        emit!(
            "wrote {} episodes, {} frames as {} messages on {} topics to {} ({})",
            rep.episodes,
            rep.frames,
            rep.messages,
            rep.topics.len(),
            rep.out.display(),
            rep.topics.join(", ")
        );
        return Ok(());
    }
    let Some(out) = &a.out else {
        anyhow::bail!("give --out FILE.csv, --lerobot OUT_DIR or --mcap OUT.mcap");
    };
    if a.data_file_mb.is_some() {
        anyhow::bail!("--data-file-mb sizes the data files of --lerobot; a CSV export is one file");
    }
    let rows = export_csv(&ds, out, a.episode)
        .with_context(|| format!("exporting {} to CSV", a.dir.display()))?;
    emit!("wrote {rows} rows to {}", out.display());
    Ok(())
}

fn import(a: ImportArgs) -> anyhow::Result<()> {
    let kind = match a.kind {
        KindArg::Random => EpisodeKind::Random,
        KindArg::Demo => EpisodeKind::Demo,
    };
    let verdict = a.verdict.map(|v| match v {
        VerdictArg::Success => DemoVerdict::Success,
        VerdictArg::Failure => DemoVerdict::Failure,
    });
    let rep = if a.mcap.is_empty() {
        let opts = CsvImport {
            commands: a.commands,
            label_column: a.label_column,
            episode_column: a.episode_column,
            timestamp_column: a.timestamp_column,
            fps: a.fps.unwrap_or(10.0),
            robot: a.robot,
            task: a.task,
            scenario: a.scenario,
            kind,
            verdict,
            action_labels: a.labels,
            ..CsvImport::new(a.features)
        };
        import_csv(&a.csv, &opts, &a.out)
    } else {
        let Some(fps) = a.fps else {
            anyhow::bail!("--mcap needs --fps HZ, the rate the topics are resampled at");
        };
        let map_path = a.mapping.as_deref().expect("clap requires --mapping");
        // The shipped mapping (assets/mcap/planguard.toml) is built in, like the scenarios.
        let text = planguard_sim::assets::read_to_string(map_path)
            .with_context(|| format!("cannot read the mapping file {}", map_path.display()))?;
        let mapping = McapMapping::parse(&text, map_path)?;
        let opts = McapImport {
            robot: a.robot,
            task: a.task,
            scenario: a.scenario,
            kind,
            verdict,
            action_labels: a.labels,
            ..McapImport::new(fps)
        };
        import_mcap(&a.mcap, &mapping, &opts, &a.out)
    }
    .with_context(|| format!("importing into {}", a.out.display()))?;
    let (first, last) = (rep.episodes.first(), rep.episodes.last());
    emit!(
        "imported {} episodes ({} frames) into {} as episodes {}..={}",
        rep.episodes.len(),
        rep.frames,
        rep.out.display(),
        first.copied().unwrap_or(0),
        last.copied().unwrap_or(0)
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_problem_line_names_its_file_once() {
        let p = planguard_data::Problem {
            path: PathBuf::from("ds/data/chunk-000/stray.parquet"),
            episode: None,
            message: "not listed in meta/episodes.jsonl".into(),
        };
        assert_eq!(
            problem_line(&p),
            "ds/data/chunk-000/stray.parquet: not listed in meta/episodes.jsonl"
        );
        let named = planguard_data::Problem {
            message: "ds/meta/info.json: bad fps".into(),
            path: PathBuf::from("ds/meta/info.json"),
            episode: None,
        };
        assert_eq!(problem_line(&named), "ds/meta/info.json: bad fps");
    }
}
