//! Training: sufficient statistics per subject, hyper-parameters by cross-validation over training
//! subjects, and the fit of Generic and Personal (see docs/ARCHITECTURE.md, 'The regressions').
//!
//! Cross-validation scores a setting by its prediction error on held-out subjects: by default the
//! L1 error Σ|y − ŷ| (the numerator of RAE, the measure `fat eval` reports), from each subject's
//! X_Δ and Y_Δ kept in [`Prepared`]; or the squared error from the sufficient statistics alone
//! ([`CvMetric::Squared`]). The two disagree on real faces: on the London set the squared error
//! picks Generic's ridge 1, the L1 error 10, which is also what the pooled RAE of held-out subjects
//! prefers (docs/appearance-model.md). Its search is staged to stay cheap:
//! rank and ridge on Generic (a closed form per setting), then the two kernel bandwidths (multiples of
//! the median distance between training neutrals; ∞ switches a kernel off) on Personal.

use nalgebra::DMatrix;
use rand::seq::SliceRandom;
use rand::SeedableRng;

use crate::model::data::{subject_deltas, Dataset};
use crate::model::file::{Model, TrainingInfo};
use crate::model::kernel::{appearance_feature, median_distance, shape_feature, GaussianKernel};
use crate::model::regress::{
    personal, reduced_rank, LowRank, PersonalConfig, PersonalModel, RegressionError, SubjectStats,
};

/// Per-subject quantities computed once for a dataset.
pub struct Prepared {
    pub stats: Vec<SubjectStats>,
    pub shape_features: Vec<Vec<f64>>,
    pub appearance_features: Vec<Vec<f64>>,
    /// The mean of trace(G_i)/v over subjects: the scale ridges are given in.
    pub ridge_unit: f64,
    pub images: usize,
    /// Each subject's X_Δ (v×n) and Y_Δ (d×n, f32), for cross-validation by RAE.
    pub deltas: Vec<(DMatrix<f64>, DMatrix<f32>)>,
}

impl Prepared {
    pub fn new(data: &Dataset) -> Prepared {
        let t = &data.template;
        let mut stats = Vec::with_capacity(data.subjects.len());
        let mut shape_features = Vec::new();
        let mut appearance_features = Vec::new();
        let mut deltas = Vec::new();
        let mut images = 0;
        for s in &data.subjects {
            let (x, y) = subject_deltas(s);
            images += x.ncols();
            stats.push(SubjectStats::from_deltas(&x, &y));
            deltas.push((x, y.map(|v| v as f32)));
            shape_features.push(shape_feature(&s.neutral_shape));
            appearance_features.push(appearance_feature(
                &s.neutral_appearance,
                t.width,
                &t.pixels,
            ));
        }
        let v = stats.first().map_or(1, |s| s.g.nrows()).max(1) as f64;
        let ridge_unit = (stats.iter().map(|s| s.g.trace() / v).sum::<f64>()
            / stats.len().max(1) as f64)
            .max(1e-12);
        Prepared {
            stats,
            shape_features,
            appearance_features,
            ridge_unit,
            images,
            deltas,
        }
    }

    /// Σ|Y_Δ − B Aᵀ X_Δ| over subject `i`'s images: the numerator of its RAE (NaN when the sizes
    /// disagree).
    pub fn l1_error(&self, i: usize, reg: &LowRank) -> f64 {
        let (x, y) = &self.deltas[i];
        if reg.check().is_err() || reg.a.nrows() != x.nrows() || reg.b.nrows() != y.nrows() {
            return f64::NAN;
        }
        if reg.rank() == 0 {
            return y.iter().map(|v| f64::from(v.abs())).sum();
        }
        let z = reg.a.tr_mul(x);
        let pred = &reg.b * z;
        y.iter()
            .zip(pred.iter())
            .map(|(a, p)| (f64::from(*a) - p).abs())
            .sum()
    }

    /// A subject's validation error under `metric`.
    pub fn error(&self, i: usize, reg: &LowRank, metric: CvMetric) -> f64 {
        match metric {
            CvMetric::Rae => self.l1_error(i, reg),
            CvMetric::Squared => reg.error(&self.stats[i]),
        }
    }
}

