//! The measurements behind docs/appearance-model.md: why Personal does not beat Generic on the
//! London set (one smile a person) and what the paper's method allows to try. Measurements, not
//! tests (they were `#[ignore]`d tests that only printed; issue 21): minutes each, on the real data
//! (`../shared/data/london`). Run one by name, or all with no name:
//!
//! ```text
//! cargo run --release --example appearance_study -- diagnose
//! ```
//!
//! Names: diagnose, sweep, ridges, personal_at_ridge_10, photometric_and_template,
//! synthetic_examples, oracle_and_region_weighting.
//!
//! All figures are pooled RAE (Σ|y − ŷ| / Σ|y − y_neu| over the test half's images) on random half
//! splits by subject, mean over splits, with the hyper-parameters fixed per line (no
//! cross-validation inside, so the lines compare settings, not the selection of them).

use std::path::{Path, PathBuf};

use fat::model::data::{self, Dataset};
use fat::model::regress::LowRank;
use fat::model::train::{fit, fit_generic, Hyper, Prepared};
use rand::seq::SliceRandom;
use rand::SeedableRng;

fn london() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/london");
    if p.join("manifest.csv").is_file() {
        Some(p)
    } else {
        eprintln!("appearance_study: {} is not there", p.display());
        None
    }
}

fn splits(p: usize, repeats: usize, seed: u64) -> Vec<(Vec<usize>, Vec<usize>)> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..repeats)
        .map(|_| {
            let mut idx: Vec<usize> = (0..p).collect();
            idx.shuffle(&mut rng);
            let (a, b) = idx.split_at(p / 2);
            (a.to_vec(), b.to_vec())
        })
        .collect()
}

/// Σ|y − y_neu − ŷ| and Σ|y − y_neu| over a subject's samples (`truth` is the raw set).
fn errors(truth: &Dataset, t: usize, reg: &LowRank) -> (f64, f64) {
    let s = &truth.subjects[t];
    let mut pred = vec![0.0; s.neutral_appearance.len()];
    let (mut num, mut den) = (0.0, 0.0);
    for sample in &s.samples {
        let dx: Vec<f64> = sample
            .shape
            .iter()
            .zip(&s.neutral_shape)
            .map(|(a, b)| a - b)
            .collect();
        reg.predict(&dx, &mut pred).unwrap();
        for ((y, n), p) in sample
            .appearance
            .iter()
            .zip(&s.neutral_appearance)
            .zip(&pred)
        {
            let delta = f64::from(*y) - f64::from(*n);
            num += (delta - p).abs();
            den += delta.abs();
        }
    }
    (num, den)
}

struct Scores {
    generic: Vec<f64>,
    personal: Vec<f64>,
}

impl Scores {
    fn line(&self, label: &str) {
        let m = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let sd = |v: &[f64]| {
            let mu = m(v);
            (v.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64).sqrt()
        };
        eprintln!(
            "{label:<58} generic {:.3} ± {:.3}   personal {:.3} ± {:.3}",
            m(&self.generic),
            sd(&self.generic),
            m(&self.personal),
            sd(&self.personal)
        );
    }
}

/// Fits on each split's training half of `train_set` (plus `extra` subjects of the same set, always
/// in training) and scores on the test half of `truth` (the same subjects, unmodified).
fn score(
    train_set: &Prepared,
    truth: &Dataset,
    truth_prep: &Prepared,
    splits: &[(Vec<usize>, Vec<usize>)],
    extra: &[usize],
    h: Hyper,
    personal: bool,
) -> Scores {
    let mut out = Scores {
        generic: Vec::new(),
        personal: Vec::new(),
    };
    for (train, test) in splits {
        let mut idx = train.clone();
        idx.extend_from_slice(extra);
        let (g, f) = if personal {
            let f = fit(train_set, &idx, h, &mut |_, _| {}).unwrap();
            (f.generic.clone(), Some(f))
        } else {
            (fit_generic(train_set, &idx, h.rank, h.ridge), None)
        };
        let (mut ng, mut np, mut den) = (0.0, 0.0, 0.0);
        for &t in test {
            let (e, d) = errors(truth, t, &g);
            ng += e;
            den += d;
            if let Some(f) = &f {
                let reg = f
                    .personalize(
                        &truth_prep.shape_features[t],
                        &truth_prep.appearance_features[t],
                    )
                    .unwrap();
                np += errors(truth, t, &reg).0;
            }
        }
        out.generic.push(ng / den);
        if f.is_some() {
            out.personal.push(np / den);
        }
    }
    out
}

