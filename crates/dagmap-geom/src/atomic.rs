//! The output discipline every dagmap writer follows (docs/reliability.md).
//!
//! - An output is written to a fresh temporary file beside it, flushed, synced and renamed
//!   over the target, so a failure leaves nothing half written and the old file intact.
//! - Only a regular file (or nothing) is ever replaced: a symbolic link, FIFO, device node,
//!   socket or directory at the target is refused. `-` writes to standard output instead, the
//!   explicit way to stream an output; write errors there (a full disk, a closed pipe) are
//!   reported, never dropped.
//! - A command with several outputs opens an [`OutputStage`]: while it is open every write is
//!   staged (written and synced to its temporary file) and [`OutputStage::commit`] renames
//!   them all at the end; dropping the stage uncommitted removes them, so a failure in any
//!   step leaves every pre-existing output byte-identical.

use std::cell::RefCell;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The path that means "standard output" to [`write_atomically`].
pub const STDOUT_PATH: &str = "-";

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// What the open [`OutputStage`]s of one thread hold.
#[derive(Default)]
struct Staged {
    /// How many stages are open (they nest).
    depth: usize,
    /// `(temporary, final)` paths, in the order written.
    files: Vec<(PathBuf, PathBuf)>,
}

thread_local! {
    static STAGE: RefCell<Staged> = RefCell::new(Staged::default());
}

fn with_stage<T>(f: impl FnOnce(&mut Staged) -> T) -> T {
    STAGE.with(|s| f(&mut s.borrow_mut()))
}

/// Refuse an output target that is not a regular file or absent.
///
/// The error's message names the kind of file found, not the path: callers wrap it with the path.
pub fn check_output_target(path: &Path) -> std::io::Result<()> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    let ft = meta.file_type();
    if ft.is_file() {
        return Ok(());
    }
    let kind = if ft.is_symlink() {
        "a symbolic link"
    } else if ft.is_dir() {
        "a directory"
    } else {
        special_kind(&ft)
    };
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!(
            "refusing to replace {kind}: outputs go to regular files (use `-` to write to standard output)"
        ),
    ))
}

/// Check before any work that `path` can be written: [`STDOUT_PATH`], or a regular file or
/// nothing ([`check_output_target`]) in a folder that exists. Commands call it on every output
/// up front, so a bad `-o` fails in a second, not after an hour of mapping.
pub fn check_output_path(path: &Path) -> std::io::Result<()> {
    if path.as_os_str() == STDOUT_PATH {
        return Ok(());
    }
    check_output_target(path)?;
    let dir = parent_dir(path);
    match std::fs::metadata(&dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => Err(std::io::Error::new(
            std::io::ErrorKind::NotADirectory,
            format!("{} is not a folder", dir.display()),
        )),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("the folder {} does not exist", dir.display()),
        )),
        Err(e) => Err(e),
    }
}

#[cfg(unix)]
fn special_kind(ft: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if ft.is_fifo() {
        "a FIFO"
    } else if ft.is_char_device() || ft.is_block_device() {
        "a device node"
    } else if ft.is_socket() {
        "a socket"
    } else {
        "a special file"
    }
}

#[cfg(not(unix))]
fn special_kind(_: &std::fs::FileType) -> &'static str {
    "a special file"
}

