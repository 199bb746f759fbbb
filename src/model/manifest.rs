//! The training-set manifest: a CSV listing each image of a dataset with its subject, expression and
//! landmark file, for sets that are not laid out as CK+ (see [`crate::model::data::load`]).
//!
//! Columns are found by name (case-insensitive): `subject, expression, image, landmarks` are needed,
//! `sequence` and `frame` are optional, others are ignored. Fields are separated by commas and may be
//! double-quoted (`""` inside quotes is a quote). This module only parses; whether the files exist is
//! the dataset reader's business.

use std::path::{Path, PathBuf};

use super::data::DataError;

/// One image of a manifest, as written (paths relative to the manifest's folder).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ManifestRow {
    /// 1-based line of the file.
    pub line: usize,
    pub subject: String,
    pub expression: String,
    /// `sequence`, if given and not empty.
    pub sequence: Option<String>,
    /// `frame`, if given and not empty: the image's position within its sequence.
    pub frame: Option<i64>,
    pub image: PathBuf,
    pub landmarks: PathBuf,
}

/// Reads a manifest file.
pub fn read(path: &Path) -> Result<Vec<ManifestRow>, DataError> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(path, &bytes)
}

/// Parses a manifest's bytes; `path` only names the file in errors. Every error names the line and
/// what was expected.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Vec<ManifestRow>, DataError> {
    let err = |line: usize, message: String| DataError::Manifest {
        path: path.to_path_buf(),
        line,
        message,
    };
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let at = e.valid_up_to();
        let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
        err(
            line,
            format!("not UTF-8 text (invalid byte at offset {at})"),
        )
    })?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((hline, header)) = lines.next() else {
        return Err(err(1, "empty manifest (expected a header line)".into()));
    };
    let header: Vec<String> = split_csv(header.trim_start_matches('\u{feff}'))
        .map_err(|m| err(hline, m))?
        .into_iter()
        .map(|h| h.to_ascii_lowercase())
        .collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let need = |name: &str| {
        col(name).ok_or_else(|| {
            err(
                hline,
                format!(
                    "no column '{name}' (expected subject, expression, image, landmarks; found {})",
                    shortened(&header.join(", "))
                ),
            )
        })
    };
    let (c_subj, c_expr, c_img, c_lm) = (
        need("subject")?,
        need("expression")?,
        need("image")?,
        need("landmarks")?,
    );
    let (c_seq, c_frame) = (col("sequence"), col("frame"));
    let mut out = Vec::new();
    for (line, text) in lines {
        let f = split_csv(text).map_err(|m| err(line, m))?;
        if f.len() != header.len() {
            return Err(err(
                line,
                format!(
                    "{} fields, expected {} as in the header",
                    f.len(),
                    header.len()
                ),
            ));
        }
        for (c, name) in [
            (c_subj, "subject"),
            (c_expr, "expression"),
            (c_img, "image"),
            (c_lm, "landmarks"),
        ] {
            if f[c].is_empty() {
                return Err(err(line, format!("empty '{name}'")));
            }
        }
        let frame = match c_frame {
            Some(c) if !f[c].is_empty() => Some(f[c].parse::<i64>().map_err(|_| {
                err(
                    line,
                    format!("frame '{}' is not an integer", shortened(&f[c])),
                )
            })?),
            _ => None,
        };
        out.push(ManifestRow {
            line,
            subject: f[c_subj].clone(),
            expression: f[c_expr].clone(),
            sequence: c_seq.map(|c| f[c].clone()).filter(|s| !s.is_empty()),
            frame,
            image: PathBuf::from(&f[c_img]),
            landmarks: PathBuf::from(&f[c_lm]),
        });
    }
    Ok(out)
}

/// Splits one CSV line (commas, optional double quotes with `""` escapes); fields are trimmed.
fn split_csv(line: &str) -> Result<Vec<String>, String> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', true) => quoted = false,
            ('"', false) if cur.trim().is_empty() => {
                cur.clear();
                quoted = true;
            }
            (',', false) => fields.push(std::mem::take(&mut cur).trim().to_string()),
            (c, _) => cur.push(c),
        }
    }
    if quoted {
        return Err("unterminated quote".into());
    }
    fields.push(cur.trim().to_string());
    Ok(fields)
}

/// User text quoted in a message, cut to a readable length (garbage files have huge "fields").
fn shortened(s: &str) -> String {
    const MAX: usize = 60;
    if s.chars().count() > MAX {
        format!("{}…", s.chars().take(MAX).collect::<String>())
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_str(text: &str) -> Result<Vec<ManifestRow>, String> {
        parse(Path::new("m.csv"), text.as_bytes()).map_err(|e| e.to_string())
    }

    #[test]
    fn columns_by_name_quotes_and_optional_fields() {
        let rows = parse_str(
            "\u{feff}Image, Subject, extra, Expression, landmarks, frame, sequence\r\n\
             \"a, b.png\", s1, x, neutral, a.pts, , \n\
             c.png, \"s\"\"2\", x, happy, c.pts, 7, seq\n",
        )
        .unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].image, PathBuf::from("a, b.png"));
        assert_eq!((rows[0].frame, rows[0].sequence.as_deref()), (None, None));
        assert_eq!(rows[1].subject, "s\"2");
        assert_eq!((rows[1].line, rows[1].frame), (3, Some(7)));
        assert_eq!(rows[1].sequence.as_deref(), Some("seq"));
    }

    #[test]
    fn every_error_names_the_line_and_the_expectation() {
        let h = "subject, expression, image, landmarks, frame\n";
        for (text, want) in [
            ("", "m.csv line 1: empty manifest"),
            ("subject, image\n", "line 1: no column 'expression'"),
            (&format!("{h}a, b, c\n"), "line 2: 3 fields, expected 5"),
            (&format!("{h}a, , c, d, 1\n"), "line 2: empty 'expression'"),
            (
                &format!("{h}a, b, c, d, x1\n"),
                "line 2: frame 'x1' is not an integer",
            ),
            (
                &format!("{h}\n\na, \"b, c, d, 1\n"),
                "line 4: unterminated quote",
            ),
        ] {
            let m = parse_str(text).unwrap_err();
            assert!(m.contains(want), "{text:?}: {m}");
        }
        let mut bytes = format!("{h}a, b, c, d, 1\n").into_bytes();
        bytes.extend_from_slice(b"s, \xff, c, d, 2\n");
        let m = parse(Path::new("m.csv"), &bytes).unwrap_err().to_string();
        assert!(m.contains("m.csv line 3: not UTF-8 text"), "{m}");
    }
}
