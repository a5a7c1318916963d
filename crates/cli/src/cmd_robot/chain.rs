//! `planguard robot check FILE --tip LINK`: any URDF's serial chain, its joint table and the
//! tip's pose in the base frame (text, or JSON whose fields docs/robot.md "Other robots" lists).

use planguard_sim::{ChainJoint, Iso3, JointKind, KinematicChain, Mimic, V3};
use serde::Serialize;
use std::path::Path;

/// One row of the JSON joint table.
#[derive(Serialize)]
struct JointRow<'a> {
    name: &'a str,
    #[serde(rename = "type")]
    kind: JointKind,
    parent: &'a str,
    child: &'a str,
    origin_xyz: V3,
    origin_rpy: V3,
    axis: V3,
    /// `None` (null) for fixed and continuous joints.
    lower: Option<f64>,
    upper: Option<f64>,
    effort: f64,
    velocity: f64,
    /// Index into `inputs` of the value moving this joint; null for a fixed joint.
    input: Option<usize>,
    mimic: Option<&'a Mimic>,
    /// The joint's value in this configuration (0 for a fixed joint).
    value: f64,
}

/// The tip's pose, four ways.
#[derive(Serialize)]
struct PoseOut {
    xyz: V3,
    rpy: V3,
    rotation: [[f64; 3]; 3],
    quaternion_xyzw: [f64; 4],
}

/// The whole JSON document.
#[derive(Serialize)]
struct ChainOut<'a> {
    robot: &'a str,
    file: &'a Path,
    base: &'a str,
    tip: &'a str,
    inputs: Vec<&'a str>,
    values: &'a [f64],
    joints: Vec<JointRow<'a>>,
    tip_pose: PoseOut,
    warnings: Vec<String>,
}

fn limits(j: &ChainJoint) -> Option<(f64, f64)> {
    matches!(j.spec.kind, JointKind::Revolute | JointKind::Prismatic)
        .then_some((j.spec.lower, j.spec.upper))
}

/// A number with at most 4 decimals and no trailing zeros (`0`, `-1`, `0.7071`).
fn short(v: f64) -> String {
    let s = fixed4(v);
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Prints the chain of `file` from `base` (default: root) to `tip` at joint values `joints`
/// (default zeros).
pub fn check(
    file: &Path,
    base: Option<&str>,
    tip: &str,
    joints: Option<&[f64]>,
    json: bool,
) -> anyhow::Result<()> {
    let c = KinematicChain::load(file, base, tip)?;
    let zeros = vec![0.0; c.inputs.len()];
    let q = joints.unwrap_or(&zeros);
    let values = c.joint_values(q)?;
    let t = c.fk(q)?;
    let warnings = c.limit_warnings(q)?;
    if json {
        let doc = ChainOut {
            robot: &c.robot,
            file,
            base: &c.base,
            tip: &c.tip,
            inputs: c.input_names(),
            values: q,
            joints: c
                .joints
                .iter()
                .zip(&values)
                .map(|(j, &value)| JointRow {
                    name: &j.spec.name,
                    kind: j.spec.kind,
                    parent: &j.spec.parent,
                    child: &j.spec.child,
                    origin_xyz: j.spec.origin_xyz,
                    origin_rpy: j.origin_rpy,
                    axis: j.spec.axis,
                    lower: limits(j).map(|l| l.0),
                    upper: limits(j).map(|l| l.1),
                    effort: j.spec.effort,
                    velocity: j.spec.velocity,
                    input: j.input,
                    mimic: j.mimic.as_ref(),
                    value,
                })
                .collect(),
            tip_pose: pose_out(&t),
            warnings,
        };
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    print_table(&c, &values);
    println!(
        "joints [{}]",
        q.iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    print_pose(&c, &t);
    for w in warnings {
        println!("warning: {w}");
    }
    Ok(())
}

fn pose_out(t: &Iso3) -> PoseOut {
    PoseOut {
        xyz: t.trans,
        rpy: t.rot.to_rpy(),
        rotation: t.rot.0,
        quaternion_xyzw: t.rot.to_quaternion(),
    }
}

fn print_table(c: &KinematicChain, values: &[f64]) {
    println!(
        "robot {} ({}): chain {} -> {}, {} joint values ({})",
        c.robot,
        c.path.display(),
        c.base,
        c.tip,
        c.inputs.len(),
        c.input_names().join(", ")
    );
    println!(
        "{:<26} {:<10} {:<22} {:<14} {:>9} {:>9} {:>9}  input",
        "joint", "type", "child", "axis", "lower", "upper", "value"
    );
    for (j, v) in c.joints.iter().zip(values) {
        let kind = format!("{:?}", j.spec.kind).to_lowercase();
        let (axis, lo, hi, val) = if j.spec.kind == JointKind::Fixed {
            ("-".into(), "-".into(), "-".into(), "-".into())
        } else {
            let a = j.spec.axis;
            let (lo, hi) = limits(j).map_or(("-".into(), "-".into()), |(l, u)| {
                (format!("{l:.4}"), format!("{u:.4}"))
            });
            (
                format!("{},{},{}", short(a[0]), short(a[1]), short(a[2])),
                lo,
                hi,
                format!("{v:.4}"),
            )
        };
        let input = match (j.input, &j.mimic) {
            (None, _) => "-".to_string(),
            (Some(k), None) => format!("{}", k + 1),
            (Some(k), Some(m)) => format!(
                "mimic: {} x #{} {} + {}",
                short(m.multiplier),
                k + 1,
                m.joint,
                short(m.offset)
            ),
        };
        println!(
            "{:<26} {:<10} {:<22} {:<14} {:>9} {:>9} {:>9}  {input}",
            j.spec.name, kind, j.spec.child, axis, lo, hi, val
        );
    }
    for (k, d) in c.inputs.iter().enumerate() {
        if !c.joints.iter().any(|j| j.spec.name == d.name) {
            println!(
                "input {} is {} (off the chain: it drives a mimic joint), {} in [{:.4}, {:.4}]",
                k + 1,
                d.name,
                format!("{:?}", d.kind).to_lowercase(),
                d.lower,
                d.upper
            );
        }
    }
}

/// `v` with 4 decimals, without the sign of a value that rounds to zero (`0.0000`, not
/// `-0.0000`).
fn fixed4(v: f64) -> String {
    let s = format!("{v:.4}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

fn print_pose(c: &KinematicChain, t: &Iso3) {
    let [r, p, y] = t.rot.to_rpy().map(fixed4);
    let [px, py, pz] = t.trans.map(fixed4);
    println!(
        "{} in {}: x {px}  y {py}  z {pz}  roll {r}  pitch {p}  yaw {y}",
        c.tip, c.base
    );
    for row in t.rot.0 {
        let [a, b, c] = row.map(fixed4);
        println!("  rotation [{a:>7} {b:>7} {c:>7}]");
    }
    let [x, y, z, w] = t.rot.to_quaternion().map(fixed4);
    println!("  quaternion x {x}  y {y}  z {z}  w {w}");
}
