//! The neutral face of a talking person, estimated per region from many frames (see
//! docs/ARCHITECTURE.md, 'The source's neutral face').
//!
//! Every frame's expression is transferred relative to the source's neutral, so the neutral decides
//! what "no action" is. The median shape of a talking face is a half-open mouth, and a transfer
//! relative to it keeps the target's mouth shut while the source's is half open. So each region is
//! taken from the frames in which that region is at rest, each measured along the face's own axes
//! (after every shape is aligned to the median on [`STABLE_POINTS`]):
//!
//! | region | points | frames taken (percentiles of the region's action) |
//! |---|---|---|
//! | mouth and jaw | 48–65, 0–16 | every frame, each coordinate regressed on the inner-lip gap and taken at the gap of closed, relaxed lips (the median of the frames at or below its 15th percentile) |
//! | eyes | 36–47 | lid opening between its 20th and 90th: no blink, no stare |
//! | brows | 17–26 | brow height between its 10th and 50th: at rest, not raised for emphasis |
//! | the rest | | every frame |
//!
//! Within the eyes and the brows the estimate is the per-coordinate median of those frames (at least
//! [`MIN_FRAMES`] of them, or all frames when fewer). Brows go up when a speaker stresses a word and
//! rest lower; lids close in blinks; lips meet between syllables: each rule picks the rest state.
//! The mouth and the jaw are not the median of their few closed frames: a head turns and nods while
//! it talks, which moves the jaw against the eyes and nose in a way no similarity removes, and the
//! few closed frames keep the turn they happened to have (on a real talking head, the jaw's ends 20
//! px off the clip's median, which the transfer then drew as a jaw swept out to the ear). A line
//! through every frame, taken at the closed mouth's gap, averages the turns out ([`at_action`]). The
//! jaw goes with the mouth, so that its outline comes from one rule. Should the
//! regions still fold a triangle of the reference mesh against the median shape, the median shape
//! is returned instead (a neutral that folds would make the transfer blow up).

use crate::Point;

use super::pose::{estimate_neutral, median, Similarity, STABLE_POINTS};

/// A region takes the median of at least this many frames (all of them when fewer).
pub const MIN_FRAMES: usize = 3;

/// The inner-lip pairs (upper, lower) of the 66-point scheme.
pub const INNER_LIPS: [(usize, usize); 3] = [(60, 65), (61, 64), (62, 63)];
/// The eyelid pairs (upper, lower).
pub const LIDS: [(usize, usize); 4] = [(37, 41), (38, 40), (43, 47), (44, 46)];
/// The brow points.
pub const BROWS: std::ops::RangeInclusive<usize> = 17..=26;

/// A region: its points and the percentile band of its action whose frames it is taken from.
struct Region {
    points: &'static [std::ops::RangeInclusive<usize>],
    action: fn(&[Point], &Axes) -> f64,
    band: (f64, f64),
    /// The region's points are regressed on the action over every frame and taken at the band's
    /// action, rather than the median of the band's frames (see [`at_action`]).
    regress: bool,
}

const REGIONS: [Region; 3] = [
    Region {
        points: &[48..=65, 0..=16],
        action: mouth_open,
        band: (0.0, 0.15),
        regress: true,
    },
    Region {
        points: &[36..=47],
        action: eye_open,
        band: (0.20, 0.90),
        regress: false,
    },
    Region {
        points: &[BROWS],
        action: brow_height,
        band: (0.10, 0.50),
        regress: false,
    },
];

/// The face's axes in the aligned frame: `down` is perpendicular to the line through the eye centres.
struct Axes {
    down: Point,
}

fn eye_centres(s: &[Point]) -> (Point, Point) {
    let mean = |r: std::ops::RangeInclusive<usize>| {
        let n = r.clone().count() as f64;
        let (x, y) = r.fold((0.0, 0.0), |(x, y), i| (x + s[i][0], y + s[i][1]));
        [x / n, y / n]
    };
    (mean(36..=41), mean(42..=47))
}

impl Axes {
    fn of(reference: &[Point]) -> Option<Axes> {
        let (l, r) = eye_centres(reference);
        let (dx, dy) = (r[0] - l[0], r[1] - l[1]);
        let len = dx.hypot(dy);
        (len > 0.0 && len.is_finite()).then(|| Axes {
            down: [-dy / len, dx / len],
        })
    }

    fn along(&self, from: Point, to: Point) -> f64 {
        (to[0] - from[0]) * self.down[0] + (to[1] - from[1]) * self.down[1]
    }
}

/// The downward axis of a face (unit, perpendicular to the line through its eye centres).
pub fn down_axis(shape: &[Point]) -> Option<Point> {
    if shape.len() < crate::N_POINTS {
        return None;
    }
    Axes::of(shape).map(|a| a.down)
}

fn mouth_open(s: &[Point], a: &Axes) -> f64 {
    INNER_LIPS
        .iter()
        .map(|&(u, l)| a.along(s[u], s[l]))
        .sum::<f64>()
        / 3.0
}

fn eye_open(s: &[Point], a: &Axes) -> f64 {
    LIDS.iter().map(|&(u, l)| a.along(s[u], s[l])).sum::<f64>() / 4.0
}

fn brow_height(s: &[Point], a: &Axes) -> f64 {
    let (l, r) = eye_centres(s);
    let n = BROWS.count() as f64;
    BROWS
        .map(|i| a.along(s[i], if i <= 21 { l } else { r }))
        .sum::<f64>()
        / n
}