/// Write a file so that a failure leaves nothing half written (see the module doc).
///
/// The content goes to a new temporary file beside `path` (same directory, so the final rename
/// stays on one file system; created exclusively, so nothing already there is followed), is
/// flushed and synced, and is renamed over `path`; the directory is synced after. On error the
/// temporary file is removed and `path` is untouched. `path` must be absent or a regular file;
/// [`STDOUT_PATH`] writes to standard output. While an [`OutputStage`] is open the rename waits
/// for its commit.
pub fn write_atomically<F>(path: &Path, write: F) -> std::io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    if path.as_os_str() == STDOUT_PATH {
        return write_to_stdout(write);
    }
    check_output_target(path)?;
    let dir = parent_dir(path);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_owned());
    let tmp = dir.join(format!(
        ".{name}.{}.{}.tmp",
        std::process::id(),
        TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let file = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        w.flush()?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        let staged = with_stage(|stage| {
            if stage.depth == 0 {
                return false;
            }
            // A second write of the same output replaces the first staged one.
            if let Some(i) = stage.files.iter().position(|(_, p)| p == path) {
                let (old, _) = stage.files.remove(i);
                let _ = std::fs::remove_file(old);
            }
            stage.files.push((tmp.clone(), path.to_path_buf()));
            true
        });
        if staged {
            return Ok(());
        }
        std::fs::rename(&tmp, path)?;
        sync_dir(&dir);
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

fn write_to_stdout<F>(write: F) -> std::io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    // Render into an anonymous temporary file, then copy it out: the writer type stays one.
    let file = tempfile::tempfile()?;
    let mut w = BufWriter::new(file);
    write(&mut w)?;
    w.flush()?;
    let mut file = w.into_inner().map_err(|e| e.into_error())?;
    std::io::Seek::rewind(&mut file)?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    std::io::copy(&mut file, &mut out)?;
    out.flush()
}

/// Best effort: make the rename durable (a directory cannot be synced on every platform).
fn sync_dir(dir: &Path) {
    #[cfg(unix)]
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    #[cfg(not(unix))]
    let _ = dir;
}

/// All-or-nothing outputs for a command that writes several files.
///
/// While a stage is open on a thread, [`write_atomically`] on that thread
/// writes and syncs each output to its temporary file but does not rename it. [`commit`]
/// renames them all; dropping the stage without committing removes the temporary files, so the
/// outputs that existed before are left byte-identical. Stages nest: only the outermost commits.
///
/// [`commit`]: OutputStage::commit
#[must_use = "an output stage that is dropped discards its outputs"]
#[derive(Debug)]
pub struct OutputStage {
    committed: bool,
}

impl OutputStage {
    /// Open a stage.
    pub fn begin() -> Self {
        with_stage(|s| s.depth += 1);
        OutputStage { committed: false }
    }

    /// Rename every staged output into place (outermost stage only) and return the paths.
    ///
    /// A rename that fails (rare: both files are in the same directory) is reported with its
    /// path; the outputs not yet renamed are removed.
    pub fn commit(mut self) -> std::io::Result<Vec<PathBuf>> {
        self.committed = true;
        let staged = with_stage(|s| {
            s.depth -= 1;
            if s.depth > 0 {
                Vec::new()
            } else {
                std::mem::take(&mut s.files)
            }
        });
        let mut done = Vec::with_capacity(staged.len());
        let mut iter = staged.into_iter();
        while let Some((tmp, path)) = iter.next() {
            let renamed = check_output_target(&path).and_then(|_| std::fs::rename(&tmp, &path));
            if let Err(e) = renamed {
                let _ = std::fs::remove_file(&tmp);
                for (t, _) in iter {
                    let _ = std::fs::remove_file(t);
                }
                return Err(std::io::Error::new(
                    e.kind(),
                    format!("{}: {e}", path.display()),
                ));
            }
            sync_dir(&parent_dir(&path));
            done.push(path);
        }
        Ok(done)
    }
}

impl Drop for OutputStage {
    fn drop(&mut self) {
        if self.committed {
            return;
        }
        let discarded = with_stage(|s| {
            s.depth -= 1;
            if s.depth == 0 {
                std::mem::take(&mut s.files)
            } else {
                Vec::new()
            }
        });
        for (tmp, _) in discarded {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// Whether `name` (a crop id, an area name from a data file) is safe as one path component:
/// not empty, not `.` or `..`, no path separator, no NUL, not absolute, at most 255 bytes.
pub fn is_plain_file_name(name: &str) -> bool {
    !name.is_empty()
        && name != "."
        && name != ".."
        && name.len() <= 255
        && !name.contains(['/', '\\', '\0'])
        && !Path::new(name).is_absolute()
        && !name.contains(':')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .expect("read_dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn failure_leaves_nothing() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("out.txt");
        let r = write_atomically(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("boom"))
        });
        assert!(r.is_err());
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(dir.path()).expect("read_dir").count(), 0);
    }

    #[test]
    fn success_replaces_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("out.txt");
        std::fs::write(&path, b"old").expect("write");
        write_atomically(&path, |w| w.write_all(b"new")).expect("atomic write");
        assert_eq!(std::fs::read(&path).expect("read"), b"new");
    }

    #[cfg(unix)]
    #[test]
    fn refuses_symlinks_directories_and_fifos() {
        let dir = tempfile::tempdir().expect("tempdir");
        let target = dir.path().join("target.txt");
        std::fs::write(&target, b"keep").expect("write");
        let link = dir.path().join("link.txt");
        std::os::unix::fs::symlink(&target, &link).expect("symlink");
        let e = write_atomically(&link, |w| w.write_all(b"x")).expect_err("symlink refused");
        assert!(e.to_string().contains("symbolic link"), "{e}");
        assert!(std::fs::symlink_metadata(&link).expect("meta").is_symlink());
        assert_eq!(std::fs::read(&target).expect("read"), b"keep");
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).expect("mkdir");
        let e = write_atomically(&sub, |w| w.write_all(b"x")).expect_err("dir refused");
        assert!(e.to_string().contains("directory"), "{e}");
        let e = write_atomically(Path::new("/dev/null"), |w| w.write_all(b"x"))
            .expect_err("device refused");
        assert!(e.to_string().contains("device node"), "{e}");
        assert_eq!(names(dir.path()), ["link.txt", "sub", "target.txt"]);
    }

    #[test]
    fn a_dropped_stage_leaves_old_outputs_and_a_committed_one_replaces_them() {
        let dir = tempfile::tempdir().expect("tempdir");
        let a = dir.path().join("a.txt");
        let b = dir.path().join("b.txt");
        std::fs::write(&a, b"old a").expect("write");
        {
            let _stage = OutputStage::begin();
            write_atomically(&a, |w| w.write_all(b"new a")).expect("stage a");
            write_atomically(&b, |w| w.write_all(b"new b")).expect("stage b");
            assert_eq!(std::fs::read(&a).expect("read"), b"old a");
            assert!(!b.exists());
        }
        assert_eq!(std::fs::read(&a).expect("read"), b"old a");
        assert_eq!(names(dir.path()), ["a.txt"]);
        let stage = OutputStage::begin();
        write_atomically(&a, |w| w.write_all(b"first")).expect("stage a");
        write_atomically(&a, |w| w.write_all(b"new a")).expect("stage a again");
        write_atomically(&b, |w| w.write_all(b"new b")).expect("stage b");
        let done = stage.commit().expect("commit");
        assert_eq!(done, [a.clone(), b.clone()]);
        assert_eq!(std::fs::read(&a).expect("read"), b"new a");
        assert_eq!(std::fs::read(&b).expect("read"), b"new b");
        assert_eq!(names(dir.path()), ["a.txt", "b.txt"]);
    }

    #[test]
    fn plain_names() {
        for ok in ["crop_000", "a.b", "x-1"] {
            assert!(is_plain_file_name(ok), "{ok}");
        }
        for bad in [
            "",
            ".",
            "..",
            "../x",
            "/etc/passwd",
            "a/b",
            "a\\b",
            "c:x",
            "a\0b",
        ] {
            assert!(!is_plain_file_name(bad), "{bad:?}");
        }
    }
}
