//! The operator's hands on the bench, read from standard input (`--operator-stdin`), and what
//! they did, told in words.

use slimdog_config::RobotConfig;

use crate::operator::OperatorAction;

/// The operator's actions, read from standard input on a thread of their own, one a line; a
/// line that is not one is told on standard error and skipped.
pub(super) fn operator_input() -> std::sync::mpsc::Receiver<OperatorAction> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        println!("slimdog-sim: the operator's hands: type hold, release or hang KG (and Enter)");
        for line in std::io::stdin().lines() {
            let Ok(line) = line else { break };
            if line.trim().is_empty() {
                continue;
            }
            match OperatorAction::parse(&line) {
                Ok(a) => {
                    if tx.send(a).is_err() {
                        break;
                    }
                }
                Err(e) => eprintln!("slimdog-sim: operator: {e}"),
            }
        }
    });
    rx
}

/// What the operator did, in words.
pub(super) fn describe(action: OperatorAction, robot: &RobotConfig) -> String {
    match action {
        OperatorAction::Hold => format!(
            "holding the robot level, its centre lifted to {:.2} m, the legs free",
            robot.bench.hold_height_m
        ),
        OperatorAction::Release => "let go of the robot".to_string(),
        OperatorAction::Hang(kg) if kg > 0.0 => {
            format!("a {kg:.3} kg mass hangs on the gauge's hook")
        }
        OperatorAction::Hang(_) => "nothing hangs on the gauge's hook".to_string(),
    }
}
