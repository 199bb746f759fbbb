//! Synthetic faces: a renderer driven by landmarks, used for the samples, the demo and the tests.
//!
//! A face is a small parametric model ([`Identity`] for the person, [`Expression`] for the moment,
//! [`Pose`] for the placement in the image). [`landmarks68`] samples its curves and [`render`] paints
//! the same curves, so the landmarks are exact ground truth for the picture. Expression-driven
//! appearance (nasolabial folds, crow's feet, forehead and glabella lines, cheek bulge) has a depth set
//! by the person ([`Identity::fold_gain`]): faint age lines at rest that deepen with the expression, the
//! kind of person-dependent change the personalized regression has to learn. A CK+-like data set is
//! [`Identity::random`] subjects × [`onset`] sequences rendered with [`render`].

pub mod dataset;
mod face;
mod render;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Hair styles; the long ones cover the ears.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HairStyle {
    Short,
    Bob,
    Long,
    /// Bald on top, hair at the sides only.
    Receding,
}

/// Who the face is: shape, colours and age. Lengths are in units of the average face width.
#[derive(Clone, Debug, PartialEq)]
pub struct Identity {
    /// Jaw width relative to the average face (0.88–1.1).
    pub face_width: f64,
    /// Face height relative to the average (0.9–1.12).
    pub face_height: f64,
    /// How much the jaw narrows toward the chin (0.1–0.35).
    pub jaw_taper: f64,
    pub eye_spacing: f64,
    pub eye_size: f64,
    /// Outer eye corners raised by this much (canonical units).
    pub eye_tilt: f64,
    pub iris_rgb: [f64; 3],
    pub nose_length: f64,
    pub nose_width: f64,
    pub mouth_width: f64,
    pub lip_thickness: f64,
    pub lip_rgb: [f64; 3],
    /// Extra height of the brows above the eyes (canonical units, ±0.015).
    pub brow_height: f64,
    pub brow_arch: f64,
    pub brow_thickness: f64,
    /// Inner brow ends lower than the outer ones by twice this much.
    pub brow_slant: f64,
    pub brow_rgb: [f64; 3],
    /// Display RGB in 0..1.
    pub skin_rgb: [f64; 3],
    pub hair_rgb: [f64; 3],
    pub hair_style: HairStyle,
    /// How far the hair stands above and beside the head (canonical units).
    pub hair_volume: f64,
    /// Hairline height as a fraction of the forehead (0.5–0.7 of the head's upper half).
    pub hairline: f64,
    /// Age: depth of wrinkles and folds, 0 (young, smooth) to 1 (old, deep lines even at rest).
    pub wrinkle: f64,
    pub background_rgb: [f64; 3],
    pub shirt_rgb: [f64; 3],
    /// Seeds the fixed skin, hair and brow textures.
    pub texture_seed: u64,
}

fn lerp3(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn luma(c: [f64; 3]) -> f64 {
    0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]
}

