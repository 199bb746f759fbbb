//! The compact model file (format version 2, the same magic as version 1): what ships inside the
//! binary (`builtin/model/`). It holds only what [`Model::personalize`](super::Model::personalize)
//! needs, with the large d-row matrices quantized to 16 bits, and a [`Provenance`] (where the data
//! came from, its credit, the subjects held out of the training, the command that trained it).
//!
//! What makes it small, exactly or within a stated bound:
//! - **The appearance kernel switched off** (σ_y = ∞, as cross-validation chose for the shipped
//!   model): every kernel value is 1, so B_t = Σ_j T_B^(j) for every target. The file stores that
//!   sum (d×k) instead of T_B (d×kp) and no appearance centres at all; on load T_B is rebuilt as
//!   [Σ_j T_B^(j), 0, …, 0] and the centres as zeros, which personalize to the same B_t **exactly**.
//! - **Otherwise** T_B is stored as its truncated SVD U W (U = T_B V_r, d×r; W = V_rᵀ, r×kp) with
//!   the smallest r that keeps ‖T_B − U W‖ ≤ 10⁻³ ‖T_B‖, and the appearance centres quantized.
//! - **Quantization** ("i16" blobs): each column c is stored as round(x / s_c) in i16 with
//!   s_c = max|x_c| / 32767, so every value is within s_c / 2 = max|x_c| / 65534 of the original.
//!   Small matrices (T_A, the shape centres, A, W) stay f32.
//!
//! ```text
//! payload: u32 header length, the header as JSON, then the blobs the header lists, back to back;
//!          an "f32" blob is rows·cols f32 (column-major), an "i16" blob is cols f32 scales, then
//!          rows·cols i16 (column-major)
//! ```

use std::path::Path;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::{sigma_to_json, Header, Model, ModelError, TrainingInfo, MAGIC};
use crate::appearance::Template;
use crate::geometry::Mesh;
use crate::model::kernel::appearance_feature;
use crate::Point;

/// The format version of the compact file.
pub const VERSION: u32 = 2;

/// Where a shipped model comes from.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Provenance {
    /// The training data and its licence, as it must be credited.
    pub credit: String,
    /// The subjects of the training set that were held out of the training (and of its template).
    pub held_out: Vec<String>,
    /// The command that trained it.
    pub command: String,
}

