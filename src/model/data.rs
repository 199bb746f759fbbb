//! Datasets: the CK+ layout and manifest CSVs, read and normalized onto the common template
//! (see docs/ARCHITECTURE.md, 'Appearance on the template' and 'The regressions').
//!
//! Loading is two passes so that no full image is ever kept: first every landmark file is read (small
//! text), the template is built from the subjects' neutral shapes (a Procrustes mean), then the images
//! are decoded on a few threads and each is reduced at once to its d luminance values on the template.
//! Bad parts of a set (an image without landmarks, a landmark file with the wrong point count, a
//! missing file, a subject without a neutral) are skipped and recorded in [`ReadSummary::skipped`];
//! only a set that cannot be read at all (no folder, no images, a malformed manifest) is an error.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::DMatrix;

use crate::appearance::{GrayF32, Template};
use crate::geometry::{reference::neutral_66, Mesh, Similarity};
use crate::Point;

/// One face normalized onto the template.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The 66 landmarks aligned to the template's frame by a similarity, flattened x0, y0, x1, y1, … (v = 132).
    pub shape: Vec<f64>,
    /// Luminance (0..=255 scale) on the template's masked pixels (d values, the order of `Template::pixels`).
    pub appearance: Vec<f32>,
    pub image: PathBuf,
}

/// One subject: its neutral (the mean of its sequences' first frames, or of its neutral images) and its
/// expressive images.
#[derive(Debug, Clone)]
pub struct Subject {
    pub id: String,
    pub neutral_shape: Vec<f64>,
    pub neutral_appearance: Vec<f32>,
    /// The neutral frames that were averaged into `neutral_shape` and `neutral_appearance`.
    pub neutrals: Vec<Sample>,
    /// Expressive samples (the frames after the first of each sequence, or the non-neutral images).
    pub samples: Vec<Sample>,
    /// The expression label of each sample (CK+: the sequence folder, e.g. "001"; manifest: its column).
    pub labels: Vec<String>,
}

/// What was read, and what was skipped and why.
#[derive(Debug, Clone, Default)]
pub struct ReadSummary {
    /// Subjects kept (with at least one neutral).
    pub subjects: usize,
    /// Sequences of the kept subjects (CK+: sequence folders; manifest: distinct `sequence` values, or
    /// distinct expressions when there is no such column), neutral ones included.
    pub sequences: usize,
    /// Images read into the kept subjects (neutral and expressive).
    pub images: usize,
    pub skipped: Vec<(PathBuf, String)>,
    /// Subjects left out on purpose ([`load_except`]), in the order asked for.
    pub held_out: Vec<String>,
}

/// A dataset on a template.
pub struct Dataset {
    pub template: Template,
    /// The shape and size the template was built from (`Template::new(&mean_shape, &mesh, size)`
    /// rebuilds it exactly; a model file stores these).
    pub mean_shape: Vec<Point>,
    pub template_size: usize,
    pub subjects: Vec<Subject>,
    pub summary: ReadSummary,
}

/// Errors that stop a dataset from being read at all (per-image problems are skips, not errors).
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("dataset {path}: no such file or folder")]
    Missing { path: PathBuf },
    #[error(
        "dataset {path}: unknown layout (expected cohn-kanade-images/ and Landmarks/ folders, \
         a manifest.csv in the folder, or a .csv manifest)"
    )]
    Layout { path: PathBuf },
    #[error("dataset {path}: no images found")]
    NoImages { path: PathBuf },
    #[error("dataset {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// `line` is 1-based.
    #[error("manifest {path} line {line}: {message}")]
    Manifest {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error(
        "dataset {path}: no usable subject ({skipped} images or subjects skipped; first: {first})"
    )]
    NoSubjects {
        path: PathBuf,
        skipped: usize,
        first: String,
    },
    #[error("dataset {path}: --hold-out {id}: the set has no subject {id}")]
    HeldOut { path: PathBuf, id: String },
    #[error("dataset {path}: cannot build the template: {message}")]
    Template { path: PathBuf, message: String },
}

/// One image of the set before it is read.
#[derive(Debug, Clone)]
struct Entry {
    subject: String,
    /// CK+: the sequence folder; manifest: the expression.
    label: String,
    /// Groups frames into sequences (CK+: the folder; manifest: `sequence`, else the expression).
    sequence: String,
    /// Sort key within the sequence.
    order: i64,
    neutral: bool,
    image: PathBuf,
    landmarks: PathBuf,
}

