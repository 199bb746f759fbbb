//! Writing outputs safely: nothing replaced, overwritten or half-written.
//!
//! Every file `fat` writes goes through here (`--trace`'s Chrome trace too: an [`OutFile`] that
//! `tracing-chrome` writes, committed when the command ends), but one: the synthetic training set
//! (`fat synth --subjects`, written by its generator into the folder it makes):
//! - [`check`] runs before any work: the output is not a folder, its folder exists and is writable,
//!   and it is none of the command's inputs (compared by resolved path and by device and inode, so a
//!   symlink or a hard link to an input is caught too).
//! - [`OutFile::begin`] picks where the bytes go. A regular file (or a new name) is written under a
//!   hidden temporary name in the same folder ([`partial_path`]) and renamed over the final name only by
//!   [`OutFile::commit`], so a failed or interrupted run never leaves a file that looks complete.
//!   Anything else — stdout (`-`), a FIFO, a character or block device, a socket, `/dev/…`, `/proc/…` —
//!   is written to directly and never renamed over (renaming would replace `/dev/null` or a FIFO by a
//!   regular file, and the FIFO's reader would get nothing).
//! - An [`OutFile`] dropped without a commit removes its temporary file, so every error path cleans
//!   up. The temporary names are also kept in a process-wide list that [`remove_temporaries`] empties:
//!   the second Ctrl-C calls it before exiting.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Why an output cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum OutError {
    #[error("{0} is a folder: give a file name inside it (e.g. {0}/out.mp4)")]
    Folder(String),
    #[error(
        "{path}: the folder {folder} does not exist (create it first, e.g. mkdir -p {folder})"
    )]
    NoFolder { path: String, folder: String },
    #[error("{path}: the folder {folder} is not writable")]
    ReadOnly { path: String, folder: String },
    #[error(
        "the output {output} is the input {input}: choose another output path (an input is never \
         overwritten)"
    )]
    IsInput { output: String, input: String },
    #[error("{path}: {message}")]
    Image { path: String, message: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// The name under which an output is written until it is complete: a hidden file in the same folder,
/// with the same extension (so the container can still be guessed from it).
pub fn partial_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let (stem, ext) = match name.rfind('.') {
        Some(i) if i > 0 => (&name[..i], &name[i..]),
        _ => (name.as_str(), ""),
    };
    path.with_file_name(format!(".{stem}.partial-{}{ext}", std::process::id()))
}

/// Temporary files of `path` left by processes that no longer run (killed before they finished).
pub fn leftovers(path: &Path) -> Vec<PathBuf> {
    partials(path)
        .into_iter()
        .filter(|(_, other)| {
            // SAFETY: kill with signal 0 only checks whether the process exists.
            let alive = unsafe { libc::kill(*other, 0) } == 0
                || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM);
            !alive
        })
        .map(|(p, _)| p)
        .collect()
}

/// Every temporary file of `path` ([`partial_path`] of any process), with the id of the process
/// that made it, sorted. A batch run that holds an item's lock removes them all: whatever process
/// made them (on this host or another one sharing the folder) no longer writes that output.
pub fn partials(path: &Path) -> Vec<(PathBuf, i32)> {
    let mine = partial_path(path);
    let name = mine.file_name().map(|n| n.to_string_lossy().into_owned());
    let Some(name) = name else {
        return Vec::new();
    };
    let pid = std::process::id().to_string();
    let Some((head, tail)) = name.split_once(&format!("-{pid}")) else {
        return Vec::new();
    };
    let folder = match mine.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let Ok(entries) = std::fs::read_dir(&folder) else {
        return Vec::new();
    };
    let mut out: Vec<(PathBuf, i32)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            let other = n
                .strip_prefix(head)?
                .strip_prefix('-')?
                .strip_suffix(tail)?;
            let other: i32 = other.parse().ok()?;
            Some((folder.join(&n), other))
        })
        .collect();
    out.sort();
    out
}

