//! The failure-aware plan as a folder a user keeps, inspects and ships (paper, section 3.1:
//! `Pi = <a_1..a_K>`, each action with its `Controller_a` and `Detector_a`).
//!
//! ```text
//! PLAN/
//!   plan.json               format, version, task, actions (kind, controller, detector),
//!                           feature layout, window length, thresholds, provenance, checksums
//!   controllers.json        the learned DMP controllers (absent for scripted controllers)
//!   detectors/<kind>/       one fine-tuned Detector per action kind (planguard-nn files:
//!                           config.json + weights.safetensors)
//! ```
//!
//! Every file other than `plan.json` has an FNV-1a 64 checksum in `plan.json`. It guards
//! integrity (a partial copy, an edited or swapped weight file), not security: anyone can
//! recompute it. [`FailureAwarePlan::load`] checks the format version, the checksums, that the
//! feature layout is the one the simulated world produces, and that every detector fits it.
//! [`FailureAwarePlan::save`] writes into a temporary folder and renames it into place, so a
//! bundle is never half-written.
//!
//! Why one file this long (about 1050 lines): the bundle's manifest format, its writer and its
//! loader check each other. The loader refuses what the writer would not write, so they are kept
//! side by side.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use planguard_nn::{load_detector, save_detector, Detector, InputView};
use planguard_sim::{ActionKind, FeatureLayout, SkillParams, Task};
use serde::{Deserialize, Serialize};

pub use crate::error::{PlanError, Result};

use crate::checks::DetectorSet;
use crate::controllers::Controllers;
use planguard_controllers::LearnedControllers;

/// The `format` tag of plan.json.
pub const PLAN_FORMAT: &str = "planguard-plan";
/// The plan.json format version this build reads and writes.
pub const PLAN_VERSION: u64 = 1;
/// The manifest file name.
pub const PLAN_FILE: &str = "plan.json";
/// The controllers file name.
pub const CONTROLLERS_FILE: &str = "controllers.json";
/// The folder of the detectors.
pub const DETECTORS_DIR: &str = "detectors";
/// The folder of the online monitors.
pub const MONITORS_DIR: &str = "monitors";

/// FNV-1a 64 of `bytes` as 16 hex digits: an integrity check, not a cryptographic hash (the
/// datasets' checksum too).
pub use planguard_data::fnv1a64;

/// One action of the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanAction {
    /// Its name in the task (`move`, `pick_2`, ...).
    pub name: String,
    /// Its kind.
    pub kind: ActionKind,
    /// The scene object it acts on.
    pub target: String,
    /// The controller: `controllers.json#<kind>` or `scripted:<kind>`.
    pub controller: String,
    /// The detector folder, relative to the bundle (`detectors/<kind>`).
    pub detector: String,
}

/// Where the controllers come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ControllerRef {
    /// Learned DMPs in this file of the bundle.
    Learned {
        /// File name in the bundle.
        file: String,
    },
    /// The simulator's scripted skills with these parameters.
    Scripted {
        /// Skill parameters.
        params: SkillParams,
    },
}

/// Where a plan came from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanProvenance {
    /// Datasets used, by role (`random`, `demos`).
    pub datasets: BTreeMap<String, String>,
    /// Seeds used, by stage.
    pub seeds: BTreeMap<String, u64>,
    /// planguard version that wrote the plan.
    pub tool_version: String,
    /// Wall seconds per stage.
    pub timings_s: BTreeMap<String, f64>,
    /// Free notes (e.g. which stages fell back to something simpler, and why).
    pub notes: Vec<String>,
    /// Settings and scores of the learning run (segmentation scores, fine-tuning curves).
    #[serde(default)]
    pub learning: serde_json::Value,
    /// The plan this one was composed from (`plan compose`).
    #[serde(default)]
    pub composed_from: Option<String>,
}