/// Reads a dataset onto a template `template_size` px across; `progress` draws a bar of images
/// loaded on stderr.
///
/// The layout is detected from `path`:
/// - a `.csv` file, or a folder holding `manifest.csv`: columns `subject, expression, image,
///   landmarks` (found by name; optional `sequence`, `frame`; others ignored), paths relative to the
///   manifest's folder, rows whose expression is `neutral` are the neutrals;
/// - a folder holding `cohn-kanade-images/` and `Landmarks/` (or `cohn-kanade-images/` itself), as CK+
///   is distributed: the first image of each sequence folder is neutral, the rest are expressive and
///   labelled by the sequence folder (a sequence whose first image has no landmarks gives no neutral).
///
/// Images may be grey or colour (luminance, BT.601). Every face is aligned to the template's frame
/// by a similarity fitted on all 66 points; the template is the Procrustes mean of the subjects'
/// neutral shapes.
pub fn load(path: &Path, template_size: usize, progress: bool) -> Result<Dataset, DataError> {
    load_with(path, template_size, None, &[], progress)
}

/// Reads a dataset without the subjects `held_out` (by id), which take no part in anything, the
/// template included, so that a model trained on the rest has never seen them. An id the set does
/// not have is an error (a typo would otherwise hold out nobody).
pub fn load_except(
    path: &Path,
    template_size: usize,
    held_out: &[String],
    progress: bool,
) -> Result<Dataset, DataError> {
    load_with(path, template_size, None, held_out, progress)
}

/// Reads a dataset onto the template of another one (`like`: its mean shape, mesh and size), so
/// that the two sets' subjects can be pooled in one training (e.g. real faces and the project's
/// synthetic ones).
pub fn load_onto(path: &Path, like: &Dataset, progress: bool) -> Result<Dataset, DataError> {
    load_with(
        path,
        like.template_size,
        Some((&like.mean_shape, &like.template.mesh)),
        &[],
        progress,
    )
}

fn load_with(
    path: &Path,
    template_size: usize,
    fixed: Option<(&[Point], &Mesh)>,
    held_out: &[String],
    progress: bool,
) -> Result<Dataset, DataError> {
    if !path.exists() {
        return Err(DataError::Missing {
            path: path.to_path_buf(),
        });
    }
    let mut skipped = Vec::new();
    let entries = if path.is_file() {
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
        {
            scan_manifest(path, &mut skipped)?
        } else {
            return Err(DataError::Layout {
                path: path.to_path_buf(),
            });
        }
    } else if path.join("manifest.csv").is_file() {
        scan_manifest(&path.join("manifest.csv"), &mut skipped)?
    } else if let Some((images, landmarks)) = ck_roots(path) {
        scan_ckplus(&images, &landmarks, &mut skipped)?
    } else {
        return Err(DataError::Layout {
            path: path.to_path_buf(),
        });
    };
    let mut entries = entries;
    if let Some(id) = held_out
        .iter()
        .find(|id| !entries.iter().any(|e| &e.subject == *id))
    {
        return Err(DataError::HeldOut {
            path: path.to_path_buf(),
            id: id.clone(),
        });
    }
    entries.retain(|e| !held_out.contains(&e.subject));
    if entries.is_empty() {
        return Err(match skipped.first() {
            None => DataError::NoImages {
                path: path.to_path_buf(),
            },
            Some((p, why)) => DataError::NoSubjects {
                path: path.to_path_buf(),
                skipped: skipped.len(),
                first: format!("{}: {why}", p.display()),
            },
        });
    }
    let mut d = build(path, entries, skipped, template_size, fixed, progress)?;
    d.summary.held_out = held_out.to_vec();
    Ok(d)
}

/// The changes of a subject's samples relative to its neutral: X_Δ (v×n, shapes) and Y_Δ (d×n,
/// appearance), one column per sample in `s.samples` order.
pub fn subject_deltas(s: &Subject) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = s.samples.len();
    let (v, d) = (s.neutral_shape.len(), s.neutral_appearance.len());
    let x = DMatrix::from_fn(v, n, |r, c| {
        s.samples[c].shape.get(r).copied().unwrap_or(f64::NAN) - s.neutral_shape[r]
    });
    let y = DMatrix::from_fn(d, n, |r, c| {
        f64::from(s.samples[c].appearance.get(r).copied().unwrap_or(f32::NAN))
            - f64::from(s.neutral_appearance[r])
    });
    (x, y)
}