/// What cross-validation minimizes over the validation subjects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CvMetric {
    /// Σ|y − ŷ|, the numerator of pooled RAE (the paper's measure, and what `fat eval` reports).
    #[default]
    Rae,
    /// Σ‖y − ŷ‖², from the sufficient statistics alone.
    Squared,
}

/// The hyper-parameters of a fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hyper {
    pub rank: usize,
    /// Ridge of Generic and Per-Spec (on G), as a multiple of `Prepared::ridge_unit` per subject.
    pub ridge: f64,
    /// Ridge of Personal's factors (λ_B = λ_A), as a multiple of `Prepared::ridge_unit`.
    pub personal_ridge: f64,
    /// Bandwidths as multiples of the median distance between the training neutrals (∞ = off).
    pub shape_bandwidth: f64,
    pub appearance_bandwidth: f64,
    pub iterations: usize,
}

impl Default for Hyper {
    fn default() -> Self {
        Hyper {
            rank: 10,
            ridge: 0.1,
            personal_ridge: 100.0,
            shape_bandwidth: 2.0,
            appearance_bandwidth: 2.0,
            iterations: 15,
        }
    }
}

/// The search space of cross-validation.
#[derive(Debug, Clone)]
pub struct Search {
    pub ranks: Vec<usize>,
    pub ridges: Vec<f64>,
    pub personal_ridges: Vec<f64>,
    /// Shape-kernel bandwidths (and appearance ones unless `appearance_bandwidths` is given).
    pub bandwidths: Vec<f64>,
    pub appearance_bandwidths: Option<Vec<f64>>,
    pub folds: usize,
    pub metric: CvMetric,
}

impl Search {
    fn appearance_bandwidths(&self) -> Vec<f64> {
        self.appearance_bandwidths
            .clone()
            .unwrap_or_else(|| self.bandwidths.clone())
    }
}

impl Default for Search {
    fn default() -> Self {
        Search {
            ranks: vec![5, 10],
            ridges: vec![0.1, 1.0, 10.0, 100.0],
            personal_ridges: vec![10.0, 100.0, 1000.0, 1e4, 1e5, 1e6],
            bandwidths: vec![1.0, 2.0, f64::INFINITY],
            appearance_bandwidths: None,
            folds: 2,
            metric: CvMetric::Rae,
        }
    }
}

/// A fitted model on a set of training subjects.
pub struct Fit {
    pub generic: LowRank,
    pub personal: PersonalModel,
    pub shape_kernel: GaussianKernel,
    pub appearance_kernel: GaussianKernel,
    pub hyper: Hyper,
}

impl Fit {
    /// The personalized regressor of a subject from its neutral features (an error, never a zero
    /// regressor, when it would predict nothing: see [`PersonalModel::personalize`]).
    pub fn personalize(
        &self,
        shape_feature: &[f64],
        appearance_feature: &[f64],
    ) -> Result<LowRank, RegressionError> {
        let kx = self.shape_kernel.vector(shape_feature);
        let ky = self.appearance_kernel.vector(appearance_feature);
        self.personal.personalize(&kx, &ky)
    }
}

fn kernel(features: &[Vec<f64>], idx: &[usize], multiple: f64) -> GaussianKernel {
    let centers: Vec<Vec<f64>> = idx.iter().map(|&i| features[i].clone()).collect();
    let sigma = if multiple.is_finite() {
        (multiple * median_distance(&centers)).max(1e-12)
    } else {
        f64::INFINITY
    };
    GaussianKernel { centers, sigma }
}

/// Generic: one reduced-rank regression over the training subjects.
pub fn fit_generic(prep: &Prepared, idx: &[usize], rank: usize, ridge: f64) -> LowRank {
    let refs: Vec<&SubjectStats> = idx.iter().map(|&i| &prep.stats[i]).collect();
    reduced_rank(
        &SubjectStats::sum(&refs),
        rank,
        ridge * prep.ridge_unit * idx.len() as f64,
    )
}