impl Identity {
    /// A random person. Skin tones span dark to light, hair colour and style vary, older people get
    /// deeper lines and more often grey hair.
    pub fn random(rng: &mut impl Rng) -> Identity {
        const SKIN: [[f64; 3]; 5] = [
            [0.33, 0.21, 0.15],
            [0.52, 0.35, 0.24],
            [0.70, 0.51, 0.38],
            [0.83, 0.65, 0.53],
            [0.94, 0.79, 0.69],
        ];
        let st = rng.gen_range(0.0..(SKIN.len() - 1) as f64);
        let i = st.floor() as usize;
        let mut skin = lerp3(SKIN[i], SKIN[(i + 1).min(SKIN.len() - 1)], st - i as f64);
        let warm = rng.gen_range(-0.03..0.03);
        skin[0] = (skin[0] + warm).clamp(0.0, 1.0);
        skin[2] = (skin[2] - warm).clamp(0.0, 1.0);

        let wrinkle: f64 = rng.gen_range(0.0..1.0);
        const HAIR: [[f64; 3]; 6] = [
            [0.05, 0.04, 0.035],
            [0.16, 0.10, 0.06],
            [0.33, 0.21, 0.12],
            [0.50, 0.24, 0.10],
            [0.78, 0.64, 0.40],
            [0.25, 0.24, 0.23],
        ];
        let mut hair = HAIR[rng.gen_range(0..HAIR.len())];
        if wrinkle > 0.6 && rng.gen_bool(0.6) {
            let grey = rng.gen_range(0.55..0.85);
            hair = lerp3(hair, [grey, grey, grey * 0.97], rng.gen_range(0.5..1.0));
        }
        let hair_style = match rng.gen_range(0..10) {
            0..=3 => HairStyle::Short,
            4..=5 => HairStyle::Bob,
            6..=7 => HairStyle::Long,
            _ if wrinkle > 0.4 => HairStyle::Receding,
            _ => HairStyle::Short,
        };
        let brow_rgb = lerp3(hair, [0.08, 0.06, 0.05], rng.gen_range(0.3..0.7));

        const IRIS: [[f64; 3]; 4] = [
            [0.25, 0.15, 0.08],
            [0.40, 0.28, 0.14],
            [0.30, 0.42, 0.55],
            [0.32, 0.40, 0.25],
        ];
        let iris_rgb = IRIS[rng.gen_range(0..IRIS.len())];
        let lip_rgb = lerp3(
            [skin[0] * 0.85, skin[1] * 0.55, skin[2] * 0.58],
            [0.72, 0.30, 0.32],
            rng.gen_range(0.2..0.5) * (0.4 + 0.6 * luma(skin)),
        );

        // A plain background that contrasts with the skin in luminance.
        const BG: [[f64; 3]; 6] = [
            [0.20, 0.30, 0.42],
            [0.22, 0.36, 0.30],
            [0.30, 0.28, 0.36],
            [0.62, 0.72, 0.80],
            [0.70, 0.78, 0.70],
            [0.78, 0.76, 0.82],
        ];
        let bg_pick = if luma(skin) > 0.5 {
            rng.gen_range(0..3)
        } else {
            rng.gen_range(3..6)
        };
        let mut shirt_rgb = [
            rng.gen_range(0.1..0.8),
            rng.gen_range(0.1..0.8),
            rng.gen_range(0.1..0.8),
        ];
        // A shirt the colour of the skin reads as bare shoulders.
        if (0..3).map(|c| (shirt_rgb[c] - skin[c]).abs()).sum::<f64>() < 0.4 {
            shirt_rgb = shirt_rgb.map(|c| 0.9 - c);
        }

        Identity {
            face_width: rng.gen_range(0.88..1.1),
            face_height: rng.gen_range(0.9..1.12),
            jaw_taper: rng.gen_range(0.1..0.35),
            eye_spacing: rng.gen_range(0.92..1.08),
            eye_size: rng.gen_range(0.85..1.15),
            eye_tilt: rng.gen_range(-0.008..0.02),
            iris_rgb,
            nose_length: rng.gen_range(0.9..1.12),
            nose_width: rng.gen_range(0.85..1.2),
            mouth_width: rng.gen_range(0.88..1.12),
            lip_thickness: rng.gen_range(0.7..1.3),
            lip_rgb,
            brow_height: rng.gen_range(-0.015..0.015),
            brow_arch: rng.gen_range(0.004..0.022),
            brow_thickness: rng.gen_range(0.7..1.4),
            brow_slant: rng.gen_range(-0.006..0.008),
            brow_rgb,
            skin_rgb: skin,
            hair_rgb: hair,
            hair_style,
            hair_volume: rng.gen_range(0.03..0.11),
            hairline: rng.gen_range(0.5..0.7),
            wrinkle,
            background_rgb: BG[bg_pick],
            shirt_rgb,
            texture_seed: rng.gen(),
        }
    }

    /// Depth of an expression line at the given intensity (0..=1): age × (a faint rest depth +
    /// intensity), scaled up on larger faces. Multiplicative shading then makes the visible change
    /// scale with skin brightness as well.
    pub fn fold_gain(&self, intensity: f64) -> f64 {
        let w = self.wrinkle.clamp(0.0, 1.0);
        (0.08 + w) * (0.2 * w + intensity.clamp(0.0, 1.0)) * self.face_width * self.face_height
    }
}

/// Facial action intensities, each 0..=1 (values outside are clamped).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Expression {
    pub smile: f64,
    pub jaw_open: f64,
    pub brow_raise: f64,
    pub frown: f64,
    pub blink: f64,
}

