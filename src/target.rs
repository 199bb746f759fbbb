//! The target file (`.fatt`): everything the per-frame work needs to put one target person's face into
//! a video, and nothing of the training set (see docs/ARCHITECTURE.md, 'A new target').
//!
//! It holds the target's neutral photo (cropped around the face) and its 66 landmarks, the template's
//! mean shape and size, the mesh, and the personalized predictor B_t, A_t (zero — "direct warp" —
//! until a trained model is given).
//!
//! Layout (all integers little-endian):
//!
//! ```text
//! 0   8  magic  b"FATT\r\n\x1a\n"
//! 8   4  format version (u32, currently 1)
//! 12  8  payload length in bytes (u64)
//! 20  4  CRC-32 of the payload
//! 24  …  payload: u32 header length, the header as JSON, then the blobs the header lists
//!        (the photo as PNG, then f32 arrays), back to back
//! ```
//!
//! A wrong magic, an unknown version, a truncated file or a checksum mismatch is a [`TargetError`]
//! naming the file, and so is a file whose parts disagree (a predictor for another template, a mesh
//! that refers past the 66 points, …: the checks are in `check.rs`).

use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::appearance::Predictor;
use crate::geometry::{BBox, Mesh};
use crate::Point;

mod check;

/// The magic number at the start of every target file.
pub const MAGIC: &[u8; 8] = b"FATT\r\n\x1a\n";
/// The format version this build writes and reads.
pub const VERSION: u32 = 1;

/// Errors of reading, writing and building target files.
#[derive(Debug, thiserror::Error)]
pub enum TargetError {
    #[error("target {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("target {path}: not a fat target file (bad magic number)")]
    BadMagic { path: PathBuf },
    #[error(
        "target {path}: this is a photo, not a fat target file: make a target of it with \
         `fat target --image {path} -o NAME.fatt` and give --target NAME.fatt"
    )]
    Photo { path: PathBuf },
    #[error("target {path}: format version {found}, this build reads version {expected}")]
    Version {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("target {path}: truncated ({found} bytes, expected {expected})")]
    Truncated {
        path: PathBuf,
        found: u64,
        expected: u64,
    },
    #[error("target {path}: checksum mismatch (the file is corrupt)")]
    Checksum { path: PathBuf },
    #[error("target {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("target: {0}")]
    Build(String),
    /// A model's predictor for this target would predict no appearance change (rank 0 or zero):
    /// refused rather than stored as Personal or Generic.
    #[error("target: the {kind:?} predictor is unusable: {source}; build the target with `--model none` for a direct warp, or with another model")]
    ZeroPredictor {
        kind: ModelKind,
        /// Why (the model's own error: its rank, or what is zero).
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A file whose Personal or Generic predictor predicts nothing (rank 0, or all zeros).
    #[error("target {path}: the {kind:?} predictor {what}: it would draw no appearance change under the name {kind:?}; build the target again with `fat target` (`--model none` for a direct warp)")]
    Degenerate {
        path: PathBuf,
        kind: ModelKind,
        what: String,
    },
}

/// Which appearance model produced the predictor in a target file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// No model: the appearance does not change with expression (the paper's "direct warp").
    Direct,
    /// The generic regression (one T for all subjects).
    Generic,
    /// The personalized bilinear regression (the paper's method).
    Personal,
}

/// A target person, ready for per-frame use.
#[derive(Debug, Clone)]
pub struct Target {
    /// A label (the photo's file name by default).
    pub name: String,
    /// The neutral photo, cropped around the face.
    pub photo: image::RgbImage,
    /// The target's 66 landmarks in `photo` pixels.
    pub neutral: Vec<Point>,
    /// The template's mean shape (any frame) and its size in pixels.
    pub template_shape: Vec<Point>,
    pub template_size: usize,
    /// The mesh shared by the source, the target and the template.
    pub mesh: Mesh,
    /// Personalized predictors, best first (the first is the default).
    pub predictors: Vec<(ModelKind, Predictor)>,
}

#[derive(Serialize, Deserialize)]
struct Header {
    name: String,
    neutral: Vec<Point>,
    template_shape: Vec<Point>,
    template_size: usize,
    mesh: Mesh,
    photo_png_len: u64,
    predictors: Vec<PredictorHeader>,
}

#[derive(Serialize, Deserialize)]
struct PredictorHeader {
    kind: ModelKind,
    d: usize,
    v: usize,
    k: usize,
}