/// Generic and Personal on the training subjects `idx`. A fit that comes out of rank 0 or zero
/// (no subjects, no shape change in the data, rank 0) is an error: it would be a direct warp stored
/// under the names Generic and Personal.
pub fn fit(
    prep: &Prepared,
    idx: &[usize],
    hyper: Hyper,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<Fit, RegressionError> {
    let generic = fit_generic(prep, idx, hyper.rank, hyper.ridge);
    let shape_kernel = kernel(&prep.shape_features, idx, hyper.shape_bandwidth);
    let appearance_kernel = kernel(&prep.appearance_features, idx, hyper.appearance_bandwidth);
    let kx: Vec<Vec<f64>> = idx
        .iter()
        .map(|&i| shape_kernel.vector(&prep.shape_features[i]))
        .collect();
    let ky: Vec<Vec<f64>> = idx
        .iter()
        .map(|&i| appearance_kernel.vector(&prep.appearance_features[i]))
        .collect();
    // The training subjects' statistics, moved into one slice for the ALS (no copy of C_i kept twice
    // for long: this clones, as ALS takes a slice; the set is bounded by the machine's memory anyway).
    let stats: Vec<SubjectStats> = idx.iter().map(|&i| prep.stats[i].clone()).collect();
    let unit = prep.ridge_unit;
    let cfg = PersonalConfig {
        rank: hyper.rank,
        ridge_b: hyper.personal_ridge * unit,
        ridge_a: hyper.personal_ridge * unit,
        iterations: hyper.iterations,
        ..PersonalConfig::default()
    };
    let hint = "the training data has no expression change to learn from, or the rank is 0";
    generic.require_nonzero("the generic model", 0.0, hint)?;
    let fitted = personal(&stats, &kx, &ky, &generic, &cfg, progress);
    let m = &fitted.model;
    LowRank {
        b: m.t_b.clone(),
        a: m.t_a.clone(),
    }
    .require_nonzero("the Personal model's T_B, T_A", 0.0, hint)?;
    Ok(Fit {
        generic,
        personal: fitted.model,
        shape_kernel,
        appearance_kernel,
        hyper,
    })
}

fn folds(idx: &[usize], k: usize) -> Vec<(Vec<usize>, Vec<usize>)> {
    let k = k.clamp(2, idx.len().max(2));
    (0..k)
        .map(|f| {
            type Pairs = Vec<(usize, usize)>;
            let (val, train): (Pairs, Pairs) = idx
                .iter()
                .copied()
                .enumerate()
                .partition(|(j, _)| j % k == f);
            (
                train.into_iter().map(|p| p.1).collect::<Vec<usize>>(),
                val.into_iter().map(|p| p.1).collect::<Vec<usize>>(),
            )
        })
        .filter(|(t, v)| !t.is_empty() && !v.is_empty())
        .collect()
}

/// The stage of the search a [`Trial`] belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Rank and ridge, scored on Generic.
    Generic,
    /// Personal's factor ridge, at the middle bandwidths.
    PersonalRidge,
    /// The pair of kernel bandwidths, at the chosen factor ridge.
    Bandwidths,
}

/// One setting cross-validation scored: its error summed over the folds' validation subjects
/// (∞ where a fit or a validation subject's predictor failed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    pub stage: Stage,
    pub hyper: Hyper,
    pub error: f64,
}

/// Chooses the hyper-parameters by cross-validation over the training subjects `idx`.
pub fn cross_validate(
    prep: &Prepared,
    idx: &[usize],
    search: &Search,
    base: Hyper,
    seed: u64,
    log: &mut dyn FnMut(String),
) -> Hyper {
    cross_validate_trials(prep, idx, search, base, seed, log).0
}

