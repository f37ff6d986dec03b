//! Malformed configuration files: each gets one clear error that names the file, the key, the
//! value and the rule. The malformed files are the cases of one table ([`CASES`]), checked by one
//! loop; the tests after it are of files that load.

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

/// Which file a case's bad input is in: it is the shipped file with the case's change, read under
/// this file name (the experiment for the shipped robot).
#[derive(Debug, Clone, Copy)]
enum File {
    /// `reducing-support`, as [`EXP_FILE`].
    Experiment,
    /// The shipped robot description, as [`ROBOT_FILE`].
    Robot,
}

/// Where in the file the input goes bad.
#[derive(Debug, Clone, Copy)]
enum Bad {
    /// The one occurrence of the first text replaced by the second.
    Edit(&'static str, &'static str),
    /// The text from the first occurrence (or, with `last`, the last) of `from` up to the first
    /// of `to` replaced by `with`.
    Cut {
        from: &'static str,
        last: bool,
        to: &'static str,
        with: &'static str,
    },
    /// Text added at the end.
    Append(&'static str),
    /// Not the shipped file at all: this text.
    Whole(&'static str),
}

/// What the error must say.
#[derive(Debug, Clone, Copy)]
enum Names {
    /// The whole message.
    Exactly(&'static str),
    /// Each of these, somewhere in the message.
    All(&'static [&'static str]),
}

/// One malformed file: its name for failure messages, the file, where it goes bad and what the
/// error must name.
struct Case {
    name: &'static str,
    file: File,
    bad: Bad,
    names: Names,
}

use Bad::{Append, Cut, Edit, Whole};
use File::{Experiment, Robot};
use Names::{All, Exactly};

const RE_STAND_LINE: &str = "re_stand = true               # stand the robot up before each trial, as the paper's operator did (false: carry over)";

const CASES: &[Case] = &[
    Case {
        name: "support out of range names file, key, value and rule",
        file: Experiment,
        bad: Edit("support_cm = 42.0", "support_cm = -3"),
        names: Exactly(
            "config/experiments/x.toml: schedule[2].support_cm = -3: must be within 0..=63",
        ),
    },
    Case {
        name: "a support word other than none",
        file: Experiment,
        bad: Edit("support_cm = 42.0", "support_cm = \"low\""),
        names: All(&[EXP_FILE, "schedule[2].support_cm"]),
    },
    Case {
        name: "wrong type",
        file: Experiment,
        bad: Edit("seed = 1", "seed = \"one\""),
        names: Exactly(
            "config/experiments/x.toml:4:8: seed: invalid type: string \"one\", expected u64",
        ),
    },
    Case {
        name: "missing key",
        file: Experiment,
        bad: Edit(
            "trot_s = 15.0                 # the paper: 15 s a trial\n",
            "",
        ),
        names: All(&[EXP_FILE, "timing", "missing field `trot_s`"]),
    },
    Case {
        name: "unknown key",
        file: Experiment,
        bad: Edit("rest_s = 1.0", "rest_s = 1.0\nrest_seconds = 2.0"),
        names: All(&[EXP_FILE, "timing", "unknown field `rest_seconds`"]),
    },
    Case {
        name: "unknown top-level table",
        file: Experiment,
        bad: Append("\n[extras]\nx = 1\n"),
        names: All(&[EXP_FILE, "unknown field `extras`"]),
    },
    Case {
        name: "empty schedule",
        file: Experiment,
        bad: Cut {
            from: "[[schedule]]",
            last: false,
            to: "[bounds]",
            with: "schedule = []\n",
        },
        names: Exactly("config/experiments/x.toml: schedule = []: must have at least one block"),
    },
    Case {
        name: "zero trials",
        file: Experiment,
        bad: Edit("trials = 20", "trials = 0"),
        names: Exactly("config/experiments/x.toml: schedule[3].trials = 0: must be >= 1"),
    },
    Case {
        name: "negative trials is a type error",
        file: Experiment,
        bad: Edit("trials = 20", "trials = -2"),
        names: All(&[EXP_FILE, "schedule[3].trials"]),
    },
    Case {
        name: "bounds lo not below hi",
        file: Experiment,
        bad: Edit("kv1 = [-1.0, 1.0]", "kv1 = [1.0, 1.0]"),
        names: Exactly(
            "config/experiments/x.toml: bounds.kv1 = [1, 1]: the lower bound must be < the upper bound",
        ),
    },
    Case {
        name: "NaN bound",
        file: Experiment,
        bad: Edit("kp2 = [-1.0, 1.0]", "kp2 = [nan, 1.0]"),
        names: Exactly("config/experiments/x.toml: bounds.kp2[0] = NaN: must be a finite number"),
    },
    Case {
        name: "bounds of wrong length",
        file: Experiment,
        bad: Edit("h_mm = [60.0, 120.0]", "h_mm = [60.0, 90.0, 120.0]"),
        names: All(&[EXP_FILE, "bounds.h_mm", "invalid length 3", "two numbers"]),
    },
    Case {
        name: "infinite timing",
        file: Experiment,
        bad: Edit("settle_s = 2.0", "settle_s = inf"),
        names: Exactly("config/experiments/x.toml: timing.settle_s = inf: must be a finite number"),
    },
    Case {
        name: "trot shorter than two gait periods",
        file: Experiment,
        bad: Edit("trot_s = 15.0", "trot_s = 0.3"),
        names: Exactly(
            "config/experiments/x.toml: timing.trot_s = 0.3: must last at least two gait periods (1 s)",
        ),
    },
    Case {
        name: "unknown kernel",
        file: Experiment,
        bad: Edit("kernel = \"matern52\"", "kernel = \"rbf\""),
        names: All(&[EXP_FILE, "optimizer.kernel", "unknown variant `rbf`"]),
    },
    Case {
        name: "negative kappa",
        file: Experiment,
        bad: Edit("kappa = 2.576", "kappa = -1.0"),
        names: Exactly("config/experiments/x.toml: optimizer.kappa = -1: must be > 0"),
    },
    Case {
        name: "P2 beyond the schedule",
        file: Experiment,
        bad: Edit("p2_trials = 50", "p2_trials = 61"),
        names: Exactly(
            "config/experiments/x.toml: evaluation.p2_trials = 61: must be within 1..=60",
        ),
    },
    Case {
        name: "bad experiment name",
        file: Experiment,
        bad: Edit("name = \"reducing-support\"", "name = \"a/b\""),
        names: All(&[EXP_FILE, "name = \"a/b\"", "may hold only"]),
    },
    Case {
        name: "not TOML at all",
        file: Experiment,
        bad: Whole("name = \"x\"\nseed = = 3\n"),
        names: All(&[EXP_FILE, ":2:"]),
    },
    Case {
        name: "re_stand not a boolean",
        file: Experiment,
        bad: Edit(RE_STAND_LINE, "re_stand = 1"),
        names: All(&[EXP_FILE, "re_stand"]),
    },
    Case {
        name: "robot with the wrong servo count",
        file: Robot,
        bad: Cut {
            from: "[[servos]]",
            last: true,
            to: "[imu]",
            with: "",
        },
        names: Exactly(
            "config/robot-x.toml: servos = 11 entries: must have exactly 12 entries, one per leg and joint",
        ),
    },
    Case {
        name: "robot with a duplicate channel",
        file: Robot,
        bad: Edit("channel = 5\n", "channel = 4\n"),
        names: Exactly("config/robot-x.toml: servos[5].channel = 4: is already used by servos[4]"),
    },
    Case {
        name: "robot servo range outside the pulse range",
        file: Robot,
        bad: Edit(
            "us_per_rad = 636.6\ndirection = 1\nmin_rad = 0.0\nmax_rad = 2.7\n\n[[servos]]\nleg = \"FR\"",
            "us_per_rad = 900.0\ndirection = 1\nmin_rad = 0.0\nmax_rad = 2.7\n\n[[servos]]\nleg = \"FR\"",
        ),
        names: All(&[
            ROBOT_FILE,
            "servos[2].min_rad = 0",
            "outside the servo's 500..=2500 µs",
        ]),
    },
    Case {
        name: "robot gauge rate not an HX711 rate",
        file: Robot,
        bad: Edit("sample_rate_hz = 80.0", "sample_rate_hz = 40.0"),
        names: Exactly("config/robot-x.toml: gauge.sample_rate_hz = 40: must be one of 10, 80"),
    },
    Case {
        name: "robot masses must add up",
        file: Robot,
        bad: Edit("body_mass_kg = 1.3", "body_mass_kg = 1.0"),
        names: All(&[ROBOT_FILE, "robot.total_mass_kg = 2.1", "within 1%"]),
    },
    Case {
        name: "robot with an unknown leg",
        file: Robot,
        bad: Edit(
            "leg = \"RR\"\njoint = \"knee\"",
            "leg = \"XX\"\njoint = \"knee\"",
        ),
        names: All(&[ROBOT_FILE, "servos[11].leg", "unknown variant `XX`"]),
    },
    Case {
        name: "robot dt must divide the period",
        file: Robot,
        bad: Edit("physics_dt_s = 0.005", "physics_dt_s = 0.0015"),
        names: Exactly(
            "config/robot-x.toml: sim.physics_dt_s = 0.0015: must divide the control period (0.005 s) into whole steps",
        ),
    },
    Case {
        name: "robot NaN mass",
        file: Robot,
        bad: Edit("total_mass_kg = 2.1", "total_mass_kg = nan"),
        names: Exactly("config/robot-x.toml: robot.total_mass_kg = NaN: must be a finite number"),
    },
    Case {
        name: "robot missing a section",
        file: Robot,
        bad: Cut {
            from: "[rig]",
            last: false,
            to: "[serial]",
            with: "",
        },
        names: All(&[ROBOT_FILE, "missing field `rig`"]),
    },
    Case {
        name: "a rope line point needs exactly three numbers",
        file: Robot,
        bad: Edit(
            "{ attach_m = [0.12, 0.155, -0.03], anchor_m",
            "{ attach_m = [0.12, 0.155], anchor_m",
        ),
        names: All(&["attach_m", "a point of three numbers [x, y, z]"]),
    },
    Case {
        name: "a bad wear threshold is named",
        file: Robot,
        bad: Edit("impact_threshold_n = 5.2", "impact_threshold_n = -1.0"),
        names: All(&[ROBOT_FILE, "wear.impact_threshold_n", "-1"]),
    },
    Case {
        name: "a bad sensor check is named",
        file: Robot,
        bad: Edit("gauge_stale_s = 0.25", "gauge_stale_s = 0.02"),
        names: All(&[
            ROBOT_FILE,
            "checks.gauge_stale_s",
            "0.02",
            "two gauge sample periods",
        ]),
    },
];

/// The text of `bad` in `file`.
fn bad_text(file: File, bad: Bad) -> String {
    let shipped = match file {
        File::Experiment => reducing(),
        File::Robot => DEFAULT_ROBOT_TOML,
    };
    match bad {
        Bad::Edit(from, to) => edit(shipped, from, to),
        Bad::Cut {
            from,
            last,
            to,
            with,
        } => {
            let start = if last {
                shipped.rfind(from)
            } else {
                shipped.find(from)
            }
            .unwrap();
            let end = shipped.find(to).unwrap();
            format!("{}{with}{}", &shipped[..start], &shipped[end..])
        }
        Bad::Append(tail) => format!("{shipped}{tail}"),
        Bad::Whole(text) => text.to_string(),
    }
}

#[test]
fn every_malformed_file_is_refused_with_an_error_naming_what_is_wrong() {
    for case in CASES {
        let text = bad_text(case.file, case.bad);
        let msg = match case.file {
            File::Experiment => experiment_error(&text),
            File::Robot => robot_error(&text),
        };
        match case.names {
            Names::Exactly(expected) => assert_eq!(msg, expected, "case {:?}", case.name),
            Names::All(parts) => {
                for p in parts {
                    assert!(
                        msg.contains(p),
                        "case {:?}: message {msg:?} lacks {p:?}",
                        case.name
                    );
                }
            }
        }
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
fn support_word_none_is_allowed() {
    let text = edit(reducing(), "support_cm = 42.0", "support_cm = \"none\"");
    let e = ExperimentConfig::from_toml_str(Path::new(EXP_FILE), &text, &robot()).unwrap();
    assert_eq!(e.support_of_trial(20).unwrap().height_m(), None);
}

#[test]
fn unreadable_file() {
    let err = ExperimentConfig::load(Path::new("/nonexistent/x.toml"), &robot()).unwrap_err();
    assert!(matches!(err, ConfigError::Read { .. }));
    let msg = err.to_string();
    for p in ["/nonexistent/x.toml", "cannot read"] {
        assert!(msg.contains(p), "message {msg:?} lacks {p:?}");
    }
}

#[test]
fn re_stand_is_on_unless_turned_off() {
    // The operator stands the robot up before each trial (the paper's protocol); false carries
    // the last trial's state over. (Not a boolean: a case of the table.)
    let shipped =
        ExperimentConfig::from_toml_str(Path::new(EXP_FILE), reducing(), &robot()).unwrap();
    assert!(shipped.timing.re_stand);
    let without = edit(reducing(), RE_STAND_LINE, "");
    let e = ExperimentConfig::from_toml_str(Path::new(EXP_FILE), &without, &robot()).unwrap();
    assert!(e.timing.re_stand, "absent: on");
    let off = edit(reducing(), RE_STAND_LINE, "re_stand = false");
    let e = ExperimentConfig::from_toml_str(Path::new(EXP_FILE), &off, &robot()).unwrap();
    assert!(!e.timing.re_stand);
}

#[test]
fn a_robot_without_a_wear_table_gets_the_shipped_thresholds() {
    // A run directory's robot.toml written before the wear ledger has no [wear] table. (A bad
    // threshold: a case of the table.)
    let start = DEFAULT_ROBOT_TOML.find("\n[wear]").unwrap();
    let old = &DEFAULT_ROBOT_TOML[..start];
    let r = RobotConfig::from_toml_str(Path::new(ROBOT_FILE), old).unwrap();
    assert_eq!(r.wear, robot().wear);
    assert!((r.wear.fall_up_z() - 0.5).abs() < 1e-12, "60 degrees");
}

#[test]
fn a_robot_without_a_checks_table_gets_the_shipped_checks() {
    // A robot file written before the sensor checks has no [checks] table. (A bad check: a case
    // of the table.)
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
