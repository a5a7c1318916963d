//! `planguard train` and `planguard segment`: the learning side of the paper (sections 3.2, 3.4).
//!
//! Thin wrapper over `planguard-nn`: episodes are read with `planguard-data`, turned into plain
//! sequences (the `observation.state` columns, optionally followed by the `action` columns) and
//! handed to the library; models are written atomically by the library after every improvement
//! or validation, so an interrupted run can be resumed with `--resume`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use planguard_data::{Dataset, Episode};
use planguard_learn as learn;
use planguard_nn as nn;

/// Arguments of `planguard train`.
#[derive(Args, Debug)]
#[command(after_help = TRAIN_EXAMPLES)]
pub struct TrainArgs {
    #[command(subcommand)]
    command: TrainCommand,
}

const TRAIN_EXAMPLES: &str = "\
Examples:
  planguard train action-model --data data/random --out models/action
  planguard train detect-model --data data/random --out models/detect --iterations 2000
  planguard train detector --model models/detect --data data/demos --action-model models/action --out models/detectors

Inputs are planguard datasets (see docs/dataset.md); the networks see the observation.state
columns (add --with-commands for the action columns too). Set RAYON_NUM_THREADS to change the
matmul thread count (default here: 1, the fastest for these small networks on 2 cores).";

#[derive(Subcommand, Debug)]
enum TrainCommand {
    /// Train the Action Model (BiLSTM over sliding windows) on labelled episodes (D_M).
    #[command(after_help = "\
Examples:
  planguard train action-model --data data/random --out models/action
  planguard train action-model --data data/random --out models/action --epochs 50 --window 30 --stride 5 --hidden 64
  planguard train action-model --data data/random --out models/action --resume

Episodes are split into training and validation (--val-fraction, seeded); after each epoch the
validation frame accuracy (after the per-step vote) is measured, the best model is saved to
--out, and training stops after --patience epochs without improvement. The log is written to
OUT/train_log.json.")]
    ActionModel(ActionArgs),
    /// Meta-train the Detect Model (transformer) with MAML on the C x 3 stage categories of D_M.
    #[command(after_help = "\
Examples:
  planguard train detect-model --data data/random --out models/detect
  planguard train detect-model --data data/random --out models/detect --iterations 4000 --inner-steps 3 --inner-lr 0.05
  planguard train detect-model --data data/random --out models/detect --first-order
  planguard train detect-model --data data/random --out models/detect --iterations 6000 --resume

Each task draws two stage categories at random and labels them 0/1 (--shots support and
--queries query windows per class). The meta-gradient is second order unless --first-order.
Every --val-every steps the query accuracy after 0..K adaptation steps on fixed tasks from the
held-out episodes is logged and the model is checkpointed to --out; --resume continues from it
(checkpoints hold Adam's state and tasks are seeded per step, so a resumed run gives the same
weights as an uninterrupted one). The log is written to OUT/meta_log.json.")]
    DetectModel(DetectArgs),
    /// Fine-tune the meta-learned Detect Model into one Detector per action from demos (D_N).
    #[command(after_help = "\
Examples:
  planguard train detector --model models/detect --data data/demos --action-model models/action --out models/detectors
  planguard train detector --model models/detect --data data/demos --heldout data/demos_test --action-model models/action --out models/detectors --steps 20 --json

Demos are segmented with --action-model (or, without it, their visible action_label column must
be filled). For action a, positives are end-stage windows of a from successful demos; negatives
are its start and middle stages, all stages of other actions and end stages of a from failed
demos. The accuracy-vs-step curve on the held-out windows (--heldout demos, else a seeded
--heldout-fraction of the demos) is written to OUT/curves.json; each Detector goes to OUT/<action>.")]
    Detector(DetectorArgs),
}

/// Options shared by the training commands.
#[derive(Args, Debug, Clone)]
struct FeatureArgs {
    /// Append the `action` (command) columns to the state features.
    #[arg(long)]
    with_commands: bool,
}

