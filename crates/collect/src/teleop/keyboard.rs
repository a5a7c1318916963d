//! Keyboard teleoperation: a person drives the simulated robot from a terminal and saves the
//! recording as a demonstration with their verdict.
//!
//! The input handling is independent of any terminal library: keys arrive as [`Key`] values
//! from a [`KeySource`] (the CLI's crossterm reader, or a scripted sequence in tests), are mapped
//! to remote-controller buttons ([`Input`], [`map_key`]) and applied by a [`KeyboardSession`];
//! [`run_keyboard`] is the loop both use, drawing the status screen with plain ANSI sequences on
//! any `Write`.
//!
//! Keys: arrows or WASD change the base speed and turn levels (space stops the base); 1-7 pick an
//! arm joint and `+`/`-` move it (hold the key to keep moving); `u`/`j` raise/lower the torso;
//! `o`/`c` open/close the gripper; `n` marks the end of the current action (so the recording has
//! true labels); `f` finishes and asks for the verdict (`y`/`n`); `q` or Esc quits without
//! saving.

use std::io::Write;

use planguard_data::{DemoVerdict, Episode, EpisodeKind};
use planguard_sim::{
    ActionMonitor, ActionRecord, ActionTargets, EpisodeConfig, EpisodeRecord, FeatureLayout,
    GripperCommand, Observation, RobotCommand, RobotModel, Scenario, Support, Task, Truth, World,
    STOW_ARM, WORK_TORSO,
};

use crate::episode::{dataset_info, record_to_episode, RecordSource};
use crate::error::{CollectError, Result};

/// A key press, independent of the terminal library.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    /// A printable character.
    Char(char),
    /// Arrow up.
    Up,
    /// Arrow down.
    Down,
    /// Arrow left.
    Left,
    /// Arrow right.
    Right,
    /// Enter.
    Enter,
    /// Escape.
    Esc,
    /// Tab.
    Tab,
}

/// A remote-controller button.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// Base speed level up (forward).
    Faster,
    /// Base speed level down (towards reverse).
    Slower,
    /// Turn level to the left.
    TurnLeft,
    /// Turn level to the right.
    TurnRight,
    /// Stop the base.
    StopBase,
    /// Select arm joint 0..7.
    SelectJoint(usize),
    /// Move the selected joint in the positive direction.
    JointPlus,
    /// Move the selected joint in the negative direction.
    JointMinus,
    /// Raise the torso.
    TorsoUp,
    /// Lower the torso.
    TorsoDown,
    /// Open the gripper.
    GripOpen,
    /// Close the gripper.
    GripClose,
    /// End the current action; the next one begins.
    NextAction,
    /// Finish the demo (asks for the verdict).
    Finish,
    /// Yes (at the verdict prompt).
    Yes,
    /// No (at the verdict prompt).
    No,
    /// Quit without saving.
    Quit,
}

/// The key bindings (see the module documentation).
pub fn map_key(key: Key) -> Option<Input> {
    Some(match key {
        Key::Up | Key::Char('w') | Key::Char('W') => Input::Faster,
        Key::Down | Key::Char('s') | Key::Char('S') => Input::Slower,
        Key::Left | Key::Char('a') | Key::Char('A') => Input::TurnLeft,
        Key::Right | Key::Char('d') | Key::Char('D') => Input::TurnRight,
        Key::Char(' ') => Input::StopBase,
        Key::Char(c @ '1'..='7') => Input::SelectJoint(c as usize - '1' as usize),
        Key::Char('+') | Key::Char('=') | Key::Char(']') => Input::JointPlus,
        Key::Char('-') | Key::Char('_') | Key::Char('[') => Input::JointMinus,
        Key::Char('u') => Input::TorsoUp,
        Key::Char('j') => Input::TorsoDown,
        Key::Char('o') => Input::GripOpen,
        Key::Char('c') => Input::GripClose,
        Key::Char('n') | Key::Tab => Input::NextAction,
        Key::Char('f') | Key::Enter => Input::Finish,
        Key::Char('y') | Key::Char('Y') => Input::Yes,
        Key::Char('N') | Key::Char('x') => Input::No,
        Key::Char('q') | Key::Esc => Input::Quit,
        _ => return None,
    })
}

/// Base speed per level (m/s): level -1 is a slow reverse.
pub const SPEED_LEVELS: [f64; 5] = [-0.1, 0.0, 0.1, 0.25, 0.5];
/// Turn rate per level (rad/s), levels -2..=2.
pub const TURN_LEVELS: [f64; 5] = [-0.6, -0.25, 0.0, 0.25, 0.6];
/// Joint motion per key press (rad); a held key repeats.
pub const JOINT_STEP: f64 = 0.04;
/// Torso motion per key press (m).
pub const TORSO_STEP: f64 = 0.02;
/// Grip force of the close key (N).
pub const KEY_GRIP_FORCE: f64 = 20.0;