/// Flattens points to x0, y0, x1, y1, …
pub fn flatten(points: &[Point]) -> Vec<f64> {
    points.iter().flat_map(|p| [p[0], p[1]]).collect()
}

/// Groups a flattened shape back into points.
pub fn unflatten(values: &[f64]) -> Vec<Point> {
    values.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

// ---------------------------------------------------------------------------------------------
// Layouts

/// The child of `dir` whose name matches `name` ignoring case.
fn child_dir(dir: &Path, name: &str) -> Option<PathBuf> {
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
fn ck_roots(path: &Path) -> Option<(PathBuf, PathBuf)> {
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
fn sorted_children(dir: &Path, want_dirs: bool) -> Result<Vec<PathBuf>, DataError> {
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

fn is_image(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
        ["png", "jpg", "jpeg"]
            .iter()
            .any(|x| e.eq_ignore_ascii_case(x))
    })
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn scan_ckplus(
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

fn scan_manifest(
    manifest: &Path,
    skipped: &mut Vec<(PathBuf, String)>,
) -> Result<Vec<Entry>, DataError> {
    let base = manifest.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for row in super::manifest::read(manifest)? {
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

// ---------------------------------------------------------------------------------------------
// Normalization

/// The Procrustes mean of shapes: each aligned (similarity, all points) to the current mean, averaged,
/// and the mean put back in the reference's frame, three times, starting from `reference`.
fn procrustes_mean(shapes: &[Vec<Point>], reference: &[Point]) -> Option<Vec<Point>> {
    let mut mean = reference.to_vec();
    for _ in 0..3 {
        let mut acc = vec![[0.0; 2]; reference.len()];
        let mut n = 0usize;
        for s in shapes {
            if let Some(sim) = Similarity::fit(s, &mean, None) {
                for (a, p) in acc.iter_mut().zip(sim.apply_all(s)) {
                    a[0] += p[0];
                    a[1] += p[1];
                }
                n += 1;
            }
        }
        if n == 0 {
            return None;
        }
        let avg: Vec<Point> = acc
            .iter()
            .map(|a| [a[0] / n as f64, a[1] / n as f64])
            .collect();
        // Without re-anchoring, the mean's scale and rotation would drift between rounds.
        mean = Similarity::fit(&avg, reference, None)?.apply_all(&avg);
    }
    Some(mean)
}

/// The mesh of the mean neutral shape (its mouth closed; see [`Mesh::of_neutral`]).
fn mesh_of_mean(mean: &[Point]) -> Result<Mesh, crate::geometry::GeometryError> {
    Mesh::of_neutral(mean)
}

/// The face's landmarks in the template's frame.
fn to_template(template: &Template, points: &[Point]) -> Option<Vec<Point>> {
    Similarity::fit(points, &template.shape, None).map(|s| s.apply_all(points))
}

/// Image luminance on a 0..255 scale (BT.601 weights for colour).
pub fn luma_of(img: &image::DynamicImage) -> GrayF32 {
    luminance(img.clone())
}

/// Image luminance on a 0..255 scale (BT.601 weights for colour).
fn luminance(img: image::DynamicImage) -> GrayF32 {
    use image::DynamicImage as D;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f32> = match img {
        D::ImageLuma8(g) => g.into_raw().into_iter().map(f32::from).collect(),
        D::ImageLuma16(g) => g
            .into_raw()
            .into_iter()
            .map(|v| f32::from(v) / 257.0)
            .collect(),
        D::ImageLumaA8(g) => g.pixels().map(|p| f32::from(p[0])).collect(),
        other => other
            .to_rgb8()
            .pixels()
            .map(|p| 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
            .collect(),
    };
    GrayF32 {
        width: w,
        height: h,
        data,
    }
}

/// Decodes one image and warps its luminance onto the template.
fn read_appearance(
    template: &Template,
    image: &Path,
    points: &[Point],
) -> Result<Vec<f32>, String> {
    let img = image::open(image).map_err(|e| format!("cannot decode image: {e}"))?;
    let grey = luminance(img);
    let bb = crate::geometry::BBox::of(points).ok_or("landmarks not finite")?;
    if bb.x1 < 0.0 || bb.y1 < 0.0 || bb.x0 >= grey.width as f64 || bb.y0 >= grey.height as f64 {
        return Err(format!(
            "landmarks lie outside the {}x{} image",
            grey.width, grey.height
        ));
    }
    let mut out = vec![0.0f32; template.d()];
    template.warp_from(&grey, points, &mut out);
    Ok(out)
}

fn progress_bar(len: usize) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len as u64);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} images ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    pb.set_message("loading");
    pb
}

/// Decodes `jobs` (entry index, points) on the machine's cores; results in `jobs` order.
fn decode_all(
    template: &Template,
    entries: &[Entry],
    jobs: &[(usize, Vec<Point>)],
    progress: bool,
) -> Vec<Result<Vec<f32>, String>> {
    let bar = progress.then(|| progress_bar(jobs.len()));
    let threads = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .clamp(1, 8)
        .min(jobs.len().max(1));
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<Result<Vec<f32>, String>>> = vec![None; jobs.len()];
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some((i, pts)) = jobs.get(k) else {
                            break;
                        };
                        mine.push((k, read_appearance(template, &entries[*i].image, pts)));
                        if let Some(pb) = &bar {
                            pb.inc(1);
                        }
                    }
                    mine
                })
            })
            .collect();
        for h in handles {
            // A panicking decoder leaves its jobs as None, reported below as skips.
            if let Ok(mine) = h.join() {
                for (k, r) in mine {
                    results[k] = Some(r);
                }
            }
        }
    });
    if let Some(pb) = bar {
        pb.finish_and_clear();
    }
    results
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err("image decoder failed".into())))
        .collect()
}

