//! The regressions (see docs/ARCHITECTURE.md, 'The regressions') on sufficient statistics: Generic
//! and Per-Spec are both reduced-rank ridge regressions ([`reduced_rank`]) — Generic on the summed
//! statistics of all training subjects, Per-Spec on one subject's — and Personal ([`personal`], in
//! `personal.rs`) is the kernel-bilinear ALS. Everything here works on C = Y_Δ X_Δᵀ, G = X_Δ X_Δᵀ
//! and ‖Y_Δ‖², never on the images.
//!
//! # Reduced-rank ridge regression, and the metric it is optimal in
//! E(T) = ‖Y − T X‖² + λ‖T‖² = ‖Y‖² − 2⟨T, C⟩ + tr(T W Tᵀ) with W = G + λI. The unconstrained
//! minimizer is T* = C W⁻¹, and completing the square gives E(T) = E(T*) + ‖(T − T*) W^{1/2}‖²_F.
//! So the best rank-k T is the best rank-k approximation of T* *in the W-weighted Frobenius norm*:
//! by Eckart–Young on T* W^{1/2} = C W^{-1/2} = U S Vᵀ, T_k = U_k S_k V_kᵀ W^{-1/2}. We get V_k from
//! the v×v matrix W^{-1/2} CᵀC W^{-1/2} (never a d×v SVD), and return A = W^{-1/2} V_k (so that
//! Aᵀ W A = I: A's columns are whitened shape coordinates) and B = C A = U_k S_k. This is exact for
//! the rank-constrained ridge problem, not an approximation.

use nalgebra::{DMatrix, DMatrixView, SymmetricEigen};

pub use super::personal::{personal, PersonalConfig, PersonalFit, PersonalModel};

/// C_i = Y_Δi X_Δiᵀ (d×v), G_i = X_Δi X_Δiᵀ (v×v), yy = ‖Y_Δi‖²_F, n = n_i. Computed once.
#[derive(Clone, Debug)]
pub struct SubjectStats {
    pub c: DMatrix<f64>,
    pub g: DMatrix<f64>,
    pub yy: f64,
    pub n: usize,
}

impl SubjectStats {
    /// `x` is v×n (shape changes), `y` d×n (appearance changes), one column per image. Columns
    /// beyond the shorter of the two are ignored (with a warning): they have no partner.
    pub fn from_deltas(x: &DMatrix<f64>, y: &DMatrix<f64>) -> SubjectStats {
        let n = x.ncols().min(y.ncols());
        if x.ncols() != y.ncols() {
            tracing::warn!(
                "subject statistics: {} shape columns but {} appearance columns; using {n}",
                x.ncols(),
                y.ncols()
            );
        }
        let x = x.columns(0, n);
        let y = y.columns(0, n);
        // Explicit transposes so that both products go through the blocked gemm.
        let xt = x.transpose();
        SubjectStats {
            c: y * &xt,
            g: x * &xt,
            yy: y.norm_squared(),
            n,
        }
    }

    /// The statistics of the union of the subjects' images (for Generic over many subjects).
    /// Subjects whose dimensions differ from the first one's are skipped with a warning.
    pub fn sum(stats: &[&SubjectStats]) -> SubjectStats {
        let Some(first) = stats.first() else {
            return SubjectStats::empty(0, 0);
        };
        let mut total = SubjectStats::empty(first.c.nrows(), first.g.nrows());
        for (i, s) in stats.iter().enumerate() {
            if s.c.shape() != total.c.shape() || s.g.shape() != total.g.shape() {
                tracing::warn!(
                    "subject statistics {i}: C is {:?}, G is {:?}, expected {:?} and {:?}; skipped",
                    s.c.shape(),
                    s.g.shape(),
                    total.c.shape(),
                    total.g.shape()
                );
                continue;
            }
            total.c += &s.c;
            total.g += &s.g;
            total.yy += s.yy;
            total.n += s.n;
        }
        total
    }

    /// No images: d×v and v×v zeros.
    pub fn empty(d: usize, v: usize) -> SubjectStats {
        SubjectStats {
            c: DMatrix::zeros(d, v),
            g: DMatrix::zeros(v, v),
            yy: 0.0,
            n: 0,
        }
    }

    pub fn d(&self) -> usize {
        self.c.nrows()
    }

    pub fn v(&self) -> usize {
        self.g.nrows()
    }
}

