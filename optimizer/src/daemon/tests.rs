//! Tests of the run's identity: the previous id scheme still resumes, and the id hashes only
//! what the files wrote.

use std::path::{Path, PathBuf};

use slimdog_config::{ExperimentConfig, RobotConfig};

use super::RunSpec;
use crate::identity;
use crate::journal::{Header, JOURNAL_NAME, JOURNAL_VERSION, Journal};

fn shipped(name: &str) -> RunSpec {
    let robot = RobotConfig::embedded_default().unwrap();
    let text = slimdog_config::embedded_experiment_text(name).unwrap();
    let experiment = ExperimentConfig::from_toml_str(Path::new("e.toml"), text, &robot).unwrap();
    RunSpec::new(experiment, &robot, "i".into(), PathBuf::from("/tmp/x"))
        .with_files(text, slimdog_config::DEFAULT_ROBOT_TOML)
}

#[test]
fn a_journal_of_the_previous_id_scheme_is_still_this_run() {
    // The header of a reducing-support run (seed 1, 60 trials, the shipped robot) written
    // by the code before the canonical id, before `evaluation.replays` and `fall_up_z`.
    let spec = shipped("reducing-support");
    assert_eq!(spec.legacy_run_id(), "afb7516a5b6debbe");
    let dir = std::env::temp_dir().join(format!("slimdog-legacy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = slimdog_rundir::RunDir::new(&dir).journal();
    std::fs::write(
        &path,
        "{\"journal\":\"slimdog-optimizer\",\"version\":2,\"experiment\":\"reducing-support\",\"run_id\":\"afb7516a5b6debbe\",\"seed\":1,\"trials\":61}\n",
    )
    .unwrap();
    let header = Header {
        journal: JOURNAL_NAME.to_string(),
        version: JOURNAL_VERSION,
        experiment: "reducing-support".into(),
        run_id: spec.run_id(),
        seed: 1,
        trials: 61,
    };
    assert!(Journal::open(&path, &header).is_err(), "another id");
    let (_, opened) = Journal::open_accepting(&path, &header, &[spec.legacy_run_id()]).unwrap();
    assert!(opened.records.is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fields_added_with_defaults_do_not_change_the_id_of_a_file_that_never_set_them() {
    // `evaluation.replays` and `evaluation.fall_up_z` came after the shipped files were
    // written: the id hashes only what the file wrote.
    let spec = shipped("reducing-support");
    let doc = identity::canonical(&spec.identity());
    assert!(
        !doc.contains("fall_up_z") && !doc.contains("replays"),
        "{doc}"
    );
    assert!(doc.contains("\"p2_trials\":50"), "{doc}");
    // The robot is part of the identity: another controller setting is another run.
    let robot_text = slimdog_config::DEFAULT_ROBOT_TOML.replacen(
        "stale_limit_ticks = 4\n",
        "stale_limit_ticks = 5\n",
        1,
    );
    assert_ne!(robot_text, slimdog_config::DEFAULT_ROBOT_TOML);
    let robot = RobotConfig::from_toml_str(Path::new("r.toml"), &robot_text).unwrap();
    let text = slimdog_config::embedded_experiment_text("reducing-support").unwrap();
    let experiment = ExperimentConfig::from_toml_str(Path::new("e.toml"), text, &robot).unwrap();
    let heavier = RunSpec::new(experiment, &robot, "i".into(), PathBuf::from("/tmp/x"))
        .with_files(text, &robot_text);
    assert_ne!(heavier.run_id(), spec.run_id());
    // Comments and spacing are not the run.
    let spaced = format!("# a comment\n{}", text.replace(" = ", "   =   "));
    let robot0 = RobotConfig::embedded_default().unwrap();
    let experiment =
        ExperimentConfig::from_toml_str(Path::new("e.toml"), &spaced, &robot0).unwrap();
    let same = RunSpec::new(experiment, &robot0, "j".into(), PathBuf::from("/tmp/y"))
        .with_files(&spaced, slimdog_config::DEFAULT_ROBOT_TOML);
    assert_eq!(same.run_id(), spec.run_id());
    // The seed and the trial count are.
    let mut seeded = spec.clone();
    seeded.experiment.seed = 2;
    assert_ne!(seeded.run_id(), spec.run_id());
    let mut shorter = spec.clone();
    shorter.trials = Some(6);
    assert_ne!(shorter.run_id(), spec.run_id());
}
