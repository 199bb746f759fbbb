//! Privacy fails closed (DESIGN §8): the per-frame decision whether a frame's landmarks may be used to
//! replace the face, whether the last good face is held, or whether the face region is obscured.
//!
//! A frame's landmarks are unusable when they are missing, failed, low-confidence or not finite (the
//! [`FrameLandmarks`] classification), when they jump further than a face moves between two frames, or
//! when the mesh on them is degenerate (many flipped triangles, a collapsed face). For up to
//! `hold_frames` such frames the last good landmarks are used again ("held"); after that the frame is
//! obscured: the last known face box, grown (more the longer the gap), or the whole frame when no face
//! has been seen yet. An original face never reaches the output.

use crate::geometry::{face_scale, mean_displacement, BBox, Mesh};
use crate::landmarks::FrameLandmarks;
use crate::Point;

/// Settings of the privacy rule.
#[derive(Debug, Clone)]
pub struct GateConfig {
    /// How many consecutive unusable frames keep the last good face before obscuring.
    pub hold_frames: u32,
    /// A frame whose landmarks moved by more than this fraction of the face's size (RMS radius) from
    /// the last accepted frame, and also from the previous frame, is a jump.
    pub max_jump: f64,
    /// A frame whose face size changed by more than this factor from the last accepted frame is a jump.
    pub max_scale_change: f64,
    /// More than this fraction of flipped mesh triangles makes a shape degenerate.
    pub max_flipped: f64,
    /// The obscured box is the last face box grown by this factor…
    pub obscure_grow: f64,
    /// …plus this much per frame since the last good frame (the face may have moved).
    pub obscure_grow_per_frame: f64,
    /// Obscure the whole frame instead of the face box.
    pub obscure_whole_frame: bool,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig {
            hold_frames: 3,
            max_jump: 0.35,
            max_scale_change: 1.3,
            max_flipped: 0.1,
            obscure_grow: 1.8,
            obscure_grow_per_frame: 0.1,
            obscure_whole_frame: false,
        }
    }
}

/// Why a frame's own landmarks were not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    Missing,
    Failed,
    LowConfidence,
    Invalid,
    Jump,
    Degenerate,
}

/// What to do with one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// Replace the face using this frame's own landmarks.
    Replace(Vec<Point>),
    /// Replace the face using the last good landmarks (this frame's were unusable).
    Hold(Vec<Point>, Rejection),
    /// Obscure this region (`None`: the whole frame).
    Obscure(Option<BBox>, Rejection),
}

/// The privacy state machine, fed one frame at a time in order.
#[derive(Debug, Clone)]
pub struct Gate {
    config: GateConfig,
    /// Signed areas' signs of the mesh triangles on a reference shape, for the flip test.
    mesh: Option<(Mesh, Vec<f64>)>,
    last_good: Option<Vec<Point>>,
    prev_raw: Option<Vec<Point>>,
    since_good: u32,
}

