//! The T_A update of Personal (Eq. 10 of the paper), solved matrix-free: preconditioned conjugate
//! gradients on the generalized Sylvester equation
//!
//! ```text
//!   𝒜(T) := Σ_i G_i T H_i + λ_A T = R,   H_i = (k_x,i k_x,iᵀ) ⊗ N_i,  N_i = B_iᵀ B_i,
//! ```
//!
//! which is (Σ_i H_i ⊗ G_i + λ_A I) vec T = vec R with (v·k·p)² entries — 34 GB at the paper's
//! size — so it is never formed. With A_i = T (k_x,i ⊗ I_k) = Σ_j k_x,i\[j\] T^{(j)}, the product is
//! G_i T H_i = (G_i A_i N_i)(k_x,iᵀ ⊗ I_k): per subject a v×v·v×k and a v×k·k×k product, then the
//! v×k result spread into the p column blocks with weights k_x,i\[j\]. Both the gather
//! (T ↦ all A_i) and the spread are single gemms once T (v×kp) is read as a (v·k)×p matrix:
//! column j of that view is vec of block j.
//!
//! 𝒜 is symmetric positive semidefinite (⟨S, 𝒜T⟩ = Σ_i tr((S L_i)ᵀ G_i (T L_i) N_i) + λ⟨S,T⟩ with
//! G_i, N_i ⪰ 0), definite when λ_A > 0. CG on it from a warm start decreases the quadratic it
//! minimizes at every iteration, so an unconverged solve still never increases the ALS energy.
//!
//! # Preconditioner
//! The nearest Kronecker product (Van Loan–Pitsianis) of Σ_i H_i ⊗ G_i: the rearrangement
//! Σ_i vec(H_i) vec(G_i)ᵀ has rank ≤ p and its best rank-one approximation H ⊗ G comes from a power
//! iteration that needs only the Gram matrices ⟨H_i, H_j⟩ = (k_x,i·k_x,j)² ⟨N_i, N_j⟩ and
//! ⟨G_i, G_j⟩ — p×p, never a kp×kp product per pair. H (kp×kp) is itself a sum of p Kronecker
//! products, so the same fit gives H ≈ K ⊗ N (p×p, k×k). The preconditioner is then
//! (G ⊗ K ⊗ N + λ_A I)⁻¹, applied exactly through the eigenvectors of the three small factors (the
//! ridge shares their eigenbasis). Cost per application O(v²kp + vkp² + vk²p), below one operator
//! application. With one subject it is the exact inverse.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector, SymmetricEigen};

/// The operator 𝒜 of the module doc for one ALS step.
pub(crate) struct Sylvester<'a> {
    pub g: &'a [&'a DMatrix<f64>],
    /// N_i = B_iᵀ B_i, k×k.
    pub n: &'a [DMatrix<f64>],
    /// p×p; column i is subject i's shape-kernel vector k_x,i.
    pub kx: &'a DMatrix<f64>,
    pub lambda: f64,
    pub k: usize,
}

/// T (v×kp) as the (v·k)×p matrix whose column j is vec of T's j-th block.
pub(crate) fn blocks(t: &DMatrix<f64>, k: usize) -> DMatrixView<'_, f64> {
    let p = t.ncols().checked_div(k).unwrap_or(0);
    DMatrixView::from_slice(t.as_slice(), t.nrows() * k, p)
}

pub(crate) fn blocks_mut(t: &mut DMatrix<f64>, k: usize) -> DMatrixViewMut<'_, f64> {
    let p = t.ncols().checked_div(k).unwrap_or(0);
    let rows = t.nrows() * k;
    DMatrixViewMut::from_slice(t.as_mut_slice(), rows, p)
}

/// Column i of a (r·k)×p matrix as an r×k matrix view.
pub(crate) fn block(all: &DMatrix<f64>, r: usize, k: usize, i: usize) -> DMatrixView<'_, f64> {
    DMatrixView::from_slice(&all.as_slice()[i * r * k..(i + 1) * r * k], r, k)
}

impl Sylvester<'_> {
    pub fn v(&self) -> usize {
        self.g.first().map_or(0, |g| g.nrows())
    }

    pub fn p(&self) -> usize {
        self.g.len()
    }

    pub fn apply(&self, t: &DMatrix<f64>) -> DMatrix<f64> {
        let (v, k, p) = (self.v(), self.k, self.p());
        // All A_i at once: column i of `a_all` is vec(A_i).
        let a_all = blocks(t, k) * self.kx;
        let mut f_all = DMatrix::zeros(v * k, p);
        per_subject(&mut f_all, |i, out| {
            let ga = self.g[i] * block(&a_all, v, k, i);
            out.copy_from_slice((ga * &self.n[i]).as_slice());
        });
        let mut out = DMatrix::zeros(v, k * p);
        blocks_mut(&mut out, k).gemm(1.0, &f_all, &self.kx.transpose(), 0.0);
        out += t * self.lambda;
        out
    }
}