#[derive(Serialize, Deserialize)]
struct CompactHeader {
    template_shape: Vec<Point>,
    template_size: usize,
    mesh: Mesh,
    info: TrainingInfo,
    shape_sigma: f64,
    appearance_sigma: f64,
    provenance: Provenance,
    /// "sum" (the appearance kernel is off: Σ_j T_B^(j)) or "svd" (U, W).
    t_b: String,
    blobs: Vec<Blob>,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
struct Blob {
    name: String,
    rows: usize,
    cols: usize,
    /// "f32" or "i16".
    encoding: String,
}

/// The relative Frobenius error the truncated SVD of T_B may have.
const SVD_TOLERANCE: f64 = 1e-3;

fn push_f32(out: &mut Vec<u8>, m: &DMatrix<f64>) {
    for x in m.iter() {
        out.extend_from_slice(&(*x as f32).to_le_bytes());
    }
}

/// Per-column scale s_c = max|x_c| / 32767, then round(x / s_c) (see the module doc).
fn push_i16(out: &mut Vec<u8>, m: &DMatrix<f64>) {
    let scales: Vec<f32> = m
        .column_iter()
        .map(|c| (c.amax() / f64::from(i16::MAX)) as f32)
        .collect();
    for s in &scales {
        out.extend_from_slice(&s.to_le_bytes());
    }
    for (c, &s) in m.column_iter().zip(&scales) {
        for &x in c.iter() {
            let q = if s > 0.0 {
                (x / f64::from(s))
                    .round()
                    .clamp(-f64::from(i16::MAX), f64::from(i16::MAX)) as i16
            } else {
                0
            };
            out.extend_from_slice(&q.to_le_bytes());
        }
    }
}

fn centers_matrix(c: &[Vec<f64>]) -> DMatrix<f64> {
    let cols = c.first().map_or(0, |v| v.len());
    DMatrix::from_fn(c.len(), cols, |i, j| c[i][j])
}

/// Σ_j of the p column blocks (width k) of T.
fn block_sum(t: &DMatrix<f64>, k: usize) -> DMatrix<f64> {
    let p = t.ncols().checked_div(k).unwrap_or(0);
    let mut s = DMatrix::zeros(t.nrows(), k);
    for j in 0..p {
        s += t.columns(j * k, k);
    }
    s
}

/// T ≈ U W with U = T V_r (rows×r), W = V_rᵀ (r×cols): the smallest r within [`SVD_TOLERANCE`].
fn truncated(t: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let gram = t.tr_mul(t);
    let eig = nalgebra::SymmetricEigen::new((&gram + gram.transpose()) * 0.5);
    let mut order: Vec<usize> = (0..gram.nrows()).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let total: f64 = eig.eigenvalues.iter().map(|l| l.max(0.0)).sum();
    let mut kept = 0.0;
    let mut r = 0;
    for &i in &order {
        if total - kept <= SVD_TOLERANCE * SVD_TOLERANCE * total {
            break;
        }
        kept += eig.eigenvalues[i].max(0.0);
        r += 1;
    }
    let r = r.max(1).min(order.len());
    let v = DMatrix::from_columns(
        &order[..r]
            .iter()
            .map(|&i| eig.eigenvectors.column(i))
            .collect::<Vec<_>>(),
    );
    (t * &v, v.transpose())
}

impl Model {
    /// The compact file's bytes (see the module doc).
    pub fn to_compact_bytes(&self, provenance: &Provenance) -> Result<Vec<u8>, ModelError> {
        let k = self.personal.rank;
        let off = self.appearance_kernel.sigma.is_infinite();
        let mut mats: Vec<(&str, DMatrix<f64>, &str)> = vec![(
            "shape centres",
            centers_matrix(&self.shape_kernel.centers),
            "f32",
        )];
        if off {
            mats.push((
                "sum of T_B's blocks",
                block_sum(&self.personal.t_b, k),
                "i16",
            ));
        } else {
            mats.push((
                "appearance centres",
                centers_matrix(&self.appearance_kernel.centers),
                "i16",
            ));
            let (u, w) = truncated(&self.personal.t_b);
            mats.push(("T_B's U", u, "i16"));
            mats.push(("T_B's W", w, "f32"));
        }
        mats.push(("T_A", self.personal.t_a.clone(), "f32"));
        mats.push(("generic B", self.generic.b.clone(), "i16"));
        mats.push(("generic A", self.generic.a.clone(), "f32"));
        let header = CompactHeader {
            template_shape: self.template_shape.clone(),
            template_size: self.template_size,
            mesh: self.mesh.clone(),
            info: TrainingInfo {
                rank: k,
                ..self.info.clone()
            },
            shape_sigma: sigma_to_json(self.shape_kernel.sigma),
            appearance_sigma: sigma_to_json(self.appearance_kernel.sigma),
            provenance: provenance.clone(),
            t_b: if off { "sum" } else { "svd" }.into(),
            blobs: mats
                .iter()
                .map(|(n, m, e)| Blob {
                    name: n.to_string(),
                    rows: m.nrows(),
                    cols: m.ncols(),
                    encoding: e.to_string(),
                })
                .collect(),
        };
        let json = serde_json::to_vec(&header).map_err(|e| ModelError::Other(e.to_string()))?;
        let mut payload = Vec::new();
        payload.extend_from_slice(&(json.len() as u32).to_le_bytes());
        payload.extend_from_slice(&json);
        for (_, m, e) in &mats {
            if *e == "i16" {
                push_i16(&mut payload, m);
            } else {
                push_f32(&mut payload, m);
            }
        }
        Ok(crate::container::wrap(MAGIC, VERSION, &payload))
    }

