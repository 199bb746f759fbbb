//! The framing shared by fat's binary files (the target file `.fatt`, the model file `.fatm`): an
//! 8-byte magic number, a format version, the payload's length and its CRC-32, so that a foreign,
//! newer, truncated or corrupt file is recognized before anything is parsed; and the atomic write
//! (a temporary name in the same folder, then a rename) that both use.
//!
//! ```text
//! 0   8  magic
//! 8   4  format version (u32 LE)
//! 12  8  payload length in bytes (u64 LE)
//! 20  4  CRC-32 of the payload (u32 LE)
//! 24  …  payload
//! ```

use std::path::Path;

/// Why a file's framing was rejected. The file formats turn these into their own errors, which name
/// the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FramingError {
    BadMagic,
    Version { found: u32, expected: u32 },
    Truncated { found: u64, expected: u64 },
    Trailing { extra: u64 },
    Checksum,
}

/// Frames a payload.
pub fn wrap(magic: &[u8; 8], version: u32, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(24 + payload.len());
    out.extend_from_slice(magic);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// Checks a file's framing and returns its payload.
pub fn unwrap<'a>(
    bytes: &'a [u8],
    magic: &[u8; 8],
    version: u32,
) -> Result<&'a [u8], FramingError> {
    if bytes.len() < 8 || &bytes[..8] != magic {
        return Err(FramingError::BadMagic);
    }
    if bytes.len() < 24 {
        return Err(FramingError::Truncated {
            found: bytes.len() as u64,
            expected: 24,
        });
    }
    let u32_at =
        |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    let found = u32_at(8);
    if found != version {
        return Err(FramingError::Version {
            found,
            expected: version,
        });
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[12..20]);
    let expected = 24u64.saturating_add(u64::from_le_bytes(len));
    let have = bytes.len() as u64;
    if have < expected {
        return Err(FramingError::Truncated {
            found: have,
            expected,
        });
    }
    if have > expected {
        return Err(FramingError::Trailing {
            extra: have - expected,
        });
    }
    let payload = &bytes[24..];
    if crc32fast::hash(payload) != u32_at(20) {
        return Err(FramingError::Checksum);
    }
    Ok(payload)
}

/// Reads an unwrapped payload front to back: the JSON header (its length as a little-endian u32,
/// then the JSON) that target and model files start with, then the blobs after it. Errors are
/// messages for the file's own error type.
pub struct Reader<'a> {
    rest: &'a [u8],
}

impl<'a> Reader<'a> {
    pub fn new(payload: &'a [u8]) -> Reader<'a> {
        Reader { rest: payload }
    }

    /// The next `n` bytes, `None` when fewer are left.
    pub fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        if self.rest.len() < n {
            return None;
        }
        let (head, tail) = self.rest.split_at(n);
        self.rest = tail;
        Some(head)
    }

    /// The JSON header.
    pub fn header<T: serde::de::DeserializeOwned>(&mut self) -> Result<T, String> {
        let json = self
            .take(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
            .and_then(|n| self.take(n))
            .ok_or_else(|| "header cut short".to_string())?;
        serde_json::from_slice(json).map_err(|e| format!("header: {}", json_error(&e)))
    }

    /// `n` little-endian f32 values, `None` when fewer are left (or `n` overflows).
    pub fn f32s(&mut self, n: usize) -> Option<impl Iterator<Item = f32> + 'a> {
        let raw = self.take(n.checked_mul(4)?)?;
        Some(
            raw.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
        )
    }

    /// Bytes not read yet.
    pub fn left(&self) -> usize {
        self.rest.len()
    }
}

/// A JSON error as a message of bounded length: serde_json quotes an offending string whole, which in
/// a corrupt header (or a garbage feed line) can be thousands of characters. The position it names
/// is kept.
pub fn json_error(e: &serde_json::Error) -> String {
    const MAX: usize = 160;
    let full = e.to_string();
    if full.chars().count() <= MAX {
        return full;
    }
    let head: String = full.chars().take(MAX).collect();
    if e.line() > 0 {
        format!("{head}… at line {} column {}", e.line(), e.column())
    } else {
        format!("{head}…")
    }
}

/// Writes `bytes` to `path` safely (see [`crate::outfile`]): a regular file through a temporary name
/// in the same folder and a rename, so that a failed write never leaves a file that looks complete.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    crate::outfile::write_bytes(path, bytes, &[]).map_err(|e| match e {
        crate::outfile::OutError::Io { source, .. } => source,
        other => std::io::Error::other(other.to_string()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const M: &[u8; 8] = b"TEST\r\n\x1a\n";

    #[test]
    fn round_trip_and_every_rejection() {
        let framed = wrap(M, 3, b"hello payload");
        assert_eq!(unwrap(&framed, M, 3), Ok(&b"hello payload"[..]));
        assert_eq!(
            unwrap(&framed, b"OTHER\r\n\n", 3),
            Err(FramingError::BadMagic)
        );
        assert_eq!(
            unwrap(&framed, M, 4),
            Err(FramingError::Version {
                found: 3,
                expected: 4
            })
        );
        for cut in [0, 7, 8, 23, 24, framed.len() - 1] {
            assert!(unwrap(&framed[..cut], M, 3).is_err(), "cut {cut}");
        }
        let mut longer = framed.clone();
        longer.push(0);
        assert_eq!(
            unwrap(&longer, M, 3),
            Err(FramingError::Trailing { extra: 1 })
        );
        let mut flipped = framed.clone();
        flipped[30] ^= 4;
        assert_eq!(unwrap(&flipped, M, 3), Err(FramingError::Checksum));
    }

    #[test]
    fn json_errors_are_short_and_keep_the_position() {
        let long = format!("{{\"n\": \"{}\"}}", "x".repeat(5000));
        let e = serde_json::from_str::<std::collections::HashMap<String, u32>>(&long).unwrap_err();
        let m = json_error(&e);
        assert!(m.chars().count() < 220, "{m}");
        assert!(
            m.starts_with("invalid type: string") && m.ends_with("at line 1 column 5008"),
            "{m}"
        );
        let e = serde_json::from_str::<u32>("[").unwrap_err();
        assert_eq!(json_error(&e), e.to_string());
    }

    #[test]
    fn atomic_write_leaves_nothing_on_failure() {
        let dir = tempfile::tempdir().unwrap();
        let ok = dir.path().join("a.bin");
        write_atomic(&ok, b"x").unwrap();
        assert_eq!(std::fs::read(&ok).unwrap(), b"x");
        let bad = dir.path().join("missing/b.bin");
        assert!(write_atomic(&bad, b"x").is_err());
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left.len(), 1, "{left:?}");
    }
}