/// The default template size in pixels across the face (about 100–128 is the useful range:
/// docs/ARCHITECTURE.md, 'Appearance on the template').
pub const DEFAULT_TEMPLATE_SIZE: usize = 112;

impl Target {
    /// Builds a direct-warp target from a neutral photo and its 66 landmarks, with the built-in
    /// reference shape as the template. The photo is cropped to the face with a margin.
    pub fn from_photo(
        name: &str,
        photo: &image::RgbImage,
        landmarks: &[Point],
    ) -> Result<Target, TargetError> {
        let reference = crate::geometry::reference::neutral_66();
        let mesh = Mesh::from_shape(&reference).map_err(|e| TargetError::Build(e.to_string()))?;
        Self::from_photo_with(
            name,
            photo,
            landmarks,
            reference,
            DEFAULT_TEMPLATE_SIZE,
            mesh,
        )
    }

    /// Builds a direct-warp target on a given template shape and mesh (a trained model's).
    pub fn from_photo_with(
        name: &str,
        photo: &image::RgbImage,
        landmarks: &[Point],
        template_shape: Vec<Point>,
        template_size: usize,
        mesh: Mesh,
    ) -> Result<Target, TargetError> {
        if landmarks.len() != crate::N_POINTS {
            return Err(TargetError::Build(format!(
                "{} landmarks, expected {}",
                landmarks.len(),
                crate::N_POINTS
            )));
        }
        let (w, h) = (photo.width() as f64, photo.height() as f64);
        let bbox = BBox::of(landmarks)
            .ok_or_else(|| TargetError::Build("landmarks are not finite".into()))?;
        if bbox.x0 < -0.5 || bbox.y0 < -0.5 || bbox.x1 > w - 0.5 || bbox.y1 > h - 0.5 {
            return Err(TargetError::Build(format!(
                "landmarks span x {:.0}..{:.0}, y {:.0}..{:.0}, outside the {}x{} photo (wrong landmark file?)",
                bbox.x0, bbox.x1, bbox.y0, bbox.y1, w, h
            )));
        }
        if bbox.width() < 24.0 || bbox.height() < 24.0 {
            return Err(TargetError::Build(format!(
                "the face is {:.0}x{:.0} px in the photo; at least 24x24 is needed (200+ recommended)",
                bbox.width(),
                bbox.height()
            )));
        }
        // Keep a margin around the landmarks: the feathered blend and the mouth never reach past it.
        let grown = bbox.grown(1.5);
        let x0 = grown.x0.floor().max(0.0) as u32;
        let y0 = grown.y0.floor().max(0.0) as u32;
        let x1 = (grown.x1.ceil() as u32).min(photo.width());
        let y1 = (grown.y1.ceil() as u32).min(photo.height());
        let cropped = image::imageops::crop_imm(photo, x0, y0, x1 - x0, y1 - y0).to_image();
        let neutral = landmarks
            .iter()
            .map(|p| [p[0] - x0 as f64, p[1] - y0 as f64])
            .collect();
        let template = crate::appearance::Template::new(&template_shape, &mesh, template_size)
            .map_err(|e| TargetError::Build(e.to_string()))?;
        Ok(Target {
            name: name.to_string(),
            photo: cropped,
            neutral,
            template_shape,
            template_size,
            predictors: vec![(
                ModelKind::Direct,
                Predictor::zero(template.d(), 2 * crate::N_POINTS),
            )],
            mesh,
        })
    }

    /// The predictor of a kind, if the file has one.
    pub fn predictor(&self, kind: ModelKind) -> Option<&Predictor> {
        self.predictors
            .iter()
            .find(|(k, _)| *k == kind)
            .map(|(_, p)| p)
    }

    /// Makes the predictor of `kind` the default (first), keeping the others in their order;
    /// false (and nothing changes) when the target has none of that kind.
    pub fn prefer(&mut self, kind: ModelKind) -> bool {
        match self.predictors.iter().position(|(k, _)| *k == kind) {
            Some(i) => {
                let p = self.predictors.remove(i);
                self.predictors.insert(0, p);
                true
            }
            None => false,
        }
    }

    /// The kind of the default (first) predictor.
    pub fn default_kind(&self) -> ModelKind {
        self.predictors
            .first()
            .map(|(k, _)| *k)
            .unwrap_or(ModelKind::Direct)
    }