/// Creates `path` with `bytes` only if it does not exist (`O_EXCL`): `Ok(false)` when it does; a
/// failed write removes the file. The one write that is not atomic through a rename, on purpose: a
/// lock file, whose creation is the test-and-set (a batch item's lock, `src/batch/lock.rs`), and a
/// preview snapshot, whose new name is found by trying the next one (`src/preview/mod.rs`).
pub fn create_exclusive(path: &Path, bytes: &[u8]) -> Result<bool, OutError> {
    let io = |source| OutError::Io {
        path: path.display().to_string(),
        source,
    };
    let mut f = match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
    {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => return Ok(false),
        Err(e) => return Err(io(e)),
    };
    if let Err(e) = f.write_all(bytes).and_then(|_| f.sync_all()) {
        let _ = std::fs::remove_file(path);
        return Err(io(e));
    }
    Ok(true)
}

/// Sets the modification time of an existing file to now, its bytes untouched (a lock's heartbeat).
pub fn touch(path: &Path) -> Result<(), OutError> {
    let f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .and_then(|f| f.set_modified(std::time::SystemTime::now()));
    f.map_err(|source| OutError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Whether `path` is written to directly: stdout, or an existing path that is not a regular file
/// (FIFO, device, socket), or anything under `/dev` or `/proc`.
pub fn is_direct(path: &Path) -> bool {
    if path == Path::new("-") {
        return true;
    }
    if path.starts_with("/dev") || path.starts_with("/proc") {
        return true;
    }
    match std::fs::metadata(path) {
        Ok(m) => !m.is_file() && !m.is_dir(),
        Err(_) => false,
    }
}

/// Checks, before any work, that `path` can be written and is none of `inputs` (`-` entries, stdin,
/// are skipped).
pub fn check(path: &Path, inputs: &[&Path]) -> Result<(), OutError> {
    let shown = path.display().to_string();
    if path == Path::new("-") {
        return Ok(());
    }
    let meta = std::fs::metadata(path).ok();
    if meta.as_ref().is_some_and(|m| m.is_dir()) {
        return Err(OutError::Folder(shown.trim_end_matches('/').to_string()));
    }
    for input in inputs.iter().filter(|i| **i != Path::new("-")) {
        if same_file(path, input) {
            return Err(OutError::IsInput {
                output: shown,
                input: input.display().to_string(),
            });
        }
    }
    if is_direct(path) {
        return Ok(());
    }
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    match std::fs::metadata(&folder) {
        Ok(m) if m.is_dir() => {}
        _ => {
            return Err(OutError::NoFolder {
                path: shown,
                folder: folder.display().to_string(),
            })
        }
    }
    if !writable(&folder) {
        return Err(OutError::ReadOnly {
            path: shown,
            folder: folder.display().to_string(),
        });
    }
    Ok(())
}

/// Whether two paths name the same file: the same resolved path, or the same device and inode.
pub fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    if let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) {
        return ma.dev() == mb.dev() && ma.ino() == mb.ino();
    }
    // One does not exist yet: compare where they would resolve to.
    resolved(a).is_some_and(|ra| resolved(b).is_some_and(|rb| ra == rb))
}

/// The absolute, symlink-free path of `p`, resolving its folder when `p` itself does not exist.
fn resolved(p: &Path) -> Option<PathBuf> {
    if let Ok(c) = std::fs::canonicalize(p) {
        return Some(c);
    }
    let name = p.file_name()?;
    let parent = match p.parent() {
        Some(q) if !q.as_os_str().is_empty() => q,
        _ => Path::new("."),
    };
    Some(std::fs::canonicalize(parent).ok()?.join(name))
}

fn writable(folder: &Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let Ok(c) = std::ffi::CString::new(folder.as_os_str().as_bytes()) else {
        return false;
    };
    // SAFETY: `c` is a valid NUL-terminated path; access(2) only reads it.
    unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) == 0 }
}

/// Temporary files not yet committed or removed, for [`remove_temporaries`].
static TEMPORARIES: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn forget_temporary(p: &Path) {
    if let Ok(mut list) = TEMPORARIES.lock() {
        list.retain(|q| q != p);
    }
}

