//! The MJCF model (`slimdog-sim mjcf`) opened in MuJoCo itself (the `mujoco` Python package,
//! `pip install mujoco==3.17.0`): it loads, it is the robot (its mass, its twelve servos, one
//! tendon a rope line), and the self-test's rig checks measured on it come out as physics says
//! they must (`tests/mujoco/selftest.py`). Skips, saying why, where MuJoCo is not installed.
//!
//! The figures beside rapier's are in docs/MEASUREMENTS.md; the bounds here are the physical
//! ones (a limp robot hung on the rope hangs on it, a standing robot under a slack rope stands
//! on its feet, a high support carries most but not all of a standing robot), not rapier's
//! numbers.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::Command;

use slimdog_config::{RobotConfig, SERVO_COUNT};

/// Why MuJoCo cannot be used here, if it cannot.
fn mujoco_missing() -> Option<String> {
    match Command::new("python3")
        .args(["-c", "import mujoco; print(mujoco.__version__)"])
        .output()
    {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(format!(
            "the mujoco Python package is not installed (pip install mujoco==3.17.0): {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        )),
        Err(e) => Some(format!("python3 cannot be run: {e}")),
    }
}

#[test]
fn the_mjcf_model_loads_in_mujoco_and_hangs_stands_and_carries_as_the_rig_must() {
    if let Some(why) = mujoco_missing() {
        eprintln!(
            "the_mjcf_model_loads_in_mujoco_and_hangs_stands_and_carries_as_the_rig_must: skipped: {why}"
        );
        return;
    }
    let robot = RobotConfig::embedded_default().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let files: Vec<String> = [0.325, 0.39, 0.475]
        .iter()
        .map(|h| {
            let path = dir.path().join(format!("slimdog-{h}.xml"));
            std::fs::write(
                &path,
                slimdog_sim::mjcf::mjcf(&robot, Some(*h), slimdog_sim::mjcf::Drive::PositionServos)
                    .unwrap(),
            )
            .unwrap();
            path.display().to_string()
        })
        .collect();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mujoco/selftest.py");
    let out = Command::new("python3")
        .arg(&script)
        .args(&files)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}");
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    let f = |k: &str| r[k].as_f64().unwrap();
    assert!((f("total_mass_kg") - robot.robot.total_mass_kg).abs() < 1e-9);
    assert_eq!(f("hinges") as usize, SERVO_COUNT);
    assert_eq!(f("servos") as usize, SERVO_COUNT);
    assert_eq!(f("tendons") as usize, robot.rig.line_count());
    assert_eq!(f("timestep_s"), robot.sim.physics_dt_s);
    // Limp at 32.5 cm the robot hangs on the rope (rapier: 1.00; MuJoCo measured 0.977: a
    // folded foot still touches the floor) and stays upright (MuJoCo 0.98 here; rapier 0.98,
    // its lowest over the schedule's heights).
    assert!(f("limp_rope_share") > 0.95, "{}", f("limp_rope_share"));
    assert!(f("limp_up_z_min_32_5") > 0.9);
    // Limp at 39 cm: the body hangs below the support height by the stretch that carries its
    // weight (rapier 0.335 m, MuJoCo 0.337 m), not on the floor and not at the support.
    let hang = f("limp_body_height_39_m");
    assert!(hang > 0.25 && hang < 0.39, "{hang}");
    // Standing at 32.5 cm (below the standing body's bottom, 0.40 m: a slack rope) the feet
    // carry the robot; at 47.5 cm the rope carries most of it (rapier 0.77, MuJoCo 0.78).
    assert!(f("stand_robot_share") > 0.99, "{}", f("stand_robot_share"));
    let stand = f("stand_body_height_m");
    assert!(
        (stand - robot.controller.stance_height_m).abs() < 0.02,
        "{stand}"
    );
    let high = f("high_support_rope_share");
    assert!(high > 0.5 && high < 0.95, "{high}");
}