    /// Writes the compact file atomically.
    pub fn save_compact(&self, path: &Path, provenance: &Provenance) -> Result<(), ModelError> {
        let bytes = self.to_compact_bytes(provenance)?;
        crate::container::write_atomic(path, &bytes).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// The format version of a framed model file's bytes, if the framing has one.
pub(super) fn version_of(bytes: &[u8]) -> Option<u32> {
    (bytes.len() >= 12 && &bytes[..8] == MAGIC)
        .then(|| u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]))
}

/// Reads a compact file: the model (T_B and the centres rebuilt as the module doc says) and its
/// provenance. Every size is checked against the template and the rank before anything is built,
/// and the rebuilt model then goes through the same checks as a version-1 file.
pub(super) fn read(bytes: &[u8], path: &Path) -> Result<(Model, Provenance), ModelError> {
    let p = || path.to_path_buf();
    let payload = super::unwrap_framing(bytes, VERSION, path)?;
    let invalid = |message: String| ModelError::Invalid { path: p(), message };
    let mut r = crate::container::Reader::new(payload);
    let h: CompactHeader = r.header().map_err(invalid)?;
    let sum = match h.t_b.as_str() {
        "sum" => true,
        "svd" => false,
        other => {
            return Err(invalid(format!(
                "T_B stored as {other:?}, expected sum or svd"
            )))
        }
    };
    let expected_blobs = if sum { 5 } else { 7 };
    if h.blobs.len() != expected_blobs {
        return Err(invalid(format!(
            "{} matrices, expected {expected_blobs}",
            h.blobs.len()
        )));
    }
    let mut mats = Vec::new();
    for b in &h.blobs {
        let n = b.rows.checked_mul(b.cols).ok_or_else(|| {
            invalid(format!(
                "{}: the size {}x{} overflows",
                b.name, b.rows, b.cols
            ))
        })?;
        let m = match b.encoding.as_str() {
            "f32" => {
                let vals: Vec<f64> = r
                    .f32s(n)
                    .ok_or_else(|| {
                        invalid(format!("{} ({}x{}) cut short", b.name, b.rows, b.cols))
                    })?
                    .map(f64::from)
                    .collect();
                DMatrix::from_vec(b.rows, b.cols, vals)
            }
            "i16" => {
                let scales: Vec<f64> = r
                    .f32s(b.cols)
                    .ok_or_else(|| invalid(format!("{}: scales cut short", b.name)))?
                    .map(f64::from)
                    .collect();
                let raw = n.checked_mul(2).and_then(|n| r.take(n)).ok_or_else(|| {
                    invalid(format!("{} ({}x{}) cut short", b.name, b.rows, b.cols))
                })?;
                let vals: Vec<f64> = raw
                    .chunks_exact(2)
                    .enumerate()
                    .map(|(i, c)| {
                        f64::from(i16::from_le_bytes([c[0], c[1]])) * scales[i / b.rows.max(1)]
                    })
                    .collect();
                DMatrix::from_vec(b.rows, b.cols, vals)
            }
            other => {
                return Err(invalid(format!(
                    "{}: encoding {other:?}, expected f32 or i16",
                    b.name
                )))
            }
        };
        if let Some(v) = m.iter().find(|v| !v.is_finite()) {
            return Err(invalid(format!("{} holds {v} (not finite)", b.name)));
        }
        mats.push(m);
    }
    if r.left() > 0 {
        return Err(invalid(format!("{} unread bytes", r.left())));
    }
    let k = h.info.rank;
    let template = Template::new(&h.template_shape, &h.mesh, h.template_size)
        .map_err(|e| invalid(format!("the template cannot be built: {e}")))?;
    let (d, v) = (template.d(), 2 * crate::N_POINTS);
    let fa = appearance_feature(&vec![0.0; d], template.width, &template.pixels).len();
    let mut it = mats.into_iter();
    let mut next = || it.next().ok_or_else(|| invalid("matrices".into()));
    let sc = next()?;
    let p = sc.nrows();
    let kp = k
        .checked_mul(p)
        .ok_or_else(|| invalid(format!("rank {k} × {p} subjects overflows")))?;
    let fits = |m: &DMatrix<f64>, name: &str, rows: usize, cols: usize| {
        if m.shape() == (rows, cols) {
            Ok(())
        } else {
            Err(invalid(format!(
                "{name}: {}x{}, expected {rows}x{cols}",
                m.nrows(),
                m.ncols()
            )))
        }
    };
    fits(&sc, "the shape centres", p, v)?;
    let (ac, t_b) = if sum {
        let s = next()?;
        fits(&s, "the sum of T_B's blocks", d, k)?;
        if !h.appearance_sigma.is_sign_negative() {
            return Err(invalid(
                "T_B is stored as the sum of its blocks, but the appearance kernel is on".into(),
            ));
        }
        let mut t_b = DMatrix::zeros(d, kp);
        if p > 0 {
            t_b.columns_mut(0, k).copy_from(&s);
        }
        (DMatrix::zeros(p, fa), t_b)
    } else {
        let ac = next()?;
        fits(&ac, "the appearance centres", p, fa)?;
        let u = next()?;
        let w = next()?;
        if u.nrows() != d || w.ncols() != kp || u.ncols() != w.nrows() {
            return Err(invalid(format!(
                "T_B's factors: {}x{} and {}x{}, expected {d}xr and rx{kp}",
                u.nrows(),
                u.ncols(),
                w.nrows(),
                w.ncols()
            )));
        }
        (ac, u * w)
    };
    let t_a = next()?;
    fits(&t_a, "T_A", v, kp)?;
    let b = next()?;
    let a = next()?;
    let header = Header {
        template_shape: h.template_shape,
        template_size: h.template_size,
        mesh: h.mesh,
        info: h.info,
        shape_sigma: h.shape_sigma,
        appearance_sigma: h.appearance_sigma,
        dims: Vec::new(),
    };
    let mats = vec![sc, ac, t_b, t_a, b, a];
    super::check::contents(&header, &mats).map_err(invalid)?;
    let model = super::assemble(header, mats)?;
    model.check_nonzero(path)?;
    Ok((model, h.provenance))
}

/// The provenance of a compact file (None for a version-1 file, which has none).
pub fn provenance(bytes: &[u8], path: &Path) -> Result<Option<Provenance>, ModelError> {
    match version_of(bytes) {
        Some(VERSION) => read(bytes, path).map(|(_, p)| Some(p)),
        _ => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use nalgebra::DMatrix;

    use super::*;
    use crate::model::file::check::tests::sample;
    use crate::model::regress::{LowRank, PersonalModel, RegressionError};

    fn provenance() -> Provenance {
        Provenance {
            credit: "test data".into(),
            held_out: vec!["003".into(), "021".into()],
            command: "fat train test".into(),
        }
    }

    /// A luminance image and landmarks for the sample model's template (its own mean shape).
    fn face(m: &Model) -> (crate::appearance::GrayF32, Vec<Point>) {
        let t = m.template().unwrap();
        let luma = crate::appearance::GrayF32 {
            width: t.width,
            height: t.height,
            data: (0..t.width * t.height)
                .map(|i| ((i * 37) % 251) as f32)
                .collect(),
        };
        (luma, t.shape.clone())
    }

    /// max |a − b| over max |a|.
    fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).amax() / a.amax()
    }

