//! `planguard learn`, `planguard plan show|compose` and `planguard run`: the failure-aware plan
//! (paper, Figure 1 and section 4.2). Thin wrappers over `planguard_plan::{learn, bundle,
//! executor}`.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use planguard_eval::{ConfusionCounts, DelayStats};
use planguard_learn::{
    learn, ActionModelSettings, ControllerChoice, DetectModelSettings, FineTuneSettings,
    LearnConfig, LearnEvent, MonitorSettings,
};
use planguard_plan::FailureAwarePlan;
use planguard_plan::{execute, AlwaysSuccess, ExecutionReport, Monitor, Recovery};
use planguard_sim::{ActionKind, Scenario, Task};

use crate::world_args::{RobotArg, DEFAULT_SCENARIO, DEFAULT_TASK};

/// Arguments of `planguard learn`.
#[derive(Args, Debug)]
#[command(after_help = "\
Examples:
  planguard learn --random runs/dm --demos runs/demos --task assets/tasks/pick_place.toml --out runs/plan4
  planguard learn --random runs/dm --demos runs/demos --task assets/tasks/pick_place.toml --out runs/plan4 \\
      --demos-used 5 --action-model models/action --detect-model models/detect --seed 1
  # Beyond the paper: detectors blind to where the tables are, D_M failures weighted, thresholds
  # calibrated on other D_M fragments (docs/plan.md, \"Detector accuracy\"):
  planguard learn --random runs/dm --demos runs/demos --out runs/plan4g --demos-used 5 \\
      --detector-view no-pose --dm-fragments 50 --failed-share 0.5 --calibrate 50
  # Beyond the paper: detectors that also see the action's goal against localisation:
  planguard learn --random runs/dm --demos runs/demos --out runs/plan4goal --demos-used 5 --goal-features
  # Segment the demos with Viterbi over the window votes (fewer spurious segments; docs/models.md):
  planguard learn --random runs/dm --demos runs/demos --out runs/plan4v --decode viterbi --switch-penalty 32
  # Small and fast (a smoke test):
  planguard learn --random runs/dm --demos runs/demos --task assets/tasks/pick_place.toml --out /tmp/p \\
      --epochs 3 --hidden 16 --iterations 20 --d-model 16 --fine-tune-steps 5

