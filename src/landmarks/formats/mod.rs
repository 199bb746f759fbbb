//! Readers (and writers) for the landmark files users already have: OpenFace 2.x `FeatureExtraction`
//! CSV, iBUG `.pts` and CK+ `_landmarks.txt` (see docs/ARCHITECTURE.md, 'Landmarks').
//!
//! Every reader returns the paper's 66-point scheme. The CSV reader keeps what the tracker said (NaN
//! points, `success = 0`, low confidence) so that [`LandmarkTrack::get`] can classify each frame for
//! the privacy rule; the single-shape readers (`.pts`, CK+) reject non-finite points, because a single
//! shape is used directly as geometry (a target's neutral, a training frame). Nothing here panics on
//! bad input: every failure is a [`LandmarkError`] naming the file, the 1-based line and what was
//! expected.

//!
//! One file per concern: `openface.rs` reads OpenFace CSV (its header in `columns.rs`), `pts.rs`
//! the single-shape `.pts` and CK+ files, `write.rs` writes CSV and `.pts`; `records.rs` is the CSV
//! splitting that the crate's CSV inputs share, and `shared.rs` the helpers of all of them. This file
//! chooses a reader by content ([`read_shape`], [`LandmarkTrack::load`]).

use std::path::Path;

use super::{LandmarkError, LandmarkRow, LandmarkTrack};
use crate::Point;

mod columns;
mod openface;
mod pts;
pub(crate) mod records;
mod shared;
mod write;

pub use openface::{parse_openface_csv, read_openface_csv, CsvLineParser};
pub use pts::{parse_ckplus, parse_pts, read_ckplus, read_pts};
pub use write::{write_openface_csv, write_openface_csv_faces, write_pts};

use openface::{lowest_face_rows, parse_openface_faces};
use pts::{ckplus_from_text, pts_from_text};
use shared::{all_finite, decode_text, read_bytes};

/// Reads one shape from `.pts`, CK+ `.txt`, or an OpenFace CSV, chosen by content: a `.pts` header
/// (`version:`, `n_points:` or `{`), a CSV header (a first line naming OpenFace columns such as
/// `frame` or `x_0`; the first row with `success` and finite points is taken), otherwise CK+.
pub fn read_shape(path: &Path) -> Result<Vec<Point>, LandmarkError> {
    parse_shape(path, &read_bytes(path)?)
}

/// [`read_shape`] on a file's bytes; `path` only names the file in errors.
pub fn parse_shape(path: &Path, bytes: &[u8]) -> Result<Vec<Point>, LandmarkError> {
    let text = decode_text(path, bytes)?;
    match detect(&text) {
        Kind::Pts => pts_from_text(path, &text),
        Kind::Csv => lowest_face_rows(path, parse_openface_faces(path, &text)?)
            .into_iter()
            .find(|r| r.success && all_finite(&r.points))
            .map(|r| r.points)
            .ok_or_else(|| LandmarkError::Format {
                path: path.to_path_buf(),
                message: "no row with success = 1 and finite points".into(),
            }),
        Kind::CkPlus => ckplus_from_text(path, &text),
    }
}

/// Reads a per-frame file (chosen by content as in [`read_shape`]); a single shape is a one-frame
/// track (frame 0, success, no confidence).
pub(super) fn load_track(path: &Path) -> Result<LandmarkTrack, LandmarkError> {
    parse_track(path, &read_bytes(path)?)
}

/// [`LandmarkTrack::load`] on a file's bytes; `path` names the file in errors and in the track.
pub(super) fn parse_track(path: &Path, bytes: &[u8]) -> Result<LandmarkTrack, LandmarkError> {
    let text = decode_text(path, bytes)?;
    let faces = match detect(&text) {
        Kind::Csv => parse_openface_faces(path, &text)?,
        kind => {
            let points = if kind == Kind::Pts {
                pts_from_text(path, &text)?
            } else {
                ckplus_from_text(path, &text)?
            };
            vec![(
                0,
                LandmarkRow {
                    frame: 0,
                    timestamp: None,
                    confidence: None,
                    success: true,
                    points,
                },
            )]
        }
    };
    Ok(LandmarkTrack::from_faces(path.to_path_buf(), faces))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Csv,
    Pts,
    CkPlus,
}

