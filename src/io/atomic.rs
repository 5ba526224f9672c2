//! The one way the program replaces a file: write a temporary file beside it, then rename
//! it onto the target, so that a reader (a renderer watching the output folder, a client
//! that disconnects mid-run) sees the old file or the new one, never a part of either.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// The temporary name [`write_atomic`] writes before renaming: `path` with `.tmp` appended
/// (`materials.json.tmp`), in the same folder so that the rename stays on one file system.
pub fn temporary_path(path: &Path) -> PathBuf {
    let mut tmp: PathBuf = path.as_os_str().to_owned().into();
    tmp.as_mut_os_string().push(".tmp");
    tmp
}

/// Writes `bytes` to `path` atomically (module docs). Errors name the file; a failed rename
/// removes the temporary file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |tmp| std::fs::write(tmp, bytes).map_err(|e| Error::io(tmp, e)))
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
