//! `--target-map map.csv`: which target file each video of a batch gets, so that a participant
//! recorded in many sessions gets the same replacement face in all of them.
//!
//! A CSV file with a header line naming its columns: `target` and `input` (or `participant`; other
//! columns, e.g. notes, are ignored). Blank lines and lines starting with `#` are skipped; fields are
//! trimmed and may be quoted (`"a, b"`). The `csv` crate splits them (through
//! [`crate::landmarks::formats::records`], shared with the other CSV inputs), so RFC 4180 quoting is
//! the rule: a field is quoted when it starts with `"` (`""` inside is a quote), a quoted field that
//! holds a comma starts right after the comma (`P01,"a, b.fatt"`), and a quote inside a field
//! (`a"b`) is text (before, any quote opened or closed quoting). Each row's `input` is either
//! - a **glob** (it has `*`, `?`, `[` or `/`) matched against the video's path relative to the input
//!   folder, `*` within a folder and `**` across folders (`P012/**`, `site-a/*/P012_*.mp4`); a glob
//!   without `/` is matched against the file name alone (`*P012*`), or
//! - a **participant id** (anything else, e.g. `P012`), which matches a video when a folder of its
//!   relative path is named so (`P012/session3.mp4`), or its file name is the id or starts with the
//!   id followed by `_`, `-`, `.` or a space (`P012_session3.mp4`; `P01` does not match `P012_…`).
//!
//! `target` is a `.fatt` file, relative to the map's folder unless absolute, or a built-in target
//! (`builtin:NAME`). A video that matches
//! rows naming different targets is an error (naming the lines): one person, one face. Videos that
//! match no row get `--target` (or, without it, every face obscured).

use std::path::{Path, PathBuf};

use super::BatchError;
use crate::landmarks::formats::records::{self, Problem};

#[derive(Debug)]
enum Key {
    Glob {
        pattern: glob::Pattern,
        name_only: bool,
    },
    Participant(String),
}

#[derive(Debug)]
struct Row {
    line: usize,
    input: String,
    key: Key,
    target: PathBuf,
}

/// A parsed target map.
#[derive(Debug)]
pub struct TargetMap {
    path: PathBuf,
    rows: Vec<Row>,
}

fn parse_err(path: &Path, message: String) -> BatchError {
    BatchError::Parse {
        path: path.display().to_string(),
        message,
    }
}

fn key(input: &str) -> Result<Key, String> {
    if input.contains(['*', '?', '[', '/']) {
        let pattern = glob::Pattern::new(input).map_err(|e| format!("the glob {input:?}: {e}"))?;
        Ok(Key::Glob {
            pattern,
            name_only: !input.contains('/'),
        })
    } else {
        Ok(Key::Participant(input.to_string()))
    }
}

impl TargetMap {
    /// Reads and checks the map; every target it names must exist (all missing ones are named).
    pub fn load(path: &Path) -> Result<TargetMap, BatchError> {
        let text = std::fs::read_to_string(path).map_err(BatchError::io(path))?;
        let base = path.parent().unwrap_or(Path::new("."));
        // The header's names, the input and target columns, once read.
        let mut header: Option<(usize, usize, usize)> = None;
        let mut rows = Vec::new();
        records::each_record(
            &text,
            true,
            |line, problem| {
                let m = match problem {
                    Problem::Unclosed => "a quote is not closed".to_string(),
                    other => other.to_string(),
                };
                parse_err(path, format!("line {line}: {m}"))
            },
            |line, f| {
                let at = |m: String| parse_err(path, format!("line {line}: {m}"));
                let Some((n, ci, ct)) = header else {
                    let col = |names: &[&str]| f.iter().position(|h| names.contains(h));
                    let (Some(ci), Some(ct)) = (col(&["input", "participant"]), col(&["target"]))
                    else {
                        return Err(at(format!(
                            "the header must name the columns `input` (or `participant`) and \
                             `target`, e.g. `input,target`; found {f:?}"
                        )));
                    };
                    header = Some((f.len(), ci, ct));
                    return Ok(());
                };
                if f.len() != n {
                    return Err(at(format!("{} fields, the header has {n}", f.len())));
                }
                let (input, target) = (f[ci], f[ct]);
                if input.is_empty() || target.is_empty() {
                    return Err(at("an empty input or target".into()));
                }
                rows.push(Row {
                    line,
                    input: input.to_string(),
                    key: key(input).map_err(at)?,
                    // A built-in target (`builtin:NAME`) is a name, not a file.
                    target: if target.starts_with(crate::builtin::BUILTIN_PREFIX) {
                        PathBuf::from(target)
                    } else {
                        base.join(target)
                    },
                });
                Ok(())
            },
        )?;
        if header.is_none() {
            return Err(parse_err(
                path,
                "empty: expected a header line `input,target`".into(),
            ));
        }
        if rows.is_empty() {
            return Err(parse_err(path, "no rows after the header".into()));
        }
        let missing: Vec<String> = rows
            .iter()
            .filter(|r| {
                !r.target.is_file()
                    && !r
                        .target
                        .to_string_lossy()
                        .starts_with(crate::builtin::BUILTIN_PREFIX)
            })
            .map(|r| format!("line {}: {}", r.line, r.target.display()))
            .collect();
        if !missing.is_empty() {
            return Err(parse_err(
                path,
                format!("target files not found: {}", missing.join("; ")),
            ));
        }
        Ok(TargetMap {
            path: path.to_path_buf(),
            rows,
        })
    }