/// Where the session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionPhase {
    /// The person is driving.
    Running,
    /// `f` was pressed: waiting for `y` or `n`.
    AskVerdict,
    /// Finished with the person's verdict: save.
    Saved(DemoVerdict),
    /// Quit without saving.
    Discarded,
}

/// One keyboard demonstration in progress: the world, the remote's state and the recording.
pub struct KeyboardSession {
    world: World,
    model: RobotModel,
    task: Task,
    cfg: EpisodeConfig,
    layout: FeatureLayout,
    scenario_name: String,
    obs: Observation,
    truth: Truth,
    speed_level: usize,
    turn_level: usize,
    arm: [f64; 7],
    torso: f64,
    gripper: GripperCommand,
    joint: usize,
    action: usize,
    targets: ActionTargets,
    monitor: ActionMonitor,
    action_start: (usize, f64),
    rec: EpisodeRecord,
    phase: SessionPhase,
    message: String,
}

impl KeyboardSession {
    /// Starts a session in the world drawn from `scenario` with `seed`, for `task`.
    pub fn new(
        model: &RobotModel,
        scenario: &Scenario,
        task: &Task,
        seed: u64,
        cfg: &EpisodeConfig,
    ) -> Result<Self> {
        task.validate(scenario)?;
        let draw = scenario.draw(seed);
        let mut world = World::new(model.clone(), draw.clone(), cfg.world.clone())?;
        let layout = world.layout().clone();
        let obs = world.observe();
        let truth = world.truth();
        let targets = ActionTargets::compute(task, 0, &draw, model, &cfg.skills);
        let monitor = ActionMonitor::begin(&targets, &draw, &truth, cfg.tolerances.clone());
        let rec = EpisodeRecord::empty(draw, task, &layout);
        Ok(KeyboardSession {
            world,
            model: model.clone(),
            task: task.clone(),
            cfg: cfg.clone(),
            layout,
            scenario_name: scenario.name.clone(),
            obs,
            truth,
            speed_level: 1,
            turn_level: 2,
            arm: STOW_ARM,
            torso: WORK_TORSO,
            gripper: GripperCommand::Open,
            joint: 0,
            action: 0,
            targets,
            monitor,
            action_start: (0, 0.0),
            rec,
            phase: SessionPhase::Running,
            message: "demonstrate the task; press n at the end of each action, f when done".into(),
        })
    }

    /// Where the session is.
    pub fn phase(&self) -> SessionPhase {
        self.phase
    }

    /// The index of the action being demonstrated.
    pub fn action(&self) -> usize {
        self.action
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.world.time()
    }

    /// The command the remote sends now.
    pub fn command(&self) -> RobotCommand {
        RobotCommand {
            base_v: SPEED_LEVELS[self.speed_level],
            base_omega: TURN_LEVELS[self.turn_level],
            torso: self.torso,
            arm: self.arm,
            arm_velocity: None,
            gripper: self.gripper,
        }
    }

    /// Applies one button press.
    pub fn handle(&mut self, input: Input) {
        if self.phase == SessionPhase::AskVerdict {
            match input {
                Input::Yes => self.phase = SessionPhase::Saved(DemoVerdict::Success),
                Input::No | Input::NextAction => {
                    self.phase = SessionPhase::Saved(DemoVerdict::Failure)
                }
                Input::Quit => self.phase = SessionPhase::Discarded,
                _ => self.message = "did the demo succeed? y = yes, N = no, q = discard".into(),
            }
            return;
        }
        if self.phase != SessionPhase::Running {
            return;
        }
        let joints = self.model.arm_joints();
        match input {
            Input::Faster => self.speed_level = (self.speed_level + 1).min(SPEED_LEVELS.len() - 1),
            Input::Slower => self.speed_level = self.speed_level.saturating_sub(1),
            Input::TurnLeft => self.turn_level = (self.turn_level + 1).min(TURN_LEVELS.len() - 1),
            Input::TurnRight => self.turn_level = self.turn_level.saturating_sub(1),
            Input::StopBase => {
                self.speed_level = 1;
                self.turn_level = 2;
            }
            Input::SelectJoint(k) => self.joint = k.min(6),
            Input::JointPlus | Input::JointMinus => {
                let s = if input == Input::JointPlus { 1.0 } else { -1.0 };
                let k = self.joint;
                self.arm[k] = joints[k].clamp(self.arm[k] + s * JOINT_STEP);
            }
            Input::TorsoUp | Input::TorsoDown => {
                let s = if input == Input::TorsoUp { 1.0 } else { -1.0 };
                self.torso = self.model.torso_joint().clamp(self.torso + s * TORSO_STEP);
            }
            Input::GripOpen => self.gripper = GripperCommand::Open,
            Input::GripClose => {
                self.gripper = GripperCommand::Close {
                    force: KEY_GRIP_FORCE,
                }
            }
            Input::NextAction => {
                if self.action + 1 < self.task.actions.len() {
                    self.end_action();
                    self.begin_action(self.action + 1);
                } else {
                    self.message = "this is the last action: press f to finish".into();
                }
            }
            Input::Finish => {
                self.end_action();
                self.speed_level = 1;
                self.turn_level = 2;
                self.phase = SessionPhase::AskVerdict;
                self.message = "did the demo succeed? y = yes, N = no, q = discard".into();
            }
            Input::Quit => self.phase = SessionPhase::Discarded,
            Input::Yes | Input::No => {}
        }
    }

