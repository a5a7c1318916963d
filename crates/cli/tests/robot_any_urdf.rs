//! Issue 17, item 4: `planguard robot check FILE --tip LINK` on third-party arms gives the tip
//! poses an independent tool computed (yourdfpy, cross-checked with pybullet; stored in
//! assets/robots/third_party/reference_poses.json by scripts/urdf_reference_poses.py), within
//! 1 mm and 1 mrad; bad requests are clear errors. No Python is needed.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn planguard(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planguard"))
        .current_dir(repo())
        .args(args)
        .output()
        .unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(floats).collect()
}

/// Position (m) and rotation (rad) distance of two poses given as xyz and row-major matrices.
fn distance(xyz: &[f64], rot: &[Vec<f64>], rxyz: &[f64], rrot: &[Vec<f64>]) -> (f64, f64) {
    let dp: f64 = (0..3).map(|i| (xyz[i] - rxyz[i]).powi(2)).sum();
    // trace(R^T R_ref) and the skew part of R^T R_ref give the angle between them.
    let m = |i: usize, j: usize| (0..3).map(|k| rot[k][i] * rrot[k][j]).sum::<f64>();
    let tr = m(0, 0) + m(1, 1) + m(2, 2);
    let s = [m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)];
    let sn = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
    (dp.sqrt(), (sn / 2.0).atan2((tr - 1.0) / 2.0))
}

fn check_json(chain: &Value, joints: &[f64]) -> Value {
    let list = joints
        .iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let mut args = vec![
        "robot",
        "check",
        chain["urdf"].as_str().unwrap(),
        "--tip",
        chain["tip"].as_str().unwrap(),
        "--joints",
        &list,
        "--json",
    ];
    if let Some(b) = chain["base"].as_str() {
        args.extend(["--base", b]);
    }
    let out = planguard(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn robot_check_gives_the_reference_tip_poses_of_panda_iiwa_ur5_and_xarm() {
    let refs: Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("assets/robots/third_party/reference_poses.json"))
            .unwrap(),
    )
    .unwrap();
    let chains = refs["chains"].as_array().unwrap();
    let mut panda_hand = 0;
    for chain in chains {
        let configs = chain["configurations"].as_array().unwrap();
        for (k, cfg) in configs.iter().enumerate() {
            let doc = check_json(chain, &floats(&cfg["joints"]));
            assert_eq!(doc["inputs"], chain["inputs"]);
            let xyz = floats(&doc["tip_pose"]["xyz"]);
            let rot = matrix(&doc["tip_pose"]["rotation"]);
            let (dm, dr) = distance(&xyz, &rot, &floats(&cfg["xyz"]), &matrix(&cfg["rotation"]));
            assert!(
                dm < 1e-3 && dr < 1e-3,
                "{} -> {} configuration {k}: {dm} m, {dr} rad off the reference",
                chain["urdf"],
                chain["tip"]
            );
            // The quaternion is the same rotation as the reference's (up to sign).
            let q = floats(&doc["tip_pose"]["quaternion_xyzw"]);
            let rq = floats(&cfg["quaternion_xyzw"]);
            let dot: f64 = (0..4).map(|i| q[i] * rq[i]).sum();
            assert!(dot.abs() > 1.0 - 1e-6, "quaternion {q:?} vs {rq:?}");
            // And it can fail: another configuration's reference is far from this pose.
            let other = &configs[(k + 1) % configs.len()];
            let (om, or) = distance(
                &xyz,
                &rot,
                &floats(&other["xyz"]),
                &matrix(&other["rotation"]),
            );
            assert!(om > 0.01 || or > 0.01, "{om} {or}");
            if chain["tip"] == "panda_hand" {
                panda_hand += 1;
            }
        }
    }
    assert!(panda_hand >= 3, "the Panda's hand at 3 configurations");
}

#[test]
fn the_text_output_has_the_joint_table_with_the_mimic_joint_and_the_pose() {
    let p = "assets/robots/third_party/franka_panda/panda.urdf";
    let out = planguard(&[
        "robot",
        "check",
        p,
        "--tip",
        "panda_rightfinger",
        "--joints",
        "0,0,0,0,0,0,0,0.03",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let finger = text
        .lines()
        .find(|l| l.starts_with("panda_finger_joint2"))
        .unwrap();
    assert!(
        finger.contains("mimic") && finger.contains("panda_finger_joint1"),
        "{text}"
    );
    assert!(text.contains("input 8 is panda_finger_joint1"), "{text}");
    assert!(
        text.contains("panda_rightfinger in panda_link0: x "),
        "{text}"
    );
    assert!(text.contains("quaternion"), "{text}");
}

#[test]
fn bad_requests_are_errors_naming_what_to_give() {
    let p = "assets/robots/third_party/franka_panda/panda.urdf";
    let err = |args: &[&str]| {
        let out = planguard(args);
        assert!(!out.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    // A non-Fetch robot without --tip: the leaf links are the candidates.
    let e = err(&["robot", "check", p]);
    assert!(
        e.contains(p) && e.contains("--tip") && e.contains("panda_grasptarget"),
        "{e}"
    );
    let e = err(&[
        "robot",
        "check",
        p,
        "--tip",
        "panda_hand",
        "--joints",
        "0,0",
    ]);
    assert!(
        e.contains("expected 7 joint values") && e.contains("panda_joint7") && e.contains("got 2"),
        "{e}"
    );
    let e = err(&["robot", "check", p, "--tip", "hand"]);
    assert!(
        e.contains("no link named `hand`") && e.contains("panda_link0"),
        "{e}"
    );
    let e = err(&[
        "robot",
        "check",
        p,
        "--base",
        "panda_hand",
        "--tip",
        "panda_link2",
    ]);
    assert!(e.contains("not below `panda_hand`"), "{e}");
    let e = err(&[
        "robot",
        "check",
        p,
        "--tip",
        "panda_hand",
        "--joints",
        "0,0,0,NaN,0,0,0",
    ]);
    assert!(
        e.contains("panda_joint4") && e.contains("not a finite"),
        "{e}"
    );
    // --torso is Fetch's; --base needs --tip.
    err(&["robot", "check", p, "--tip", "panda_hand", "--torso", "0.1"]);
    err(&["robot", "check", p, "--base", "panda_link0"]);
}

#[test]
fn fetch_without_tip_is_read_as_before_and_with_tip_agrees() {
    let fetch = "assets/robots/fetch.urdf";
    let out = planguard(&["robot", "check", fetch, "--json"]);
    assert!(out.status.success());
    let old: Value = serde_json::from_slice(&out.stdout).unwrap();
    let gx = floats(&old["gripper_link"]["xyz"]);
    assert!(
        (gx[0] - 1.128).abs() < 5e-4 && (gx[2] - 0.786).abs() < 5e-4,
        "{gx:?}"
    );
    let out = planguard(&["robot", "check", fetch, "--tip", "gripper_link", "--json"]);
    assert!(out.status.success());
    let new: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(new["base"], "base_link");
    assert_eq!(floats(&new["tip_pose"]["xyz"]), gx);
}
