//! A file being written, which appears under its name complete or not at
//! all, and never by following a link someone planted.
//!
//! Where the file system has `O_TMPFILE` (ext4, XFS, Btrfs, tmpfs and most
//! others on Linux), the data goes to an unnamed file in the target's
//! directory: until [`Pending::persist`] it has no name, so a process that
//! is killed (even with `SIGKILL`) or fails leaves nothing behind, and there
//! is no name another user could plant a link at. `persist` then links it
//! under a fresh random name, created exclusively (`linkat`, which fails
//! rather than follow or replace anything), and renames that over the
//! target; only a kill in the microseconds between the two can leave that
//! name behind.
//!
//! Elsewhere it is a named temporary: `.<target name>.phitrace-<pid>-<random>.partial`,
//! created with `O_CREAT | O_EXCL` (never following a link) by the
//! `tempfile` crate, removed on every error and dropped write, renamed into
//! place when complete. What a kill leaves of either name is recognisable:
//! the next write to the same target removes such files whose process is
//! gone (and that are plain files of this user).

use std::fs::{File, OpenOptions};
use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use tempfile::{Builder, TempPath};

/// An output file not yet under its name.
pub struct Pending {
    file: File,
    /// A named temporary, where the file system has no unnamed files.
    named: Option<TempPath>,
    target: PathBuf,
    dir: PathBuf,
}

impl Pending {
    /// A pending file for `target`, in `target`'s directory.
    pub fn create(target: &Path) -> io::Result<Pending> {
        let name =
            target.file_name().ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "the path names no file"))?;
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        remove_stale(&dir, &name.to_string_lossy());
        let unnamed = OpenOptions::new().write(true).custom_flags(libc::O_TMPFILE).mode(0o666).open(&dir);
        match unnamed {
            Ok(file) => Ok(Pending { file, named: None, target: target.to_path_buf(), dir }),
            Err(e) if matches!(e.raw_os_error(), Some(libc::EOPNOTSUPP | libc::EISDIR | libc::EINVAL)) => {
                Pending::create_named(target, dir)
            }
            Err(e) => Err(e),
        }
    }

    /// A pending file with a temporary name, in `dir`.
    fn create_named(target: &Path, dir: PathBuf) -> io::Result<Pending> {
        let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let prefix = temp_prefix(&name);
        let temp = Builder::new()
            .prefix(&prefix)
            .suffix(SUFFIX)
            .permissions(std::fs::Permissions::from_mode(0o644))
            .tempfile_in(&dir)?;
        let (file, path) = temp.into_parts();
        NAMED.lock().unwrap_or_else(|e| e.into_inner()).push(path.to_path_buf());
        Ok(Pending { file, named: Some(path), target: target.to_path_buf(), dir })
    }

    /// The file to write to.
    pub fn file(&self) -> &File {
        &self.file
    }

    /// Give the complete file its name (replacing any file of that name).
    pub fn persist(mut self) -> io::Result<()> {
        self.file.sync_data()?;
        match self.named.take() {
            Some(path) => {
                forget_named(&path);
                path.persist(&self.target).map_err(|e| e.error)
            }
            None => {
                let name = self.target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                let source = format!("/proc/self/fd/{}", self.file.as_raw_fd());
                let prefix = temp_prefix(&name);
                let link = Builder::new().prefix(&prefix).suffix(SUFFIX).make_in(&self.dir, |path| {
                    rustix::fs::linkat(
                        rustix::fs::CWD,
                        source.as_str(),
                        rustix::fs::CWD,
                        path,
                        rustix::fs::AtFlags::SYMLINK_FOLLOW,
                    )
                    .map_err(io::Error::from)
                })?;
                link.persist(&self.target).map(drop).map_err(|e| e.error)
            }
        }
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        if let Some(path) = &self.named {
            forget_named(path);
        }
    }
}

/// The named temporaries being written, for [`remove_pending`].
static NAMED: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn forget_named(path: &Path) {
    NAMED.lock().unwrap_or_else(|e| e.into_inner()).retain(|p| p != path);
}

/// Remove every named temporary being written, for a program about to exit
/// at once (a second interrupt): unnamed ones vanish with the process.
pub fn remove_pending() {
    for path in NAMED.lock().unwrap_or_else(|e| e.into_inner()).drain(..) {
        let _ = std::fs::remove_file(path);
    }
}