fn signed_area(s: &[Point], t: &[usize; 3]) -> f64 {
    let (a, b, c) = (s[t[0]], s[t[1]], s[t[2]]);
    (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
}

impl Gate {
    /// A gate; with `mesh` and a `reference` shape on it, shapes whose triangles flip are rejected.
    pub fn new(config: GateConfig, mesh: Option<(&Mesh, &[Point])>) -> Gate {
        let mesh = mesh.map(|(m, reference)| {
            let signs = m
                .triangles
                .iter()
                .map(|t| signed_area(reference, t).signum())
                .collect();
            (m.clone(), signs)
        });
        Gate {
            config,
            mesh,
            last_good: None,
            prev_raw: None,
            since_good: 0,
        }
    }

    fn degenerate(&self, s: &[Point]) -> bool {
        let scale = face_scale(s);
        if scale.is_nan() || scale <= 2.0 {
            return true;
        }
        if let Some((mesh, signs)) = &self.mesh {
            let flipped = mesh
                .triangles
                .iter()
                .zip(signs)
                .filter(|(t, sign)| signed_area(s, t) * **sign < 0.0)
                .count();
            if flipped as f64 > self.config.max_flipped * mesh.triangles.len() as f64 {
                return true;
            }
        }
        false
    }

    fn jumps(&self, a: &[Point], b: &[Point]) -> bool {
        let (sa, sb) = (face_scale(a), face_scale(b));
        let ratio = sa.max(sb) / sa.min(sb).max(1e-9);
        ratio > self.config.max_scale_change
            || mean_displacement(a, b) > self.config.max_jump * sa.max(sb)
    }

    /// Decides one frame.
    pub fn decide(&mut self, landmarks: FrameLandmarks) -> Decision {
        let rejection = match landmarks {
            FrameLandmarks::Good(points) => {
                let raw_prev = self.prev_raw.replace(points.clone());
                if self.degenerate(&points) {
                    Rejection::Degenerate
                } else if let Some(last) = &self.last_good {
                    // A jump from the last accepted face is accepted only when the previous frame
                    // agrees with it: a real cut or a fast move persists, a tracker glitch does not.
                    let from_last = self.jumps(last, &points);
                    let confirmed = raw_prev.as_ref().is_some_and(|p| !self.jumps(p, &points));
                    if from_last && !confirmed {
                        Rejection::Jump
                    } else {
                        return self.accept(points);
                    }
                } else {
                    return self.accept(points);
                }
            }
            FrameLandmarks::Missing => Rejection::Missing,
            FrameLandmarks::Failed => Rejection::Failed,
            FrameLandmarks::LowConfidence(_) => Rejection::LowConfidence,
            FrameLandmarks::Invalid => Rejection::Invalid,
        };
        if !matches!(rejection, Rejection::Jump | Rejection::Degenerate) {
            self.prev_raw = None;
        }
        self.since_good = self.since_good.saturating_add(1);
        match &self.last_good {
            Some(last) if self.since_good <= self.config.hold_frames => {
                Decision::Hold(last.clone(), rejection)
            }
            Some(last) if !self.config.obscure_whole_frame => {
                let grow = self.config.obscure_grow
                    + self.config.obscure_grow_per_frame * self.since_good as f64;
                Decision::Obscure(BBox::of(last).map(|b| b.grown(grow)), rejection)
            }
            _ => Decision::Obscure(None, rejection),
        }
    }

    fn accept(&mut self, points: Vec<Point>) -> Decision {
        self.since_good = 0;
        self.last_good = Some(points.clone());
        Decision::Replace(points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face(dx: f64, scale: f64) -> Vec<Point> {
        (0..66)
            .map(|i| {
                let a = i as f64 / 66.0 * std::f64::consts::TAU;
                [
                    100.0 + dx + scale * a.cos() * (1.0 + 0.1 * (i % 3) as f64),
                    100.0 + scale * a.sin(),
                ]
            })
            .collect()
    }

    #[test]
    fn holds_then_obscures_a_grown_box() {
        let mut g = Gate::new(
            GateConfig {
                hold_frames: 2,
                ..Default::default()
            },
            None,
        );
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(0.0, 50.0))),
            Decision::Replace(_)
        ));
        assert!(matches!(
            g.decide(FrameLandmarks::Missing),
            Decision::Hold(_, Rejection::Missing)
        ));
        assert!(matches!(
            g.decide(FrameLandmarks::Invalid),
            Decision::Hold(_, Rejection::Invalid)
        ));
        let Decision::Obscure(Some(b), Rejection::Failed) = g.decide(FrameLandmarks::Failed) else {
            panic!()
        };
        let face_box = BBox::of(&face(0.0, 50.0)).unwrap();
        assert!(
            b.x0 < face_box.x0 && b.x1 > face_box.x1 && b.y0 < face_box.y0 && b.y1 > face_box.y1
        );
        // The box keeps growing while the gap lasts.
        let Decision::Obscure(Some(b2), _) = g.decide(FrameLandmarks::LowConfidence(0.1)) else {
            panic!()
        };
        assert!(b2.width() > b.width());
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(1.0, 50.0))),
            Decision::Replace(_)
        ));
    }

    #[test]
    fn without_any_good_frame_the_whole_frame_is_obscured() {
        let mut g = Gate::new(GateConfig::default(), None);
        assert_eq!(
            g.decide(FrameLandmarks::Missing),
            Decision::Obscure(None, Rejection::Missing)
        );
    }

    #[test]
    fn a_single_frame_jump_is_rejected_but_a_persistent_one_accepted() {
        let mut g = Gate::new(GateConfig::default(), None);
        g.decide(FrameLandmarks::Good(face(0.0, 50.0)));
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(80.0, 50.0))),
            Decision::Hold(_, Rejection::Jump)
        ));
        // Back to where it was: accepted (close to the last good face).
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(1.0, 50.0))),
            Decision::Replace(_)
        ));
        // A cut: the face moves and stays there. The first frame is held, the second accepted.
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(200.0, 50.0))),
            Decision::Hold(_, Rejection::Jump)
        ));
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(201.0, 50.0))),
            Decision::Replace(_)
        ));
        // A sudden change of size is a jump too.
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(201.0, 90.0))),
            Decision::Hold(_, Rejection::Jump)
        ));
    }

    #[test]
    fn collapsed_and_flipped_shapes_are_degenerate() {
        let reference = face(0.0, 50.0);
        let mesh = Mesh {
            triangles: (0..64).map(|i| [i, i + 1, 65]).collect(),
            mouth: vec![false; 64],
        };
        let mut g = Gate::new(GateConfig::default(), Some((&mesh, &reference)));
        assert!(matches!(
            g.decide(FrameLandmarks::Good(reference.clone())),
            Decision::Replace(_)
        ));
        assert!(matches!(
            g.decide(FrameLandmarks::Good(vec![[5.0, 5.0]; 66])),
            Decision::Hold(_, Rejection::Degenerate)
        ));
        // A mirrored face flips every triangle.
        let mirrored: Vec<Point> = reference.iter().map(|p| [200.0 - p[0], p[1]]).collect();
        assert!(matches!(
            g.decide(FrameLandmarks::Good(mirrored)),
            Decision::Hold(_, Rejection::Degenerate)
        ));
    }
}
