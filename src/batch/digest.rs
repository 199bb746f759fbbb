//! SHA-256 for a batch: of the files an output is made from (targets always, inputs and landmark
//! files with `--verify-inputs`) and of the settings, so that "done" means made from these files
//! with these settings, not only from files of the same size and modification time.
//!
//! A file is read once a process: its digest is kept by its path, size and modification time (a
//! batch asks for the same target for every item, and for an input before and after its run). A
//! file changed in place with both kept is seen by the next process, which is what a re-run is.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{LazyLock, Mutex};

use sha2::{Digest, Sha256};

/// A file as read: its path, size and modification time (ns).
type Key = (PathBuf, u64, i64);

/// The digests read by this process.
static READ: LazyLock<Mutex<HashMap<Key, String>>> = LazyLock::new(|| Mutex::new(HashMap::new()));

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The SHA-256 (hex) of the regular file at `path`, whose size and modification time are `size`
/// and `mtime_ns`; `None` when it cannot be read.
pub fn file(path: &Path, size: u64, mtime_ns: i64) -> Option<String> {
    let key = (path.to_path_buf(), size, mtime_ns);
    let read = READ.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(d) = read.get(&key) {
        return Some(d.clone());
    }
    drop(read);
    let digest = match hash_file(path) {
        Ok(d) => d,
        Err(e) => {
            tracing::debug!("hashing {}: {e}", path.display());
            return None;
        }
    };
    let mut read = READ.lock().unwrap_or_else(|e| e.into_inner());
    read.insert(key, digest.clone());
    Some(digest)
}

fn hash_file(path: &Path) -> std::io::Result<String> {
    let mut f = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hex(&hasher.finalize()))
}

/// A hash of named fields, each length-prefixed so that no two lists of fields hash alike
/// (`["ab", "c"]` and `["a", "bc"]` differ).
pub struct Fields(Sha256);

impl Fields {
    /// Starts a hash; `domain` names what is hashed (and its format's version).
    pub fn new(domain: &str) -> Fields {
        let mut f = Fields(Sha256::new());
        f.add("domain", domain);
        f
    }

    pub fn add(&mut self, name: &str, value: &str) -> &mut Fields {
        for part in [name, value] {
            self.0.update((part.len() as u64).to_le_bytes());
            self.0.update(part.as_bytes());
        }
        self
    }

    /// The hash, in hex.
    pub fn finish(self) -> String {
        hex(&self.0.finalize())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_hashes_to_its_sha256_and_fields_keep_their_bounds() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("f");
        std::fs::write(&p, b"abc").unwrap();
        assert_eq!(
            file(&p, 3, 1).as_deref(),
            Some("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
        );
        assert!(file(&d.path().join("missing"), 0, 0).is_none());
        let h = |parts: &[&str]| {
            let mut f = Fields::new("t");
            for p in parts {
                f.add("x", p);
            }
            f.finish()
        };
        assert_ne!(h(&["ab", "c"]), h(&["a", "bc"]));
        assert_eq!(h(&["ab", "c"]), h(&["ab", "c"]));
    }
}