#[derive(Args, Debug)]
struct ActionArgs {
    /// Dataset of labelled episodes (random executions, D_M).
    #[arg(long)]
    data: PathBuf,
    /// Model directory to write (config.json + weights.safetensors).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    features: FeatureArgs,
    /// LSTM hidden size per direction.
    #[arg(long, default_value_t = 64)]
    hidden: usize,
    /// Window width l (steps).
    #[arg(long, default_value_t = 30)]
    window: usize,
    /// Stride between training windows.
    #[arg(long, default_value_t = 5)]
    stride: usize,
    /// Maximum epochs.
    #[arg(long, default_value_t = 30)]
    epochs: usize,
    /// Windows per gradient step.
    #[arg(long, default_value_t = 32)]
    batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 3e-3)]
    lr: f64,
    /// Fraction of episodes held out for validation.
    #[arg(long, default_value_t = 0.2, value_parser = crate::cmd_plan::parse_val_fraction)]
    val_fraction: f64,
    /// Early-stopping patience (epochs).
    #[arg(long, default_value_t = 5)]
    patience: usize,
    /// Seed of initialisation, split and shuffling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue from the model already in --out.
    #[arg(long)]
    resume: bool,
}

#[derive(Args, Debug)]
struct DetectArgs {
    /// Dataset of labelled episodes (random executions, D_M).
    #[arg(long)]
    data: PathBuf,
    /// Model directory to write.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    features: FeatureArgs,
    /// Steps per window (each stage is resampled to this length).
    #[arg(long, default_value_t = 40)]
    window: usize,
    #[command(flatten)]
    model: crate::model_args::DetectModelArgs,
    /// Outer (meta) steps in total.
    #[arg(long, default_value_t = 2000)]
    iterations: usize,
    /// Inner SGD steps K.
    #[arg(long, default_value_t = 1)]
    inner_steps: usize,
    /// Inner learning rate alpha.
    #[arg(long, default_value_t = 0.05)]
    inner_lr: f64,
    /// Outer Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    outer_lr: f64,
    /// Tasks per outer step.
    #[arg(long, default_value_t = 4)]
    meta_batch: usize,
    /// Support windows per class.
    #[arg(long, default_value_t = 5)]
    shots: usize,
    /// Query windows per class.
    #[arg(long, default_value_t = 5)]
    queries: usize,
    /// Extra random crops per stage (0 = only the exact stage window).
    #[arg(long, default_value_t = 0)]
    crops: usize,
    /// First-order MAML instead of the exact second-order meta-gradient.
    #[arg(long)]
    first_order: bool,
    /// Fraction of episodes whose fragments form the meta-validation categories.
    #[arg(long, default_value_t = 0.2, value_parser = crate::cmd_plan::parse_val_fraction)]
    val_fraction: f64,
    /// Number of fixed meta-validation tasks.
    #[arg(long, default_value_t = 40)]
    val_tasks: usize,
    /// Validate and checkpoint every this many steps.
    #[arg(long, default_value_t = 100)]
    val_every: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue from the checkpoint in --out up to --iterations.
    #[arg(long)]
    resume: bool,
}

impl DetectArgs {
    /// The flags as the learning pipeline's settings, so `train detect-model` and `learn` build
    /// the stage categories, model, meta-learner and schedule from the same values.
    fn settings(&self) -> learn::DetectModelSettings {
        learn::DetectModelSettings {
            window: self.window,
            d_model: self.model.d_model,
            heads: self.model.heads,
            layers: self.model.layers,
            ff: self.model.ff,
            iterations: self.iterations,
            inner_steps: self.inner_steps,
            inner_lr: self.inner_lr,
            outer_lr: self.outer_lr,
            meta_batch: self.meta_batch,
            shots: self.shots,
            queries: self.queries,
            crops: self.crops,
            first_order: self.first_order,
            val_fraction: self.val_fraction,
            val_tasks: self.val_tasks,
            val_every: self.val_every,
            failed_ends: self.model.failed_ends.into(),
        }
    }
}