/// [`cross_validate`], with every setting it scored, in order (a stage with a single candidate is
/// not scored, and has no trial).
pub fn cross_validate_trials(
    prep: &Prepared,
    idx: &[usize],
    search: &Search,
    base: Hyper,
    seed: u64,
    log: &mut dyn FnMut(String),
) -> (Hyper, Vec<Trial>) {
    let mut trials = Vec::new();
    let mut shuffled = idx.to_vec();
    shuffled.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    let splits = folds(&shuffled, search.folds);
    if splits.is_empty() {
        return (base, trials);
    }
    // Stage 1: rank and ridge on Generic.
    let mut best = (f64::INFINITY, base);
    if search.ranks.len() == 1 && search.ridges.len() == 1 {
        best.1 = Hyper {
            rank: search.ranks[0],
            ridge: search.ridges[0],
            ..base
        };
    }
    for &rank in &search.ranks {
        if search.ranks.len() == 1 && search.ridges.len() == 1 {
            break;
        }
        for &ridge in &search.ridges {
            let err: f64 = splits
                .iter()
                .map(|(t, v)| {
                    let g = fit_generic(prep, t, rank, ridge);
                    v.iter()
                        .map(|&i| prep.error(i, &g, search.metric))
                        .sum::<f64>()
                })
                .sum();
            let h = Hyper {
                rank,
                ridge,
                ..base
            };
            trials.push(Trial {
                stage: Stage::Generic,
                hyper: h,
                error: err,
            });
            if err < best.0 {
                best = (err, h);
            }
        }
    }
    let mut hyper = best.1;
    log(format!(
        "cross-validation: rank {}, ridge {} (generic)",
        hyper.rank, hyper.ridge
    ));
    // Stage 2: Personal's factor ridge at the middle bandwidths, then stage 3: the bandwidth pair at
    // that ridge (a staged search: the full grid would cost |ridges|·|bandwidths|² fits per fold).
    // A setting that cannot give some subject a predictor (its fit is zero, or a validation
    // subject's kernel values all underflow) is never chosen: it scores ∞.
    let score = |h: Hyper| -> f64 {
        splits
            .iter()
            .map(|(t, v)| {
                let Ok(f) = fit(prep, t, h, &mut |_, _| {}) else {
                    return f64::INFINITY;
                };
                v.iter()
                    .map(|&i| {
                        f.personalize(&prep.shape_features[i], &prep.appearance_features[i])
                            .map_or(f64::INFINITY, |r| prep.error(i, &r, search.metric))
                    })
                    .sum::<f64>()
            })
            .sum()
    };
    let middle = |v: &[f64]| {
        v.iter()
            .copied()
            .find(|x| x.is_finite() && *x >= 2.0)
            .or(v.first().copied())
            .unwrap_or(2.0)
    };
    let (bx0, by0) = (
        middle(&search.bandwidths),
        middle(&search.appearance_bandwidths()),
    );
    let mut best = (
        f64::INFINITY,
        Hyper {
            shape_bandwidth: bx0,
            appearance_bandwidth: by0,
            ..hyper
        },
    );
    if search.personal_ridges.len() > 1 {
        for &pr in &search.personal_ridges {
            let h = Hyper {
                personal_ridge: pr,
                ..best.1
            };
            let err = score(h);
            log(format!(
                "cross-validation: factor ridge {pr} (bandwidths {bx0}, {by0}): error {err:.4e}"
            ));
            trials.push(Trial {
                stage: Stage::PersonalRidge,
                hyper: h,
                error: err,
            });
            if err < best.0 {
                best = (err, h);
            }
        }
    } else {
        best.1.personal_ridge = search
            .personal_ridges
            .first()
            .copied()
            .unwrap_or(base.personal_ridge);
    }
    let ridge_chosen = best.1;
    let pairs: Vec<(f64, f64)> = search
        .bandwidths
        .iter()
        .flat_map(|&bx| {
            search
                .appearance_bandwidths()
                .into_iter()
                .map(move |by| (bx, by))
        })
        .collect();
    if pairs.len() == 1 {
        let h = Hyper {
            shape_bandwidth: pairs[0].0,
            appearance_bandwidth: pairs[0].1,
            ..ridge_chosen
        };
        return (h, trials);
    }
    let mut best = (f64::INFINITY, ridge_chosen);
    for &(bx, by) in &pairs {
        let h = Hyper {
            shape_bandwidth: bx,
            appearance_bandwidth: by,
            ..ridge_chosen
        };
        let err = score(h);
        log(format!(
            "cross-validation: bandwidths shape {bx} appearance {by}: error {err:.4e}"
        ));
        trials.push(Trial {
            stage: Stage::Bandwidths,
            hyper: h,
            error: err,
        });
        if err < best.0 {
            best = (err, h);
        }
    }
    hyper = best.1;
    (hyper, trials)
}