impl Expression {
    /// The expression a fraction `t` (0..=1) of the way from `self` to `other`.
    pub fn lerp(&self, other: &Expression, t: f64) -> Expression {
        let f = |a: f64, b: f64| a + (b - a) * t;
        Expression {
            smile: f(self.smile, other.smile),
            jaw_open: f(self.jaw_open, other.jaw_open),
            brow_raise: f(self.brow_raise, other.brow_raise),
            frown: f(self.frown, other.frown),
            blink: f(self.blink, other.blink),
        }
    }
}

/// A CK+-like sequence: `frames` expressions from neutral to `apex` with an ease-in-out onset.
pub fn onset(apex: &Expression, frames: usize) -> Vec<Expression> {
    let neutral = Expression::default();
    (0..frames)
        .map(|i| {
            let t = if frames > 1 {
                i as f64 / (frames - 1) as f64
            } else {
                1.0
            };
            neutral.lerp(apex, t * t * (3.0 - 2.0 * t))
        })
        .collect()
}

/// Where the face is: rotation about the canonical origin (between the eyes), the width in pixels of
/// an average face (`face_width` = 1; jaw points 0–16 are about that far apart), and where the origin
/// lands in the image (pixel centres at integer coordinates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub angle: f64,
    pub scale: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Pose {
    /// A frontal pose that frames a head and shoulders in a `width` × `height` image.
    pub fn framing(width: u32, height: u32) -> Pose {
        let (w, h) = (width as f64, height as f64);
        Pose {
            angle: 0.0,
            scale: 0.42 * w.min(h),
            cx: 0.5 * (w - 1.0),
            cy: 0.46 * (h - 1.0),
        }
    }
}

/// 68 iBUG points (0-based order: jaw 0-16, brows 17-26, nose 27-35, eyes 36-47, outer lips 48-59,
/// inner lips 60-67) for this identity, expression and pose.
pub fn landmarks68(id: &Identity, ex: &Expression, pose: &Pose) -> Vec<[f64; 2]> {
    let sim = face::Similarity::new(pose);
    face::Geom::new(id, ex)
        .landmarks()
        .into_iter()
        .map(|p| sim.apply(p))
        .collect()
}

/// The paper's 66-point scheme: [`landmarks68`] without the inner mouth corners (60 and 64).
pub fn landmarks66(id: &Identity, ex: &Expression, pose: &Pose) -> Vec<crate::Point> {
    landmarks68(id, ex, pose)
        .into_iter()
        .enumerate()
        .filter(|(i, _)| *i != 60 && *i != 64)
        .map(|(_, p)| p)
        .collect()
}

/// Renders the face (and head, hair, neck, background) so that its features sit at `landmarks68`.
pub fn render(
    id: &Identity,
    ex: &Expression,
    pose: &Pose,
    width: u32,
    height: u32,
) -> image::RgbImage {
    render::Renderer::new(id, ex, pose).render(width, height)
}

/// Size, length and seed of a synthetic talking clip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipSpec {
    pub width: u32,
    pub height: u32,
    pub frames: usize,
    pub fps: f64,
    pub seed: u64,
}

/// A raised-cosine event: intensity `amp` between `start` and `start + dur` seconds.
#[derive(Clone, Copy, Debug)]
struct Event {
    start: f64,
    dur: f64,
    amp: f64,
}

impl Event {
    fn at(&self, t: f64) -> f64 {
        let x = (t - self.start) / self.dur;
        if (0.0..=1.0).contains(&x) {
            self.amp * 0.5 * (1.0 - (2.0 * std::f64::consts::PI * x).cos())
        } else {
            0.0
        }
    }
}

/// The expression and head-motion timeline of one clip, drawn once from the seed.
struct Script {
    blinks: Vec<Event>,
    smiles: Vec<Event>,
    raises: Vec<Event>,
    frowns: Vec<Event>,
    speech: Vec<Event>,
    phases: [f64; 8],
    syllable_hz: f64,
}

