//! Shape transfer (Eq. 1–2): the source's per-triangle deformations applied to the target's neutral
//! mesh, solved once per target through the (singular) mesh Laplacian.
//!
//! For triangle j with corners (v1, v2, v3), V = [v2−v1, v3−v1] (2×2, columns). The source's
//! deformation is Q_j = V_exp V_neu⁻¹. The target shape X̃ (2×n) minimizes Σ_j ‖X̃ S_j − Q_j V_t,j‖²,
//! where S_j (n×2) picks the two edge vectors, so X̃ L = R with L = Σ_j S_j S_jᵀ and
//! R = Σ_j Q_j V_t,j S_jᵀ.
//!
//! Choices:
//! - **Weights: uniform** (w_j = 1), as in the paper's Eq. 1, except the mouth-interior triangles,
//!   which get w_j = 0: a target photographed with its mouth closed has (nearly) zero-area mouth
//!   triangles, and their terms Q_j V_t,j ≈ 0 would keep its lips shut whatever the source does.
//!   L then depends only on the mesh.
//! - **Singular L.** L is a graph Laplacian: the all-ones vector spans its null space (for a connected
//!   mesh), and R 1 = 0 because S_jᵀ 1 = 0. So X̃₀ = R L⁺ is the minimizer with centroid zero, and the
//!   solution is X̃ = X̃₀ + c 1ᵀ. L⁺ = (L + 11ᵀ/n)⁻¹ − 11ᵀ/n is computed once per target.
//! - **The mouth's opening and width, relative to the face.** The per-triangle deformations open
//!   and widen the target's mouth in proportion to the target's lips: a target with a mouth 25%
//!   narrower than the source's (relative to the face) opens it 25% less. The paper's users study
//!   how far a mouth opens, so four pair terms λ ‖(x_b − x_a) − d_k‖² hold the inner lips' three
//!   upper–lower pairs and the corners (48, 54) ([`PAIRS`]) at d_k = (target neutral's x_b − x_a) + M Δ_k, where
//!   Δ_k is the source pair's change from its neutral and M the rotation of the similarity source
//!   neutral → target neutral scaled by the ratio of their inter-ocular distances (the unit in
//!   which expressions are compared). They add λ(e_b − e_a)
//!   (e_b − e_a)ᵀ to L, which keeps its null space, and λ d_k (e_b − e_a)ᵀ to R, whose rows still
//!   sum to zero. λ = [`PAIR_WEIGHT`].
//! - **Translation.** c = (target neutral's centroid) + ρ · (centroid(source expr) − centroid(source
//!   neutral)), with ρ = face_scale(target neutral) / face_scale(source neutral): the face moves as much,
//!   relative to its size, as the source's did.
//! - **Slivers of the source neutral.** When |det V_neu| < 1e-3 ‖V_neu‖²_F (an angle of about 0.1° for
//!   a right triangle), V_neu⁻¹ amplifies landmark noise without bound; Q_j is then the regularized
//!   solution of min ‖Q V_neu − V_exp‖² + λ ‖Q − I‖², λ = 1e-3 ‖V_neu‖²_F, which tends to the identity
//!   (no deformation) as the triangle degenerates. Elsewhere Q_j is exact.
//!
//! Per frame the work is one 2×2 product per triangle, a scatter into R (2×n), and R L⁺ (2×n · n×n).

use nalgebra::DMatrix;

use crate::{Point, N_POINTS};

use super::{centroid, face_scale, GeometryError, Mesh};

/// A 2×2 matrix, `m[row][col]`.
type M2 = [[f64; 2]; 2];

/// Source-neutral triangles with |det V| / ‖V‖²_F below this are regularized (see the module docs).
const SLIVER_RATIO: f64 = 1e-3;