fn build(
    path: &Path,
    entries: Vec<Entry>,
    mut skipped: Vec<(PathBuf, String)>,
    template_size: usize,
    fixed: Option<(&[Point], &Mesh)>,
    progress: bool,
) -> Result<Dataset, DataError> {
    // Pass 1: landmarks.
    let mut points: Vec<Option<Vec<Point>>> = Vec::with_capacity(entries.len());
    for e in &entries {
        // By content: CK+ text, .pts, or an OpenFace CSV.
        match crate::landmarks::read_shape(&e.landmarks) {
            Ok(p) if p.len() == crate::N_POINTS => points.push(Some(p)),
            Ok(p) => {
                skipped.push((e.image.clone(), format!("{} points, expected 66", p.len())));
                points.push(None);
            }
            Err(err) => {
                skipped.push((e.image.clone(), err.to_string()));
                points.push(None);
            }
        }
    }

    // Subjects in order of first appearance; each needs a neutral with landmarks.
    let mut order: Vec<String> = Vec::new();
    let mut members: HashMap<String, Vec<usize>> = HashMap::new();
    for (i, e) in entries.iter().enumerate() {
        if points[i].is_none() {
            continue;
        }
        members
            .entry(e.subject.clone())
            .or_insert_with(|| {
                order.push(e.subject.clone());
                Vec::new()
            })
            .push(i);
    }
    let reference = neutral_66();
    let mut subject_neutrals: Vec<Vec<Point>> = Vec::new();
    let mut kept: Vec<String> = Vec::new();
    for s in &order {
        let idx = &members[s];
        let neutral: Vec<Vec<Point>> = idx
            .iter()
            .filter(|&&i| entries[i].neutral)
            .filter_map(|&i| points[i].clone())
            .collect();
        if neutral.is_empty() {
            skipped.push((
                entries[idx[0]].image.clone(),
                format!(
                    "subject {s}: no neutral image ({} images skipped with it)",
                    idx.len()
                ),
            ));
            continue;
        }
        // The subject's neutrals in one frame (poses differ between sequences), then averaged.
        if let Some(m) = procrustes_mean(&neutral, &reference) {
            subject_neutrals.push(m);
            kept.push(s.clone());
        } else {
            skipped.push((
                entries[idx[0]].image.clone(),
                format!("subject {s}: degenerate neutral landmarks"),
            ));
        }
    }
    if kept.is_empty() {
        return Err(DataError::NoSubjects {
            path: path.to_path_buf(),
            skipped: skipped.len(),
            first: skipped
                .first()
                .map(|(p, why)| format!("{}: {why}", p.display()))
                .unwrap_or_default(),
        });
    }

    // The template: the Procrustes mean of the subjects' neutrals.
    let template_err = |message: String| DataError::Template {
        path: path.to_path_buf(),
        message,
    };
    let (mean, mesh) = match fixed {
        Some((shape, mesh)) => (shape.to_vec(), mesh.clone()),
        None => {
            let mean = procrustes_mean(&subject_neutrals, &reference)
                .ok_or_else(|| template_err("the neutral shapes cannot be aligned".into()))?;
            let mesh = mesh_of_mean(&mean).map_err(|e| template_err(e.to_string()))?;
            (mean, mesh)
        }
    };
    let template =
        Template::new(&mean, &mesh, template_size).map_err(|e| template_err(e.to_string()))?;

    // Pass 2: images, only those of kept subjects.
    let jobs: Vec<(usize, Vec<Point>)> = kept
        .iter()
        .flat_map(|s| members[s].iter())
        .filter_map(|&i| points[i].take().map(|p| (i, p)))
        .collect();
    let appearances = decode_all(&template, &entries, &jobs, progress);

    let mut by_entry: HashMap<usize, Sample> = HashMap::with_capacity(jobs.len());
    for ((i, pts), app) in jobs.iter().zip(appearances) {
        let e = &entries[*i];
        let shape = match (app, to_template(&template, pts)) {
            (Err(why), _) => {
                skipped.push((e.image.clone(), why));
                continue;
            }
            (Ok(_), None) => {
                skipped.push((e.image.clone(), "degenerate landmarks".into()));
                continue;
            }
            (Ok(a), Some(s)) => (a, s),
        };
        by_entry.insert(
            *i,
            Sample {
                shape: flatten(&shape.1),
                appearance: shape.0,
                image: e.image.clone(),
            },
        );
    }

    let mut summary = ReadSummary::default();
    let mut subjects = Vec::with_capacity(kept.len());
    for s in &kept {
        let mut idx: Vec<usize> = members[s]
            .iter()
            .copied()
            .filter(|i| by_entry.contains_key(i))
            .collect();
        idx.sort_by(|&a, &b| {
            (&entries[a].sequence, entries[a].order).cmp(&(&entries[b].sequence, entries[b].order))
        });
        let (neu, exp): (Vec<usize>, Vec<usize>) = idx.iter().partition(|&&i| entries[i].neutral);
        if neu.is_empty() {
            skipped.push((
                entries[members[s][0]].image.clone(),
                format!("subject {s}: no readable neutral image"),
            ));
            continue;
        }
        let mut take = |i: usize| by_entry.remove(&i);
        let neutrals: Vec<Sample> = neu.iter().filter_map(|&i| take(i)).collect();
        let labels: Vec<String> = exp.iter().map(|&i| entries[i].label.clone()).collect();
        let samples: Vec<Sample> = exp.iter().filter_map(|&i| take(i)).collect();
        let mut sequences: Vec<&str> = idx.iter().map(|&i| entries[i].sequence.as_str()).collect();
        sequences.sort_unstable();
        sequences.dedup();
        summary.sequences += sequences.len();
        summary.images += neutrals.len() + samples.len();
        subjects.push(Subject {
            id: s.clone(),
            neutral_shape: mean_of(neutrals.iter().map(|n| n.shape.as_slice())),
            neutral_appearance: mean_of(neutrals.iter().map(|n| n.appearance.as_slice())),
            neutrals,
            samples,
            labels,
        });
    }
    summary.subjects = subjects.len();
    summary.skipped = skipped;
    if subjects.is_empty() {
        return Err(DataError::NoSubjects {
            path: path.to_path_buf(),
            skipped: summary.skipped.len(),
            first: summary
                .skipped
                .first()
                .map(|(p, why)| format!("{}: {why}", p.display()))
                .unwrap_or_default(),
        });
    }
    Ok(Dataset {
        template,
        mean_shape: mean,
        template_size,
        subjects,
        summary,
    })
}