    #[test]
    fn quantization_is_within_half_a_step_of_each_column() {
        let m = DMatrix::from_fn(50, 3, |i, j| {
            ((i as f64 * 0.37 + j as f64).sin() * 10f64.powi(j as i32 - 1)) + 1e-3
        });
        let mut bytes = Vec::new();
        push_i16(&mut bytes, &m);
        assert_eq!(bytes.len(), 3 * 4 + 50 * 3 * 2);
        let scales: Vec<f64> = bytes[..12]
            .chunks_exact(4)
            .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect();
        for (j, col) in m.column_iter().enumerate() {
            // The scale is the column's max over 32767 (in f32).
            assert!((scales[j] * 32767.0 - col.amax()).abs() <= 1e-6 * col.amax());
            for (i, &x) in col.iter().enumerate() {
                let o = 12 + 2 * (j * 50 + i);
                let q = f64::from(i16::from_le_bytes([bytes[o], bytes[o + 1]]));
                assert!((q * scales[j] - x).abs() <= 0.5 * scales[j] * (1.0 + 1e-6));
            }
        }
        // An all-zero column stores zeros (scale 0), not NaN.
        let mut z = Vec::new();
        push_i16(&mut z, &DMatrix::zeros(4, 1));
        assert!(z.iter().all(|&b| b == 0));
    }