/// The mouth's pairs (upper or left point, lower or right point): the inner lips and the corners.
/// The mouth's pairs (upper or left point, lower or right point): the inner lips and the corners.
/// (The lids' pairs were tried as well: on the Obama clips they changed the audit's eye figures by
/// −0.05 to 0.00, narrow-eyed targets included, so the lids stay with their triangles.)
pub const PAIRS: [(usize, usize); 4] = [(60, 65), (61, 64), (62, 63), (48, 54)];
/// The weight λ of each pair's term (a triangle's terms weigh 1 each; see the module docs).
pub const PAIR_WEIGHT: f64 = 10.0;

/// The per-target factorization of Eq. 2 (the Laplacian's pseudo-inverse), reused every frame.
#[derive(Debug, Clone)]
pub struct ShapeTransfer {
    triangles: Vec<[usize; 3]>,
    /// V_t,j of the target neutral (the weights are uniform).
    target_edges: Vec<M2>,
    /// L⁺, n×n row-major (symmetric).
    pinv: Vec<f64>,
    target_centroid: Point,
    target_scale: f64,
    /// The target neutral (for the source's similarity to it) and its mouth pairs' vectors.
    target_neutral: Vec<Point>,
    target_pairs: [Point; 4],
    fingerprint: u64,
}

/// The source neutral's part of Q_j, computed once per source: Q_j = V_exp · `m[j]` + `bias[j]`
/// (`m` = V_neu⁻¹ and `bias` = 0 except on slivers).
#[derive(Debug, Clone)]
pub struct PreparedSource {
    m: Vec<M2>,
    bias: Vec<M2>,
    centroid: Point,
    scale: f64,
    /// The source neutral's mouth pairs, and M (source neutral → target neutral, linear part).
    pairs: [Point; 4],
    to_target: M2,
    /// Which mesh this was prepared for (a hash of its triangles).
    fingerprint: u64,
}

impl PreparedSource {
    /// The number of source-neutral triangles that were regularized as slivers.
    pub fn slivers(&self) -> usize {
        self.bias
            .iter()
            .filter(|b| b.iter().flatten().any(|&v| v != 0.0))
            .count()
    }
}

/// The distance between the eye centres (points 36–41 and 42–47).
fn inter_ocular(shape: &[Point]) -> f64 {
    let (l, r) = (centroid(&shape[36..42]), centroid(&shape[42..48]));
    (r[0] - l[0]).hypot(r[1] - l[1])
}

/// The vectors x_b − x_a of the mouth pairs of a shape.
fn pair_vectors(shape: &[Point]) -> [Point; 4] {
    PAIRS.map(|(a, b)| [shape[b][0] - shape[a][0], shape[b][1] - shape[a][1]])
}

fn edges(shape: &[Point], t: &[usize; 3]) -> M2 {
    let (p1, p2, p3) = (shape[t[0]], shape[t[1]], shape[t[2]]);
    [
        [p2[0] - p1[0], p3[0] - p1[0]],
        [p2[1] - p1[1], p3[1] - p1[1]],
    ]
}

fn mul(a: &M2, b: &M2) -> M2 {
    [
        [
            a[0][0] * b[0][0] + a[0][1] * b[1][0],
            a[0][0] * b[0][1] + a[0][1] * b[1][1],
        ],
        [
            a[1][0] * b[0][0] + a[1][1] * b[1][0],
            a[1][0] * b[0][1] + a[1][1] * b[1][1],
        ],
    ]
}

fn inverse(a: &M2) -> Option<M2> {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    (det != 0.0 && det.is_finite()).then(|| {
        [
            [a[1][1] / det, -a[0][1] / det],
            [-a[1][0] / det, a[0][0] / det],
        ]
    })
}

