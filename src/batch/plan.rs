//! Planning a batch: from the inputs, the output folder, the targets and the settings to the
//! [`Manifest`], with every check that can be made before any work: the videos found, each one's
//! target (`--target-map`, else `--target`) and landmark file (`--landmarks-suffix`) existing, every
//! target file readable as a target. Everything missing is named at once. The manifest is not
//! written here: a runner first registers the batch (`super::runs`), so that a batch refused
//! because another one with other settings is at work leaves that one's manifest alone.

use std::path::{Path, PathBuf};

use super::discover::discover;
use super::manifest::{Item, Manifest, VERSION};
use super::runs::BatchSettings;
use super::target_map::TargetMap;
use super::BatchError;

/// What a batch is made of.
#[derive(Debug, Clone)]
pub struct Request<'a> {
    pub inputs: &'a [PathBuf],
    pub outdir: &'a Path,
    /// `--target` (for the videos that the map does not name).
    pub targets: &'a [PathBuf],
    pub target_map: Option<&'a Path>,
    /// `--landmarks-suffix`: each video `DIR/NAME.EXT` reads `DIR/NAME` + suffix.
    pub landmarks_suffix: Option<&'a str>,
    /// The `fat deidentify` flags of every video, each with its value.
    pub settings: Vec<String>,
    /// The files that `settings` name (`--dlib-model`).
    pub flag_files: Vec<PathBuf>,
    pub strict: bool,
    /// `--verify-inputs`: compare the inputs by content (SHA-256).
    pub verify_inputs: bool,
    /// The `fat` binary that runs the items.
    pub fat: PathBuf,
}

/// `video` with its extension replaced by `suffix` (`s01.mp4` + `.openface.csv` = `s01.openface.csv`).
pub fn landmarks_of(video: &Path, suffix: &str) -> PathBuf {
    let stem = video.file_stem().unwrap_or_default().to_string_lossy();
    video.with_file_name(format!("{stem}{suffix}"))
}

fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

/// Creates the output folder (refusing an existing file) and returns it absolute.
fn output_folder(outdir: &Path) -> Result<PathBuf, BatchError> {
    if outdir.exists() && !outdir.is_dir() {
        return Err(BatchError::Plan(format!(
            "-o {}: a file, not a folder: several videos (or a folder) are written into a folder",
            outdir.display()
        )));
    }
    std::fs::create_dir_all(outdir).map_err(BatchError::io(outdir))?;
    Ok(absolute(outdir))
}

/// Plans the batch (see the module docs); creates the output folder, writes nothing into it.
pub fn plan(req: &Request) -> Result<Manifest, BatchError> {
    let outdir = output_folder(req.outdir)?;
    let found = discover(req.inputs, &outdir)?;
    let map = req.target_map.map(TargetMap::load).transpose()?;
    let default: Vec<PathBuf> = req.targets.iter().map(|t| absolute(t)).collect();
    let flag_files: Vec<PathBuf> = req.flag_files.iter().map(|f| absolute(f)).collect();
    let mut items = Vec::with_capacity(found.len());
    let mut missing = Vec::new();
    for f in found {
        let mapped = match &map {
            Some(m) => m.lookup(&f.rel)?.map(absolute),
            None => None,
        };
        let targets = mapped.map_or_else(|| default.clone(), |t| vec![t]);
        let landmarks = req.landmarks_suffix.map(|s| landmarks_of(&f.input, s));
        if let Some(l) = landmarks.as_ref().filter(|l| !l.is_file()) {
            missing.push(format!("landmark file {}", l.display()));
        }
        items.push(Item {
            output: outdir.join(&f.rel),
            input: f.input,
            rel: f.rel,
            targets,
            landmarks,
        });
    }
    check_targets(&items, &mut missing);
    if !missing.is_empty() {
        let n = missing.len();
        missing.truncate(10);
        return Err(BatchError::Plan(format!(
            "{n} file{} missing or unreadable, nothing was started: {}{}",
            if n == 1 { " is" } else { "s are" },
            missing.join("; "),
            if n > 10 { "; …" } else { "" }
        )));
    }
    let batch = BatchSettings::new(
        &req.settings,
        &default,
        req.target_map.map(absolute).as_deref(),
        req.landmarks_suffix,
        &flag_files,
    );
    Ok(Manifest {
        version: VERSION,
        fat: req.fat.clone(),
        outdir,
        settings: req.settings.clone(),
        flag_files,
        batch,
        strict: req.strict,
        verify_inputs: req.verify_inputs,
        items,
    })
}

/// Loads each distinct target once (a file, or a built-in target named `builtin:NAME`); adds the
/// ones that are missing or not targets.
fn check_targets(items: &[Item], missing: &mut Vec<String>) {
    let mut seen: Vec<&PathBuf> = items.iter().flat_map(|i| &i.targets).collect();
    seen.sort();
    seen.dedup();
    for t in seen {
        let builtin = t
            .to_str()
            .and_then(|s| s.strip_prefix(crate::builtin::BUILTIN_PREFIX));
        let loaded = match builtin {
            Some(name) => crate::builtin::load(name)
                .map(drop)
                .map_err(|e| e.to_string()),
            None => crate::target::Target::load(t)
                .map(drop)
                .map_err(|e| e.to_string()),
        };
        if let Err(e) = loaded {
            missing.push(format!("target {}: {e}", t.display()));
        }
    }
}
