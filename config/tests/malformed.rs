//! Malformed configuration files: each gets one clear error that names the file, the key, the
//! value and the rule.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;

use slimdog_config::{
    ConfigError, DEFAULT_ROBOT_TOML, EMBEDDED_EXPERIMENTS, ExperimentConfig, RobotConfig,
};

const EXP_FILE: &str = "config/experiments/x.toml";
const ROBOT_FILE: &str = "config/robot-x.toml";

fn reducing() -> &'static str {
    EMBEDDED_EXPERIMENTS
        .iter()
        .find(|(n, _)| *n == "reducing-support")
        .map(|(_, t)| *t)
        .unwrap()
}

fn robot() -> RobotConfig {
    RobotConfig::embedded_default().unwrap()
}

/// Replace exactly one occurrence of `from` in `text`.
fn edit(text: &str, from: &str, to: &str) -> String {
    assert_eq!(text.matches(from).count(), 1, "{from:?} must occur once");
    text.replacen(from, to, 1)
}

fn experiment_error(text: &str) -> String {
    let err = ExperimentConfig::from_toml_str(Path::new(EXP_FILE), text, &robot())
        .expect_err("the file must be refused");
    err.to_string()
}

fn robot_error(text: &str) -> String {
    let err = RobotConfig::from_toml_str(Path::new(ROBOT_FILE), text).expect_err("must be refused");
    err.to_string()
}

#[track_caller]
fn assert_has(message: &str, parts: &[&str]) {
    for p in parts {
        assert!(message.contains(p), "message {message:?} lacks {p:?}");
    }
}

#[test]
fn shipped_files_load() {
    let robot = robot();
    assert_eq!(robot.servos.len(), 12);
    assert!((robot.weight_n() - 2.1 * 9.81).abs() < 1e-9);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let from_disk = RobotConfig::load(&root.join("slimdog.toml")).unwrap();
    assert_eq!(from_disk, robot);
    let mut trials = Vec::new();
    for (name, _) in EMBEDDED_EXPERIMENTS {
        let e =
            ExperimentConfig::load(&root.join(format!("experiments/{name}.toml")), &robot).unwrap();
        assert_eq!(e.name, name);
        assert_eq!(e.bounds.h_mm, [60.0, 120.0]);
        assert_eq!(e.timing.trot_s, 15.0);
        trials.push((name, e.trial_count()));
    }
    assert_eq!(
        trials,
        [
            ("minimum-support", 60),
            ("reducing-support", 60),
            ("no-support", 60)
        ]
    );
}

#[test]
fn schedules_are_the_papers() {
    let robot = robot();
    let heights = |name: &str| -> Vec<Option<f64>> {
        let e = ExperimentConfig::embedded(name, &robot).unwrap().unwrap();
        (0..e.trial_count())
            .map(|i| e.support_of_trial(i).and_then(|s| s.height_m()))
            .collect()
    };
    let red = heights("reducing-support");
    assert_eq!(red[0], Some(0.475));
    assert_eq!(red[9], Some(0.475));
    assert_eq!(red[10], Some(0.45));
    assert_eq!(red[20], Some(0.42));
    assert_eq!(red[30], Some(0.39));
    assert_eq!(red[49], Some(0.39));
    assert_eq!(red[50], Some(0.325));
    let min = heights("minimum-support");
    assert!(min[..50].iter().all(|h| *h == Some(0.39)));
    assert!(min[50..].iter().all(|h| *h == Some(0.325)));
    let none = heights("no-support");
    assert!(none.iter().all(|h| *h == Some(0.325)));
}

#[test]
fn support_out_of_range_names_file_key_value_rule() {
    let text = edit(reducing(), "support_cm = 42.0", "support_cm = -3");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: schedule[2].support_cm = -3: must be within 0..=63"
    );
}

#[test]
fn support_word_none_is_allowed_and_others_are_not() {
    let text = edit(reducing(), "support_cm = 42.0", "support_cm = \"none\"");
    let e = ExperimentConfig::from_toml_str(Path::new(EXP_FILE), &text, &robot()).unwrap();
    assert_eq!(e.support_of_trial(20).unwrap().height_m(), None);
    let text = edit(reducing(), "support_cm = 42.0", "support_cm = \"low\"");
    let msg = experiment_error(&text);
    assert_has(&msg, &[EXP_FILE, "schedule[2].support_cm"]);
}

