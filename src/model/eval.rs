//! The paper's evaluation protocol (Table 1, Fig. 4, Fig. 5; see docs/ARCHITECTURE.md,
//! 'Evaluation').
//!
//! Each repetition splits the subjects at random in half; hyper-parameters are chosen by
//! cross-validation on the training half (on the first repetition, then kept, so that 20 repetitions
//! stay within minutes — `every_repeat` redoes it); Generic and Personal are fitted on the training
//! half and tested on the other. Per-Spec is fitted and tested on each test subject's own images (an
//! upper bound, not usable in practice). Direct warp predicts no change; Copy lays another test
//! subject's change for the same expression label on the target (Liu et al.'s expression ratio
//! images), where such an image exists.
//!
//! RAE = Σ|y_exp − ŷ| / Σ|y_exp − y_neu| over the template's masked pixels. **Pooled**: the sums are
//! taken over all test images of a repetition before dividing. **Per image**: the mean of each image's
//! ratio, leaving out images whose denominator is below a tenth of the repetition's median (the first
//! frames of a sequence, nearly neutral, where the ratio is noise). Both are reported as mean ± std
//! over repetitions.

use std::collections::BTreeMap;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::Serialize;

use crate::model::data::Dataset;
use crate::model::regress::{reduced_rank, LowRank, RegressionError};
use crate::model::train::{cross_validate, fit, Hyper, Prepared, Search};

/// The methods of Table 1, in the order printed.
pub const METHODS: [&str; 5] = ["direct_warp", "copy", "generic", "per_spec", "personal"];

#[derive(Debug, Clone)]
pub struct EvalConfig {
    pub repeats: usize,
    pub seed: u64,
    pub search: Search,
    pub base: Hyper,
    pub every_repeat: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
}

fn mean_std(v: &[f64]) -> MeanStd {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    MeanStd {
        mean,
        std: var.sqrt(),
    }
}

/// One test image's errors, for the figures.
#[derive(Debug, Clone)]
pub struct ImageResult {
    pub subject: usize,
    pub sample: usize,
    pub denominator: f64,
    /// RAE per method (NaN where undefined).
    pub rae: BTreeMap<&'static str, f64>,
    /// The Copy source (subject, sample), if any.
    pub copy_source: Option<(usize, usize)>,
}

#[derive(Debug, Clone)]
pub struct EvalResult {
    pub repeats: usize,
    /// Per method, per repetition: pooled RAE and per-image mean RAE.
    pub pooled: BTreeMap<&'static str, Vec<f64>>,
    pub per_image: BTreeMap<&'static str, Vec<f64>>,
    pub hyper: Hyper,
    /// The images of the last repetition, with the regressors that produced them.
    pub last: Vec<ImageResult>,
    pub last_regressors: BTreeMap<usize, (LowRank, LowRank, LowRank)>,
}

#[derive(Serialize)]
struct JsonOut {
    repeats: usize,
    rae: &'static str,
    methods: BTreeMap<&'static str, MeanStd>,
    per_image: BTreeMap<&'static str, MeanStd>,
    hyper: JsonHyper,
}

#[derive(Serialize)]
struct JsonHyper {
    rank: usize,
    ridge: f64,
    personal_ridge: f64,
    shape_bandwidth: Option<f64>,
    appearance_bandwidth: Option<f64>,
}

impl EvalResult {
    /// `{"repeats": N, "methods": {"direct_warp": {"mean", "std"}, …}}` with pooled RAE under
    /// `methods` and the per-image figures under `per_image`.
    pub fn to_json(&self) -> serde_json::Value {
        let f = |m: &BTreeMap<&'static str, Vec<f64>>| {
            m.iter().map(|(k, v)| (*k, mean_std(v))).collect()
        };
        let fin = |x: f64| x.is_finite().then_some(x);
        serde_json::to_value(JsonOut {
            repeats: self.repeats,
            rae: "methods: pooled over each repetition's test images; per_image: mean of per-image ratios",
            methods: f(&self.pooled),
            per_image: f(&self.per_image),
            hyper: JsonHyper {
                rank: self.hyper.rank,
                ridge: self.hyper.ridge,
                personal_ridge: self.hyper.personal_ridge,
                shape_bandwidth: fin(self.hyper.shape_bandwidth),
                appearance_bandwidth: fin(self.hyper.appearance_bandwidth),
            },
        })
        .unwrap_or(serde_json::Value::Null)
    }

    /// Table 1 as text.
    pub fn table(&self) -> String {
        let mut s = format!(
            "RAE over {} random half splits by subject (mean ± std over splits)\n{:<12} {:>18} {:>18}\n",
            self.repeats, "method", "pooled", "per image"
        );
        for m in METHODS {
            let cell = |v: Option<&Vec<f64>>| match v {
                Some(v) if !v.is_empty() && v.iter().all(|x| x.is_finite()) => {
                    let ms = mean_std(v);
                    format!("{:.3} ± {:.3}", ms.mean, ms.std)
                }
                _ => "—".to_string(),
            };
            s += &format!(
                "{:<12} {:>18} {:>18}\n",
                m,
                cell(self.pooled.get(m)),
                cell(self.per_image.get(m))
            );
        }
        s
    }
}

fn abs_diff_sum(a: &[f32], b: impl Iterator<Item = f64>) -> f64 {
    a.iter().zip(b).map(|(x, y)| (*x as f64 - y).abs()).sum()
}

