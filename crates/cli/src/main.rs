//! `planguard`: learn failure-aware plans from a few demonstrations, and check them in simulation.
//!
//! This binary is thin on purpose: argument parsing, progress and error reporting only. Every
//! subcommand lives in its own module and calls into the library crates.

mod cmd_assets;
mod cmd_bench;
mod cmd_collect;
mod cmd_controllers;
mod cmd_data;
mod cmd_dmp;
mod cmd_monitor;
mod cmd_nn;
mod cmd_plan;
mod cmd_replay;
mod cmd_report_fill;
mod cmd_reproduce;
mod cmd_robot;
mod cmd_sim;
mod decode_args;
mod grip_args;
mod model_args;
mod world_args;

use clap::{Parser, Subcommand};

/// Learn a failure-aware plan from a few demonstrations and run it with a check after every action.
#[derive(Parser, Debug)]
#[command(
    name = "planguard",
    version,
    about = "Learn a failure-aware plan from a few demonstrations and run it with a check after every action",
    after_help = EXAMPLES
)]
struct Cli {
    /// More log output (-v info, -vv debug). Logs go to stderr.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

const EXAMPLES: &str = "\
Examples:
  planguard reproduce --out report --quick
  planguard collect --scenario assets/scenarios/ser.toml --task assets/tasks/pick_place.toml --episodes 200 --seed 0 --out data/random
  planguard demo --scenario assets/scenarios/ser.toml --task assets/tasks/pick_place.toml --count 5 --seed 1 --out data/demos
  planguard sim run --scenario assets/scenarios/ser.toml --task assets/tasks/pick_place.toml --episodes 100 --seed 0
  planguard robot check assets/robots/fetch.urdf --joints 0,0,0,0,0,0,0
  planguard sim features
";

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the paper's experiments from nothing and write the report (Tables 1-3, Figure 3).
    Reproduce(cmd_reproduce::ReproduceArgs),
    /// Rebuild a report from a results.json.
    Report(cmd_reproduce::ReportArgs),
    /// Run, inspect and benchmark the simulated world.
    Sim(cmd_sim::SimArgs),
    /// List or export the robot description, scenarios and tasks built into the binary.
    Assets(cmd_assets::AssetsArgs),
    /// Inspect a robot description (URDF): joint table and forward kinematics.
    Robot(cmd_robot::RobotArgs),
    /// Inspect, validate, merge, import and export episode datasets.
    Data(cmd_data::DataArgs),
    /// Fit and roll out Dynamic Movement Primitives from CSV trajectories.
    Dmp(cmd_dmp::DmpArgs),
    /// Train the Action Model or the Detect Model.
    Train(cmd_nn::TrainArgs),
    /// Collect random robot executions (D_M), labelled per step by the supervisor.
    Collect(cmd_collect::CollectArgs),
    /// Record demonstrations with the scripted teleoperator.
    Demo(cmd_collect::DemoArgs),
    /// Drive the robot from the keyboard and save the recording as a demonstration.
    Teleop(cmd_collect::TeleopArgs),
    /// Learn DMP action controllers from demonstrations and run them in the world.
    Controllers(cmd_controllers::ControllersArgs),
    /// Learn a failure-aware plan from random executions and a few demonstrations.
    Learn(Box<cmd_plan::LearnArgs>),
    /// Inspect or compose failure-aware plan bundles.
    Plan(cmd_plan::PlanArgs),
    /// Execute a failure-aware plan in the world, with a check after every action.
    Run(cmd_plan::RunArgs),
    /// Judge a stream of a robot's states with a plan's detectors (JSON lines, CSV or a socket).
    Monitor(cmd_monitor::MonitorArgs),
    /// Segment demonstrations into action fragments with a trained Action Model.
    Segment(cmd_nn::SegmentArgs),
    /// Write an episode or plan execution as a rerun recording (.rrd) to scrub through.
    Replay(cmd_replay::ReplayArgs),
    /// Time the world, the nets, a check, a DMP, collection and a dataset read.
    Bench(cmd_bench::BenchArgs),
}

