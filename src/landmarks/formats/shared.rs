//! Helpers every landmark reader and writer uses: reading and decoding a file, numbered lines, the
//! error values, numbers as trackers write them, and quoting user text in messages.

use std::path::Path;

use super::super::LandmarkError;
use crate::Point;

/// Longest piece of user text quoted in an error message (garbage files can have huge "fields").
pub(super) const MAX_QUOTED: usize = 40;

/// Writes a finished file safely (a temporary name and a rename; FIFOs and devices directly).
pub(super) fn write_out(path: &Path, bytes: &[u8]) -> Result<(), LandmarkError> {
    crate::outfile::write_bytes(path, bytes, &[]).map_err(|e| match e {
        crate::outfile::OutError::Io { source, .. } => io_err(path, source),
        other => io_err(path, std::io::Error::other(other.to_string())),
    })
}

pub(super) fn io_err(path: &Path, source: std::io::Error) -> LandmarkError {
    LandmarkError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(super) fn parse_err(path: &Path, line: usize, message: String) -> LandmarkError {
    LandmarkError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    }
}

pub(super) fn read_bytes(path: &Path) -> Result<Vec<u8>, LandmarkError> {
    std::fs::read(path).map_err(|e| io_err(path, e))
}

/// A file's bytes as UTF-8 text without a byte-order mark. Binary garbage is an error, not a panic.
pub(super) fn decode_text(path: &Path, bytes: &[u8]) -> Result<String, LandmarkError> {
    let mut text = String::from_utf8(bytes.to_vec()).map_err(|e| LandmarkError::Format {
        path: path.to_path_buf(),
        message: format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ),
    })?;
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}

/// Lines with their 1-based numbers; `\r\n` endings are accepted.
pub(super) fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.split('\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
}

/// `'text'`, shortened: for error messages.
pub(super) fn quoted(s: &str) -> String {
    if s.chars().count() > MAX_QUOTED {
        let head: String = s.chars().take(MAX_QUOTED).collect();
        format!("'{head}…'")
    } else {
        format!("'{s}'")
    }
}

/// A number as trackers write it. Rust's parser already takes `nan`, `NaN`, `-nan`, `inf`; MSVC's
/// C runtime also writes `-nan(ind)` and `1.#QNAN`, which mean NaN too.
pub(super) fn parse_f64(s: &str) -> Option<f64> {
    if let Ok(v) = s.parse::<f64>() {
        return Some(v);
    }
    let lower = s.to_ascii_lowercase();
    let unsigned = lower.trim_start_matches(['-', '+']);
    if (unsigned.starts_with("nan(") && unsigned.ends_with(')'))
        || unsigned.ends_with("#qnan")
        || unsigned.ends_with("#ind")
    {
        return Some(f64::NAN);
    }
    None
}

pub(super) fn push_num(out: &mut String, v: f64, decimals: usize) {
    if v.is_nan() {
        out.push_str("nan");
    } else if v.is_infinite() {
        out.push_str(if v > 0.0 { "inf" } else { "-inf" });
    } else {
        out.push_str(&format!("{v:.decimals$}"));
    }
}

pub(super) fn all_finite(points: &[Point]) -> bool {
    points.iter().all(|p| p[0].is_finite() && p[1].is_finite())
}
