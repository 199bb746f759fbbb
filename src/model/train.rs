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

/// Chooses the hyper-parameters by cross-validation over the training subjects `idx`.
pub fn cross_validate(
    prep: &Prepared,
    idx: &[usize],
    search: &Search,
    base: Hyper,
    seed: u64,
    log: &mut dyn FnMut(String),
) -> Hyper {
    let mut shuffled = idx.to_vec();
    shuffled.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    let splits = folds(&shuffled, search.folds);
    if splits.is_empty() {
        return base;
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
            if err < best.0 {
                best = (
                    err,
                    Hyper {
                        rank,
                        ridge,
                        ..base
                    },
                );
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
        return Hyper {
            shape_bandwidth: pairs[0].0,
            appearance_bandwidth: pairs[0].1,
            ..ridge_chosen
        };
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
        if err < best.0 {
            best = (err, h);
        }
    }
    hyper = best.1;
    hyper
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