fn detect(text: &str) -> Kind {
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("");
    if first == "{" || first.starts_with("version") || first.starts_with("n_points") {
        Kind::Pts
    } else if looks_like_csv_header(first) {
        Kind::Csv
    } else {
        Kind::CkPlus
    }
}

/// Whether a line names OpenFace columns, whatever it is separated by: such a line is a CSV
/// header (perhaps a wrong one, which the CSV reader then explains), never `x y` numbers.
pub fn looks_like_csv_header(line: &str) -> bool {
    const NAMES: [&str; 7] = [
        "frame",
        "face_id",
        "timestamp",
        "confidence",
        "success",
        "x_0",
        "y_0",
    ];
    line.split([',', ';', '\t', ' '])
        .any(|f| NAMES.contains(&f.trim()))
}

#[cfg(test)]
pub(super) mod test_util {
    #![allow(dead_code)]
    use std::path::PathBuf;

    use rand::Rng;
    use rand_chacha::ChaCha8Rng;

    use super::super::LandmarkError;
    use crate::Point;

    pub(crate) fn put(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write test file");
        p
    }

    /// 68 distinct points with three decimals (so that writing with 3 decimals is exact).
    pub(crate) fn shape68(rng: &mut ChaCha8Rng) -> Vec<Point> {
        (0..68)
            .map(|_| {
                [
                    rng.gen_range(0..600_000) as f64 / 1000.0,
                    rng.gen_range(0..600_000) as f64 / 1000.0,
                ]
            })
            .collect()
    }

    pub(crate) fn header68(face_id: bool) -> String {
        let mut h = String::from("frame");
        if face_id {
            h.push_str(", face_id");
        }
        h.push_str(", timestamp, confidence, success");
        for axis in ["x", "y"] {
            for i in 0..68 {
                h.push_str(&format!(", {axis}_{i}"));
            }
        }
        h
    }

    /// An OpenFace 2.x row: `frame, face_id, timestamp, confidence, success, x.., y..`.
    pub(crate) fn row68(
        frame1: &str,
        face: Option<i64>,
        conf: f64,
        success: u8,
        pts: &[Point],
    ) -> String {
        let mut r = frame1.to_string();
        if let Some(f) = face {
            r.push_str(&format!(", {f}"));
        }
        r.push_str(&format!(", 0.033, {conf}, {success}"));
        for axis in 0..2 {
            for p in pts {
                r.push_str(&format!(", {}", p[axis]));
            }
        }
        r
    }

    pub(crate) fn msg(e: LandmarkError) -> String {
        e.to_string()
    }
    pub(crate) fn pts_text(points: &[Point], declared: usize) -> String {
        let mut t = format!("version: 1\nn_points:  {declared}\n{{\n");
        for p in points {
            t.push_str(&format!("{} {}\n", p[0], p[1]));
        }
        t.push_str("}\n");
        t
    }

