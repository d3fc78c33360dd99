//! One writer per output: an exclusive advisory lock on a lock file beside
//! every output a command appends to or builds (a results file, a latent
//! cache, a dataset being collected, a checkpoint folder being trained, a
//! diagnostic result folder), taken before any work starts and held until
//! the writer ends.
//!
//! The lock is the operating system's (`flock` on Unix, through
//! [`std::fs::File::try_lock`]; no crate needed since Rust 1.89): a process
//! that dies, by `kill -9` or a reboot, releases it, so a rerun is never
//! blocked by a stale file. The lock file stays behind (`.NAME.lock` beside
//! the output, holding the last writer's pid, host and start time) and means
//! nothing once no process holds it.
//!
//! On network file systems the guarantee is the file system's: NFSv4 and
//! Lustre (mounted with `flock`) forward the lock to the server, so writers
//! on different nodes exclude each other; NFSv3 without a lock manager, or
//! Lustre mounted with `localflock`, only excludes writers on the same node.
//! Parallel runs on a cluster should therefore write distinct files
//! (`--shard i/n`) and combine them with `plannable merge`.

use crate::Classify;
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Why an output could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process is writing the output.
    #[error("{} is being written by another process ({holder}); wait for it to finish, or write to another output", output.display())]
    Held {
        /// The output.
        output: PathBuf,
        /// Who holds it, as its lock file says (pid, host, start time, command).
        holder: String,
    },
    /// The lock file could not be created, read or written.
    #[error("cannot lock {}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
}

impl Classify for LockError {
    fn is_input_error(&self) -> bool {
        matches!(self, LockError::Held { .. })
    }
}

/// The exclusive lock of one output, released when dropped (or when the
/// process ends, however it ends).
#[derive(Debug)]
pub struct OutputLock {
    _file: File,
}

/// The lock file of `output`: `.NAME.lock` beside it (for a file and for a
/// folder alike, so a folder's contents stay its own).
pub fn lock_path(output: &Path) -> PathBuf {
    crate::fsutil::hidden_sibling(output, "lock")
}

impl OutputLock {
    /// Locks `output` for this process, creating its parent folder and lock
    /// file as needed and recording who holds it; refuses at once, naming
    /// the holder, when another process (or another lock in this one) holds
    /// it.
    pub fn acquire(output: &Path) -> Result<OutputLock, LockError> {
        let path = lock_path(output);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                return Err(LockError::Held {
                    output: output.to_path_buf(),
                    holder: if holder.is_empty() {
                        "a process that has not yet said who it is".into()
                    } else {
                        holder.to_string()
                    },
                });
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)).map(drop))
            .and_then(|()| writeln!(file, "{}", holder_line()))
            .and_then(|()| file.sync_data())
            .map_err(io)?;
        Ok(OutputLock { _file: file })
    }
}

/// `pid 123 on HOST since 2026-12-15T10:00:00Z (plannable plan ...)`.
fn holder_line() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::env::var("HOSTNAME"))
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "an unknown host".into());
    let since = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .ok()
        .and_then(|d| chrono::DateTime::from_timestamp(d.as_secs() as i64, 0))
        .map(|t| t.to_rfc3339_opts(chrono::SecondsFormat::Secs, true))
        .unwrap_or_else(|| "an unknown time".into());
    let command: Vec<String> = std::env::args()
        .take(3)
        .map(|a| {
            Path::new(&a)
                .file_name()
                .map_or(a.clone(), |n| n.to_string_lossy().into_owned())
        })
        .collect();
    format!(
        "pid {} on {host} since {since} ({})",
        std::process::id(),
        command.join(" ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_naming_the_holder_until_the_first_ends() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sub/results.jsonl");
        let first = OutputLock::acquire(&out).unwrap();
        assert!(dir.path().join("sub/.results.jsonl.lock").is_file());
        let err = OutputLock::acquire(&out).unwrap_err();
        assert!(err.is_input_error());
        let msg = err.to_string();
        assert!(
            msg.starts_with(&format!(
                "{} is being written by another process (pid {} on ",
                out.display(),
                std::process::id()
            )),
            "{msg}"
        );
        assert!(
            msg.contains(" since 20") && msg.ends_with("or write to another output"),
            "{msg}"
        );
        // Another output is independent.
        let _other = OutputLock::acquire(&dir.path().join("other")).unwrap();
        drop(first);
        let _again = OutputLock::acquire(&out).unwrap();
    }

    #[test]
    fn a_folder_is_locked_beside_it_and_its_contents_stay_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let cache = dir.path().join("cache");
        std::fs::create_dir_all(&cache).unwrap();
        let _lock = OutputLock::acquire(&cache).unwrap();
        assert_eq!(lock_path(&cache), dir.path().join(".cache.lock"));
        assert_eq!(std::fs::read_dir(&cache).unwrap().count(), 0);
    }
}
