//! Files that one process writes and another reads back (a resume, the report): how they are
//! written. The run directory's files have their types in `slimdog_rundir`; this is the one
//! way they reach the disk.

use std::fs::File;
use std::io::Write;
use std::path::Path;

/// Write `bytes` to `path` so that a reader, or a resume after a crash or a power cut, sees the
/// old file or the new one, never a part: a temporary file beside it, written and fsynced,
/// renamed over `path`, then the directory fsynced (so the rename itself is on the disk).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{} has no file name", path.display()),
        )
    })?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The simulator's link file: the path of the serial port it serves (a pseudo-terminal) and its
/// process id, so that a lockstep controller can tell a simulator that is slow (stopped, starved,
/// waiting for the disk) from one that is gone. Written once the port is open, read by whoever
/// opens the port (`rt-controller --link-file`, the tests).
///
/// The text is the port's path on the first line and `pid N` on the second.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkFile {
    /// The serial port's path (`/dev/pts/N`).
    pub port: String,
    /// The simulator's process id (`None` in a file without one).
    pub pid: Option<u32>,
}

impl LinkFile {
    /// The file's text.
    pub fn to_text(&self) -> String {
        match self.pid {
            Some(pid) => format!("{}\npid {pid}\n", self.port),
            None => format!("{}\n", self.port),
        }
    }

    /// Read the file's text; `None` while it is empty (not yet written).
    pub fn parse(text: &str) -> Option<Self> {
        let mut lines = text.lines().map(str::trim);
        let port = lines.next().filter(|p| !p.is_empty())?.to_string();
        let pid = lines
            .find_map(|l| l.strip_prefix("pid "))
            .and_then(|n| n.trim().parse().ok());
        Some(Self { port, pid })
    }

    /// Write it to `path` (a temporary file renamed over it: a reader sees all of it or nothing).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, self.to_text())?;
        std::fs::rename(&tmp, path)
    }

    /// Read `path`: `Ok(None)` while it does not exist or is still empty.
    pub fn read(path: &Path) -> std::io::Result<Option<Self>> {
        match std::fs::read_to_string(path) {
            Ok(text) => Ok(Self::parse(&text)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_link_file_carries_the_port_and_the_pid() {
        let f = LinkFile {
            port: "/dev/pts/7".into(),
            pid: Some(4242),
        };
        assert_eq!(f.to_text(), "/dev/pts/7\npid 4242\n");
        assert_eq!(LinkFile::parse(&f.to_text()), Some(f));
        // A file written by hand (the port alone) still works; an empty one is not there yet.
        assert_eq!(
            LinkFile::parse("/dev/ttyACM0\n"),
            Some(LinkFile {
                port: "/dev/ttyACM0".into(),
                pid: None
            })
        );
        assert_eq!(LinkFile::parse(""), None);
        assert_eq!(LinkFile::parse("\n"), None);
    }

    #[test]
    fn the_file_is_replaced_whole_and_no_temporary_is_left() {
        let dir = std::env::temp_dir().join(format!("slimdog-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.json");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.json")]);
        // A directory that does not exist: an error, nothing written.
        assert!(write_atomic(&dir.join("missing").join("b"), b"x").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