/// The content of plan.json. An unknown key is an error (a misspelt key would otherwise be
/// ignored silently).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanManifest {
    /// Always [`PLAN_FORMAT`].
    pub format: String,
    /// [`PLAN_VERSION`].
    pub version: u64,
    /// The task the plan executes.
    pub task: Task,
    /// The actions in order.
    pub actions: Vec<PlanAction>,
    /// State feature names the detectors read, in order.
    pub features: Vec<String>,
    /// Whether the features include the object-perception group (the world's setting).
    pub object_perception: bool,
    /// Steps per detector window.
    pub window_len: usize,
    /// Decision threshold of each detector, by kind: the one the plan uses (loading gives it
    /// to the detector; the detector folder's own copy is what it was saved with). Change it
    /// with [`FailureAwarePlan::set_threshold`] (`planguard plan thresholds`).
    pub thresholds: BTreeMap<String, f64>,
    /// The controllers.
    pub controllers: ControllerRef,
    /// Provenance.
    pub provenance: PlanProvenance,
    /// Online monitors (beyond the paper), by kind: folder relative to the bundle.
    #[serde(default)]
    pub monitors: BTreeMap<String, String>,
    /// Seconds of states in each online-monitor window (what the monitors were trained on).
    #[serde(default)]
    pub monitor_window_s: Option<f64>,
    /// The detectors' view of `features` (beyond the paper): the features each window makes
    /// relative to its last row. Empty (absent in older bundles) = the raw state, as in the
    /// paper. Loading checks every detector and monitor against it.
    #[serde(default, skip_serializing_if = "DetectorViewSpec::is_raw")]
    pub detector_view: DetectorViewSpec,
    /// Checksum (FNV-1a 64, hex) of every other file, by path relative to the bundle.
    pub files: BTreeMap<String, String>,
    /// Checksum (FNV-1a 64, hex) of this manifest itself, taken over its compact JSON with
    /// this field absent ([`manifest_checksum`]), so a changed plan.json is caught like any
    /// other file of the bundle. Absent in bundles written before it existed (not checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checksum: Option<String>,
}

/// The checksum [`PlanManifest::checksum`] records: FNV-1a 64 of the manifest's compact JSON
/// with `checksum` absent (field order is the struct's and maps are sorted, so the same
/// manifest always gives the same text).
pub fn manifest_checksum(m: &PlanManifest) -> Result<String> {
    let bare = PlanManifest {
        checksum: None,
        ..m.clone()
    };
    let text = serde_json::to_vec(&bare)
        .map_err(|e| PlanError::format(PLAN_FILE, format!("cannot serialise: {e}")))?;
    Ok(fnv1a64(&text))
}

/// The detectors' input view by feature name, as plan.json records it (see
/// [`planguard_nn::InputView`]): a reader can tell what the detectors see without opening the
/// weight folders, and loading refuses a detector whose view differs.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorViewSpec {
    /// Features replaced by their change relative to the window's last row.
    #[serde(default)]
    pub relative_to_window_end: Vec<String>,
    /// Of those, the angles (differences wrapped into [-pi, pi)).
    #[serde(default)]
    pub angles: Vec<String>,
    /// Features the detectors do not see (set to 0).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dropped: Vec<String>,
    /// Columns the executor appends after the state features: the action's goal in the
    /// robot's frame ([`planguard_sim::GOAL_FEATURES`]), or none (the paper's state alone).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub appended: Vec<String>,
}

impl DetectorViewSpec {
    /// True for the raw state (no transform, nothing appended).
    pub fn is_raw(&self) -> bool {
        self.relative_to_window_end.is_empty()
            && self.dropped.is_empty()
            && self.appended.is_empty()
    }

    /// The spec of `view` over the feature names `features`.
    pub fn of(view: &InputView, features: &[String]) -> Result<Self> {
        let name = |i: &usize| {
            features
                .get(*i)
                .cloned()
                .ok_or_else(|| PlanError::FeatureLayout {
                    context: "detector view".into(),
                    message: format!(
                        "feature index {i} is outside the {} features",
                        features.len()
                    ),
                })
        };
        Ok(Self {
            relative_to_window_end: view.relative.iter().map(name).collect::<Result<_>>()?,
            angles: view.angles.iter().map(name).collect::<Result<_>>()?,
            dropped: view.dropped.iter().map(name).collect::<Result<_>>()?,
            appended: view.appended.clone(),
        })
    }

    /// The view over the feature names `features` (an unknown name is an error naming it).
    pub fn to_view(&self, features: &[String], context: &str) -> Result<InputView> {
        let index = |n: &String| {
            features
                .iter()
                .position(|f| f == n)
                .ok_or_else(|| PlanError::FeatureLayout {
                    context: context.to_string(),
                    message: format!("the detector view names `{n}`, which is not a state feature"),
                })
        };
        let mut dropped: Vec<usize> = self.dropped.iter().map(index).collect::<Result<_>>()?;
        dropped.sort_unstable();
        dropped.dedup();
        Ok(InputView {
            dropped,
            appended: self.appended.clone(),
            ..InputView::relative(
                self.relative_to_window_end
                    .iter()
                    .map(index)
                    .collect::<Result<_>>()?,
                self.angles.iter().map(index).collect::<Result<_>>()?,
            )
        })
    }
}

