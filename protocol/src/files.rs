//! Files that one process writes and another reads back (a resume, the report): how they are
//! written. Their types live with the crate that writes them (`rt_controller::report`,
//! `slimdog_optimizer::daemon::BestFile`, `slimdog_sim::truth`, the `slimdog` CLI's summary);
//! this is the one way they reach the disk.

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

#[cfg(test)]
mod tests {
    use super::*;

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
