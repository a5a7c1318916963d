//! Which controllers a plan runs: the learned DMPs or the scripted skills.

use std::sync::Arc;

use planguard_sim::{ControllerFactory, RobotModel, ScriptedFactory, SkillParams, Task};

use crate::error::{PlanError, Result};
use planguard_controllers::{LearnedControllers, LearnedFactory};

/// The controllers of a plan: the learned DMPs, or the scripted skills (debugging, and plans
/// learned before the controllers existed; the bundle says which).
#[derive(Debug, Clone)]
pub enum Controllers {
    /// The simulator's scripted skills with these parameters, unperturbed.
    Scripted(SkillParams),
    /// One learned DMP controller per action kind.
    Learned(Arc<LearnedControllers>),
}

impl Controllers {
    /// The controller factory of one execution.
    pub fn factory(&self, robot: &RobotModel, seed: u64, dt: f64) -> Box<dyn ControllerFactory> {
        match self {
            Controllers::Scripted(p) => Box::new(ScriptedFactory::new(
                robot.clone(),
                p.clone(),
                0.0,
                seed,
                dt,
            )),
            Controllers::Learned(c) => Box::new(LearnedFactory::new(c.clone(), robot.clone(), dt)),
        }
    }

    /// Errors unless every action kind of `task` has a controller.
    pub fn check_task(&self, task: &Task) -> Result<()> {
        match self {
            Controllers::Scripted(_) => Ok(()),
            Controllers::Learned(c) => {
                for a in &task.actions {
                    if !c.actions.contains_key(a.kind.label()) {
                        return Err(PlanError::UnknownKind {
                            context: format!("task `{}`", task.name),
                            what: "controller".into(),
                            kind: a.kind.label().into(),
                            available: c.actions.keys().cloned().collect::<Vec<_>>().join(", "),
                        });
                    }
                }
                Ok(())
            }
        }
    }
}