    pub(crate) fn ck_text(points: &[Point]) -> String {
        points
            .iter()
            .map(|p| format!("   {:.7e}   {:.7e}\n", p[0], p[1]))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::{to_ibug68, to_paper66, FrameLandmarks};
    use super::test_util::*;
    use super::*;

    #[test]
    fn track_get_classifies_every_case() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let a = shape68(&mut rng);
        let mut inf = a.clone();
        inf[3][0] = f64::INFINITY;
        let text = [
            header68(true),
            row68("1", Some(0), 0.98, 1, &a),
            row68("2", Some(0), 0.98, 0, &a),
            row68("3", Some(0), 0.2, 1, &a),
            row68("4", Some(0), 0.98, 1, &inf),
            row68("6", Some(0), 0.98, 1, &a).replace(", 0.98,", ", nan,"),
        ]
        .join("\n");
        let track = LandmarkTrack::load(&put(&dir, "a.csv", &text)).unwrap();
        let good = to_paper66(&a).unwrap();
        assert_eq!(track.get(0, 0.5), FrameLandmarks::Good(good));
        assert_eq!(track.get(1, 0.5), FrameLandmarks::Failed);
        assert_eq!(track.get(2, 0.5), FrameLandmarks::LowConfidence(0.2));
        assert!(matches!(track.get(2, 0.1), FrameLandmarks::Good(_)));
        assert_eq!(track.get(3, 0.5), FrameLandmarks::Invalid);
        assert_eq!(track.get(4, 0.5), FrameLandmarks::Missing);
        assert!(matches!(track.get(5, 0.5), FrameLandmarks::LowConfidence(c) if c.is_nan()));
        assert_eq!(track.get(99, 0.5), FrameLandmarks::Missing);
        assert_eq!(track.last_frame(), Some(5));
    }

    #[test]
    fn read_shape_and_load_track_choose_by_content() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (a, b, c) = (shape68(&mut rng), shape68(&mut rng), shape68(&mut rng));
        let want = |s: &[Point]| to_paper66(s).unwrap();
        // Names say nothing: content decides.
        let pts = put(&dir, "shape.txt", &pts_text(&a, 68));
        let ck = put(&dir, "shape.pts", &ck_text(&b));
        let mut nan = c.clone();
        nan[0][0] = f64::NAN;
        let csv_text = [
            header68(true),
            row68("1", Some(0), 0.9, 0, &a),
            row68("2", Some(0), 0.9, 1, &nan),
            row68("3", Some(0), 0.9, 1, &c),
        ]
        .join("\n");
        let csv = put(&dir, "shape.dat", &csv_text);
        assert_eq!(read_shape(&pts).unwrap(), want(&a));
        assert_eq!(read_shape(&ck).unwrap(), want(&b));
        assert_eq!(read_shape(&csv).unwrap(), want(&c));

        for (path, shape) in [(&pts, &a), (&ck, &b)] {
            let t = LandmarkTrack::load(path).unwrap();
            assert_eq!(t.rows.len(), 1);
            assert_eq!(t.get(0, 0.99), FrameLandmarks::Good(want(shape)));
            assert_eq!(t.get(1, 0.99), FrameLandmarks::Missing);
        }
        assert_eq!(LandmarkTrack::load(&csv).unwrap().rows.len(), 3);

