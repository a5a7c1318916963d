//! Scenario files (TOML): the room, the tables, the cubes, the robot start, noise levels and
//! randomisation ranges; and the per-episode *draw* that turns a scenario plus a seed into
//! concrete poses and physical parameters.
//!
//! Why one file this long (about 930 lines of code, 200 of tests): the scenario file's schema and
//! the per-episode draw are one subject. A draw is the file's ranges sampled, and each validates
//! against the other.

use crate::error::{Result, SimError};
use crate::rng::{derive_seed, Rng};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A randomised quantity: a plain number, or `{ uniform = [lo, hi] }`, `{ normal = [mean,
/// std] }` (clamped to mean +- 3 std), `{ lognormal = [median, sigma] }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Dist {
    /// A fixed value.
    Fixed(f64),
    /// A distribution.
    Random(DistKind),
}

/// The distribution families of [`Dist`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistKind {
    /// Uniform on [lo, hi].
    Uniform([f64; 2]),
    /// Normal (mean, std), clamped to 3 std.
    Normal([f64; 2]),
    /// Log-normal (median, sigma of the log).
    Lognormal([f64; 2]),
}

impl Dist {
    /// Draws a value.
    pub fn sample(&self, rng: &mut Rng) -> f64 {
        match *self {
            Dist::Fixed(v) => v,
            Dist::Random(DistKind::Uniform([a, b])) => rng.range(a, b),
            Dist::Random(DistKind::Normal([m, s])) => m + s * rng.normal().clamp(-3.0, 3.0),
            Dist::Random(DistKind::Lognormal([m, s])) => {
                m * (s * rng.normal().clamp(-3.0, 3.0)).exp()
            }
        }
    }

    /// The smallest and largest value a draw can take.
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            Dist::Fixed(v) => (v, v),
            Dist::Random(DistKind::Uniform([a, b])) => (a, b),
            Dist::Random(DistKind::Normal([m, s])) => (m - 3.0 * s, m + 3.0 * s),
            Dist::Random(DistKind::Lognormal([m, s])) => {
                (m * (-3.0 * s).exp(), m * (3.0 * s).exp())
            }
        }
    }

    fn check(&self, path: &Path, field: &str, min: f64) -> Result<()> {
        let bad = |m: String| {
            Err(SimError::Invalid {
                path: path.to_path_buf(),
                field: field.to_string(),
                message: m,
            })
        };
        let (lo, hi) = match *self {
            Dist::Fixed(v) => (v, v),
            Dist::Random(DistKind::Uniform([a, b])) => {
                if a > b {
                    return bad(format!("uniform range [{a}, {b}] is empty"));
                }
                (a, b)
            }
            Dist::Random(DistKind::Normal([m, s])) => {
                if s < 0.0 {
                    return bad(format!("negative std {s}"));
                }
                (m - 3.0 * s, m + 3.0 * s)
            }
            Dist::Random(DistKind::Lognormal([m, s])) => {
                if m <= 0.0 || s < 0.0 {
                    return bad(format!(
                        "lognormal needs median > 0 and sigma >= 0, got [{m}, {s}]"
                    ));
                }
                (m * (-3.0 * s).exp(), m * (3.0 * s).exp())
            }
        };
        if !lo.is_finite() || !hi.is_finite() {
            return bad("value is not finite".into());
        }
        if lo < min {
            return bad(format!("values can go below {min} (range {lo}..{hi})"));
        }
        Ok(())
    }
}

/// A planar pose in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
}

/// The room: an axis-aligned rectangle of walls with one doorway.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Room {
    /// West wall x (m).
    pub x_min: f64,
    /// East wall x (m).
    pub x_max: f64,
    /// South wall y (m).
    pub y_min: f64,
    /// North wall y (m).
    pub y_max: f64,
    /// Wall thickness (m).
    pub wall_thickness: f64,
    /// The wall holding the doorway: one of `x_min`, `x_max`, `y_min`, `y_max`.
    pub door_wall: String,
    /// Doorway centre along its wall (m).
    pub door_center: f64,
    /// Doorway width (m).
    pub door_width: f64,
}

/// Which side of a table the robot works from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Side {
    /// From the table's -x side (robot faces +x).
    #[serde(rename = "-x")]
    MinusX,
    /// From +x (robot faces -x).
    #[serde(rename = "+x")]
    PlusX,
    /// From -y (robot faces +y).
    #[serde(rename = "-y")]
    MinusY,
    /// From +y (robot faces -y).
    #[serde(rename = "+y")]
    PlusY,
}

/// A table in the scenario file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableSpec {
    /// Name used by tasks (e.g. `TableA`).
    pub name: String,
    /// Centre x (m).
    pub x: Dist,
    /// Centre y (m).
    pub y: Dist,
    /// Extent along map x (m).
    pub length: Dist,
    /// Extent along map y (m).
    pub width: Dist,
    /// Top height (m).
    pub height: Dist,
    /// The side the robot approaches from.
    pub approach: Side,
}

/// A cube in the scenario file, standing on a table.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CubeSpec {
    /// Name used by tasks (e.g. `cube1`).
    pub name: String,
    /// The table it stands on.
    pub table: String,
    /// Offset from the table centre along map x (m).
    pub dx: Dist,
    /// Offset from the table centre along map y (m).
    pub dy: Dist,
    /// Yaw (rad).
    pub yaw: Dist,
    /// Edge length (m).
    pub size: Dist,
}

/// Physical parameters randomised per episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsSpec {
    /// Friction coefficient between the cube and the finger pads.
    pub grip_friction: Dist,
    /// Friction coefficient between the cube and table tops.
    pub table_friction: Dist,
    /// Cube mass (kg).
    pub cube_mass: Dist,
    /// Actual / commanded grip force (actuator gain error).
    pub grip_force_gain: Dist,
    /// Relative error of the wheel speed (slip), linear.
    pub wheel_slip: Dist,
    /// Relative error of the rotation rate (slip), angular.
    pub turn_slip: Dist,
    /// Floor roughness: vertical vibration amplitude of the base at 0.5 m/s (m).
    pub floor_roughness: Dist,
    /// Vibration frequency (Hz).
    pub vibration_hz: Dist,
}

/// Sensor and actuator noise levels.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSpec {
    /// Per-episode localisation bias, std per axis (m), for a median episode.
    pub loc_bias_xy: f64,
    /// Spread of the localisation quality between episodes: the bias std of an episode is
    /// `loc_bias_xy * exp(loc_quality_spread * N(0,1))` (some runs localise worse, as laser
    /// localisation does when it converges poorly).
    #[serde(default)]
    pub loc_quality_spread: f64,
    /// Per-episode localisation heading bias, std (rad).
    pub loc_bias_yaw: f64,
    /// Per-sample localisation noise std (m).
    pub loc_noise_xy: f64,
    /// Per-sample localisation heading noise std (rad).
    pub loc_noise_yaw: f64,
    /// Wheel encoder noise per sample, relative.
    pub odom_noise: f64,
    /// Per-episode joint calibration offset, std (rad).
    pub joint_bias: f64,
    /// Joint encoder noise std (rad).
    pub joint_noise: f64,
    /// Effort noise std (N m).
    pub effort_noise: f64,
    /// Wrist force noise std (N).
    pub ft_noise: f64,
    /// Object perception position noise std (m).
    pub perception_noise: f64,
    /// Probability a perception sample is dropped even when in view.
    pub perception_dropout: f64,
}

/// Per-episode variation of what SeR and VeR keep fixed: the doorway and the sensor noise
/// (the optional `[variation]` section; a randomised world for task-agnostic random
/// executions, `assets/scenarios/random.toml`). Drawn from a stream of its own, so a scenario
/// without the section draws exactly what it drew before the section existed.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariationSpec {
    /// Doorway centre along its wall (m), in place of `room.door_center`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub door_center: Option<Dist>,
    /// Doorway width (m), in place of `room.door_width`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub door_width: Option<Dist>,
    /// A factor on every noise level of `[noise]` but the dropout probability (1 = as
    /// written): some episodes' sensors are quieter, some noisier.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_scale: Option<Dist>,
}

impl NoiseSpec {
    /// Every noise level times `k` (the dropout probability and the localisation-quality spread
    /// unchanged).
    pub fn scaled(&self, k: f64) -> NoiseSpec {
        NoiseSpec {
            loc_bias_xy: self.loc_bias_xy * k,
            loc_quality_spread: self.loc_quality_spread,
            loc_bias_yaw: self.loc_bias_yaw * k,
            loc_noise_xy: self.loc_noise_xy * k,
            loc_noise_yaw: self.loc_noise_yaw * k,
            odom_noise: self.odom_noise * k,
            joint_bias: self.joint_bias * k,
            joint_noise: self.joint_noise * k,
            effort_noise: self.effort_noise * k,
            ft_noise: self.ft_noise * k,
            perception_noise: self.perception_noise * k,
            perception_dropout: self.perception_dropout,
        }
    }
}

/// Where the robot starts.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// x (m).
    pub x: Dist,
    /// y (m).
    pub y: Dist,
    /// Heading (rad).
    pub yaw: Dist,
}

/// A scenario file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name (e.g. `SeR`).
    pub name: String,
    /// One line of description.
    #[serde(default)]
    pub description: String,
    /// Robot start pose.
    pub start: StartSpec,
    /// The room with its doorway.
    pub room: Room,
    /// Tables.
    pub tables: Vec<TableSpec>,
    /// Cubes.
    pub cubes: Vec<CubeSpec>,
    /// Randomised physics.
    pub physics: PhysicsSpec,
    /// Noise levels.
    pub noise: NoiseSpec,
    /// Per-episode variation of the doorway and the noise levels (optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variation: Option<VariationSpec>,
    /// The file the scenario came from (set by `load`).
    #[serde(skip)]
    pub path: PathBuf,
}

/// A concrete table of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableDraw {
    /// Name.
    pub name: String,
    /// Centre x.
    pub x: f64,
    /// Centre y.
    pub y: f64,
    /// Extent along x.
    pub length: f64,
    /// Extent along y.
    pub width: f64,
    /// Top height.
    pub height: f64,
    /// Approach side.
    pub approach: Side,
}

impl TableDraw {
    /// Whether a map point lies over the table top, with `margin` inside the edges.
    pub fn contains(&self, x: f64, y: f64, margin: f64) -> bool {
        (x - self.x).abs() <= self.length / 2.0 - margin
            && (y - self.y).abs() <= self.width / 2.0 - margin
    }

    /// The footprint on the floor, `[x_min, y_min, x_max, y_max]`.
    pub fn footprint(&self) -> [f64; 4] {
        [
            self.x - self.length / 2.0,
            self.y - self.width / 2.0,
            self.x + self.length / 2.0,
            self.y + self.width / 2.0,
        ]
    }

    /// Distance in the plane from `p` to the footprint (0 over the table).
    pub fn distance_to(&self, p: [f64; 2]) -> f64 {
        rect_distance(&self.footprint(), p)
    }
}

/// Distance in the plane from `p` to the rectangle `r` = `[x_min, y_min, x_max, y_max]`
/// (0 inside it).
pub(crate) fn rect_distance(r: &[f64; 4], p: [f64; 2]) -> f64 {
    let dx = (r[0] - p[0]).max(p[0] - r[2]).max(0.0);
    let dy = (r[1] - p[1]).max(p[1] - r[3]).max(0.0);
    dx.hypot(dy)
}

/// A concrete cube of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CubeDraw {
    /// Name.
    pub name: String,
    /// Table it starts on.
    pub table: String,
    /// Centre x.
    pub x: f64,
    /// Centre y.
    pub y: f64,
    /// Centre z (resting on the table).
    pub z: f64,
    /// Yaw.
    pub yaw: f64,
    /// Edge length.
    pub size: f64,
    /// Mass (kg).
    pub mass: f64,
}

/// Concrete physical parameters of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicsDraw {
    /// Cube-pad friction.
    pub grip_friction: f64,
    /// Cube-table friction.
    pub table_friction: f64,
    /// Actual / commanded grip force.
    pub grip_force_gain: f64,
    /// Linear wheel slip.
    pub wheel_slip: f64,
    /// Angular slip.
    pub turn_slip: f64,
    /// Vibration amplitude (m).
    pub floor_roughness: f64,
    /// Vibration frequency (Hz).
    pub vibration_hz: f64,
    /// Localisation bias (x, y, yaw) outside the room.
    pub loc_bias: [f64; 3],
    /// Localisation bias inside the room (the scan sees different features there; the bias
    /// blends between the two across the doorway).
    pub loc_bias_room: [f64; 3],
    /// Joint calibration offsets (rad).
    pub joint_bias: [f64; 7],
}

/// Everything concrete about one episode: what the scenario plus an episode seed produced.
/// Serialisable so a dataset can record it and replay the episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeDraw {
    /// Scenario name.
    pub scenario: String,
    /// Episode seed.
    pub seed: u64,
    /// Robot start pose.
    pub start: Pose2,
    /// The room.
    pub room: Room,
    /// Tables.
    pub tables: Vec<TableDraw>,
    /// Cubes.
    pub cubes: Vec<CubeDraw>,
    /// Physical parameters.
    pub physics: PhysicsDraw,
    /// Noise levels (copied from the scenario).
    pub noise: NoiseSpec,
}

impl PartialEq for NoiseSpec {
    fn eq(&self, o: &Self) -> bool {
        serde_json::to_string(self).ok() == serde_json::to_string(o).ok()
    }
}

impl EpisodeDraw {
    /// Checks a draw (e.g. one read back from a dataset): every number finite, sizes and masses
    /// positive, every cube on a known table. The error names the offending field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: String, message: &str| {
            Err(SimError::Invalid {
                path: format!("<episode draw, seed {}>", self.seed).into(),
                field,
                message: message.to_string(),
            })
        };
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(&[self.start.x, self.start.y, self.start.yaw]) {
            return bad("start".into(), "not finite");
        }
        for t in &self.tables {
            if !finite(&[t.x, t.y, t.length, t.width, t.height]) {
                return bad(format!("tables.{}", t.name), "not finite");
            }
            if t.length <= 0.0 || t.width <= 0.0 || t.height <= 0.0 {
                return bad(format!("tables.{}", t.name), "sizes must be positive");
            }
        }
        for c in &self.cubes {
            if !finite(&[c.x, c.y, c.z, c.yaw, c.size, c.mass]) {
                return bad(format!("cubes.{}", c.name), "not finite");
            }
            if c.size <= 0.0 || c.mass <= 0.0 {
                return bad(
                    format!("cubes.{}", c.name),
                    "size and mass must be positive",
                );
            }
            if self.table(&c.table).is_none() {
                return bad(
                    format!("cubes.{}.table", c.name),
                    "names no table of the draw",
                );
            }
        }
        let p = &self.physics;
        let mut all = vec![
            p.grip_friction,
            p.table_friction,
            p.grip_force_gain,
            p.wheel_slip,
            p.turn_slip,
            p.floor_roughness,
            p.vibration_hz,
        ];
        all.extend_from_slice(&p.loc_bias);
        all.extend_from_slice(&p.loc_bias_room);
        all.extend_from_slice(&p.joint_bias);
        if !finite(&all) {
            return bad("physics".into(), "not finite");
        }
        if p.grip_friction < 0.0 || p.table_friction < 0.0 {
            return bad("physics".into(), "friction must be >= 0");
        }
        Ok(())
    }

    /// The table with this name.
    pub fn table(&self, name: &str) -> Option<&TableDraw> {
        self.tables.iter().find(|t| t.name == name)
    }
    /// The cube with this name.
    pub fn cube(&self, name: &str) -> Option<&CubeDraw> {
        self.cubes.iter().find(|c| c.name == name)
    }
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario> {
        let path = path.as_ref();
        // A shipped asset's relative path falls back to the built-in copy (crate::assets).
        let text = crate::assets::read_to_string(path).map_err(|err| SimError::Io {
            path: path.to_path_buf(),
            err,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates scenario TOML (`path` only names it in messages).
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Scenario> {
        let mut s: Scenario = toml::from_str(text).map_err(|e| SimError::toml(path, text, &e))?;
        s.path = path.to_path_buf();
        s.validate()?;
        Ok(s)
    }

    fn validate(&self) -> Result<()> {
        let p = &self.path;
        let inv = |field: &str, m: String| {
            Err(SimError::Invalid {
                path: p.clone(),
                field: field.to_string(),
                message: m,
            })
        };
        if self.tables.is_empty() {
            return inv("tables", "the scenario has no tables".into());
        }
        let mut names: Vec<&str> = Vec::new();
        for t in &self.tables {
            if names.contains(&t.name.as_str()) {
                return inv("tables.name", format!("duplicate object name `{}`", t.name));
            }
            names.push(&t.name);
            t.x.check(p, &format!("tables.{}.x", t.name), f64::MIN)?;
            t.y.check(p, &format!("tables.{}.y", t.name), f64::MIN)?;
            t.length
                .check(p, &format!("tables.{}.length", t.name), 0.05)?;
            t.width
                .check(p, &format!("tables.{}.width", t.name), 0.05)?;
            t.height
                .check(p, &format!("tables.{}.height", t.name), 0.2)?;
        }
        for c in &self.cubes {
            if names.contains(&c.name.as_str()) {
                return inv("cubes.name", format!("duplicate object name `{}`", c.name));
            }
            names.push(&c.name);
            if !self.tables.iter().any(|t| t.name == c.table) {
                return inv(
                    &format!("cubes.{}.table", c.name),
                    format!("no table named `{}`", c.table),
                );
            }
            c.size.check(p, &format!("cubes.{}.size", c.name), 0.01)?;
            c.dx.check(p, &format!("cubes.{}.dx", c.name), f64::MIN)?;
            c.dy.check(p, &format!("cubes.{}.dy", c.name), f64::MIN)?;
            c.yaw.check(p, &format!("cubes.{}.yaw", c.name), f64::MIN)?;
        }
        let ph = &self.physics;
        ph.grip_friction.check(p, "physics.grip_friction", 0.0)?;
        ph.table_friction.check(p, "physics.table_friction", 0.0)?;
        ph.cube_mass.check(p, "physics.cube_mass", 0.001)?;
        ph.grip_force_gain
            .check(p, "physics.grip_force_gain", 0.0)?;
        ph.wheel_slip.check(p, "physics.wheel_slip", -0.9)?;
        ph.turn_slip.check(p, "physics.turn_slip", -0.9)?;
        ph.floor_roughness
            .check(p, "physics.floor_roughness", 0.0)?;
        ph.vibration_hz.check(p, "physics.vibration_hz", 0.0)?;
        let r = &self.room;
        if !(r.x_max > r.x_min && r.y_max > r.y_min) {
            return inv(
                "room",
                "x_max must exceed x_min and y_max exceed y_min".into(),
            );
        }
        if !["x_min", "x_max", "y_min", "y_max"].contains(&r.door_wall.as_str()) {
            return inv(
                "room.door_wall",
                format!("`{}` is not one of x_min, x_max, y_min, y_max", r.door_wall),
            );
        }
        if r.door_width <= 0.0 || r.wall_thickness <= 0.0 {
            return inv(
                "room",
                "door_width and wall_thickness must be positive".into(),
            );
        }
        if let Some(v) = &self.variation {
            self.validate_variation(v)?;
        }
        self.validate_layout()?;
        let n = &self.noise;
        for (f, v) in [
            ("loc_bias_xy", n.loc_bias_xy),
            ("loc_bias_yaw", n.loc_bias_yaw),
            ("loc_quality_spread", n.loc_quality_spread),
            ("loc_noise_xy", n.loc_noise_xy),
            ("loc_noise_yaw", n.loc_noise_yaw),
            ("odom_noise", n.odom_noise),
            ("joint_bias", n.joint_bias),
            ("joint_noise", n.joint_noise),
            ("effort_noise", n.effort_noise),
            ("ft_noise", n.ft_noise),
            ("perception_noise", n.perception_noise),
            ("perception_dropout", n.perception_dropout),
        ] {
            if !v.is_finite() || v < 0.0 {
                return inv(
                    &format!("noise.{f}"),
                    format!("must be a finite number >= 0, got {v}"),
                );
            }
        }
        Ok(())
    }

    /// Tables clear of the walls and of each other in every draw (each table's footprint is
    /// taken over its whole range of centres and sizes), and each cube's offset range reaching
    /// its table (a draw moves a cube beyond the edge back onto it; a range wholly off the
    /// table is a mistake).
    fn validate_layout(&self) -> Result<()> {
        let inv = |field: String, m: String| {
            Err(SimError::Invalid {
                path: self.path.clone(),
                field,
                message: m,
            })
        };
        let swept = |t: &TableSpec| {
            let ((x0, x1), (y0, y1)) = (t.x.bounds(), t.y.bounds());
            let ((_, l), (_, w)) = (t.length.bounds(), t.width.bounds());
            [x0 - l / 2.0, y0 - w / 2.0, x1 + l / 2.0, y1 + w / 2.0]
        };
        let overlap =
            |a: [f64; 4], b: [f64; 4]| a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
        let fmt = |r: [f64; 4]| format!("x {:.2}..{:.2}, y {:.2}..{:.2}", r[0], r[2], r[1], r[3]);
        // The walls depend on the room alone (a varied doorway only moves the gap).
        let walls = walls(&self.draw(0));
        for (i, t) in self.tables.iter().enumerate() {
            let a = swept(t);
            for (name, lo, hi) in &walls {
                let w = [lo[0], lo[1], hi[0], hi[1]];
                if overlap(a, w) {
                    return inv(
                        format!("tables.{}", t.name),
                        format!(
                            "can stand inside {name} ({}): the table covers {} over its ranges",
                            fmt(w),
                            fmt(a)
                        ),
                    );
                }
            }
            for u in &self.tables[i + 1..] {
                let b = swept(u);
                if overlap(a, b) {
                    return inv(
                        format!("tables.{}", t.name),
                        format!(
                            "can overlap {} ({} and {} over their ranges)",
                            u.name,
                            fmt(a),
                            fmt(b)
                        ),
                    );
                }
            }
        }
        for c in &self.cubes {
            let Some(t) = self.tables.iter().find(|t| t.name == c.table) else {
                continue;
            };
            // A draw keeps a cube half a cube inside the edge; an offset range that lies wholly
            // beyond that, even on the largest table and the smallest cube, is a mistake.
            let (size, _) = c.size.bounds();
            for (axis, off, extent) in [("dx", c.dx, t.length), ("dy", c.dy, t.width)] {
                let (o0, o1) = off.bounds();
                let (_, full) = extent.bounds();
                let room = full / 2.0 - size / 2.0;
                if o0 > room + 1e-9 || o1 < -room - 1e-9 {
                    return inv(
                        format!("cubes.{}.{axis}", c.name),
                        format!(
                            "offsets {o0}..{o1} put the cube off {} (at most {room:.3} m from its centre along {})",
                            t.name,
                            if axis == "dx" { "x" } else { "y" },
                        ),
                    );
                }
            }
        }
        Ok(())
    }

    /// The doorway of every draw must fit its wall, clear of the corners by a wall thickness.
    fn validate_variation(&self, v: &VariationSpec) -> Result<()> {
        let p = &self.path;
        let r = &self.room;
        let (lo, hi) = match r.door_wall.as_str() {
            "x_min" | "x_max" => (r.y_min, r.y_max),
            _ => (r.x_min, r.x_max),
        };
        let center = v.door_center.unwrap_or(Dist::Fixed(r.door_center));
        let width = v.door_width.unwrap_or(Dist::Fixed(r.door_width));
        center.check(p, "variation.door_center", f64::MIN)?;
        width.check(p, "variation.door_width", 0.3)?;
        let (c_lo, c_hi) = center.bounds();
        let (_, w_hi) = width.bounds();
        if c_lo - w_hi / 2.0 < lo + r.wall_thickness || c_hi + w_hi / 2.0 > hi - r.wall_thickness {
            return Err(SimError::Invalid {
                path: p.clone(),
                field: "variation.door_center".into(),
                message: format!(
                    "a doorway centred in {c_lo}..{c_hi} and up to {w_hi} m wide can leave its wall ({lo}..{hi}, less a wall thickness at each corner)"
                ),
            });
        }
        if let Some(k) = v.noise_scale {
            k.check(p, "variation.noise_scale", 0.0)?;
        }
        Ok(())
    }

    /// Names of all objects (tables then cubes), for messages.
    pub fn object_names(&self) -> Vec<String> {
        self.tables
            .iter()
            .map(|t| t.name.clone())
            .chain(self.cubes.iter().map(|c| c.name.clone()))
            .collect()
    }

    /// Draws one episode: poses, sizes and physical parameters from the scenario's ranges,
    /// using only `seed`. Cubes are kept on their table top (at least half a cube from the edge).
    pub fn draw(&self, seed: u64) -> EpisodeDraw {
        let mut rng = Rng::new(derive_seed(seed, "scene"));
        let start = Pose2 {
            x: self.start.x.sample(&mut rng),
            y: self.start.y.sample(&mut rng),
            yaw: self.start.yaw.sample(&mut rng),
        };
        let tables: Vec<TableDraw> = self
            .tables
            .iter()
            .map(|t| TableDraw {
                name: t.name.clone(),
                x: t.x.sample(&mut rng),
                y: t.y.sample(&mut rng),
                length: t.length.sample(&mut rng),
                width: t.width.sample(&mut rng),
                height: t.height.sample(&mut rng),
                approach: t.approach,
            })
            .collect();
        let mass = self.physics.cube_mass;
        let cubes = self
            .cubes
            .iter()
            .map(|c| {
                let t = tables
                    .iter()
                    .find(|t| t.name == c.table)
                    .expect("validated");
                let size = c.size.sample(&mut rng);
                let hx = (t.length / 2.0 - size).max(0.0);
                let hy = (t.width / 2.0 - size).max(0.0);
                let dx = c.dx.sample(&mut rng).clamp(-hx, hx);
                let dy = c.dy.sample(&mut rng).clamp(-hy, hy);
                CubeDraw {
                    name: c.name.clone(),
                    table: c.table.clone(),
                    x: t.x + dx,
                    y: t.y + dy,
                    z: t.height + size / 2.0,
                    yaw: c.yaw.sample(&mut rng),
                    size,
                    mass: mass.sample(&mut rng),
                }
            })
            .collect();
        let mut room = self.room.clone();
        let mut noise = self.noise.clone();
        if let Some(v) = &self.variation {
            let mut vrng = Rng::new(derive_seed(seed, "variation"));
            if let Some(d) = v.door_center {
                room.door_center = d.sample(&mut vrng);
            }
            if let Some(d) = v.door_width {
                room.door_width = d.sample(&mut vrng);
            }
            if let Some(d) = v.noise_scale {
                noise = noise.scaled(d.sample(&mut vrng));
            }
        }
        let ph = &self.physics;
        let mut prng = Rng::new(derive_seed(seed, "physics"));
        let n = &noise;
        let physics = PhysicsDraw {
            grip_friction: ph.grip_friction.sample(&mut prng),
            table_friction: ph.table_friction.sample(&mut prng),
            grip_force_gain: ph.grip_force_gain.sample(&mut prng),
            wheel_slip: ph.wheel_slip.sample(&mut prng),
            turn_slip: ph.turn_slip.sample(&mut prng),
            floor_roughness: ph.floor_roughness.sample(&mut prng),
            vibration_hz: ph.vibration_hz.sample(&mut prng),
            loc_bias: {
                let q = (n.loc_quality_spread * prng.normal().clamp(-3.0, 3.0)).exp();
                [
                    prng.gauss(0.0, n.loc_bias_xy * q),
                    prng.gauss(0.0, n.loc_bias_xy * q),
                    prng.gauss(0.0, n.loc_bias_yaw * q),
                ]
            },
            loc_bias_room: {
                let q = (n.loc_quality_spread * prng.normal().clamp(-3.0, 3.0)).exp();
                [
                    prng.gauss(0.0, n.loc_bias_xy * q),
                    prng.gauss(0.0, n.loc_bias_xy * q),
                    prng.gauss(0.0, n.loc_bias_yaw * q),
                ]
            },
            joint_bias: std::array::from_fn(|_| prng.gauss(0.0, n.joint_bias)),
        };
        EpisodeDraw {
            scenario: self.name.clone(),
            seed,
            start,
            room,
            tables,
            cubes,
            physics,
            noise,
        }
    }
}

/// The wall rectangles of a draw as (name, [xmin, ymin], [xmax, ymax]): the room's four walls,
/// the door wall as two pieces either side of the doorway. The world's obstacles, the maps and
/// the scenario check all use these.
pub fn walls(draw: &EpisodeDraw) -> Vec<(String, [f64; 2], [f64; 2])> {
    let r = &draw.room;
    let t = r.wall_thickness / 2.0;
    let mut out = Vec::new();
    let lo = r.door_center - r.door_width / 2.0;
    let hi = r.door_center + r.door_width / 2.0;
    let mut push = |name: &str, along_x: bool, at: f64, a: f64, b: f64, door: bool| {
        let segs: Vec<(f64, f64)> = if door {
            vec![(a, lo), (hi, b)]
        } else {
            vec![(a, b)]
        };
        for (k, (s0, s1)) in segs.into_iter().enumerate() {
            let nm = if door {
                format!("{name}_{}", ["a", "b"][k])
            } else {
                name.to_string()
            };
            // Extend by half the thickness at the corners only, not into the doorway.
            let e0 = if s0 == a { t } else { 0.0 };
            let e1 = if s1 == b { t } else { 0.0 };
            let (min, max) = if along_x {
                ([s0 - e0, at - t], [s1 + e1, at + t])
            } else {
                ([at - t, s0 - e0], [at + t, s1 + e1])
            };
            out.push((nm, min, max));
        }
    };
    push(
        "wall_x_min",
        false,
        r.x_min,
        r.y_min,
        r.y_max,
        r.door_wall == "x_min",
    );
    push(
        "wall_x_max",
        false,
        r.x_max,
        r.y_min,
        r.y_max,
        r.door_wall == "x_max",
    );
    push(
        "wall_y_min",
        true,
        r.y_min,
        r.x_min,
        r.x_max,
        r.door_wall == "y_min",
    );
    push(
        "wall_y_max",
        true,
        r.y_max,
        r.x_min,
        r.x_max,
        r.door_wall == "y_max",
    );
    out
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
    fn shipped_scenarios_load_and_draw_deterministically() {
        for f in ["scenarios/ser.toml", "scenarios/ver.toml"] {
            let s = Scenario::load(asset(f)).unwrap();
            let a = s.draw(3);
            let b = s.draw(3);
            assert_eq!(a, b);
            assert_ne!(a.physics, s.draw(4).physics);
            for c in &a.cubes {
                let t = a.table(&c.table).unwrap();
                assert!(
                    t.contains(c.x, c.y, c.size / 2.0 - 1e-9),
                    "{f}: cube off its table"
                );
            }
            let json = serde_json::to_string(&a).unwrap();
            let back: EpisodeDraw = serde_json::from_str(&json).unwrap();
            assert_eq!(a, back);
        }
    }

    #[test]
    fn every_shipped_scenario_passes_the_layout_checks() {
        let dir = asset("scenarios");
        let heldout = dir.join("heldout");
        let mut n = 0;
        for d in [&dir, &heldout] {
            for e in std::fs::read_dir(d).unwrap().flatten() {
                if e.path().extension().is_some_and(|x| x == "toml") {
                    Scenario::load(e.path()).unwrap();
                    n += 1;
                }
            }
        }
        assert!(n >= 13, "{n} scenario files");
    }

    #[test]
    fn ver_moves_tables_but_ser_does_not() {
        let ser = Scenario::load(asset("scenarios/ser.toml")).unwrap();
        let ver = Scenario::load(asset("scenarios/ver.toml")).unwrap();
        assert_eq!(ser.draw(1).tables, ser.draw(2).tables);
        assert_ne!(ver.draw(1).tables, ver.draw(2).tables);
    }

    #[test]
    fn the_random_world_varies_the_doorway_and_the_noise_and_ser_does_not() {
        let r = Scenario::load(asset("scenarios/random.toml")).unwrap();
        let draws: Vec<EpisodeDraw> = (0..20).map(|s| r.draw(s)).collect();
        let centers: Vec<f64> = draws.iter().map(|d| d.room.door_center).collect();
        assert!(centers.iter().any(|&c| c < 0.5) && centers.iter().any(|&c| c > 1.1));
        assert!(draws
            .iter()
            .all(|d| (0.95..=1.3).contains(&d.room.door_width)));
        let ft: Vec<f64> = draws.iter().map(|d| d.noise.ft_noise).collect();
        assert!(
            ft.iter().any(|&x| x < 0.25) && ft.iter().any(|&x| x > 0.35),
            "{ft:?}"
        );
        assert_eq!(r.draw(3), r.draw(3));
        // Without a [variation] section the room and the noise are the file's.
        for f in ["scenarios/ser.toml", "scenarios/ver.toml"] {
            let s = Scenario::load(asset(f)).unwrap();
            assert!(s.variation.is_none());
            let d = s.draw(5);
            assert_eq!(d.room, s.room);
            assert_eq!(d.noise, s.noise);
        }
        for f in ["layout", "sizes", "noise"] {
            Scenario::load(asset(&format!("scenarios/heldout/{f}.toml"))).unwrap();
        }
    }

    #[test]
    fn a_doorway_that_can_leave_its_wall_is_rejected() {
        let text = std::fs::read_to_string(asset("scenarios/random.toml")).unwrap();
        let bad = text.replacen(
            "door_center = { uniform = [-0.3, 1.6] }",
            "door_center = { uniform = [-0.3, 2.3] }",
            1,
        );
        assert_ne!(bad, text);
        let e = Scenario::from_toml_str(&bad, Path::new("x.toml")).unwrap_err();
        assert!(e.to_string().contains("variation.door_center"), "{e}");
        let bad = text.replacen("noise_scale =", "noise_scael =", 1);
        let e = Scenario::from_toml_str(&bad, Path::new("x.toml")).unwrap_err();
        assert!(e.to_string().contains("noise_scael"), "{e}");
    }

    #[test]
    fn a_misspelt_key_inside_a_section_is_an_error_naming_it() {
        // `heigth` in [[tables]] and `grip_frictoin` in [physics] were silently ignored, so the
        // scene ran with the defaults the user meant to change.
        let text = std::fs::read_to_string(asset("scenarios/ser.toml")).unwrap();
        for (good, bad) in [
            ("height = 0.72", "heigth = 0.72"),
            ("grip_friction =", "grip_frictoin ="),
        ] {
            assert!(text.contains(good), "{good}");
            let typo = text.replacen(good, bad, 1);
            let e = Scenario::from_toml_str(&typo, Path::new("typo.toml"))
                .unwrap_err()
                .to_string();
            let key = bad.split(' ').next().unwrap();
            assert!(e.contains("typo.toml") && e.contains(key), "{e}");
        }
    }

    /// Issue 16: tables outside the room's walls, inside a wall or on top of each other, and a
    /// cube set beside its table, were accepted.
    #[test]
    fn tables_in_a_wall_or_on_each_other_and_cubes_off_their_table_are_refused() {
        let text = std::fs::read_to_string(asset("scenarios/ser.toml")).unwrap();
        let table_b = "name = \"TableB\"\nx = 6.3\n";
        assert!(text.contains(table_b));
        for (good, bad, field, needle) in [
            // TableB's centre on the west wall (x 4.0).
            (
                table_b,
                "name = \"TableB\"\nx = 4.1\n",
                "tables.TableB",
                "wall_x_min",
            ),
            // Over its range, TableB can reach the east wall.
            (
                table_b,
                "name = \"TableB\"\nx = { uniform = [6.3, 7.9] }\n",
                "tables.TableB",
                "wall_x_max",
            ),
            // TableA moved onto TableB.
            (
                "name = \"TableA\"\nx = 2.0\ny = 0.0",
                "name = \"TableA\"\nx = 6.0\ny = 0.0",
                "tables.TableA",
                "overlap TableB",
            ),
        ] {
            let bad_text = text.replacen(good, bad, 1);
            assert_ne!(bad_text, text, "{bad}");
            let e = Scenario::from_toml_str(&bad_text, Path::new("layout.toml"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("layout.toml") && e.contains(field) && e.contains(needle),
                "{needle}: {e}"
            );
        }
        let cube = text.find("[[cubes]]").unwrap();
        let dx = cube + text[cube..].find("dx = ").unwrap();
        let end = dx + text[dx..].find('\n').unwrap();
        let off = format!("{}dx = 1.5{}", &text[..dx], &text[end..]);
        let e = Scenario::from_toml_str(&off, Path::new("cube.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cube.toml") && e.contains(".dx") && e.contains("off TableA"),
            "{e}"
        );
    }

    #[test]
    fn malformed_toml_names_the_file() {
        let e = Scenario::from_toml_str("name = ", Path::new("broken.toml")).unwrap_err();
        let s = e.to_string();
        assert!(s.contains("broken.toml") && s.contains("malformed"), "{s}");
    }

    #[test]
    fn empty_uniform_range_is_rejected() {
        let text = std::fs::read_to_string(asset("scenarios/ser.toml")).unwrap();
        let bad = text.replacen(
            "cube_mass = { uniform = [0.15, 0.9] }",
            "cube_mass = { uniform = [0.9, 0.15] }",
            1,
        );
        assert_ne!(bad, text);
        let e = Scenario::from_toml_str(&bad, Path::new("x.toml")).unwrap_err();
        assert!(
            e.to_string().contains("physics.cube_mass") && e.to_string().contains("empty"),
            "{e}"
        );
        let bad = text.replacen("door_wall = \"x_min\"", "door_wall = \"ceiling\"", 1);
        let e = Scenario::from_toml_str(&bad, Path::new("x.toml")).unwrap_err();
        assert!(e.to_string().contains("door_wall"), "{e}");
    }
}
