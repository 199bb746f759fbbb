//! Landmarks: the 68-point iBUG scheme that trackers write, the paper's 66-point scheme used inside
//! `fat`, and readers for the formats users already have (see docs/ARCHITECTURE.md, 'Landmarks').
//!
//! Every reader converts to the 66-point scheme (the 68 without the inner-mouth corners, 0-based 60 and
//! 64). In that scheme points 60..=65 outline the inner lips.

use std::path::PathBuf;

use crate::Point;

pub mod check;
pub mod formats;

pub use formats::{
    parse_ckplus, parse_openface_csv, parse_pts, parse_shape, read_ckplus, read_openface_csv,
    read_pts, read_shape, write_openface_csv, write_openface_csv_faces, write_pts, CsvLineParser,
};

/// Errors of the landmark readers. Messages start with the file and line.
#[derive(Debug, thiserror::Error)]
pub enum LandmarkError {
    #[error("landmarks {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// `line` is 1-based.
    #[error("landmarks {path} line {line}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("landmarks {path}: {count} points, expected 68 or 66")]
    PointCount { path: PathBuf, count: usize },
    #[error("landmarks {path}: {message}")]
    Format { path: PathBuf, message: String },
}

/// Indices (68-point scheme) that the 66-point scheme drops: the inner-mouth corners.
pub const DROPPED_68: [usize; 2] = [60, 64];

/// Indices of the inner-lip polygon in the 66-point scheme, in order around the mouth.
pub const INNER_LIPS_66: [usize; 6] = [60, 61, 62, 63, 64, 65];

/// Converts 68 (iBUG) or 66 (paper) points to the 66-point scheme.
pub fn to_paper66(points: &[Point]) -> Option<Vec<Point>> {
    match points.len() {
        66 => Some(points.to_vec()),
        68 => Some(
            points
                .iter()
                .enumerate()
                .filter(|(i, _)| !DROPPED_68.contains(i))
                .map(|(_, p)| *p)
                .collect(),
        ),
        _ => None,
    }
}

/// Converts 66 points back to 68 (the inner-mouth corners are taken as the outer-mouth corners'
/// midpoint with the inner lips', which is how trackers place them on a closed mouth).
/// `to_paper66(&to_ibug68(p))` gives back `p` exactly.
///
/// # Panics
/// When `points` does not hold 66 points (a caller's bug: every reader returns 66).
pub fn to_ibug68(points: &[Point]) -> Vec<Point> {
    assert_eq!(points.len(), 66, "to_ibug68 takes 66 points");
    let mut out = Vec::with_capacity(68);
    out.extend_from_slice(&points[..60]);
    // 68-scheme 60: inner corner left, near outer corner 48 and inner lips 61/67 (66-scheme 60/65).
    let mid = |a: Point, b: Point| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
    out.push(mid(points[48], mid(points[60], points[65])));
    out.extend_from_slice(&points[60..63]);
    // 68-scheme 64: inner corner right, near outer corner 54 and inner lips 63/65 (66-scheme 62/63).
    out.push(mid(points[54], mid(points[62], points[63])));
    out.extend_from_slice(&points[63..66]);
    out
}

/// One row of a per-frame landmark file.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkRow {
    /// 0-based index of the decoded frame that this row describes (OpenFace's `frame` minus one).
    pub frame: u64,
    /// The file's timestamp in seconds, when it has one (informative; frames are matched by number;
    /// a NaN timestamp reads as `None`).
    pub timestamp: Option<f64>,
    /// The tracker's confidence in 0..=1, when it reports one.
    pub confidence: Option<f64>,
    /// The tracker's own success flag (`true` when the file has none).
    pub success: bool,
    /// 66 points (converted from 68); may contain NaN when the file does.
    pub points: Vec<Point>,
}

impl LandmarkRow {
    /// What this row says, with rows of a lower confidence than `min_confidence` refused.
    pub fn classify(&self, min_confidence: f64) -> FrameLandmarks {
        if !self.success {
            return FrameLandmarks::Failed;
        }
        if let Some(c) = self.confidence {
            if c.is_nan() || c < min_confidence {
                return FrameLandmarks::LowConfidence(c);
            }
        }
        if self.points.len() != crate::N_POINTS
            || self
                .points
                .iter()
                .any(|p| !p[0].is_finite() || !p[1].is_finite())
        {
            return FrameLandmarks::Invalid;
        }
        FrameLandmarks::Good(self.points.clone())
    }
}