#[test]
fn wrong_type() {
    let text = edit(reducing(), "seed = 1", "seed = \"one\"");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml:4:8: seed: invalid type: string \"one\", expected u64"
    );
}

#[test]
fn missing_key() {
    let text = edit(
        reducing(),
        "trot_s = 15.0                 # the paper: 15 s a trial\n",
        "",
    );
    let msg = experiment_error(&text);
    assert_has(&msg, &[EXP_FILE, "timing", "missing field `trot_s`"]);
}

#[test]
fn unknown_key() {
    let text = edit(
        reducing(),
        "rest_s = 1.0",
        "rest_s = 1.0\nrest_seconds = 2.0",
    );
    let msg = experiment_error(&text);
    assert_has(&msg, &[EXP_FILE, "timing", "unknown field `rest_seconds`"]);
}

#[test]
fn unknown_top_level_table() {
    let text = format!("{}\n[extras]\nx = 1\n", reducing());
    let msg = experiment_error(&text);
    assert_has(&msg, &[EXP_FILE, "unknown field `extras`"]);
}

#[test]
fn empty_schedule() {
    let start = reducing().find("[[schedule]]").unwrap();
    let end = reducing().find("[bounds]").unwrap();
    let text = format!(
        "{}schedule = []\n{}",
        &reducing()[..start],
        &reducing()[end..]
    );
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: schedule = []: must have at least one block"
    );
}

#[test]
fn zero_trials() {
    let text = edit(reducing(), "trials = 20", "trials = 0");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: schedule[3].trials = 0: must be >= 1"
    );
}

#[test]
fn negative_trials_is_a_type_error() {
    let text = edit(reducing(), "trials = 20", "trials = -2");
    let msg = experiment_error(&text);
    assert_has(&msg, &[EXP_FILE, "schedule[3].trials"]);
}

#[test]
fn bounds_lo_not_below_hi() {
    let text = edit(reducing(), "kv1 = [-1.0, 1.0]", "kv1 = [1.0, 1.0]");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: bounds.kv1 = [1, 1]: the lower bound must be < the upper bound"
    );
}

#[test]
fn nan_bound() {
    let text = edit(reducing(), "kp2 = [-1.0, 1.0]", "kp2 = [nan, 1.0]");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: bounds.kp2[0] = NaN: must be a finite number"
    );
}

#[test]
fn bounds_of_wrong_length() {
    let text = edit(
        reducing(),
        "h_mm = [60.0, 120.0]",
        "h_mm = [60.0, 90.0, 120.0]",
    );
    let msg = experiment_error(&text);
    assert_has(
        &msg,
        &[EXP_FILE, "bounds.h_mm", "invalid length 3", "two numbers"],
    );
}

#[test]
fn infinite_timing() {
    let text = edit(reducing(), "settle_s = 2.0", "settle_s = inf");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: timing.settle_s = inf: must be a finite number"
    );
}

#[test]
fn trot_shorter_than_two_gait_periods() {
    let text = edit(reducing(), "trot_s = 15.0", "trot_s = 0.3");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: timing.trot_s = 0.3: must last at least two gait periods (1 s)"
    );
}

#[test]
fn unknown_kernel() {
    let text = edit(reducing(), "kernel = \"matern52\"", "kernel = \"rbf\"");
    let msg = experiment_error(&text);
    assert_has(
        &msg,
        &[EXP_FILE, "optimizer.kernel", "unknown variant `rbf`"],
    );
}

#[test]
fn negative_kappa() {
    let text = edit(reducing(), "kappa = 2.576", "kappa = -1.0");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: optimizer.kappa = -1: must be > 0"
    );
}

#[test]
fn p2_beyond_the_schedule() {
    let text = edit(reducing(), "p2_trials = 50", "p2_trials = 61");
    let msg = experiment_error(&text);
    assert_eq!(
        msg,
        "config/experiments/x.toml: evaluation.p2_trials = 61: must be within 1..=60"
    );
}

#[test]
fn bad_experiment_name() {
    let text = edit(reducing(), "name = \"reducing-support\"", "name = \"a/b\"");
    let msg = experiment_error(&text);
    assert_has(&msg, &[EXP_FILE, "name = \"a/b\"", "may hold only"]);
}

#[test]
fn not_toml_at_all() {
    let msg = experiment_error("name = \"x\"\nseed = = 3\n");
    assert_has(&msg, &[EXP_FILE, ":2:"]);
}