fn main() {
    restore_sigpipe();
    let cli = Cli::parse();
    init_logging(cli.verbose);
    let result = match cli.command {
        Command::Reproduce(a) => cmd_reproduce::run_reproduce(a),
        Command::Report(a) => cmd_reproduce::run_report(a),
        Command::Sim(a) => cmd_sim::run(a),
        Command::Assets(a) => cmd_assets::run(a),
        Command::Robot(a) => cmd_robot::run(a),
        Command::Data(a) => cmd_data::run(a),
        Command::Dmp(a) => cmd_dmp::run(a),
        Command::Train(a) => cmd_nn::run_train(a),
        Command::Segment(a) => cmd_nn::run_segment(a),
        Command::Collect(a) => cmd_collect::run_collect(a),
        Command::Demo(a) => cmd_collect::run_demo(a),
        Command::Teleop(a) => cmd_collect::run_teleop(a),
        Command::Controllers(a) => cmd_controllers::run(a),
        Command::Learn(a) => cmd_plan::run_learn(*a),
        Command::Plan(a) => cmd_plan::run_plan(a),
        Command::Run(a) => cmd_plan::run_run(a),
        Command::Monitor(a) => cmd_monitor::run(a),
        Command::Replay(a) => cmd_replay::run(a),
        Command::Bench(a) => cmd_bench::run(a),
    };
    if let Err(err) = result {
        eprintln!("error: {}", error_chain(&err));
        std::process::exit(1);
    }
}

/// The error and its causes, joined by `: `, leaving out a cause whose text the message before
/// it already holds (the library errors print their cause themselves: `plan.json: No such file
/// or directory` was followed by the same cause again).
pub(crate) fn error_chain(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Rust ignores SIGPIPE, so `planguard data info DIR | head` would end in a "broken pipe" panic;
/// restoring the default makes such a pipeline end quietly, as other Unix tools do.
fn restore_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any thread exists; SIG_DFL is a valid handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn init_logging(verbose: u8) {
    let level = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("PLANGUARD_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    fn help_of(path: &[&str]) -> String {
        let mut cmd = Cli::command();
        let mut c = &mut cmd;
        for name in path {
            c = c.find_subcommand_mut(name).expect("subcommand exists");
        }
        c.render_help().to_string()
    }

    #[test]
    fn a_validation_share_outside_0_1_is_refused_before_any_work() {
        for cmd in ["action-model", "detect-model"] {
            for bad in ["1.5", "1", "-0.1", "x"] {
                let args = ["planguard", "train", cmd, "--data", "d", "--out", "o"];
                let flag = format!("--val-fraction={bad}");
                let e = Cli::try_parse_from(args.iter().copied().chain([flag.as_str()]))
                    .err()
                    .unwrap_or_else(|| panic!("{cmd} --val-fraction {bad} was accepted"));
                assert!(e.to_string().contains("--val-fraction"), "{e}");
            }
            let args = ["planguard", "train", cmd, "--data", "d", "--out", "o"];
            Cli::try_parse_from(args.iter().copied().chain(["--val-fraction", "0.25"]))
                .expect("0.25 is a share");
        }
    }

    #[test]
    fn the_command_line_is_consistent() {
        // Also checks that every `mut_arg` names an argument that exists.
        Cli::command().debug_assert();
    }

    #[test]
    fn shared_world_flags_keep_each_commands_wording_and_order() {
        let teleop = help_of(&["teleop"]);
        assert!(
            teleop.contains("Task file (its actions are the ones you mark with n)"),
            "{teleop}"
        );
        let fit = help_of(&["controllers", "fit"]);
        let (task, scenario) = (
            fit.find("--task <").unwrap(),
            fit.find("--scenario <").unwrap(),
        );
        assert!(task < scenario, "{fit}");
        for path in [
            &["sim", "run"][..],
            &["collect"],
            &["demo"],
            &["controllers", "run"],
        ] {
            let h = help_of(path);
            let pos: Vec<usize> = ["--scenario <", "--task <", "--robot <"]
                .iter()
                .map(|f| h.find(f).unwrap())
                .collect();
            assert!(pos[0] < pos[1] && pos[1] < pos[2], "{path:?}: {h}");
            assert!(h.contains("[default: assets/scenarios/ser.toml]"), "{h}");
        }
    }
}