fn base() -> Hyper {
    Hyper {
        rank: 5,
        ridge: 1.0,
        personal_ridge: 1e5,
        shape_bandwidth: 2.0,
        appearance_bandwidth: 1.0,
        iterations: 15,
    }
}

/// How much of the direct warp's error is a global change of the photo's brightness and contrast
/// between the neutral and the smiling photo (which no expression model can predict), and how the
/// error is spread over the face.
fn diagnose() {
    let Some(path) = london() else { return };
    let d = data::load(&path, 112, false).unwrap();
    let (mut den, mut off, mut aff) = (0.0, 0.0, 0.0);
    let mut means = Vec::new();
    for s in &d.subjects {
        for sample in &s.samples {
            let y: Vec<f64> = sample.appearance.iter().map(|&v| f64::from(v)).collect();
            let n: Vec<f64> = s.neutral_appearance.iter().map(|&v| f64::from(v)).collect();
            let k = y.len() as f64;
            let dm = y.iter().zip(&n).map(|(a, b)| a - b).sum::<f64>() / k;
            means.push(dm);
            let (my, mn) = (y.iter().sum::<f64>() / k, n.iter().sum::<f64>() / k);
            let cov: f64 = y.iter().zip(&n).map(|(a, b)| (a - my) * (b - mn)).sum();
            let var: f64 = n.iter().map(|b| (b - mn).powi(2)).sum();
            let gain = cov / var;
            for (a, b) in y.iter().zip(&n) {
                den += (a - b).abs();
                off += (a - b - dm).abs();
                aff += (a - (my + gain * (b - mn))).abs();
            }
        }
    }
    means.sort_by(f64::total_cmp);
    let q = |f: f64| means[((means.len() - 1) as f64 * f) as usize];
    eprintln!(
        "mean brightness change smile − neutral: median {:.2}, 10% {:.2}, 90% {:.2} grey levels",
        q(0.5),
        q(0.1),
        q(0.9)
    );
    eprintln!(
        "direct warp RAE after removing each photo's global offset: {:.3}; offset and gain: {:.3}",
        off / den,
        aff / den
    );
}

/// Generic's rank and ridge, and Personal's factor ridge and bandwidths (10 splits).
fn sweep() {
    let Some(path) = london() else { return };
    let d = data::load(&path, 112, false).unwrap();
    let prep = Prepared::new(&d);
    let sp = splits(d.subjects.len(), 10, 1);
    for rank in [1, 2, 3, 5, 10] {
        for ridge in [0.1, 1.0, 10.0] {
            let h = Hyper {
                rank,
                ridge,
                ..base()
            };
            score(&prep, &d, &prep, &sp, &[], h, false)
                .line(&format!("generic rank {rank} ridge {ridge}"));
        }
    }
    for pr in [1e2, 1e3, 1e4, 1e5, 1e6] {
        let h = Hyper {
            personal_ridge: pr,
            ..base()
        };
        score(&prep, &d, &prep, &sp, &[], h, true)
            .line(&format!("personal factor ridge {pr:e} (bw 2, 1)"));
    }
    for (bx, by) in [
        (f64::INFINITY, 1.0),
        (2.0, f64::INFINITY),
        (4.0, 4.0),
        (1.0, 1.0),
    ] {
        for pr in [1e3, 1e5] {
            let h = Hyper {
                personal_ridge: pr,
                shape_bandwidth: bx,
                appearance_bandwidth: by,
                ..base()
            };
            score(&prep, &d, &prep, &sp, &[], h, true)
                .line(&format!("personal bw {bx} {by} factor ridge {pr:e}"));
        }
    }
}

