//! The one way the program replaces a file: write a temporary file beside it, then rename
//! it onto the target, so that a reader (a renderer watching the output folder, a client
//! that disconnects mid-run) sees the old file or the new one, never a part of either.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// The temporary name the atomic writes use before renaming: a hidden sibling named after
/// the file and the writing process (`.materials.json.tmp1234`), in the same folder so that
/// the rename stays on one file system, hidden so that a viewer watching the folder ignores
/// it, per process so that two writers never share one.
pub fn temporary_path(path: &Path) -> PathBuf {
    let mut name = std::ffi::OsString::from(".");
    name.push(path.file_name().unwrap_or_default());
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// Writes `bytes` to `path` atomically (module docs), synced to disk before the rename.
/// Errors name the file; a failed write or rename removes the temporary file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    write_atomic_with(path, |tmp| {
        let write = || -> std::io::Result<()> {
            let mut f = std::fs::File::create(tmp)?;
            f.write_all(bytes)?;
            f.sync_all()
        };
        write().map_err(|e| Error::io(tmp, e))
    })
}

/// Atomic replacement for writers that produce the file themselves: `write` creates the
/// temporary file it is given (a PLY writer, an EXR encoder), then it is renamed onto `path`.
pub fn write_atomic_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temporary_path(path);
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert!(!temporary_path(&p).exists());
        let failed = write_atomic_with(&p, |tmp| {
            std::fs::write(tmp, b"part").unwrap();
            Err(crate::Error::Invalid("writer failed".into()))
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert!(!temporary_path(&p).exists());
    }
}
