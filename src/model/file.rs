//! The model file (`.fatm`): what `fat train` learns and `fat target --model` needs to personalize
//! the appearance model to a new target from its neutral photo alone (see docs/ARCHITECTURE.md, 'A
//! new target').
//!
//! It holds T_B and T_A of the personalized regression, the generic regression (B, A), the two
//! Gaussian kernels with the training subjects' neutral features they are centred on, the template
//! (mean shape, size, mesh) and a few facts about the training. Layout, as for target files:
//!
//! ```text
//! 0   8  magic  b"FATM\r\n\x1a\n"
//! 8   4  format version (u32, currently 1)
//! 12  8  payload length (u64)
//! 20  4  CRC-32 of the payload
//! 24  …  u32 header length, the header as JSON, then f32 arrays in the order the header lists
//! ```
//!
//! A file whose framing is right but whose parts disagree (a matrix of another size than the
//! template and the rank imply, a mesh past the 66 points, …) is refused on load, naming the part and
//! both sizes; the checks are in `check.rs`.

use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::appearance::template::GrayF32;
use crate::appearance::Template;
use crate::geometry::{Mesh, Similarity};
use crate::model::kernel::{appearance_feature, shape_feature, GaussianKernel};
use crate::model::regress::{LowRank, PersonalModel, RegressionError};
use crate::Point;

mod check;
pub mod compact;

pub use compact::Provenance;

pub const MAGIC: &[u8; 8] = b"FATM\r\n\x1a\n";
pub const VERSION: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("model {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("model {path}: not a fat model file (bad magic number)")]
    BadMagic { path: PathBuf },
    #[error("model {path}: format version {found}, this build reads version {expected}")]
    Version {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("model {path}: truncated ({found} bytes, expected {expected})")]
    Truncated {
        path: PathBuf,
        found: u64,
        expected: u64,
    },
    #[error("model {path}: checksum mismatch (the file is corrupt)")]
    Checksum { path: PathBuf },
    #[error("model {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    /// A regression of the file that would predict nothing (rank 0, all-zero factors): refused on
    /// load instead of personalizing every target into a direct warp named Personal.
    #[error("model {path}: {source}; the file is unusable: train a model again with `fat train`, or use `fat target --model none` for a direct warp")]
    Degenerate {
        path: PathBuf,
        source: RegressionError,
    },
    /// A target the model cannot personalize (its predictor would be zero or the sizes disagree).
    #[error("model: cannot personalize the target: {0}")]
    Personalize(#[from] RegressionError),
    #[error("model: {0}")]
    Other(String),
}

/// Facts about the training, kept for the user.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainingInfo {
    pub dataset: String,
    pub subjects: usize,
    pub images: usize,
    pub rank: usize,
    /// Generic's ridge and Personal's factor ridge, as multiples of the mean tr(G_i)/v.
    pub ridge: f64,
    pub personal_ridge: f64,
    /// Kernel bandwidths as multiples of the median distance between training neutrals (∞ = off;
    /// stored as -1, since JSON has no infinity).
    #[serde(with = "inf_as_negative")]
    pub shape_bandwidth: f64,
    #[serde(with = "inf_as_negative")]
    pub appearance_bandwidth: f64,
    pub iterations: usize,
}

mod inf_as_negative {
    pub fn serialize<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(super::sigma_to_json(*v))
    }
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        <f64 as serde::Deserialize>::deserialize(d).map(super::sigma_from_json)
    }
}

/// A trained appearance model.
#[derive(Debug, Clone)]
pub struct Model {
    pub template_shape: Vec<Point>,
    pub template_size: usize,
    pub mesh: Mesh,
    pub shape_kernel: GaussianKernel,
    pub appearance_kernel: GaussianKernel,
    pub personal: PersonalModel,
    pub generic: LowRank,
    pub info: TrainingInfo,
}

#[derive(Serialize, Deserialize)]
struct Header {
    template_shape: Vec<Point>,
    template_size: usize,
    mesh: Mesh,
    info: TrainingInfo,
    shape_sigma: f64,
    appearance_sigma: f64,
    /// (rows, cols) of: shape centres (p × fs), appearance centres (p × fa), T_B, T_A, B, A.
    dims: Vec<(usize, usize)>,
}

