//! Valid inputs for `tests/fuzz.rs`, written with fat's own writers (or taken from `samples/`), and
//! the mutation of the framed binary files (target, model) that re-frames a mutated payload with the
//! container's writer, so that the parsers behind the checksum are reached.

#![allow(dead_code)]

use std::path::Path;

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use fat::appearance::{Predictor, Template};
use fat::geometry::Mesh;
use fat::landmarks::{to_ibug68, write_openface_csv_faces, write_pts, LandmarkRow};
use fat::model::file::{Model, TrainingInfo};
use fat::model::kernel::{appearance_feature, GaussianKernel};
use fat::model::regress::{LowRank, PersonalModel};
use fat::target::{ModelKind, Target};
use fat::Point;

use super::mutate::Mutator;

fn samples() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples")
}

/// The reference face, `size` px across, its box's corner at `(x0, y0)`.
pub fn face(size: f64, x0: f64, y0: f64) -> Vec<Point> {
    let r = fat::geometry::reference::neutral_66();
    let (mx, my) = r
        .iter()
        .fold((f64::MAX, f64::MAX), |(a, b), p| (a.min(p[0]), b.min(p[1])));
    r.iter()
        .map(|p| [x0 + (p[0] - mx) * size, y0 + (p[1] - my) * size])
        .collect()
}

/// Writes with a path-based writer into a temporary file and returns the bytes.
fn written(write: impl FnOnce(&Path)) -> Vec<u8> {
    let dir = tempfile::tempdir().expect("temporary folder");
    let path = dir.path().join("seed");
    write(&path);
    std::fs::read(&path).expect("reading the seed back")
}

/// The first `n` lines of a sample file.
fn sample_head(name: &str, n: usize) -> Vec<u8> {
    let text = std::fs::read_to_string(samples().join(name)).expect("the bundled sample");
    let mut head: String = text.lines().take(n).collect::<Vec<_>>().join("\n");
    head.push('\n');
    head.into_bytes()
}

/// OpenFace CSVs: two faces over three frames (one row failed, one with a NaN point) as fat writes
/// them, and the head of the bundled sample's.
pub fn csv_seeds() -> Vec<Vec<u8>> {
    let mut rows = Vec::new();
    for frame in 0..3u64 {
        for id in 0..2i64 {
            let mut points = face(120.0, 40.0 + 150.0 * id as f64, 30.0 + frame as f64);
            if frame == 1 && id == 1 {
                points[30][1] = f64::NAN;
            }
            let row = LandmarkRow {
                frame,
                timestamp: Some(frame as f64 / 25.0),
                confidence: Some(0.9),
                success: frame != 2 || id == 0,
                points,
            };
            rows.push((id, row));
        }
    }
    let ours = written(|p| write_openface_csv_faces(p, &rows).expect("writing the CSV"));
    vec![ours, sample_head("clip.csv", 4)]
}

/// `.pts` files of 68 points (fat's writer, the bundled sample) and of 66.
pub fn pts_seeds() -> Vec<Vec<u8>> {
    let ours = written(|p| write_pts(p, &face(150.0, 20.0, 10.0)).expect("writing the .pts"));
    let mut p66 = String::from("version: 1\nn_points: 66\n{\n");
    for p in face(90.0, 5.0, 5.0) {
        p66.push_str(&format!("{} {}\n", p[0], p[1]));
    }
    p66.push_str("}\n");
    let sample = std::fs::read(samples().join("target.pts")).expect("the bundled sample");
    vec![ours, sample, p66.into_bytes()]
}

/// CK+ landmark files: 68 lines in CK+'s exponent notation, and 66 plain ones with CRLF.
pub fn ckplus_seeds() -> Vec<Vec<u8>> {
    let mut ck = String::new();
    for p in to_ibug68(&face(200.0, 100.0, 50.0)) {
        ck.push_str(&format!("   {:.7e}   {:.7e}\n", p[0], p[1]));
    }
    let mut plain = String::new();
    for p in face(80.0, 3.0, 4.0) {
        plain.push_str(&format!("{:.3} {:.3}\r\n", p[0], p[1]));
    }
    vec![ck.into_bytes(), plain.into_bytes()]
}

/// Training-set manifests: every column, quoting, and the minimal set of columns.
pub fn manifest_seeds() -> Vec<Vec<u8>> {
    let full = "subject, expression, image, landmarks, sequence, frame, notes\n\
                S001, neutral, S001/n.png, S001/n.pts, 1, 1, \n\
                S001, happy,\"S001/h, 1.png\", S001/h.pts, 1, 2, \"said \"\"hi\"\"\"\n\
                S002, neutral, S002/n.png, S002/n.pts, , , x\n";
    let minimal = "\u{feff}Subject,Expression,Image,Landmarks\r\na,neutral,a.png,a.txt\r\n";
    vec![full.as_bytes().to_vec(), minimal.as_bytes().to_vec()]
}