/// Larger ridges than the default grid (Generic, then Personal at the best of them).
fn ridges() {
    let Some(path) = london() else { return };
    let d = data::load(&path, 112, false).unwrap();
    let prep = Prepared::new(&d);
    let sp = splits(d.subjects.len(), 10, 1);
    for rank in [1, 3, 5, 10] {
        for ridge in [30.0, 100.0, 300.0, 1000.0] {
            let h = Hyper {
                rank,
                ridge,
                ..base()
            };
            score(&prep, &d, &prep, &sp, &[], h, false)
                .line(&format!("generic rank {rank} ridge {ridge}"));
        }
    }
}

/// Personal at Generic's best ridge (10): bandwidths and factor ridges (5 splits).
fn personal_at_ridge_10() {
    let Some(path) = london() else { return };
    let d = data::load(&path, 112, false).unwrap();
    let prep = Prepared::new(&d);
    let sp = splits(d.subjects.len(), 5, 1);
    let inf = f64::INFINITY;
    for (bx, by, pr) in [
        (2.0, 1.0, 1e3),
        (2.0, 1.0, 1e5),
        (2.0, inf, 1e5),
        (2.0, inf, 1e4),
        (inf, 1.0, 1e5),
        (4.0, inf, 1e5),
    ] {
        let h = Hyper {
            ridge: 10.0,
            personal_ridge: pr,
            shape_bandwidth: bx,
            appearance_bandwidth: by,
            ..base()
        };
        score(&prep, &d, &prep, &sp, &[], h, true).line(&format!(
            "personal ridge 10 bw {bx} {by} factor ridge {pr:e}"
        ));
    }
}

/// Each smiling photo's global brightness change removed before training (the test truth stays the
/// raw photo), and the template's size.
fn photometric_and_template() {
    let Some(path) = london() else { return };
    for size in [64, 80, 112] {
        let d = data::load(&path, size, false).unwrap();
        let prep = Prepared::new(&d);
        let sp = splits(d.subjects.len(), 10, 1);
        let h = Hyper {
            ridge: 100.0,
            ..base()
        };
        score(&prep, &d, &prep, &sp, &[], h, false)
            .line(&format!("template {size}: generic ridge 100"));
        if size != 112 {
            continue;
        }
        let mut n = data::load(&path, size, false).unwrap();
        for s in &mut n.subjects {
            for sample in &mut s.samples {
                let k = sample.appearance.len() as f64;
                let off = sample
                    .appearance
                    .iter()
                    .zip(&s.neutral_appearance)
                    .map(|(a, b)| f64::from(*a) - f64::from(*b))
                    .sum::<f64>()
                    / k;
                sample.appearance.iter_mut().for_each(|v| *v -= off as f32);
            }
        }
        let nprep = Prepared::new(&n);
        for ridge in [10.0, 100.0] {
            let h = Hyper { ridge, ..base() };
            score(&nprep, &d, &prep, &sp, &[], h, false).line(&format!(
                "offset removed in training: generic ridge {ridge} (raw truth)"
            ));
            score(&nprep, &n, &prep, &sp, &[], h, false).line(&format!(
                "offset removed in training: generic ridge {ridge} (truth offset removed)"
            ));
        }
    }
}