/// The element-wise mean of equally long vectors, accumulated in f64.
fn mean_of<'a, T>(rows: impl Iterator<Item = &'a [T]>) -> Vec<T>
where
    T: Copy + Into<f64> + FromF64 + 'a,
{
    let mut acc: Vec<f64> = Vec::new();
    let mut n = 0usize;
    for r in rows {
        if acc.is_empty() {
            acc.resize(r.len(), 0.0);
        }
        for (a, &v) in acc.iter_mut().zip(r) {
            *a += v.into();
        }
        n += 1;
    }
    acc.into_iter()
        .map(|a| T::from_f64(a / n.max(1) as f64))
        .collect()
}

trait FromF64 {
    fn from_f64(v: f64) -> Self;
}

impl FromF64 for f64 {
    fn from_f64(v: f64) -> f64 {
        v
    }
}

impl FromF64 for f32 {
    fn from_f64(v: f64) -> f32 {
        v as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::dataset::{write_ck_dataset_with, CkSpec};
    use crate::synth::{landmarks66, render, Expression, Identity, Pose};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn tiny_ck(dir: &Path, colour_fraction: f64) {
        let spec = CkSpec {
            subjects: 3,
            seed: 7,
            width: 320,
            height: 245,
            sequences: (2, 2),
            frames: (4, 4),
            colour_fraction,
        };
        let w = write_ck_dataset_with(dir, &spec, false).expect("write tiny CK+ set");
        assert_eq!((w.subjects, w.sequences, w.images), (3, 6, 24));
    }

    fn rms(a: &[f64], b: &[f64]) -> f64 {
        let ss: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
        (ss / (a.len() / 2).max(1) as f64).sqrt()
    }

    fn mean_abs(a: &[f32], b: &[f32]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| f64::from((x - y).abs()))
            .sum::<f64>()
            / a.len().max(1) as f64
    }

