//! Sweep files: the shipped one loads and expands as documented; malformed ones get one clear
//! line naming the file, the key, the value and the rule; variants change the robot as asked and
//! keep its masses consistent.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;

use slimdog_config::{OverrideOp, RobotConfig, Sweep};

const FILE: &str = "sweeps/x.toml";

const BASE: &str = r#"
[sweep]
name = "small"
experiments = ["reducing-support", "no-support"]
seeds = [3, 1]

[run]
trials = 2
trot_seconds = 2.0

[[variants]]
name = "shipped"

[[variants]]
name = "heavy"
scale = { "robot.total_mass_kg" = 1.2 }
"#;

fn load(text: &str) -> Sweep {
    Sweep::from_toml_str(Path::new(FILE), text).unwrap()
}

/// The one-line error of a malformed sweep file.
fn error(text: &str) -> String {
    let e = Sweep::from_toml_str(Path::new(FILE), text).expect_err("the file must be refused");
    let m = e.to_string();
    assert!(!m.contains('\n'), "one line: {m:?}");
    m
}

#[track_caller]
fn assert_has(message: &str, parts: &[&str]) {
    for p in parts {
        assert!(message.contains(p), "message {message:?} lacks {p:?}");
    }
}

fn edit(text: &str, from: &str, to: &str) -> String {
    assert_eq!(text.matches(from).count(), 1, "{from:?} must occur once");
    text.replacen(from, to, 1)
}

#[test]
fn the_schedules_sweep_is_three_schedules_by_twenty_seeds_on_the_shipped_robot() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/schedules.toml");
    let sweep = Sweep::load(&path).unwrap();
    assert_eq!(sweep.entries().len(), 60);
    assert_eq!(sweep.variants.len(), 1);
    assert_eq!(
        sweep.variants[0].robot,
        RobotConfig::embedded_default().unwrap()
    );
}

#[test]
fn the_shipped_sweep_is_three_schedules_by_twenty_seeds_by_four_robots() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/paper.toml");
    let sweep = Sweep::load(&path).unwrap();
    let entries = sweep.entries();
    assert_eq!(entries.len(), 240);
    let names: Vec<&str> = sweep.variants.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(
        names,
        ["shipped", "mass-x1.2", "torque-x0.8", "rope-stiffness-x2"]
    );
    let shipped = RobotConfig::embedded_default().unwrap();
    assert_eq!(sweep.variants[0].robot, shipped);
    let heavy = &sweep.variants[1].robot;
    assert!((heavy.robot.total_mass_kg - 2.52).abs() < 1e-12);
    assert!((heavy.robot.body_mass_kg - 1.3 * 1.2).abs() < 1e-12);
    assert!((heavy.geometry.hip_mass_kg - 0.07 * 1.2).abs() < 1e-12);
    assert_eq!(heavy.servo_model, shipped.servo_model);
    let weak = &sweep.variants[2].robot;
    assert!((weak.servo_model.stall_torque_nm - 3.43 * 0.8).abs() < 1e-12);
    assert_eq!(weak.robot, shipped.robot);
    let stiff = &sweep.variants[3].robot;
    assert_eq!(stiff.rig.ropes.len(), 2);
    for (r, s) in stiff.rig.ropes.iter().zip(&shipped.rig.ropes) {
        assert!((r.stiffness_n_per_m - 2.0 * s.stiffness_n_per_m).abs() < 1e-12);
        assert_eq!(r.damping_n_s_per_m, s.damping_n_s_per_m);
    }
    assert!(sweep.scheduler.is_some());
    // Each name once, each a different directory.
    let mut dirs: Vec<&str> = entries.iter().map(|e| e.dir_name.as_str()).collect();
    dirs.sort_unstable();
    dirs.dedup();
    assert_eq!(dirs.len(), 240);
    assert_eq!(entries[0].dir_name, "000-minimum-support-shipped-seed1");
    assert_eq!(
        entries[239].dir_name,
        "239-no-support-rope-stiffness-x2-seed20"
    );
}

#[test]
fn the_expansion_is_numbered_and_stable() {
    let a = load(BASE).entries();
    let b = load(BASE).entries();
    assert_eq!(a, b, "the same file expands the same");
    let dirs: Vec<&str> = a.iter().map(|e| e.dir_name.as_str()).collect();
    assert_eq!(
        dirs,
        [
            "000-reducing-support-shipped-seed3",
            "001-reducing-support-shipped-seed1",
            "002-no-support-shipped-seed3",
            "003-no-support-shipped-seed1",
            "004-reducing-support-heavy-seed3",
            "005-reducing-support-heavy-seed1",
            "006-no-support-heavy-seed3",
            "007-no-support-heavy-seed1",
        ]
    );
    for (i, e) in a.iter().enumerate() {
        assert_eq!(e.index, i);
    }
    // A variant added at the end leaves the earlier entries where they were.
    let more = format!(
        "{BASE}\n[[variants]]\nname = \"weak\"\nscale = {{ \"servo_model.stall_torque_nm\" = 0.8 }}\n"
    );
    let c = load(&more).entries();
    assert_eq!(&c[..8], &a[..]);
    assert_eq!(c.len(), 12);
}

