//! The batches at work on an output folder, `OUTDIR/.fat-batch/runs/`: so that a second batch with
//! other settings refuses before any work, instead of overwriting the first one's outputs and
//! records with its own (each would take the other's records for "made with other settings").
//!
//! Every batch registers before it writes anything into the folder: `fat deidentify DIR -o
//! OUTDIR/` for its whole run, `fat batch plan` and `fat batch submit` while they plan (and submit),
//! each array task (`fat batch run`) while its item runs. A submitted Slurm job array is registered
//! as well, for as long as Slurm has it in its queue, since its pending tasks have no process yet.
//! A registration ([`Marker`]) holds the host, the pid, the command, when it started and what the
//! batch makes ([`BatchSettings`]: fat's version, the flags, the targets by content, the target map,
//! the landmark files' suffix, and their hash). A process's registration is `runs/HOST-PID.json`,
//! refreshed every [`lock::REFRESH`] seconds while it runs and stale exactly as an item's lock is
//! ([`lock::owner_gone`]); a job's is `runs/slurm-JOBID.json`, stale once `squeue` no longer lists
//! the job (kept when `squeue` cannot be asked: refusing is safe, overwriting is not).
//!
//! A batch registers first, then reads the others: when the oldest registration there that is not
//! stale (by start time, then by file name, so that of two starting at once exactly one goes on)
//! has another hash, it removes its own and refuses, naming that batch, how the settings differ and
//! what to do. The oldest, not any earlier one: a batch about to be refused itself (registered, not
//! yet removed) must not turn away a later one with the oldest's settings. Batches with the same settings (the tasks of one array, a local run beside
//! it, a resubmission) go on together, as the items' locks let them.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::lock;
use super::record::{flag_changes, target_list, FileStamp};
use super::{digest, BatchError, Layout, FAT_VERSION};

/// A file that a batch's settings name, with its content's SHA-256 (`None`: a built-in target's
/// name, or a file that cannot be read).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct NamedFile {
    pub path: PathBuf,
    pub sha256: Option<String>,
}

impl NamedFile {
    fn of(path: &Path) -> NamedFile {
        NamedFile {
            path: path.to_path_buf(),
            sha256: FileStamp::hashed(path).and_then(|s| s.sha256),
        }
    }
}

/// What a batch makes, as a whole: what two batches at work on one folder must agree on.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct BatchSettings {
    pub fat_version: String,
    /// Every `fat deidentify` flag with its value (the manifest's settings).
    pub args: Vec<String>,
    /// `--target` (the videos that the map does not name), absolute or `builtin:NAME`.
    pub targets: Vec<NamedFile>,
    pub target_map: Option<NamedFile>,
    pub landmarks_suffix: Option<String>,
    /// The files that the flags name (`--dlib-model`), by size and modification time.
    pub flag_files: Vec<Option<FileStamp>>,
    /// The hash of all the above.
    pub hash: String,
}

impl BatchSettings {
    pub fn new(
        args: &[String],
        targets: &[PathBuf],
        target_map: Option<&Path>,
        landmarks_suffix: Option<&str>,
        flag_files: &[PathBuf],
    ) -> BatchSettings {
        let mut s = BatchSettings {
            fat_version: FAT_VERSION.into(),
            args: args.to_vec(),
            targets: targets.iter().map(|t| NamedFile::of(t)).collect(),
            target_map: target_map.map(NamedFile::of),
            landmarks_suffix: landmarks_suffix.map(str::to_string),
            flag_files: flag_files.iter().map(|f| FileStamp::of(f)).collect(),
            hash: String::new(),
        };
        let mut f = digest::Fields::new("fat batch 1");
        f.add("fat", &s.fat_version);
        for a in &s.args {
            f.add("arg", a);
        }
        let named = |f: &mut digest::Fields, what: &str, n: &NamedFile| {
            match &n.sha256 {
                Some(sha) => f.add(what, sha),
                None => f.add(what, &n.path.to_string_lossy()),
            };
        };
        for t in &s.targets {
            named(&mut f, "target", t);
        }
        if let Some(m) = &s.target_map {
            // Its targets are named relative to its folder.
            let dir = m.path.parent().unwrap_or(Path::new(""));
            f.add("map folder", &dir.to_string_lossy());
            named(&mut f, "map", m);
        }
        f.add(
            "landmarks suffix",
            s.landmarks_suffix.as_deref().unwrap_or(""),
        );
        for st in &s.flag_files {
            match st {
                Some(st) => f.add(
                    "file",
                    &format!("{} {} {}", st.path.display(), st.size, st.mtime_ns),
                ),
                None => f.add("file", "missing"),
            };
        }
        s.hash = f.finish();
        s
    }

