//! dt-files: a file appears whole under its name or not at all.
//!
//! Every file a tinydt stage writes (episodes, `dataset.json`, checkpoints, blobs, records,
//! shard parts) goes through [`AtomicFile`]: the bytes go to a `.partial` file of this writer's
//! own beside the target (its name holds the process id, a per-process counter and the clock,
//! so Slurm tasks on several hosts writing into one shared folder never share one), are
//! flushed and `fsync`ed, then renamed over the target, and the folder is `fsync`ed so the
//! rename survives a power cut. A writer dropped before [`AtomicFile::commit`] (an error, a
//! panic) removes its `.partial`; a process killed mid-write leaves only a `.partial`, which no
//! reader takes for a result ([`is_partial`]).

use std::ffi::OsString;
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

/// The suffix of every file being written.
pub const PARTIAL_SUFFIX: &str = ".partial";

/// Whether `name` is a file still being written (or left by a writer that was killed).
pub fn is_partial(name: &Path) -> bool {
    name.to_string_lossy().ends_with(PARTIAL_SUFFIX)
}

/// The files in `dir` still being written, or left by writers that were killed ([`is_partial`]):
/// none after every writer has committed or been dropped.
pub fn partials_in(dir: &Path) -> io::Result<Vec<PathBuf>> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if is_partial(&path) {
            found.push(path);
        }
    }
    Ok(found)
}

/// A `.partial` name beside `path` that no other writer, in this process or another, uses.
pub fn partial_path(path: &Path) -> PathBuf {
    // A name generator, not a setting: each call takes the next number.
    static WRITES: AtomicU64 = AtomicU64::new(0);
    let n = WRITES.fetch_add(1, Ordering::Relaxed);
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let mut name = OsString::from(path.as_os_str());
    name.push(format!(
        ".{}-{n}-{nanos:08x}{PARTIAL_SUFFIX}",
        std::process::id()
    ));
    PathBuf::from(name)
}

/// A file being written to `path` through a `.partial` file of its own.
#[derive(Debug)]
pub struct AtomicFile {
    file: Option<BufWriter<File>>,
    partial: PathBuf,
    path: PathBuf,
}

impl AtomicFile {
    /// Creates the `.partial` file for `path` (its folder must exist).
    pub fn create(path: &Path) -> io::Result<AtomicFile> {
        let partial = partial_path(path);
        let file = File::create(&partial)?;
        Ok(AtomicFile {
            file: Some(BufWriter::new(file)),
            partial,
            path: path.to_path_buf(),
        })
    }

    /// The file this becomes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn file(&mut self) -> &mut BufWriter<File> {
        self.file
            .as_mut()
            .expect("only commit takes the file, and commit consumes self")
    }

    /// Flushes and syncs the bytes, renames them over the target and syncs its folder.
    pub fn commit(mut self) -> io::Result<()> {
        let mut file = self.file.take().expect("commit runs once");
        let done = (|| {
            file.flush()?;
            file.get_ref().sync_all()?;
            drop(file);
            std::fs::rename(&self.partial, &self.path)?;
            sync_folder(&self.path)
        })();
        if done.is_err() {
            let _ = std::fs::remove_file(&self.partial);
        }
        done
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file().write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file().flush()
    }
}

impl Seek for AtomicFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.file().seek(pos)
    }
}

/// Makes a finished rename in `path`'s folder durable (a no-op where folders cannot be
/// opened for syncing).
fn sync_folder(path: &Path) -> io::Result<()> {
    #[cfg(unix)]
    {
        let folder = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        File::open(folder)?.sync_all()?;
    }
    #[cfg(not(unix))]
    let _ = path;
    Ok(())
}

/// Writes `bytes` to `path` through an [`AtomicFile`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dt-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// `path` holds `want`, nothing partial is left beside it; then its scratch `dir` goes.
    fn holds_and_nothing_is_left(dir: &Path, path: &Path, want: &[u8]) {
        assert_eq!(std::fs::read(path).unwrap(), want);
        assert_eq!(partials_in(dir).unwrap(), Vec::<PathBuf>::new());
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_committed_file_is_whole_and_leaves_nothing_behind() {
        let d = scratch("commit");
        let path = d.join("a.json");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two, longer").unwrap();
        holds_and_nothing_is_left(&d, &path, b"two, longer");
    }

    #[test]
    fn a_writer_dropped_before_commit_removes_its_partial_and_keeps_the_old_file() {
        let d = scratch("drop");
        let path = d.join("a.json");
        write_atomic(&path, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&path).unwrap();
            f.write_all(b"half").unwrap();
        }
        holds_and_nothing_is_left(&d, &path, b"old");
    }

    #[test]
    fn writers_of_one_path_at_once_each_rename_a_whole_file() {
        let d = scratch("race");
        let path = d.join("dataset.json");
        let contents: Vec<Vec<u8>> = (0..8u8).map(|i| vec![b'a' + i; 64 << 10]).collect();
        std::thread::scope(|s| {
            for c in &contents {
                let path = path.clone();
                s.spawn(move || {
                    for _ in 0..20 {
                        write_atomic(&path, c).unwrap();
                    }
                });
            }
        });
        let got = std::fs::read(&path).unwrap();
        assert!(
            contents.contains(&got),
            "a torn file of {} bytes",
            got.len()
        );
        holds_and_nothing_is_left(&d, &path, &got);
    }

    #[test]
    fn partial_names_differ_and_are_recognised() {
        let p = Path::new("/x/episode-000001.mcap");
        let (a, b) = (partial_path(p), partial_path(p));
        assert_ne!(a, b);
        assert!(is_partial(&a) && !is_partial(p));
        assert!(a.to_string_lossy().starts_with("/x/episode-000001.mcap."));
    }
}
