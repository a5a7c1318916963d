//! The learned controllers of a plan: configuration, fitting, the versioned JSON file and the
//! [`ControllerFactory`] the simulator's runner uses.

use super::arm::{ArmController, ArmModel, ObjectKind};
use super::base::{BaseController, BaseModel};
use super::config::ControllersConfig;
use super::error::{ControllersError, Result};
use super::fragments::{ActionFragment, FragmentSet};
use super::grip::{learned_grip_effort, GripEstimate, GripServo};
use planguard_dmp::Dmp;
use planguard_sim::{
    ActionController, ActionKind, ActionTargets, ControlOutput, ControllerFactory, EpisodeDraw,
    Observation, RobotCommand, RobotModel, Task, STOW_ARM, WORK_TORSO,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// The `format` tag of a controllers file.
pub const CONTROLLERS_FORMAT: &str = "planguard-controllers";
/// The version of the controllers file format this code reads and writes. Version 2: the
/// doorway segments are fitted in frames along the crossing (version 1 fitted the inside
/// waypoint's segment in a frame looking at the approach pose; such files would run wrongly,
/// so they are refused: refit them).
pub const CONTROLLERS_VERSION: u64 = 2;

/// The learned controller of one action label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
#[allow(clippy::large_enum_variant)] // one per action label, never in hot collections
pub enum LearnedController {
    /// A base action (`move`, `transport`).
    Base(BaseModel),
    /// An arm action (`pick`, `place`).
    Arm(ArmModel),
}

/// Which kind of controller an action kind gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionModelKind {
    /// Base-pose DMP segments.
    Base,
    /// Joint DMP phases relative to an object.
    Arm(ObjectKind),
}

impl ActionModelKind {
    /// The controller kind of an action label (`move`, `pick`, `transport`, `place`).
    pub fn of_label(label: &str) -> Option<Self> {
        match label {
            "move" | "transport" => Some(Self::Base),
            "pick" => Some(Self::Arm(ObjectKind::Cube)),
            "place" => Some(Self::Arm(ObjectKind::PlacePoint)),
            _ => None,
        }
    }
}

/// One controller per action label, learned from demonstration fragments; saved as versioned
/// JSON (`{"format": "planguard-controllers", "version": 1, ...}`), embedded in plan bundles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedControllers {
    /// The configuration they were learned (and are run) with.
    pub config: ControllersConfig,
    /// Controllers by action label.
    pub actions: BTreeMap<String, LearnedController>,
    /// Fragments used per label.
    pub fragments_used: BTreeMap<String, usize>,
    /// The demos' holding effort (N, as the finger effort sensors read), to which
    /// [`LearnedFactory`] servos every close command ([`crate::GripServo`]); `None` runs the
    /// learned forces as they are (grip feedback off, a fixed grip force, demos without effort
    /// readings, or a file written before the feedback existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grip_effort: Option<f64>,
}

#[derive(Serialize)]
struct FileOut<'a> {
    format: &'a str,
    version: u64,
    #[serde(flatten)]
    body: &'a LearnedControllers,
}

impl LearnedControllers {
    /// Fits a controller for every label of `fragments` (an empty list for a label is an
    /// error; an unknown label is an error). `model` gives the forward kinematics of the demos.
    pub fn fit(
        fragments: &FragmentSet,
        model: &RobotModel,
        cfg: &ControllersConfig,
    ) -> Result<Self> {
        cfg.validate()?;
        if fragments.is_empty() {
            return Err(ControllersError::NoFragments {
                action: "any".into(),
            });
        }
        let mut actions = BTreeMap::new();
        let mut used = BTreeMap::new();
        for (label, frags) in fragments {
            let c = Self::fit_one(label, frags, model, cfg)?;
            let skipped = match &c {
                LearnedController::Arm(a) => a.skipped.len(),
                LearnedController::Base(b) => b.skipped.len(),
            };
            actions.insert(label.clone(), c);
            used.insert(label.clone(), frags.len() - skipped);
        }
        Ok(Self {
            config: cfg.clone(),
            actions,
            fragments_used: used,
            grip_effort: learned_grip_effort(fragments.values().flatten(), cfg),
        })
    }

    /// Fits the controller of one label.
    pub fn fit_one(
        label: &str,
        frags: &[ActionFragment],
        model: &RobotModel,
        cfg: &ControllersConfig,
    ) -> Result<LearnedController> {
        if frags.is_empty() {
            return Err(ControllersError::NoFragments {
                action: label.to_string(),
            });
        }
        match ActionModelKind::of_label(label) {
            Some(ActionModelKind::Base) => {
                Ok(LearnedController::Base(BaseModel::fit(label, frags, cfg)?))
            }
            Some(ActionModelKind::Arm(o)) => Ok(LearnedController::Arm(ArmModel::fit(
                label, o, frags, model, cfg,
            )?)),
            None => Err(ControllersError::UnknownAction {
                label: label.to_string(),
                learned: "move, pick, transport, place".into(),
            }),
        }
    }