#[test]
fn run_options_reach_the_experiments() {
    let s = load(&edit(
        BASE,
        "trot_seconds = 2.0",
        "trot_seconds = 2.0\nre_stand = false\nreplays = 2",
    ));
    for e in &s.experiments {
        assert!(!e.config.timing.re_stand, "{}", e.name);
        assert!(e.text.contains("re_stand = false"));
        assert_eq!(e.config.evaluation.replays, 2, "{}", e.name);
    }
    // 2 trials and P3 of 2 s + 2 s settle + 1 s rest, and 2 replays each of P1 and P3 of the
    // experiment's 15 s trot (+ 2 s settle + 1 s rest).
    let entry = &s.entries()[0];
    assert!(s.experiments[entry.experiment].config.evaluation.p3);
    assert!((s.simulated_s(entry) - (3.0 * 5.0 + 4.0 * 18.0)).abs() < 1e-9);
    assert_eq!(s.variants[1].overrides[0].key, "robot.total_mass_kg");
    assert_eq!(s.variants[1].overrides[0].op, OverrideOp::Scale(1.2));
}

#[test]
fn set_takes_dotted_keys_nested_or_quoted_and_indices() {
    let s = load(&format!(
        "{BASE}\n[[variants]]\nname = \"set\"\n[variants.set]\nservo_model.stall_torque_nm = 3\n\"rig.ropes[1].stiffness_n_per_m\" = 80.0\nrobot.total_mass_kg = 2.31\n"
    ));
    let r = &s.variants[2].robot;
    assert_eq!(r.servo_model.stall_torque_nm, 3.0);
    assert_eq!(r.rig.ropes[1].stiffness_n_per_m, 80.0);
    assert_eq!(r.rig.ropes[0].stiffness_n_per_m, 62.5);
    assert!((r.robot.body_mass_kg - 1.3 * 1.1).abs() < 1e-12);
}

#[test]
fn a_variant_may_name_its_physics_engine() {
    let s = load(&format!(
        "{BASE}\n[[variants]]\nname = \"shipped-mujoco\"\nphysics = \"mujoco\"\n"
    ));
    assert_eq!(s.variants[0].physics, slimdog_config::Physics::Rapier);
    assert_eq!(s.variants[2].physics, slimdog_config::Physics::Mujoco);
    // The same robot: no override.
    assert!(s.variants[2].overrides.is_empty());
    assert_eq!(s.variants[2].robot, s.variants[0].robot);
    let bad = error(&format!(
        "{BASE}\n[[variants]]\nname = \"x\"\nphysics = \"bullet\"\n"
    ));
    assert_has(&bad, &[FILE, "bullet"]);
}