    #[test]
    fn ck_layout_round_trip() {
        let dir = tempfile::tempdir().expect("tempdir");
        tiny_ck(dir.path(), 0.5);
        // The set mixes grey and colour PNGs, as CK+ does.
        let kinds: Vec<bool> = ["S001", "S002", "S003"]
            .iter()
            .map(|s| {
                let p = dir
                    .path()
                    .join(format!("cohn-kanade-images/{s}/001/{s}_001_00000001.png"));
                image::open(&p).expect("png").color().has_color()
            })
            .collect();
        assert!(kinds.contains(&true) && kinds.contains(&false), "{kinds:?}");

        let ds = load(dir.path(), 64, false).expect("load");
        let s = &ds.summary;
        assert_eq!((s.subjects, s.sequences, s.images), (3, 6, 24));
        assert!(s.skipped.is_empty(), "{:?}", s.skipped);
        let d = ds.template.d();
        assert!(d > 1000, "d = {d}");
        for sub in &ds.subjects {
            assert_eq!(sub.neutrals.len(), 2);
            assert_eq!(sub.samples.len(), 6);
            assert_eq!(sub.labels, ["001", "001", "001", "002", "002", "002"]);
            for n in &sub.neutrals {
                assert!(
                    name_of(&n.image).ends_with("_00000001.png"),
                    "{:?}",
                    n.image
                );
            }
            for smp in sub.samples.iter().chain(&sub.neutrals) {
                assert_eq!(smp.shape.len(), 132);
                assert_eq!(smp.appearance.len(), d);
                assert!(smp.appearance.iter().all(|v| (0.0..=255.0).contains(v)));
            }
            // The two first frames show the same face at different poses: after the alignment the
            // shapes agree to the precision of the files (8 significant digits), the appearances to
            // the resampling error.
            let (a, b) = (&sub.neutrals[0], &sub.neutrals[1]);
            assert!(
                rms(&a.shape, &b.shape) < 1e-3,
                "{}",
                rms(&a.shape, &b.shape)
            );
            let same = mean_abs(&a.appearance, &b.appearance);
            assert!(same < 3.0, "neutral vs neutral: {same} grey levels");
            // The neutral is their mean.
            for k in 0..132 {
                assert!((sub.neutral_shape[k] - 0.5 * (a.shape[k] + b.shape[k])).abs() < 1e-9);
            }
            // Along a sequence (one pose, so no resampling differences) the change from its first
            // frame grows with the onset.
            for (j, first) in sub.neutrals.iter().enumerate() {
                let e: Vec<f64> = (0..3)
                    .map(|k| mean_abs(&sub.samples[3 * j + k].appearance, &first.appearance))
                    .collect();
                assert!(
                    e[0] < e[1] && e[1] < e[2] && e[2] > 0.1,
                    "{} seq {j}: {e:?}",
                    sub.id
                );
            }
        }
        // Shapes are in the template's frame: their mean is the template shape.
        let mut mean = vec![0.0; 132];
        for sub in &ds.subjects {
            for (m, v) in mean.iter_mut().zip(&sub.neutral_shape) {
                *m += v / ds.subjects.len() as f64;
            }
        }
        let t = flatten(&ds.template.shape);
        // (Procrustes alignment shrinks the mean slightly; 0.2 px is 0.3% of the face.)
        assert!(rms(&mean, &t) < 0.2, "rms {} px", rms(&mean, &t));
        // ... and the face is about 64 px across.
        let bb = crate::geometry::BBox::of(&unflatten(&mean)).expect("box");
        assert!((bb.width().max(bb.height()) - 64.0).abs() < 1.0);
    }