/// Temporary names are `<prefix><random>.partial`.
const SUFFIX: &str = ".partial";

/// `.<name>.phitrace-<pid>-`: which target, and which process wrote it.
fn temp_prefix(name: &str) -> String {
    format!(".{name}.phitrace-{}-", std::process::id())
}

/// Remove what killed writers of `name` left in `dir`: plain files of this
/// user named as [`temp_prefix`] and [`SUFFIX`] name them, whose process is
/// gone.
fn remove_stale(dir: &Path, name: &str) {
    let prefix = format!(".{name}.phitrace-");
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(rest) = file.to_str().and_then(|f| f.strip_prefix(&prefix)) else { continue };
        let Some(pid) = rest.strip_suffix(SUFFIX).and_then(|r| r.split('-').next()?.parse::<u32>().ok()) else {
            continue;
        };
        let alive = pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists();
        let ours = std::fs::symlink_metadata(entry.path()).is_ok_and(|m| m.is_file() && m.uid() == uid);
        if !alive && ours {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    }

    #[test]
    fn a_pending_file_has_no_name_until_persisted() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.txt");
        let p = Pending::create(&target).unwrap();
        p.file().write_all(b"complete").unwrap();
        assert!(names(dir.path()).is_empty(), "{:?}", names(dir.path()));
        p.persist().unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"complete");
        assert_eq!(names(dir.path()), ["out.txt"]);
        // Dropped without persisting: nothing, and the old file is untouched.
        let p = Pending::create(&target).unwrap();
        p.file().write_all(b"partial").unwrap();
        drop(p);
        assert_eq!(names(dir.path()), ["out.txt"]);
        assert_eq!(std::fs::read(&target).unwrap(), b"complete");
    }

    #[test]
    fn a_named_pending_file_is_removed_unless_persisted() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.txt");
        let p = Pending::create_named(&target, dir.path().to_path_buf()).unwrap();
        p.file().write_all(b"partial").unwrap();
        let temp = names(dir.path());
        assert!(temp.len() == 1 && temp[0].starts_with(".out.txt.phitrace-") && temp[0].ends_with(".partial"));
        drop(p);
        assert!(names(dir.path()).is_empty());
        let p = Pending::create_named(&target, dir.path().to_path_buf()).unwrap();
        p.file().write_all(b"complete").unwrap();
        p.persist().unwrap();
        assert_eq!(names(dir.path()), ["out.txt"]);
        let p = Pending::create_named(&target, dir.path().to_path_buf()).unwrap();
        remove_pending();
        assert_eq!(names(dir.path()), ["out.txt"], "an emergency exit leaves no temporary");
        drop(p);
    }

    #[test]
    fn a_planted_link_is_replaced_not_followed() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("victim");
        std::fs::write(&victim, b"precious").unwrap();
        let target = dir.path().join("out.txt");
        std::os::unix::fs::symlink(&victim, &target).unwrap();
        // Links at every name a writer of this process could pick first.
        for i in 0..4 {
            let planted = dir.path().join(format!(".out.txt.phitrace-{}-{i}.partial", std::process::id()));
            std::os::unix::fs::symlink(&victim, planted).unwrap();
        }
        let p = Pending::create(&target).unwrap();
        p.file().write_all(b"mine").unwrap();
        p.persist().unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
        assert!(!std::fs::symlink_metadata(&target).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(&target).unwrap(), b"mine");
    }

    #[test]
    fn stale_temporaries_of_dead_writers_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        // A pid that cannot exist (above the kernel's limit).
        let stale = dir.path().join(".out.exr.phitrace-4294967295-abc123.partial");
        let other = dir.path().join(".other.exr.phitrace-4294967295-abc123.partial");
        let live = dir.path().join(format!(".out.exr.phitrace-{}-x.partial", std::process::id()));
        for f in [&stale, &other, &live] {
            std::fs::write(f, b"left").unwrap();
        }
        Pending::create(&dir.path().join("out.exr")).unwrap();
        assert!(!stale.exists(), "the dead writer's temporary stayed");
        assert!(other.exists() && live.exists(), "another target's or a live writer's file was removed");
    }
}
