//! `planguard robot`: inspect a robot description (joint table and forward kinematics): the
//! simulator's Fetch-like robot, or with `--tip` any URDF's serial chain (cmd_robot/chain.rs).

mod chain;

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
    /// Print the joint table and forward kinematics: for the simulator's Fetch-like robot the
    /// pose of gripper_link in base_link; with --tip, for any URDF's serial chain, the tip's pose
    /// in the base link.
    #[command(after_help = "\
Examples:
  planguard robot check assets/robots/fetch.urdf
  planguard robot check assets/robots/fetch.urdf --joints 0,-0.6,0,1.6,0,0.6,0 --torso 0.3 --json
  planguard robot check assets/robots/third_party/franka_panda/panda.urdf --tip panda_hand --joints 0,-0.785,0,-2.356,0,1.571,0.785
  planguard robot check assets/robots/third_party/franka_panda/panda.urdf --tip panda_rightfinger --json
  planguard robot check assets/robots/third_party/ur5/ur5.urdf --base base_link --tip tool0

Without --tip the file must be Fetch-like (base_link, a prismatic torso, seven arm joints,
gripper_link with two fingers: docs/robot.md); another robot is refused with its leaf links,
the candidates for --tip. With --tip, --joints are the chain's joint values in the order the
table's `input` column numbers them: the non-mimic movable joints from the base to the tip,
then the joints driving mimic joints of the chain that are not on it (a Panda's right finger
follows panda_finger_joint1). Mimic joints take no value of their own (value = multiplier x
driver + offset). Missing --joints means all zeros. The JSON is described in docs/robot.md.")]
    Check(CheckArgs),
}

#[derive(Args, Debug)]
struct CheckArgs {
    /// The URDF file.
    file: PathBuf,
    /// The chain's tip link, for any robot (see below); without it the file must be Fetch-like.
    #[arg(long)]
    tip: Option<String>,
    /// The chain's base link, in whose frame the tip's pose is given (default: the URDF's root
    /// link).
    #[arg(long, requires = "tip")]
    base: Option<String>,
    /// Joint values (rad or m), comma-separated: the seven arm joints, or with --tip the chain's
    /// input joints in order (non-mimic movable joints from base to tip, then drivers of mimic
    /// joints that are off the chain).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    joints: Option<Vec<f64>>,
    /// Torso height (m); Fetch-like robots only (without --tip).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_hyphen_values = true,
        conflicts_with = "tip"
    )]
    torso: f64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `planguard robot`.
pub fn run(args: RobotArgs) -> anyhow::Result<()> {
    match args.command {
        RobotCommand::Check(a) => match &a.tip {
            Some(tip) => chain::check(&a.file, a.base.as_deref(), tip, a.joints.as_deref(), a.json),
            None => check(a),
        },
    }
}

/// Loads a Fetch-like robot. A robot without Fetch's `base_link` and `gripper_link` (another
/// robot, not a broken Fetch) is told to give --tip, with its leaf links as the candidates.
fn load_fetch_like(file: &std::path::Path) -> anyhow::Result<RobotModel> {
    let e = match RobotModel::load(file) {
        Ok(m) => return Ok(m),
        Err(e @ SimError::RobotStructure { .. }) => e,
        Err(e) => return Err(e.into()),
    };
    let other_robot = matches!(
        planguard_sim::KinematicChain::load(file, Some("base_link"), "gripper_link"),
        Err(SimError::UnknownLink { .. })
    );
    match planguard_sim::leaf_links(file) {
        Ok(leaves) if other_robot && !leaves.is_empty() => Err(anyhow::anyhow!(
            "{e}; without --tip `robot check` reads only Fetch-like robots (docs/robot.md); for any serial chain give --tip LINK, one of the leaf links: {}",
            leaves.join(", ")
        )),
        _ => Err(e.into()),
    }
}

fn check(a: CheckArgs) -> anyhow::Result<()> {
    let m = load_fetch_like(&a.file)?;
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
    let rpy = t.rot.to_rpy();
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