/// Live feeds: an OpenFace CSV stream (header first) and a JSON-lines stream.
pub fn line_seeds() -> Vec<Vec<u8>> {
    let csv = csv_seeds().swap_remove(0);
    let mut json = String::new();
    for (k, p) in [Some(1), None, Some(3)].into_iter().enumerate() {
        let mut o = serde_json::json!({
            "landmarks": to_ibug68(&face(100.0, 10.0 + k as f64, 20.0)),
            "confidence": 0.95,
            "success": 1,
            "timestamp": k as f64 * 0.04,
        });
        if let Some(f) = p {
            o["frame"] = f.into();
        }
        json.push_str(&o.to_string());
        json.push('\n');
    }
    vec![csv, json.into_bytes()]
}

fn random(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| rng.gen_range(-1.0..1.0))
}

/// Target files: a direct-warp target on a small smooth photo, and the same with a rank-2
/// personalized predictor.
pub fn target_seeds() -> Vec<Vec<u8>> {
    let photo = image::RgbImage::from_fn(128, 128, |x, y| {
        image::Rgb([(x * 2) as u8, (y * 2) as u8, ((x + y) / 2) as u8])
    });
    let t = Target::from_photo("fuzz", &photo, &face(70.0, 30.0, 25.0)).expect("a valid target");
    let mut personal = t.clone();
    let d = Template::new(&t.template_shape, &t.mesh, t.template_size)
        .expect("the target's template")
        .d();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    personal.predictors.insert(
        0,
        (
            ModelKind::Personal,
            Predictor {
                d,
                v: 132,
                k: 2,
                b: (0..2 * d).map(|_| rng.gen_range(-0.1..0.1)).collect(),
                a: (0..2 * 132).map(|_| rng.gen_range(-0.1..0.1)).collect(),
            },
        ),
    );
    [t, personal]
        .iter()
        .map(|t| t.to_bytes().expect("writing the target"))
        .collect()
}

/// A small model file: 3 subjects, rank 2, a 24 px template.
pub fn model_seed() -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let shape = fat::geometry::reference::neutral_66();
    let mesh = Mesh::from_shape(&shape).expect("the reference mesh");
    let t = Template::new(&shape, &mesh, 24).expect("the template");
    let (d, v, p, k) = (t.d(), 132, 3, 2);
    let fa = appearance_feature(&vec![0.0; d], t.width, &t.pixels).len();
    let rows = |m: DMatrix<f64>| -> Vec<Vec<f64>> {
        m.row_iter().map(|r| r.iter().copied().collect()).collect()
    };
    let model = Model {
        template_shape: shape,
        template_size: 24,
        mesh,
        shape_kernel: GaussianKernel {
            centers: rows(random(&mut rng, p, v)),
            sigma: 3.0,
        },
        appearance_kernel: GaussianKernel {
            centers: rows(random(&mut rng, p, fa)),
            sigma: f64::INFINITY,
        },
        personal: PersonalModel {
            t_b: random(&mut rng, d, k * p),
            t_a: random(&mut rng, v, k * p),
            rank: k,
        },
        generic: LowRank {
            b: random(&mut rng, d, k),
            a: random(&mut rng, v, k),
        },
        info: TrainingInfo {
            dataset: "fuzz".into(),
            subjects: p,
            images: 12,
            rank: k,
            ridge: 1.0,
            personal_ridge: 0.5,
            shape_bandwidth: 1.0,
            appearance_bandwidth: f64::INFINITY,
            iterations: 4,
        },
    };
    model.to_bytes().expect("writing the model")
}

/// A mutation of a framed file (`.fatt`, `.fatm`: magic, version, length, CRC, then a u32 header
/// length, the JSON header and the blobs): a quarter of the time the bytes as they are (the framing
/// must catch it), otherwise the JSON header or the blobs, framed again with the right length and
/// checksum (now and then with the old header length).
pub fn framed(
    m: &mut Mutator,
    input: &[u8],
    others: &[Vec<u8>],
    magic: &[u8; 8],
    version: u32,
) -> Vec<u8> {
    let payload = match fat::container::unwrap(input, magic, version) {
        Ok(p) if p.len() >= 4 && m.rng.gen_range(0..4) != 0 => p,
        _ => return m.mutate(input, others),
    };
    let n = u32::from_le_bytes([payload[0], payload[1], payload[2], payload[3]]) as usize;
    let (json, blobs) = payload[4..].split_at(n.min(payload.len() - 4));
    let (json, blobs) = if m.rng.gen_bool(0.6) {
        (m.mutate(json, &[]), blobs.to_vec())
    } else {
        (json.to_vec(), m.mutate(blobs, &[]))
    };
    let prefix = if m.rng.gen_bool(0.95) {
        json.len() as u32
    } else {
        n as u32
    };
    let mut p = prefix.to_le_bytes().to_vec();
    p.extend_from_slice(&json);
    p.extend_from_slice(&blobs);
    fat::container::wrap(magic, version, &p)
}