        let none = [header68(true), row68("1", Some(0), 0.9, 0, &a)].join("\n");
        let m = msg(read_shape(&put(&dir, "none.csv", &none)).unwrap_err());
        assert!(
            m.contains("no row with success = 1 and finite points"),
            "{m}"
        );
    }

    #[test]
    fn ibug68_and_paper66_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        for _ in 0..20 {
            let p66: Vec<Point> = shape68(&mut rng)[..66].to_vec();
            let p68 = to_ibug68(&p66);
            assert_eq!(p68.len(), 68);
            assert_eq!(to_paper66(&p68).unwrap(), p66);
            // The kept points keep their iBUG indices: 68-scheme 61..=63 and 65..=67 are 66-scheme
            // 60..=62 and 63..=65.
            assert_eq!(&p68[61..64], &p66[60..63]);
            assert_eq!(&p68[65..68], &p66[63..66]);
        }
        assert_eq!(to_paper66(&[[0.0; 2]; 67]), None);
    }

    #[test]
    fn real_obama_and_openface_files() {
        let test = "real_obama_and_openface_files";
        if let Some(obama) = crate::test_env::shared_data(test, "obama/s01.openface.csv") {
            let t = LandmarkTrack::load(&obama).unwrap();
            assert_eq!(t.rows.len(), 115);
            assert_eq!(t.last_frame(), Some(114));
            assert!(t.rows.iter().all(|r| r.success));
            assert!((0..115).all(|f| matches!(t.get(f, 0.5), FrameLandmarks::Good(_))));
        }
        let Some(test) = crate::test_env::shared_data(test, "openface/OpenFace_Test.csv") else {
            return;
        };
        let rows = read_openface_csv(&test).unwrap();
        let failed = rows.iter().filter(|r| !r.success).count();
        let low = rows
            .iter()
            .filter(|r| r.confidence.is_some_and(|c| c < 0.9))
            .count();
        eprintln!(
            "OpenFace_Test.csv: {} rows, {failed} success=0, {low} confidence < 0.9",
            rows.len()
        );
        assert_eq!(rows.len(), 100);
        assert_eq!(failed, 0);
        assert_eq!(rows[0].frame, 0);
        assert_eq!(rows[1].timestamp, Some(0.001));
        assert_eq!(rows[0].confidence, Some(0.883333));
        // First row's x_0 and y_0 (read with awk), not X_0 = -62.2713 nor gaze_0_x.
        assert_eq!(rows[0].points[0], [277.276, 181.19]);
    }

    #[test]
    fn garbage_input_never_panics() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(15);
        let a = shape68(&mut rng);
        let csv = [
            header68(true),
            row68("1", Some(0), 0.9, 1, &a),
            row68("2", Some(0), 0.9, 1, &a),
        ]
        .join("\n");
        let seeds = [csv, pts_text(&a, 68), ck_text(&a)];
        let alphabet = b"0123456789.,-+e \n\r{}:nax_y";
        let path = dir.path().join("g");
        type Reader = fn(&Path) -> Result<(), LandmarkError>;
        let readers: [Reader; 5] = [
            |p| read_openface_csv(p).map(drop),
            |p| read_pts(p).map(drop),
            |p| read_ckplus(p).map(drop),
            |p| read_shape(p).map(drop),
            |p| LandmarkTrack::load(p).map(drop),
        ];
        for round in 0..150 {
            let bytes: Vec<u8> = match round % 3 {
                // Random bytes.
                0 => (0..rng.gen_range(0..400)).map(|_| rng.gen()).collect(),
                // A valid file truncated anywhere (even inside a UTF-8 sequence or a number).
                1 => {
                    let s = seeds[rng.gen_range(0..3)].as_bytes();
                    s[..rng.gen_range(0..=s.len())].to_vec()
                }
                // A valid file with a few characters replaced by plausible ones.
                _ => {
                    let mut s = seeds[rng.gen_range(0..3)].as_bytes().to_vec();
                    for _ in 0..rng.gen_range(1..8) {
                        let i = rng.gen_range(0..s.len());
                        s[i] = alphabet[rng.gen_range(0..alphabet.len())];
                    }
                    s
                }
            };
            std::fs::write(&path, &bytes).unwrap();
            for read in &readers {
                if let Err(e) = read(&path) {
                    assert!(e.to_string().len() < 400, "long message: {e}");
                }
            }
        }
        assert!(matches!(
            read_pts(&dir.path().join("absent")),
            Err(LandmarkError::Io { .. })
        ));
    }

    #[test]
    fn ten_thousand_rows_read_quickly() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(16);
        let a = shape68(&mut rng);
        let mut text = header68(true);
        for f in 1..=10_000 {
            text.push('\n');
            text.push_str(&row68(&f.to_string(), Some(0), 0.98, 1, &a));
        }
        let path = put(&dir, "big.csv", &text);
        let t0 = std::time::Instant::now();
        let rows = read_openface_csv(&path).unwrap();
        let dt = t0.elapsed();
        eprintln!("10,000 rows ({} MB) read in {dt:?}", text.len() / 1_000_000);
        assert_eq!(rows.len(), 10_000);
        // Generous bound for a loaded 2-core machine; typical is far below (see the report).
        assert!(dt.as_secs_f64() < 3.0, "{dt:?}");
    }
}