    fn end_action(&mut self) {
        if self.rec.actions.iter().any(|a| a.index == self.action) {
            return;
        }
        let v = self.monitor.verdict(&self.truth, false);
        self.message = format!(
            "{} ended: supervisor says {}",
            self.targets.name,
            if v.success {
                "success".to_string()
            } else {
                format!("failure ({})", v.reason.map_or("?", |r| r.label()))
            }
        );
        self.rec.actions.push(ActionRecord {
            index: self.action,
            name: self.targets.name.clone(),
            kind: self.targets.kind,
            success: v.success,
            reason: v.reason,
            start_step: self.action_start.0,
            end_step: self.rec.steps,
            start_time: self.action_start.1,
            end_time: self.world.time(),
            lost_at: self.monitor.lost_at,
            collision_at: self.monitor.collision_at,
            collision_with: self.monitor.collision_with.clone(),
            timed_out: false,
            aborted: false,
            targets: self.targets.clone(),
        });
    }

    fn begin_action(&mut self, index: usize) {
        self.action = index;
        let draw = self.world.draw().clone();
        self.targets =
            ActionTargets::compute(&self.task, index, &draw, &self.model, &self.cfg.skills);
        self.monitor = ActionMonitor::begin(
            &self.targets,
            &draw,
            &self.truth,
            self.cfg.tolerances.clone(),
        );
        self.action_start = (self.rec.steps, self.world.time());
    }

    /// One control step: records the state and the command, steps the world, observes.
    pub fn tick(&mut self) -> Result<()> {
        if self.phase != SessionPhase::Running {
            return Ok(());
        }
        let cmd = self.command();
        let state = self.obs.to_vec(&self.layout);
        self.rec
            .push_step(self.world.time(), state, &cmd, self.action, &self.truth);
        self.rec.steps += 1;
        self.world.step(&cmd)?;
        self.obs = self.world.observe();
        self.truth = self.world.truth();
        self.monitor.update(&self.truth);
        self.rec.sim_seconds = self.world.time();
        Ok(())
    }

    /// What a person sees on the screen: pose, joints, grip, the cube's state (from the
    /// simulator, as a person would see it), the current action and the last message.
    pub fn status(&self) -> Vec<String> {
        let t = &self.truth;
        let mut lines = vec![
            format!(
                "planguard teleop  {}  t = {:6.1} s  action {}/{}: {}",
                self.scenario_name,
                self.world.time(),
                self.action + 1,
                self.task.actions.len(),
                self.targets.name
            ),
            format!(
                "base  x {:6.2}  y {:6.2}  yaw {:6.1} deg   speed {:+.2} m/s  turn {:+.2} rad/s",
                t.base.x,
                t.base.y,
                t.base.yaw.to_degrees(),
                SPEED_LEVELS[self.speed_level],
                TURN_LEVELS[self.turn_level]
            ),
            format!(
                "goal  x {:6.2}  y {:6.2}  yaw {:6.1} deg   torso {:.3} m",
                self.targets.base_goal.x,
                self.targets.base_goal.y,
                self.targets.base_goal.yaw.to_degrees(),
                self.obs.torso
            ),
        ];
        let names = planguard_sim::ARM_NAMES;
        let mut j = String::from("arm  ");
        for k in 0..7 {
            let mark = if k == self.joint { '>' } else { ' ' };
            j.push_str(&format!(
                "{mark}{} {} {:+.2}  ",
                k + 1,
                &names[k][..5.min(names[k].len())],
                self.obs.q[k]
            ));
        }
        lines.push(j);
        lines.push(format!(
            "grip  {}  fingers {:.3} {:.3} m",
            match self.gripper {
                GripperCommand::Open => "open".to_string(),
                GripperCommand::Close { force } => format!("closed ({force:.0} N)"),
            },
            self.obs.finger_pos[0],
            self.obs.finger_pos[1]
        ));
        for c in &t.cubes {
            let state = if c.held() {
                "held".to_string()
            } else {
                match &c.support {
                    Support::Table(n) => format!("on {n}"),
                    Support::Floor => "fell on the floor".to_string(),
                    Support::None if c.speed() > 0.05 => "falling".to_string(),
                    Support::None => "touching the gripper".to_string(),
                }
            };
            lines.push(format!(
                "{}  {state}  at ({:.2}, {:.2}, {:.2})",
                c.name, c.pos[0], c.pos[1], c.pos[2]
            ));
        }
        lines.push(String::new());
        lines.push(
            "arrows/WASD speed+turn  space stop  1-7 joint  +/- move joint  u/j torso  o/c gripper"
                .into(),
        );
        lines.push("n next action  f finish (then y/N)  q quit without saving".into());
        lines.push(format!("> {}", self.message));
        lines
    }

