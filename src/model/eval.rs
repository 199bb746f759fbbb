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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::train::tests::dataset;
    use nalgebra::DMatrix;
    use rand::Rng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn mean_std_and_abs_diff_sum_by_hand() {
        let m = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m.mean, 2.5);
        // Sample standard deviation: Σ(x − 2.5)² = 5, over n − 1 = 3.
        assert!((m.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        let one = mean_std(&[7.0]);
        assert_eq!((one.mean, one.std), (7.0, 0.0));
        assert_eq!(
            abs_diff_sum(&[1.0, 2.0, -1.0], [0.5, 4.0, -1.0].into_iter()),
            2.5
        );
    }

    fn config(rank: usize, ridge: f64, repeats: usize) -> EvalConfig {
        let base = Hyper {
            rank,
            ridge,
            personal_ridge: 1.0,
            shape_bandwidth: f64::INFINITY,
            appearance_bandwidth: f64::INFINITY,
            iterations: 5,
        };
        EvalConfig {
            repeats,
            seed: 11,
            search: Search {
                ranks: vec![rank],
                ridges: vec![ridge],
                personal_ridges: vec![1.0],
                bandwidths: vec![f64::INFINITY],
                appearance_bandwidths: None,
                folds: 2,
                metric: Default::default(),
            },
            base,
            every_repeat: false,
        }
    }

    /// Every figure of the last repetition recomputed from the data and the regressors it reports,
    /// by dense products: ŷ = neutral + B (Aᵀ (x − x_neutral)), RAE = Σ|y − ŷ| / Σ|y − y_neutral|
    /// pooled over the test images, and per image; Copy from the source it names.
    #[test]
    fn rae_equals_an_independent_computation() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let (d, v, p) = (9, 4, 7);
        let base_t = DMatrix::from_fn(d, v, |_, _| rng.gen_range(-2.0..2.0));
        let extra = DMatrix::from_fn(d, v, |_, _| rng.gen_range(-1.0..1.0));
        let (data, _) = dataset(&mut rng, p, (d, v, 6), 0.3, &|i| {
            &base_t + &extra * (i as f64 / 3.0)
        });
        let prep = Prepared::new(&data);
        let r = evaluate(&data, &prep, &config(2, 0.1, 2), &mut |_| {}).unwrap();
        assert_eq!(r.repeats, 2);
        for m in METHODS {
            assert_eq!(r.pooled[m].len(), 2, "{m}");
        }
        assert!(r.pooled["direct_warp"].iter().all(|&x| x == 1.0));

        // The test half: p − p/2 distinct subjects, each with its regressors.
        let test: Vec<usize> = r.last_regressors.keys().copied().collect();
        assert_eq!(test.len(), p - p / 2);
        assert_eq!(r.last.len(), test.len() * 6);
        let col = |v: &[f32]| DMatrix::from_iterator(v.len(), 1, v.iter().map(|&x| f64::from(x)));
        let col64 = |v: &[f64]| DMatrix::from_column_slice(v.len(), 1, v);
        let mut num: BTreeMap<&str, f64> = BTreeMap::new();
        let mut den = 0.0;
        for im in &r.last {
            let s = &data.subjects[im.subject];
            let sample = &s.samples[im.sample];
            let (y, y0) = (col(&sample.appearance), col(&s.neutral_appearance));
            let dx = col64(&sample.shape) - col64(&s.neutral_shape);
            let d_im = (&y - &y0).abs().sum();
            assert!((im.denominator - d_im).abs() <= 1e-9 * d_im);
            den += d_im;
            let (generic, per_spec, personal) = &r.last_regressors[&im.subject];
            for (name, reg) in [
                ("generic", generic),
                ("per_spec", per_spec),
                ("personal", personal),
            ] {
                let e = (&y - (&y0 + &reg.b * (reg.a.transpose() * &dx)))
                    .abs()
                    .sum();
                *num.entry(name).or_default() += e;
                let want = e / d_im;
                assert!((im.rae[name] - want).abs() <= 1e-9 * want, "{name}");
            }
            // Copy: another test subject's change for the same label.
            let (o, k) = im.copy_source.expect("every label is in every subject");
            assert_ne!(o, im.subject);
            assert!(test.contains(&o));
            assert_eq!(data.subjects[o].labels[k], s.labels[im.sample]);
            let os = &data.subjects[o];
            let pred = &y0 + col(&os.samples[k].appearance) - col(&os.neutral_appearance);
            let e = (&y - pred).abs().sum();
            *num.entry("copy").or_default() += e;
            assert!((im.rae["copy"] - e / d_im).abs() <= 1e-6 * e / d_im);
        }
        for (name, e) in num {
            let got = *r.pooled[name].last().unwrap();
            assert!(
                (got - e / den).abs() <= 1e-9,
                "{name}: {got} vs {}",
                e / den
            );
        }
        // Per image: the mean of the ratios of images whose denominator is at least a tenth of the
        // median (none is that small here: all are kept).
        for m in METHODS {
            let want = r.last.iter().map(|im| im.rae[m]).sum::<f64>() / r.last.len() as f64;
            let got = *r.per_image[m].last().unwrap();
            assert!((got - want).abs() <= 1e-9 * want, "{m}");
        }
        // The order of Table 1 on this data: Per-Spec fits each test subject's own images.
        let last = |m: &str| *r.pooled[m].last().unwrap();
        assert!(last("per_spec") < last("generic") && last("generic") < 1.0);
        let json = r.to_json();
        assert_eq!(json["repeats"], 2);
        let mean = (r.pooled["generic"][0] + r.pooled["generic"][1]) / 2.0;
        assert!((json["methods"]["generic"]["mean"].as_f64().unwrap() - mean).abs() < 1e-12);
        assert!(json["hyper"]["shape_bandwidth"].is_null());
    }

    /// Per-Spec at full rank without a ridge on noiseless data is exact: its RAE is 0 (to 1e-6).
    #[test]
    fn per_spec_is_exact_on_noiseless_data() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let (d, v) = (6, 3);
        let ts: Vec<DMatrix<f64>> = (0..4)
            .map(|_| DMatrix::from_fn(d, v, |_, _| rng.gen_range(-3i32..=3) as f64))
            .collect();
        let (data, _) = dataset(&mut rng, 4, (d, v, 5), 0.0, &|i| ts[i].clone());
        let prep = Prepared::new(&data);
        let r = evaluate(&data, &prep, &config(v, 0.0, 1), &mut |_| {}).unwrap();
        assert!(r.pooled["per_spec"][0] < 1e-6, "{:?}", r.pooled);
        assert!(r.last.iter().all(|im| im.rae["per_spec"] < 1e-6));
        // Each subject has its own map: a model shared by them does not fit any exactly.
        assert!(r.pooled["generic"][0] > 1e-3);
    }
}