fn sigma_to_json(s: f64) -> f64 {
    if s.is_finite() {
        s
    } else {
        -1.0
    }
}

fn sigma_from_json(s: f64) -> f64 {
    if s < 0.0 {
        f64::INFINITY
    } else {
        s
    }
}

fn push_matrix(out: &mut Vec<u8>, m: &DMatrix<f64>) {
    for x in m.iter() {
        out.extend_from_slice(&(*x as f32).to_le_bytes());
    }
}

fn centers_matrix(c: &[Vec<f64>]) -> DMatrix<f64> {
    let cols = c.first().map_or(0, |v| v.len());
    DMatrix::from_fn(c.len(), cols, |i, j| c[i][j])
}

/// Checks a model file's framing (magic, `version`, length, checksum) and returns its payload.
fn unwrap_framing<'a>(bytes: &'a [u8], version: u32, path: &Path) -> Result<&'a [u8], ModelError> {
    use crate::container::FramingError as F;
    let p = || path.to_path_buf();
    crate::container::unwrap(bytes, MAGIC, version).map_err(|e| match e {
        F::BadMagic => ModelError::BadMagic { path: p() },
        F::Version { found, expected } => ModelError::Version {
            path: p(),
            found,
            expected,
        },
        F::Truncated { found, expected } => ModelError::Truncated {
            path: p(),
            found,
            expected,
        },
        F::Trailing { extra } => ModelError::Invalid {
            path: p(),
            message: format!("{extra} bytes of trailing data"),
        },
        F::Checksum => ModelError::Checksum { path: p() },
    })
}

/// The model from a checked header and its six matrices ([`check::MATRICES`] order).
fn assemble(header: Header, mats: Vec<DMatrix<f64>>) -> Result<Model, ModelError> {
    let rows = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
        (0..m.nrows())
            .map(|i| m.row(i).iter().copied().collect())
            .collect()
    };
    let [sc, ac, t_b, t_a, b, a]: [DMatrix<f64>; 6] = mats
        .try_into()
        .map_err(|_| ModelError::Other("a model has six matrices".into()))?;
    let rank = header.info.rank;
    Ok(Model {
        // A mesh of an older version gets the mouth corners (`Mesh::upgraded`).
        mesh: header.mesh.upgraded(&header.template_shape),
        template_shape: header.template_shape,
        template_size: header.template_size,
        shape_kernel: GaussianKernel {
            centers: rows(&sc),
            sigma: sigma_from_json(header.shape_sigma),
        },
        appearance_kernel: GaussianKernel {
            centers: rows(&ac),
            sigma: sigma_from_json(header.appearance_sigma),
        },
        personal: PersonalModel { t_b, t_a, rank },
        generic: LowRank { b, a },
        info: header.info,
    })
}

impl Model {
    /// The template this model works on (a model read from a file always has one: see `check.rs`).
    pub fn template(&self) -> Result<Template, ModelError> {
        Template::new(&self.template_shape, &self.mesh, self.template_size)
            .map_err(|e| ModelError::Other(e.to_string()))
    }

    /// B_t, A_t of the personalized and the generic regression for a target, from its neutral photo's
    /// luminance (0..=255) and its 66 landmarks in that photo.
    pub fn personalize(
        &self,
        luma: &GrayF32,
        landmarks: &[Point],
    ) -> Result<(LowRank, LowRank), ModelError> {
        let template = self.template()?;
        let mut app = vec![0.0f32; template.d()];
        template.warp_from(luma, landmarks, &mut app);
        // The shape normalized to the template's frame (a similarity on all points), flattened.
        let shape: Vec<f64> = Similarity::fit(landmarks, &template.shape, None)
            .map(|s| landmarks.iter().flat_map(|p| s.apply(*p)).collect())
            .ok_or_else(|| ModelError::Other("the target's landmarks are degenerate".into()))?;
        let kx = self.shape_kernel.vector(&shape_feature(&shape));
        let ky = self.appearance_kernel.vector(&appearance_feature(
            &app,
            template.width,
            &template.pixels,
        ));
        let personal = self.personal.personalize(&kx, &ky)?;
        Ok((personal, self.generic.clone()))
    }