/// Removes every temporary file of this process not yet committed (the second Ctrl-C, before it
/// exits at once). Returns how many were removed.
pub fn remove_temporaries() -> usize {
    let list = match TEMPORARIES.lock() {
        Ok(mut l) => std::mem::take(&mut *l),
        Err(_) => return 0,
    };
    list.iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count()
}

/// An output being written: see the module docs.
#[derive(Debug)]
pub struct OutFile {
    target: PathBuf,
    write: PathBuf,
    temporary: bool,
}

impl OutFile {
    /// Checks `path` against `inputs` ([`check`]) and picks where to write.
    pub fn begin(path: &Path, inputs: &[&Path]) -> Result<OutFile, OutError> {
        check(path, inputs)?;
        let temporary = !is_direct(path);
        if temporary {
            for left in leftovers(path) {
                tracing::warn!(
                    "{} is the unfinished output of an earlier run that was killed (a recording plays \
                     up to where it stopped): rename it to keep it, or delete it",
                    left.display()
                );
            }
        }
        let write = if temporary {
            let w = partial_path(path);
            if let Ok(mut list) = TEMPORARIES.lock() {
                list.push(w.clone());
            }
            w
        } else {
            path.to_path_buf()
        };
        Ok(OutFile {
            target: path.to_path_buf(),
            write,
            temporary,
        })
    }

    /// Where the bytes go now (`-` for stdout).
    pub fn path(&self) -> &Path {
        &self.write
    }

    /// The final name.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Whether the output is written in place (not a regular file: it cannot be renamed or seeked).
    pub fn is_direct(&self) -> bool {
        !self.temporary
    }

    /// Opens the file to write: the temporary file (created), or the FIFO or device in place. Not
    /// for stdout (`-`).
    pub fn create_file(&self) -> std::io::Result<std::fs::File> {
        if self.temporary {
            std::fs::File::create(&self.write)
        } else {
            std::fs::OpenOptions::new().write(true).open(&self.write)
        }
    }

    /// Makes the output final: renames the temporary file over the final name.
    pub fn commit(mut self) -> Result<(), OutError> {
        if !self.temporary {
            return Ok(());
        }
        self.temporary = false;
        forget_temporary(&self.write);
        std::fs::rename(&self.write, &self.target).map_err(|source| {
            let _ = std::fs::remove_file(&self.write);
            OutError::Io {
                path: self.target.display().to_string(),
                source,
            }
        })
    }
}

impl Drop for OutFile {
    fn drop(&mut self) {
        if self.temporary {
            let _ = std::fs::remove_file(&self.write);
            forget_temporary(&self.write);
        }
    }
}

/// Writes `bytes` to `path` safely: checked against `inputs`, through a temporary name for a regular
/// file (synced before the rename), directly otherwise.
pub fn write_bytes(path: &Path, bytes: &[u8], inputs: &[&Path]) -> Result<(), OutError> {
    let out = OutFile::begin(path, inputs)?;
    let io = |source| OutError::Io {
        path: path.display().to_string(),
        source,
    };
    if out.path() == Path::new("-") {
        let mut stdout = std::io::stdout();
        stdout
            .write_all(bytes)
            .and_then(|_| stdout.flush())
            .map_err(io)?;
    } else {
        let mut f = out.create_file().map_err(io)?;
        f.write_all(bytes).map_err(io)?;
        if !out.is_direct() {
            f.sync_all().map_err(io)?;
        }
    }
    out.commit()
}

/// Saves an image safely ([`write_bytes`]), its format chosen by the extension of `path`.
pub fn save_image(path: &Path, img: &image::RgbImage, inputs: &[&Path]) -> Result<(), OutError> {
    let err = |message: String| OutError::Image {
        path: path.display().to_string(),
        message,
    };
    let format = image::ImageFormat::from_path(path)
        .map_err(|_| err("the image format is chosen by the extension: use .png or .jpg".into()))?;
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, format)
        .map_err(|e| err(e.to_string()))?;
    write_bytes(path, bytes.get_ref(), inputs)
}

#[cfg(test)]
#[path = "outfile_tests.rs"]
mod tests;