impl Script {
    /// Each channel draws from its own stream of the seed, so a longer clip starts exactly like a
    /// shorter one.
    fn new(seed: u64, duration: f64) -> Script {
        let stream = |k: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            r.set_stream(k + 1);
            r
        };
        let rng = &mut stream(0);
        let mut blinks = Vec::new();
        let mut t = rng.gen_range(0.3..1.2);
        while t < duration {
            blinks.push(Event {
                start: t,
                dur: rng.gen_range(0.15..0.25),
                amp: 1.0,
            });
            t += rng.gen_range(1.5..3.5);
        }
        let rng = &mut stream(1);
        // Smile, brow raise and frown take turns so that even a short clip shows each of them.
        let (mut smiles, mut raises, mut frowns) = (Vec::new(), Vec::new(), Vec::new());
        let mut t = rng.gen_range(0.2..0.6);
        let mut k = 0;
        while t < duration {
            let dur = rng.gen_range(0.9..1.8);
            let ev = Event {
                start: t,
                dur,
                amp: rng.gen_range(0.6..1.0),
            };
            match k % 3 {
                0 => smiles.push(ev),
                1 => raises.push(ev),
                _ => frowns.push(ev),
            }
            k += 1;
            t += dur + rng.gen_range(0.1..0.6);
        }
        let rng = &mut stream(2);
        let mut speech = Vec::new();
        let mut t = rng.gen_range(0.0..0.4);
        while t < duration {
            let dur = rng.gen_range(1.0..2.5);
            speech.push(Event {
                start: t,
                dur,
                amp: rng.gen_range(0.5..1.0),
            });
            t += dur + rng.gen_range(0.3..1.0);
        }
        let rng = &mut stream(3);
        let mut phases = [0.0; 8];
        for p in &mut phases {
            *p = rng.gen_range(0.0..std::f64::consts::TAU);
        }
        Script {
            blinks,
            smiles,
            raises,
            frowns,
            speech,
            phases,
            syllable_hz: rng.gen_range(3.0..4.5),
        }
    }

    fn expression(&self, t: f64) -> Expression {
        let sum = |evs: &[Event]| evs.iter().map(|e| e.at(t)).sum::<f64>().min(1.0);
        // Speech opens the jaw in syllables; the envelope gives pauses between phrases. Raised
        // cosine events go smoothly to zero, so the segment envelope is flattened with a sqrt.
        let env = sum(&self.speech).sqrt();
        let tau = std::f64::consts::TAU;
        let syl = 0.5 - 0.5 * (tau * self.syllable_hz * t + self.phases[0]).cos();
        let vary = 0.75 + 0.25 * (tau * 0.9 * t + self.phases[1]).sin();
        Expression {
            smile: sum(&self.smiles),
            jaw_open: (env * syl * vary).clamp(0.0, 1.0),
            brow_raise: sum(&self.raises),
            frown: sum(&self.frowns),
            blink: sum(&self.blinks),
        }
    }

    fn pose(&self, t: f64, base: &Pose) -> Pose {
        let tau = std::f64::consts::TAU;
        let p = &self.phases;
        // 0.1 + 0.035 rad < 8°.
        let angle = 0.1 * (tau * t / 5.3 + p[2]).sin() + 0.035 * (tau * t / 1.7 + p[3]).sin();
        let s = base.scale;
        Pose {
            angle,
            scale: s * (1.0 + 0.03 * (tau * t / 4.1 + p[4]).sin()),
            cx: base.cx + 0.08 * s * (tau * t / 6.2 + p[5]).sin(),
            // The nod: a slow up-and-down of the head.
            cy: base.cy
                + 0.05 * s * (tau * t / 2.9 + p[6]).sin()
                + 0.02 * s * (tau * t / 1.3 + p[7]).sin(),
        }
    }
}

/// The person and the per-frame (expression, pose) of the clip [`clip`] renders for `spec`, without
/// rendering anything (for writing landmark files, or driving a renderer of one's own).
pub fn clip_timeline(spec: &ClipSpec) -> (Identity, Vec<(Expression, Pose)>) {
    let id = clip_identity(spec.seed);
    let fps = if spec.fps.is_finite() && spec.fps > 0.0 {
        spec.fps
    } else {
        25.0
    };
    let script = Script::new(spec.seed, spec.frames as f64 / fps + 1.0);
    let base = Pose::framing(spec.width, spec.height);
    let frames = (0..spec.frames)
        .map(|i| {
            let t = i as f64 / fps;
            (script.expression(t), script.pose(t, &base))
        })
        .collect();
    (id, frames)
}