    /// Refuses a model whose regressions would predict nothing: rank 0, or T_B, T_A, B or A all
    /// zeros (`path` names the file in the error).
    pub fn check_nonzero(&self, path: &Path) -> Result<(), ModelError> {
        let hint = "the training learned nothing";
        let t = LowRank {
            b: self.personal.t_b.clone(),
            a: self.personal.t_a.clone(),
        };
        t.require_nonzero("Personal's T_B, T_A", 0.0, hint)
            .and_then(|_| {
                self.generic
                    .require_nonzero("the generic model's B, A", 0.0, hint)
            })
            .map_err(|source| ModelError::Degenerate {
                path: path.to_path_buf(),
                source,
            })
    }

    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelError> {
        let mats = [
            centers_matrix(&self.shape_kernel.centers),
            centers_matrix(&self.appearance_kernel.centers),
            self.personal.t_b.clone(),
            self.personal.t_a.clone(),
            self.generic.b.clone(),
            self.generic.a.clone(),
        ];
        let header = Header {
            template_shape: self.template_shape.clone(),
            template_size: self.template_size,
            mesh: self.mesh.clone(),
            // The rank the matrices have (training may clamp the one it chose), which reading trusts.
            info: TrainingInfo {
                rank: self.personal.rank,
                ..self.info.clone()
            },
            shape_sigma: sigma_to_json(self.shape_kernel.sigma),
            appearance_sigma: sigma_to_json(self.appearance_kernel.sigma),
            dims: mats.iter().map(|m| (m.nrows(), m.ncols())).collect(),
        };
        let json = serde_json::to_vec(&header).map_err(|e| ModelError::Other(e.to_string()))?;
        let mut payload = Vec::new();
        payload.extend_from_slice(&(json.len() as u32).to_le_bytes());
        payload.extend_from_slice(&json);
        for m in &mats {
            push_matrix(&mut payload, m);
        }
        Ok(crate::container::wrap(MAGIC, VERSION, &payload))
    }