/// Fills column i of `out` (one column per subject) with `f(i, column)`, subjects split over the
/// available cores: the loops over subjects dominate the ALS.
pub(crate) fn per_subject(out: &mut DMatrix<f64>, f: impl Fn(usize, &mut [f64]) + Sync) {
    let (rows, p) = out.shape();
    if rows == 0 || p == 0 {
        return;
    }
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(p);
    let per = p.div_ceil(threads);
    let f = &f;
    std::thread::scope(|scope| {
        for (t, chunk) in out.as_mut_slice().chunks_mut(rows * per).enumerate() {
            scope.spawn(move || {
                for (m, col) in chunk.chunks_mut(rows).enumerate() {
                    f(t * per + m, col);
                }
            });
        }
    });
}

/// a·b with the rows of `a` split over the available cores (the d-row products of the T_B step).
pub(crate) fn par_mul(a: DMatrixView<'_, f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let (m, n) = (a.nrows(), b.ncols());
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
    if threads < 2 || m < 1024 {
        return a * b;
    }
    let per = m.div_ceil(threads);
    let parts: Vec<DMatrix<f64>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..m)
            .step_by(per)
            .map(|start| {
                let rows = a.rows(start, per.min(m - start));
                scope.spawn(move || rows * b)
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    let mut out = DMatrix::zeros(m, n);
    let mut start = 0;
    for part in parts {
        out.rows_mut(start, part.nrows()).copy_from(&part);
        start += part.nrows();
    }
    out
}

/// Coefficients of the best Kronecker approximation A ⊗ B of Σ_i c_i a_i ⊗ b_i, given the Gram
/// matrices of the a_i and of the b_i: A = Σ γ_i a_i with ‖A‖_F = 1 and B = Σ δ_i b_i optimal for
/// that A. Power iteration on the rearranged (rank ≤ p) matrix; with c, Grams ≥ 0 (inner products of
/// PSD matrices) the coefficients stay ≥ 0, so A and B are PSD.
pub(crate) fn nearest_kronecker(
    c: &[f64],
    gram_a: &DMatrix<f64>,
    gram_b: &DMatrix<f64>,
) -> (Vec<f64>, Vec<f64>) {
    let p = c.len();
    let norm_a = |g: &DVector<f64>| g.dot(&(gram_a * g)).max(0.0).sqrt();
    let mut gamma = DVector::from_element(p, 1.0);
    let n0 = norm_a(&gamma);
    if n0 <= 0.0 || !n0.is_finite() {
        return (vec![0.0; p], vec![0.0; p]);
    }
    gamma /= n0;
    let cv = DVector::from_column_slice(c);
    for _ in 0..300 {
        let delta = (gram_a * &gamma).component_mul(&cv);
        let mut next = (gram_b * &delta).component_mul(&cv);
        let nn = norm_a(&next);
        if nn <= 0.0 || !nn.is_finite() {
            break;
        }
        next /= nn;
        let change = (&next - &gamma).norm();
        gamma = next;
        if change <= 1e-12 * gamma.norm() {
            break;
        }
    }
    let delta = (gram_a * &gamma).component_mul(&cv);
    (
        gamma.iter().cloned().collect(),
        delta.iter().cloned().collect(),
    )
}

/// (G ⊗ K ⊗ N + λ I)⁻¹ through the eigenvectors of its factors.
pub(crate) struct KronPreconditioner {
    qg: DMatrix<f64>,
    qgt: DMatrix<f64>,
    qk: DMatrix<f64>,
    qn: DMatrix<f64>,
    /// 1 / (d_g[a] d_K[m] d_N[n] + λ), laid out like T (v × kp, column m·k + n).
    inv: DMatrix<f64>,
    k: usize,
}

fn psd_eigen(m: DMatrix<f64>) -> (DMatrix<f64>, Vec<f64>) {
    let m = (&m + m.transpose()) * 0.5;
    let eig = SymmetricEigen::new(m);
    let d = eig.eigenvalues.iter().map(|&x| x.max(0.0)).collect();
    (eig.eigenvectors, d)
}

impl KronPreconditioner {
    /// `gram_g` is ⟨G_i, G_j⟩ (fixed over the ALS, so computed once by the caller).
    pub fn new(sys: &Sylvester<'_>, gram_g: &DMatrix<f64>) -> KronPreconditioner {
        let (v, k, p) = (sys.v(), sys.k, sys.p());
        let kk = sys.kx.tr_mul(sys.kx).map(|x| x * x); // (k_x,i · k_x,j)²
        let gram_n = DMatrix::from_fn(p, p, |i, j| sys.n[i].dot(&sys.n[j]));
        let gram_h = kk.component_mul(&gram_n);
        // Σ H_i ⊗ G_i ≈ H ⊗ G, then H = Σ α_i (k_x,i k_x,iᵀ) ⊗ N_i ≈ K ⊗ N.
        let (alpha, beta) = nearest_kronecker(&vec![1.0; p], &gram_h, gram_g);
        let (gamma, delta) = nearest_kronecker(&alpha, &kk, &gram_n);
        let mut g = DMatrix::zeros(v, v);
        let mut n = DMatrix::zeros(k, k);
        let mut kmat = DMatrix::zeros(p, p);
        for i in 0..p {
            g += sys.g[i] * beta[i];
            n += &sys.n[i] * delta[i];
            let kx = sys.kx.column(i);
            kmat += kx * kx.transpose() * gamma[i];
        }
        let (qg, dg) = psd_eigen(g);
        let (qk, dk) = psd_eigen(kmat);
        let (qn, dn) = psd_eigen(n);
        let mut prod = DMatrix::from_fn(v, k * p, |a, c| dg[a] * dk[c / k] * dn[c % k]);
        let max = prod.iter().cloned().fold(0.0, f64::max);
        let floor = if sys.lambda > 0.0 {
            0.0
        } else if max > 0.0 {
            1e-10 * max
        } else {
            1.0
        };
        prod.apply(|x| *x = 1.0 / (*x + sys.lambda + floor));
        KronPreconditioner {
            qgt: qg.transpose(),
            qg,
            qk,
            qn,
            inv: prod,
            k,
        }
    }

    pub fn apply(&self, r: &DMatrix<f64>) -> DMatrix<f64> {
        let mut y = &self.qgt * r;
        self.right_n(&mut y, &self.qn);
        let mut y = self.right_k(&y, &self.qk);
        y.component_mul_assign(&self.inv);
        self.right_n(&mut y, &self.qn.transpose());
        let y = self.right_k(&y, &self.qk.transpose());
        &self.qg * y
    }

    /// Each v×k block times `q` (k×k).
    fn right_n(&self, y: &mut DMatrix<f64>, q: &DMatrix<f64>) {
        let k = self.k;
        let p = y.ncols() / k.max(1);
        for j in 0..p {
            let b = y.columns(j * k, k) * q;
            y.columns_mut(j * k, k).copy_from(&b);
        }
    }

    /// The blocks recombined by `q` (p×p): block m = Σ_j q[j, m] block j.
    fn right_k(&self, y: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(y.nrows(), y.ncols());
        blocks_mut(&mut out, self.k).gemm(1.0, &blocks(y, self.k), q, 0.0);
        out
    }
}

/// y += a·x, elementwise.
fn axpy(y: &mut DMatrix<f64>, a: f64, x: &DMatrix<f64>) {
    for (yi, &xi) in y.as_mut_slice().iter_mut().zip(x.as_slice()) {
        *yi += a * xi;
    }
}

/// Result of a CG solve.
pub(crate) struct CgResult {
    pub x: DMatrix<f64>,
    pub iterations: usize,
    /// ‖R − 𝒜X‖ / ‖R‖ at exit.
    pub residual: f64,
}

/// Preconditioned CG from the warm start `x0`, until ‖R − 𝒜X‖ ≤ tol·‖R‖ or `max_iter`.
pub(crate) fn solve(
    sys: &Sylvester<'_>,
    pre: &KronPreconditioner,
    rhs: &DMatrix<f64>,
    x0: DMatrix<f64>,
    tol: f64,
    max_iter: usize,
) -> CgResult {
    let bnorm = rhs.norm();
    let mut x = x0;
    if bnorm == 0.0 {
        x.fill(0.0);
        return CgResult {
            x,
            iterations: 0,
            residual: 0.0,
        };
    }
    let mut r = rhs - sys.apply(&x);
    let mut z = pre.apply(&r);
    let mut dir = z.clone();
    let mut rz = r.dot(&z);
    let mut it = 0;
    let mut res = r.norm() / bnorm;
    while it < max_iter && res > tol {
        let q = sys.apply(&dir);
        let pq = dir.dot(&q);
        // A semidefinite operator can give a zero curvature direction: nothing more to gain.
        if pq <= 0.0 || !pq.is_finite() || rz <= 0.0 {
            break;
        }
        let alpha = rz / pq;
        axpy(&mut x, alpha, &dir);
        axpy(&mut r, -alpha, &q);
        it += 1;
        res = r.norm() / bnorm;
        z = pre.apply(&r);
        let rz_next = r.dot(&z);
        let beta = rz_next / rz;
        rz = rz_next;
        dir *= beta;
        dir += &z;
    }
    CgResult {
        x,
        iterations: it,
        residual: res,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::regress::tests::random;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn psd(rng: &mut ChaCha8Rng, n: usize, m: usize) -> DMatrix<f64> {
        let x = random(rng, n, m);
        &x * x.transpose()
    }

    /// Test 1 of the issue: CG against the dense Kronecker solve (v=6, k=2, p=3, d=8).
    #[test]
    fn cg_matches_dense_kronecker_solve() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (v, k, p, d) = (6, 2, 3, 8);
        // n_i = 4 < v: each G_i is singular, as on real data; the ridge makes the system definite.
        let gs: Vec<DMatrix<f64>> = (0..p).map(|_| psd(&mut rng, v, 4)).collect();
        let bs: Vec<DMatrix<f64>> = (0..p).map(|_| random(&mut rng, d, k)).collect();
        let ns: Vec<DMatrix<f64>> = bs.iter().map(|b| b.tr_mul(b)).collect();
        let kx = DMatrix::from_fn(p, p, |_, _| rng.gen_range(0.2..1.0));
        let lambda = 0.05;
        let rhs = random(&mut rng, v, k * p);
        let grefs: Vec<&DMatrix<f64>> = gs.iter().collect();
        let sys = Sylvester {
            g: &grefs,
            n: &ns,
            kx: &kx,
            lambda,
            k,
        };
        let gram_g = DMatrix::from_fn(p, p, |i, j| gs[i].dot(&gs[j]));
        let pre = KronPreconditioner::new(&sys, &gram_g);
        let res = solve(&sys, &pre, &rhs, DMatrix::zeros(v, k * p), 1e-13, 500);

        let mut dense = DMatrix::identity(v * k * p, v * k * p) * lambda;
        for i in 0..p {
            let kxi = kx.column(i);
            let h = (kxi * kxi.transpose()).kronecker(&ns[i]);
            dense += h.kronecker(&gs[i]);
        }
        let b = DVector::from_column_slice(rhs.as_slice());
        let x = dense.clone().cholesky().unwrap().solve(&b);
        let ours = DVector::from_column_slice(res.x.as_slice());
        assert!(
            (&ours - &x).norm() <= 1e-8 * x.norm(),
            "CG {} iterations, differs by {}",
            res.iterations,
            (&ours - &x).norm() / x.norm()
        );
        // The operator itself, on a random T.
        let t = random(&mut rng, v, k * p);
        let lhs = DVector::from_column_slice(sys.apply(&t).as_slice());
        let want = &dense * DVector::from_column_slice(t.as_slice());
        assert!((&lhs - &want).norm() <= 1e-12 * want.norm());
    }

    /// The preconditioner applies the exact inverse of G ⊗ K ⊗ N + λI, and with one subject that
    /// is the operator's inverse: CG converges in one step.
    #[test]
    fn preconditioner_is_exact_for_one_subject() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (v, k) = (5, 3);
        let g = psd(&mut rng, v, 3);
        let b = random(&mut rng, 7, k);
        let ns = vec![b.tr_mul(&b)];
        let kx = DMatrix::from_element(1, 1, 0.8);
        let grefs = [&g];
        let sys = Sylvester {
            g: &grefs,
            n: &ns,
            kx: &kx,
            lambda: 0.1,
            k,
        };
        let gram_g = DMatrix::from_element(1, 1, g.dot(&g));
        let pre = KronPreconditioner::new(&sys, &gram_g);
        let t = random(&mut rng, v, k);
        let back = pre.apply(&sys.apply(&t));
        assert!((&back - &t).norm() <= 1e-9 * t.norm());
        let res = solve(&sys, &pre, &sys.apply(&t), DMatrix::zeros(v, k), 1e-10, 10);
        assert!(res.iterations <= 2, "{} iterations", res.iterations);
    }
}
