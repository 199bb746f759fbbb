//! Whether an item of a batch is done: its completion record, and the record of its last failure.
//!
//! The completion record (`.fat-batch/done/REL.json`) holds the version of the fat that made it,
//! the input's size and modification time (and, with `--verify-inputs`, its content's SHA-256), the
//! settings ([`Settings`]: every `fat deidentify` flag with its value, each target's path, stamp and
//! content hash, the landmark file's stamp, the stamps of the files the flags name) with their hash,
//! the output's size and modification time as committed, and the run's report. It is written
//! (atomically, through `outfile`) only after `fat deidentify` has committed the output, so a run
//! killed at any point leaves no record. An item is done when its record says so and still agrees
//! with the files and with this fat: a changed input, another fat version, other settings (the hash
//! differs, or the record is older than the hash and has none), a changed landmark file, a missing
//! or replaced output, each makes the item pending again, with that reason (see [`done`]).
//!
//! A failed item keeps `.fat-batch/failed/REL.json` (the error, the exit status, the end of its
//! log) until it succeeds.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::manifest::{Item, Manifest};
use super::{digest, BatchError, Layout, FAT_VERSION};

/// A file's identity for "has it changed": its size and modification time, and for the files
/// whose content is compared (targets; inputs and landmark files with `--verify-inputs`) the
/// SHA-256 of its content. The path is kept for reading the record, and compared for landmark
/// files.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct FileStamp {
    pub path: PathBuf,
    pub size: u64,
    pub mtime_ns: i64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sha256: Option<String>,
}

impl FileStamp {
    /// The stamp of an existing regular file.
    pub fn of(path: &Path) -> Option<FileStamp> {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(path).ok().filter(|m| m.is_file())?;
        Some(FileStamp {
            path: path.to_path_buf(),
            size: m.size(),
            mtime_ns: m.mtime() * 1_000_000_000 + m.mtime_nsec(),
            sha256: None,
        })
    }

    /// The stamp with the content's SHA-256 (the file read once a process, [`digest::file`]).
    pub fn hashed(path: &Path) -> Option<FileStamp> {
        let mut s = FileStamp::of(path)?;
        s.sha256 = Some(digest::file(path, s.size, s.mtime_ns)?);
        Some(s)
    }

    /// [`FileStamp::hashed`] when `hash`, else [`FileStamp::of`].
    pub fn with_hash(path: &Path, hash: bool) -> Option<FileStamp> {
        if hash {
            FileStamp::hashed(path)
        } else {
            FileStamp::of(path)
        }
    }

    fn same_contents(&self, other: &FileStamp) -> bool {
        self.size == other.size && self.mtime_ns == other.mtime_ns
    }
}

/// What an output was made with: what its record keeps, and what [`Settings::hash`] hashes.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct Settings {
    /// Every `fat deidentify` flag of the manifest with its value (given or default).
    pub args: Vec<String>,
    /// Each target file's stamp with its content's hash (`None`: a built-in target, or a file that
    /// is missing).
    pub targets: Vec<Option<FileStamp>>,
    /// The targets as the item names them: absolute paths, or `builtin:NAME`.
    #[serde(default)]
    pub target_names: Vec<PathBuf>,
    /// The landmark file (`--landmarks-suffix`), `Some(None)` when it is missing.
    pub landmarks: Option<Option<FileStamp>>,
    /// The files that the flags name (`--dlib-model`), by size and modification time.
    #[serde(default)]
    pub flag_files: Vec<Option<FileStamp>>,
}

impl Settings {
    pub fn of(manifest: &Manifest, item: &Item) -> Settings {
        let verify = manifest.verify_inputs;
        Settings {
            args: manifest.settings.clone(),
            targets: item.targets.iter().map(|t| FileStamp::hashed(t)).collect(),
            target_names: item.targets.clone(),
            landmarks: item
                .landmarks
                .as_deref()
                .map(|l| FileStamp::with_hash(l, verify)),
            flag_files: manifest
                .flag_files
                .iter()
                .map(|f| FileStamp::of(f))
                .collect(),
        }
    }

