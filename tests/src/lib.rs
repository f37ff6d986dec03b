//! Shared helpers of the cross-process tests: the workspace's binaries, found in the target
//! directory these tests were built into. `cargo test --workspace` builds a package's binaries
//! when the package has integration tests, and every package with a binary has some (slimdog's
//! `tests/cli.rs`, slimdog-sim's `pty.rs`, ...): keep it so, or these tests find nothing.

use std::path::{Path, PathBuf};

/// `slimdog run reducing-support ARGS --out OUT`, the shipped experiment cut by `args`.
///
/// # Panics
/// When it cannot be started or does not succeed (naming its logs).
pub fn slimdog_run(args: &[&str], out: &Path) {
    let status = std::process::Command::new(bin("slimdog"))
        .args(["run", "reducing-support"])
        .args(args)
        .arg("--out")
        .arg(out)
        .status()
        .expect("slimdog starts");
    assert!(
        status.success(),
        "slimdog run {} failed; logs in {}",
        args.join(" "),
        out.join("logs").display()
    );
}

/// The path of the workspace binary `name` (`slimdog`, `slimdog-sim`, `rt-controller`, ...).
///
/// # Panics
/// When it is not built: these tests drive the real binaries.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test's own path");
    // target/<profile>/deps/<test>-<hash> -> target/<profile>/<name>
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("a test binary lives in target/<profile>/deps");
    let path = profile_dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run the tests with `cargo test --workspace` (or `cargo build --workspace` first)",
        path.display()
    );
    path
}

/// The shipped robot description with the real-time limits a shared test machine needs: a hold
/// only after a second without answers (shipped 20 ms), limp after two (shipped 100 ms, and the
/// simulated device's watchdog likewise), a start-up probe that accepts round trips up to ten
/// periods (shipped half a period). Written to `dir/robot.toml`; its path.
///
/// # Panics
/// When the shipped file no longer has one of the values it patches.
pub fn tolerant_robot(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/slimdog.toml"),
    )
    .expect("the shipped config/slimdog.toml");
    let patches = [
        ("stale_limit_ticks = 4\n", "stale_limit_ticks = 200\n"),
        ("link_loss_s = 0.1\n", "link_loss_s = 2.0\n"),
        ("probe_max_share = 0.5\n", "probe_max_share = 10.0\n"),
        ("watchdog_ms = 100.0", "watchdog_ms = 2000.0"),
    ];
    let mut patched = text;
    for (from, to) in patches {
        assert!(
            patched.contains(from),
            "the shipped config changed: {from:?} is not in it"
        );
        patched = patched.replace(from, to);
    }
    let path = dir.join("robot.toml");
    std::fs::write(&path, patched).expect("writing the test's robot.toml");
    path
}

/// A CSV file of a run directory (`trials.csv`, `wear.csv`), its cells found by column name.
#[derive(Debug, Clone)]
pub struct CsvTable {
    /// The whole text.
    pub text: String,
    head: Vec<String>,
    /// The rows' cells.
    pub rows: Vec<Vec<String>>,
}

impl CsvTable {
    /// Read `path` (panics with the path when it cannot: a test helper).
    pub fn read(path: &Path) -> Self {
        let text = std::fs::read_to_string(path)
            .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
        let mut lines = text.lines();
        let head = lines
            .next()
            .unwrap_or_default()
            .split(',')
            .map(String::from)
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(String::from).collect())
            .collect();
        Self { text, head, rows }
    }

    /// The cell of row `row` in column `name` (panics naming a missing column).
    pub fn cell(&self, row: usize, name: &str) -> &str {
        let c = self
            .head
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.head));
        self.rows[row].get(c).map_or("", String::as_str)
    }
}

/// A terminal program driven as a person drives it: in a tmux pane, read with capture-pane,
/// typed into with send-keys (`tests/drive.rs`, `tests/calibrate.rs`).
pub mod tmux {
    use std::process::Command;
    use std::time::{Duration, Instant};

    /// Run `tmux args`; its standard output.
    ///
    /// # Panics
    /// When tmux cannot be run.
    pub fn tmux(args: &[&str]) -> String {
        let out = Command::new("tmux").args(args).output().expect("tmux runs");
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Whether tmux is installed (the tests skip, saying why, without it).
    pub fn available() -> bool {
        Command::new("tmux").arg("-V").output().is_ok()
    }

    /// A tmux session, killed however the test ends.
    #[derive(Debug)]
    pub struct Session(pub String);

    impl Drop for Session {
        fn drop(&mut self) {
            let _ = Command::new("tmux")
                .args(["kill-session", "-t", &self.0])
                .output();
        }
    }

    /// Wait until the pane shows all of `what` (what is on it now, not its scroll-back); the
    /// text.
    ///
    /// # Panics
    /// When it does not within `limit`, with the pane's text.
    pub fn wait_for(pane: &str, what: &[&str], limit: Duration) -> String {
        let start = Instant::now();
        loop {
            let text = tmux(&["capture-pane", "-t", pane, "-p"]);
            if what.iter().all(|w| text.contains(w)) {
                return text;
            }
            assert!(
                start.elapsed() < limit,
                "the pane {pane} never showed {what:?}:\n{text}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}
