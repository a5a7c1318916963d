//! The world a command runs in: `--scenario`, `--task` and `--robot`, declared once and loaded
//! by one loader, so every command spells, defaults and reports them the same way.
//!
//! Most commands flatten [`WorldArgs`]. A command whose flags read differently in its `--help`
//! (another help line, another order, no default) declares its own small struct or field and
//! still loads through [`World::load`] or [`RobotArg::load`]; the loaders' errors (from
//! `planguard_sim`) name the file and what is wrong with it.

use std::path::{Path, PathBuf};

use clap::Args;
use planguard_sim::{RobotModel, Scenario, Task, DEFAULT_ROBOT};

/// The scenario most commands use unless told otherwise (the paper's SeR).
pub(crate) const DEFAULT_SCENARIO: &str = "assets/scenarios/ser.toml";
/// The task most commands use unless told otherwise (the paper's 4-step pick-and-place).
pub(crate) const DEFAULT_TASK: &str = "assets/tasks/pick_place.toml";

/// `--scenario`, `--task` and `--robot` with the usual defaults (SeR, pick-and-place, the Fetch):
/// flattened into every command that simulates a task in a scenario.
#[derive(Args, Debug, Clone)]
pub(crate) struct WorldArgs {
    /// Scenario file.
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    pub(crate) scenario: PathBuf,
    /// Task file.
    #[arg(long, default_value = DEFAULT_TASK)]
    pub(crate) task: PathBuf,
    #[command(flatten)]
    pub(crate) robot: RobotArg,
}

impl WorldArgs {
    /// Loads the three files (see [`World::load`]).
    pub(crate) fn load(&self) -> anyhow::Result<World> {
        World::load(&self.scenario, &self.task, &self.robot.robot)
    }
}

/// `--robot` alone (default: the Fetch), for commands that take no scenario and task or declare
/// those differently.
#[derive(Args, Debug, Clone)]
pub(crate) struct RobotArg {
    /// Robot description.
    #[arg(long, default_value = DEFAULT_ROBOT)]
    pub(crate) robot: PathBuf,
}

impl RobotArg {
    /// Loads the robot description (URDF); the error names the file.
    pub(crate) fn load(&self) -> anyhow::Result<RobotModel> {
        Ok(RobotModel::load(&self.robot)?)
    }
}

/// A loaded world: what a simulated episode needs besides its seed and settings.
#[derive(Debug, Clone)]
pub(crate) struct World {
    /// The scenario (rooms, tables, objects).
    pub(crate) scenario: Scenario,
    /// The task, checked against the scenario's object and place names.
    pub(crate) task: Task,
    /// The robot model.
    pub(crate) robot: RobotModel,
}

impl World {
    /// Loads the scenario, then the task (checked against the scenario, so a task naming an
    /// object the scenario lacks is refused here), then the robot. The first failure is returned
    /// and names its file.
    pub(crate) fn load(scenario: &Path, task: &Path, robot: &Path) -> anyhow::Result<World> {
        let scenario = Scenario::load(scenario)?;
        let task = Task::load_for(task, &scenario)?;
        let robot = RobotModel::load(robot)?;
        Ok(World {
            scenario,
            task,
            robot,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Probe {
        #[command(flatten)]
        world: WorldArgs,
    }

    /// The assets live at the workspace root; tests run in the crate folder.
    fn root(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(rel)
    }

    #[test]
    fn defaults_are_ser_pick_place_and_the_fetch() {
        let p = Probe::try_parse_from(["probe"]).unwrap();
        assert_eq!(p.world.scenario, PathBuf::from(DEFAULT_SCENARIO));
        assert_eq!(p.world.task, PathBuf::from(DEFAULT_TASK));
        assert_eq!(p.world.robot.robot, PathBuf::from(DEFAULT_ROBOT));
        let p = Probe::try_parse_from(["probe", "--scenario", "s", "--task", "t", "--robot", "r"])
            .unwrap();
        assert_eq!(
            (p.world.scenario, p.world.task, p.world.robot.robot),
            ("s".into(), "t".into(), "r".into())
        );
    }

    #[test]
    fn loads_the_default_world() {
        let w = World::load(
            &root(DEFAULT_SCENARIO),
            &root(DEFAULT_TASK),
            &root(DEFAULT_ROBOT),
        )
        .unwrap();
        assert!(!w.task.actions.is_empty());
        assert_eq!(
            w.robot.name,
            RobotModel::load(root(DEFAULT_ROBOT)).unwrap().name
        );
    }

    #[test]
    fn a_missing_file_is_named_in_the_error() {
        for (s, t, r, missing) in [
            ("nope/s.toml", DEFAULT_TASK, DEFAULT_ROBOT, "nope/s.toml"),
            (
                DEFAULT_SCENARIO,
                "nope/t.toml",
                DEFAULT_ROBOT,
                "nope/t.toml",
            ),
            (DEFAULT_SCENARIO, DEFAULT_TASK, "nope/r.urdf", "nope/r.urdf"),
        ] {
            let err = World::load(&root(s), &root(t), &root(r)).unwrap_err();
            let msg = format!("{err:#}");
            assert!(msg.contains(missing), "{msg}");
        }
        let err = RobotArg {
            robot: root("nope/r.urdf"),
        }
        .load()
        .unwrap_err();
        assert!(format!("{err:#}").contains("nope/r.urdf"));
    }
}