    /// The hash of what changes the output: the flags, each target by its content (a built-in one
    /// by its name: it is part of this fat), the files the flags name by path, size and
    /// modification time. Not the landmark file, an input compared on its own.
    pub fn hash(&self) -> String {
        let mut f = digest::Fields::new("fat batch settings 1");
        for a in &self.args {
            f.add("arg", a);
        }
        for (i, name) in self.target_names.iter().enumerate() {
            let sha = self
                .targets
                .get(i)
                .and_then(|t| t.as_ref()?.sha256.as_deref());
            match sha {
                Some(sha) => f.add("target", sha),
                None => f.add("target named", &name.to_string_lossy()),
            };
        }
        for s in &self.flag_files {
            match s {
                Some(s) => f.add(
                    "file",
                    &format!("{} {} {}", s.path.display(), s.size, s.mtime_ns),
                ),
                None => f.add("file", "missing"),
            };
        }
        f.finish()
    }
}

/// How a flag differs between two lists of `--flag` / `--flag=value` arguments: every value it has
/// in each (empty: not given).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FlagChange {
    pub flag: String,
    pub before: Vec<String>,
    pub after: Vec<String>,
}

impl FlagChange {
    /// `--crf=30 (was --crf=20)`, `--trust-landmarks (was not given)`, `no --x (was --x)`.
    pub fn was(&self) -> String {
        match (self.before.is_empty(), self.after.is_empty()) {
            (_, true) => format!("no {} (was {})", self.flag, self.before.join(" ")),
            (true, _) => format!("{} (was not given)", self.after.join(" ")),
            _ => format!("{} (was {})", self.after.join(" "), self.before.join(" ")),
        }
    }
}

/// The flags whose values differ between `before` and `after`, in the order they first appear.
pub fn flag_changes(before: &[String], after: &[String]) -> Vec<FlagChange> {
    let name = |a: &String| a.split('=').next().unwrap_or(a).to_string();
    let mut flags: Vec<String> = before.iter().chain(after).map(name).collect();
    let mut seen = std::collections::HashSet::new();
    flags.retain(|f| seen.insert(f.clone()));
    let of = |list: &[String], flag: &str| -> Vec<String> {
        list.iter().filter(|a| name(a) == flag).cloned().collect()
    };
    flags
        .into_iter()
        .filter_map(|flag| {
            let (b, a) = (of(before, &flag), of(after, &flag));
            (b != a).then_some(FlagChange {
                flag,
                before: b,
                after: a,
            })
        })
        .collect()
}

