//! The personalized appearance predictor of a target: y_Δ = B_t (A_tᵀ Δx).
//!
//! Evaluated as two thin products, first the k-vector z = Aᵀ Δx, then y_Δ = B z as k column updates
//! of length d, so the cost is (v + d)·k multiply-adds per frame and nothing is allocated.

use super::AppearanceError;

/// B_t (d×k) and A_t (v×k), column-major. A zero rank (k = 0) is "direct warp": no change.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Predictor {
    pub d: usize,
    pub v: usize,
    pub k: usize,
    /// d×k, column-major.
    pub b: Vec<f32>,
    /// v×k, column-major.
    pub a: Vec<f32>,
}

impl Predictor {
    /// The direct-warp predictor (no appearance change).
    pub fn zero(d: usize, v: usize) -> Predictor {
        Predictor {
            d,
            v,
            k: 0,
            b: Vec::new(),
            a: Vec::new(),
        }
    }

    pub fn is_zero(&self) -> bool {
        self.k == 0
    }

    /// Checks that the matrices have the sizes the dimensions claim (call after deserializing).
    pub fn validate(&self) -> Result<(), AppearanceError> {
        let check = |what, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(AppearanceError::PredictorSize {
                    what,
                    got,
                    expected,
                })
            }
        };
        // Saturating: a product that overflows cannot be the length of a real buffer either.
        check("B", self.b.len(), self.d.saturating_mul(self.k))?;
        check("A", self.a.len(), self.v.saturating_mul(self.k))
    }

    /// Checks that the predictor maps the shape changes of `v / 2` points onto a template of `d`
    /// pixels, and that its matrices hold what its dimensions claim. A zero predictor (direct warp)
    /// predicts nothing, so only its `v` must agree.
    pub fn check_fits(&self, d: usize, v: usize) -> Result<(), AppearanceError> {
        self.validate()?;
        if self.v != v {
            return Err(AppearanceError::PredictorPoints {
                values: self.v,
                points: v / 2,
            });
        }
        if self.k > 0 && self.d != d {
            return Err(AppearanceError::PredictorPixels {
                pixels: self.d,
                template: d,
            });
        }
        Ok(())
    }

    /// y_Δ = B (Aᵀ Δx): `dx` has v values (template-normalized shape change, x0,y0,x1,y1,…), `out` d.
    /// `scratch` holds k values. Allocates nothing once `scratch` has capacity k.
    ///
    /// A zero predictor writes zeros (no change). Inconsistent sizes (matrices that fail
    /// [`Predictor::validate`], or slices of other lengths than v and d) are an error: a mismatch
    /// must never pass for "no change".
    pub fn predict(
        &self,
        dx: &[f64],
        scratch: &mut Vec<f32>,
        out: &mut [f32],
    ) -> Result<(), AppearanceError> {
        let check = |what, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(AppearanceError::PredictorSize {
                    what,
                    got,
                    expected,
                })
            }
        };
        check("the shape change", dx.len(), self.v)?;
        check("the output", out.len(), self.d)?;
        self.validate()?;
        out.fill(0.0);
        if self.k == 0 {
            return Ok(());
        }
        scratch.clear();
        // z in f64: A's columns are summed over v ≈ 132 terms of mixed sign.
        scratch.extend(
            self.a
                .chunks_exact(self.v)
                .map(|col| col.iter().zip(dx).map(|(&a, &x)| a as f64 * x).sum::<f64>() as f32),
        );
        for (col, &z) in self.b.chunks_exact(self.d).zip(scratch.iter()) {
            for (o, &b) in out.iter_mut().zip(col) {
                *o += b * z;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};

    #[test]
    fn predict_matches_a_dense_product() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (d, v, k) = (257, 132, 10);
        let b: Vec<f32> = (0..d * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..v * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let dx: Vec<f64> = (0..v).map(|_| rng.gen_range(-2.0..2.0)).collect();
        let p = Predictor {
            d,
            v,
            k,
            b: b.clone(),
            a: a.clone(),
        };
        p.validate().unwrap();
        let mut scratch = Vec::with_capacity(k);
        let cap = scratch.capacity();
        let mut out = vec![0.0; d];
        p.predict(&dx, &mut scratch, &mut out).unwrap();
        assert_eq!(scratch.capacity(), cap, "scratch reallocated");

        let bm = DMatrix::from_iterator(d, k, b.iter().map(|&x| x as f64));
        let am = DMatrix::from_iterator(v, k, a.iter().map(|&x| x as f64));
        let want = &bm * (am.transpose() * DVector::from_vec(dx));
        // f32 storage of z and of the accumulation: relative error below 1e-5 of the scale.
        let scale = want.amax();
        for i in 0..d {
            assert!(
                (out[i] as f64 - want[i]).abs() < 1e-5 * scale,
                "{i}: {} vs {}",
                out[i],
                want[i]
            );
        }
    }

    #[test]
    fn zero_predictors_give_no_change_and_mismatches_are_errors() {
        let mut out = vec![1.0; 5];
        let mut s = Vec::new();
        Predictor::zero(5, 4)
            .predict(&[1.0; 4], &mut s, &mut out)
            .unwrap();
        assert!(out.iter().all(|&x| x == 0.0));
        let bad = Predictor {
            d: 5,
            v: 4,
            k: 2,
            b: vec![1.0; 3],
            a: vec![1.0; 8],
        };
        assert!(bad.validate().is_err());
        out.fill(1.0);
        let err = bad.predict(&[1.0; 4], &mut s, &mut out).unwrap_err();
        assert_eq!(err.to_string(), "predictor: B has 3 values, expected 10");
        let good = Predictor {
            d: 5,
            v: 4,
            k: 2,
            b: vec![1.0; 10],
            a: vec![1.0; 8],
        };
        let err = good.predict(&[1.0; 3], &mut s, &mut out).unwrap_err();
        assert_eq!(
            err.to_string(),
            "predictor: the shape change has 3 values, expected 4"
        );
        assert!(good.predict(&[1.0; 4], &mut s, &mut out[..4]).is_err());
        // Nothing was written by the failed calls: a mismatch is never passed off as "no change".
        assert!(out.iter().all(|&x| x == 1.0));
        good.predict(&[1.0; 4], &mut s, &mut out).unwrap();
        assert!(out.iter().all(|&x| x == 8.0));
    }

    #[test]
    fn check_fits_names_the_size_that_disagrees() {
        let p = Predictor {
            d: 5,
            v: 136,
            k: 1,
            b: vec![0.0; 5],
            a: vec![0.0; 136],
        };
        assert_eq!(
            p.check_fits(5, 132).unwrap_err().to_string(),
            "predictor: maps 136 shape values but the template has 66 points (132 values)"
        );
        let p = Predictor {
            v: 132,
            a: vec![0.0; 132],
            ..p
        };
        assert_eq!(
            p.check_fits(7, 132).unwrap_err().to_string(),
            "predictor: predicts 5 pixels but the template has 7"
        );
        p.check_fits(5, 132).unwrap();
        // Direct warp predicts nothing: any d fits.
        Predictor::zero(0, 132).check_fits(7, 132).unwrap();
    }
}