#[test]
fn malformed_sweeps_get_one_clear_line() {
    // (what is changed, what the message must name)
    let cases: Vec<(String, Vec<&str>)> = vec![
        (
            edit(BASE, "seeds = [3, 1]", "seeds = [3, 1, 3]"),
            vec![FILE, "sweep.seeds[2] = 3", "twice"],
        ),
        (
            edit(BASE, "seeds = [3, 1]", "seeds = []"),
            vec![FILE, "sweep.seeds", "at least one seed"],
        ),
        (
            edit(
                BASE,
                "experiments = [\"reducing-support\", \"no-support\"]",
                "experiments = [\"reducing-support\", \"nope\"]",
            ),
            vec![
                FILE,
                "sweep.experiments[1] = \"nope\"",
                "neither a shipped experiment",
            ],
        ),
        (
            edit(
                BASE,
                "experiments = [\"reducing-support\", \"no-support\"]",
                "experiments = [\"no-support\", \"no-support\"]",
            ),
            vec![FILE, "sweep.experiments[1]", "a second time"],
        ),
        (
            edit(BASE, "name = \"small\"", "name = \"a b\""),
            vec![FILE, "sweep.name = \"a b\"", "letters, digits"],
        ),
        (
            edit(BASE, "name = \"heavy\"", "name = \"shipped\""),
            vec![FILE, "variants[1].name = \"shipped\"", "earlier variant"],
        ),
        (
            edit(BASE, "trials = 2", "trials = 0"),
            vec![FILE, "run.trials = 0", ">= 1"],
        ),
        (
            edit(BASE, "trials = 2", "trials = 61"),
            vec![FILE, "run.trials = 61", "<= the 60 trials"],
        ),
        (
            edit(BASE, "trot_seconds = 2.0", "trot_seconds = -2.0"),
            vec![FILE, "run.trot_seconds = -2", "> 0"],
        ),
        (
            edit(BASE, "trot_seconds = 2.0", "trot_second = 2.0"),
            vec![FILE, "run.trot_second", "unknown field"],
        ),
        (
            edit(BASE, "[run]", "[runs]"),
            vec![FILE, "runs", "unknown field"],
        ),
        (
            edit(BASE, "trials = 2", "trials = \"two\""),
            vec![FILE, "run.trials", "invalid type"],
        ),
        (
            edit(
                BASE,
                "\"robot.total_mass_kg\" = 1.2",
                "\"robot.total_mas_kg\" = 1.2",
            ),
            vec![
                FILE,
                "variants[1].scale.\"robot.total_mas_kg\" = 1.2",
                "no key robot.total_mas_kg",
            ],
        ),
        (
            edit(
                BASE,
                "\"robot.total_mass_kg\" = 1.2",
                "\"robot.name\" = 1.2",
            ),
            vec![
                FILE,
                "variants[1].scale.\"robot.name\"",
                "only a float can be scaled",
            ],
        ),
        (
            edit(
                BASE,
                "\"robot.total_mass_kg\" = 1.2",
                "\"robot.total_mass_kg\" = -1.0",
            ),
            vec![
                FILE,
                "variants[1].scale.\"robot.total_mass_kg\" = -1",
                "a factor must be a number > 0",
            ],
        ),
        (
            edit(
                BASE,
                "scale = { \"robot.total_mass_kg\" = 1.2 }",
                "set = { \"robot.total_mass_kg\" = \"heavy\" }",
            ),
            vec![
                FILE,
                "variants[1].set.\"robot.total_mass_kg\"",
                "is a float, not a string",
            ],
        ),
        (
            edit(
                BASE,
                "scale = { \"robot.total_mass_kg\" = 1.2 }",
                "set = { \"rig.ropes[5].stiffness_n_per_m\" = 1.0 }",
            ),
            vec![
                FILE,
                "variants[1].set.\"rig.ropes[5].stiffness_n_per_m\"",
                "2 elements, no [5]",
            ],
        ),
        (
            edit(
                BASE,
                "scale = { \"robot.total_mass_kg\" = 1.2 }",
                "scale = { \"geometry.hip_mass_kg\" = 1.2 }",
            ),
            vec![
                FILE,
                "variants[1] (heavy) = geometry.hip_mass_kg",
                "not robot.total_mass_kg",
            ],
        ),
        (
            // Both given, but not summing: the robot's own rule, named in the variant.
            edit(
                BASE,
                "scale = { \"robot.total_mass_kg\" = 1.2 }",
                "set = { \"robot.total_mass_kg\" = 2.5, \"robot.body_mass_kg\" = 1.4 }",
            ),
            vec![FILE, "variants[1] (heavy)", "robot.total_mass_kg = 2.5"],
        ),
        (
            // An override the robot's validation refuses.
            edit(
                BASE,
                "scale = { \"robot.total_mass_kg\" = 1.2 }",
                "set = { \"servo_model.stall_torque_nm\" = -1.0 }",
            ),
            vec![
                FILE,
                "variants[1] (heavy)",
                "servo_model.stall_torque_nm = -1",
                "> 0",
            ],
        ),
        (
            edit(
                BASE,
                "scale = { \"robot.total_mass_kg\" = 1.2 }",
                "scale = { \"robot.total_mass_kg\" = 1.2 }\nset = { \"robot.total_mass_kg\" = 2.0 }",
            ),
            vec![
                FILE,
                "variants[1].scale.\"robot.total_mass_kg\"",
                "also in set",
            ],
        ),
        (
            format!(
                "{BASE}\n[scheduler]\ncpus_per_task = 0\nmemory_mb = 1024\nwall_s_per_simulated_s = 1.0\ntime_margin = 3.0\noverhead_s = 60.0\n"
            ),
            vec![FILE, "scheduler.cpus_per_task = 0", "within 1..=1024"],
        ),
    ];
    for (text, parts) in cases {
        let m = error(&text);
        eprintln!("{m}");
        assert_has(&m, &parts);
    }
}
