//! An item's lock: `.fat-batch/locks/REL.lock`, so that an item run twice at once (two array tasks
//! given the same index, a local run beside a cluster's) is de-identified once.
//!
//! The lock is taken by creating the file exclusively (`O_EXCL`, `outfile::create_exclusive`); it
//! holds `host pid` of its owner. While the item runs its owner refreshes the file's modification time
//! every [`REFRESH`] seconds; a lock not refreshed for [`STALE`] seconds (its owner was killed with
//! its node, or `kill -9`), or one of this host whose process is gone, is stale and is taken over.
//! Dropping the [`Lock`] removes it. A batch's registration on the output folder
//! ([`super::runs`]) is refreshed and taken for stale by the same rule ([`owner_gone`]). The takeover of a stale lock is not atomic (two processes that
//! both find it stale in the same instant could both take it); the completion record is still written
//! atomically, so the worst case is one video de-identified twice.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use super::BatchError;

/// Seconds between two refreshes of a held lock.
pub const REFRESH: u64 = 20;
/// Seconds without a refresh after which a lock is stale.
pub const STALE: u64 = 120;

/// A held lock (removed when dropped).
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
    refreshed: Instant,
}

fn owner() -> String {
    format!("{} {}", super::hostname(), std::process::id())
}

/// Whether the lock at `path` is stale: not refreshed for [`STALE`] seconds, or held by a process
/// of this host that no longer runs.
fn stale(path: &Path, text: &str) -> bool {
    let mut words = text.split_whitespace();
    let host = words.next();
    let pid = words.next().and_then(|p| p.parse::<i32>().ok());
    owner_gone(path, host, pid)
}

/// Whether the owner of the file at `path` (a lock, or a batch's registration in
/// [`super::runs`]), process `pid` of `host`, is gone: the file was not refreshed for [`STALE`]
/// seconds, or `host` is this host and `pid` no longer runs. Missing `host` or `pid`: by the
/// file's age alone.
pub(crate) fn owner_gone(path: &Path, host: Option<&str>, pid: Option<i32>) -> bool {
    let old = std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| SystemTime::now().duration_since(t).ok())
        .is_some_and(|age| age > Duration::from_secs(STALE));
    let gone = match (host, pid) {
        (Some(h), Some(pid)) if h == super::hostname() => {
            // SAFETY: kill with signal 0 only checks whether the process exists.
            let failed = unsafe { libc::kill(pid, 0) } != 0;
            failed && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH)
        }
        _ => false,
    };
    old || gone
}

impl Lock {
    /// Takes the lock, or `None` when another live process holds it.
    pub fn acquire(path: &Path) -> Result<Option<Lock>, BatchError> {
        super::make_parent(path)?;
        for _ in 0..2 {
            if crate::outfile::create_exclusive(path, owner().as_bytes())? {
                return Ok(Some(Lock {
                    path: path.to_path_buf(),
                    refreshed: Instant::now(),
                }));
            }
            let text = std::fs::read_to_string(path).unwrap_or_default();
            if !stale(path, &text) {
                return Ok(None);
            }
            tracing::info!("taking over the stale lock {} ({text})", path.display());
            let _ = std::fs::remove_file(path);
        }
        Ok(None)
    }

    /// Refreshes the lock when [`REFRESH`] seconds have passed since the last time.
    pub fn refresh(&mut self) {
        if self.refreshed.elapsed() >= Duration::from_secs(REFRESH) {
            if let Err(e) = crate::outfile::touch(&self.path) {
                tracing::warn!("refreshing the lock: {e}");
            }
            self.refreshed = Instant::now();
        }
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Who holds the lock at `path` (`host pid`), when it is held and not stale.
pub fn holder(path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    (!stale(path, &text)).then(|| text.trim().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_is_held_once_and_a_dead_owners_lock_is_taken_over() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("locks/a.mp4.lock");
        let lock = Lock::acquire(&p).unwrap().expect("free");
        assert!(Lock::acquire(&p).unwrap().is_none(), "held by this process");
        assert!(holder(&p).is_some_and(|h| h.ends_with(&std::process::id().to_string())));
        drop(lock);
        assert!(!p.exists() && holder(&p).is_none());
        // A lock of this host whose process is gone is stale.
        std::fs::write(&p, format!("{} 999999999", super::super::hostname())).unwrap();
        assert!(holder(&p).is_none());
        assert!(Lock::acquire(&p).unwrap().is_some());
        // Another host's lock, refreshed just now, is respected.
        std::fs::write(&p, "elsewhere 1").unwrap();
        assert_eq!(holder(&p).as_deref(), Some("elsewhere 1"));
        assert!(Lock::acquire(&p).unwrap().is_none());
    }
}