    /// How `self` (this batch's) and `there` (another's) differ, in words.
    pub fn differences(&self, there: &BatchSettings) -> Vec<String> {
        let mut out = Vec::new();
        if self.fat_version != there.fat_version {
            out.push(format!(
                "another fat (fat {} there, {} here)",
                there.fat_version, self.fat_version
            ));
        }
        let shown = |v: &[String]| {
            if v.is_empty() {
                "not given".to_string()
            } else {
                v.join(" ")
            }
        };
        let flags: Vec<String> = flag_changes(&there.args, &self.args)
            .iter()
            .map(|c| format!("{} here, {} there", shown(&c.after), shown(&c.before)))
            .collect();
        if !flags.is_empty() {
            out.push(format!("other flags ({})", flags.join("; ")));
        }
        let paths = |t: &[NamedFile]| t.iter().map(|n| n.path.clone()).collect::<Vec<_>>();
        let (here_t, there_t) = (paths(&self.targets), paths(&there.targets));
        if here_t != there_t {
            out.push(format!(
                "other targets (here: {}; there: {})",
                target_list(&here_t, &there_t),
                target_list(&there_t, &here_t)
            ));
        } else if self.targets != there.targets {
            out.push(format!(
                "the same target files with other contents (changed since it started: {})",
                target_list(&here_t, &[])
            ));
        }
        match (&self.target_map, &there.target_map) {
            (Some(a), Some(b)) if a.path == b.path && a != b => out.push(format!(
                "--target-map {} changed since it started",
                a.path.display()
            )),
            (a, b) if a.as_ref().map(|m| &m.path) != b.as_ref().map(|m| &m.path) => {
                let name = |m: &Option<NamedFile>| {
                    m.as_ref()
                        .map_or_else(|| "none".into(), |m| m.path.display().to_string())
                };
                out.push(format!(
                    "another --target-map (here: {}; there: {})",
                    name(a),
                    name(b)
                ))
            }
            _ => {}
        }
        if self.landmarks_suffix != there.landmarks_suffix {
            let s = |s: &Option<String>| s.clone().unwrap_or_else(|| "none (tracked)".into());
            out.push(format!(
                "another --landmarks-suffix (here: {}; there: {})",
                s(&self.landmarks_suffix),
                s(&there.landmarks_suffix)
            ));
        }
        if self.flag_files != there.flag_files {
            out.push("a file that a flag names (--dlib-model) differs".into());
        }
        if out.is_empty() {
            out.push("other settings".into());
        }
        out
    }
}

/// A batch at work on the folder (`runs/HOST-PID.json`), or a Slurm job array of one
/// (`runs/slurm-JOBID.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Marker {
    pub host: String,
    pub pid: i32,
    /// What registered: `fat deidentify`, `fat batch run --index 3`, `fat batch submit`.
    pub command: String,
    /// When it registered (seconds since the Unix epoch).
    pub started_s: f64,
    /// The job array's id, for a job's registration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm_job: Option<String>,
    pub settings: BatchSettings,
}

impl Marker {
    /// `fat deidentify on host h (pid 12), started …` or `Slurm job 7 (submitted by …)`.
    pub fn describe(&self) -> String {
        let when = format!("{} ({})", utc(self.started_s), ago(self.started_s));
        match &self.slurm_job {
            Some(id) => format!(
                "Slurm job {id}, submitted by `{}` on host {} (pid {}) at {when}",
                self.command, self.host, self.pid
            ),
            None => format!(
                "`{}` on host {} (pid {}), started at {when}",
                self.command, self.host, self.pid
            ),
        }
    }
}

/// This process's registration: refreshed while held, removed when dropped.
#[derive(Debug)]
pub struct Registration {
    path: PathBuf,
    marker: Marker,
    stop: Option<mpsc::Sender<()>>,
    refresher: Option<std::thread::JoinHandle<()>>,
}

