//! The layouts a dataset comes in, read into the list of its images ([`Entry`]) before any image
//! is decoded: CK+ as it is distributed (sequence folders of images beside `Landmarks/`) and manifest
//! CSVs. What cannot be used is skipped with its reason; only a set that cannot be read at all is an
//! error.

use std::path::{Path, PathBuf};

use super::{DataError, Entry};

/// The child of `dir` whose name matches `name` ignoring case.
pub(super) fn child_dir(dir: &Path, name: &str) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.eq_ignore_ascii_case(name))
        })
}

/// The images and landmarks roots of a CK+ folder (the folder holding both, or the image folder
/// itself with `Landmarks` beside it).
pub(super) fn ck_roots(path: &Path) -> Option<(PathBuf, PathBuf)> {
    let is_images = path
        .file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.eq_ignore_ascii_case("cohn-kanade-images"));
    let base = if is_images { path.parent()? } else { path };
    Some((
        child_dir(base, "cohn-kanade-images")?,
        child_dir(base, "Landmarks")?,
    ))
}

/// Visible subfolders or files of `dir`, sorted by name.
pub(super) fn sorted_children(dir: &Path, want_dirs: bool) -> Result<Vec<PathBuf>, DataError> {
    let rd = std::fs::read_dir(dir).map_err(|source| DataError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.is_dir() == want_dirs
                && !p
                    .file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with('.'))
        })
        .collect();
    out.sort();
    Ok(out)
}

pub(super) fn is_image(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
        ["png", "jpg", "jpeg"]
            .iter()
            .any(|x| e.eq_ignore_ascii_case(x))
    })
}

pub(super) fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

pub(super) fn scan_ckplus(
    images: &Path,
    landmarks: &Path,
    skipped: &mut Vec<(PathBuf, String)>,
) -> Result<Vec<Entry>, DataError> {
    let mut out = Vec::new();
    for subject_dir in sorted_children(images, true)? {
        let subject = name_of(&subject_dir);
        for seq_dir in sorted_children(&subject_dir, true)? {
            let sequence = name_of(&seq_dir);
            let frames: Vec<PathBuf> = sorted_children(&seq_dir, false)?
                .into_iter()
                .filter(|p| is_image(p))
                .collect();
            for (k, image) in frames.into_iter().enumerate() {
                let stem = image
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let lm = landmarks
                    .join(&subject)
                    .join(&sequence)
                    .join(format!("{stem}_landmarks.txt"));
                if !lm.is_file() {
                    skipped.push((image, format!("no landmark file {}", lm.display())));
                    continue;
                }
                out.push(Entry {
                    subject: subject.clone(),
                    label: sequence.clone(),
                    sequence: sequence.clone(),
                    order: k as i64,
                    // CK+ sequences start at neutral; only the sequence's first image is.
                    neutral: k == 0,
                    image,
                    landmarks: lm,
                });
            }
        }
    }
    Ok(out)
}

pub(super) fn scan_manifest(
    manifest: &Path,
    skipped: &mut Vec<(PathBuf, String)>,
) -> Result<Vec<Entry>, DataError> {
    let base = manifest.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for row in crate::model::manifest::read(manifest)? {
        let image = base.join(&row.image);
        let landmarks = base.join(&row.landmarks);
        let missing = [(&image, "image"), (&landmarks, "landmark file")]
            .into_iter()
            .find(|(p, _)| !p.is_file());
        if let Some((p, what)) = missing {
            skipped.push((
                image.clone(),
                format!(
                    "manifest {} line {}: {what} {} not found",
                    manifest.display(),
                    row.line,
                    p.display()
                ),
            ));
            continue;
        }
        out.push(Entry {
            subject: row.subject,
            sequence: row.sequence.unwrap_or_else(|| row.expression.clone()),
            neutral: row.expression.eq_ignore_ascii_case("neutral"),
            label: row.expression,
            order: row.frame.unwrap_or(row.line as i64),
            image,
            landmarks,
        });
    }
    Ok(out)
}