#[derive(Args, Debug)]
struct DetectorArgs {
    /// Meta-learned Detect Model directory (from `train detect-model`).
    #[arg(long)]
    model: PathBuf,
    /// Demonstrations (D_N).
    #[arg(long)]
    data: PathBuf,
    /// Held-out demonstrations for the accuracy curve (default: a split of --data).
    #[arg(long)]
    heldout: Option<PathBuf>,
    /// Fraction of --data held out when --heldout is not given.
    #[arg(long, default_value_t = 0.3)]
    heldout_fraction: f64,
    /// Use at most this many training demos (first after the seeded shuffle).
    #[arg(long)]
    demos: Option<usize>,
    /// Action Model used to segment the demos (else their action_label column is used).
    #[arg(long)]
    action_model: Option<PathBuf>,
    /// Only these actions (comma-separated names; default: all).
    #[arg(long, value_delimiter = ',')]
    actions: Vec<String>,
    /// Output directory: one Detector per action and curves.json.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    features: FeatureArgs,
    /// Fine-tuning gradient steps.
    #[arg(long, default_value_t = 15)]
    steps: usize,
    /// Fine-tuning SGD rate (default: the meta-model's inner rate).
    #[arg(long)]
    lr: Option<f64>,
    /// Decision threshold on the success probability.
    #[arg(long, default_value_t = 0.5)]
    threshold: f64,
    /// Keep the last step's weights instead of the step with the best held-out balanced
    /// accuracy (the held-out demos choose; without any, the last step is kept anyway).
    #[arg(long)]
    last_step: bool,
    /// Share of the negatives' loss given to the end stages of failed fragments of the
    /// detector's action (0 = plain class balance; docs/plan.md).
    #[arg(long, default_value_t = 0.5)]
    failed_share: f64,
    /// Extra random crops per stage of the training demos.
    #[arg(long, default_value_t = 4)]
    crops: usize,
    /// Seed of the split and crops.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the curves as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Arguments of `planguard segment`.
#[derive(Args, Debug)]
#[command(after_help = "\
Examples:
  planguard segment --model models/action --data data/demos
  planguard segment --model models/action --data data/demos --json > fragments.json
  planguard segment --model models/action --data data/demos --out fragments.json
  planguard segment --model models/action --data data/demos --decode viterbi --switch-penalty 16
  planguard segment --model models/action --data data/demos --min-segment 50

Each step takes the label most often predicted by the sliding windows covering it; the runs of
equal labels are the action fragments (D_N). Where the votes are split this can cut an action
into short spurious segments: --decode viterbi picks the best label path over the smoothed vote
shares with a cost per label change, --min-segment merges shorter segments into a neighbour
(docs/models.md \"Decoding\"; the default is the plain vote). Where the dataset has
truth.action_label, each episode and the whole set are scored: frame accuracy, segmental edit
score, F1@{10,25,50}.")]
pub struct SegmentArgs {
    /// Trained Action Model directory.
    #[arg(long)]
    model: PathBuf,
    /// Dataset of demonstrations to segment.
    #[arg(long)]
    data: PathBuf,
    #[command(flatten)]
    features: FeatureArgs,
    #[command(flatten)]
    decode: crate::decode_args::DecodeArgs,
    /// Print fragments and scores as JSON on stdout instead of a table.
    #[arg(long)]
    json: bool,
    /// Also write the fragments and scores as JSON to this file (atomically).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `planguard train`.
pub fn run_train(args: TrainArgs) -> anyhow::Result<()> {
    prepare_runtime();
    match args.command {
        TrainCommand::ActionModel(a) => train_action(a),
        TrainCommand::DetectModel(a) => train_detect(a),
        TrainCommand::Detector(a) => train_detector(a),
    }
}

/// Runs `planguard segment`.
pub fn run_segment(args: SegmentArgs) -> anyhow::Result<()> {
    prepare_runtime();
    segment(args)
}

/// One matmul thread unless the user chose otherwise, and an allocator that keeps freed tensors.
fn prepare_runtime() {
    // main() has spawned no thread when a subcommand starts, so setting the variable is safe.
    nn::runtime::set_single_threaded();
    nn::runtime::tune_allocator();
}

/// The dataset -> sequence glue lives in the library (`planguard_learn`), shared with
/// `planguard learn`; these wrappers only adapt it to this module's options.
fn open(dir: &Path) -> anyhow::Result<(Dataset, Vec<Episode>)> {
    Ok(learn::open_dataset(dir)?)
}

fn sequence(ep: &Episode, f: &FeatureArgs) -> anyhow::Result<nn::Sequence> {
    Ok(learn::episode_sequence(ep, f.with_commands)?)
}

fn labels_of(ep: &Episode, n: usize) -> anyhow::Result<Vec<usize>> {
    Ok(learn::episode_labels(ep, n)?)
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {elapsed_precise} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

fn write_json(path: &Path, value: &serde_json::Value) -> anyhow::Result<()> {
    let text = serde_json::to_vec_pretty(value)?;
    planguard_util::write_atomic(path, &text).with_context(|| format!("writing {}", path.display()))
}

fn train_action(a: ActionArgs) -> anyhow::Result<()> {
    let (ds, eps) = open(&a.data)?;
    let names = ds.info().action_labels.clone();
    let mut data = Vec::new();
    for ep in &eps {
        data.push(nn::LabeledSequence {
            seq: sequence(ep, &a.features)?,
            labels: labels_of(ep, names.len())
                .with_context(|| format!("{} must be fully labelled", a.data.display()))?,
        });
    }
    let dim = data[0].seq.dim;
    let cfg = nn::ActionModelConfig {
        input_dim: dim,
        hidden: a.hidden,
        num_classes: names.len(),
        window_len: a.window,
        stride: a.stride,
        inference_stride: 1,
    };
    let tc = nn::ActionTrainConfig {
        epochs: a.epochs,
        batch_size: a.batch_size,
        lr: a.lr,
        val_fraction: a.val_fraction,
        patience: a.patience,
        seed: a.seed,
    };
    let init = if a.resume {
        let m = nn::load_action_model(&a.out)
            .with_context(|| format!("--resume: loading {}", a.out.display()))?;
        if m.model.config != cfg {
            bail!(
                "--resume: the model in {} was trained with other sizes or features ({:?})",
                a.out.display(),
                m.model.config
            );
        }
        Some(m)
    } else {
        None
    };
    let pb = bar(a.epochs as u64, "action model");
    let mut log = Vec::new();
    let mut save_err = None;
    let (model, reports) =
        nn::train_action_model(cfg, &data, &tc, init.as_ref(), &mut |r, best| {
            pb.inc(1);
            pb.set_message(format!(
                "loss {:.4} val frame acc {:.4}",
                r.train_loss, r.val_frame_accuracy
            ));
            log.push(serde_json::to_value(r).expect("plain data"));
            if r.improved {
                if let Err(e) = nn::save_action_model(best, &a.out) {
                    save_err = Some(e);
                }
            }
        })?;
    pb.finish();
    if let Some(e) = save_err {
        return Err(e).context("saving a checkpoint");
    }
    nn::save_action_model(&model, &a.out).with_context(|| format!("saving {}", a.out.display()))?;
    write_json(
        &a.out.join("train_log.json"),
        &serde_json::json!({"labels": names, "epochs": reports, "train_config": tc}),
    )?;
    let best = reports
        .iter()
        .map(|r| r.val_frame_accuracy)
        .fold(f64::NAN, f64::max);
    println!(
        "saved {} ({} epochs, best validation frame accuracy {:.4})",
        a.out.display(),
        reports.len(),
        best
    );
    let _ = log;
    Ok(())
}

fn train_detect(a: DetectArgs) -> anyhow::Result<()> {
    let (ds, eps) = open(&a.data)?;
    let names = ds.info().action_labels.clone();
    let settings = a.settings();
    let (train_eps, val_eps) = settings.split_episodes(eps, a.seed);
    let mut rng = nn::Rng::new(a.seed);
    let with_commands = a.features.with_commands;
    let sequence = |ep: &Episode, _: &[usize]| learn::episode_sequence(ep, with_commands);
    let mut cats_of = |eps: &[Episode]| settings.stage_categories(eps, &names, &sequence, &mut rng);
    let cats = cats_of(&train_eps)?.expect("at least one training episode");
    let val_cats = cats_of(&val_eps)?;
    let dim = cats
        .windows
        .iter()
        .flatten()
        .next()
        .map(|w| w.dim)
        .context("no fragments in the data")?;
    let mcfg = settings.model_config(dim);
    let maml = settings.maml_config();
    let pc = settings.pretrain_config(a.seed);
    let log_path = a.out.join("meta_log.json");
    let mut history: Vec<serde_json::Value> = Vec::new();
    let init = if a.resume {
        let m = nn::load_detect_model(&a.out)
            .with_context(|| format!("--resume: loading {}", a.out.display()))?;
        if let Ok(text) = std::fs::read(&log_path) {
            if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&text) {
                if let Some(arr) = v.get("validation").and_then(|x| x.as_array()) {
                    history = arr.clone();
                }
            }
        }
        Some(m)
    } else {
        None
    };
    let start = init.as_ref().map(|m| m.iteration).unwrap_or(0);
    let pb = bar(a.iterations as u64, "detect model");
    pb.set_position(start as u64);
    let header = serde_json::json!({
        "labels": names, "maml": maml, "pretrain": pc,
        "categories": cats.windows.iter().map(|w| w.len()).collect::<Vec<_>>(),
        "validation_on": if val_cats.is_some() { "held-out episodes" } else { "training episodes" },
    });
    let (model, _) = nn::pretrain_detect_model(
        &cats,
        val_cats.as_ref(),
        mcfg,
        maml,
        &pc,
        init,
        &mut |v, m| {
            pb.set_position(v.iteration as u64);
            let accs: Vec<String> = v
                .accuracy_after_steps
                .iter()
                .map(|x| format!("{x:.3}"))
                .collect();
            pb.set_message(format!(
                "query loss {:.4} acc after 0..K steps [{}]",
                v.train_query_loss,
                accs.join(", ")
            ));
            history.push(serde_json::to_value(v).expect("plain data"));
            nn::save_detect_model(m, &a.out)?;
            let mut log = header.clone();
            log["validation"] = serde_json::Value::Array(history.clone());
            let text = serde_json::to_vec_pretty(&log).expect("plain data");
            Ok(planguard_util::write_atomic(&log_path, &text)?)
        },
    )?;
    pb.finish();
    nn::save_detect_model(&model, &a.out).with_context(|| format!("saving {}", a.out.display()))?;
    println!(
        "saved {} after {} meta-steps; log in {}",
        a.out.display(),
        model.iteration,
        log_path.display()
    );
    Ok(())
}

/// Episodes as (features, labels) where labels come from the Action Model or the data.
fn labelled_demos(
    eps: &[Episode],
    segmenter: Option<&nn::TrainedActionModel>,
    f: &FeatureArgs,
    n: usize,
) -> anyhow::Result<Vec<(nn::Sequence, Vec<usize>)>> {
    eps.iter()
        .map(|ep| {
            let seq = sequence(ep, f)?;
            let labels = match segmenter {
                Some(m) => m.label_steps(&seq)?,
                None => labels_of(ep, n)
                    .context("no --action-model given and the demos are not labelled")?,
            };
            Ok((seq, labels))
        })
        .collect()
}

fn train_detector(a: DetectorArgs) -> anyhow::Result<()> {
    let meta = nn::load_detect_model(&a.model)
        .with_context(|| format!("loading {}", a.model.display()))?;
    let (ds, eps) = open(&a.data)?;
    let names = ds.info().action_labels.clone();
    let segmenter = match &a.action_model {
        Some(p) => {
            Some(nn::load_action_model(p).with_context(|| format!("loading {}", p.display()))?)
        }
        None => None,
    };
    let (mut train_eps, held_eps) = match &a.heldout {
        Some(h) => (eps, open(h)?.1),
        None => learn::split_validation(eps, a.heldout_fraction, a.seed ^ 0x4E1D),
    };
    if let Some(k) = a.demos {
        train_eps.truncate(k.max(1));
    }
    if held_eps.is_empty() {
        bail!("no held-out demos: give --heldout or a larger --heldout-fraction");
    }
    let wl = meta.model.config.window_len;
    let mut rng = nn::Rng::new(a.seed);
    let to_frags = |eps: &[Episode]| -> anyhow::Result<Vec<nn::Fragment>> {
        let lab = labelled_demos(eps, segmenter.as_ref(), &a.features, names.len())?;
        Ok(eps
            .iter()
            .zip(&lab)
            .flat_map(|(ep, (seq, labels))| learn::episode_fragments(ep, seq, labels, &names))
            .collect())
    };
    let train_frags = to_frags(&train_eps)?;
    let held_frags = to_frags(&held_eps)?;
    let wanted: Vec<usize> = if a.actions.is_empty() {
        (0..names.len()).collect()
    } else {
        a.actions
            .iter()
            .map(|n| {
                names
                    .iter()
                    .position(|x| x == n)
                    .with_context(|| format!("unknown action '{n}' (known: {})", names.join(", ")))
            })
            .collect::<anyhow::Result<_>>()?
    };
    let cfg = nn::FineTuneConfig {
        steps: a.steps,
        lr: a.lr.unwrap_or(meta.maml.inner_lr),
        threshold: a.threshold,
        keep_best: !a.last_step,
    };
    let mut curves = serde_json::Map::new();
    for &act in &wanted {
        let name = &names[act];
        let w = learn::detector_windows(
            &train_frags,
            &[],
            &held_frags,
            act,
            wl,
            a.crops,
            &mut rng,
            name,
        )?;
        if w.train_positives() == 0 {
            eprintln!("skipping '{name}': no successful fragment of it in the training demos");
            continue;
        }
        let (det, curve) =
            learn::fine_tune_detector(&meta, &meta.norm, &w, a.failed_share, &cfg, name)?;
        let dir = a.out.join(name);
        nn::save_detector(&det, &dir).with_context(|| format!("saving {}", dir.display()))?;
        if !a.json {
            println!(
                "{:<12} train windows {:>4} (+{:>3}) held-out {:>4} (+{:>3}): balanced accuracy step 0 {:.3} -> step {} {:.3}",
                name,
                w.train.len(),
                w.train_positives(),
                w.held.len(),
                w.held_positives(),
                curve.balanced_accuracy.first().copied().unwrap_or(f64::NAN),
                curve.chosen_step,
                curve.chosen_balanced_accuracy()
            );
        }
        curves.insert(
            name.clone(),
            serde_json::json!({
                "train_windows": w.train.len(), "train_positives": w.train_positives(),
                "heldout_windows": w.held.len(), "heldout_positives": w.held_positives(),
                "curve": curve,
            }),
        );
    }
    let out = serde_json::json!({
        "model": a.model, "demos": train_eps.len(), "heldout_demos": held_eps.len(),
        "segmented_by": a.action_model, "fine_tune": cfg, "actions": curves,
    });
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    write_json(&a.out.join("curves.json"), &out)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    Ok(())
}

fn segment(a: SegmentArgs) -> anyhow::Result<()> {
    let decoding = a.decode.decoding()?;
    let model = nn::load_action_model(&a.model)
        .with_context(|| format!("loading {}", a.model.display()))?;
    let (ds, eps) = open(&a.data)?;
    let names = ds.info().action_labels.clone();
    if names.len() != model.model.config.num_classes {
        bail!(
            "the model has {} action labels, dataset {} has {} ({})",
            model.model.config.num_classes,
            a.data.display(),
            names.len(),
            names.join(", ")
        );
    }
    let mut out = Vec::new();
    let mut all_pred = Vec::new();
    let mut all_truth = Vec::new();
    let mut sums = [0.0f64; 4];
    let mut scored = 0usize;
    for ep in &eps {
        let seq = sequence(ep, &a.features)?;
        let pred = model.label_steps_with(&seq, &decoding)?;
        let frags: Vec<serde_json::Value> = nn::label_runs(&pred)
            .iter()
            .map(|s| serde_json::json!({"label": names[s.label], "start": s.start(), "end": s.end()}))
            .collect();
        let mut entry = serde_json::json!({"episode_index": ep.meta.episode_index, "length": ep.len(), "fragments": frags});
        if let Some(truth) = &ep.truth_labels {
            let truth: Vec<usize> = truth
                .iter()
                .map(|&l| if l < 0 { usize::MAX } else { l as usize })
                .collect();
            let s = nn::segmentation_scores(&pred, &truth)?;
            sums[0] += s.edit;
            sums[1] += s.f1_10;
            sums[2] += s.f1_25;
            sums[3] += s.f1_50;
            scored += 1;
            all_pred.extend_from_slice(&pred);
            all_truth.extend_from_slice(&truth);
            entry["scores"] = serde_json::to_value(&s)?;
        }
        out.push(entry);
    }
    let summary = if scored > 0 {
        let n = scored as f64;
        Some(serde_json::json!({
            "episodes": scored,
            "frame_accuracy": nn::frame_accuracy(&all_pred, &all_truth)?,
            "edit": sums[0] / n, "f1_10": sums[1] / n, "f1_25": sums[2] / n, "f1_50": sums[3] / n,
        }))
    } else {
        None
    };
    let mut doc = serde_json::json!({
        "model": a.model, "data": a.data, "labels": names, "episodes": out, "scores": summary,
    });
    // Recorded only when it is not the vote, so the default output stays as it was.
    if !decoding.is_vote() {
        doc["decoding"] = serde_json::to_value(&decoding)?;
    }
    if let Some(path) = &a.out {
        write_json(path, &doc)?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    for e in &out {
        let frags: Vec<String> = e["fragments"]
            .as_array()
            .expect("built above")
            .iter()
            .map(|f| {
                format!(
                    "{}[{}..{})",
                    f["label"].as_str().unwrap_or("?"),
                    f["start"],
                    f["end"]
                )
            })
            .collect();
        let score = e
            .get("scores")
            .map(|s| {
                format!(
                    "  acc {:.3} edit {:.3} F1@50 {:.3}",
                    s["frame_accuracy"].as_f64().unwrap_or(0.0),
                    s["edit"].as_f64().unwrap_or(0.0),
                    s["f1_50"].as_f64().unwrap_or(0.0)
                )
            })
            .unwrap_or_default();
        println!(
            "episode {:>4}: {}{}",
            e["episode_index"],
            frags.join(" "),
            score
        );
    }
    if !decoding.is_vote() {
        println!("decoding: {}", decoding.describe());
    }
    match summary {
        Some(s) => println!(
            "overall ({} episodes): frame accuracy {:.4}, edit {:.4}, F1@10 {:.4}, F1@25 {:.4}, F1@50 {:.4}",
            s["episodes"], s["frame_accuracy"].as_f64().unwrap_or(0.0), s["edit"].as_f64().unwrap_or(0.0),
            s["f1_10"].as_f64().unwrap_or(0.0), s["f1_25"].as_f64().unwrap_or(0.0), s["f1_50"].as_f64().unwrap_or(0.0)
        ),
        None => println!("(no truth.action_label in {}: not scored)", a.data.display()),
    }
    Ok(())
}
