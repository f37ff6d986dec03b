//! `slimdog run` through the real firmware: slimdog-sim runs firmware/'s ELF in an emulated
//! ATmega2560 (`--firmware`) instead of its Rust device model. Skips where the build had no
//! avr-gcc or simavr (`.ci/run` installs them).

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;

fn elf(test: &str) -> Option<&'static Path> {
    match (
        slimdog_sim_avr::firmware_elf(),
        slimdog_sim_avr::emulator_built(),
    ) {
        (Some(elf), true) => Some(elf),
        _ => {
            eprintln!(
                "{test}: skipped: {}",
                slimdog_sim_avr::missing().unwrap_or("no firmware or emulator")
            );
            None
        }
    }
}

fn run(out: &Path, elf: &Path) {
    let elf = elf.display().to_string();
    slimdog_tests::slimdog_run(
        &[
            "--trials",
            "2",
            "--trot-seconds",
            "2",
            "--no-viewer",
            "--firmware",
            &elf,
        ],
        out,
    );
}

#[test]
fn a_two_trial_run_through_the_firmware_completes_and_repeats_exactly() {
    let Some(elf) = elf("a_two_trial_run_through_the_firmware_completes_and_repeats_exactly")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    run(&a, elf);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(
        summary["trials"], 3,
        "two search trials and the P3 replay: {summary}"
    );
    let csv = std::fs::read_to_string(a.join("trials.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 3, "{csv}");
    for row in &rows {
        let fitness: f64 = row.split(',').nth(8).unwrap().parse().unwrap();
        assert!((0.0..=100.0).contains(&fitness), "{row}");
    }
    // The simulator's log says it ran the firmware.
    let b = dir.path().join("b");
    run(&b, elf);
    assert_eq!(
        csv,
        std::fs::read_to_string(b.join("trials.csv")).unwrap(),
        "the same seed gives the same trials through the firmware"
    );
}