fn fingerprint(triangles: &[[usize; 3]]) -> u64 {
    // FNV-1a: only to catch a PreparedSource used with another mesh, not for security.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &i in triangles.iter().flatten() {
        h = (h ^ i as u64).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn check_shape(shape: &[Point], what: &str) -> Result<(), GeometryError> {
    if shape.len() != N_POINTS {
        return Err(GeometryError::PointCount {
            count: shape.len(),
            expected: N_POINTS,
        });
    }
    match shape
        .iter()
        .position(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        Some(i) => Err(GeometryError::Degenerate(format!(
            "{what}: point {i} is not finite ({:?})",
            shape[i]
        ))),
        None => Ok(()),
    }
}

/// L = Σ_j S_j S_jᵀ for uniform weights: each of the two edge columns e_b − e_a of S_j adds the
/// Laplacian of edge (a, b).
pub(crate) fn laplacian(triangles: &[[usize; 3]], n: usize) -> DMatrix<f64> {
    let mut l = DMatrix::<f64>::zeros(n, n);
    for t in triangles {
        for b in [t[1], t[2]] {
            let a = t[0];
            l[(a, a)] += 1.0;
            l[(b, b)] += 1.0;
            l[(a, b)] -= 1.0;
            l[(b, a)] -= 1.0;
        }
    }
    l
}

/// The system's L: the Laplacian of the weighted triangles plus λ (e_b − e_a)(e_b − e_a)ᵀ for each
/// mouth pair (see the module docs).
pub(crate) fn system_matrix(triangles: &[[usize; 3]], n: usize) -> DMatrix<f64> {
    let mut l = laplacian(triangles, n);
    for (a, b) in PAIRS {
        l[(a, a)] += PAIR_WEIGHT;
        l[(b, b)] += PAIR_WEIGHT;
        l[(a, b)] -= PAIR_WEIGHT;
        l[(b, a)] -= PAIR_WEIGHT;
    }
    l
}

impl ShapeTransfer {
    /// Factors the system for a target's neutral shape on a mesh.
    pub fn new(mesh: &Mesh, target_neutral: &[Point]) -> Result<Self, GeometryError> {
        check_shape(target_neutral, "target neutral")?;
        let n = target_neutral.len();
        if mesh.triangles.is_empty() {
            return Err(GeometryError::Degenerate(
                "the mesh has no triangles".into(),
            ));
        }
        if let Some(t) = mesh
            .triangles
            .iter()
            .find(|t| t.iter().any(|&i| i >= n) || t[0] == t[1] || t[1] == t[2] || t[0] == t[2])
        {
            return Err(GeometryError::Degenerate(format!(
                "mesh triangle {t:?} is not three distinct landmarks below {n}"
            )));
        }
        // The mouth-interior triangles get weight 0: on a target photographed with a closed mouth they
        // have (almost) no area, so Q_j V_t,j ≈ 0 would hold the lips together and the target could
        // never open its mouth. Without them the lips follow the jaw and cheeks, as the source's do.
        let triangles: Vec<[usize; 3]> = mesh
            .triangles
            .iter()
            .zip(mesh.mouth.iter().chain(std::iter::repeat(&false)))
            .filter(|(_, &m)| !m)
            .map(|(t, _)| *t)
            .collect();
        let j = DMatrix::<f64>::from_element(n, n, 1.0 / n as f64);
        let l = system_matrix(&triangles, n);
        // L + 11ᵀ/n is positive definite exactly when the mesh connects all n landmarks.
        let inv = (l + &j).cholesky().map(|c| c.inverse()).ok_or_else(|| {
            GeometryError::Degenerate(format!(
                "the mesh does not connect all {n} landmarks (its Laplacian has rank < n−1)"
            ))
        })?;
        let pinv = inv - j;
        let target_scale = face_scale(target_neutral);
        if target_scale <= 0.0 {
            return Err(GeometryError::Degenerate(
                "target neutral: all points coincide".into(),
            ));
        }
        Ok(ShapeTransfer {
            target_edges: triangles.iter().map(|t| edges(target_neutral, t)).collect(),
            fingerprint: fingerprint(&triangles),
            triangles,
            // nalgebra is column-major; L⁺ is symmetric, so its storage is also row-major.
            pinv: pinv.as_slice().to_vec(),
            target_centroid: centroid(target_neutral),
            target_scale,
            target_neutral: target_neutral.to_vec(),
            target_pairs: pair_vectors(target_neutral),
        })
    }

    /// Precomputes the source neutral's inverses (once per source video).
    pub fn prepare_source(
        &self,
        source_neutral: &[Point],
    ) -> Result<PreparedSource, GeometryError> {
        check_shape(source_neutral, "source neutral")?;
        let scale = face_scale(source_neutral);
        if scale <= 0.0 {
            return Err(GeometryError::Degenerate(
                "source neutral: all points coincide".into(),
            ));
        }
        let (mut m, mut bias) = (
            Vec::with_capacity(self.triangles.len()),
            Vec::with_capacity(self.triangles.len()),
        );
        for t in &self.triangles {
            let v = edges(source_neutral, t);
            let det = v[0][0] * v[1][1] - v[0][1] * v[1][0];
            let norm2 = v.iter().flatten().map(|x| x * x).sum::<f64>();
            let exact = if det.abs() >= SLIVER_RATIO * norm2 {
                inverse(&v)
            } else {
                None
            };
            match exact {
                Some(inv) => {
                    m.push(inv);
                    bias.push([[0.0; 2]; 2]);
                }
                None => {
                    // Q = (V_exp Vᵀ + λI)(V Vᵀ + λI)⁻¹ = V_exp · Vᵀ G⁻¹ + λ G⁻¹. λ > 0 unless the
                    // triangle collapsed to a point, which check_shape's finite points allow only when
                    // three landmarks coincide; then G⁻¹ is taken with λ = scale² instead.
                    let lambda = if norm2 > 0.0 {
                        SLIVER_RATIO * norm2
                    } else {
                        scale * scale
                    };
                    let vt = [[v[0][0], v[1][0]], [v[0][1], v[1][1]]];
                    let mut g = mul(&v, &vt);
                    g[0][0] += lambda;
                    g[1][1] += lambda;
                    let gi = inverse(&g).ok_or_else(|| {
                        GeometryError::Degenerate(format!("source neutral: triangle {t:?}"))
                    })?;
                    m.push(mul(&vt, &gi));
                    bias.push([
                        [lambda * gi[0][0], lambda * gi[0][1]],
                        [lambda * gi[1][0], lambda * gi[1][1]],
                    ]);
                }
            }
        }
        let sim = super::Similarity::fit(source_neutral, &self.target_neutral, None).ok_or_else(
            || GeometryError::Degenerate("source neutral: cannot align it to the target".into()),
        )?;
        // The similarity's rotation, with the ratio of inter-ocular distances as its scale.
        let ratio = inter_ocular(&self.target_neutral) / inter_ocular(source_neutral);
        let (a, b) = (sim.a / sim.scale() * ratio, sim.b / sim.scale() * ratio);
        if !(a.is_finite() && b.is_finite()) {
            return Err(GeometryError::Degenerate(
                "source neutral: its eyes coincide".into(),
            ));
        }
        Ok(PreparedSource {
            m,
            bias,
            centroid: centroid(source_neutral),
            scale,
            pairs: pair_vectors(source_neutral),
            to_target: [[a, -b], [b, a]],
            fingerprint: self.fingerprint,
        })
    }

    /// The target's shape performing `source_expr` relative to a prepared source neutral (both in the
    /// same pose-normalized frame), written into `out` (resized to 66 points; no allocation when it
    /// has the capacity). Errors when `source_expr` is not 66 finite points or `src` was prepared for
    /// another mesh.
    pub fn transfer_prepared(
        &self,
        src: &PreparedSource,
        source_expr: &[Point],
        out: &mut Vec<Point>,
    ) -> Result<(), GeometryError> {
        check_shape(source_expr, "source expression")?;
        if src.fingerprint != self.fingerprint || src.m.len() != self.triangles.len() {
            return Err(GeometryError::Degenerate(
                "the prepared source belongs to another mesh".into(),
            ));
        }
        let n = N_POINTS;
        // R (2×n), column i = r[i].
        let mut r = [[0.0f64; 2]; N_POINTS];
        for (j, t) in self.triangles.iter().enumerate() {
            let mut q = mul(&edges(source_expr, t), &src.m[j]);
            for (qr, br) in q.iter_mut().zip(&src.bias[j]) {
                qr[0] += br[0];
                qr[1] += br[1];
            }
            let a = mul(&q, &self.target_edges[j]);
            // A S_jᵀ: column 0 of A goes to corner 2, column 1 to corner 3, minus both to corner 1.
            for (row, ar) in a.iter().enumerate() {
                r[t[1]][row] += ar[0];
                r[t[2]][row] += ar[1];
                r[t[0]][row] -= ar[0] + ar[1];
            }
        }
        for (k, &(a, b)) in PAIRS.iter().enumerate() {
            let change = [
                source_expr[b][0] - source_expr[a][0] - src.pairs[k][0],
                source_expr[b][1] - source_expr[a][1] - src.pairs[k][1],
            ];
            let m = &src.to_target;
            for row in 0..2 {
                let d = self.target_pairs[k][row] + m[row][0] * change[0] + m[row][1] * change[1];
                r[b][row] += PAIR_WEIGHT * d;
                r[a][row] -= PAIR_WEIGHT * d;
            }
        }
        let ce = centroid(source_expr);
        let rho = self.target_scale / src.scale;
        let c = [
            self.target_centroid[0] + rho * (ce[0] - src.centroid[0]),
            self.target_centroid[1] + rho * (ce[1] - src.centroid[1]),
        ];
        out.clear();
        out.resize(n, c);
        for (k, rk) in r.iter().enumerate() {
            let row = &self.pinv[k * n..(k + 1) * n];
            for (o, &p) in out.iter_mut().zip(row) {
                o[0] += rk[0] * p;
                o[1] += rk[1] * p;
            }
        }
        Ok(())
    }

    /// The target's shape performing the deformation `source_neutral → source_expr` (both in the same
    /// pose-normalized frame). The result's centroid is the target neutral's centroid plus the source's
    /// centroid shift scaled by the ratio of face sizes.
    pub fn transfer(
        &self,
        source_neutral: &[Point],
        source_expr: &[Point],
    ) -> Result<Vec<Point>, GeometryError> {
        let src = self.prepare_source(source_neutral)?;
        let mut out = Vec::with_capacity(N_POINTS);
        self.transfer_prepared(&src, source_expr, &mut out)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{mean_displacement, reference::neutral_66, Similarity};
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn face(scale: f64, dx: f64, dy: f64) -> Vec<Point> {
        neutral_66()
            .iter()
            .map(|p| [p[0] * scale + dx, p[1] * scale + dy])
            .collect()
    }

    /// A different person: the reference, anisotropically stretched and jittered.
    fn other_face(rng: &mut ChaCha8Rng) -> Vec<Point> {
        neutral_66()
            .iter()
            .map(|p| {
                [
                    p[0] * 260.0 + 500.0 + rng.gen_range(-3.0..3.0),
                    p[1] * 320.0 + 300.0 + rng.gen_range(-3.0..3.0),
                ]
            })
            .collect()
    }

    /// An expression: mouth open, brows up, a little noise everywhere.
    fn expression(neutral: &[Point], rng: &mut ChaCha8Rng) -> Vec<Point> {
        let mut e = neutral.to_vec();
        for p in e.iter_mut() {
            p[0] += rng.gen_range(-2.0..2.0);
            p[1] += rng.gen_range(-2.0..2.0);
        }
        for i in [56, 57, 58, 63, 64, 65] {
            e[i][1] += 25.0;
        }
        for p in e[17..=26].iter_mut() {
            p[1] -= 8.0;
        }
        e[48][0] -= 6.0;
        e[54][0] += 6.0;
        e
    }

    fn setup(seed: u64) -> (Mesh, ChaCha8Rng) {
        (
            Mesh::from_shape(&neutral_66()).unwrap(),
            ChaCha8Rng::seed_from_u64(seed),
        )
    }

    fn max_diff(a: &[Point], b: &[Point]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(p, q)| (p[0] - q[0]).abs().max((p[1] - q[1]).abs()))
            .fold(0.0, f64::max)
    }

    #[test]
    fn laplacian_has_rank_n_minus_one() {
        let (mesh, _) = setup(0);
        // The system's triangles: the mouth interior has weight 0.
        let tris: Vec<[usize; 3]> = mesh
            .triangles
            .iter()
            .zip(&mesh.mouth)
            .filter(|(_, &m)| !m)
            .map(|(t, _)| *t)
            .collect();
        assert!(tris.len() < mesh.triangles.len());
        let l = system_matrix(&tris, N_POINTS);
        let sv = l.clone().svd(false, false).singular_values;
        let max = sv.max();
        let rank = sv.iter().filter(|&&s| s > 1e-9 * max).count();
        assert_eq!(rank, N_POINTS - 1);
        let ones = DVector::<f64>::from_element(N_POINTS, 1.0);
        assert!((&l * ones).norm() < 1e-12);
        // The pseudo-inverse's defining identities: L L⁺ L = L and L⁺ 1 = 0.
        let st = ShapeTransfer::new(&mesh, &face(200.0, 0.0, 0.0)).unwrap();
        let pinv = DMatrix::from_row_slice(N_POINTS, N_POINTS, &st.pinv);
        assert!((&l * &pinv * &l - &l).norm() < 1e-9 * l.norm());
        assert!((&pinv * DVector::<f64>::from_element(N_POINTS, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn self_transfer_reproduces_the_expression() {
        let (mesh, mut rng) = setup(1);
        let neutral = other_face(&mut rng);
        let st = ShapeTransfer::new(&mesh, &neutral).unwrap();
        for _ in 0..5 {
            let expr = expression(&neutral, &mut rng);
            let out = st.transfer(&neutral, &expr).unwrap();
            assert!(max_diff(&out, &expr) < 1e-9, "{}", max_diff(&out, &expr));
        }
    }

    #[test]
    fn identity_deformation_gives_the_target_neutral() {
        let (mesh, mut rng) = setup(2);
        let source = face(180.0, 320.0, 240.0);
        let target = other_face(&mut rng);
        let st = ShapeTransfer::new(&mesh, &target).unwrap();
        let out = st.transfer(&source, &source).unwrap();
        assert!(
            max_diff(&out, &target) < 1e-9,
            "{}",
            max_diff(&out, &target)
        );
    }

    /// A similarity T(p) = sRp + t applied to the source's expression: the target's result turns and
    /// scales by sR exactly about its centroid, and its centroid is, by the translation rule,
    /// c_t + ρ (T(c_e) − c_n). (Exactly so when the target's mouth pairs are the similarity image of
    /// the source's, as here: the pair terms add the source's change to the target's own pairs,
    /// which a similarity of the source's frame does not turn. Frames are pose-normalized first.)
    #[test]
    fn a_similarity_of_the_source_moves_the_target_alike() {
        let (mesh, mut rng) = setup(3);
        let source = face(180.0, 320.0, 240.0);
        let target = Similarity {
            a: 1.2 * 0.3f64.cos(),
            b: 1.2 * 0.3f64.sin(),
            tx: 90.0,
            ty: 15.0,
        }
        .apply_all(&source);
        let st = ShapeTransfer::new(&mesh, &target).unwrap();
        let src = st.prepare_source(&source).unwrap();
        let expr = expression(&source, &mut rng);
        let t = Similarity {
            a: 1.3 * 0.4f64.cos(),
            b: 1.3 * 0.4f64.sin(),
            tx: 37.0,
            ty: -21.0,
        };
        let (mut base, mut moved) = (Vec::new(), Vec::new());
        st.transfer_prepared(&src, &expr, &mut base).unwrap();
        st.transfer_prepared(&src, &t.apply_all(&expr), &mut moved)
            .unwrap();
        let (cb, cm) = (centroid(&base), centroid(&moved));
        let linear = Similarity {
            tx: 0.0,
            ty: 0.0,
            ..t
        };
        for (b, m) in base.iter().zip(&moved) {
            let want = linear.apply([b[0] - cb[0], b[1] - cb[1]]);
            assert!((m[0] - cm[0] - want[0]).abs() < 1e-9 && (m[1] - cm[1] - want[1]).abs() < 1e-9);
        }
        let (ce, cn, ct) = (
            t.apply(centroid(&expr)),
            centroid(&source),
            centroid(&target),
        );
        let rho = face_scale(&target) / face_scale(&source);
        assert!((cm[0] - (ct[0] + rho * (ce[0] - cn[0]))).abs() < 1e-9);
        assert!((cm[1] - (ct[1] + rho * (ce[1] - cn[1]))).abs() < 1e-9);
    }

    /// Against the stacked least-squares system of Eq. 1 (four equations per triangle, two per mouth
    /// pair, two centroid rows) solved densely by SVD, with Q_j from nalgebra's inverse.
    #[test]
    fn agrees_with_a_dense_least_squares_solve() {
        let (mesh, mut rng) = setup(4);
        let source = face(180.0, 320.0, 240.0);
        let target = other_face(&mut rng);
        let expr = expression(&source, &mut rng);
        let st = ShapeTransfer::new(&mesh, &target).unwrap();
        let out = st.transfer(&source, &expr).unwrap();

        let n = N_POINTS;
        let nt = mesh.triangles.len();
        let np = PAIRS.len();
        let mut a = DMatrix::<f64>::zeros(4 * nt + 2 * np + 2, 2 * n);
        let mut b = DVector::<f64>::zeros(4 * nt + 2 * np + 2);
        let mat = |s: &[Point], t: &[usize; 3]| {
            nalgebra::Matrix2::new(
                s[t[1]][0] - s[t[0]][0],
                s[t[2]][0] - s[t[0]][0],
                s[t[1]][1] - s[t[0]][1],
                s[t[2]][1] - s[t[0]][1],
            )
        };
        for (j, t) in mesh.triangles.iter().enumerate() {
            if mesh.mouth[j] {
                continue; // weight 0: its rows stay zero
            }
            let q = mat(&expr, t) * mat(&source, t).try_inverse().unwrap();
            let rhs = q * mat(&target, t);
            for r in 0..2 {
                for k in 0..2 {
                    let row = 4 * j + 2 * r + k;
                    a[(row, r * n + t[k + 1])] += 1.0;
                    a[(row, r * n + t[0])] -= 1.0;
                    b[row] = rhs[(r, k)];
                }
            }
        }
        // The mouth pairs, weighted √λ: (x_b − x_a) = (target's) + s R (source's change), with R
        // the rotation of the all-point similarity and s the ratio of the eye-centre distances.
        let sim = Similarity::fit(&source, &target, None).unwrap();
        let eyes = |s: &[Point]| {
            let c = |r: std::ops::Range<usize>| {
                let k = r.len() as f64;
                let (x, y) = s[r]
                    .iter()
                    .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
                [x / k, y / k]
            };
            let (l, r) = (c(36..42), c(42..48));
            (r[0] - l[0]).hypot(r[1] - l[1])
        };
        let k = eyes(&target) / eyes(&source) / sim.scale();
        let rot = nalgebra::Matrix2::new(k * sim.a, -k * sim.b, k * sim.b, k * sim.a);
        let w = PAIR_WEIGHT.sqrt();
        for (p, &(i, j)) in PAIRS.iter().enumerate() {
            let v = |s: &[Point]| nalgebra::Vector2::new(s[j][0] - s[i][0], s[j][1] - s[i][1]);
            let d = v(&target) + rot * (v(&expr) - v(&source));
            for r in 0..2 {
                let row = 4 * nt + 2 * p + r;
                a[(row, r * n + j)] += w;
                a[(row, r * n + i)] -= w;
                b[row] = w * d[r];
            }
        }
        let rho = face_scale(&target) / face_scale(&source);
        let (ce, cn, ct) = (centroid(&expr), centroid(&source), centroid(&target));
        let c0 = 4 * nt + 2 * np;
        for r in 0..2 {
            for i in 0..n {
                a[(c0 + r, r * n + i)] = 1.0 / n as f64;
            }
            b[c0 + r] = ct[r] + rho * (ce[r] - cn[r]);
        }
        let x = a.svd(true, true).solve(&b, 1e-12).unwrap();
        let dense: Vec<Point> = (0..n).map(|i| [x[i], x[n + i]]).collect();
        assert!(max_diff(&out, &dense) < 1e-8, "{}", max_diff(&out, &dense));
        // The transfer did something: the target's mouth opened.
        assert!(mean_displacement(&out, &target) > 1.0);
    }

    #[test]
    fn slivers_are_regularized_toward_no_deformation() {
        let (mesh, mut rng) = setup(5);
        let mut source = face(180.0, 320.0, 240.0);
        // Collapse a triangle of the source neutral onto a line: its Q_j would be unbounded.
        let t = mesh.triangles[mesh.len() / 2];
        source[t[2]] = [
            (source[t[0]][0] + source[t[1]][0]) / 2.0,
            (source[t[0]][1] + source[t[1]][1]) / 2.0,
        ];
        let target = other_face(&mut rng);
        let st = ShapeTransfer::new(&mesh, &target).unwrap();
        let src = st.prepare_source(&source).unwrap();
        assert!(src.slivers() >= 1);
        let mut out = Vec::new();
        st.transfer_prepared(&src, &source, &mut out).unwrap();
        assert!(max_diff(&out, &target) < 1e-9);
        let expr = expression(&source, &mut rng);
        st.transfer_prepared(&src, &expr, &mut out).unwrap();
        assert!(out.iter().all(|p| p[0].is_finite() && p[1].is_finite()));
        assert!(mean_displacement(&out, &target) < 30.0);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let (mesh, _) = setup(6);
        let shape = face(100.0, 0.0, 0.0);
        assert!(ShapeTransfer::new(&mesh, &shape[..60]).is_err());
        let broken = Mesh {
            triangles: vec![[0, 1, 2]],
            mouth: vec![false],
        };
        assert!(matches!(
            ShapeTransfer::new(&broken, &shape),
            Err(GeometryError::Degenerate(_))
        ));
        let st = ShapeTransfer::new(&mesh, &shape).unwrap();
        let mut nan = shape.clone();
        nan[3][0] = f64::NAN;
        assert!(st.transfer(&shape, &nan).is_err());
        assert!(st.transfer(&nan, &shape).is_err());
        let mut out = Vec::new();
        let src = st.prepare_source(&shape).unwrap();
        assert!(st.transfer_prepared(&src, &shape[..65], &mut out).is_err());
        let other = Mesh {
            triangles: mesh.triangles[1..].to_vec(),
            mouth: mesh.mouth[1..].to_vec(),
        };
        let st2 = ShapeTransfer::new(&other, &shape).unwrap();
        assert!(st2.transfer_prepared(&src, &shape, &mut out).is_err());
    }
}
