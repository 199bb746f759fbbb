//! `fat batch submit`: the pending items of a batch as one Slurm job array.
//!
//! The job script (`.fat-batch/job.sh`) runs `fat batch run OUTDIR --index $SLURM_ARRAY_TASK_ID` with
//! the absolute path of the `fat` that submitted it (nodes must see the same binary and folders:
//! a shared file system). It is submitted with `sbatch --array=LIST%LIMIT`, where LIST holds the
//! indices not done (all of them the first time; `0-7`, or `2,5-6` when resubmitting), each task's
//! output going to `.fat-batch/logs/%A_%a.log` (job id, task index). `--wait` polls `squeue` until
//! the array has left the queue.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use super::manifest::Manifest;
use super::BatchError;

/// The `sbatch` flags of a submission.
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    /// At most this many tasks at once (`%N`).
    pub array_limit: Option<u32>,
    pub partition: Option<String>,
    /// The time limit of each task (`--time`, e.g. `1:00:00`).
    pub time: Option<String>,
    pub cpus_per_task: Option<u32>,
    /// More `sbatch` flags, passed as they are (`--sbatch-arg=--mem=4G`).
    pub sbatch_args: Vec<String>,
}

/// The `--array` value: the indices as ranges (`0-3,5,7-9`), then `%limit`.
pub fn array_spec(indices: &[usize], limit: Option<u32>) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let start = indices[i];
        let mut end = start;
        while i + 1 < indices.len() && indices[i + 1] == end + 1 {
            i += 1;
            end = indices[i];
        }
        parts.push(if end == start {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    let mut spec = parts.join(",");
    if let Some(n) = limit {
        spec.push_str(&format!("%{n}"));
    }
    spec
}

/// `s` quoted for a POSIX shell.
fn quote(s: &Path) -> String {
    format!("'{}'", s.to_string_lossy().replace('\'', r"'\''"))
}

/// The job script of a batch's array tasks.
pub fn script(manifest: &Manifest) -> String {
    format!(
        "#!/bin/bash\n\
         # Written by `fat batch submit`: each task of the array de-identifies one item of\n\
         # {manifest}, the item given by its array index. Safe to run twice for an index.\n\
         set -euo pipefail\n\
         echo \"fat batch: job ${{SLURM_ARRAY_JOB_ID:-?}} task ${{SLURM_ARRAY_TASK_ID}} on $(hostname)\" >&2\n\
         exec {fat} batch run {outdir} --index \"${{SLURM_ARRAY_TASK_ID}}\"\n",
        manifest = manifest.layout().manifest().display(),
        fat = quote(&manifest.fat),
        outdir = quote(&manifest.outdir),
    )
}

/// Writes the job script (executable) and creates the logs folder.
pub fn write_script(manifest: &Manifest) -> Result<PathBuf, BatchError> {
    use std::os::unix::fs::PermissionsExt;
    let layout = manifest.layout();
    let path = layout.script();
    super::make_parent(&path)?;
    std::fs::create_dir_all(layout.logs()).map_err(BatchError::io(&layout.logs()))?;
    crate::outfile::write_bytes(&path, script(manifest).as_bytes(), &[])?;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))
        .map_err(BatchError::io(&path))?;
    Ok(path)
}

/// The `sbatch` command that submits `todo` (indices of the manifest).
pub fn sbatch_command(manifest: &Manifest, todo: &[usize], opts: &SlurmOptions) -> Command {
    let layout = manifest.layout();
    let mut c = Command::new("sbatch");
    c.arg("--parsable")
        .arg(format!("--array={}", array_spec(todo, opts.array_limit)))
        .arg("--job-name=fat-batch")
        .arg(format!("--output={}/%A_%a.log", layout.logs().display()))
        .arg(format!("--chdir={}", manifest.outdir.display()));
    if let Some(p) = &opts.partition {
        c.arg(format!("--partition={p}"));
    }
    if let Some(t) = &opts.time {
        c.arg(format!("--time={t}"));
    }
    if let Some(n) = opts.cpus_per_task {
        c.arg(format!("--cpus-per-task={n}"));
    }
    c.args(&opts.sbatch_args).arg(layout.script());
    c
}

/// Submits the job array; returns its job id.
pub fn submit(
    manifest: &Manifest,
    todo: &[usize],
    opts: &SlurmOptions,
) -> Result<String, BatchError> {
    write_script(manifest)?;
    let mut cmd = sbatch_command(manifest, todo, opts);
    tracing::info!("submitting: {cmd:?}");
    let out = cmd.output().map_err(|e| {
        BatchError::Plan(format!(
            "running sbatch: {e} (is Slurm's client installed and on PATH? `scripts/slurm-local.sh \
             start` makes a one-node cluster to try it)"
        ))
    })?;
    if !out.status.success() {
        return Err(BatchError::Plan(format!(
            "sbatch refused the job array: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(BatchError::Plan(format!(
            "sbatch printed no job id: {text:?}"
        )));
    }
    Ok(id)
}

/// Whether job `id` is still in Slurm's queue (pending, running or completing).
pub(crate) fn queued(id: &str) -> Result<bool, String> {
    let out = Command::new("squeue")
        .args(["-h", "-j", id, "-o", "%T"])
        .output()
        .map_err(|e| format!("running squeue: {e}"))?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        // A job that has left the queue (and Slurm's memory of it) is an invalid id.
        if stderr.contains("Invalid job id") {
            return Ok(false);
        }
        return Err(format!("squeue: {}", stderr.trim()));
    }
    Ok(!String::from_utf8_lossy(&out.stdout).trim().is_empty())
}

/// Waits until job `id` has left the queue, calling `tick` after each poll (every 2 s). A few
/// failed polls in a row (the controller restarting) are retried; more are an error.
pub fn wait(id: &str, mut tick: impl FnMut()) -> Result<(), BatchError> {
    let mut errors = 0;
    loop {
        match queued(id) {
            Ok(false) => return Ok(()),
            Ok(true) => errors = 0,
            Err(e) if errors >= 5 => {
                return Err(BatchError::Plan(format!("waiting for job {id}: {e}")))
            }
            Err(_) => errors += 1,
        }
        tick();
        std::thread::sleep(Duration::from_secs(2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_specs_are_ranges_with_the_limit() {
        assert_eq!(array_spec(&[0, 1, 2, 3], Some(2)), "0-3%2");
        assert_eq!(array_spec(&[2, 5, 6, 9], None), "2,5-6,9");
        assert_eq!(array_spec(&[7], Some(1)), "7%1");
    }

    #[test]
    fn the_script_quotes_paths_and_runs_the_task_index() {
        let m = Manifest {
            version: super::super::manifest::VERSION,
            fat: "/opt/fat it's/fat".into(),
            outdir: "/data/out".into(),
            settings: vec![],
            flag_files: vec![],
            batch: super::super::runs::BatchSettings::new(&[], &[], None, None, &[]),
            strict: false,
            verify_inputs: false,
            items: vec![],
        };
        let s = script(&m);
        assert!(s.starts_with("#!/bin/bash\n") && s.contains("set -euo pipefail"));
        assert!(s.contains(
            r#"exec '/opt/fat it'\''s/fat' batch run '/data/out' --index "${SLURM_ARRAY_TASK_ID}""#
        ));
    }
}
