//! `slimdog drive` in a terminal, as a person uses it: started in a tmux pane, read with
//! capture-pane, driven with send-keys. Needs tmux (CI installs it); without it the test says
//! so and skips.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::process::Command;
use std::time::Duration;

use slimdog_tests::tmux::{Session, tmux, wait_for};

#[test]
fn an_operator_trots_changes_a_gain_stands_and_stops_the_robot_with_ctrl_c_from_a_terminal() {
    if !slimdog_tests::tmux::available() {
        eprintln!("skipping: tmux is not installed (apt-get install tmux; CI installs it)");
        return;
    }
    // This machine is shared and its wake-ups can be late by tens of ms: the test's robot holds
    // only after a second without answers and goes limp after two (the shipped one: 20 ms and
    // 100 ms), and its probe accepts round trips up to 10 periods. The test is about the
    // console, not the machine's timing (that is rt-controller's tests/timing.rs).
    let dir = tempfile::tempdir().unwrap();
    let robot = slimdog_tests::tolerant_robot(dir.path());
    let session = Session(format!("slimdog-drive-{}", std::process::id()));
    let s = session.0.as_str();
    let slimdog = slimdog_tests::bin("slimdog");
    // A shell in a 120x40 pane, so that the pane outlives the console and shows its last words.
    assert!(
        Command::new("tmux")
            .args(["new-session", "-d", "-s", s, "-x", "120", "-y", "40"])
            .status()
            .unwrap()
            .success()
    );
    let cmd = format!(
        "{} drive --params 78,-0.08,0.17,0.49,-0.05 --support 39 --robot {}; echo drive-exit-$?",
        slimdog.display(),
        robot.display()
    );
    tmux(&["send-keys", "-t", s, &cmd, "Enter"]);
    // Up, with the servos limp until the operator asks (generous: the machine is shared and the
    // simulator starts first); nothing trots on its own.
    let limit = Duration::from_secs(120);
    let pane = wait_for(s, &["press s to stand it up or t to trot"], limit);
    assert!(!pane.contains("phase trot"), "{pane}");
    std::thread::sleep(Duration::from_secs(3));
    let pane = tmux(&["capture-pane", "-t", s, "-p"]);
    assert!(
        !pane.contains("phase trot"),
        "trotting without a key: {pane}"
    );
    // t: the soft start stands the robot up, then trial 0 trots.
    tmux(&["send-keys", "-t", s, "t"]);
    let pane = wait_for(s, &["state  running", "phase trot", "trial 0"], limit);
    assert!(pane.contains("h      78.0000"), "{pane}");
    // Select kp1 and raise it by one step (5% of its range in Table 1).
    tmux(&["send-keys", "-t", s, "2", "+"]);
    let pane = wait_for(s, &["kp1 = ", "sent to trial 0"], limit);
    assert!(pane.contains("> 2  kp1"), "kp1 selected: {pane}");
    // Stand: the trial ends unscored (terminated), the robot stands.
    tmux(&["send-keys", "-t", s, "s"]);
    wait_for(s, &["phase standing", "last trial 0: terminated"], limit);
    // Trot again: trial 1.
    tmux(&["send-keys", "-t", s, "t"]);
    wait_for(s, &["phase trot", "trial 1 "], limit);
    // Ctrl-C: ramp to standing, hold, servos off, and the console ends (as `x` does).
    tmux(&["send-keys", "-t", s, "C-c"]);
    let pane = wait_for(s, &["drive-exit-"], limit);
    assert!(
        pane.contains("the controller stopped (done); servos off"),
        "{pane}"
    );
    assert!(pane.contains("drive-exit-0"), "{pane}");
}
