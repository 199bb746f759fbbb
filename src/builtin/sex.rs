//! The apparent-sex classifier that ships with the pool: a linear discriminant on recognizer
//! embeddings, fitted on the London set (a model trained on it, so it may ship; the embeddings of
//! single people may not).
//!
//! Why linear: the recognizer's 128-d embedding carries apparent sex strongly (a nearest-neighbour
//! vote over the London people already separates it), so a Fisher discriminant with a small ridge,
//! w = (Σ_w + λI)⁻¹ (μ_female − μ_male), bias at the midpoint of the class means, is enough; it is
//! closed-form and deterministic, and 129 numbers hold it. Its accuracy is measured leaving one
//! person (both of their photos) out of the fit at a time.

use nalgebra::{DMatrix, DVector};

use super::{Sex, SexClassifier};

/// The ridge, as a fraction of the mean within-class variance per dimension.
pub const RIDGE: f64 = 0.05;

/// The discriminant fitted on `samples` (embedding, sex); `loo_accuracy` and `neutral_accuracy`
/// are left at 0 for the caller to measure. `None` when a class is empty or the system is singular.
pub fn fit(samples: &[(&[f32], Sex)]) -> Option<SexClassifier> {
    let dim = samples.first()?.0.len();
    let mean_of = |sex: Sex| {
        let rows: Vec<&[f32]> = samples.iter().filter(|s| s.1 == sex).map(|s| s.0).collect();
        if rows.is_empty() || rows.iter().any(|r| r.len() != dim) {
            return None;
        }
        let mut m = DVector::zeros(dim);
        for r in &rows {
            m += DVector::from_iterator(dim, r.iter().map(|&v| v as f64));
        }
        Some(m / rows.len() as f64)
    };
    let (mf, mm) = (mean_of(Sex::Female)?, mean_of(Sex::Male)?);
    let mut cov = DMatrix::zeros(dim, dim);
    for (e, sex) in samples {
        let x = DVector::from_iterator(dim, e.iter().map(|&v| v as f64));
        let d = x - if *sex == Sex::Female { &mf } else { &mm };
        cov += &d * d.transpose();
    }
    cov /= samples.len() as f64;
    let ridge = RIDGE * cov.trace() / dim as f64;
    for i in 0..dim {
        cov[(i, i)] += ridge;
    }
    let w = cov.cholesky()?.solve(&(&mf - &mm));
    let bias = -w.dot(&((&mf + &mm) / 2.0));
    if !(bias.is_finite() && w.iter().all(|v| v.is_finite())) {
        return None;
    }
    Some(SexClassifier {
        weights: w.iter().map(|&v| v as f32).collect(),
        bias: bias as f32,
        loo_accuracy: 0.0,
        neutral_accuracy: 0.0,
    })
}

/// The fraction of `tests` that `classifier` gets right.
pub fn accuracy(classifier: &SexClassifier, tests: &[(&[f32], Sex)]) -> f64 {
    let right = tests
        .iter()
        .filter(|(e, s)| classifier.classify(e) == *s)
        .count();
    right as f64 / tests.len().max(1) as f64
}

/// One person for [`leave_one_out`]: their photos' embeddings, their sex, the embedding to test.
pub type PersonSamples<'a> = (Vec<&'a [f32]>, Sex, &'a [f32]);

/// Leave-one-person-out accuracy: `people[i]` is (that person's photos' embeddings, their sex,
/// the embedding to test: their neutral); each person is classified by a fit on everyone else.
pub fn leave_one_out(people: &[PersonSamples]) -> Option<f64> {
    let mut right = 0;
    for (i, (_, sex, test)) in people.iter().enumerate() {
        let train: Vec<(&[f32], Sex)> = people
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .flat_map(|(_, (photos, s, _))| photos.iter().map(move |e| (*e, *s)))
            .collect();
        if fit(&train)?.classify(test) == *sex {
            right += 1;
        }
    }
    Some(right as f64 / people.len().max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_two_clouds_and_refuses_one_class() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        // Two clouds 1.0 apart along dimension 3, noise 0.2 in 16 dimensions.
        let mut rows = Vec::new();
        for k in 0..80 {
            let sex = if k % 2 == 0 { Sex::Female } else { Sex::Male };
            let mut e: Vec<f32> = (0..16).map(|_| rng.gen_range(-0.35..0.35)).collect();
            e[3] += if sex == Sex::Female { 0.5 } else { -0.5 };
            rows.push((e, sex));
        }
        let samples: Vec<(&[f32], Sex)> = rows.iter().map(|(e, s)| (e.as_slice(), *s)).collect();
        let c = fit(&samples).unwrap();
        assert!(accuracy(&c, &samples) > 0.97);
        assert!(c.weights[3] > 0.0, "female is positive");
        let people: Vec<PersonSamples> = samples.iter().map(|(e, s)| (vec![*e], *s, *e)).collect();
        assert!(leave_one_out(&people).unwrap() > 0.95);
        // Swapped labels: a classifier that gets everything wrong.
        let swapped: Vec<(&[f32], Sex)> = samples
            .iter()
            .map(|(e, s)| {
                (
                    *e,
                    if *s == Sex::Female {
                        Sex::Male
                    } else {
                        Sex::Female
                    },
                )
            })
            .collect();
        assert!(accuracy(&c, &swapped) < 0.03);
        let females: Vec<(&[f32], Sex)> = samples
            .iter()
            .filter(|s| s.1 == Sex::Female)
            .cloned()
            .collect();
        assert!(fit(&females).is_none());
        assert!(fit(&[]).is_none());
    }
}