/// The natural scale of a ridge for these statistics, tr(G)/v: the mean variance (times n) of one
/// shape coordinate. Cross-validation grids are best laid out as multiples of it.
pub fn ridge_scale(s: &SubjectStats) -> f64 {
    if s.v() == 0 {
        return 0.0;
    }
    s.g.trace() / s.v() as f64
}

/// Why a regression cannot be applied: two sizes that must agree do not. The regressions are built
/// by training or read from a checked model file, so this is a bug or a bad file, never a zero change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("regression: {what} is {got}, expected {expected}")]
pub struct SizeMismatch {
    pub what: &'static str,
    pub got: usize,
    pub expected: usize,
}

/// Why a regression cannot be used for a target or stored in a model: it is the wrong size, or it
/// would predict no appearance change at all (rank 0, or all-zero factors), which is a direct warp
/// under another name. Never turned into "no change" silently.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegressionError {
    #[error(transparent)]
    Size(#[from] SizeMismatch),
    #[error(
        "{what} has rank 0: it predicts no appearance change (a direct warp, not a model); \
         train with a rank of at least 1, or ask for the direct warp by name"
    )]
    Rank0 { what: String },
    #[error(
        "{what} is zero ({detail}): it predicts no appearance change (a direct warp, not a model); \
         {hint}"
    )]
    Zero {
        what: String,
        detail: String,
        hint: String,
    },
    #[error(
        "{what}: kernel vectors of length {shape} (shape) and {appearance} (appearance), \
         expected {expected} (one per training subject)"
    )]
    KernelLength {
        what: String,
        shape: usize,
        appearance: usize,
        expected: usize,
    },
}

fn agree(what: &'static str, got: usize, expected: usize) -> Result<(), SizeMismatch> {
    if got == expected {
        Ok(())
    } else {
        Err(SizeMismatch {
            what,
            got,
            expected,
        })
    }
}

/// y_Δ = B (Aᵀ x_Δ); B d×k, A v×k.
#[derive(Clone, Debug)]
pub struct LowRank {
    pub b: DMatrix<f64>,
    pub a: DMatrix<f64>,
}

impl LowRank {
    /// The regressor that predicts no change (direct warp).
    pub fn zero(d: usize, v: usize) -> LowRank {
        LowRank {
            b: DMatrix::zeros(d, 0),
            a: DMatrix::zeros(v, 0),
        }
    }

    pub fn rank(&self) -> usize {
        self.b.ncols()
    }

    /// `dx` has v values, `out` d; any other length, or B and A of different ranks, is an error.
    pub fn predict(&self, dx: &[f64], out: &mut [f64]) -> Result<(), SizeMismatch> {
        self.check()?;
        agree("the shape change's length", dx.len(), self.a.nrows())?;
        agree("the output's length", out.len(), self.b.nrows())?;
        out.fill(0.0);
        let dx = DMatrixView::from_slice(dx, dx.len(), 1);
        let z = self.a.tr_mul(&dx);
        for (col, &zj) in self.b.column_iter().zip(z.iter()) {
            for (o, &b) in out.iter_mut().zip(col.iter()) {
                *o += b * zj;
            }
        }
        Ok(())
    }

    /// The squared error Σ ‖Y_Δ − B Aᵀ X_Δ‖² from the statistics alone:
    /// ‖Y‖² − 2⟨B, C A⟩ + ⟨BᵀB, Aᵀ G A⟩. NaN when the dimensions do not match.
    pub fn error(&self, s: &SubjectStats) -> f64 {
        if self.check().is_err() || s.d() != self.b.nrows() || s.v() != self.a.nrows() {
            return f64::NAN;
        }
        if self.rank() == 0 {
            return s.yy;
        }
        let ca = &s.c * &self.a;
        let q = self.a.tr_mul(&(&s.g * &self.a));
        let n = self.b.tr_mul(&self.b);
        s.yy - 2.0 * self.b.dot(&ca) + n.dot(&q)
    }

    /// The per-frame form: f32, column-major (rank 0 is the direct-warp predictor).
    pub fn to_predictor(&self) -> Result<crate::appearance::Predictor, SizeMismatch> {
        self.check()?;
        if self.rank() == 0 {
            return Ok(crate::appearance::Predictor::zero(
                self.b.nrows(),
                self.a.nrows(),
            ));
        }
        Ok(crate::appearance::Predictor {
            d: self.b.nrows(),
            v: self.a.nrows(),
            k: self.rank(),
            b: self.b.iter().map(|&x| x as f32).collect(),
            a: self.a.iter().map(|&x| x as f32).collect(),
        })
    }

