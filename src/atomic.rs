//! Output files that appear whole or not at all.
//!
//! Every file mhs-des writes (CSV, JSON, SVG, reports, tuned constants,
//! checkpoints) goes through [`AtomicFile`]: the bytes go to a temporary file
//! beside the target (same folder, so the rename stays on one file system),
//! are flushed to disk, and the temporary file is renamed over the target.
//! A reader sees the old file or the new one, never a truncated one; a run
//! killed half way leaves at most a `.NAME.PID.N.tmp` file, never a partial
//! `NAME`; two runs writing the same path each rename a whole file of their
//! own (the last one wins) instead of interleaving. A target that is a
//! device or a pipe (`/dev/stdout`) is written directly.

use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A file being written; [`AtomicFile::commit`] puts it in place, dropping
/// it uncommitted removes it.
#[derive(Debug)]
pub struct AtomicFile {
    file: Option<io::BufWriter<std::fs::File>>,
    tmp: PathBuf,
    path: PathBuf,
    /// Writing straight to `path`: it is a device or pipe (`/dev/stdout`),
    /// which a rename would replace rather than write to.
    direct: bool,
}

impl AtomicFile {
    /// Starts writing `path` (its folder must exist).
    pub(crate) fn create(path: &Path) -> io::Result<AtomicFile> {
        if std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir()) {
            let file = std::fs::OpenOptions::new().write(true).open(path)?;
            return Ok(AtomicFile {
                file: Some(io::BufWriter::new(file)),
                tmp: path.to_path_buf(),
                path: path.to_path_buf(),
                direct: true,
            });
        }
        let name = path
            .file_name()
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "not a file name"))?;
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp = path.with_file_name(format!(
            ".{}.{}.{n}.tmp",
            name.to_string_lossy(),
            std::process::id()
        ));
        let file = std::fs::File::create(&tmp)?;
        Ok(AtomicFile {
            file: Some(io::BufWriter::new(file)),
            tmp,
            path: path.to_path_buf(),
            direct: false,
        })
    }

    /// Flushes the bytes to disk and renames the file over its target.
    pub fn commit(mut self) -> io::Result<()> {
        let w = self.file.take().expect("an uncommitted file");
        let f = w.into_inner().map_err(|e| e.into_error())?;
        if self.direct {
            return Ok(());
        }
        f.sync_all()?;
        drop(f);
        std::fs::rename(&self.tmp, &self.path)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.as_mut().expect("an uncommitted file").write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.as_mut().expect("an uncommitted file").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() && !self.direct {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// A CSV writer onto an [`AtomicFile`] for `path`.
pub(crate) fn csv_writer(path: &Path) -> io::Result<csv::Writer<AtomicFile>> {
    Ok(csv::Writer::from_writer(AtomicFile::create(path)?))
}

/// Finishes a [`csv_writer`]: flushes it and puts the file in place.
pub(crate) fn finish_csv(w: csv::Writer<AtomicFile>) -> io::Result<()> {
    w.into_inner().map_err(|e| e.into_error())?.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_or_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write(&p, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half of the new").unwrap();
            // Dropped uncommitted (an error half way): the old file stays.
        }
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        write(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        // No temporary file is left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