Stages: action-model (train on --random, or load --action-model), segment (the demos into D_N,
scored against truth.action_label when present), controllers (DMPs from the segmented
successful demos, or --scripted-controllers), detect-model (MAML on --random, or load
--detect-model), detectors (one per action kind, fine-tuned on D_N), bundle. Every stage is cached
in OUT.cache/ with the settings it was made from: a rerun reuses finished stages and resumes an
interrupted training.")]
pub struct LearnArgs {
    /// Random executions (D_M), labelled per step.
    #[arg(long)]
    random: PathBuf,
    /// Demonstrations.
    #[arg(long)]
    demos: PathBuf,
    /// Task file of the plan.
    #[arg(long, default_value = DEFAULT_TASK)]
    task: PathBuf,
    /// Output plan bundle folder.
    #[arg(long)]
    out: PathBuf,
    /// Use this trained Action Model (from `planguard train action-model`).
    #[arg(long)]
    action_model: Option<PathBuf>,
    /// Use this meta-trained Detect Model (from `planguard train detect-model`).
    #[arg(long)]
    detect_model: Option<PathBuf>,
    /// Cache folder of the stages (default: OUT.cache).
    #[arg(long)]
    cache: Option<PathBuf>,
    /// Learn from the first N successful demos and the failed attempts recorded on the way to
    /// them (default: all); the demos after them, if any, score the fine-tuning.
    #[arg(long)]
    demos_used: Option<usize>,
    /// Drop the failed demos from the ones learned from (an ablation: the detectors then never
    /// see a failed end).
    #[arg(long)]
    successful_demos_only: bool,
    /// Keep each detector's last fine-tuning step instead of the step with the best
    /// balanced accuracy on the held-out demos (the demos after --demos-used).
    #[arg(long)]
    last_step: bool,
    /// Bound each detector's false alarms: its threshold becomes the split-conformal quantile
    /// of its success probabilities on the held-out demos' successful end windows, so that at
    /// most ALPHA of them alarm (e.g. 0.05; needs at least 1/ALPHA - 1 such windows, from the
    /// demos after --demos-used). Overrides --threshold where it can be applied. The online
    /// monitors get the same rule from their held-out healthy windows.
    #[arg(long, value_parser = parse_alpha)]
    alpha: Option<f64>,
    /// Seed of every stage.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    decode: crate::decode_args::DecodeArgs,
    /// Worker threads (0 = all cores): the demos' segmentation, the meta-batch's tasks and the
    /// per-action fine-tunings run in parallel. The plan does not depend on it.
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    #[command(flatten)]
    robot: RobotArg,
    /// Use the scripted skills instead of learned DMP controllers (recorded in plan.json).
    #[arg(long)]
    scripted_controllers: bool,
    #[command(flatten)]
    grip: crate::grip_args::GripArgs,
    /// Action Model: maximum epochs.
    #[arg(long, default_value_t = 30)]
    epochs: usize,
    /// Action Model: LSTM hidden size.
    #[arg(long, default_value_t = 64)]
    hidden: usize,
    /// Detect Model: MAML outer steps.
    #[arg(long, default_value_t = 2000)]
    iterations: usize,
    /// Detect Model: steps per window.
    #[arg(long, default_value_t = 40)]
    window: usize,
    /// Detect Model: first-order MAML.
    #[arg(long)]
    first_order: bool,
    #[command(flatten)]
    model: crate::model_args::DetectModelArgs,
    /// Detectors: fine-tuning gradient steps.
    #[arg(long, default_value_t = 15)]
    fine_tune_steps: usize,
    /// Detectors: decision threshold on the success probability.
    #[arg(long, default_value_t = 0.5)]
    threshold: f64,
    /// Detectors: extra random crops per stage of the demos.
    #[arg(long, default_value_t = 4)]
    crops: usize,
    /// Detectors, beyond the paper: also fine-tune on up to N successful and N failed fragments
    /// of each kind from the random executions (0 = the paper: demos only).
    #[arg(long, default_value_t = 0)]
    dm_fragments: usize,
    /// Detectors, beyond the paper: what they see of the state. `raw` = the paper; `relative` =
    /// localisation and odometry poses relative to the window's last row (so where the tables
    /// stand does not matter); `no-pose` = those poses not seen at all. Also used by the MAML
    /// pre-training this command runs.
    #[arg(long, default_value = "raw")]
    detector_view: planguard_learn::DetectorView,
    /// Detectors, beyond the paper: also read the action's goal in the robot's frame after the
    /// state (goal_dx, goal_dy, goal_dyaw: the map's work pose of the action against
    /// localisation, at every step), so a move or transport that stopped short of its table is
    /// visible. Also used by the MAML pre-training and the online monitors. Needs datasets with
    /// a recorded map (scenario_draw), as collect and demo write.
    #[arg(long)]
    goal_features: bool,
    /// Detectors: share of the negatives' loss given to the end stages of failed fragments of
    /// the detector's action, e.g. the failed demo attempts' (0 = plain class balance: a few
    /// failed ends among thousands of other negatives barely count, and the detectors miss the
    /// failures they exist for; docs/plan.md).
    #[arg(long, default_value_t = 0.5)]
    failed_share: f64,
    /// Detectors, beyond the paper: calibrate each threshold on up to N successful and N failed
    /// end windows of its kind from the random executions, not used in fine-tuning (0 = keep
    /// --threshold).
    #[arg(long, default_value_t = 0)]
    calibrate: usize,
    /// Detectors, beyond the paper: augmented copies of every fine-tuning window (arm, torso
    /// and finger offsets, force scale: the scene variety of VeR).
    #[arg(long, default_value_t = 0)]
    augment: usize,
    /// Detectors: fine-tuning SGD rate (default: the Detect Model's MAML inner rate).
    #[arg(long)]
    fine_tune_lr: Option<f64>,
    /// Do not train online monitors (beyond the paper).
    #[arg(long)]
    no_monitors: bool,
    /// Online monitors: seconds of states per window.
    #[arg(long, default_value_t = 1.0)]
    monitor_window: f64,
}

