//! `planguard robot`: inspect a robot description (joint table and forward kinematics).

use clap::{Args, Subcommand};
use planguard_sim::{JointKind, RobotModel, SimError};
use std::path::PathBuf;

/// Arguments of `planguard robot`.
#[derive(Args, Debug)]
pub struct RobotArgs {
    #[command(subcommand)]
    command: RobotCommand,
}

#[derive(Subcommand, Debug)]
enum RobotCommand {
    /// Print the joint table and the pose of gripper_link in base_link (forward kinematics).
    #[command(
        after_help = "Examples:\n  planguard robot check assets/robots/fetch.urdf\n  planguard robot check assets/robots/fetch.urdf --joints 0,-0.6,0,1.6,0,0.6,0 --torso 0.3 --json"
    )]
    Check(CheckArgs),
}

#[derive(Args, Debug)]
struct CheckArgs {
    /// The URDF file.
    file: PathBuf,
    /// Seven arm joint values (rad), comma-separated.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    joints: Option<Vec<f64>>,
    /// Torso height (m).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    torso: f64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `planguard robot`.
pub fn run(args: RobotArgs) -> anyhow::Result<()> {
    match args.command {
        RobotCommand::Check(a) => check(a),
    }
}

fn check(a: CheckArgs) -> anyhow::Result<()> {
    let m = RobotModel::load(&a.file)?;
    let q: [f64; 7] = match &a.joints {
        None => [0.0; 7],
        Some(v) => {
            if v.len() != 7 {
                return Err(SimError::Shape {
                    what: "--joints".into(),
                    expected: 7,
                    got: v.len(),
                }
                .into());
            }
            if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                anyhow::bail!("--joints contains a non-finite value ({x})");
            }
            let mut q = [0.0; 7];
            q.copy_from_slice(v);
            q
        }
    };
    if !a.torso.is_finite() {
        anyhow::bail!("--torso must be finite");
    }
    let mut warnings = Vec::new();
    let tj = m.torso_joint();
    if a.torso < tj.lower || a.torso > tj.upper {
        warnings.push(format!(
            "torso {} outside [{}, {}]",
            a.torso, tj.lower, tj.upper
        ));
    }
    for (k, j) in m.arm_joints().iter().enumerate() {
        if j.kind == JointKind::Revolute && (q[k] < j.lower || q[k] > j.upper) {
            warnings.push(format!(
                "{} = {} outside [{}, {}]",
                j.name, q[k], j.lower, j.upper
            ));
        }
    }
    let t = m.fk(a.torso, &q);
    let rpy = {
        let r = t.rot.0;
        let pitch = (-r[2][0]).asin();
        let roll = r[2][1].atan2(r[2][2]);
        let yaw = r[1][0].atan2(r[0][0]);
        [roll, pitch, yaw]
    };
    if a.json {
        let v = serde_json::json!({
            "robot": m.name, "file": a.file, "joints": m.chain, "fingers": [m.finger_r, m.finger_l],
            "torso": a.torso, "arm": q,
            "gripper_link": { "xyz": t.trans, "rpy": rpy, "rotation": t.rot.0 },
            "warnings": warnings,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("robot {} ({})", m.name, a.file.display());
    println!(
        "{:<24} {:<11} {:<20} {:<10} {:>9} {:>9} {:>8} {:>7}",
        "joint", "type", "parent", "axis", "lower", "upper", "effort", "vel"
    );
    for j in m.chain.iter().chain([&m.finger_r, &m.finger_l]) {
        let kind = format!("{:?}", j.kind).to_lowercase();
        let axis = format!("{:.0},{:.0},{:.0}", j.axis[0], j.axis[1], j.axis[2]);
        let (lo, hi) = if j.kind == JointKind::Fixed || j.kind == JointKind::Continuous {
            ("-".to_string(), "-".to_string())
        } else {
            (format!("{:.4}", j.lower), format!("{:.4}", j.upper))
        };
        println!(
            "{:<24} {:<11} {:<20} {:<10} {:>9} {:>9} {:>8.2} {:>7.3}",
            j.name, kind, j.parent, axis, lo, hi, j.effort, j.velocity
        );
    }
    println!(
        "torso {:.4} m, arm [{}]",
        a.torso,
        q.iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "gripper_link in base_link: x {:.4}  y {:.4}  z {:.4}  roll {:.4}  pitch {:.4}  yaw {:.4}",
        t.trans[0], t.trans[1], t.trans[2], rpy[0], rpy[1], rpy[2]
    );
    for w in warnings {
        println!("warning: {w}");
    }
    Ok(())
}