    /// Serializes to bytes (the whole file).
    pub fn to_bytes(&self) -> Result<Vec<u8>, TargetError> {
        let mut png = Vec::new();
        image::DynamicImage::ImageRgb8(self.photo.clone())
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| TargetError::Build(format!("cannot encode the photo: {e}")))?;
        let header = Header {
            name: self.name.clone(),
            neutral: self.neutral.clone(),
            template_shape: self.template_shape.clone(),
            template_size: self.template_size,
            mesh: self.mesh.clone(),
            photo_png_len: png.len() as u64,
            predictors: self
                .predictors
                .iter()
                .map(|(kind, p)| PredictorHeader {
                    kind: *kind,
                    d: p.d,
                    v: p.v,
                    k: p.k,
                })
                .collect(),
        };
        let json = serde_json::to_vec(&header).map_err(|e| TargetError::Build(e.to_string()))?;
        let mut payload = Vec::with_capacity(4 + json.len() + png.len());
        payload.extend_from_slice(&(json.len() as u32).to_le_bytes());
        payload.extend_from_slice(&json);
        payload.extend_from_slice(&png);
        for (_, p) in &self.predictors {
            for x in p.b.iter().chain(p.a.iter()) {
                payload.extend_from_slice(&x.to_le_bytes());
            }
        }
        Ok(crate::container::wrap(MAGIC, VERSION, &payload))
    }

    /// Parses a whole file's bytes; `path` only names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Target, TargetError> {
        use crate::container::FramingError as F;
        let p = || path.to_path_buf();
        let payload = crate::container::unwrap(bytes, MAGIC, VERSION).map_err(|e| match e {
            F::BadMagic if image::guess_format(bytes).is_ok() => TargetError::Photo { path: p() },
            F::BadMagic => TargetError::BadMagic { path: p() },
            F::Version { found, expected } => TargetError::Version {
                path: p(),
                found,
                expected,
            },
            F::Truncated { found, expected } => TargetError::Truncated {
                path: p(),
                found,
                expected,
            },
            F::Trailing { extra } => TargetError::Invalid {
                path: p(),
                message: format!("{extra} bytes of trailing data"),
            },
            F::Checksum => TargetError::Checksum { path: p() },
        })?;
        let invalid = |message: String| TargetError::Invalid { path: p(), message };
        let mut r = crate::container::Reader::new(payload);
        let header: Header = r.header().map_err(invalid)?;
        let png = r
            .take(header.photo_png_len as usize)
            .ok_or_else(|| invalid("photo cut short".into()))?;
        let photo = image::load_from_memory_with_format(png, image::ImageFormat::Png)
            .map_err(|e| invalid(format!("photo: {e}")))?
            .to_rgb8();
        let mut predictors = Vec::new();
        for ph in &header.predictors {
            let n_b =
                ph.d.checked_mul(ph.k)
                    .ok_or_else(|| invalid("predictor size overflows".into()))?;
            let n_a =
                ph.v.checked_mul(ph.k)
                    .ok_or_else(|| invalid("predictor size overflows".into()))?;
            let mut read = |n: usize| -> Result<Vec<f32>, TargetError> {
                Ok(r.f32s(n)
                    .ok_or_else(|| invalid(format!("{:?} predictor cut short", ph.kind)))?
                    .collect())
            };
            let b = read(n_b)?;
            let a = read(n_a)?;
            predictors.push((
                ph.kind,
                Predictor {
                    d: ph.d,
                    v: ph.v,
                    k: ph.k,
                    b,
                    a,
                },
            ));
        }
        if r.left() > 0 {
            return Err(invalid(format!("{} unread bytes in the payload", r.left())));
        }
        // A mesh of an older version gets the mouth corners (`Mesh::upgraded`).
        let mesh = header.mesh.upgraded(&header.template_shape);
        let target = Target {
            name: header.name,
            photo,
            neutral: header.neutral,
            template_shape: header.template_shape,
            template_size: header.template_size,
            mesh,
            predictors,
        };
        target.validate().map_err(invalid)?;
        // A model's predictor that predicts nothing is a direct warp under another name.
        for (kind, p) in &target.predictors {
            if *kind == ModelKind::Direct {
                continue;
            }
            let what = if p.k == 0 {
                Some("has rank 0".to_string())
            } else if p.b.iter().all(|&x| x == 0.0) || p.a.iter().all(|&x| x == 0.0) {
                Some(format!("of rank {} is all zeros", p.k))
            } else {
                None
            };
            if let Some(what) = what {
                return Err(TargetError::Degenerate {
                    path: p_path(path),
                    kind: *kind,
                    what,
                });
            }
        }
        Ok(target)
    }

    /// Writes the file atomically (a temporary name in the same folder, then a rename).
    pub fn save(&self, path: &Path) -> Result<(), TargetError> {
        let bytes = self.to_bytes()?;
        crate::container::write_atomic(path, &bytes).map_err(|source| TargetError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads and checks a target file.
    pub fn load(path: &Path) -> Result<Target, TargetError> {
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|source| TargetError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Self::from_bytes(&bytes, path)
    }
}

fn p_path(p: &Path) -> PathBuf {
    p.to_path_buf()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small consistent target (its predictors fit its template).
    pub(super) fn sample() -> Target {
        let photo =
            image::RgbImage::from_fn(40, 30, |x, y| image::Rgb([x as u8 * 5, y as u8 * 7, 99]));
        let neutral: Vec<Point> = (0..66)
            .map(|i| [5.0 + (i % 11) as f64 * 3.0, 3.0 + (i / 11) as f64 * 4.0])
            .collect();
        let mesh = Mesh {
            triangles: vec![[0, 1, 11], [1, 12, 11]],
            mouth: vec![false, true],
        };
        let d = crate::appearance::Template::new(&neutral, &mesh, 64)
            .unwrap()
            .d();
        let b: Vec<f32> = (0..d * 3).map(|i| i as f32 * 0.5).collect();
        let a: Vec<f32> = (0..132 * 3).map(|i| -(i as f32)).collect();
        Target {
            name: "t".into(),
            photo,
            neutral: neutral.clone(),
            template_shape: neutral,
            template_size: 64,
            mesh,
            predictors: vec![
                (
                    ModelKind::Personal,
                    Predictor {
                        d,
                        v: 132,
                        k: 3,
                        b,
                        a,
                    },
                ),
                (ModelKind::Direct, Predictor::zero(d, 132)),
            ],
        }
    }

    #[test]
    fn round_trip_preserves_everything() {
        let t = sample();
        let bytes = t.to_bytes().unwrap();
        let back = Target::from_bytes(&bytes, Path::new("x.fatt")).unwrap();
        assert_eq!(back.photo, t.photo);
        assert_eq!(back.neutral, t.neutral);
        assert_eq!(back.mesh, t.mesh);
        assert_eq!(back.predictors, t.predictors);
        assert_eq!(back.default_kind(), ModelKind::Personal);
    }

    #[test]
    fn corrupt_truncated_and_foreign_files_are_rejected() {
        let bytes = sample().to_bytes().unwrap();
        let path = Path::new("bad.fatt");
        // Every truncation is an error, never a panic.
        for cut in [0, 4, 8, 20, 23, 24, 100, bytes.len() - 1] {
            assert!(
                Target::from_bytes(&bytes[..cut], path).is_err(),
                "cut at {cut}"
            );
        }
        assert!(matches!(
            Target::from_bytes(&bytes[..bytes.len() - 1], path),
            Err(TargetError::Truncated { .. })
        ));
        // One flipped bit anywhere in the payload is caught by the checksum.
        for pos in [24, 30, bytes.len() / 2, bytes.len() - 1] {
            let mut b = bytes.clone();
            b[pos] ^= 0x10;
            assert!(
                matches!(
                    Target::from_bytes(&b, path),
                    Err(TargetError::Checksum { .. })
                ),
                "bit at {pos}"
            );
        }
        let mut b = bytes.clone();
        b[0] = b'G';
        assert!(matches!(
            Target::from_bytes(&b, path),
            Err(TargetError::BadMagic { .. })
        ));
        // A photo given where a target is wanted says how to make a target of it.
        let png = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/target.png");
        let e = Target::from_bytes(&std::fs::read(png).unwrap(), Path::new("me.png")).unwrap_err();
        assert!(matches!(e, TargetError::Photo { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("fat target --image me.png -o NAME.fatt"),
            "{e}"
        );
        let mut b = bytes.clone();
        b[8] = 9;
        let err = Target::from_bytes(&b, path).unwrap_err();
        assert!(err.to_string().contains("version 9"), "{err}");
        assert!(Target::from_bytes(b"hello world, this is not a target", path).is_err());
    }

    #[test]
    fn save_and_load_through_the_file_system() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.fatt");
        sample().save(&path).unwrap();
        let back = Target::load(&path).unwrap();
        assert_eq!(back.name, "t");
        let err = Target::load(&dir.path().join("missing.fatt")).unwrap_err();
        assert!(err.to_string().contains("missing.fatt"), "{err}");
    }
}