/// More examples a person: the project's synthetic faces (many frames of several expressions each)
/// added to every training half, on the London template; tested on London's test halves.
fn synthetic_examples() {
    let Some(path) = london() else { return };
    let d = data::load(&path, 112, false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let spec = fat::synth::dataset::CkSpec {
        subjects: 40,
        seed: 21,
        width: 480,
        height: 368,
        sequences: (3, 4),
        frames: (6, 8),
        colour_fraction: 0.25,
    };
    fat::synth::dataset::write_ck_dataset_with(dir.path(), &spec, false).unwrap();
    let s = data::load_onto(dir.path(), &d, false).unwrap();
    let p = d.subjects.len();
    let mut both = data::load(&path, 112, false).unwrap();
    both.subjects.extend(s.subjects);
    let prep_both = Prepared::new(&both);
    let prep = Prepared::new(&d);
    let extra: Vec<usize> = (p..both.subjects.len()).collect();
    let sp = splits(p, 10, 1);
    for (bx, by) in [(2.0, 1.0), (2.0, f64::INFINITY)] {
        for pr in [1e3, 1e5] {
            let h = Hyper {
                ridge: 10.0,
                personal_ridge: pr,
                shape_bandwidth: bx,
                appearance_bandwidth: by,
                ..base()
            };
            score(&prep_both, &d, &prep, &sp, &extra, h, true).line(&format!(
                "London + 40 synthetic: bw {bx} {by} factor ridge {pr:e}"
            ));
        }
    }
    // The synthetic faces alone (no London subject in training).
    let only: Vec<(Vec<usize>, Vec<usize>)> =
        sp.iter().map(|(_, t)| (Vec::new(), t.clone())).collect();
    let h = Hyper {
        ridge: 10.0,
        shape_bandwidth: 2.0,
        appearance_bandwidth: f64::INFINITY,
        ..base()
    };
    score(&prep_both, &d, &prep, &only, &extra, h, true).line("40 synthetic only, bw 2 inf");
}

/// How much room personalization has: Generic's prediction scaled by the best scalar for each test
/// subject (an oracle, fitted on the test smile itself), and how that scalar relates to age.
/// Then region weighting: each pixel's prediction scaled by a gain fitted on the training half
/// (two inner folds: fit on one, least-squares gain of the predictions on the other, clamped to
/// [0, 1]).
fn oracle_and_region_weighting() {
    let Some(path) = london() else { return };
    let d = data::load(&path, 112, false).unwrap();
    let prep = Prepared::new(&d);
    let sp = splits(d.subjects.len(), 10, 1);
    let ages: Vec<Option<f64>> = {
        let text = std::fs::read_to_string(path.join("manifest.csv")).unwrap();
        d.subjects
            .iter()
            .map(|s| {
                text.lines()
                    .find(|l| l.starts_with(&format!("{},neutral", s.id)))
                    .and_then(|l| l.split(',').nth(4))
                    .and_then(|a| a.parse().ok())
            })
            .collect()
    };
    let (rank, ridge) = (5, 10.0);
    let (mut gen, mut orc, mut reg) = (Vec::new(), Vec::new(), Vec::new());
    let mut gains: Vec<(f64, f64)> = Vec::new();
    let dxs = |t: usize| -> Vec<Vec<f64>> {
        let s = &d.subjects[t];
        s.samples
            .iter()
            .map(|x| {
                x.shape
                    .iter()
                    .zip(&s.neutral_shape)
                    .map(|(a, b)| a - b)
                    .collect()
            })
            .collect()
    };
    let ydelta = |t: usize, j: usize| -> Vec<f64> {
        let s = &d.subjects[t];
        s.samples[j]
            .appearance
            .iter()
            .zip(&s.neutral_appearance)
            .map(|(a, b)| f64::from(*a) - f64::from(*b))
            .collect()
    };
    let dim = d.template.d();
    for (train, test) in &sp {
        let g = fit_generic(&prep, train, rank, ridge);
        // Region weights from two inner folds of the training half.
        let (mut num, mut den2) = (vec![0.0; dim], vec![0.0; dim]);
        let half = train.len() / 2;
        for (a, b) in [
            (&train[..half], &train[half..]),
            (&train[half..], &train[..half]),
        ] {
            let gi = fit_generic(&prep, a, rank, ridge);
            let mut pred = vec![0.0; dim];
            for &t in b {
                for (j, dx) in dxs(t).iter().enumerate() {
                    gi.predict(dx, &mut pred).unwrap();
                    for ((n, q), (p, y)) in num
                        .iter_mut()
                        .zip(den2.iter_mut())
                        .zip(pred.iter().zip(ydelta(t, j)))
                    {
                        *n += p * y;
                        *q += p * p;
                    }
                }
            }
        }
        let w: Vec<f64> = num
            .iter()
            .zip(&den2)
            .map(|(n, q)| {
                if *q > 0.0 {
                    (n / q).clamp(0.0, 1.0)
                } else {
                    0.0
                }
            })
            .collect();
        let (mut eg, mut eo, mut er, mut den) = (0.0, 0.0, 0.0, 0.0);
        let mut pred = vec![0.0; dim];
        for &t in test {
            for (j, dx) in dxs(t).iter().enumerate() {
                g.predict(dx, &mut pred).unwrap();
                let y = ydelta(t, j);
                let a = pred.iter().zip(&y).map(|(p, y)| p * y).sum::<f64>()
                    / pred.iter().map(|p| p * p).sum::<f64>().max(1e-12);
                if let Some(age) = ages[t] {
                    gains.push((age, a));
                }
                for ((p, y), wp) in pred.iter().zip(&y).zip(&w) {
                    den += y.abs();
                    eg += (y - p).abs();
                    eo += (y - a * p).abs();
                    er += (y - wp * p).abs();
                }
            }
        }
        gen.push(eg / den);
        orc.push(eo / den);
        reg.push(er / den);
    }
    let m = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    eprintln!(
        "generic rank {rank} ridge {ridge}: {:.3}; with each test subject's best gain (oracle): {:.3}; \
         region-weighted: {:.3}",
        m(&gen),
        m(&orc),
        m(&reg)
    );
    let n = gains.len() as f64;
    let (ma, mg) = (
        gains.iter().map(|g| g.0).sum::<f64>() / n,
        gains.iter().map(|g| g.1).sum::<f64>() / n,
    );
    let cov = gains.iter().map(|g| (g.0 - ma) * (g.1 - mg)).sum::<f64>();
    let va = gains.iter().map(|g| (g.0 - ma).powi(2)).sum::<f64>();
    let vg = gains.iter().map(|g| (g.1 - mg).powi(2)).sum::<f64>();
    let mut sorted: Vec<f64> = gains.iter().map(|g| g.1).collect();
    sorted.sort_by(f64::total_cmp);
    eprintln!(
        "oracle gains: median {:.2}, 10% {:.2}, 90% {:.2}; correlation with age {:.2}",
        sorted[sorted.len() / 2],
        sorted[sorted.len() / 10],
        sorted[sorted.len() * 9 / 10],
        cov / (va * vg).sqrt()
    );
}

fn main() {
    let studies: [(&str, fn()); 7] = [
        ("diagnose", diagnose),
        ("sweep", sweep),
        ("ridges", ridges),
        ("personal_at_ridge_10", personal_at_ridge_10),
        ("photometric_and_template", photometric_and_template),
        ("synthetic_examples", synthetic_examples),
        ("oracle_and_region_weighting", oracle_and_region_weighting),
    ];
    let wanted: Vec<String> = std::env::args().skip(1).collect();
    for w in &wanted {
        if !studies.iter().any(|(n, _)| n == w) {
            let names: Vec<&str> = studies.iter().map(|(n, _)| *n).collect();
            eprintln!(
                "appearance_study: no study {w:?} (there are {})",
                names.join(", ")
            );
            std::process::exit(2);
        }
    }
    for (name, study) in studies {
        if wanted.is_empty() || wanted.iter().any(|w| w == name) {
            println!("== {name}");
            study();
        }
    }
}