/// Runs the protocol. The regressions are fitted here on `data`'s own sizes, so an error is a size
/// mismatch between them (a bug) or a fit that would predict nothing, reported rather than scored
/// as "no change".
pub fn evaluate(
    data: &Dataset,
    prep: &Prepared,
    cfg: &EvalConfig,
    log: &mut dyn FnMut(String),
) -> Result<EvalResult, RegressionError> {
    let p = data.subjects.len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut pooled: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
    let mut per_image: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
    let mut hyper: Option<Hyper> = None;
    let mut last = Vec::new();
    let mut last_regressors = BTreeMap::new();
    for rep in 0..cfg.repeats {
        let mut idx: Vec<usize> = (0..p).collect();
        idx.shuffle(&mut rng);
        let (train, test) = idx.split_at(p / 2);
        let h = match (hyper, cfg.every_repeat) {
            (Some(h), false) => h,
            _ => {
                let h = cross_validate(
                    prep,
                    train,
                    &cfg.search,
                    cfg.base,
                    cfg.seed ^ rep as u64,
                    log,
                );
                hyper = Some(h);
                h
            }
        };
        let f = fit(prep, train, h, &mut |_, _| {})?;
        let mut num: BTreeMap<&'static str, f64> = BTreeMap::new();
        let mut den_total = 0.0;
        let mut images: Vec<ImageResult> = Vec::new();
        let mut regs = BTreeMap::new();
        for &t in test {
            let s = &data.subjects[t];
            let personal = f.personalize(&prep.shape_features[t], &prep.appearance_features[t])?;
            let per_spec = reduced_rank(&prep.stats[t], h.rank, h.ridge * prep.ridge_unit);
            let generic = &f.generic;
            let mut pred = vec![0.0; s.neutral_appearance.len()];
            for (j, sample) in s.samples.iter().enumerate() {
                let dx: Vec<f64> = sample
                    .shape
                    .iter()
                    .zip(&s.neutral_shape)
                    .map(|(a, b)| a - b)
                    .collect();
                let den = abs_diff_sum(
                    &sample.appearance,
                    s.neutral_appearance.iter().map(|&v| v as f64),
                );
                let mut rae = BTreeMap::new();
                for (name, reg) in [
                    ("generic", generic),
                    ("per_spec", &per_spec),
                    ("personal", &personal),
                ] {
                    reg.predict(&dx, &mut pred)?;
                    let e = abs_diff_sum(
                        &sample.appearance,
                        s.neutral_appearance
                            .iter()
                            .zip(&pred)
                            .map(|(n, d)| *n as f64 + d),
                    );
                    *num.entry(name).or_default() += e;
                    rae.insert(name, e / den.max(1e-12));
                }
                *num.entry("direct_warp").or_default() += den;
                rae.insert("direct_warp", 1.0);
                // Copy: another test subject's change for the same label, nearest in sequence position.
                let label = &s.labels[j];
                let source = test.iter().filter(|&&o| o != t).find_map(|&o| {
                    let os = &data.subjects[o];
                    let cands: Vec<usize> = (0..os.samples.len())
                        .filter(|&k| &os.labels[k] == label)
                        .collect();
                    let same_pos = s.labels[..j].iter().filter(|l| *l == label).count();
                    cands
                        .get(same_pos.min(cands.len().saturating_sub(1)))
                        .map(|&k| (o, k))
                });
                if let Some((o, k)) = source {
                    let os = &data.subjects[o];
                    let e = abs_diff_sum(
                        &sample.appearance,
                        s.neutral_appearance
                            .iter()
                            .zip(os.samples[k].appearance.iter().zip(&os.neutral_appearance))
                            .map(|(n, (se, sn))| *n as f64 + (*se as f64 - *sn as f64)),
                    );
                    *num.entry("copy").or_default() += e;
                    rae.insert("copy", e / den.max(1e-12));
                } else {
                    rae.insert("copy", f64::NAN);
                }
                den_total += den;
                images.push(ImageResult {
                    subject: t,
                    sample: j,
                    denominator: den,
                    rae,
                    copy_source: source,
                });
            }
            regs.insert(t, (generic.clone(), per_spec, personal));
        }
        let copy_defined = images.iter().all(|im| im.rae["copy"].is_finite());
        for m in METHODS {
            if m == "copy" && !copy_defined {
                continue;
            }
            pooled
                .entry(m)
                .or_default()
                .push(num.get(m).copied().unwrap_or(0.0) / den_total.max(1e-12));
        }
        let mut dens: Vec<f64> = images.iter().map(|im| im.denominator).collect();
        dens.sort_by(|a, b| a.total_cmp(b));
        let floor = 0.1 * dens.get(dens.len() / 2).copied().unwrap_or(0.0);
        for m in METHODS {
            if m == "copy" && !copy_defined {
                continue;
            }
            let kept: Vec<f64> = images
                .iter()
                .filter(|im| im.denominator >= floor)
                .map(|im| im.rae[m])
                .collect();
            per_image
                .entry(m)
                .or_default()
                .push(kept.iter().sum::<f64>() / kept.len().max(1) as f64);
        }
        log(format!(
            "split {}/{}: pooled RAE generic {:.3}, personal {:.3}, per-spec {:.3}",
            rep + 1,
            cfg.repeats,
            pooled["generic"].last().copied().unwrap_or(f64::NAN),
            pooled["personal"].last().copied().unwrap_or(f64::NAN),
            pooled["per_spec"].last().copied().unwrap_or(f64::NAN)
        ));
        if rep + 1 == cfg.repeats {
            last = images;
            last_regressors = regs;
        }
    }
    Ok(EvalResult {
        repeats: cfg.repeats,
        pooled,
        per_image,
        hyper: hyper.unwrap_or(cfg.base),
        last,
        last_regressors,
    })
}