    /// The target of the video at `rel` (relative to its input folder), or `None` when no row
    /// matches.
    pub fn lookup(&self, rel: &Path) -> Result<Option<&Path>, BatchError> {
        let matching: Vec<&Row> = self.rows.iter().filter(|r| r.matches(rel)).collect();
        let Some(first) = matching.first() else {
            return Ok(None);
        };
        if let Some(other) = matching.iter().find(|r| r.target != first.target) {
            return Err(parse_err(
                &self.path,
                format!(
                    "{} matches line {} ({} → {}) and line {} ({} → {}): one video, one target",
                    rel.display(),
                    first.line,
                    first.input,
                    first.target.display(),
                    other.line,
                    other.input,
                    other.target.display()
                ),
            ));
        }
        Ok(Some(&first.target))
    }
}

impl Row {
    fn matches(&self, rel: &Path) -> bool {
        let options = glob::MatchOptions {
            require_literal_separator: true,
            ..glob::MatchOptions::new()
        };
        let name = rel.file_name().map(|n| n.to_string_lossy().into_owned());
        let name = name.unwrap_or_default();
        match &self.key {
            Key::Glob {
                pattern,
                name_only: true,
            } => pattern.matches_with(&name, options),
            Key::Glob { pattern, .. } => pattern.matches_path_with(rel, options),
            Key::Participant(id) => {
                let in_folder = rel
                    .parent()
                    .is_some_and(|p| p.components().any(|c| c.as_os_str() == id.as_str()));
                let prefixed = name
                    .strip_prefix(id.as_str())
                    .is_some_and(|rest| rest.is_empty() || rest.starts_with(['_', '-', '.', ' ']));
                in_folder || prefixed
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(csv: &str) -> (tempfile::TempDir, Result<TargetMap, BatchError>) {
        let d = tempfile::tempdir().unwrap();
        for t in ["a.fatt", "b.fatt"] {
            std::fs::write(d.path().join(t), b"x").unwrap();
        }
        let p = d.path().join("map.csv");
        std::fs::write(&p, csv).unwrap();
        let m = TargetMap::load(&p);
        (d, m)
    }

    fn target(m: &TargetMap, rel: &str) -> Option<String> {
        m.lookup(Path::new(rel))
            .unwrap()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
    }

    #[test]
    fn participants_and_globs_pick_targets() {
        let (_d, m) = map("# who gets whom\ninput,target,note\nP01,a.fatt,\"first, kind\"\nsite/*/x*.mp4,b.fatt,\n*.mkv,b.fatt,\n");
        let m = m.unwrap();
        assert_eq!(target(&m, "P01/s1.mp4").as_deref(), Some("a.fatt"));
        assert_eq!(target(&m, "s2/P01_s2.mp4").as_deref(), Some("a.fatt"));
        assert_eq!(target(&m, "P012_s1.mp4"), None);
        assert_eq!(target(&m, "site/p9/x1.mp4").as_deref(), Some("b.fatt"));
        assert_eq!(target(&m, "site/p9/deep/x1.mp4"), None);
        assert_eq!(target(&m, "deep/down/v.mkv").as_deref(), Some("b.fatt"));
    }

    /// RFC 4180 quoting (the `csv` crate): a quoted target or input may hold commas.
    #[test]
    fn quoted_fields_may_hold_commas() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("a, b.fatt"), b"x").unwrap();
        let p = d.path().join("map.csv");
        std::fs::write(
            &p,
            "input,target\n\"P01\",\"a, b.fatt\"\n  # indented note\n",
        )
        .unwrap();
        let m = TargetMap::load(&p).unwrap();
        assert_eq!(target(&m, "P01/s1.mp4").as_deref(), Some("a, b.fatt"));
        let (_d, m) = map("input,target\nP01,a.fatt\nP02, \"b, c.fatt\"\n");
        let e = m.unwrap_err().to_string();
        assert!(
            e.contains("line 3: the quoted field '\"b' starts after a space"),
            "{e}"
        );
        let (_d, m) = map("\n# notes\ninput,target\nP01,a.fatt,extra\n");
        let e = m.unwrap_err().to_string();
        assert!(e.contains("line 4: 3 fields, the header has 2"), "{e}");
    }

    #[test]
    fn bad_maps_say_which_line() {
        let (_d, m) = map("input,target\nP01,a.fatt\nP02\n");
        let e = m.unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("1 fields"), "{e}");
        let (_d, m) = map("input,target\nP01,a.fatt\nP02,missing.fatt\n");
        let e = m.unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("missing.fatt"), "{e}");
        let (_d, m) = map("video,face\n");
        assert!(m.unwrap_err().to_string().contains("header"));
        let (_d, m) = map("input,target\n\"P01,a.fatt\n");
        assert!(m.unwrap_err().to_string().contains("line 2: a quote"));
        let (_d, m) = map("input,target\nP01,a.fatt\nP01/*,b.fatt\n");
        let e = m.unwrap().lookup(Path::new("P01/x.mp4")).unwrap_err();
        assert!(e.to_string().contains("line 2") && e.to_string().contains("line 3"));
    }
}