    /// ‖B Aᵀ‖_F: from the d×v product when that is the cheaper and small (d·v·k multiply-adds),
    /// else from the k×k Gram matrices, tr((BᵀB)(AᵀA)) ((d+v)·k²). Both through nalgebra's blocked
    /// matrix product (`tr_mul` takes a dot product an entry, some ten times slower: three seconds
    /// for the shipped model's T_B, T_A at every load).
    pub fn norm(&self) -> f64 {
        if self.check().is_err() || self.rank() == 0 {
            return 0.0;
        }
        let (d, v, k) = (self.b.nrows(), self.a.nrows(), self.rank());
        if d.saturating_mul(v) <= 1 << 22 && d * v * k <= (d + v) * k * k {
            return (&self.b * self.a.transpose()).norm();
        }
        let gb = self.b.transpose() * &self.b;
        let ga = self.a.transpose() * &self.a;
        gb.dot(&ga).max(0.0).sqrt()
    }

    /// Refuses a regressor that would predict nothing: rank 0, factors that are all zero, or a map
    /// B Aᵀ below `floor` in Frobenius norm (`floor` = 0 checks only for exact zeros); `what` names
    /// it in the error, `hint` says what to do.
    pub fn require_nonzero(
        &self,
        what: &str,
        floor: f64,
        hint: &str,
    ) -> Result<(), RegressionError> {
        self.check()?;
        if self.rank() == 0 {
            return Err(RegressionError::Rank0 {
                what: what.to_string(),
            });
        }
        let zero = |detail: String| RegressionError::Zero {
            what: what.to_string(),
            detail,
            hint: hint.to_string(),
        };
        if self.b.iter().all(|&x| x == 0.0) {
            return Err(zero(format!(
                "B, {}x{}, is all zeros",
                self.b.nrows(),
                self.b.ncols()
            )));
        }
        if self.a.iter().all(|&x| x == 0.0) {
            return Err(zero(format!(
                "A, {}x{}, is all zeros",
                self.a.nrows(),
                self.a.ncols()
            )));
        }
        let n = self.norm();
        if !n.is_finite() || n <= floor {
            return Err(zero(format!("‖B Aᵀ‖ = {n:.3e}, at most {floor:.3e}")));
        }
        Ok(())
    }

    /// B and A have the same rank (number of columns).
    pub fn check(&self) -> Result<(), SizeMismatch> {
        agree("the rank of A", self.a.ncols(), self.b.ncols())
    }
}

/// W^{-1/2} for a symmetric positive semidefinite W; eigenvalues below a relative 1e-12 count as
/// zero (a pseudo-inverse), so λ = 0 with a singular G still gives a least-squares answer.
pub(crate) fn inv_sqrt_psd(w: &DMatrix<f64>) -> DMatrix<f64> {
    let eig = SymmetricEigen::new(w.clone());
    let max = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let floor = 1e-12 * max;
    let mut q = eig.eigenvectors.clone();
    for (mut col, &l) in q.column_iter_mut().zip(eig.eigenvalues.iter()) {
        col *= if l > floor && l > 0.0 {
            1.0 / l.sqrt()
        } else {
            0.0
        };
    }
    &q * eig.eigenvectors.transpose()
}