/// A failure-aware plan: the task, a controller and a Detector per action kind.
#[derive(Debug, Clone)]
pub struct FailureAwarePlan {
    manifest: PlanManifest,
    detectors: DetectorSet,
    controllers: Controllers,
}

fn kinds_of(task: &Task) -> Vec<ActionKind> {
    let mut k: Vec<ActionKind> = task.actions.iter().map(|a| a.kind).collect();
    k.sort();
    k.dedup();
    k
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PlanError + '_ {
    move |e| PlanError::io(path, e)
}

fn actions_for(task: &Task, controllers: &ControllerRef) -> Vec<PlanAction> {
    task.actions
        .iter()
        .map(|a| PlanAction {
            name: a.display_name(),
            kind: a.kind,
            target: a.target.clone(),
            controller: match controllers {
                ControllerRef::Learned { file } => format!("{file}#{}", a.kind),
                ControllerRef::Scripted { .. } => format!("scripted:{}", a.kind),
            },
            detector: format!("{DETECTORS_DIR}/{}", a.kind),
        })
        .collect()
}

/// Removes `.NAME.tmp-PID` and `.NAME.old-PID` folders beside a bundle that a save killed
/// half-way left behind (their process no longer runs); a live save's are kept.
fn remove_stale_siblings(parent: &Path, name: &str) {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let pid = [".tmp-", ".old-"].iter().find_map(|k| {
            file.strip_prefix(&format!(".{name}{k}"))
                .and_then(|p| p.parse::<u32>().ok())
        });
        if let Some(pid) = pid {
            if !planguard_data::process_running(pid) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

/// Refuses `dir` as a bundle's output folder unless it is missing, empty or a plan bundle
/// (what [`FailureAwarePlan::save`] would replace): callers that work long before saving
/// (`learn`) check it first, so a wrong `--out` is said at once.
pub fn check_plan_out(dir: &Path) -> Result<()> {
    if dir.exists() {
        let is_plan = dir.join(PLAN_FILE).is_file();
        let empty = std::fs::read_dir(dir).map_err(io(dir))?.next().is_none();
        if !is_plan && !empty {
            return Err(PlanError::InvalidArgument {
                what: "output folder".into(),
                problem: format!(
                    "{} exists and is not a plan bundle (no {PLAN_FILE}); refusing to replace it",
                    dir.display()
                ),
            });
        }
    }
    Ok(())
}

/// plan.json read and checked: JSON, format, version, and its own checksum.
fn read_manifest(mpath: &Path) -> Result<PlanManifest> {
    let text = std::fs::read(mpath).map_err(io(mpath))?;
    let v: serde_json::Value = serde_json::from_slice(&text)
        .map_err(|e| PlanError::format(mpath, format!("not JSON: {e}")))?;
    if v.get("format").and_then(|f| f.as_str()) != Some(PLAN_FORMAT) {
        return Err(PlanError::format(
            mpath,
            format!(
                "format is {}, expected \"{PLAN_FORMAT}\"",
                v.get("format").map_or("missing".into(), |f| f.to_string())
            ),
        ));
    }
    match v.get("version").and_then(|x| x.as_u64()) {
        Some(PLAN_VERSION) => {}
        Some(found) => {
            return Err(PlanError::Version {
                path: mpath.to_path_buf(),
                found,
                expected: PLAN_VERSION,
            })
        }
        None => return Err(PlanError::format(mpath, "no version")),
    }
    let m: PlanManifest =
        serde_json::from_value(v).map_err(|e| PlanError::format(mpath, e.to_string()))?;
    if let Some(expected) = &m.checksum {
        let found = manifest_checksum(&m)?;
        if &found != expected {
            return Err(PlanError::ManifestEdited {
                path: mpath.to_path_buf(),
                expected: expected.clone(),
                found,
            });
        }
    }
    Ok(m)
}

/// The thresholds, every listed file's place and checksum, and the feature layout against the
/// world's.
fn check_files(m: &PlanManifest, dir: &Path, mpath: &Path) -> Result<()> {
    check_thresholds(m, mpath)?;
    for (rel, sum) in &m.files {
        if rel.contains("..") || Path::new(rel).is_absolute() {
            return Err(PlanError::format(
                mpath,
                format!("file path `{rel}` leaves the bundle"),
            ));
        }
        let p = dir.join(rel);
        if !p.is_file() {
            return Err(PlanError::Missing { path: p });
        }
        let bytes = std::fs::read(&p).map_err(io(&p))?;
        let found = fnv1a64(&bytes);
        if &found != sum {
            return Err(PlanError::Checksum {
                path: p,
                expected: sum.clone(),
                found,
            });
        }
    }
    let world = FeatureLayout::new(m.object_perception).names();
    if world != m.features {
        let first = world
            .iter()
            .zip(&m.features)
            .position(|(a, b)| a != b)
            .unwrap_or(world.len().min(m.features.len()));
        return Err(PlanError::FeatureLayout {
            context: mpath.display().to_string(),
            message: format!(
                "the plan lists {} features, the world has {} (first difference at {first}: plan `{}`, world `{}`)",
                m.features.len(),
                world.len(),
                m.features.get(first).map_or("-", |s| s.as_str()),
                world.get(first).map_or("-", |s| s.as_str()),
            ),
        });
    }
    Ok(())
}

/// One Detector per action kind, each checked against the plan's layout and view.
fn load_detectors(
    m: &PlanManifest,
    dir: &Path,
    mpath: &Path,
) -> Result<BTreeMap<ActionKind, Detector>> {
    let mut detectors = BTreeMap::new();
    for a in &m.actions {
        if detectors.contains_key(&a.kind) {
            continue;
        }
        let ddir = dir.join(&a.detector);
        let listed = m
            .files
            .keys()
            .any(|f| f.starts_with(&format!("{}/", a.detector)));
        if !listed {
            return Err(PlanError::format(
                mpath,
                format!(
                    "action `{}` uses detector {} whose files have no checksum",
                    a.name, a.detector
                ),
            ));
        }
        let mut d = load_detector(&ddir)
            .map_err(|e| PlanError::nn(format!("loading {}", ddir.display()), e))?;
        // plan.json's threshold is the one the plan uses (checked by `check_thresholds`).
        d.threshold = m.thresholds[a.kind.label()];
        let c = &d.model().config;
        let dim = m.features.len() + m.detector_view.appended.len();
        if c.input_dim != dim || c.window_len != m.window_len {
            return Err(PlanError::FeatureLayout {
                context: ddir.display().to_string(),
                message: format!(
                    "detector reads {} x {}, plan.json says {} x {}",
                    c.window_len, c.input_dim, m.window_len, dim
                ),
            });
        }
        check_view(&d, m, &ddir)?;
        detectors.insert(a.kind, d);
    }
    Ok(detectors)
}

/// The online monitors by action kind, each checked against the plan's view.
fn load_monitors(
    m: &PlanManifest,
    dir: &Path,
    mpath: &Path,
) -> Result<BTreeMap<ActionKind, Detector>> {
    let mut monitors = BTreeMap::new();
    for (kind, rel) in &m.monitors {
        let k = ActionKind::from_label(kind).ok_or_else(|| {
            PlanError::format(mpath, format!("monitor for unknown action kind `{kind}`"))
        })?;
        if !m.files.keys().any(|f| f.starts_with(&format!("{rel}/"))) {
            return Err(PlanError::format(
                mpath,
                format!("monitor {rel} has no checksummed files"),
            ));
        }
        let p = dir.join(rel);
        let d =
            load_detector(&p).map_err(|e| PlanError::nn(format!("loading {}", p.display()), e))?;
        check_view(&d, m, &p)?;
        monitors.insert(k, d);
    }
    Ok(monitors)
}

/// Every action's kind has a threshold in plan.json, each a probability in [0, 1], and no
/// threshold names a kind that does not exist (a misspelt kind would be ignored otherwise).
fn check_thresholds(m: &PlanManifest, mpath: &Path) -> Result<()> {
    for (kind, t) in &m.thresholds {
        if ActionKind::from_label(kind).is_none() {
            return Err(PlanError::format(
                mpath,
                format!("thresholds: `{kind}` is not an action kind"),
            ));
        }
        if !(t.is_finite() && (0.0..=1.0).contains(t)) {
            return Err(PlanError::format(
                mpath,
                format!("thresholds: `{kind}` is {t}, expected a probability in [0, 1]"),
            ));
        }
    }
    if let Some(a) = m
        .actions
        .iter()
        .find(|a| !m.thresholds.contains_key(a.kind.label()))
    {
        return Err(PlanError::format(
            mpath,
            format!(
                "thresholds: none for `{}`, the kind of action `{}`",
                a.kind.label(),
                a.name
            ),
        ));
    }
    Ok(())
}

impl FailureAwarePlan {
    /// Sets the decision threshold of the detector of `kind` (a probability in [0, 1]), in
    /// the detectors and in the manifest; [`save`](Self::save) writes it (with a new
    /// manifest checksum).
    pub fn set_threshold(&mut self, kind: ActionKind, threshold: f64) -> Result<()> {
        if !(threshold.is_finite() && (0.0..=1.0).contains(&threshold)) {
            return Err(PlanError::InvalidArgument {
                what: format!("threshold of `{}`", kind.label()),
                problem: format!("{threshold} is not a probability in [0, 1]"),
            });
        }
        if !self.detectors.set_threshold(kind, threshold) {
            return Err(PlanError::InvalidArgument {
                what: format!("threshold of `{}`", kind.label()),
                problem: "the plan has no detector of that kind".into(),
            });
        }
        self.manifest
            .thresholds
            .insert(kind.label().to_string(), threshold);
        Ok(())
    }

    /// Assembles a plan for `task` from detectors and controllers (checks that every action kind
    /// of the task has both, and that the detectors read the world's feature layout).
    pub fn new(
        task: Task,
        detectors: BTreeMap<ActionKind, Detector>,
        controllers: Controllers,
        object_perception: bool,
        provenance: PlanProvenance,
    ) -> Result<Self> {
        let features = FeatureLayout::new(object_perception).names();
        let set = DetectorSet::new(detectors)?;
        let detector_view = common_view(set.detectors().iter(), &features)?;
        let appended = detector_view.appended.len();
        if set.input_dim() != features.len() + appended {
            return Err(PlanError::FeatureLayout {
                context: "detectors".into(),
                message: format!(
                    "they read {} features, the world (object perception {}) has {}{}",
                    set.input_dim(),
                    object_perception,
                    features.len(),
                    if appended > 0 {
                        format!(" plus {appended} goal features")
                    } else {
                        String::new()
                    }
                ),
            });
        }
        let cref = match &controllers {
            Controllers::Learned(_) => ControllerRef::Learned {
                file: CONTROLLERS_FILE.into(),
            },
            Controllers::Scripted(p) => ControllerRef::Scripted { params: p.clone() },
        };
        let manifest = PlanManifest {
            format: PLAN_FORMAT.into(),
            version: PLAN_VERSION,
            actions: actions_for(&task, &cref),
            task,
            features,
            object_perception,
            window_len: planguard_nn_window(&set),
            thresholds: set
                .detectors()
                .iter()
                .map(|(k, d)| (k.label().to_string(), d.threshold))
                .collect(),
            controllers: cref,
            provenance,
            monitors: BTreeMap::new(),
            monitor_window_s: None,
            detector_view,
            files: BTreeMap::new(),
            checksum: None,
        };
        let plan = Self {
            manifest,
            detectors: set,
            controllers,
        };
        plan.check_task(&plan.manifest.task.clone())?;
        Ok(plan)
    }

    /// Adds online monitors (one Detector per kind, trained on `window_s`-second windows of
    /// running actions) to the plan.
    pub fn with_monitors(
        mut self,
        monitors: BTreeMap<ActionKind, Detector>,
        window_s: f64,
    ) -> Result<Self> {
        if !(window_s.is_finite() && window_s > 0.0) {
            return Err(PlanError::InvalidArgument {
                what: "monitor window".into(),
                problem: format!("{window_s} s must be positive"),
            });
        }
        for (k, d) in &monitors {
            let spec = DetectorViewSpec::of(d.view(), &self.manifest.features)?;
            if spec != self.manifest.detector_view {
                return Err(PlanError::FeatureLayout {
                    context: format!("online monitor `{k}`"),
                    message: format!(
                        "it reads the view {}, the plan's detectors {}",
                        describe_view(&spec),
                        describe_view(&self.manifest.detector_view)
                    ),
                });
            }
        }
        self.manifest.monitors = monitors
            .keys()
            .map(|k| (k.label().to_string(), format!("{MONITORS_DIR}/{k}")))
            .collect();
        self.manifest.monitor_window_s = (!monitors.is_empty()).then_some(window_s);
        self.detectors = self.detectors.with_monitors(monitors)?;
        Ok(self)
    }

    /// The online monitor of a kind, if the plan has one.
    pub fn monitor(&self, kind: ActionKind) -> Option<&Detector> {
        self.detectors.monitors().get(&kind)
    }

    /// The manifest (what plan.json holds).
    pub fn manifest(&self) -> &PlanManifest {
        &self.manifest
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.manifest.task
    }

    /// The names of a detector input row's values, in order: the state features, then the
    /// columns the detectors read after them (the action's goal, `detector_view.appended`).
    pub fn input_names(&self) -> Vec<String> {
        let m = &self.manifest;
        let mut names = m.features.clone();
        names.extend(m.detector_view.appended.iter().cloned());
        names
    }

    /// Resolves an action name of the plan's task (`pick_2`) or a kind (`pick`) to the kind
    /// whose Detector judges it; an unknown name, or a kind without a Detector, is an error.
    pub fn action_kind(&self, action: &str) -> Result<ActionKind> {
        let m = &self.manifest;
        if let Some(a) = m.actions.iter().find(|a| a.name == action) {
            return Ok(a.kind);
        }
        let kind = ActionKind::from_label(action).ok_or_else(|| PlanError::InvalidArgument {
            what: "action".into(),
            problem: format!(
                "`{action}` is neither an action of task `{}` ({}) nor an action kind",
                m.task.name,
                m.actions
                    .iter()
                    .map(|a| a.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })?;
        self.detector(kind).ok_or_else(|| PlanError::UnknownKind {
            context: "plan".into(),
            what: "detector".into(),
            kind: kind.label().into(),
            available: crate::checks::kinds_list(self.detectors.detectors().keys()),
        })?;
        Ok(kind)
    }

    /// The Detector of an action kind (`Detector_move` serves every move of the plan).
    pub fn detector(&self, kind: ActionKind) -> Option<&Detector> {
        self.detectors.get(kind)
    }

    /// All detectors, as the executor's checker.
    pub fn detectors(&self) -> &DetectorSet {
        &self.detectors
    }

    /// The controllers.
    pub fn controllers(&self) -> &Controllers {
        &self.controllers
    }

    /// Errors unless every action kind of `task` has a detector and a controller.
    pub fn check_task(&self, task: &Task) -> Result<()> {
        for k in kinds_of(task) {
            if self.detectors.get(k).is_none() {
                return Err(PlanError::UnknownKind {
                    context: format!("task `{}`", task.name),
                    what: "detector".into(),
                    kind: k.label().into(),
                    available: self
                        .detectors
                        .detectors()
                        .keys()
                        .map(|k| k.label())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
        }
        self.controllers.check_task(task)
    }

    /// A plan for a longer `task` reusing this plan's per-kind controllers and detectors (paper
    /// section 4.5: `Detector_move` serves `move_1` and `move_2`), without retraining.
    pub fn compose(&self, task: &Task, source: &str) -> Result<Self> {
        self.check_task(task)?;
        let used = kinds_of(task);
        let detectors: BTreeMap<ActionKind, Detector> = self
            .detectors
            .detectors()
            .iter()
            .filter(|(k, _)| used.contains(k))
            .map(|(k, d)| (*k, d.clone()))
            .collect();
        let mut prov = self.manifest.provenance.clone();
        prov.composed_from = Some(source.to_string());
        prov.notes.push(format!(
            "composed for task `{}` from the plan of task `{}` without retraining",
            task.name, self.manifest.task.name
        ));
        let plan = Self::new(
            task.clone(),
            detectors,
            self.controllers.clone(),
            self.manifest.object_perception,
            prov,
        )?;
        let monitors: BTreeMap<ActionKind, Detector> = self
            .detectors
            .monitors()
            .iter()
            .filter(|(k, _)| used.contains(k))
            .map(|(k, d)| (*k, d.clone()))
            .collect();
        match self.manifest.monitor_window_s {
            Some(w) if !monitors.is_empty() => plan.with_monitors(monitors, w),
            _ => Ok(plan),
        }
    }

    /// Writes the bundle to `dir` atomically (a temporary sibling folder renamed into place).
    /// An existing `dir` is replaced only if it is a plan bundle (holds plan.json) or empty.
    pub fn save(&self, dir: &Path) -> Result<()> {
        check_plan_out(dir)?;
        let parent = match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent).map_err(io(&parent))?;
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .ok_or_else(|| PlanError::InvalidArgument {
                what: "output folder".into(),
                problem: format!("{} has no folder name", dir.display()),
            })?;
        remove_stale_siblings(&parent, &name);
        let pid = std::process::id();
        let staged = planguard_util::StagedDir::new(
            dir,
            parent.join(format!(".{name}.tmp-{pid}")),
            parent.join(format!(".{name}.old-{pid}")),
        )?;
        std::fs::create_dir_all(staged.path()).map_err(io(staged.path()))?;
        self.write_into(staged.path())?;
        Ok(staged.commit()?)
    }

    fn write_into(&self, dir: &Path) -> Result<()> {
        let mut files = BTreeMap::new();
        if let Controllers::Learned(c) = &self.controllers {
            let p = dir.join(CONTROLLERS_FILE);
            let text = c.to_json_string();
            std::fs::write(&p, text.as_bytes()).map_err(io(&p))?;
            files.insert(CONTROLLERS_FILE.to_string(), fnv1a64(text.as_bytes()));
        }
        let all = self
            .detectors
            .detectors()
            .iter()
            .map(|(k, d)| (DETECTORS_DIR, k, d))
            .chain(
                self.detectors
                    .monitors()
                    .iter()
                    .map(|(k, d)| (MONITORS_DIR, k, d)),
            );
        for (folder, k, d) in all {
            let rel = format!("{folder}/{k}");
            let ddir = dir.join(&rel);
            save_detector(d, &ddir)
                .map_err(|e| PlanError::nn(format!("saving detector `{k}`"), e))?;
            let mut names: Vec<String> = std::fs::read_dir(&ddir)
                .map_err(io(&ddir))?
                .filter_map(|e| e.ok())
                .filter(|e| e.path().is_file())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .collect();
            names.sort();
            for n in names {
                let p = ddir.join(&n);
                let bytes = std::fs::read(&p).map_err(io(&p))?;
                files.insert(format!("{rel}/{n}"), fnv1a64(&bytes));
            }
        }
        let mut m = self.manifest.clone();
        m.files = files;
        m.checksum = Some(manifest_checksum(&m)?);
        let text = serde_json::to_string_pretty(&m).map_err(|e| {
            PlanError::format(dir.join(PLAN_FILE), format!("cannot serialise: {e}"))
        })?;
        let p = dir.join(PLAN_FILE);
        std::fs::write(&p, text).map_err(io(&p))
    }

    /// Reads and checks a bundle: format and version, every listed file present with its
    /// checksum, the feature layout against the world's, the detectors against the layout, the
    /// controllers against the task.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref();
        let mpath = dir.join(PLAN_FILE);
        let m = read_manifest(&mpath)?;
        check_files(&m, dir, &mpath)?;
        let detectors = load_detectors(&m, dir, &mpath)?;
        let controllers = match &m.controllers {
            ControllerRef::Scripted { params } => Controllers::Scripted(params.clone()),
            ControllerRef::Learned { file } => {
                if !m.files.contains_key(file) {
                    return Err(PlanError::format(
                        &mpath,
                        format!("controllers file {file} has no checksum"),
                    ));
                }
                let p = dir.join(file);
                let c = LearnedControllers::load_json(&p)
                    .map_err(|e| PlanError::controllers(format!("loading {}", p.display()), e))?;
                Controllers::Learned(Arc::new(c))
            }
        };
        let monitors = load_monitors(&m, dir, &mpath)?;
        let set = DetectorSet::new(detectors)?.with_monitors(monitors)?;
        let plan = Self {
            manifest: m,
            detectors: set,
            controllers,
        };
        plan.check_task(&plan.manifest.task.clone())?;
        Ok(plan)
    }

    /// A readable description (for `planguard plan show`).
    pub fn describe(&self) -> String {
        use std::fmt::Write as _;
        let m = &self.manifest;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "failure-aware plan for task `{}` ({} actions, format {} v{})",
            m.task.name,
            m.actions.len(),
            m.format,
            m.version
        );
        let _ = writeln!(s, "\n  #  action        kind       target    controller                detector (threshold)");
        for (i, a) in m.actions.iter().enumerate() {
            let _ = writeln!(
                s,
                "  {:<2} {:<13} {:<10} {:<9} {:<25} {} ({:.2})",
                i + 1,
                a.name,
                a.kind.label(),
                a.target,
                a.controller,
                a.detector,
                m.thresholds
                    .get(a.kind.label())
                    .copied()
                    .unwrap_or(f64::NAN)
            );
        }
        let _ = writeln!(
            s,
            "\n  detectors read {} state features (object perception: {}), windows of {} steps",
            m.features.len(),
            m.object_perception,
            m.window_len
        );
        let _ = writeln!(s, "  detector view: {}", describe_view(&m.detector_view));
        for (k, d) in self.detectors.detectors() {
            let c = &d.model().config;
            let _ = writeln!(
                s,
                "    Detector_{k}: transformer d_model {} heads {} layers {} ff {}",
                c.d_model, c.heads, c.layers, c.ff_dim
            );
        }
        for (k, d) in self.detectors.monitors() {
            let _ = writeln!(
                s,
                "    online monitor {k}: threshold {:.2}, windows of the last {} s",
                d.threshold,
                m.monitor_window_s.unwrap_or(f64::NAN)
            );
        }
        let ctrl = match &m.controllers {
            ControllerRef::Learned { file } => format!("learned DMPs in {file}"),
            ControllerRef::Scripted { .. } => "scripted skills (no learned controllers)".into(),
        };
        let _ = writeln!(s, "  controllers: {ctrl}");
        let p = &m.provenance;
        let _ = writeln!(s, "\n  provenance (planguard {}):", p.tool_version);
        for (k, v) in &p.datasets {
            let _ = writeln!(s, "    dataset {k}: {v}");
        }
        for (k, v) in &p.seeds {
            let _ = writeln!(s, "    seed {k}: {v}");
        }
        if let Some(n) = p.learning["demos_used"].as_u64() {
            let failed = p.learning["failed_demos_used"].as_u64().unwrap_or(0);
            let _ = writeln!(
                s,
                "    learned from {n} successful demos and {failed} failed demo attempts"
            );
        }
        if let Some(curves) = p.learning["curves"].as_object() {
            for (k, c) in curves {
                if let (Some(step), Some(b)) =
                    (c["chosen_step"].as_u64(), c["balanced_accuracy"].as_array())
                {
                    if let Some(acc) = b.get(step as usize).and_then(|v| v.as_f64()) {
                        let _ = writeln!(
                            s,
                            "    Detector_{k}: fine-tuning step {step} kept, held-out balanced accuracy {acc:.3}"
                        );
                    }
                }
            }
        }
        for (k, v) in &p.timings_s {
            let _ = writeln!(s, "    time {k}: {v:.1} s");
        }
        if let Some(c) = &p.composed_from {
            let _ = writeln!(s, "    composed from: {c}");
        }
        for n in &p.notes {
            let _ = writeln!(s, "    note: {n}");
        }
        let _ = writeln!(s, "\n  files ({} checksummed, FNV-1a 64):", m.files.len());
        for (f, h) in &m.files {
            let _ = writeln!(s, "    {h}  {f}");
        }
        s
    }
}

/// The one view all `detectors` share, by feature name.
fn common_view<'a>(
    detectors: impl Iterator<Item = (&'a ActionKind, &'a Detector)>,
    features: &[String],
) -> Result<DetectorViewSpec> {
    let mut first: Option<(ActionKind, DetectorViewSpec)> = None;
    for (k, d) in detectors {
        let spec = DetectorViewSpec::of(d.view(), features)?;
        match &first {
            None => first = Some((*k, spec)),
            Some((k0, s0)) if *s0 != spec => {
                return Err(PlanError::FeatureLayout {
                    context: format!("detector `{k}`"),
                    message: format!(
                        "it reads the view {}, detector `{k0}` {}",
                        describe_view(&spec),
                        describe_view(s0)
                    ),
                })
            }
            _ => {}
        }
    }
    Ok(first.map(|(_, s)| s).unwrap_or_default())
}

/// Errors unless the loaded detector in `dir` reads the view plan.json records.
fn check_view(d: &Detector, m: &PlanManifest, dir: &Path) -> Result<()> {
    let found = DetectorViewSpec::of(d.view(), &m.features)?;
    if found != m.detector_view {
        return Err(PlanError::FeatureLayout {
            context: dir.display().to_string(),
            message: format!(
                "the detector reads the view {}, plan.json says {}",
                describe_view(&found),
                describe_view(&m.detector_view)
            ),
        });
    }
    Ok(())
}

/// `raw` or `relative to the window's end: a, b, c`.
fn describe_view(v: &DetectorViewSpec) -> String {
    if v.is_raw() {
        return "raw (absolute features)".into();
    }
    let mut parts = Vec::new();
    if !v.relative_to_window_end.is_empty() {
        parts.push(format!(
            "relative to the window's end: {}",
            v.relative_to_window_end.join(", ")
        ));
    }
    if !v.dropped.is_empty() {
        parts.push(format!("not seen: {}", v.dropped.join(", ")));
    }
    if !v.appended.is_empty() {
        parts.push(format!("plus the action's goal: {}", v.appended.join(", ")));
    }
    parts.join("; ")
}

fn planguard_nn_window(set: &DetectorSet) -> usize {
    use crate::checks::ActionChecker;
    set.window_len()
}