    /// Errors unless every action of `task` has a controller (and vice versa `fragments` must
    /// be given for each of its labels when fitting).
    pub fn check_task(&self, task: &Task) -> Result<()> {
        for a in &task.actions {
            let l = a.kind.label();
            if !self.actions.contains_key(l) {
                return Err(ControllersError::UnknownAction {
                    label: l.to_string(),
                    learned: self.actions.keys().cloned().collect::<Vec<_>>().join(", "),
                });
            }
        }
        Ok(())
    }

    /// The file text (pretty JSON; floats in shortest round-trip form, so a load gives the
    /// same bits back).
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(&FileOut {
            format: CONTROLLERS_FORMAT,
            version: CONTROLLERS_VERSION,
            body: self,
        })
        .expect("controllers always serialise")
    }

    /// Parses file text (`source` names the file in errors) and validates every DMP.
    pub fn from_json_str(text: &str, source: &Path) -> Result<Self> {
        let path = source.to_path_buf();
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| ControllersError::Parse {
                path: path.clone(),
                message: format!("not JSON: {e}"),
            })?;
        let fmt = v.get("format").and_then(|f| f.as_str());
        if fmt != Some(CONTROLLERS_FORMAT) {
            return Err(ControllersError::Format {
                path,
                message: format!(
                    "format is {}, expected \"{CONTROLLERS_FORMAT}\"",
                    v.get("format").map_or("missing".into(), |f| f.to_string())
                ),
            });
        }
        match v.get("version").and_then(|x| x.as_u64()) {
            Some(CONTROLLERS_VERSION) => {}
            other => {
                return Err(ControllersError::Format {
                    path,
                    message: format!(
                        "version {}, this build reads version {CONTROLLERS_VERSION}",
                        other.map_or("missing".into(), |o| o.to_string())
                    ),
                })
            }
        }
        let mut body = v;
        if let Some(o) = body.as_object_mut() {
            o.remove("format");
            o.remove("version");
        }
        let c: LearnedControllers =
            serde_json::from_value(body).map_err(|e| ControllersError::Parse {
                path: path.clone(),
                message: e.to_string(),
            })?;
        c.config.validate().map_err(|e| ControllersError::Parse {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let src = path.display().to_string();
        for (label, a) in &c.actions {
            let dmps: Vec<&Dmp> = match a {
                LearnedController::Base(b) => b
                    .segments
                    .iter()
                    .chain(&b.reverse_segments)
                    .map(|s| &s.dmp)
                    .chain(std::iter::once(&b.arm))
                    .collect(),
                LearnedController::Arm(m) => m.phases.iter().map(|p| &p.dmp).collect(),
            };
            if dmps.is_empty() {
                return Err(ControllersError::Parse {
                    path: path.clone(),
                    message: format!("action `{label}` has no DMP"),
                });
            }
            for d in dmps {
                d.validate(&src).map_err(|e| ControllersError::Parse {
                    path: path.clone(),
                    message: format!("action `{label}`: {e}"),
                })?;
            }
            match a {
                LearnedController::Base(b)
                    if b.arm.dof() != 8
                        || b.segments
                            .iter()
                            .chain(&b.reverse_segments)
                            .any(|s| s.dmp.dof() != 3) =>
                {
                    return Err(ControllersError::Parse {
                        path: path.clone(),
                        message: format!(
                            "action `{label}`: base DMPs need 3 DoFs and the arm DMP 8"
                        ),
                    })
                }
                LearnedController::Arm(m) if m.phases.iter().any(|p| p.dmp.dof() != 8) => {
                    return Err(ControllersError::Parse {
                        path: path.clone(),
                        message: format!("action `{label}`: arm phase DMPs need 8 DoFs"),
                    })
                }
                _ => {}
            }
        }
        Ok(c)
    }

    /// Writes the file atomically (temporary file, then rename; the temporary file is removed
    /// if either fails).
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        planguard_util::write_atomic(path, self.to_json_string().as_bytes()).map_err(|e| {
            ControllersError::Io {
                path: e.path().to_path_buf(),
                source: e.into_io(),
            }
        })
    }

    /// Reads and validates a file.
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ControllersError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_str(&text, path)
    }

    /// Every learned base route as `(enters_room, segments)`: the action `label`'s own
    /// (reversed) route first, then the other base actions' in label order. A base controller
    /// runs one of them when its own demos crossed the doorway otherwise than its route needs.
    pub fn base_routes(&self, label: &str) -> Vec<(Option<bool>, Vec<super::base::BaseSegment>)> {
        let own = self.actions.get_key_value(label);
        own.into_iter()
            .chain(self.actions.iter().filter(|(l, _)| l.as_str() != label))
            .filter_map(|(_, c)| match c {
                LearnedController::Base(b) => Some(b.routes()),
                LearnedController::Arm(_) => None,
            })
            .flatten()
            .collect()
    }

    /// The controller of action `kind` as a boxed [`ActionController`] (a controller that stops
    /// at once if the label was not learned; use [`LearnedControllers::check_task`] first).
    pub fn controller(
        &self,
        kind: ActionKind,
        robot: &RobotModel,
        draw: &EpisodeDraw,
        dt: f64,
    ) -> Box<dyn ActionController> {
        match self.actions.get(kind.label()) {
            Some(LearnedController::Base(b)) => Box::new(
                BaseController::new(b.clone(), self.config.clone(), draw.clone(), dt)
                    .with_routes(self.base_routes(kind.label())),
            ),
            Some(LearnedController::Arm(a)) => Box::new(ArmController::new(
                a.clone(),
                robot.clone(),
                self.config.clone(),
                dt,
            )),
            None => Box::new(Missing),
        }
    }
}

