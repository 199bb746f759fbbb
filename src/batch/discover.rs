//! Finding the videos of a batch: the files given, and every video under the folders given (searched
//! recursively, by extension), each with the relative path its output keeps under the output folder
//! (a file's own name; for a folder, the path below it).
//!
//! Hidden files and folders (a leading `.`) are skipped, and so is the output folder when it lies
//! inside an input folder: a second run never takes its own outputs for inputs. Symbolic links to
//! files are followed; links to folders are not (no cycles). Two videos that would get the same output
//! path are refused, naming both.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::BatchError;

/// The extensions (lower case) that make a file in a folder a video.
pub const VIDEO_EXTENSIONS: &[&str] = &[
    "mp4", "m4v", "mov", "mkv", "avi", "webm", "mpg", "mpeg", "ts", "mts", "m2ts", "wmv", "flv",
    "3gp", "ogv", "mxf",
];

/// One video of the batch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    /// The video (absolute).
    pub input: PathBuf,
    /// Its output's path under the output folder.
    pub rel: PathBuf,
}

/// Whether a file name has one of [`VIDEO_EXTENSIONS`].
pub fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

fn absolute(p: &Path) -> Result<PathBuf, BatchError> {
    std::fs::canonicalize(p).map_err(|e| {
        BatchError::Plan(format!(
            "{}: {} (give a video file or a folder of videos)",
            p.display(),
            e
        ))
    })
}

/// The videos of `inputs` (files and folders), sorted by output path. `outdir` (which need not exist
/// yet) is never searched.
pub fn discover(inputs: &[PathBuf], outdir: &Path) -> Result<Vec<Found>, BatchError> {
    let outdir = std::fs::canonicalize(outdir).unwrap_or_else(|_| outdir.to_path_buf());
    let mut by_rel: BTreeMap<PathBuf, PathBuf> = BTreeMap::new();
    let mut empty = Vec::new();
    for given in inputs {
        let root = absolute(given)?;
        if root == outdir {
            return Err(BatchError::Plan(format!(
                "{} is both an input and the output folder (-o): give another output folder",
                given.display()
            )));
        }
        if root.starts_with(&outdir) {
            return Err(BatchError::Plan(format!(
                "{} is inside the output folder {}: outputs are not inputs",
                given.display(),
                outdir.display()
            )));
        }
        let found = if root.is_dir() {
            let mut v = Vec::new();
            walk(&root, &root, &outdir, &mut v)?;
            if v.is_empty() {
                empty.push(given.display().to_string());
            }
            v
        } else {
            let rel = PathBuf::from(root.file_name().unwrap_or_default());
            vec![Found { input: root, rel }]
        };
        for f in found {
            add(&mut by_rel, f)?;
        }
    }
    if by_rel.is_empty() {
        return Err(BatchError::Plan(format!(
            "no videos found in {} (looked recursively for files ending in .{})",
            empty.join(", "),
            VIDEO_EXTENSIONS.join(", .")
        )));
    }
    for e in empty {
        tracing::warn!("{e}: no videos in this folder");
    }
    Ok(by_rel
        .into_iter()
        .map(|(rel, input)| Found { input, rel })
        .collect())
}

fn add(by_rel: &mut BTreeMap<PathBuf, PathBuf>, f: Found) -> Result<(), BatchError> {
    match by_rel.get(&f.rel) {
        Some(other) if *other == f.input => Ok(()),
        Some(other) => Err(BatchError::Plan(format!(
            "{} and {} would both be written to {} in the output folder: give the folder that \
             holds both instead (outputs keep the paths below the folders given)",
            other.display(),
            f.input.display(),
            f.rel.display()
        ))),
        None => {
            by_rel.insert(f.rel, f.input);
            Ok(())
        }
    }
}

fn walk(root: &Path, dir: &Path, outdir: &Path, out: &mut Vec<Found>) -> Result<(), BatchError> {
    let entries = std::fs::read_dir(dir).map_err(BatchError::io(dir))?;
    let mut entries: Vec<_> = entries.filter_map(|e| e.ok()).collect();
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let path = e.path();
        if e.file_name().to_string_lossy().starts_with('.') || path == outdir {
            continue;
        }
        let Ok(kind) = e.file_type() else { continue };
        if kind.is_dir() {
            walk(root, &path, outdir, out)?;
        } else if is_video(&path) && std::fs::metadata(&path).is_ok_and(|m| m.is_file()) {
            let rel = path.strip_prefix(root).unwrap_or(&path).to_path_buf();
            out.push(Found { input: path, rel });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    }

    #[test]
    fn folders_are_searched_recursively_by_extension_and_the_output_folder_is_skipped() {
        let d = tempfile::tempdir().unwrap();
        let root = d.path().join("in");
        for f in [
            "a.mp4",
            "sub/b.MOV",
            "sub/deep/c.mkv",
            "notes.txt",
            ".hidden.mp4",
        ] {
            touch(&root.join(f));
        }
        touch(&root.join("out/a.mp4"));
        let found = discover(std::slice::from_ref(&root), &root.join("out")).unwrap();
        let rels: Vec<_> = found.iter().map(|f| f.rel.to_str().unwrap()).collect();
        assert_eq!(rels, ["a.mp4", "sub/b.MOV", "sub/deep/c.mkv"]);
        assert!(found.iter().all(|f| f.input.is_absolute()));
    }

    #[test]
    fn clashing_outputs_empty_folders_and_inputs_in_the_output_are_refused() {
        let d = tempfile::tempdir().unwrap();
        touch(&d.path().join("x/a.mp4"));
        touch(&d.path().join("y/a.mp4"));
        std::fs::create_dir_all(d.path().join("empty")).unwrap();
        let out = d.path().join("out");
        let e = discover(&[d.path().join("x"), d.path().join("y")], &out).unwrap_err();
        assert!(
            e.to_string().contains("would both be written to a.mp4"),
            "{e}"
        );
        let e = discover(&[d.path().join("empty")], &out).unwrap_err();
        assert!(e.to_string().contains("no videos found in"), "{e}");
        let e = discover(&[d.path().join("x")], &d.path().join("x")).unwrap_err();
        assert!(
            e.to_string().contains("both an input and the output"),
            "{e}"
        );
        let e = discover(&[d.path().join("nope")], &out).unwrap_err();
        assert!(e.to_string().contains("nope"), "{e}");
        // The same file twice is one video.
        let a = d.path().join("x/a.mp4");
        assert_eq!(discover(&[a.clone(), a], &out).unwrap().len(), 1);
    }
}