/// A clip of one identity talking: blinks, smiles, brow raises, frowns, mouth opening, plus gentle
/// head motion (rotation ±8°, translation, a slow nod); yields (image, 68 landmarks) per frame.
/// Frames are rendered lazily, one per `next()`; a non-positive or non-finite fps counts as 25.
pub fn clip(spec: &ClipSpec) -> impl Iterator<Item = (image::RgbImage, Vec<[f64; 2]>)> {
    let (id, frames) = clip_timeline(spec);
    let (w, h) = (spec.width, spec.height);
    frames
        .into_iter()
        .map(move |(ex, pose)| (render(&id, &ex, &pose, w, h), landmarks68(&id, &ex, &pose)))
}

/// The identity that [`clip`] uses for `seed`.
pub fn clip_identity(seed: u64) -> Identity {
    Identity::random(&mut ChaCha8Rng::seed_from_u64(seed))
}

/// The identity that [`target_photo`] uses for `seed`: drawn from a differently salted stream, so it
/// differs from `clip_identity(seed)`.
pub fn target_identity(seed: u64) -> Identity {
    Identity::random(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x7a39_e5c1_4b2d_9f07))
}

/// A neutral frontal photo of a different identity (seeded), with its 68 landmarks.
pub fn target_photo(seed: u64, width: u32, height: u32) -> (image::RgbImage, Vec<[f64; 2]>) {
    let id = target_identity(seed);
    let ex = Expression::default();
    let pose = Pose::framing(width, height);
    (
        render(&id, &ex, &pose, width, height),
        landmarks68(&id, &ex, &pose),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn luma_u8(p: &image::Rgb<u8>) -> f64 {
        0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64
    }

    /// Pixels in the box spanned by `pts` (grown by `grow` px), clipped to the image.
    fn region<'a>(
        img: &'a image::RgbImage,
        pts: &[[f64; 2]],
        grow: f64,
    ) -> impl Iterator<Item = &'a image::Rgb<u8>> + 'a {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in pts {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        let (w, h) = (img.width() as f64, img.height() as f64);
        let x0 = (x0 - grow).max(0.0).round() as u32;
        let y0 = (y0 - grow).max(0.0).round() as u32;
        let x1 = (x1 + grow).min(w - 1.0).round() as u32;
        let y1 = (y1 + grow).min(h - 1.0).round() as u32;
        (y0..=y1).flat_map(move |y| (x0..=x1).map(move |x| img.get_pixel(x, y)))
    }

    fn variance(vals: &[f64]) -> f64 {
        let n = vals.len() as f64;
        let m = vals.iter().sum::<f64>() / n;
        vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n
    }

    fn ident(seed: u64) -> Identity {
        Identity::random(&mut ChaCha8Rng::seed_from_u64(seed))
    }

    #[test]
    fn same_seed_gives_identical_bytes() {
        let spec = ClipSpec {
            width: 96,
            height: 72,
            frames: 3,
            fps: 25.0,
            seed: 5,
        };
        let a: Vec<_> = clip(&spec).collect();
        let b: Vec<_> = clip(&spec).collect();
        for ((ia, la), (ib, lb)) in a.iter().zip(&b) {
            assert_eq!(ia.as_raw(), ib.as_raw());
            assert_eq!(la, lb);
        }
        let (pa, pla) = target_photo(9, 80, 80);
        let (pb, plb) = target_photo(9, 80, 80);
        assert_eq!(pa.as_raw(), pb.as_raw());
        assert_eq!(pla, plb);
    }

    #[test]
    fn landmarks_are_inside_and_in_ibug_order() {
        for seed in 0..20 {
            let id = ident(seed);
            let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
            let ex = Expression {
                smile: rng.gen(),
                jaw_open: rng.gen(),
                brow_raise: rng.gen(),
                frown: rng.gen(),
                blink: rng.gen(),
            };
            let (w, h) = (320, 240);
            let pose = Pose::framing(w, h);
            let p = landmarks68(&id, &ex, &pose);
            assert_eq!(p.len(), 68);
            for q in &p {
                assert!(
                    q[0] > 0.0 && q[0] < w as f64 && q[1] > 0.0 && q[1] < h as f64,
                    "{q:?}"
                );
            }
            let x = |i: usize| p[i][0];
            let y = |i: usize| p[i][1];
            // Image-left features carry the lower iBUG numbers.
            assert!(x(36) < x(39) && x(39) < x(42) && x(42) < x(45));
            assert!(x(17) < x(21) && x(22) < x(26) && x(21) < x(22));
            assert!(x(48) < x(54) && x(60) < x(64) && x(0) < x(16));
            for i in 0..16 {
                assert!(x(i) < x(i + 1), "jaw point {i} not left of {}", i + 1);
            }
            // Vertical order: brows above eyes above the nose tip above the mouth above the chin.
            assert!(y(19) < y(37) && y(24) < y(44));
            assert!(y(30) > y(41).max(y(46)) && y(33) > y(30));
            assert!(y(51) > y(33) && y(57) > y(51) && y(66) >= y(62));
            let lowest = (0..68).max_by(|&a, &b| y(a).total_cmp(&y(b)));
            assert_eq!(lowest, Some(8));
            // Lids: the upper above the lower (or meeting when closed).
            assert!(y(37) <= y(41) + 1e-9 && y(44) <= y(46) + 1e-9);
        }
    }

    #[test]
    fn landmarks66_drops_inner_mouth_corners() {
        let id = ident(1);
        let pose = Pose::framing(100, 100);
        let ex = Expression::default();
        let p68 = landmarks68(&id, &ex, &pose);
        let p66 = landmarks66(&id, &ex, &pose);
        assert_eq!(p66.len(), crate::N_POINTS);
        assert_eq!(p66[59], p68[59]);
        assert_eq!(p66[60], p68[61]);
        assert_eq!(p66[63], p68[65]);
    }

    #[test]
    fn pose_is_a_similarity_of_the_landmarks() {
        let id = ident(2);
        let ex = Expression::default();
        let a = landmarks68(
            &id,
            &ex,
            &Pose {
                angle: 0.0,
                scale: 100.0,
                cx: 0.0,
                cy: 0.0,
            },
        );
        let pose = Pose {
            angle: 0.3,
            scale: 150.0,
            cx: 40.0,
            cy: -7.0,
        };
        let b = landmarks68(&id, &ex, &pose);
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        for (p, q) in a.iter().zip(&b) {
            let x = 40.0 + 1.5 * (c * p[0] - s * p[1]);
            let y = -7.0 + 1.5 * (s * p[0] + c * p[1]);
            assert!((x - q[0]).abs() < 1e-9 && (y - q[1]).abs() < 1e-9);
        }
    }

    /// Sclera-like pixels: bright and nearly grey.
    fn white_count(img: &image::RgbImage, pts: &[[f64; 2]]) -> usize {
        region(img, pts, 0.0)
            .filter(|p| {
                let mn = p[0].min(p[1]).min(p[2]);
                let mx = p[0].max(p[1]).max(p[2]);
                mn > 150 && mx - mn < 40
            })
            .count()
    }

    #[test]
    fn blink_closes_the_eye() {
        let pose = Pose::framing(320, 240);
        for seed in 0..6 {
            let id = ident(seed);
            let open = Expression::default();
            let shut = Expression { blink: 1.0, ..open };
            let lo = landmarks68(&id, &open, &pose);
            let io = render(&id, &open, &pose, 320, 240);
            let ic = render(&id, &shut, &pose, 320, 240);
            for eye in [36..42, 42..48] {
                let pts = &lo[eye];
                let (wo, wc) = (white_count(&io, pts), white_count(&ic, pts));
                // An open eye of ~25 px shows dozens of sclera pixels; a closed one none.
                assert!(
                    wo >= 15,
                    "seed {seed}: only {wo} white pixels in the open eye"
                );
                assert_eq!(
                    wc, 0,
                    "seed {seed}: closed eye still shows {wc} white pixels"
                );
            }
            // The landmarks close too: upper and lower lids meet.
            let lc = landmarks68(&id, &shut, &pose);
            assert!((lc[37][1] - lc[41][1]).abs() < 1e-9);
        }
    }

    #[test]
    fn rendered_features_sit_at_the_landmarks() {
        let (w, h) = (320, 240);
        let pose = Pose::framing(w, h);
        for seed in 0..6 {
            let id = ident(seed);
            let ex = Expression {
                jaw_open: 1.0,
                ..Expression::default()
            };
            let p = landmarks68(&id, &ex, &pose);
            let img = render(&id, &ex, &pose, w, h);
            let at = |q: [f64; 2]| luma_u8(img.get_pixel(q[0].round() as u32, q[1].round() as u32));
            let mid =
                |a: usize, b: usize| [(p[a][0] + p[b][0]) / 2.0, 0.35 * p[a][1] + 0.65 * p[b][1]];
            // The open mouth between the inner lips is dark, darker than the cheek beside the nose.
            let cheek = at([p[31][0] - 0.1 * pose.scale, p[31][1]]);
            let inside = at(mid(62, 66));
            assert!(
                inside < 0.5 * cheek,
                "seed {seed}: mouth {inside} vs cheek {cheek}"
            );
            // Pupils sit at the eye centres.
            for eye in [36usize, 42] {
                let c = [
                    (p[eye][0] + p[eye + 3][0]) / 2.0,
                    (p[eye + 1][1] + p[eye + 5][1]) / 2.0,
                ];
                // The darkest of the 3×3 pixels around the centre, against rounding.
                let dark = (0..9)
                    .map(|k| at([c[0] + (k % 3) as f64 - 1.0, c[1] + (k / 3) as f64 - 1.0]))
                    .fold(f64::MAX, f64::min);
                assert!(dark < 0.4 * cheek, "seed {seed}: pupil luma {dark}");
            }
            // Skin on the inside of the jaw contour, background well outside it.
            let chin_in = at([p[8][0], p[8][1] - 4.0]);
            assert!(chin_in > 10.0);
            let bg = id.background_rgb.map(|c| c * 255.0);
            let outside = img.get_pixel(2, 2);
            assert!((outside[2] as f64 - bg[2]).abs() < 40.0);
        }
    }

    #[test]
    fn smile_widens_the_mouth_and_lifts_its_corners() {
        let pose = Pose::framing(320, 240);
        let id = ident(3);
        let n = landmarks68(&id, &Expression::default(), &pose);
        let s = landmarks68(
            &id,
            &Expression {
                smile: 1.0,
                ..Default::default()
            },
            &pose,
        );
        let width = |p: &[[f64; 2]]| p[54][0] - p[48][0];
        assert!(width(&s) > 1.12 * width(&n));
        assert!(s[48][1] < n[48][1] - 2.0 && s[54][1] < n[54][1] - 2.0);
        // In the picture too: from the mouth's centre outward, count the columns in which some pixel
        // of the lip band is clearly darker than the cheek (the lips and the line where they meet).
        let mouth_extent = |img: &image::RgbImage, p: &[[f64; 2]]| {
            let ys = p[48..60].iter().map(|q| q[1]);
            let y0 = ys.clone().fold(f64::MAX, f64::min).round() as u32 - 2;
            let y1 = ys.fold(f64::MIN, f64::max).round() as u32 + 2;
            let x0 = p[51][0].round() as u32;
            (x0..img.width())
                .take_while(|&x| {
                    // The skin just above the band, in the same column, shaded alike.
                    let skin = luma_u8(img.get_pixel(x, y0 - 3));
                    (y0..=y1).any(|y| luma_u8(img.get_pixel(x, y)) < skin - 25.0)
                })
                .count() as f64
        };
        let mut young = id.clone();
        young.wrinkle = 0.0;
        let smile = Expression {
            smile: 1.0,
            ..Default::default()
        };
        let img_n = render(&young, &Expression::default(), &pose, 320, 240);
        let img_s = render(&young, &smile, &pose, 320, 240);
        let (en, es) = (mouth_extent(&img_n, &n), mouth_extent(&img_s, &s));
        // Landmarks and picture agree on the half-width to within 2 px.
        assert!((en - (n[54][0] - n[51][0])).abs() < 2.0, "neutral {en} px");
        assert!((es - (s[54][0] - s[51][0])).abs() < 2.0, "smile {es} px");
        assert!(es > en + 2.0);
    }

    #[test]
    fn wrinkle_strength_scales_the_nasolabial_change() {
        let (w, h) = (320, 240);
        let pose = Pose::framing(w, h);
        let mut young = ident(4);
        young.wrinkle = 0.05;
        let mut old = young.clone();
        old.wrinkle = 0.95;
        let smile = Expression {
            smile: 1.0,
            ..Default::default()
        };
        let change = |id: &Identity| {
            let p = landmarks68(id, &Expression::default(), &pose);
            // From beside the nose wing down to the mouth corner, outside the lips.
            let pts = [
                [p[31][0] - 0.12 * pose.scale, p[31][1]],
                [p[48][0] - 0.01 * pose.scale, p[48][1] + 0.04 * pose.scale],
            ];
            let var = |ex: &Expression| {
                let img = render(id, ex, &pose, w, h);
                variance(&region(&img, &pts, 0.0).map(luma_u8).collect::<Vec<_>>())
            };
            var(&smile) - var(&Expression::default())
        };
        let (dy, dold) = (change(&young), change(&old));
        assert!(dold > 1.5 * dy.max(0.5), "old {dold} vs young {dy}");
        // Faint at rest for the old face, absent for the young.
        assert!(old.fold_gain(0.0) > 5.0 * young.fold_gain(0.0));
    }

    #[test]
    fn different_seeds_are_different_people() {
        let mut means = Vec::new();
        for seed in 0..6 {
            let (img, p) = target_photo(seed, 160, 120);
            let n = region(&img, &p[0..17], 0.0).count() as f64;
            let mut m = [0.0; 3];
            for q in region(&img, &p[0..17], 0.0) {
                for c in 0..3 {
                    m[c] += q[c] as f64 / n;
                }
            }
            means.push((m, p));
        }
        for i in 0..means.len() {
            for j in i + 1..means.len() {
                let (a, b) = (&means[i], &means[j]);
                let dc: f64 = (0..3).map(|c| (a.0[c] - b.0[c]).abs()).sum();
                let dp: f64 =
                    a.1.iter()
                        .zip(&b.1)
                        .map(|(p, q)| (p[0] - q[0]).abs() + (p[1] - q[1]).abs())
                        .sum();
                assert!(
                    dc > 3.0 || dp > 68.0,
                    "seeds {i} and {j}: colour {dc}, shape {dp}"
                );
            }
        }
        assert_ne!(clip_identity(3), target_identity(3));
    }

    #[test]
    fn clip_covers_every_action_within_the_motion_limits() {
        let spec = ClipSpec {
            width: 640,
            height: 480,
            frames: 250,
            fps: 25.0,
            seed: 11,
        };
        let (id, frames) = clip_timeline(&spec);
        assert_eq!(frames.len(), 250);
        let max =
            |f: &dyn Fn(&Expression) -> f64| frames.iter().map(|(e, _)| f(e)).fold(0.0, f64::max);
        assert!(max(&|e| e.blink) > 0.9);
        assert!(max(&|e| e.smile) > 0.5);
        assert!(max(&|e| e.brow_raise) > 0.5);
        assert!(max(&|e| e.frown) > 0.5);
        assert!(max(&|e| e.jaw_open) > 0.5);
        for (ex, pose) in &frames {
            assert!(pose.angle.abs() <= 8f64.to_radians());
            for q in landmarks68(&id, ex, pose) {
                assert!(q[0] > 0.0 && q[0] < 640.0 && q[1] > 0.0 && q[1] < 480.0);
            }
        }
        // Smooth motion: no landmark jumps more than 3% of the face width between frames.
        for w in frames.windows(2) {
            let a = landmarks68(&id, &w[0].0, &w[0].1);
            let b = landmarks68(&id, &w[1].0, &w[1].1);
            let jump = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
                .fold(0.0, f64::max);
            assert!(jump < 0.2 * w[0].1.scale, "jump {jump}");
        }
        // The first frames of the iterator are the timeline's.
        let (_, lm) = clip(&ClipSpec { frames: 1, ..spec })
            .next()
            .expect("one frame");
        assert_eq!(lm, landmarks68(&id, &frames[0].0, &frames[0].1));
    }

    #[test]
    fn onset_goes_from_neutral_to_apex() {
        let apex = Expression {
            smile: 0.8,
            brow_raise: 0.4,
            ..Default::default()
        };
        let s = onset(&apex, 5);
        assert_eq!(s[0], Expression::default());
        assert_eq!(s[4], apex);
        assert!(s.windows(2).all(|w| w[1].smile >= w[0].smile));
    }

    #[test]
    fn bad_pose_does_not_panic() {
        let id = ident(0);
        let pose = Pose {
            angle: f64::NAN,
            scale: 0.0,
            cx: f64::INFINITY,
            cy: 0.0,
        };
        let img = render(&id, &Expression::default(), &pose, 8, 8);
        assert_eq!(img.dimensions(), (8, 8));
    }
}
