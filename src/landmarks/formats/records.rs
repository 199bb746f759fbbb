//! The CSV reading that `fat`'s CSV inputs share (OpenFace landmark files, the live feed's CSV lines,
//! training-set manifests, batch target maps): the `csv` crate's RFC 4180 splitting and quoting,
//! plus the few rules these files have always had on top of it, in one place so that they agree.
//!
//! - Records come with the 1-based line they start on, for error messages.
//! - Fields are trimmed (`frame, face_id` as OpenFace writes it); blank lines are skipped; with
//!   `comments`, so are lines whose first field starts with `#`.
//! - Quoting is RFC 4180's: a field that starts with `"` is quoted, `""` inside it is a quote. A field
//!   quoted after spaces (`a, "b"`), which RFC 4180 reads as text with quote marks, is unquoted too,
//!   as these files accepted it before; but then it cannot hold a comma, since the comma splits it
//!   first, and that case is an error saying where to put the quote.
//! - A field cannot span lines: a line break inside quotes is a quote that is not closed.

use std::borrow::Cow;

/// What is wrong with a record's quoting (the caller words it, naming its file and the line).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Problem {
    /// A quote that is not closed on its line.
    Unclosed,
    /// A quote after spaces that does not close within the field (`a, "b, c"`), with that field.
    AfterSpace(String),
    /// The `csv` reader failed (it cannot on text in memory; kept so nothing panics).
    Reader(String),
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Problem::Unclosed => write!(f, "a quote is not closed on this line"),
            Problem::AfterSpace(field) => write!(
                f,
                "the quoted field {} starts after a space and holds a comma: put the quote right \
                 after the comma (a,\"b, c\")",
                short(field)
            ),
            Problem::Reader(m) => write!(f, "CSV: {m}"),
        }
    }
}

fn short(s: &str) -> String {
    const MAX: usize = 40;
    if s.chars().count() > MAX {
        format!("'{}…'", s.chars().take(MAX).collect::<String>())
    } else {
        format!("'{s}'")
    }
}

/// Calls `row(line, fields)` for each record of `text` in order (see the module docs); a quoting
/// problem is turned into the caller's error by `problem(line, what)`. Stops at the first error.
pub(crate) fn each_record<E>(
    text: &str,
    comments: bool,
    problem: impl Fn(usize, Problem) -> E,
    mut row: impl FnMut(usize, &[&str]) -> Result<(), E>,
) -> Result<(), E> {
    // A last line without its line break still ends in one, so that a quote left open at the end
    // of the file shows as a line break inside a field, as anywhere else.
    let text: Cow<str> = if text.is_empty() || text.ends_with('\n') {
        Cow::Borrowed(text)
    } else {
        Cow::Owned(format!("{text}\n"))
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        // A comment line at its first byte is skipped whole, quotes and all.
        .comment(comments.then_some(b'#'))
        .from_reader(text.as_bytes());
    let mut record = csv::StringRecord::new();
    // The csv crate's line numbers leave out the blank lines it skips: lines are counted here, from
    // the byte where each record starts.
    let (mut counted_to, mut line) = (0usize, 1usize);
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => return Ok(()),
            Ok(true) => {}
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line() as usize);
                return Err(problem(line, Problem::Reader(e.to_string())));
            }
        }
        let start = record.position().map_or(counted_to, |p| p.byte() as usize);
        let mut start = start.clamp(counted_to, text.len());
        // The position is where the reader began, before the empty lines (and comment lines) that
        // it skipped on the way to the record.
        let bytes = text.as_bytes();
        loop {
            match bytes.get(start) {
                Some(b'\n' | b'\r') => start += 1,
                Some(b'#') if comments => {
                    start = bytes[start..]
                        .iter()
                        .position(|&b| b == b'\n')
                        .map_or(bytes.len(), |n| start + n + 1)
                }
                _ => break,
            }
        }
        line += bytes[counted_to..start]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        counted_to = start;
        let mut owned: Vec<Cow<str>> = Vec::with_capacity(record.len());
        for (i, f) in record.iter().enumerate() {
            if f.contains(['\n', '\r']) {
                return Err(problem(line, Problem::Unclosed));
            }
            let t = f.trim();
            owned.push(if t.starts_with('"') && t.len() < f.len() {
                // Quoted after spaces: RFC 4180 kept the quotes as text.
                match t.strip_prefix('"').and_then(|t| t.strip_suffix('"')) {
                    Some(inner) => Cow::Owned(inner.replace("\"\"", "\"")),
                    // Closed in a later field: the comma between split it.
                    None if record.iter().skip(i + 1).any(|g| g.trim().ends_with('"')) => {
                        return Err(problem(line, Problem::AfterSpace(t.to_string())))
                    }
                    None => return Err(problem(line, Problem::Unclosed)),
                }
            } else {
                Cow::Borrowed(t)
            });
        }
        if owned.len() == 1 && owned[0].is_empty() {
            continue;
        }
        if comments && owned[0].starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = owned.iter().map(|f| f.as_ref()).collect();
        row(line, &fields)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(text: &str, comments: bool) -> Result<Vec<(usize, Vec<String>)>, String> {
        let mut out = Vec::new();
        each_record(
            text,
            comments,
            |line, p| format!("line {line}: {p}"),
            |line, f| {
                out.push((line, f.iter().map(|s| s.to_string()).collect()));
                Ok(())
            },
        )?;
        Ok(out)
    }

    #[test]
    fn records_are_trimmed_numbered_and_quoted_as_rfc_4180() {
        let got = all(
            "a, b ,c\r\n\n   \n# note, x\n\"x, y\",\"q\"\"q\", \"s\"\"2\"\nlast",
            true,
        )
        .unwrap();
        let want: Vec<(usize, Vec<String>)> = vec![
            (1, vec!["a".into(), "b".into(), "c".into()]),
            (5, vec!["x, y".into(), "q\"q".into(), "s\"2".into()]),
            (6, vec!["last".into()]),
        ];
        assert_eq!(got, want);
        // A quote in a comment opens nothing; without comments a '#' line is a record.
        assert_eq!(
            all("# a,\"b\nc\n", true).unwrap(),
            vec![(2, vec!["c".to_string()])]
        );
        assert_eq!(all("# a\n", false).unwrap()[0].1, vec!["# a".to_string()]);
    }

    #[test]
    fn quotes_left_open_name_their_line() {
        for text in [
            "a,b\n\"c,d\n",
            "a,b\n\"c,d",
            "a,b\nc,\"d\ne,f\n",
            "a,b\nc, \"d, e\n",
        ] {
            assert_eq!(
                all(text, false).unwrap_err(),
                "line 2: a quote is not closed on this line",
                "{text:?}"
            );
        }
        let e = all("a,b\nc, \"d, e\"\n", false).unwrap_err();
        assert!(
            e.starts_with("line 2: the quoted field '\"d' starts after a space"),
            "{e}"
        );
    }
}