#[test]
fn unreadable_file() {
    let err = ExperimentConfig::load(Path::new("/nonexistent/x.toml"), &robot()).unwrap_err();
    assert!(matches!(err, ConfigError::Read { .. }));
    assert_has(&err.to_string(), &["/nonexistent/x.toml", "cannot read"]);
}

#[test]
fn robot_wrong_servo_count() {
    let start = DEFAULT_ROBOT_TOML.rfind("[[servos]]").unwrap();
    let end = DEFAULT_ROBOT_TOML.find("[imu]").unwrap();
    let text = format!(
        "{}{}",
        &DEFAULT_ROBOT_TOML[..start],
        &DEFAULT_ROBOT_TOML[end..]
    );
    let msg = robot_error(&text);
    assert_eq!(
        msg,
        "config/robot-x.toml: servos = 11 entries: must have exactly 12 entries, one per leg and joint"
    );
}

#[test]
fn robot_duplicate_channel() {
    let text = edit(DEFAULT_ROBOT_TOML, "channel = 5\n", "channel = 4\n");
    let msg = robot_error(&text);
    assert_eq!(
        msg,
        "config/robot-x.toml: servos[5].channel = 4: is already used by servos[4]"
    );
}

#[test]
fn robot_servo_range_outside_pulse_range() {
    let text = edit(
        DEFAULT_ROBOT_TOML,
        "us_per_rad = 636.6\ndirection = 1\nmin_rad = 0.0\nmax_rad = 2.7\n\n[[servos]]\nleg = \"FR\"",
        "us_per_rad = 900.0\ndirection = 1\nmin_rad = 0.0\nmax_rad = 2.7\n\n[[servos]]\nleg = \"FR\"",
    );
    let msg = robot_error(&text);
    assert_has(
        &msg,
        &[
            ROBOT_FILE,
            "servos[2].min_rad = 0",
            "outside the servo's 500..=2500 µs",
        ],
    );
}

#[test]
fn robot_gauge_rate_not_an_hx711_rate() {
    let text = edit(
        DEFAULT_ROBOT_TOML,
        "sample_rate_hz = 80.0",
        "sample_rate_hz = 40.0",
    );
    let msg = robot_error(&text);
    assert_eq!(
        msg,
        "config/robot-x.toml: gauge.sample_rate_hz = 40: must be one of 10, 80"
    );
}

#[test]
fn robot_masses_must_add_up() {
    let text = edit(
        DEFAULT_ROBOT_TOML,
        "body_mass_kg = 1.3",
        "body_mass_kg = 1.0",
    );
    let msg = robot_error(&text);
    assert_has(
        &msg,
        &[ROBOT_FILE, "robot.total_mass_kg = 2.1", "within 1%"],
    );
}

#[test]
fn robot_unknown_leg() {
    let text = edit(
        DEFAULT_ROBOT_TOML,
        "leg = \"RR\"\njoint = \"knee\"",
        "leg = \"XX\"\njoint = \"knee\"",
    );
    let msg = robot_error(&text);
    assert_has(
        &msg,
        &[ROBOT_FILE, "servos[11].leg", "unknown variant `XX`"],
    );
}

#[test]
fn robot_dt_must_divide_the_period() {
    let text = edit(
        DEFAULT_ROBOT_TOML,
        "physics_dt_s = 0.005",
        "physics_dt_s = 0.0015",
    );
    let msg = robot_error(&text);
    assert_eq!(
        msg,
        "config/robot-x.toml: sim.physics_dt_s = 0.0015: must divide the control period (0.005 s) into whole steps"
    );
}

#[test]
fn robot_nan_mass() {
    let text = edit(
        DEFAULT_ROBOT_TOML,
        "total_mass_kg = 2.1",
        "total_mass_kg = nan",
    );
    let msg = robot_error(&text);
    assert_eq!(
        msg,
        "config/robot-x.toml: robot.total_mass_kg = NaN: must be a finite number"
    );
}

#[test]
fn robot_missing_section() {
    let start = DEFAULT_ROBOT_TOML.find("[rig]").unwrap();
    let end = DEFAULT_ROBOT_TOML.find("[serial]").unwrap();
    let text = format!(
        "{}{}",
        &DEFAULT_ROBOT_TOML[..start],
        &DEFAULT_ROBOT_TOML[end..]
    );
    let msg = robot_error(&text);
    assert_has(&msg, &[ROBOT_FILE, "missing field `rig`"]);
}