    #[test]
    fn deltas_are_relative_to_the_neutral() {
        let dir = tempfile::tempdir().expect("tempdir");
        tiny_ck(dir.path(), 0.0);
        let ds = load(&dir.path().join("cohn-kanade-images"), 48, false).expect("load");
        let sub = &ds.subjects[0];
        let (x, y) = subject_deltas(sub);
        assert_eq!(x.shape(), (132, 6));
        assert_eq!(y.shape(), (ds.template.d(), 6));
        for c in 0..6 {
            for r in [0, 61, 131] {
                assert_eq!(x[(r, c)], sub.samples[c].shape[r] - sub.neutral_shape[r]);
            }
        }
        // The neutral frames' own deltas: zero for a single neutral, summing to zero for two.
        let mut own = sub.clone();
        own.samples = own.neutrals.clone();
        let (xn, yn) = subject_deltas(&own);
        let row_sums_x = xn.column_sum();
        let row_sums_y = yn.column_sum();
        assert!(row_sums_x.amax() < 1e-9, "{}", row_sums_x.amax());
        assert!(row_sums_y.amax() < 1e-3, "{}", row_sums_y.amax());
        own.neutral_shape = own.neutrals[0].shape.clone();
        own.neutral_appearance = own.neutrals[0].appearance.clone();
        own.samples.truncate(1);
        let (x1, y1) = subject_deltas(&own);
        assert_eq!((x1.amax(), y1.amax()), (0.0, 0.0));
    }

    fn face_photo(dir: &Path, name: &str, id: &Identity, ex: &Expression) -> Vec<Point> {
        let pose = Pose::framing(160, 150);
        render(id, ex, &pose, 160, 150)
            .save(dir.join(name))
            .expect("save photo");
        landmarks66(id, ex, &pose)
    }

    #[test]
    fn manifest_skips_with_reasons() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let smile = Expression {
            smile: 1.0,
            ..Default::default()
        };
        for s in ["a", "b", "c"] {
            let id = Identity::random(&mut rng);
            for (e, ex) in [("neutral", Expression::default()), ("smile", smile)] {
                let pts = face_photo(p, &format!("{s}_{e}.jpg"), &id, &ex);
                crate::landmarks::write_pts(&p.join(format!("{s}_{e}.pts")), &pts).expect("pts");
            }
        }
        // A landmark file with 10 points.
        let ten: String = (0..10).map(|i| format!("{i} {i}\n")).collect();
        std::fs::write(
            p.join("bad.pts"),
            format!("version: 1\nn_points: 10\n{{\n{ten}}}\n"),
        )
        .expect("write");
        let manifest = "subject,expression,image,landmarks,age\n\
                        a,neutral,a_neutral.jpg,a_neutral.pts,30\n\
                        a,smile,a_smile.jpg,a_smile.pts,30\n\
                        a,frown,a_frown.jpg,a_smile.pts,30\n\
                        \n\
                        b,neutral,b_neutral.jpg,b_neutral.pts,41\n\
                        b,smile,b_smile.jpg,bad.pts,41\n\
                        b,smile,\"b_smile.jpg\",b_smile.pts,41\n\
                        c,smile,c_smile.jpg,c_smile.pts,52\n";
        std::fs::write(p.join("manifest.csv"), manifest).expect("write manifest");
        let ds = load(p, 48, false).expect("load");
        let s = &ds.summary;
        assert_eq!((s.subjects, s.sequences, s.images), (2, 4, 4));
        assert_eq!(ds.subjects[0].id, "a");
        assert_eq!(ds.subjects[1].labels, ["smile"]);
        let reasons: Vec<String> = s
            .skipped
            .iter()
            .map(|(f, why)| format!("{} | {why}", name_of(f)))
            .collect();
        assert_eq!(reasons.len(), 3, "{reasons:#?}");
        assert!(reasons[0].starts_with("a_frown.jpg") && reasons[0].contains("line 4"));
        assert!(reasons[0].contains("not found"), "{}", reasons[0]);
        assert!(reasons[1].starts_with("b_smile.jpg") && reasons[1].contains("n_points 10"));
        assert!(reasons[2].starts_with("c_smile.jpg") && reasons[2].contains("no neutral"));
        // Given as the .csv path itself, the same set.
        let again = load(&p.join("manifest.csv"), 48, false).expect("load csv");
        assert_eq!(again.summary.images, 4);

