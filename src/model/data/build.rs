//! The two passes that make a [`Dataset`] from the scanned entries: every landmark file first (small
//! text) and the template from the subjects' neutrals, then the images, decoded and reduced on the
//! template; with the per-subject means of the samples.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::normalize::{decode_all, mesh_of_mean, procrustes_mean, to_template};
use super::{flatten, DataError, Dataset, Entry, ReadSummary, Sample, Subject};
use crate::appearance::Template;
use crate::geometry::{reference::neutral_66, Mesh};
use crate::Point;

pub(super) fn build(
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
pub(super) fn mean_of<'a, T>(rows: impl Iterator<Item = &'a [T]>) -> Vec<T>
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

pub(super) trait FromF64 {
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