#[test]
fn re_stand_is_on_unless_turned_off_and_must_be_a_boolean() {
    // The operator stands the robot up before each trial (the paper's protocol); false carries
    // the last trial's state over.
    const LINE: &str = "re_stand = true               # stand the robot up before each trial, as the paper's operator did (false: carry over)";
    let shipped =
        ExperimentConfig::from_toml_str(Path::new(EXP_FILE), reducing(), &robot()).unwrap();
    assert!(shipped.timing.re_stand);
    let without = edit(reducing(), LINE, "");
    let e = ExperimentConfig::from_toml_str(Path::new(EXP_FILE), &without, &robot()).unwrap();
    assert!(e.timing.re_stand, "absent: on");
    let off = edit(reducing(), LINE, "re_stand = false");
    let e = ExperimentConfig::from_toml_str(Path::new(EXP_FILE), &off, &robot()).unwrap();
    assert!(!e.timing.re_stand);
    let bad = edit(reducing(), LINE, "re_stand = 1");
    assert_has(&experiment_error(&bad), &[EXP_FILE, "re_stand"]);
}

#[test]
fn a_rope_line_point_needs_exactly_three_numbers() {
    let text = edit(
        DEFAULT_ROBOT_TOML,
        "{ attach_m = [0.12, 0.155, -0.03], anchor_m",
        "{ attach_m = [0.12, 0.155], anchor_m",
    );
    let msg = robot_error(&text);
    assert_has(&msg, &["attach_m", "a point of three numbers [x, y, z]"]);
}

#[test]
fn a_robot_without_a_wear_table_gets_the_shipped_thresholds_and_a_bad_one_is_named() {
    // A run directory's robot.toml written before the wear ledger has no [wear] table.
    let start = DEFAULT_ROBOT_TOML.find("\n[wear]").unwrap();
    let old = &DEFAULT_ROBOT_TOML[..start];
    let r = RobotConfig::from_toml_str(Path::new(ROBOT_FILE), old).unwrap();
    assert_eq!(r.wear, robot().wear);
    assert!((r.wear.fall_up_z() - 0.5).abs() < 1e-12, "60 degrees");
    let e = robot_error(&edit(
        DEFAULT_ROBOT_TOML,
        "impact_threshold_n = 5.2",
        "impact_threshold_n = -1.0",
    ));
    assert_has(&e, &[ROBOT_FILE, "wear.impact_threshold_n", "-1"]);
}

#[test]
fn a_robot_without_a_checks_table_gets_the_shipped_checks_and_a_bad_one_is_named() {
    // A robot file written before the sensor checks has no [checks] table.
    let start = DEFAULT_ROBOT_TOML.find("\n[checks]").unwrap();
    let end = DEFAULT_ROBOT_TOML.find("\n[wear]").unwrap();
    let old = format!(
        "{}{}",
        &DEFAULT_ROBOT_TOML[..start],
        &DEFAULT_ROBOT_TOML[end..]
    );
    let r = RobotConfig::from_toml_str(Path::new(ROBOT_FILE), &old).unwrap();
    assert_eq!(r.checks, robot().checks);
    assert_eq!(r.checks.gauge_stuck_samples, 40);
    let e = robot_error(&edit(
        DEFAULT_ROBOT_TOML,
        "gauge_stale_s = 0.25",
        "gauge_stale_s = 0.02",
    ));
    assert_has(
        &e,
        &[
            ROBOT_FILE,
            "checks.gauge_stale_s",
            "0.02",
            "two gauge sample periods",
        ],
    );
}

#[test]
fn standing_on_the_shipped_rig_loads_the_rope_above_its_attachment_height_only() {
    let load = robot().standing_rope_load();
    // Four tied lines of 62.5 N/m; standing, the eyelets are at 0.44 - 0.03 = 0.41 m.
    assert!(
        (load.at(0.475) - 250.0 * 0.065).abs() < 1e-9,
        "{}",
        load.at(0.475)
    );
    assert!((load.at(0.45) - 10.0).abs() < 1e-9);
    assert_eq!(load.at(0.39), 0.0);
    assert_eq!(load.at(0.325), 0.0);
    // Never more than the weight: the robot hangs.
    assert!((load.at(1.0) - robot().weight_n()).abs() < 1e-9);
}
