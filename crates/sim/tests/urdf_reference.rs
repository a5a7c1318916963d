//! Issue 17, item 4: planguard's forward kinematics of third-party arms (Franka Panda with its
//! mimic finger, KUKA iiwa, UR5, xArm6) against tip poses computed by an independent tool
//! (yourdfpy, cross-checked with pybullet) and stored with their provenance in
//! assets/robots/third_party/reference_poses.json by scripts/urdf_reference_poses.py. No Python
//! is needed here.

use planguard_sim::{Iso3, KinematicChain, Mat3};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// 1 mm and 1 mrad, the issue's tolerance.
const TOL_M: f64 = 1e-3;
const TOL_RAD: f64 = 1e-3;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn references() -> Value {
    let p = repo().join("assets/robots/third_party/reference_poses.json");
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn pose(c: &Value) -> Iso3 {
    let xyz = floats(&c["xyz"]);
    let rows: Vec<Vec<f64>> = c["rotation"]
        .as_array()
        .unwrap()
        .iter()
        .map(floats)
        .collect();
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        r[i].copy_from_slice(&rows[i]);
    }
    Iso3::new(Mat3(r), [xyz[0], xyz[1], xyz[2]])
}

/// Position (m) and rotation (rad) distance between two poses.
fn distance(a: &Iso3, b: &Iso3) -> (f64, f64) {
    let d: f64 = (0..3).map(|i| (a.trans[i] - b.trans[i]).powi(2)).sum();
    (d.sqrt(), a.rot.angle_to(&b.rot))
}

fn load(chain: &Value, text: Option<&str>) -> KinematicChain {
    let path = repo().join(chain["urdf"].as_str().unwrap());
    let base = chain["base"].as_str();
    let tip = chain["tip"].as_str().unwrap();
    match text {
        None => KinematicChain::load(&path, base, tip),
        Some(t) => KinematicChain::from_urdf_str(t, &path, base, tip),
    }
    .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_reference_pose_is_matched_within_1_mm_and_1_mrad() {
    let refs = references();
    assert_eq!(refs["tool"]["name"], "yourdfpy");
    let chains = refs["chains"].as_array().unwrap();
    let tips: Vec<&str> = chains.iter().map(|c| c["tip"].as_str().unwrap()).collect();
    for tip in [
        "panda_hand",
        "panda_rightfinger",
        "lbr_iiwa_link_7",
        "tool0",
        "link6",
    ] {
        assert!(tips.contains(&tip), "no reference for {tip}");
    }
    let (mut worst_m, mut worst_rad) = (0.0f64, 0.0f64);
    for chain in chains {
        let c = load(chain, None);
        let names: Vec<&str> = chain["inputs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(c.input_names(), names, "{}", chain["urdf"]);
        let configs = chain["configurations"].as_array().unwrap();
        assert!(configs.len() >= 3);
        for (k, cfg) in configs.iter().enumerate() {
            let q = floats(&cfg["joints"]);
            let (dm, dr) = distance(&c.fk(&q).unwrap(), &pose(cfg));
            assert!(
                dm < TOL_M && dr < TOL_RAD,
                "{} {} configuration {k}: {dm} m, {dr} rad from the reference",
                chain["urdf"],
                c.tip
            );
            worst_m = worst_m.max(dm);
            worst_rad = worst_rad.max(dr);
            // The comparison can fail: the next configuration's reference is far from this pose.
            let next = &configs[(k + 1) % configs.len()];
            let (om, or) = distance(&c.fk(&q).unwrap(), &pose(next));
            assert!(om > 10.0 * TOL_M || or > 10.0 * TOL_RAD, "{om} {or}");
        }
    }
    println!("largest difference to the reference: {worst_m:.1e} m, {worst_rad:.1e} rad");
}

#[test]
fn a_two_millimetre_change_to_the_panda_is_caught() {
    let refs = references();
    let chain = refs["chains"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["tip"] == "panda_hand")
        .unwrap();
    let path = repo().join(chain["urdf"].as_str().unwrap());
    let text = std::fs::read_to_string(path).unwrap();
    let good = r#"<origin rpy="1.57079632679 0 0" xyz="0.0825 0 0"/>"#;
    assert_eq!(text.matches(good).count(), 1);
    let bad = text.replace(
        good,
        r#"<origin rpy="1.57079632679 0 0" xyz="0.0845 0 0"/>"#,
    );
    let c = load(chain, Some(&bad));
    let cfg = &chain["configurations"][1];
    let (dm, _) = distance(&c.fk(&floats(&cfg["joints"])).unwrap(), &pose(cfg));
    assert!(dm > TOL_M, "a 2 mm longer link went unnoticed ({dm} m)");
}

#[test]
fn the_panda_right_finger_follows_the_left_finger_joint() {
    let refs = references();
    let chain = refs["chains"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["tip"] == "panda_rightfinger")
        .unwrap();
    let c = load(chain, None);
    let finger = c.joints.last().unwrap();
    assert_eq!(finger.spec.name, "panda_finger_joint2");
    assert_eq!(finger.mimic.as_ref().unwrap().joint, "panda_finger_joint1");
    // Opening the fingers moves the right finger: ignoring the mimic would miss it.
    let cfg = chain["configurations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|cfg| floats(&cfg["joints"])[7] > 0.01)
        .expect("a configuration with the fingers open");
    let mut closed = floats(&cfg["joints"]);
    closed[7] = 0.0;
    let (dm, _) = distance(&c.fk(&closed).unwrap(), &pose(cfg));
    assert!(dm > 0.01, "{dm}");
}
