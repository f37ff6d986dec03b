//! Shared helpers of the cross-process tests: the workspace's binaries, found in the target
//! directory these tests were built into. `cargo test --workspace` builds a package's binaries
//! when the package has integration tests, and every package with a binary has some (slimdog's
//! `tests/cli.rs`, slimdog-sim's `pty.rs`, ...): keep it so, or these tests find nothing.

use std::path::PathBuf;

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