/// Registers this process as a batch at work on `layout`'s folder with `settings`, then refuses
/// ([`BatchError::Conflict`], its registration removed) when the oldest batch registered there and
/// not stale has other settings. `command` is what the registration shows (`fat deidentify`).
pub fn register(
    layout: &Layout,
    settings: &BatchSettings,
    command: &str,
) -> Result<Registration, BatchError> {
    let marker = Marker {
        host: super::hostname(),
        pid: std::process::id() as i32,
        command: command.into(),
        started_s: super::now_s(),
        slurm_job: None,
        settings: settings.clone(),
    };
    let name = format!("{}-{}.json", marker.host, marker.pid);
    let path = layout.runs().join(&name);
    super::record::write_json(&path, &marker)?;
    let (stop, rx) = mpsc::channel::<()>();
    let beat = path.clone();
    let refresher = std::thread::Builder::new()
        .name("fat-batch-run".into())
        .spawn(move || {
            let every = Duration::from_secs(lock::REFRESH);
            while let Err(mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(every) {
                if let Err(e) = crate::outfile::touch(&beat) {
                    tracing::warn!("refreshing the batch's registration: {e}");
                }
            }
        })
        .map_err(BatchError::io(&path))?;
    let reg = Registration {
        path,
        marker,
        stop: Some(stop),
        refresher: Some(refresher),
    };
    // The oldest (ours among them, so there is one unless the folder's runs/ went away).
    match live(layout).into_iter().next() {
        Some((_, m)) if m.settings.hash != settings.hash => {
            Err(BatchError::Conflict(refusal(layout, &m, settings)))
        }
        _ => Ok(reg),
    }
}

impl Registration {
    /// Registers the job array `id` just submitted by this batch, with this registration's settings
    /// and start; kept until Slurm no longer lists the job.
    pub fn add_job(&self, layout: &Layout, id: &str) -> Result<(), BatchError> {
        let marker = Marker {
            slurm_job: Some(id.into()),
            ..self.marker.clone()
        };
        super::record::write_json(&job_path(layout, id), &marker)
    }
}

impl Drop for Registration {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.refresher.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

fn job_path(layout: &Layout, id: &str) -> PathBuf {
    layout.runs().join(format!("slurm-{id}.json"))
}

/// Removes the registration of job array `id` (it has left the queue).
pub fn remove_job(layout: &Layout, id: &str) {
    let _ = std::fs::remove_file(job_path(layout, id));
}

/// The batches at work on the folder, by file name (oldest first); stale registrations are removed.
pub fn live(layout: &Layout) -> Vec<(String, Marker)> {
    let Ok(entries) = std::fs::read_dir(layout.runs()) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        // Hidden names are the temporary files of a registration being written.
        if name.starts_with('.') || !name.ends_with(".json") {
            continue;
        }
        let path = e.path();
        let marker = std::fs::read_to_string(&path)
            .ok()
            .and_then(|t| serde_json::from_str::<Marker>(&t).ok());
        let Some(marker) = marker else {
            tracing::debug!("{}: not a batch's registration", path.display());
            continue;
        };
        let stale = match &marker.slurm_job {
            Some(id) => match super::slurm::queued(id) {
                Ok(queued) => !queued,
                Err(e) => {
                    tracing::debug!("{}: {e}; taken as queued", path.display());
                    false
                }
            },
            None => lock::owner_gone(&path, Some(&marker.host), Some(marker.pid)),
        };
        if stale {
            tracing::info!("removing the stale registration {}", path.display());
            let _ = std::fs::remove_file(&path);
            continue;
        }
        out.push((name, marker));
    }
    out.sort_by(|a, b| a.1.started_s.total_cmp(&b.1.started_s).then(a.0.cmp(&b.0)));
    out
}

/// The message of a batch refused because of `first`.
fn refusal(layout: &Layout, first: &Marker, here: &BatchSettings) -> String {
    let dir = layout.outdir.display();
    let wait = match &first.slurm_job {
        Some(id) => format!(
            "Wait until job {id} has finished (`squeue -j {id}`), cancel it (`scancel {id}`)"
        ),
        None => "Wait until it has finished".into(),
    };
    format!(
        "{dir} is being de-identified by another batch with other settings: {}; its settings \
         differ from these: {}. Nothing was started (two batches with other settings would \
         overwrite each other's outputs and records). {wait}, or write into another output folder \
         (-o); `fat batch status {dir}` lists the batches at work.",
        first.describe(),
        here.differences(&first.settings).join("; "),
    )
}

/// `t` (seconds since the Unix epoch) as `YYYY-MM-DD HH:MM:SS UTC`.
pub fn utc(t: f64) -> String {
    let secs = t.floor() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (year, month, day) = crate::preview::civil_from_days(days);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// How long ago `t` was: `12 s ago`, `5 min ago`, `2 h 3 min ago`.
fn ago(t: f64) -> String {
    let s = (super::now_s() - t).max(0.0) as u64;
    match s {
        0..60 => format!("{s} s ago"),
        60..3600 => format!("{} min ago", s / 60),
        _ => format!("{} h {} min ago", s / 3600, s % 3600 / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(target: &str, args: &[&str]) -> BatchSettings {
        let args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
        BatchSettings::new(&args, &[PathBuf::from(target)], None, Some(".csv"), &[])
    }

    #[test]
    fn a_batch_with_other_settings_is_refused_and_one_with_the_same_goes_on() {
        let d = tempfile::tempdir().unwrap();
        let layout = Layout::new(d.path());
        let a = settings("builtin:a", &["--crf=20"]);
        // Another host's batch, registered (and refreshed) just now, before ours.
        let mut first = Marker {
            host: "node7".into(),
            pid: 4242,
            command: "fat deidentify".into(),
            started_s: super::super::now_s() - 5.0,
            slurm_job: None,
            settings: a.clone(),
        };
        let path = layout.runs().join("node7-4242.json");
        super::super::record::write_json(&path, &first).unwrap();

        let same = register(&layout, &a, "fat batch run --index 0").expect("same settings");
        assert_eq!(live(&layout).len(), 2);
        drop(same);
        assert_eq!(live(&layout).len(), 1, "our registration is removed");

        let b = settings("builtin:b", &["--crf=30"]);
        let e = register(&layout, &b, "fat deidentify")
            .unwrap_err()
            .to_string();
        for part in [
            "node7",
            "pid 4242",
            "other targets (here: builtin:b; there: builtin:a)",
            "--crf=30 here, --crf=20 there",
            "another output folder",
        ] {
            assert!(e.contains(part), "{part:?} in {e}");
        }
        assert_eq!(live(&layout).len(), 1, "the refused one left nothing");
        // One with other settings registered after the first (about to be refused, not yet
        // removed) does not turn away a later one with the first's settings.
        let doomed = Marker {
            host: "node8".into(),
            pid: 1,
            started_s: super::super::now_s() - 1.0,
            settings: b.clone(),
            ..first.clone()
        };
        let doomed_path = layout.runs().join("node8-1.json");
        super::super::record::write_json(&doomed_path, &doomed).unwrap();
        drop(register(&layout, &a, "fat deidentify").expect("the oldest has these settings"));
        std::fs::remove_file(&doomed_path).unwrap();

        // A batch of this host whose process is gone is stale: removed, and no longer refuses.
        first.host = super::super::hostname();
        first.pid = 999_999_999;
        super::super::record::write_json(&path, &first).unwrap();
        let reg = register(&layout, &b, "fat deidentify").expect("the first is gone");
        assert!(!path.exists());
        drop(reg);
        // So is another host's not refreshed for longer than a lock may be.
        first.host = "node7".into();
        super::super::record::write_json(&path, &first).unwrap();
        let old = std::time::SystemTime::now() - Duration::from_secs(lock::STALE + 10);
        std::fs::File::options()
            .append(true)
            .open(&path)
            .and_then(|f| f.set_modified(old))
            .unwrap();
        assert!(live(&layout).is_empty() && !path.exists());
        // A job array's registration: refuses while Slurm has the job queued, or cannot be asked.
        let job = Marker {
            slurm_job: Some("987654321".into()),
            ..first
        };
        let job_file = layout.runs().join("slurm-987654321.json");
        super::super::record::write_json(&job_file, &job).unwrap();
        match super::super::slurm::queued("987654321") {
            Err(_) => {
                // No Slurm here: kept, since refusing is safe and overwriting is not.
                let e = register(&layout, &b, "fat deidentify")
                    .unwrap_err()
                    .to_string();
                assert!(
                    e.contains("Slurm job 987654321") && e.contains("scancel"),
                    "{e}"
                );
            }
            Ok(false) => {
                assert!(
                    live(&layout).is_empty() && !job_file.exists(),
                    "left the queue"
                );
            }
            Ok(true) => {}
        }
    }

    #[test]
    fn the_settings_hash_covers_flags_targets_and_map() {
        let base = settings("builtin:a", &["--crf=20"]);
        assert_eq!(base.hash, settings("builtin:a", &["--crf=20"]).hash);
        assert_ne!(base.hash, settings("builtin:a", &["--crf=21"]).hash);
        assert_ne!(base.hash, settings("builtin:b", &["--crf=20"]).hash);
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("t.fatt");
        std::fs::write(&t, b"one").unwrap();
        let one = BatchSettings::new(&[], std::slice::from_ref(&t), None, None, &[]);
        std::fs::write(&t, b"other").unwrap();
        let two = BatchSettings::new(&[], std::slice::from_ref(&t), None, None, &[]);
        assert_ne!(one.hash, two.hash, "a target by its content");
        assert!(two.differences(&one)[0].contains("other contents"));
    }

    #[test]
    fn times_are_shown_in_utc() {
        assert_eq!(utc(0.0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc(951_782_400.0 + 3723.5), "2000-02-29 01:02:03 UTC");
        assert_eq!(utc(1_735_689_599.0), "2024-12-31 23:59:59 UTC");
    }
}