    /// With the appearance kernel off the compact file personalizes to the same B_t (up to the
    /// 16-bit quantization of Σ_j T_B^(j)) and the same A_t (f32), and keeps its provenance.
    #[test]
    fn kernel_off_personalizes_like_the_full_model() {
        let m = sample(); // σ_y = ∞
        assert!(m.appearance_kernel.sigma.is_infinite());
        let bytes = m.to_compact_bytes(&provenance()).unwrap();
        let full = m.to_bytes().unwrap();
        assert!(
            bytes.len() * 3 < full.len(),
            "{} vs {}",
            bytes.len(),
            full.len()
        );
        let path = Path::new("c.fatm");
        let back = Model::from_bytes(&bytes, path).unwrap();
        assert_eq!(super::provenance(&bytes, path).unwrap(), Some(provenance()));
        assert_eq!(super::provenance(&full, path).unwrap(), None);
        assert_eq!(back.info, m.info);
        assert_eq!(back.mesh, m.mesh);
        let (luma, shape) = face(&m);
        let (p0, g0) = m.personalize(&luma, &shape).unwrap();
        let (p1, g1) = back.personalize(&luma, &shape).unwrap();
        // Half a quantization step of a column sum of 3 blocks: ≤ 1/65534 of its max, relative.
        assert!(
            rel(&p0.b, &p1.b) <= 1.0 / 65534.0 + 1e-7,
            "{}",
            rel(&p0.b, &p1.b)
        );
        assert!(rel(&p0.a, &p1.a) <= 1e-6, "{}", rel(&p0.a, &p1.a));
        assert!(rel(&g0.b, &g1.b) <= 1.0 / 65534.0 + 1e-7);
        assert!(rel(&g0.a, &g1.a) <= 1e-6);
        // Saved and read again: the same model to the bit (what is read is what is stored).
        let again =
            Model::from_bytes(&back.to_compact_bytes(&provenance()).unwrap(), path).unwrap();
        assert_eq!(again.personal.t_a, back.personal.t_a);
        assert_eq!(again.generic.b, back.generic.b);
    }

    /// With the appearance kernel on, T_B goes through its truncated SVD: B_t within the SVD's
    /// tolerance plus quantization.
    #[test]
    fn kernel_on_keeps_t_b_within_the_svd_tolerance() {
        let mut m = sample();
        // On, and wide enough that the random centres give the test face non-zero kernel values.
        m.appearance_kernel.sigma = 1e3;
        let bytes = m.to_compact_bytes(&provenance()).unwrap();
        let back = Model::from_bytes(&bytes, Path::new("c.fatm")).unwrap();
        let err = (&back.personal.t_b - &m.personal.t_b).norm() / m.personal.t_b.norm();
        assert!(err <= SVD_TOLERANCE + 1e-4, "{err}");
        let (luma, shape) = face(&m);
        let (p0, _) = m.personalize(&luma, &shape).unwrap();
        let (p1, _) = back.personalize(&luma, &shape).unwrap();
        let e = (&p1.b - &p0.b).norm() / p0.b.norm();
        assert!(e < 1e-2, "{e}");
    }

    #[test]
    fn rank_zero_and_zero_models_are_refused_on_load() {
        let path = Path::new("z.fatm");
        for compact in [false, true] {
            let write = |m: &Model| {
                if compact {
                    m.to_compact_bytes(&provenance()).unwrap()
                } else {
                    m.to_bytes().unwrap()
                }
            };
            let mut m = sample();
            let (d, v, p) = (m.personal.t_b.nrows(), m.personal.t_a.nrows(), 3);
            m.personal = PersonalModel {
                t_b: DMatrix::zeros(d, 0),
                t_a: DMatrix::zeros(v, 0),
                rank: 0,
            };
            m.generic = LowRank {
                b: DMatrix::zeros(d, 0),
                a: DMatrix::zeros(v, 0),
            };
            let err = Model::from_bytes(&write(&m), path).unwrap_err();
            assert!(
                matches!(
                    err,
                    ModelError::Degenerate {
                        source: RegressionError::Rank0 { .. },
                        ..
                    }
                ),
                "{err}"
            );
            let msg = err.to_string();
            assert!(
                msg.contains("has rank 0") && msg.contains("fat train"),
                "{msg}"
            );
            let mut m = sample();
            m.personal.t_b = DMatrix::zeros(d, 2 * p);
            let err = Model::from_bytes(&write(&m), path).unwrap_err();
            assert!(
                matches!(
                    err,
                    ModelError::Degenerate {
                        source: RegressionError::Zero { .. },
                        ..
                    }
                ),
                "{err}"
            );
            let mut m = sample();
            m.generic.a = DMatrix::zeros(v, 2);
            let err = Model::from_bytes(&write(&m), path).unwrap_err();
            assert!(
                err.to_string().contains("the generic model's B, A is zero"),
                "{err}"
            );
        }
    }
}
