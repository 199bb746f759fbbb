//! The training-set manifest: a CSV listing each image of a dataset with its subject, expression and
//! landmark file, for sets that are not laid out as CK+ (see [`crate::model::data::load`]).
//!
//! Columns are found by name (case-insensitive): `subject, expression, image, landmarks` are needed,
//! `sequence` and `frame` are optional, others are ignored. Fields are separated by commas, trimmed,
//! and may be double-quoted (`""` inside quotes is a quote); blank lines are skipped. The `csv` crate
//! splits them (through [`crate::landmarks::formats::records`], shared with the other CSV inputs), so
//! RFC 4180 quoting is the rule: a quoted field that holds a comma starts right after the comma
//! (`a,"b, c"`; one quoted after a space, `a, "b"`, is unquoted too but cannot hold a comma), and a
//! field cannot span lines. This module only parses; whether the files exist is the dataset reader's
//! business.

use std::path::{Path, PathBuf};

use super::data::DataError;
use crate::landmarks::formats::records::{self, Problem};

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
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // The header's column names (lower case) and where the needed ones are, once read.
    let mut header: Option<(Vec<String>, Columns)> = None;
    let mut out = Vec::new();
    records::each_record(
        text,
        false,
        |line, problem| match problem {
            Problem::Unclosed => err(line, "unterminated quote".into()),
            other => err(line, other.to_string()),
        },
        |line, f| {
            let Some((names, c)) = &header else {
                let names: Vec<String> = f.iter().map(|h| h.to_ascii_lowercase()).collect();
                let columns = Columns::find(&names).map_err(|m| err(line, m))?;
                header = Some((names, columns));
                return Ok(());
            };
            if f.len() != names.len() {
                return Err(err(
                    line,
                    format!(
                        "{} fields, expected {} as in the header",
                        f.len(),
                        names.len()
                    ),
                ));
            }
            out.push(c.row(line, f).map_err(|m| err(line, m))?);
            Ok(())
        },
    )?;
    if header.is_none() {
        return Err(err(1, "empty manifest (expected a header line)".into()));
    }
    Ok(out)
}

/// Where a manifest's columns are.
struct Columns {
    subject: usize,
    expression: usize,
    image: usize,
    landmarks: usize,
    sequence: Option<usize>,
    frame: Option<usize>,
}

impl Columns {
    /// From the header's names (lower case).
    fn find(header: &[String]) -> Result<Columns, String> {
        let col = |name: &str| header.iter().position(|h| h == name);
        let need = |name: &str| {
            col(name).ok_or_else(|| {
                format!(
                    "no column '{name}' (expected subject, expression, image, landmarks; found {})",
                    shortened(&header.join(", "))
                )
            })
        };
        Ok(Columns {
            subject: need("subject")?,
            expression: need("expression")?,
            image: need("image")?,
            landmarks: need("landmarks")?,
            sequence: col("sequence"),
            frame: col("frame"),
        })
    }

    /// One row's fields (as many as the header's).
    fn row(&self, line: usize, f: &[&str]) -> Result<ManifestRow, String> {
        for (c, name) in [
            (self.subject, "subject"),
            (self.expression, "expression"),
            (self.image, "image"),
            (self.landmarks, "landmarks"),
        ] {
            if f[c].is_empty() {
                return Err(format!("empty '{name}'"));
            }
        }
        let frame = match self.frame {
            Some(c) if !f[c].is_empty() => Some(
                f[c].parse::<i64>()
                    .map_err(|_| format!("frame '{}' is not an integer", shortened(f[c])))?,
            ),
            _ => None,
        };
        Ok(ManifestRow {
            line,
            subject: f[self.subject].to_string(),
            expression: f[self.expression].to_string(),
            sequence: self
                .sequence
                .map(|c| f[c].to_string())
                .filter(|s| !s.is_empty()),
            frame,
            image: PathBuf::from(f[self.image]),
            landmarks: PathBuf::from(f[self.landmarks]),
        })
    }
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

    /// RFC 4180 quoting (the `csv` crate): a quoted path may hold commas and quotes; a quoted field
    /// after a space that holds a comma is refused naming its line and where the quote goes.
    #[test]
    fn quoted_paths_with_commas_and_malformed_rows_name_their_line() {
        let rows = parse_str(
            "subject,expression,image,landmarks\n\
             s1,neutral,\"set, 2/a \"\"b\"\".png\",\"set, 2/a.pts\"\n",
        )
        .unwrap();
        assert_eq!(rows[0].image, PathBuf::from("set, 2/a \"b\".png"));
        assert_eq!(rows[0].landmarks, PathBuf::from("set, 2/a.pts"));
        let m = parse_str(
            "subject,expression,image,landmarks\ns1,n,a.png,a.pts\ns2, n, \"x, y.png\", b.pts\n",
        )
        .unwrap_err();
        assert!(
            m.contains("m.csv line 3: the quoted field '\"x' starts after a space"),
            "{m}"
        );
        let m = parse_str("subject,expression,image,landmarks\ns1,n,a.png,a.pts\n\ns2,n,b.png\n")
            .unwrap_err();
        assert!(m.contains("m.csv line 4: 3 fields, expected 4"), "{m}");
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
