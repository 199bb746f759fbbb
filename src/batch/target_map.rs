//! `--target-map map.csv`: which target file each video of a batch gets, so that a participant
//! recorded in many sessions gets the same replacement face in all of them.
//!
//! A CSV file with a header line naming its columns: `target` and `input` (or `participant`; other
//! columns, e.g. notes, are ignored). Blank lines and lines starting with `#` are skipped; fields may
//! be quoted (`"a, b"`). Each row's `input` is either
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

/// Splits one CSV line into fields (double quotes quote, `""` is a quote inside them).
fn fields(line: &str) -> Result<Vec<String>, String> {
    let mut out = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                out.last_mut().unwrap().push('"');
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(String::new()),
            (c, _) => out.last_mut().unwrap().push(c),
        }
    }
    if quoted {
        return Err("a quote is not closed".into());
    }
    Ok(out.into_iter().map(|f| f.trim().to_string()).collect())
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
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let (hline, header) = lines.next().ok_or_else(|| {
            parse_err(path, "empty: expected a header line `input,target`".into())
        })?;
        let header = fields(header).map_err(|e| parse_err(path, format!("line {hline}: {e}")))?;
        let col = |names: &[&str]| header.iter().position(|h| names.contains(&h.as_str()));
        let (Some(ci), Some(ct)) = (col(&["input", "participant"]), col(&["target"])) else {
            return Err(parse_err(
                path,
                format!(
                    "line {hline}: the header must name the columns `input` (or `participant`) \
                     and `target`, e.g. `input,target`; found {header:?}"
                ),
            ));
        };
        let mut rows = Vec::new();
        for (line, l) in lines {
            let at = |m: String| parse_err(path, format!("line {line}: {m}"));
            let f = fields(l).map_err(at)?;
            if f.len() != header.len() {
                return Err(at(format!(
                    "{} fields, the header has {}",
                    f.len(),
                    header.len()
                )));
            }
            let (input, target) = (&f[ci], &f[ct]);
            if input.is_empty() || target.is_empty() {
                return Err(at("an empty input or target".into()));
            }
            rows.push(Row {
                line,
                input: input.clone(),
                key: key(input).map_err(at)?,
                // A built-in target (`builtin:NAME`) is a name, not a file.
                target: if target.starts_with(crate::pipeline::choose::BUILTIN_PREFIX) {
                    PathBuf::from(target)
                } else {
                    base.join(target)
                },
            });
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
                        .starts_with(crate::pipeline::choose::BUILTIN_PREFIX)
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