/// Arguments of `planguard plan`.
#[derive(Args, Debug)]
#[command(after_help = "\
Examples:
  planguard plan show runs/plan4
  planguard plan show runs/plan4 --json
  planguard plan thresholds runs/plan4 pick=0.7
  planguard plan compose --plan runs/plan4 --task assets/tasks/two_cubes.toml --out runs/plan8")]
pub struct PlanArgs {
    #[command(subcommand)]
    command: PlanCommand,
}

#[derive(Subcommand, Debug)]
enum PlanCommand {
    /// Print a plan bundle readably (after checking it).
    #[command(after_help = "\
Examples:
  planguard plan show runs/plan4
  planguard plan show runs/plan4 --json   # plan.json as loaded")]
    Show {
        /// Plan bundle folder.
        plan: PathBuf,
        /// Print plan.json instead.
        #[arg(long)]
        json: bool,
    },
    /// Print the detectors' decision thresholds, or set some (the bundle is checked, then
    /// rewritten with a new checksum).
    #[command(after_help = "\
Examples:
  planguard plan thresholds runs/plan4                        # print them
  planguard plan thresholds runs/plan4 pick=0.7 transport=0.6 # set two

A detector judges an action failed when its success probability is below the threshold. A
higher threshold catches more failures and raises more false alarms. plan.json is covered by
its own checksum, so an edit by hand is refused on load: change thresholds here.")]
    Thresholds {
        /// Plan bundle folder.
        plan: PathBuf,
        /// KIND=VALUE pairs (a probability in [0, 1] per action kind).
        #[arg(value_name = "KIND=VALUE", value_parser = parse_threshold)]
        set: Vec<(ActionKind, f64)>,
    },
    /// Assemble a plan for a longer task from a plan's per-kind controllers and detectors
    /// (paper 4.5), without retraining.
    #[command(after_help = "\
Examples:
  planguard plan compose --plan runs/plan4 --task assets/tasks/two_cubes.toml --out runs/plan8

Detector_move serves move_1 and move_2, and so on; a task with an action kind the plan has no
detector or controller for is refused.")]
    Compose {
        /// The source plan.
        #[arg(long)]
        plan: PathBuf,
        /// The longer task.
        #[arg(long)]
        task: PathBuf,
        /// Scenario to check the task's object names against.
        #[arg(long, default_value = DEFAULT_SCENARIO)]
        scenario: PathBuf,
        /// Output bundle.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Arguments of `planguard run`.
#[derive(Args, Debug)]
#[command(after_help = "\
Examples:
  planguard run --plan runs/plan4 --scenario assets/scenarios/ser.toml --runs 50 --seed 0
  planguard run --plan runs/plan4 --scenario assets/scenarios/ver.toml --runs 50 --seed 0 --json > ver.json
  planguard run --plan runs/plan4 --scenario assets/scenarios/ser.toml --recover retry:2
  planguard run --plan runs/plan4 --scenario assets/scenarios/ser.toml --recover retry:3 --recovery-time-limit 120
  planguard run --plan runs/plan4 --scenario assets/scenarios/ser.toml --monitor online:0.1
  planguard run --plan runs/plan8 --scenario assets/scenarios/ser.toml --task assets/tasks/two_cubes.toml

After every action its kind's Detector judges the end-stage window of the action's sensor
states; on \"failure\" the execution stops. The supervisor's truth is recorded beside each
verdict (never used to decide). Counts use the paper's meanings: TP = success judged success,
TN = failure correctly detected, FP = false alarm, FN = missed failure; accuracy = (TP+TN)/cnt;
#ES = executions with every action succeeded and judged so; #EF = executions stopped by a TN.
--recover retry:N re-attempts a failed action up to N times: a move starts again from where
the robot is (docking when it stands near its goal); a pick again, aimed at the cube where the
head camera saw it come to rest; after a failed transport or place the robot finds the cube with
its sensors (still in the hand: the action runs again; at rest on a table or on the floor, seen
by the head camera: fetched with the plan's own move and pick, from the floor with the torso
lowered, then the action again; seen but not at rest: it turns towards where it was last seen,
or drives back to 1.2 m of it, and looks once). Each re-attempted pick or fetch squeezes twice
as hard as the grasp before (up to the fingers' 60 N). A
cube not perceived or out of reach stops the execution with the reason; a plan without object
perception still finds it (the head camera is read outside the plan's state). Reports task
completion with and without recovery (docs/plan.md). --monitor online[:S]
also judges the last seconds of states every S seconds (default 0.1) during each action
(--confirm N consecutive failing checks raise an alarm, default 3), with
the plan's online monitors (trained by `planguard learn` on healthy vs physically failed
running actions; window length from the plan), or with the end-stage detectors if the plan has
no monitors (these also flag an action that is merely unfinished).")]
pub struct RunArgs {
    /// Plan bundle folder.
    #[arg(long)]
    plan: PathBuf,
    /// Scenario file (SeR or VeR).
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    scenario: PathBuf,
    /// Task to execute (default: the plan's own).
    #[arg(long)]
    task: Option<PathBuf>,
    /// Number of executions.
    #[arg(long, default_value_t = 50)]
    runs: usize,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the reports (with every trace) as JSON.
    #[arg(long)]
    json: bool,
    /// Recovery: none or retry:N.
    #[arg(long, default_value = "none")]
    recover: String,
    /// Recovery: stop an execution whose failure is detected this many seconds after its
    /// first detected failure, rather than trying again (default: no bound).
    #[arg(long, value_name = "SECONDS")]
    recovery_time_limit: Option<f64>,
    /// Monitoring: end, online or online:SECONDS.
    #[arg(long, default_value = "end")]
    monitor: String,
    /// Online monitoring: consecutive failing checks that raise an alarm.
    #[arg(long, default_value_t = 3)]
    confirm: u32,
    /// Online monitoring: only these action kinds (comma-separated; default: all monitored).
    #[arg(long, value_delimiter = ',')]
    online_kinds: Vec<String>,
    /// Checker: the plan's detectors, or always-success (debugging: no failure detection).
    #[arg(long, default_value = "detectors")]
    checker: String,
    #[command(flatten)]
    robot: RobotArg,
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {elapsed_precise} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

/// Runs `planguard learn`.
pub fn run_learn(a: LearnArgs) -> anyhow::Result<()> {
    planguard_nn::runtime::set_single_threaded();
    planguard_nn::runtime::tune_allocator();
    let task = Task::load(&a.task)?;
    let robot = a.robot.load()?;
    let mut cfg = LearnConfig::new(&a.random, &a.demos, task, &a.out, robot);
    cfg.cache = a.cache;
    cfg.action_model = a.action_model;
    cfg.detect_model = a.detect_model;
    cfg.demos_used = a.demos_used;
    cfg.successful_demos_only = a.successful_demos_only;
    cfg.seed = a.seed;
    cfg.segment_decoding = a.decode.decoding()?;
    cfg.action = ActionModelSettings {
        epochs: a.epochs,
        hidden: a.hidden,
        ..Default::default()
    };
    cfg.detect = DetectModelSettings {
        iterations: a.iterations,
        d_model: a.model.d_model,
        window: a.window,
        first_order: a.first_order,
        heads: a.model.heads,
        layers: a.model.layers,
        ff: a.model.ff,
        failed_ends: a.model.failed_ends.into(),
        ..Default::default()
    };
    cfg.fine_tune = FineTuneSettings {
        steps: a.fine_tune_steps,
        threshold: a.threshold,
        crops: a.crops,
        dm_fragments: a.dm_fragments,
        view: a.detector_view,
        failed_share: a.failed_share,
        calibrate: a.calibrate,
        augment: a.augment,
        lr: a.fine_tune_lr,
        keep_best: !a.last_step,
        alpha: a.alpha,
        goal_features: a.goal_features,
    };
    if a.scripted_controllers {
        cfg.controllers = ControllerChoice::Scripted;
    } else {
        cfg.controllers = ControllerChoice::Learned(Box::new(a.grip.config()));
    }
    cfg.monitors = MonitorSettings {
        enabled: !a.no_monitors,
        window_s: a.monitor_window,
        ..Default::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(planguard_nn::runtime::worker_threads(a.jobs))
        .build()
        .context("cannot start the worker pool")?;
    let mut pb: Option<ProgressBar> = None;
    let report = pool
        .install(|| {
            learn(&cfg, &mut |e| match e {
                LearnEvent::Stage { name, cached } => {
                    if let Some(p) = pb.take() {
                        p.finish_and_clear();
                    }
                    if *cached {
                        eprintln!("{name:>12}: reusing the cached/given result");
                    }
                }
                LearnEvent::Stale { stage, reason } => {
                    if let Some(p) = pb.take() {
                        p.finish_and_clear();
                    }
                    eprintln!("{stage:>12}: {reason}");
                }
                LearnEvent::Progress {
                    stage,
                    pos,
                    len,
                    message,
                } => {
                    let p = pb.get_or_insert_with(|| bar(*len, stage));
                    p.set_length(*len);
                    p.set_position(*pos);
                    p.set_message(message.clone());
                }
                LearnEvent::Done {
                    stage,
                    seconds,
                    summary,
                } => {
                    if let Some(p) = pb.take() {
                        p.finish_and_clear();
                    }
                    eprintln!("{stage:>12}: {summary} ({seconds:.1} s)");
                }
            })
        })
        .with_context(|| format!("learning the plan {}", a.out.display()))?;
    println!(
        "wrote {} ({} actions; detectors: {})",
        a.out.display(),
        report.plan.manifest().actions.len(),
        report
            .plan
            .detectors()
            .detectors()
            .keys()
            .map(|k| k.label())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

/// Runs `planguard plan`.
pub fn run_plan(a: PlanArgs) -> anyhow::Result<()> {
    match a.command {
        PlanCommand::Show { plan, json } => {
            let p = FailureAwarePlan::load(&plan)?;
            if json {
                println!("{}", serde_json::to_string_pretty(p.manifest())?);
            } else {
                print!("{}", p.describe());
            }
            Ok(())
        }
        PlanCommand::Thresholds { plan, set } => {
            let mut p = FailureAwarePlan::load(&plan)?;
            for &(kind, t) in &set {
                p.set_threshold(kind, t)?;
            }
            if !set.is_empty() {
                p.save(&plan)?;
            }
            for (kind, t) in &p.manifest().thresholds {
                println!("{kind} {t}");
            }
            Ok(())
        }
        PlanCommand::Compose {
            plan,
            task,
            scenario,
            out,
        } => {
            let p = FailureAwarePlan::load(&plan)?;
            let s = Scenario::load(&scenario)?;
            let t = Task::load_for(&task, &s)?;
            let p8 = p
                .compose(&t, &plan.display().to_string())
                .with_context(|| format!("composing {} for {}", plan.display(), task.display()))?;
            p8.save(&out)?;
            println!(
                "wrote {} ({} actions from the per-kind controllers and detectors of {})",
                out.display(),
                p8.manifest().actions.len(),
                plan.display()
            );
            Ok(())
        }
    }
}

fn pct(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{:.1}%", 100.0 * v))
}

fn counts_line(c: &ConfusionCounts) -> String {
    format!(
        "cnt {:>4}  TP {:>4}  TN {:>3}  FP {:>3}  FN {:>3}  accuracy {}",
        c.cnt(),
        c.tp,
        c.tn,
        c.fp,
        c.fn_,
        pct(c.accuracy())
    )
}

fn print_report(label: &str, r: &ExecutionReport) {
    let c = &r.row.counts;
    let ci = c.accuracy_interval().map_or("-".into(), |(lo, hi)| {
        format!("[{:.1}%, {:.1}%]", 100.0 * lo, 100.0 * hi)
    });
    println!("{label}");
    println!("  | cnt | #TP | #TN | #FP | #FN | accuracy (95% Wilson) | #ES | #EF |");
    println!(
        "  | {} | {} | {} | {} | {} | {} {} | {} | {} |",
        c.cnt(),
        c.tp,
        c.tn,
        c.fp,
        c.fn_,
        pct(c.accuracy()),
        ci,
        r.row.es,
        r.row.ef
    );
    println!(
        "  failure detection: precision {} (TN / (TN+FP)), recall {} (TN / (TN+FN))",
        pct(c.failure_precision()),
        pct(c.failure_recall())
    );
    println!(
        "  task truly completed: {}/{}",
        r.task_completed, r.row.executions
    );
    println!("  per detector:");
    for (d, c) in &r.per_detector {
        println!("    {d:<24} {}", counts_line(c));
    }
    if !r.errors.is_empty() {
        println!("  errors (detector, truth reason): ");
        for e in &r.errors {
            println!(
                "    {:<10} {:<16} FP {:>3}  FN {:>3}",
                e.detector,
                e.reason.as_deref().unwrap_or("(succeeded)"),
                e.fp,
                e.fn_
            );
        }
    }
    if let Some(m) = &r.monitoring {
        println!(
            "  online monitoring (every {} s, last {} s): physical failures {}, alarmed {}, false alarms {} over {:.1} action-s ({} per action-s)",
            m.period_s,
            m.window_s,
            m.physical_failures,
            m.detected_failures,
            m.false_alarms,
            m.action_seconds,
            m.false_alarms_per_action_second()
                .map_or("-".into(), |x| format!("{x:.4}"))
        );
        if let Some(d) = DelayStats::from_delays(&m.delays_s) {
            println!(
                "    delay physical failure -> alarm: mean {:.2} s, median {:.2} s, p90 {:.2} s (n = {})",
                d.mean, d.median, d.p90, d.count
            );
        }
    }
}

/// `--online-kinds`: `None` when empty (every kind), else each name as a kind.
pub(crate) fn parse_kinds(names: &[String]) -> anyhow::Result<Option<Vec<ActionKind>>> {
    if names.is_empty() {
        return Ok(None);
    }
    names
        .iter()
        .map(|n| {
            ActionKind::from_label(n).with_context(|| {
                format!("unknown action kind `{n}` (known: move, pick, transport, place)")
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()
        .map(Some)
}

/// Runs `planguard run`.
pub fn run_run(a: RunArgs) -> anyhow::Result<()> {
    let plan = FailureAwarePlan::load(&a.plan)?;
    if matches!(plan.controllers(), planguard_plan::Controllers::Scripted(_)) {
        // Easy to miss: `reproduce` learns only detectors for its other plans (every row runs
        // plans/ours-N's controllers), so running one of those alone runs scripted skills.
        eprintln!(
            "note: {}'s controllers are the simulator's scripted skills, not learned DMPs (a plan \
             learned with --scripted-controllers, or one of reproduce's detector-only plans: \
             reproduce runs every row with plans/ours-N's controllers)",
            a.plan.display()
        );
    }
    let scenario = Scenario::load(&a.scenario)?;
    let task = match &a.task {
        Some(t) => Task::load_for(t, &scenario)?,
        None => plan.task().clone(),
    };
    let robot = a.robot.load()?;
    let recover: Recovery = a.recover.parse()?;
    let monitor: Monitor = a.monitor.parse()?;
    let online_kinds = parse_kinds(&a.online_kinds)?;
    // The plan's executor sets the world as its detectors read it.
    let mut base = plan
        .executor()
        .runs(a.runs)
        .seed(a.seed)
        .monitor(monitor)
        .online_confirm(a.confirm)
        .options()
        .clone();
    base.online_kinds = online_kinds;
    let mut arms = vec![("without recovery", base.clone())];
    if recover != Recovery::None {
        let mut with = base.recover(recover.clone());
        with.recovery_time_limit = a.recovery_time_limit;
        arms.push(("with recovery", with));
    } else if a.recovery_time_limit.is_some() {
        anyhow::bail!("--recovery-time-limit needs --recover retry:N");
    }
    let mut reports = Vec::new();
    for (name, opts) in &arms {
        let pb = bar(a.runs as u64, "executions");
        let tick = || pb.inc(1);
        let r = match a.checker.as_str() {
            "detectors" => plan.execute_task(&robot, &scenario, &task, opts, &tick)?,
            "always-success" => execute(
                &robot,
                &scenario,
                &task,
                plan.controllers(),
                &AlwaysSuccess {
                    window_len: plan.manifest().window_len,
                },
                opts,
                &tick,
            )?,
            other => {
                anyhow::bail!("unknown --checker `{other}` (known: detectors, always-success)")
            }
        };
        pb.finish_and_clear();
        reports.push((*name, r));
    }
    if a.json {
        let v: Vec<serde_json::Value> = reports
            .iter()
            .map(|(n, r)| serde_json::json!({"arm": n, "report": r}))
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "plan {} | task {} | scenario {} | {} executions, seed {} | checker {} | monitor {}",
        a.plan.display(),
        task.name,
        scenario.name,
        a.runs,
        a.seed,
        a.checker,
        a.monitor
    );
    for (n, r) in &reports {
        let label = if reports.len() > 1 {
            format!("{n} ({})", r.options.recover)
        } else {
            String::new()
        };
        print_report(&label, r);
    }
    if reports.len() == 2 {
        let (a0, a1) = (&reports[0].1, &reports[1].1);
        println!(
            "task completion: {}/{} without recovery, {}/{} with {} ({} attempts, {} truly succeeded)",
            a0.task_completed,
            a0.row.executions,
            a1.task_completed,
            a1.row.executions,
            a1.options.recover,
            a1.recovery_attempts,
            a1.successful_recoveries
        );
        // What recovery decided, over all executions (docs/plan.md).
        let mut tally: std::collections::BTreeMap<String, usize> = Default::default();
        for n in a1.recovery.iter().flatten() {
            let name = serde_json::to_value(n.decision)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_else(|| format!("{:?}", n.decision));
            *tally.entry(name).or_default() += 1;
        }
        if !tally.is_empty() {
            let parts: Vec<String> = tally.iter().map(|(k, v)| format!("{k} {v}")).collect();
            println!("recovery decisions: {}", parts.join(", "));
        }
    }
    Ok(())
}

/// An alpha of `--alpha`: a number in (0, 1).
/// A held-out share for `--val-fraction`: in [0, 1), so something is left to train on.
pub(crate) fn parse_val_fraction(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.0..1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is not a share in [0, 1)"))
    }
}

/// `KIND=VALUE`: an action kind and a probability in [0, 1].
fn parse_threshold(s: &str) -> Result<(ActionKind, f64), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not KIND=VALUE (e.g. pick=0.7)"))?;
    let kind = ActionKind::from_label(k.trim()).ok_or_else(|| {
        let kinds: Vec<&str> = ActionKind::ALL.iter().map(|a| a.label()).collect();
        format!("`{k}` is not an action kind ({})", kinds.join(", "))
    })?;
    let t: f64 = v
        .trim()
        .parse()
        .map_err(|_| format!("`{v}` is not a number"))?;
    if !(0.0..=1.0).contains(&t) {
        return Err(format!("{t} is not a probability in [0, 1]"));
    }
    Ok((kind, t))
}

pub(crate) fn parse_alpha(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if v > 0.0 && v < 1.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not in (0, 1)"))
    }
}