        // A malformed manifest is an error naming the line.
        std::fs::write(
            p.join("broken.csv"),
            "subject,expression,image,landmarks\na,neutral,a_neutral.jpg\n",
        )
        .expect("write");
        let e = load(&p.join("broken.csv"), 48, false).err().expect("error");
        assert!(matches!(e, DataError::Manifest { line: 2, .. }), "{e}");
        std::fs::write(p.join("nocol.csv"), "subject,image,landmarks\n").expect("write");
        let e = load(&p.join("nocol.csv"), 48, false).err().expect("error");
        assert!(
            e.to_string().contains("line 1: no column 'expression'"),
            "{e}"
        );
        std::fs::write(
            p.join("frames.csv"),
            "subject,expression,image,landmarks,frame\na,neutral,a_neutral.jpg,a_neutral.pts,x\n",
        )
        .expect("write");
        let e = load(&p.join("frames.csv"), 48, false).err().expect("error");
        assert!(e.to_string().contains("line 2: frame 'x'"), "{e}");
    }

    #[test]
    fn unreadable_sets_are_errors() {
        let dir = tempfile::tempdir().expect("tempdir");
        let e = load(&dir.path().join("nope"), 48, false)
            .err()
            .expect("error");
        assert!(matches!(e, DataError::Missing { .. }), "{e}");
        let e = load(dir.path(), 48, false).err().expect("error");
        assert!(matches!(e, DataError::Layout { .. }), "{e}");
        std::fs::create_dir_all(dir.path().join("cohn-kanade-images/S001/001")).expect("mkdir");
        std::fs::create_dir_all(dir.path().join("Landmarks")).expect("mkdir");
        let e = load(dir.path(), 48, false).err().expect("error");
        assert!(matches!(e, DataError::NoImages { .. }), "{e}");
        // Images whose landmark files are all missing: skipped, and then no subject is left.
        let img = image::GrayImage::new(8, 8);
        img.save(
            dir.path()
                .join("cohn-kanade-images/S001/001/S001_001_00000001.png"),
        )
        .expect("png");
        let e = load(dir.path(), 48, false).err().expect("error");
        assert!(
            matches!(e, DataError::NoSubjects { .. }) && e.to_string().contains("no landmark file"),
            "{e}"
        );
    }

    #[test]
    fn colour_is_bt601_luminance() {
        let img = image::RgbImage::from_fn(3, 1, |x, _| match x {
            0 => image::Rgb([255, 0, 0]),
            1 => image::Rgb([0, 255, 0]),
            _ => image::Rgb([0, 0, 255]),
        });
        let g = luminance(image::DynamicImage::ImageRgb8(img));
        let want = [0.299 * 255.0, 0.587 * 255.0, 0.114 * 255.0];
        for (v, w) in g.data.iter().zip(want) {
            assert!((f64::from(*v) - w).abs() < 1e-3);
        }
        let g16 = luminance(image::DynamicImage::ImageLuma16(
            image::ImageBuffer::from_raw(1, 1, vec![65535u16]).expect("buffer"),
        ));
        assert_eq!(g16.data, [255.0]);
    }

    fn london(test: &str) -> Option<PathBuf> {
        crate::test_env::shared_data(test, "london/manifest.csv")
            .and_then(|p| p.parent().map(Path::to_path_buf))
    }

    #[test]
    fn london_manifest() {
        let Some(p) = london("london_manifest") else {
            return;
        };
        let t0 = std::time::Instant::now();
        let ds = load(&p, 100, false).expect("load London");
        let secs = t0.elapsed().as_secs_f64();
        eprintln!(
            "London: {} subjects, {} images, d = {} ({}x{} template), {:.2} s, skipped {:?}",
            ds.summary.subjects,
            ds.summary.images,
            ds.template.d(),
            ds.template.width,
            ds.template.height,
            secs,
            ds.summary.skipped
        );
        assert_eq!(ds.summary.subjects, 102);
        assert_eq!(ds.summary.images, 204);
        for s in &ds.subjects {
            assert_eq!(s.samples.len(), 1, "subject {}", s.id);
            assert_eq!(s.labels, ["smile"]);
            let m = s
                .neutral_appearance
                .iter()
                .map(|&v| f64::from(v))
                .sum::<f64>()
                / s.neutral_appearance.len() as f64;
            // A face, not a black or blown-out frame.
            assert!((30.0..230.0).contains(&m), "subject {}: mean {m}", s.id);
        }
    }
}