/// Stands still and reports done at once: the action has no learned controller.
struct Missing;

impl ActionController for Missing {
    fn start(&mut self, _obs: &Observation, _targets: &ActionTargets) {}
    fn step(&mut self, obs: &Observation) -> ControlOutput {
        let _ = (STOW_ARM, WORK_TORSO);
        ControlOutput {
            command: RobotCommand::hold(obs.torso, obs.q),
            done: true,
        }
    }
}

/// Makes the learned controllers for the simulator's episode runner, in place of
/// [`planguard_sim::ScriptedFactory`]. Make one per execution: its controllers share the
/// execution's grip measurement ([`GripEstimate`]).
pub struct LearnedFactory {
    controllers: Arc<LearnedControllers>,
    robot: RobotModel,
    dt: f64,
    grip: GripEstimate,
    /// Recovery's grip factor for the controllers made from now on
    /// ([`ControllerFactory::set_grip_factor`]).
    grip_factor: f64,
}

impl LearnedFactory {
    /// A factory for `controllers` on `robot` at control period `dt` (s).
    pub fn new(controllers: Arc<LearnedControllers>, robot: RobotModel, dt: f64) -> Self {
        Self {
            controllers,
            robot,
            dt,
            grip: GripEstimate::new(),
            grip_factor: 1.0,
        }
    }

    /// The execution's grip measurement its controllers share (for a factory that makes some
    /// controllers itself and wraps them with [`LearnedControllers::with_grip_feedback`]).
    pub fn grip_estimate(&self) -> &GripEstimate {
        &self.grip
    }
}

impl LearnedControllers {
    /// `c` with its close commands servoed to the demos' holding effort, measuring into the
    /// execution's `grip`; `c` itself when the controllers have no holding effort.
    pub fn with_grip_feedback(
        &self,
        c: Box<dyn ActionController>,
        grip: &GripEstimate,
    ) -> Box<dyn ActionController> {
        self.with_grip_feedback_scaled(c, grip, 1.0)
    }

    /// [`Self::with_grip_feedback`] gripping `factor` times as firmly: both the learned force
    /// and the holding effort the servo aims at are scaled (recovery's firmer re-grasps).
    fn with_grip_feedback_scaled(
        &self,
        c: Box<dyn ActionController>,
        grip: &GripEstimate,
        factor: f64,
    ) -> Box<dyn ActionController> {
        match self.grip_effort {
            Some(target) => Box::new(GripServo::new(c, target, grip.clone()).scaled(factor)),
            None => c,
        }
    }
}

impl ControllerFactory for LearnedFactory {
    fn make(
        &mut self,
        _index: usize,
        targets: &ActionTargets,
        draw: &EpisodeDraw,
    ) -> Box<dyn ActionController> {
        let c = self
            .controllers
            .controller(targets.kind, &self.robot, draw, self.dt);
        self.controllers
            .with_grip_feedback_scaled(c, &self.grip, self.grip_factor)
    }

    /// Done by the grip servo when the controllers have a holding effort (the servo then aims
    /// at `factor` times it and measures the force it really commands); without one, the
    /// caller scales the commands as for any controller.
    fn set_grip_factor(&mut self, factor: f64) -> bool {
        self.grip_factor = factor;
        self.controllers.grip_effort.is_some()
    }
}