/// What a landmark source says about one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameLandmarks {
    /// 66 finite points.
    Good(Vec<Point>),
    /// No row for this frame.
    Missing,
    /// The tracker said `success = 0`.
    Failed,
    /// Confidence below the threshold.
    LowConfidence(f64),
    /// A row whose points are NaN or infinite.
    Invalid,
}

/// All rows of a per-frame landmark file, indexed by frame, face by face.
#[derive(Debug, Clone)]
pub struct LandmarkTrack {
    pub path: PathBuf,
    /// Rows sorted by frame; at most one per frame (with several faces, the lowest `face_id`).
    pub rows: Vec<LandmarkRow>,
    /// Every face of the file (its `face_id`, and its rows sorted by frame), by increasing id.
    pub faces: Vec<FaceRows>,
}

/// The rows of one `face_id`.
#[derive(Debug, Clone)]
pub struct FaceRows {
    pub id: i64,
    pub rows: Vec<LandmarkRow>,
}

/// What a landmark file says about one face in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceLandmarks {
    pub id: i64,
    pub landmarks: FrameLandmarks,
    /// The box of the row's points when they are all finite, also for a row that is not usable
    /// (failed, low confidence): where the face is, as far as the file knows.
    pub region: Option<crate::geometry::BBox>,
}

impl LandmarkTrack {
    /// Reads a per-frame file (OpenFace 2.x CSV, with or without `face_id`). A single-shape file
    /// (`.pts`, CK+ `_landmarks.txt`) is read as a one-frame track.
    pub fn load(path: &std::path::Path) -> Result<Self, LandmarkError> {
        formats::load_track(path)
    }

    /// [`LandmarkTrack::load`] on a file's bytes; `path` names the file in errors and in the track.
    pub fn from_bytes(path: &std::path::Path, bytes: &[u8]) -> Result<Self, LandmarkError> {
        formats::parse_track(path, bytes)
    }

    /// A track from (face_id, row) pairs sorted by frame, then face.
    pub fn from_faces(path: PathBuf, found: Vec<(i64, LandmarkRow)>) -> LandmarkTrack {
        let mut rows: Vec<LandmarkRow> = Vec::new();
        let mut faces: Vec<FaceRows> = Vec::new();
        // Indexed by id: a file may have a new face_id on every row.
        let mut index: std::collections::HashMap<i64, usize> = std::collections::HashMap::new();
        for (id, row) in found {
            if rows.last().map(|r| r.frame) != Some(row.frame) {
                rows.push(row.clone());
            }
            match index.get(&id) {
                Some(&i) => faces[i].rows.push(row),
                None => {
                    index.insert(id, faces.len());
                    faces.push(FaceRows {
                        id,
                        rows: vec![row],
                    });
                }
            }
        }
        faces.sort_by_key(|f| f.id);
        LandmarkTrack { path, rows, faces }
    }

    /// A one-face track from rows sorted by frame (face id 0).
    pub fn from_rows(path: PathBuf, rows: Vec<LandmarkRow>) -> LandmarkTrack {
        LandmarkTrack::from_faces(path, rows.into_iter().map(|r| (0, r)).collect())
    }

    /// The landmarks for a 0-based frame index, classified with `min_confidence` (the lowest
    /// `face_id` of the frame).
    pub fn get(&self, frame: u64, min_confidence: f64) -> FrameLandmarks {
        row_at(&self.rows, frame).map_or(FrameLandmarks::Missing, |r| r.classify(min_confidence))
    }

    /// Every face that has a row in this frame, by increasing id.
    pub fn faces_at(&self, frame: u64, min_confidence: f64) -> Vec<FaceLandmarks> {
        self.faces
            .iter()
            .filter_map(|f| {
                let row = row_at(&f.rows, frame)?;
                let region = crate::geometry::BBox::of(&row.points);
                Some(FaceLandmarks {
                    id: f.id,
                    landmarks: row.classify(min_confidence),
                    region,
                })
            })
            .collect()
    }

    /// The largest frame index that has a row, if any.
    pub fn last_frame(&self) -> Option<u64> {
        self.rows.last().map(|r| r.frame)
    }
}

fn row_at(rows: &[LandmarkRow], frame: u64) -> Option<&LandmarkRow> {
    rows.binary_search_by_key(&frame, |r| r.frame)
        .ok()
        .map(|i| &rows[i])
}
