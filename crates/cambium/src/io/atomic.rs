//! Outputs appear whole or not at all: every writer writes into a temporary file in the target
//! folder and renames it over the target only once everything is written.

use super::error::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The files this process has read: an output may not replace one (`-o` naming the input
/// by mistake would otherwise swap a point cloud for a table, atomically and for good).
static INPUTS: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Notes that `path` is an input of this process ([`AtomicFile`] will not replace it).
pub fn note_input(path: &Path) {
    if let Ok(p) = path.canonicalize() {
        if let Ok(mut v) = INPUTS.lock() {
            if !v.contains(&p) {
                v.push(p);
            }
        }
    }
}

fn refuse_input(target: &Path) -> Result<()> {
    let Ok(t) = target.canonicalize() else {
        return Ok(());
    };
    if INPUTS.lock().is_ok_and(|v| v.contains(&t)) {
        return Err(Error::format(
            target,
            "is an input of this command: writing there would replace it; give another output name",
        ));
    }
    Ok(())
}

/// A file being written. Dropped without [`AtomicFile::commit`], it leaves nothing behind.
#[derive(Debug)]
pub struct AtomicFile {
    tmp: tempfile::NamedTempFile,
    target: PathBuf,
}

impl AtomicFile {
    pub fn create(target: &Path) -> Result<AtomicFile> {
        let dir = parent_dir(target);
        if target.is_dir() {
            return Err(Error::format(target, "is a directory, expected a file name"));
        }
        refuse_input(target)?;
        let tmp = tempfile::Builder::new()
            .prefix(".cambium-")
            .suffix(".part")
            .tempfile_in(&dir)
            .map_err(|e| Error::io(target, annotate(e, &dir)))?;
        Ok(AtomicFile {
            tmp,
            target: target.to_path_buf(),
        })
    }

    /// A second handle on the temporary file (for writers that want to own a `File`).
    pub fn file(&self) -> Result<File> {
        self.tmp
            .as_file()
            .try_clone()
            .map_err(|e| Error::io(&self.target, e))
    }

    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Moves the finished file into place.
    pub fn commit(self) -> Result<()> {
        let target = self.target.clone();
        refuse_input(&target)?;
        self.tmp.as_file().sync_all().ok();
        self.tmp
            .persist(&target)
            .map_err(|e| Error::io(&target, e.error))?;
        Ok(())
    }
}

/// Writes the whole output with `write` and moves it into place only if `write` succeeds.
pub fn write_atomic(target: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let out = AtomicFile::create(target)?;
    let mut w = BufWriter::with_capacity(1 << 20, out.file()?);
    write(&mut w)?;
    w.flush().map_err(|e| Error::io(target, e))?;
    drop(w);
    out.commit()
}

/// Fails early, before any work, when `target` cannot be written.
pub fn check_writable(target: &Path) -> Result<()> {
    AtomicFile::create(target).map(drop)
}

fn parent_dir(target: &Path) -> PathBuf {
    match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

fn annotate(e: std::io::Error, dir: &Path) -> std::io::Error {
    let what = match e.kind() {
        std::io::ErrorKind::NotFound => format!("folder {} does not exist", dir.display()),
        std::io::ErrorKind::PermissionDenied => {
            format!("cannot write in folder {} (permission denied)", dir.display())
        }
        _ => format!("cannot create a file in {}: {e}", dir.display()),
    };
    std::io::Error::new(e.kind(), what)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_input_is_never_replaced() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("in.laz");
        std::fs::write(&p, b"the input").unwrap();
        note_input(&p);
        let e = write_atomic(&p, |w| w.write_all(b"a table").map_err(|e| Error::io(&p, e)))
            .unwrap_err()
            .to_string();
        assert!(e.contains("is an input"), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"the input");
        // Named another way, it is the same file.
        let other = d.path().join(".").join("in.laz");
        assert!(check_writable(&other).is_err());
    }

    #[test]
    fn failed_write_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.txt");
        let r = write_atomic(&target, |w| {
            w.write_all(b"half").unwrap();
            Err(Error::Invalid { what: "boom".into() })
        });
        assert!(r.is_err());
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn successful_write_lands() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.txt");
        write_atomic(&target, |w| {
            w.write_all(b"whole").map_err(|e| Error::io(&target, e))
        })
        .unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"whole");
    }

    #[test]
    fn missing_folder_is_named() {
        let e = check_writable(Path::new("/nonexistent-dir-cambium/x.laz")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("/nonexistent-dir-cambium/x.laz"), "{msg}");
        assert!(msg.contains("does not exist"), "{msg}");
    }
}
