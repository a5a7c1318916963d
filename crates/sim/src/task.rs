//! Task files (TOML): the action sequence of a plan, each action naming a scene object.

use crate::error::{Result, SimError};
use crate::scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The four action kinds of the paper's pick-and-place plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionKind {
    /// Drive the base to a table (arm stowed).
    Move,
    /// Top-down pick of a cube from the table in front.
    Pick,
    /// Drive to a table while holding the cube.
    Transport,
    /// Put the held cube on the table in front and release it.
    Place,
}

impl ActionKind {
    /// All kinds, in plan order.
    pub const ALL: [ActionKind; 4] = [
        ActionKind::Move,
        ActionKind::Pick,
        ActionKind::Transport,
        ActionKind::Place,
    ];

    /// The label used in datasets and tables (`move`, `pick`, ...).
    pub fn label(self) -> &'static str {
        match self {
            ActionKind::Move => "move",
            ActionKind::Pick => "pick",
            ActionKind::Transport => "transport",
            ActionKind::Place => "place",
        }
    }

    /// The kind whose [`label`](Self::label) is `label`, if any.
    pub fn from_label(label: &str) -> Option<ActionKind> {
        ActionKind::ALL.into_iter().find(|k| k.label() == label)
    }

    /// Whether the target must be a table (else a cube).
    pub fn targets_table(self) -> bool {
        !matches!(self, ActionKind::Pick)
    }
}

impl std::fmt::Display for ActionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// One action of a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// What to do.
    pub kind: ActionKind,
    /// The scene object it acts on (a table for move/transport/place, a cube for pick).
    pub target: String,
    /// A unique name (defaults to the kind's label, e.g. `move`; `move_2` in longer tasks).
    #[serde(default)]
    pub name: Option<String>,
    /// For `place`: offset of the place point from its default, in the map frame (m).
    #[serde(default)]
    pub offset: Option<[f64; 2]>,
}

impl ActionSpec {
    /// The action's display name.
    pub fn display_name(&self) -> String {
        self.name
            .clone()
            .unwrap_or_else(|| self.kind.label().to_string())
    }
}

/// A task: the action sequence a plan executes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    /// Task name.
    pub name: String,
    /// The actions in order.
    pub actions: Vec<ActionSpec>,
    /// The file the task came from.
    #[serde(skip)]
    pub path: PathBuf,
}