/// The targets, short: their file names (the whole paths when two share a name), or "none".
pub(crate) fn target_list(names: &[PathBuf], other: &[PathBuf]) -> String {
    if names.is_empty() {
        return "none given (built-in targets)".into();
    }
    let short = |p: &PathBuf| p.file_name().map_or_else(|| p.clone(), PathBuf::from);
    let clash = names
        .iter()
        .any(|n| other.iter().any(|o| o != n && short(o) == short(n)));
    names
        .iter()
        .map(|n| if clash { n.clone() } else { short(n) })
        .map(|n| n.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// How the settings an output was made with differ from today's, in words.
fn differences(old: &Settings, new: &Settings) -> String {
    let mut parts = Vec::new();
    let flags: Vec<String> = flag_changes(&old.args, &new.args)
        .iter()
        .map(FlagChange::was)
        .collect();
    if !flags.is_empty() {
        parts.push(format!("other flags: {}", flags.join(", ")));
    }
    if old.target_names != new.target_names {
        parts.push(format!(
            "other targets: {} (was {})",
            target_list(&new.target_names, &old.target_names),
            target_list(&old.target_names, &new.target_names)
        ));
    } else {
        let sha = |t: &Option<FileStamp>| t.as_ref().and_then(|t| t.sha256.clone());
        let changed: Vec<PathBuf> = old
            .targets
            .iter()
            .zip(&new.targets)
            .zip(&new.target_names)
            .filter(|((a, b), _)| sha(a) != sha(b))
            .map(|(_, n)| n.clone())
            .collect();
        if !changed.is_empty() {
            parts.push(format!(
                "the content of a target changed: {}",
                target_list(&changed, &[])
            ));
        }
    }
    if old.flag_files != new.flag_files {
        parts.push("a file that a flag names changed".into());
    }
    if parts.is_empty() {
        "other flags or targets".into()
    } else {
        parts.join("; ")
    }
}

/// The completion record of an item.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Record {
    /// The version of the fat that made it (another version's record is redone).
    pub fat_version: String,
    /// [`Settings::hash`] of `settings` (absent from the records of a fat before it was kept,
    /// which are redone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings_hash: Option<String>,
    pub input: FileStamp,
    pub output: FileStamp,
    pub settings: Settings,
    pub host: String,
    /// When it was finished (seconds since the Unix epoch) and how long it took.
    pub finished_s: f64,
    pub seconds: f64,
    /// The `fat deidentify --report` of the run.
    pub report: serde_json::Value,
}

/// The record of an item's last failure.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Failure {
    pub input: PathBuf,
    pub error: String,
    /// The exit code of `fat deidentify`, or `None` when it was killed by a signal.
    pub exit_code: Option<i32>,
    /// The last lines of its log.
    pub log_tail: Vec<String>,
    pub host: String,
    pub at_s: f64,
    /// The run's report when it wrote one: a video whose audit failed (`--audit`) has its output,
    /// its review page and this report, with the verdict under `audit`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<serde_json::Value>,
}

/// Where an item stands.
#[derive(Debug, Clone)]
pub enum State {
    Done(Box<Record>),
    Failed(Box<Failure>),
    /// Another process holds its lock (who, as written in the lock).
    Running(String),
    /// To do, and why.
    Pending(String),
}