/// Trains on a whole dataset: cross-validation, then the final fit on all subjects.
#[allow(clippy::too_many_arguments)]
pub fn train(
    data: &Dataset,
    prep: &Prepared,
    search: &Search,
    base: Hyper,
    seed: u64,
    dataset_name: &str,
    log: &mut dyn FnMut(String),
    progress: &mut dyn FnMut(usize, f64),
) -> Result<Model, RegressionError> {
    let idx: Vec<usize> = (0..prep.stats.len()).collect();
    train_on(
        data,
        prep,
        &idx,
        search,
        base,
        seed,
        dataset_name,
        log,
        progress,
    )
}

/// Trains on the subjects `idx` of a dataset (the others are held out): cross-validation over them,
/// then the final fit on all of them.
#[allow(clippy::too_many_arguments)]
pub fn train_on(
    data: &Dataset,
    prep: &Prepared,
    idx: &[usize],
    search: &Search,
    base: Hyper,
    seed: u64,
    dataset_name: &str,
    log: &mut dyn FnMut(String),
    progress: &mut dyn FnMut(usize, f64),
) -> Result<Model, RegressionError> {
    let hyper = cross_validate(prep, idx, search, base, seed, log);
    let f = fit(prep, idx, hyper, progress)?;
    Ok(Model {
        template_shape: data.mean_shape.clone(),
        template_size: data.template_size,
        mesh: data.template.mesh.clone(),
        shape_kernel: f.shape_kernel,
        appearance_kernel: f.appearance_kernel,
        personal: f.personal,
        generic: f.generic,
        info: TrainingInfo {
            dataset: dataset_name.to_string(),
            subjects: idx.len(),
            images: idx.iter().map(|&i| prep.stats[i].n).sum(),
            rank: hyper.rank,
            ridge: hyper.ridge,
            personal_ridge: hyper.personal_ridge,
            shape_bandwidth: hyper.shape_bandwidth,
            appearance_bandwidth: hyper.appearance_bandwidth,
            iterations: hyper.iterations,
        },
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::data::{Sample, Subject};
    use crate::model::regress::tests::random;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Small integers, so that products of them are exact in the f32 the appearance is kept in.
    fn integers(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.gen_range(-3i32..=3) as f64)
    }

    /// Each subject's X_Δ (v×n) and Y_Δ (d×n), as the dataset holds them.
    pub(crate) type Raw = Vec<(DMatrix<f64>, DMatrix<f64>)>;

    /// A dataset on an empty template (the features fall back to standardized values) whose
    /// subjects' appearance changes are `t(i) · X_Δ` plus `noise` (none: exact in f32).
    pub(crate) fn dataset(
        rng: &mut ChaCha8Rng,
        p: usize,
        (d, v, n): (usize, usize, usize),
        noise: f64,
        t: &dyn Fn(usize) -> DMatrix<f64>,
    ) -> (Dataset, Raw) {
        let mut raw = Vec::new();
        let subjects = (0..p)
            .map(|i| {
                let neutral_shape: Vec<f64> = integers(rng, v, 1).iter().copied().collect();
                let neutral_appearance: Vec<f32> = integers(rng, d, 1)
                    .iter()
                    .map(|&x| 100.0 + x as f32)
                    .collect();
                let x = integers(rng, v, n);
                let mut y = t(i) * &x;
                if noise > 0.0 {
                    y += random(rng, d, n) * noise;
                }
                let samples = (0..n)
                    .map(|j| Sample {
                        shape: neutral_shape
                            .iter()
                            .zip(x.column(j).iter())
                            .map(|(a, b)| a + b)
                            .collect(),
                        appearance: neutral_appearance
                            .iter()
                            .zip(y.column(j).iter())
                            .map(|(a, b)| a + *b as f32)
                            .collect(),
                        image: format!("s{i}/{j}.png").into(),
                    })
                    .collect();
                // What the subject's change is, as the f32 appearance keeps it.
                let y = DMatrix::from_fn(d, n, |r, c| {
                    f64::from(neutral_appearance[r] + y[(r, c)] as f32)
                        - f64::from(neutral_appearance[r])
                });
                raw.push((x, y));
                Subject {
                    id: format!("S{i:03}"),
                    neutral_shape,
                    neutral_appearance,
                    neutrals: Vec::new(),
                    samples,
                    labels: (0..n).map(|j| format!("{:03}", j % 2)).collect(),
                }
            })
            .collect();
        let template = crate::appearance::Template {
            width: 0,
            height: 0,
            shape: Vec::new(),
            mesh: crate::geometry::Mesh {
                triangles: Vec::new(),
                mouth: Vec::new(),
            },
            pixels: Vec::new(),
            tri: Vec::new(),
            bary: Vec::new(),
        };
        let data = Dataset {
            template,
            mean_shape: Vec::new(),
            template_size: 0,
            subjects,
            summary: Default::default(),
        };
        (data, raw)
    }

    fn dense_product(r: &LowRank) -> DMatrix<f64> {
        &r.b * r.a.transpose()
    }

    #[test]
    fn prepared_keeps_each_subjects_changes_and_the_ridge_unit() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let t = integers(&mut rng, 6, 4);
        let (data, raw) = dataset(&mut rng, 5, (6, 4, 7), 0.3, &|_| t.clone());
        let prep = Prepared::new(&data);
        assert_eq!(prep.images, 35);
        let mut trace = 0.0;
        for (i, (x, y)) in raw.iter().enumerate() {
            assert_eq!(&prep.deltas[i].0, x);
            assert!((prep.deltas[i].1.map(f64::from) - y).amax() < 1e-4);
            let g = x * x.transpose();
            assert!((&prep.stats[i].g - &g).amax() < 1e-12);
            assert!((&prep.stats[i].c - y * x.transpose()).amax() < 1e-9);
            trace += g.trace() / 4.0;
        }
        assert!((prep.ridge_unit - trace / 5.0).abs() < 1e-12 * trace);
    }

    /// Noiseless data of rank 2: Generic at rank 2 without a ridge is T itself.
    #[test]
    fn generic_recovers_the_generating_map_from_noiseless_data() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (d, v) = (7, 4);
        let t = integers(&mut rng, d, 2) * integers(&mut rng, 2, v);
        let (data, _) = dataset(&mut rng, 4, (d, v, 6), 0.0, &|_| t.clone());
        let prep = Prepared::new(&data);
        let g = fit_generic(&prep, &[0, 1, 2, 3], 2, 0.0);
        assert_eq!((g.b.shape(), g.a.shape()), ((d, 2), (v, 2)));
        let err = (dense_product(&g) - &t).amax();
        assert!(err < 1e-6, "B Aᵀ differs from T by {err:e}");
        // And on held-out changes, which it was not fitted on.
        let x = integers(&mut rng, v, 3);
        let mut out = vec![0.0; d];
        for j in 0..3 {
            let dx: Vec<f64> = x.column(j).iter().copied().collect();
            g.predict(&dx, &mut out).unwrap();
            let want = &t * x.column(j);
            assert!(out
                .iter()
                .zip(want.iter())
                .all(|(a, b)| (a - b).abs() < 1e-6));
        }
    }

    /// Full rank with a ridge: T = C (G + λ I)⁻¹ over the subjects used, from their raw changes,
    /// with λ = ridge · ridge_unit · (subjects used).
    #[test]
    fn generic_ridge_equals_the_normal_equations() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (d, v) = (8, 5);
        let t = random(&mut rng, d, v);
        let (data, raw) = dataset(&mut rng, 6, (d, v, 4), 0.5, &|_| t.clone());
        let prep = Prepared::new(&data);
        let idx = [0, 2, 3, 5];
        for ridge in [0.01, 1.0, 30.0] {
            let g = fit_generic(&prep, &idx, v, ridge);
            let x = DMatrix::from_columns(
                &idx.iter()
                    .flat_map(|&i| raw[i].0.column_iter())
                    .collect::<Vec<_>>(),
            );
            let y = DMatrix::from_columns(
                &idx.iter()
                    .flat_map(|&i| raw[i].1.column_iter())
                    .collect::<Vec<_>>(),
            );
            let unit = (0..6)
                .map(|i| (&raw[i].0 * raw[i].0.transpose()).trace() / v as f64)
                .sum::<f64>()
                / 6.0;
            let lambda = ridge * unit * idx.len() as f64;
            let w = &x * x.transpose() + DMatrix::identity(v, v) * lambda;
            let want = &y * x.transpose() * w.try_inverse().unwrap();
            let err = (dense_product(&g) - &want).norm();
            assert!(
                err <= 1e-9 * want.norm(),
                "ridge {ridge}: differs by {err:e}"
            );
        }
    }

    #[test]
    fn the_folds_partition_the_subjects() {
        let idx: Vec<usize> = vec![9, 3, 14, 0, 7, 22, 5];
        for k in [2, 3, 7, 50] {
            let f = folds(&idx, k);
            assert_eq!(f.len(), k.min(idx.len()), "{k} folds");
            let mut seen: Vec<usize> = Vec::new();
            for (train, val) in &f {
                assert!(!val.is_empty() && !train.is_empty());
                assert!(
                    val.iter().all(|s| !train.contains(s)),
                    "{k}: {train:?} {val:?}"
                );
                let mut all: Vec<usize> = train.iter().chain(val).copied().collect();
                all.sort_unstable();
                let mut want = idx.clone();
                want.sort_unstable();
                assert_eq!(
                    all, want,
                    "{k}: a fold's train and validation are all the subjects"
                );
                seen.extend(val);
            }
            // Each subject is validated in exactly one fold.
            seen.sort_unstable();
            let mut want = idx.clone();
            want.sort_unstable();
            assert_eq!(seen, want, "{k} folds");
        }
        // One subject cannot be split.
        assert!(folds(&[4], 2).is_empty());
    }

    /// Σ|y − ŷ| and Σ(y − ŷ)² on a subject small enough to do by hand.
    #[test]
    fn validation_errors_equal_hand_computed_values() {
        // X_Δ columns (3, 1) and (0, 1); Y_Δ columns (1, 1, 4) and (0, 0, 0).
        let x = DMatrix::from_column_slice(2, 2, &[3.0, 1.0, 0.0, 1.0]);
        let y = DMatrix::from_column_slice(3, 2, &[1.0, 1.0, 4.0, 0.0, 0.0, 0.0]);
        let prep = Prepared {
            stats: vec![SubjectStats::from_deltas(&x, &y)],
            shape_features: vec![vec![0.0]],
            appearance_features: vec![vec![0.0]],
            ridge_unit: 1.0,
            images: 2,
            deltas: vec![(x, y.map(|v| v as f32))],
        };
        // B = (1, 0, 2), A = (1, −1): Aᵀx = 2 and −1, so ŷ = (2, 0, 4) and (−1, 0, −2).
        let reg = LowRank {
            b: DMatrix::from_column_slice(3, 1, &[1.0, 0.0, 2.0]),
            a: DMatrix::from_column_slice(2, 1, &[1.0, -1.0]),
        };
        // |1−2| + |1−0| + |4−4| + |0+1| + 0 + |0+2| = 5; squares 1 + 1 + 0 + 1 + 0 + 4 = 7.
        assert_eq!(prep.error(0, &reg, CvMetric::Rae), 5.0);
        assert!((prep.error(0, &reg, CvMetric::Squared) - 7.0).abs() < 1e-12);
        // The zero regressor: Σ|y| = 6, Σy² = 18.
        let zero = LowRank::zero(3, 2);
        assert_eq!(prep.error(0, &zero, CvMetric::Rae), 6.0);
        assert!((prep.error(0, &zero, CvMetric::Squared) - 18.0).abs() < 1e-12);
        // The wrong size is NaN, never a small error.
        assert!(prep.error(0, &LowRank::zero(4, 2), CvMetric::Rae).is_nan());
    }

    /// The selection loop itself: ridges (Generic's and Personal's) left free over three and two
    /// values, one of each absurdly large. Each stage must choose the setting of least validation
    /// error among those it tried, and never the absurd one.
    #[test]
    fn cross_validation_chooses_the_least_validation_error() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (d, v) = (10, 4);
        let t = random(&mut rng, d, 2) * random(&mut rng, 2, v) * 5.0;
        let (data, _) = dataset(&mut rng, 8, (d, v, 6), 0.5, &|_| t.clone());
        let prep = Prepared::new(&data);
        let idx: Vec<usize> = (0..8).collect();
        let search = Search {
            ranks: vec![2],
            ridges: vec![0.01, 1.0, 1e6],
            personal_ridges: vec![0.1, 1e9],
            bandwidths: vec![f64::INFINITY],
            appearance_bandwidths: None,
            folds: 2,
            metric: CvMetric::Rae,
        };
        let base = Hyper {
            iterations: 5,
            ..Hyper::default()
        };
        let mut lines = Vec::new();
        let (h, trials) =
            cross_validate_trials(&prep, &idx, &search, base, 7, &mut |l| lines.push(l));
        assert_eq!(
            h,
            cross_validate(&prep, &idx, &search, base, 7, &mut |_| {})
        );
        for (stage, values, chosen) in [
            (Stage::Generic, &search.ridges, h.ridge),
            (
                Stage::PersonalRidge,
                &search.personal_ridges,
                h.personal_ridge,
            ),
        ] {
            let tried: Vec<&Trial> = trials.iter().filter(|t| t.stage == stage).collect();
            let value = |t: &Trial| match stage {
                Stage::Generic => t.hyper.ridge,
                _ => t.hyper.personal_ridge,
            };
            assert_eq!(
                tried.iter().map(|t| value(t)).collect::<Vec<_>>(),
                *values,
                "{stage:?}: every value tried, once"
            );
            let best = tried
                .iter()
                .min_by(|a, b| a.error.total_cmp(&b.error))
                .unwrap();
            assert_eq!(chosen, value(best), "{stage:?}: {tried:?}");
            assert!(
                best.error.is_finite() && best.error > 0.0,
                "{stage:?}: {tried:?}"
            );
            let huge = tried
                .iter()
                .find(|t| value(t) == *values.last().unwrap())
                .unwrap();
            assert_ne!(chosen, value(huge), "{stage:?}: {tried:?}");
            // Clearly bad: a regressor shrunk to (almost) nothing errs by about Σ|y| (or could not
            // be personalized at all: ∞).
            assert!(huge.error > 2.0 * best.error, "{stage:?}: {tried:?}");
        }
        // Generic's stage at the chosen ridge: recomputed by hand over the same folds.
        let mut shuffled = idx.clone();
        shuffled.shuffle(&mut ChaCha8Rng::seed_from_u64(7));
        let by_hand: f64 = folds(&shuffled, 2)
            .iter()
            .map(|(t, v)| {
                let g = fit_generic(&prep, t, 2, h.ridge);
                v.iter().map(|&i| prep.l1_error(i, &g)).sum::<f64>()
            })
            .sum();
        let logged = trials
            .iter()
            .find(|t| t.stage == Stage::Generic && t.hyper.ridge == h.ridge)
            .unwrap();
        assert!((logged.error - by_hand).abs() <= 1e-12 * by_hand);
        // The bandwidth stage had one candidate: not scored, taken as given.
        assert!(trials.iter().all(|t| t.stage != Stage::Bandwidths));
        assert_eq!(
            (h.shape_bandwidth, h.appearance_bandwidth),
            (f64::INFINITY, f64::INFINITY)
        );
        assert_eq!(lines.len(), 1 + search.personal_ridges.len(), "{lines:?}");
    }
}