/// The neutral of a talking face from its shapes (any poses; 66 points each): see the module docs.
/// `None` when no shape is usable. The result is in the pose of the median shape
/// ([`estimate_neutral`]), which is in the first shape's frame.
pub fn estimate_talking_neutral(shapes: &[&[Point]]) -> Option<Vec<Point>> {
    let median_shape = estimate_neutral(shapes)?;
    if median_shape.len() < crate::N_POINTS {
        return Some(median_shape);
    }
    let axes = Axes::of(&median_shape)?;
    let aligned: Vec<Vec<Point>> = shapes
        .iter()
        .filter(|s| s.len() == median_shape.len())
        .filter(|s| s.iter().all(|p| p[0].is_finite() && p[1].is_finite()))
        .filter_map(|s| {
            Similarity::fit(s, &median_shape, Some(STABLE_POINTS)).map(|sim| sim.apply_all(s))
        })
        .collect();
    if aligned.is_empty() {
        return Some(median_shape);
    }
    let mut out = median_shape.clone();
    let mut column = Vec::with_capacity(aligned.len());
    let mut ys = Vec::with_capacity(aligned.len());
    for region in &REGIONS {
        let actions: Vec<f64> = aligned.iter().map(|s| (region.action)(s, &axes)).collect();
        let chosen = in_band(&actions, region.band);
        column.clear();
        column.extend(chosen.iter().map(|&f| actions[f]));
        let rest = median(&mut column);
        for i in region.points.iter().flat_map(|r| r.clone()) {
            if region.regress {
                for k in 0..2 {
                    ys.clear();
                    ys.extend(aligned.iter().map(|s| s[i][k]));
                    out[i][k] = at_action(&actions, &ys, rest, &mut column);
                }
                continue;
            }
            for k in 0..2 {
                column.clear();
                column.extend(chosen.iter().map(|&f| aligned[f][i][k]));
                out[i][k] = median(&mut column);
            }
        }
    }
    if folds(&out, &median_shape) {
        tracing::debug!("talking neutral: its regions fold the mesh; the median shape is used");
        return Some(median_shape);
    }
    Some(out)
}

/// A coordinate `ys` (one a frame) where the action `xs` is `at`: a least-squares line through
/// every frame, its intercept the median of the residuals. Pose changes that a similarity does not
/// remove (a turn or a nod moves the jaw against the eyes) are noise uncorrelated with the action
/// here, where the median of the few frames in a band would keep their pose: on a talking head the
/// jaw of the closed-mouth frames was 20 px off the clip's median, and the transfer drew the
/// difference as a jaw swept out to the ear.
fn at_action(xs: &[f64], ys: &[f64], at: f64, scratch: &mut Vec<f64>) -> f64 {
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (x, y) in xs.iter().zip(ys) {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
    }
    let slope = if sxx > 1e-12 { sxy / sxx } else { 0.0 };
    scratch.clear();
    scratch.extend(xs.iter().zip(ys).map(|(x, y)| y - slope * x));
    median(scratch) + slope * at
}

/// Whether a triangle of the reference mesh has opposite orientations in `a` and `b` (or none in
/// one of them).
fn folds(a: &[Point], b: &[Point]) -> bool {
    static MESH: std::sync::OnceLock<Option<super::Mesh>> = std::sync::OnceLock::new();
    let Some(mesh) = MESH
        .get_or_init(|| super::Mesh::from_shape(&super::reference::neutral_66()).ok())
        .as_ref()
    else {
        return false;
    };
    mesh.triangles.iter().zip(&mesh.mouth).any(|(t, &mouth)| {
        let area = |s: &[Point]| super::mesh::signed_area2(s[t[0]], s[t[1]], s[t[2]]);
        // The mouth's triangles have (nearly) no area when it is closed: their sign means nothing.
        !mouth && area(a) * area(b) <= 0.0
    })
}

/// The frames whose action lies within the percentile band `(lo, hi)`; widened to the
/// [`MIN_FRAMES`] nearest the band's middle when fewer fall in it.
fn in_band(actions: &[f64], (lo, hi): (f64, f64)) -> Vec<usize> {
    let mut order: Vec<usize> = (0..actions.len()).collect();
    order.sort_by(|&a, &b| actions[a].total_cmp(&actions[b]));
    let n = order.len();
    let from = ((lo * n as f64).floor() as usize).min(n - 1);
    let to = ((hi * n as f64).ceil() as usize).clamp(from + 1, n);
    if to - from >= MIN_FRAMES.min(n) {
        return order[from..to].to_vec();
    }
    let want = MIN_FRAMES.min(n);
    let mid = (from + to) / 2;
    let start = mid.saturating_sub(want / 2).min(n - want);
    order[start..start + want].to_vec()
}

/// The action measures of a shape in inter-ocular units along its own axes (for tests and reports):
/// (inner-lip gap, lid opening, brow height).
pub fn actions(shape: &[Point]) -> Option<(f64, f64, f64)> {
    if shape.len() < crate::N_POINTS {
        return None;
    }
    let axes = Axes::of(shape)?;
    let (l, r) = eye_centres(shape);
    let iod = (r[0] - l[0]).hypot(r[1] - l[1]);
    Some((
        mouth_open(shape, &axes) / iod,
        eye_open(shape, &axes) / iod,
        brow_height(shape, &axes) / iod,
    ))
}

#[cfg(test)]
mod tests;