    /// The recording so far.
    pub fn record(&self) -> &EpisodeRecord {
        &self.rec
    }

    /// The recording as a demo episode with the person's verdict (visible labels unlabelled,
    /// the marked actions as truth labels, the supervisor's per-action outcomes).
    pub fn to_episode(&self, episode_index: u64, verdict: DemoVerdict) -> Result<Episode> {
        let info = dataset_info(&self.layout, self.cfg.world.control_hz, true);
        let mut extra = serde_json::Map::new();
        extra.insert("collector".into(), serde_json::json!("keyboard"));
        extra.insert("verdict_source".into(), serde_json::json!("user"));
        let mut ep = record_to_episode(
            &self.rec,
            &self.task,
            &info,
            RecordSource {
                episode_index,
                kind: EpisodeKind::Demo,
                scenario: self.scenario_name.clone(),
                extra,
            },
        )?;
        ep.meta.verdict = Some(verdict);
        Ok(ep)
    }
}

/// Where keys come from: the terminal (waiting in real time) or a script.
pub trait KeySource {
    /// The keys pressed during control step `tick` (the terminal source waits until the step's
    /// wall-clock time); `None` when the source is closed (treated as quit).
    fn keys(&mut self, tick: u64) -> std::io::Result<Option<Vec<Key>>>;
}

/// A scripted key sequence: `(tick, key)` pairs in tick order.
#[derive(Debug, Clone, Default)]
pub struct ScriptedKeys {
    keys: Vec<(u64, Key)>,
    next: usize,
}

impl ScriptedKeys {
    /// A script of `(tick, key)` pairs (sorted by tick here).
    pub fn new(mut keys: Vec<(u64, Key)>) -> Self {
        keys.sort_by_key(|k| k.0);
        ScriptedKeys { keys, next: 0 }
    }
}

impl KeySource for ScriptedKeys {
    fn keys(&mut self, tick: u64) -> std::io::Result<Option<Vec<Key>>> {
        if self.next >= self.keys.len() {
            return Ok(None);
        }
        let mut out = Vec::new();
        while self.next < self.keys.len() && self.keys[self.next].0 <= tick {
            out.push(self.keys[self.next].1);
            self.next += 1;
        }
        Ok(Some(out))
    }
}

/// Draws the status screen with ANSI sequences (home, clear line ends, clear below).
pub fn draw_status(screen: &mut dyn Write, lines: &[String]) -> std::io::Result<()> {
    let mut s = String::from("\x1b[H");
    for l in lines {
        s.push_str(l);
        s.push_str("\x1b[K\r\n");
    }
    s.push_str("\x1b[J");
    screen.write_all(s.as_bytes())?;
    screen.flush()
}

/// Runs a session: each control step takes the keys of that step from `keys`, applies them,
/// steps the world and (every `redraw_every` steps) redraws the status on `screen`. Returns the
/// final phase: [`SessionPhase::Saved`] with the verdict, or [`SessionPhase::Discarded`].
pub fn run_keyboard(
    session: &mut KeyboardSession,
    keys: &mut dyn KeySource,
    screen: &mut dyn Write,
    redraw_every: u64,
) -> Result<SessionPhase> {
    let io = |e: std::io::Error| CollectError::InvalidArgument {
        what: "terminal".into(),
        problem: e.to_string(),
    };
    let mut tick = 0u64;
    loop {
        let Some(pressed) = keys.keys(tick).map_err(io)? else {
            session.phase = SessionPhase::Discarded;
            break;
        };
        for k in pressed {
            if let Some(i) = map_key(k) {
                session.handle(i);
            }
        }
        match session.phase() {
            SessionPhase::Saved(_) | SessionPhase::Discarded => break,
            _ => {}
        }
        session.tick()?;
        if tick.is_multiple_of(redraw_every.max(1)) {
            draw_status(screen, &session.status()).map_err(io)?;
        }
        tick += 1;
    }
    draw_status(screen, &session.status()).map_err(io)?;
    Ok(session.phase())
}