/// Reduced-rank ridge regression on summed statistics (see the module doc): Generic (all training
/// subjects) and Per-Spec (one subject). The rank is clamped to min(d, v); rank 0 or empty stats give
/// the zero regressor. `ridge` is absolute (added to G; see [`ridge_scale`]).
pub fn reduced_rank(s: &SubjectStats, rank: usize, ridge: f64) -> LowRank {
    let (d, v) = (s.d(), s.v());
    let rank = rank.min(d).min(v);
    if rank == 0 || s.n == 0 || s.c.ncols() != v {
        return LowRank::zero(d, v);
    }
    let mut w = s.g.clone();
    for i in 0..v {
        w[(i, i)] += ridge.max(0.0);
    }
    let w_is = inv_sqrt_psd(&w);
    let ct = s.c.transpose();
    let ctc = &ct * &s.c;
    let m = &w_is * &ctc * &w_is;
    let m = (&m + m.transpose()) * 0.5;
    let eig = SymmetricEigen::new(m);
    let mut order: Vec<usize> = (0..v).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let mut vk = DMatrix::zeros(v, rank);
    for (col, &i) in order.iter().take(rank).enumerate() {
        vk.set_column(col, &eig.eigenvectors.column(i));
    }
    let a = &w_is * vk;
    let b = &s.c * &a;
    LowRank { b, a }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub(crate) fn random(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.gen_range(-1.0..1.0))
    }

    /// A subject whose Y is a rank-3 map of X plus noise.
    fn subject(rng: &mut ChaCha8Rng, d: usize, v: usize, n: usize) -> (DMatrix<f64>, DMatrix<f64>) {
        let x = random(rng, v, n);
        let t = random(rng, d, 3) * random(rng, 3, v);
        let y = &t * &x + random(rng, d, n) * 0.1;
        (x, y)
    }

    #[test]
    fn the_norm_is_the_frobenius_norm_of_the_product_both_ways() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // Many columns (the product route: dvk < (d+v)k²) and few (the Gram route).
        for (d, v, k) in [(40, 6, 30), (30, 20, 3), (1, 1, 1)] {
            let lr = LowRank {
                b: random(&mut rng, d, k),
                a: random(&mut rng, v, k),
            };
            let want = (&lr.b * lr.a.transpose()).norm();
            assert!((lr.norm() - want).abs() <= 1e-12 * want, "{d}x{v}x{k}");
        }
        // A map that cancels to zero with non-zero factors: B = [u u], A = [w -w].
        let (u, w) = (random(&mut rng, 9, 1), random(&mut rng, 4, 1));
        let minus_w = -&w;
        let lr = LowRank {
            b: DMatrix::from_columns(&[u.column(0), u.column(0)]),
            a: DMatrix::from_columns(&[w.column(0), minus_w.column(0)]),
        };
        assert!(lr.norm() < 1e-12);
    }

    #[test]
    fn error_from_statistics_equals_error_from_raw_data() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (x, y) = subject(&mut rng, 20, 7, 9);
        let s = SubjectStats::from_deltas(&x, &y);
        let lr = LowRank {
            b: random(&mut rng, 20, 2),
            a: random(&mut rng, 7, 2),
        };
        let raw = (&y - &lr.b * lr.a.transpose() * &x).norm_squared();
        let from_stats = lr.error(&s);
        assert!(
            (raw - from_stats).abs() <= 1e-10 * raw,
            "{raw} vs {from_stats}"
        );
        assert_eq!(LowRank::zero(20, 7).error(&s), s.yy);
        // Through predict, column by column, too.
        let mut out = vec![0.0; 20];
        let mut e = 0.0;
        for j in 0..9 {
            let dx: Vec<f64> = x.column(j).iter().cloned().collect();
            lr.predict(&dx, &mut out).unwrap();
            e += out
                .iter()
                .zip(y.column(j).iter())
                .map(|(p, t)| (p - t) * (p - t))
                .sum::<f64>();
        }
        assert!((raw - e).abs() <= 1e-10 * raw);
    }

    #[test]
    fn sum_of_statistics_is_statistics_of_the_union() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let (x1, y1) = subject(&mut rng, 10, 5, 4);
        let (x2, y2) = subject(&mut rng, 10, 5, 6);
        let s = SubjectStats::sum(&[
            &SubjectStats::from_deltas(&x1, &y1),
            &SubjectStats::from_deltas(&x2, &y2),
        ]);
        let u = SubjectStats::from_deltas(
            &DMatrix::from_columns(&x1.column_iter().chain(x2.column_iter()).collect::<Vec<_>>()),
            &DMatrix::from_columns(&y1.column_iter().chain(y2.column_iter()).collect::<Vec<_>>()),
        );
        assert_eq!(s.n, 10);
        assert!((&s.c - &u.c).norm() < 1e-12 && (&s.g - &u.g).norm() < 1e-12);
        assert!((s.yy - u.yy).abs() < 1e-12);
    }

    /// Test 4 of the issue. The independent route: T* = C (G + λI)⁻¹ densely, then Eckart–Young in
    /// the W-metric (module doc) through a full SVD of T* W^{1/2}, with the symmetric square root
    /// W^{1/2} from an SVD of W — no eigen-decomposition of W^{-1/2} CᵀC W^{-1/2} as in the code.
    /// Tolerance 1e-8 relative on the predictions on X and on T itself.
    #[test]
    fn reduced_rank_matches_dense_ridge_and_weighted_svd() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (d, v, n, k, lambda) = (15, 8, 6, 2, 0.3);
        let (x, y) = subject(&mut rng, d, v, n);
        let s = SubjectStats::from_deltas(&x, &y);
        let lr = reduced_rank(&s, k, lambda);
        assert_eq!((lr.b.shape(), lr.a.shape()), ((d, k), (v, k)));

        let w = &x * x.transpose() + DMatrix::identity(v, v) * lambda;
        let t_full = &y * x.transpose() * w.clone().try_inverse().unwrap();
        let wsvd = w.clone().svd(true, true);
        let w_half = wsvd.u.as_ref().unwrap()
            * DMatrix::from_diagonal(&wsvd.singular_values.map(f64::sqrt))
            * wsvd.v_t.as_ref().unwrap();
        let w_half_inv = w_half.clone().try_inverse().unwrap();
        let svd = (&t_full * &w_half).svd(true, true);
        let u = svd.u.unwrap();
        let vt = svd.v_t.unwrap();
        let mut tk = DMatrix::zeros(d, v);
        for j in 0..k {
            tk += u.column(j) * vt.row(j) * svd.singular_values[j];
        }
        let tk = tk * w_half_inv;
        let t_ours = &lr.b * lr.a.transpose();
        let pred_ours = &t_ours * &x;
        let pred_dense = &tk * &x;
        assert!(
            (&pred_ours - &pred_dense).norm() <= 1e-8 * pred_dense.norm(),
            "predictions differ by {}",
            (&pred_ours - &pred_dense).norm()
        );
        assert!((&t_ours - &tk).norm() <= 1e-8 * tk.norm());
        // The objective it minimizes: no rank-k competitor (the Frobenius-truncated T*) does better.
        let obj = |t: &DMatrix<f64>| (&y - t * &x).norm_squared() + lambda * t.norm_squared();
        let plain = t_full.clone().svd(true, true);
        let mut tf = DMatrix::zeros(d, v);
        for j in 0..k {
            tf += plain.u.as_ref().unwrap().column(j)
                * plain.v_t.as_ref().unwrap().row(j)
                * plain.singular_values[j];
        }
        assert!(obj(&t_ours) <= obj(&tf) + 1e-12);
    }

    #[test]
    fn degenerate_inputs_give_zero_regressor() {
        let s = SubjectStats::empty(10, 4);
        assert_eq!(reduced_rank(&s, 3, 1.0).rank(), 0);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (x, y) = subject(&mut rng, 10, 4, 5);
        let s = SubjectStats::from_deltas(&x, &y);
        assert_eq!(reduced_rank(&s, 0, 1.0).rank(), 0);
        assert_eq!(reduced_rank(&s, 99, 1.0).rank(), 4);
        let mut out = vec![1.0; 10];
        let lr = reduced_rank(&s, 2, 1.0);
        assert_eq!(
            lr.predict(&[1.0, 2.0], &mut out),
            Err(SizeMismatch {
                what: "the shape change's length",
                got: 2,
                expected: 4
            })
        );
        assert!(lr.predict(&[1.0; 4], &mut [0.0; 9]).is_err());
        let skewed = LowRank {
            b: lr.b.clone(),
            a: lr.a.columns(0, 1).into_owned(),
        };
        let err = skewed.predict(&[1.0; 4], &mut out).unwrap_err();
        assert_eq!(
            err.to_string(),
            "regression: the rank of A is 1, expected 2"
        );
        assert!(skewed.to_predictor().is_err());
        let p = lr.to_predictor().unwrap();
        assert!(p.validate().is_ok() && p.k == 2);
        // The f32 per-frame predictor agrees with the f64 one.
        let dx: Vec<f64> = x.column(0).iter().cloned().collect();
        lr.predict(&dx, &mut out).unwrap();
        let mut out32 = vec![0.0f32; 10];
        p.predict(&dx, &mut Vec::new(), &mut out32).unwrap();
        let scale = out.iter().map(|o| o.abs()).fold(0.0, f64::max);
        assert!(out
            .iter()
            .zip(&out32)
            .all(|(a, &b)| (a - b as f64).abs() <= 1e-5 * scale));
    }
}