    /// Parses a model file of either format: version 1 as `fat train` writes it, or the compact
    /// version 2 ([`compact`]). `path` only names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Model, ModelError> {
        if compact::version_of(bytes) == Some(compact::VERSION) {
            return compact::read(bytes, path).map(|(m, _)| m);
        }
        let p = || path.to_path_buf();
        let payload = unwrap_framing(bytes, VERSION, path)?;
        let invalid = |message: String| ModelError::Invalid { path: p(), message };
        let mut r = crate::container::Reader::new(payload);
        let header: Header = r.header().map_err(invalid)?;
        if header.dims.len() != 6 {
            return Err(invalid(format!(
                "{} matrices, expected 6",
                header.dims.len()
            )));
        }
        let mut mats = Vec::new();
        for (&(rows, c), name) in header.dims.iter().zip(check::MATRICES) {
            let n = rows
                .checked_mul(c)
                .ok_or_else(|| invalid(format!("{name}: the size {rows}x{c} overflows")))?;
            let vals: Vec<f64> = r
                .f32s(n)
                .ok_or_else(|| invalid(format!("{name} ({rows}x{c}) cut short")))?
                .map(f64::from)
                .collect();
            if let Some(v) = vals.iter().find(|v| !v.is_finite()) {
                return Err(invalid(format!("{name} holds {v} (not finite)")));
            }
            mats.push(DMatrix::from_vec(rows, c, vals));
        }
        if r.left() > 0 {
            return Err(invalid(format!("{} unread bytes", r.left())));
        }
        check::contents(&header, &mats).map_err(invalid)?;
        let model = assemble(header, mats)?;
        model.check_nonzero(path)?;
        Ok(model)
    }

    /// Writes atomically (temporary name, then rename).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let bytes = self.to_bytes()?;
        crate::container::write_atomic(path, &bytes).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    pub fn load(path: &Path) -> Result<Model, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A model of random values (seeded) on the reference shape's template: p subjects, rank k.
    fn random_model(p: usize, k: usize) -> Model {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let shape: Vec<Point> = crate::geometry::reference::neutral_66()
            .iter()
            .map(|q| [40.0 + 50.0 * q[0], 40.0 + 50.0 * q[1]])
            .collect();
        let mesh = Mesh::from_shape(&shape).unwrap();
        let size = 24;
        let template = Template::new(&shape, &mesh, size).unwrap();
        let d = template.d();
        let features = crate::model::kernel::appearance_feature(
            &vec![0.0; d],
            template.width,
            &template.pixels,
        )
        .len();
        assert!(d > 100, "{d}");
        let v = 2 * crate::N_POINTS;
        let mut m = |r: usize, c: usize| DMatrix::from_fn(r, c, |_, _| rng.gen_range(-3.0..3.0));
        let (t_b, t_a, b, a) = (m(d, k * p), m(v, k * p), m(d, k), m(v, k));
        let (sc, ac) = (m(p, v), m(p, features));
        Model {
            template_shape: shape,
            template_size: size,
            mesh,
            shape_kernel: GaussianKernel {
                centers: (0..p)
                    .map(|i| sc.row(i).iter().copied().collect())
                    .collect(),
                sigma: f64::INFINITY,
            },
            appearance_kernel: GaussianKernel {
                centers: (0..p)
                    .map(|i| ac.row(i).iter().copied().collect())
                    .collect(),
                sigma: 0.75,
            },
            personal: PersonalModel { t_b, t_a, rank: k },
            generic: LowRank { b, a },
            info: TrainingInfo {
                dataset: "random".into(),
                subjects: p,
                images: 12,
                rank: k,
                ridge: 0.01,
                personal_ridge: 1000.0,
                shape_bandwidth: f64::INFINITY,
                appearance_bandwidth: 1.5,
                iterations: 15,
            },
        }
    }

    /// Every value within f32 rounding (the file stores f32): |a − b| ≤ 2⁻²⁴ |a|.
    fn assert_close(what: &str, a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len(), "{what}: length");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= x.abs() * f32::EPSILON as f64 / 2.0,
                "{what}[{i}]: {x} saved, {y} loaded"
            );
        }
    }

    #[test]
    fn a_model_round_trips_value_for_value() {
        let m = random_model(3, 2);
        let path = Path::new("random.fatm");
        let bytes = m.to_bytes().unwrap();
        let l = Model::from_bytes(&bytes, path).unwrap();
        assert_close("T_B", m.personal.t_b.as_slice(), l.personal.t_b.as_slice());
        assert_eq!(l.personal.t_b.shape(), m.personal.t_b.shape());
        assert_close("T_A", m.personal.t_a.as_slice(), l.personal.t_a.as_slice());
        assert_eq!(l.personal.t_a.shape(), m.personal.t_a.shape());
        assert_eq!(l.personal.rank, 2);
        assert_close("B", m.generic.b.as_slice(), l.generic.b.as_slice());
        assert_close("A", m.generic.a.as_slice(), l.generic.a.as_slice());
        assert_eq!(l.generic.a.shape(), m.generic.a.shape());
        for (km, kl) in [
            (&m.shape_kernel, &l.shape_kernel),
            (&m.appearance_kernel, &l.appearance_kernel),
        ] {
            assert_eq!(km.sigma, kl.sigma);
            assert_eq!(km.centers.len(), kl.centers.len());
            for (a, b) in km.centers.iter().zip(&kl.centers) {
                assert_close("kernel centre", a, b);
            }
        }
        // The header is JSON (f64 in decimal: within a few ulps), the facts exactly.
        let flat = |s: &[Point]| s.iter().flatten().copied().collect::<Vec<f64>>();
        for (a, b) in flat(&m.template_shape).iter().zip(flat(&l.template_shape)) {
            assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0), "{a} {b}");
        }
        assert_eq!(l.template_size, m.template_size);
        assert_eq!(l.mesh, m.mesh);
        assert_eq!(l.info, m.info);
        // What is loaded is f32-exact: saved and loaded again, it is the same to the bit.
        let again = Model::from_bytes(&l.to_bytes().unwrap(), path).unwrap();
        assert_eq!(again.personal.t_b, l.personal.t_b);
        assert_eq!(again.personal.t_a, l.personal.t_a);
        assert_eq!(again.generic.b, l.generic.b);
        assert_eq!(again.generic.a, l.generic.a);
        // And the values are not all rounded to one: a sample differs from its neighbour.
        assert_ne!(l.personal.t_b[(0, 0)], l.personal.t_b[(1, 0)]);
    }
}