impl State {
    pub fn name(&self) -> &'static str {
        match self {
            State::Done(_) => "done",
            State::Failed(_) => "failed",
            State::Running(_) => "running",
            State::Pending(_) => "pending",
        }
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// Whether `old` (a record's) and `new` (today's) are the same file, by stamp, and by content
/// when `verify` (`--verify-inputs`); else why not (`what`: "its input", "its landmark file").
fn same_file(
    old: &FileStamp,
    new: Option<&FileStamp>,
    verify: bool,
    what: &str,
) -> Result<(), String> {
    let Some(new) = new.filter(|n| n.same_contents(old)) else {
        return Err(format!("{what} changed (size or modification time)"));
    };
    if !verify {
        return Ok(());
    }
    match (&old.sha256, &new.sha256) {
        (None, _) => Err(format!(
            "--verify-inputs: its record holds no hash of {what} (it was made without the flag)"
        )),
        (Some(a), Some(b)) if a == b => Ok(()),
        (Some(_), Some(_)) => Err(format!(
            "--verify-inputs: {what} changed (its content; its size and modification time are the same)"
        )),
        (Some(_), None) => Err(format!("{what} cannot be read")),
    }
}

/// Why an item without a completion record is pending.
pub const NOT_DONE: &str = "not done yet";

/// The item's record when it is done, or why it is not: no record, the output missing or changed,
/// the input changed (with `--verify-inputs`, its content too), made by another fat version, made
/// with other settings (how they differ; a record without a settings hash counts as such), the
/// landmark file changed.
pub fn done(layout: &Layout, manifest: &Manifest, item: &Item) -> Result<Record, String> {
    let Some(record) = read_json::<Record>(&layout.record(&item.rel)) else {
        return Err(NOT_DONE.into());
    };
    let Some(output) = FileStamp::of(&item.output) else {
        return Err("its output is missing".into());
    };
    if !record.output.same_contents(&output) {
        return Err("its output changed since it was made".into());
    }
    let verify = manifest.verify_inputs;
    let input = FileStamp::with_hash(&item.input, verify);
    same_file(&record.input, input.as_ref(), verify, "its input")?;
    if record.fat_version != FAT_VERSION {
        return Err(format!(
            "made by fat {}; this is fat {FAT_VERSION}",
            record.fat_version
        ));
    }
    let now = Settings::of(manifest, item);
    match &record.settings_hash {
        None => {
            return Err(
                "made by an older fat, whose record holds no hash of its settings: taken \
                        as made with other settings"
                    .into(),
            )
        }
        Some(h) if *h != now.hash() => {
            return Err(format!(
                "made with other settings ({})",
                differences(&record.settings, &now)
            ))
        }
        Some(_) => {}
    }
    match (&record.settings.landmarks, &now.landmarks) {
        (None, None) => {}
        (Some(Some(old)), Some(new)) if Some(&old.path) == item.landmarks.as_ref() => {
            same_file(old, new.as_ref(), verify, "its landmark file")?
        }
        _ => return Err("it was made with another landmark file".into()),
    }
    Ok(record)
}

/// Where the item stands: done, running elsewhere, failed last time, or pending.
pub fn state(layout: &Layout, manifest: &Manifest, item: &Item) -> State {
    let why = match done(layout, manifest, item) {
        Ok(r) => return State::Done(Box::new(r)),
        Err(why) => why,
    };
    if let Some(holder) = super::lock::holder(&layout.lock(&item.rel)) {
        return State::Running(holder);
    }
    match read_json::<Failure>(&layout.failure(&item.rel)) {
        Some(f) => State::Failed(Box::new(f)),
        None => State::Pending(why),
    }
}

/// Writes the item's completion record (after its output was committed) and clears its failure.
pub fn write_done(layout: &Layout, item: &Item, record: &Record) -> Result<(), BatchError> {
    write_json(&layout.record(&item.rel), record)?;
    let _ = std::fs::remove_file(layout.failure(&item.rel));
    Ok(())
}

/// Writes the item's failure record.
pub fn write_failed(layout: &Layout, item: &Item, failure: &Failure) -> Result<(), BatchError> {
    write_json(&layout.failure(&item.rel), failure)
}

pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), BatchError> {
    super::make_parent(path)?;
    let json = serde_json::to_string_pretty(value).map_err(|e| BatchError::Parse {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    crate::outfile::write_bytes(path, json.as_bytes(), &[])?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::manifest::VERSION;
    use crate::batch::runs::BatchSettings;

    /// A batch of one item whose input, output and target exist, and the record `job` would write.
    fn setup(d: &Path) -> (Layout, Manifest, Record) {
        let input = d.join("in.mp4");
        std::fs::write(&input, b"an input video").unwrap();
        let target = d.join("t.fatt");
        std::fs::write(&target, b"a target").unwrap();
        let outdir = d.join("out");
        std::fs::create_dir_all(&outdir).unwrap();
        let item = Item {
            input,
            rel: "in.mp4".into(),
            output: outdir.join("in.mp4"),
            targets: vec![target],
            landmarks: None,
        };
        std::fs::write(&item.output, b"its output").unwrap();
        let args = vec!["--crf=20".to_string()];
        let manifest = Manifest {
            version: VERSION,
            fat: "/usr/bin/fat".into(),
            outdir,
            batch: BatchSettings::new(&args, &item.targets, None, None, &[]),
            settings: args,
            flag_files: Vec::new(),
            strict: false,
            verify_inputs: false,
            items: vec![item.clone()],
        };
        let settings = Settings::of(&manifest, &item);
        let record = Record {
            fat_version: FAT_VERSION.into(),
            settings_hash: Some(settings.hash()),
            input: FileStamp::of(&item.input).unwrap(),
            output: FileStamp::of(&item.output).unwrap(),
            settings,
            host: "h".into(),
            finished_s: 0.0,
            seconds: 1.0,
            report: serde_json::json!({}),
        };
        let layout = manifest.layout();
        write_done(&layout, &item, &record).unwrap();
        (layout, manifest, record)
    }

    fn why(layout: &Layout, m: &Manifest) -> String {
        match done(layout, m, &m.items[0]) {
            Ok(_) => "done".into(),
            Err(why) => why,
        }
    }

    #[test]
    fn a_record_of_another_fat_of_other_settings_or_of_the_old_format_is_pending_saying_why() {
        let d = tempfile::tempdir().unwrap();
        let (layout, mut m, record) = setup(d.path());
        let item = m.items[0].clone();
        assert_eq!(why(&layout, &m), "done");

        let mut old = record.clone();
        old.fat_version = "0.0.9".into();
        write_done(&layout, &item, &old).unwrap();
        assert_eq!(
            why(&layout, &m),
            format!("made by fat 0.0.9; this is fat {FAT_VERSION}")
        );
        write_done(&layout, &item, &record).unwrap();

        m.settings = vec!["--crf=30".into(), "--trust-landmarks".into()];
        assert_eq!(
            why(&layout, &m),
            "made with other settings (other flags: --crf=30 (was --crf=20), --trust-landmarks \
             (was not given))"
        );
        m.settings = Vec::new();
        assert!(why(&layout, &m).contains("no --crf (was --crf=20)"));
        m.settings = record.settings.args.clone();
        assert_eq!(why(&layout, &m), "done");

        // The same target file with another content (another size: this process keeps the
        // digest of a file by its size and time), and another target file.
        let target = item.targets[0].clone();
        std::fs::write(&target, b"another target").unwrap();
        assert_eq!(
            why(&layout, &m),
            "made with other settings (the content of a target changed: t.fatt)"
        );
        // Targets count by content: a copy under another name is the same target.
        let other = d.path().join("o.fatt");
        std::fs::write(&other, b"a target").unwrap();
        m.items[0].targets = vec![other.clone()];
        std::fs::write(&target, b"a target").unwrap();
        assert_eq!(why(&layout, &m), "done");
        std::fs::write(&other, b"yet another target").unwrap();
        assert_eq!(
            why(&layout, &m),
            "made with other settings (other targets: o.fatt (was t.fatt))"
        );
        m.items[0].targets = vec![target.clone()];
        assert_eq!(why(&layout, &m), "done", "the same content again");

        // A record as fat wrote it before the settings hash: other settings, and it says so.
        let mut json = serde_json::to_value(&record).unwrap();
        json.as_object_mut().unwrap().remove("settings_hash");
        let s = json["settings"].as_object_mut().unwrap();
        s.remove("target_names");
        s.remove("flag_files");
        std::fs::write(layout.record(&item.rel), json.to_string()).unwrap();
        let w = why(&layout, &m);
        assert!(
            w.contains("older fat") && w.contains("other settings"),
            "{w}"
        );
    }

    #[test]
    fn with_verify_inputs_a_record_needs_the_inputs_hash() {
        let d = tempfile::tempdir().unwrap();
        let (layout, mut m, record) = setup(d.path());
        let item = m.items[0].clone();
        m.verify_inputs = true;
        let w = why(&layout, &m);
        assert!(w.contains("holds no hash of its input"), "{w}");
        let mut hashed = record.clone();
        hashed.input = FileStamp::hashed(&item.input).unwrap();
        write_done(&layout, &item, &hashed).unwrap();
        assert_eq!(why(&layout, &m), "done");
        hashed.input.sha256 = Some("0".repeat(64));
        write_done(&layout, &item, &hashed).unwrap();
        let w = why(&layout, &m);
        assert!(w.contains("its input changed (its content;"), "{w}");
        m.verify_inputs = false;
        assert_eq!(
            why(&layout, &m),
            "done",
            "by size and time without the flag"
        );
    }

    #[test]
    fn flag_changes_name_each_flag_once() {
        let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let c = flag_changes(
            &v(&["--crf=20", "--x", "--t=a", "--t=b"]),
            &v(&["--crf=20", "--t=a", "--y=1"]),
        );
        let shown: Vec<String> = c.iter().map(FlagChange::was).collect();
        assert_eq!(
            shown,
            [
                "no --x (was --x)",
                "--t=a (was --t=a --t=b)",
                "--y=1 (was not given)"
            ]
        );
    }
}
