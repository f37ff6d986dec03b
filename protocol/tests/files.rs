//! `write_atomic` under SIGKILL: a child process rewrites one file over and over (each version
//! a megabyte of one repeated byte, so a torn file shows as mixed bytes or a short length) and
//! is killed at scripted moments; after every kill the file holds one whole version, never a
//! part, and no temporary file is left that a reader could take for it.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use slimdog_protocol::files::write_atomic;

const SIZE: usize = 1 << 20;
const CHILD_ENV: &str = "SLIMDOG_ATOMIC_WRITER_CHILD";

/// The writer the test below starts as its child (ignored in a normal run: it writes until it
/// is killed).
#[test]
#[ignore = "the child process of a_file_written_atomically_survives_sigkill_whole"]
fn atomic_writer_child() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        return;
    };
    let path = Path::new(&path);
    for version in 0u64.. {
        let byte = b'a' + (version % 26) as u8;
        write_atomic(path, &vec![byte; SIZE]).unwrap();
    }
}

fn whole(path: &Path) -> Result<u8, String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    if bytes.len() != SIZE {
        return Err(format!("{} bytes", bytes.len()));
    }
    let first = bytes[0];
    if bytes.iter().any(|&b| b != first) {
        return Err("mixed versions".into());
    }
    Ok(first)
}

#[test]
fn a_file_written_atomically_survives_sigkill_whole() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("summary.json");
    write_atomic(&path, &vec![b'0'; SIZE]).unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut versions = std::collections::BTreeSet::new();
    // Kill after 5, 12, 19, ... ms: different points of the write, fsync and rename.
    for k in 0..12u64 {
        let mut child = Command::new(&exe)
            .args([
                "--exact",
                "atomic_writer_child",
                "--ignored",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, &path)
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(5 + 7 * k));
        child.kill().unwrap();
        child.wait().unwrap();
        let v = whole(&path).unwrap_or_else(|e| panic!("after kill {k}: a torn file ({e})"));
        versions.insert(v);
    }
    // The writes went on between the kills (else the test would prove nothing).
    assert!(versions.len() > 1, "the child wrote: {versions:?}");
    // Leftover temporaries are named apart (.summary.json.tmp-PID), never the file itself.
    for e in std::fs::read_dir(dir.path()).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            name == "summary.json" || name.starts_with(".summary.json.tmp-"),
            "{name}"
        );
    }
}