impl Task {
    /// Reads a task file (syntax only; call [`Task::validate`] or use [`Task::load_for`] to check
    /// object names against a scenario).
    pub fn load(path: impl AsRef<Path>) -> Result<Task> {
        let path = path.as_ref();
        // A shipped asset's relative path falls back to the built-in copy (crate::assets).
        let text = crate::assets::read_to_string(path).map_err(|err| SimError::Io {
            path: path.to_path_buf(),
            err,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Reads a task file and checks it against a scenario.
    pub fn load_for(path: impl AsRef<Path>, scenario: &Scenario) -> Result<Task> {
        let t = Self::load(path)?;
        t.validate(scenario)?;
        Ok(t)
    }

    /// Parses task TOML (`path` only names it in messages).
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Task> {
        let mut t: Task = toml::from_str(text).map_err(|e| SimError::toml(path, text, &e))?;
        t.path = path.to_path_buf();
        if t.actions.is_empty() {
            return Err(SimError::Invalid {
                path: path.to_path_buf(),
                field: "actions".into(),
                message: "the task has no actions".into(),
            });
        }
        // A name given to an action must tell it apart: reports, traces and recovery notes name
        // actions by it. (Unnamed actions of one kind share the kind's label, as in the paper's
        // four-step task.)
        for (j, b) in t.actions.iter().enumerate() {
            let name = b.display_name();
            let earlier = t.actions[..j]
                .iter()
                .position(|a| a.display_name() == name && (a.name.is_some() || b.name.is_some()));
            if let Some(i) = earlier {
                return Err(SimError::Invalid {
                    path: path.to_path_buf(),
                    field: format!("actions[{j}].name"),
                    message: format!(
                        "`{name}` is also the name of action {i}; give each action its own name"
                    ),
                });
            }
        }
        Ok(t)
    }

    /// Checks that every target names an object of the right type in the scenario.
    pub fn validate(&self, scenario: &Scenario) -> Result<()> {
        let known = scenario.object_names().join(", ");
        for (i, a) in self.actions.iter().enumerate() {
            let is_table = scenario.tables.iter().any(|t| t.name == a.target);
            let is_cube = scenario.cubes.iter().any(|c| c.name == a.target);
            let ok = if a.kind.targets_table() {
                is_table
            } else {
                is_cube
            };
            if !ok && (is_table || is_cube) {
                let needs = if is_table { "cube" } else { "table" };
                let candidates: Vec<&str> = if is_table {
                    scenario.cubes.iter().map(|c| c.name.as_str()).collect()
                } else {
                    scenario.tables.iter().map(|t| t.name.as_str()).collect()
                };
                return Err(SimError::WrongObjectKind {
                    path: self.path.clone(),
                    index: i,
                    action: a.display_name(),
                    name: a.target.clone(),
                    needs,
                    candidates: candidates.join(", "),
                });
            }
            if !ok {
                return Err(SimError::UnknownObject {
                    path: self.path.clone(),
                    index: i,
                    action: a.display_name(),
                    name: a.target.clone(),
                    known: known.clone(),
                });
            }
        }
        Ok(())
    }

    /// The action labels in order (e.g. `move, pick, transport, place`).
    pub fn labels(&self) -> Vec<String> {
        self.actions.iter().map(|a| a.display_name()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn asset(p: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../assets")
            .join(p)
    }

    #[test]
    fn shipped_tasks_validate() {
        let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
        let t = Task::load_for(asset("tasks/pick_place.toml"), &s).unwrap();
        assert_eq!(t.labels(), ["move", "pick", "transport", "place"]);
        let t2 = Task::load_for(asset("tasks/two_cubes.toml"), &s).unwrap();
        assert_eq!(t2.actions.len(), 8);
    }

    #[test]
    fn unknown_object_is_an_error_naming_file_and_object() {
        let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
        let t = Task::from_toml_str(
            "name = \"x\"\n[[actions]]\nkind = \"pick\"\ntarget = \"cube9\"\n",
            Path::new("t.toml"),
        )
        .unwrap();
        let e = t.validate(&s).unwrap_err().to_string();
        assert!(
            e.contains("t.toml") && e.contains("cube9") && e.contains("TableA"),
            "{e}"
        );
        // A pick of a table is also wrong, and says so (it said "unknown object").
        let t = Task::from_toml_str(
            "name = \"x\"\n[[actions]]\nkind = \"pick\"\ntarget = \"TableA\"\n",
            Path::new("t.toml"),
        )
        .unwrap();
        let e = t.validate(&s).unwrap_err().to_string();
        assert!(
            e.contains("t.toml") && e.contains("`TableA`, which is a table") && e.contains("cube1"),
            "{e}"
        );
        assert!(!e.contains("unknown"), "{e}");
    }

    #[test]
    fn a_name_given_twice_is_an_error_and_unnamed_actions_of_a_kind_are_not() {
        let twice = "name = \"x\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\nname = \"go\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableB\"\nname = \"go\"\n";
        let e = Task::from_toml_str(twice, Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("t.toml") && e.contains("`go`") && e.contains("action 0"),
            "{e}"
        );
        // A name that is another (unnamed) action's label is ambiguous too.
        let label = "name = \"x\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n[[actions]]\nkind = \"pick\"\ntarget = \"cube1\"\nname = \"move\"\n";
        assert!(Task::from_toml_str(label, Path::new("t.toml")).is_err());
        // Either way round: the named action first, the unnamed one of that label after it.
        let first = "name = \"x\"\n[[actions]]\nkind = \"pick\"\ntarget = \"cube1\"\nname = \"move\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n";
        assert!(Task::from_toml_str(first, Path::new("t.toml")).is_err());
        let unnamed = "name = \"x\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableB\"\n";
        assert!(Task::from_toml_str(unnamed, Path::new("t.toml")).is_ok());
    }

    #[test]
    fn unknown_action_kind_and_empty_task_are_errors() {
        let e = Task::from_toml_str(
            "name = \"x\"\n[[actions]]\nkind = \"fly\"\ntarget = \"TableA\"\n",
            Path::new("t.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("t.toml") && e.contains("fly"), "{e}");
        assert!(Task::from_toml_str("name = \"x\"\nactions = []\n", Path::new("t.toml")).is_err());
    }
}
