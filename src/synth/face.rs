//! The parametric face: one set of curves, in a canonical frame, from which both the 68 landmarks and
//! the rendered pixels are taken. Landmarks are samples of the very curves the renderer evaluates, so
//! they are exact ground truth for the picture, whatever the identity, expression or pose.
//!
//! The canonical frame has x to the subject's left (image right), y down, the origin between the eye
//! centres, and one unit = the jaw width (points 0–16) of an average face (`face_width` = 1).

use super::{Expression, Identity, Pose};

/// Side index 0 is the image-left feature (the subject's right), 1 the image-right one.
pub(crate) const SIDES: [f64; 2] = [-1.0, 1.0];

/// Angle (ellipse parameter) of jaw point 0; slightly above the eye line, as in iBUG annotations.
const JAW_PHI0: f64 = -0.06;

/// Fraction of the outer mouth half-width where the inner lip contour ends (points 60 and 64).
pub(crate) const INNER_CORNER: f64 = 0.86;

/// Mouth parameters t (in −1..1 of the outer half-width) of points 49–53, left to right.
const UPPER_T: [f64; 5] = [-0.64, -0.3, 0.0, 0.3, 0.64];

#[derive(Clone, Debug)]
pub(crate) struct Eye {
    pub cx: f64,
    pub cy: f64,
    /// Half the corner-to-corner width.
    pub hw: f64,
    /// Upper and lower lid heights of the fully open eye.
    pub up: f64,
    pub lo: f64,
    /// 1 = open, 0 = closed.
    pub open: f64,
    /// Outer corner raised by `tilt` (canonical units) relative to the inner one.
    pub tilt: f64,
    pub side: f64,
}

impl Eye {
    /// Height of the lid line at the corner-to-corner parameter t (image x order, −1..1).
    fn base(&self, t: f64) -> f64 {
        // o = +1 at the outer corner whatever the side.
        let o = -self.side * t;
        self.cy - 0.5 * self.tilt * o
    }

    /// Almond profile: zero at the corners, fuller than a parabola, the upper lid peaking inward.
    pub fn profile(&self, t: f64) -> f64 {
        let q = (1.0 - t * t).max(0.0);
        q * (1.0 + 0.5 * t * t) * (1.0 + 0.12 * self.side * t)
    }

    /// y of the upper lid margin at t, for the current openness.
    pub fn upper(&self, t: f64) -> f64 {
        let f = self.profile(t);
        let closed = self.base(t) + 0.5 * self.lo * f;
        closed - (self.up + 0.5 * self.lo) * f * self.open
    }

    /// y of the lower lid margin at t.
    pub fn lower(&self, t: f64) -> f64 {
        let f = self.profile(t);
        let closed = self.base(t) + 0.5 * self.lo * f;
        closed + 0.5 * self.lo * f * self.open
    }

    /// y of the upper lid margin of the fully open eye (the crease follows it, not the blink).
    pub fn upper_open(&self, t: f64) -> f64 {
        self.base(t) - self.up * self.profile(t)
    }

    pub fn corner(&self, t: f64) -> [f64; 2] {
        [self.cx + t * self.hw, self.base(t)]
    }
}

#[derive(Clone, Debug)]
pub(crate) struct Brow {
    pub x_out: f64,
    pub x_in: f64,
    pub y_out: f64,
    pub y_in: f64,
    pub arch: f64,
    pub th_out: f64,
    pub th_in: f64,
}

impl Brow {
    /// Centre line at q (0 = outer end, 1 = inner end): a chord plus an arch peaking at q = 0.4.
    pub fn centre(&self, q: f64) -> [f64; 2] {
        let x = self.x_out + (self.x_in - self.x_out) * q;
        let h = if q < 0.4 { q / 0.4 } else { (1.0 - q) / 0.6 };
        let bump = 1.0 - (1.0 - h.clamp(0.0, 1.0)).powi(2);
        let y = self.y_out + (self.y_in - self.y_out) * q - self.arch * bump;
        [x, y]
    }

    pub fn half_thickness(&self, q: f64) -> f64 {
        self.th_out + (self.th_in - self.th_out) * q.clamp(0.0, 1.0)
    }
}

#[derive(Clone, Debug)]
pub(crate) struct Nose {
    pub top_y: f64,
    pub tip_y: f64,
    pub base_y: f64,
    pub wing_y: f64,
    pub hw: f64,
}

#[derive(Clone, Debug)]
pub(crate) struct Mouth {
    pub cy: f64,
    pub hw: f64,
    /// Corner lift (positive = corners up, a smile).
    pub lift: f64,
    pub upper_h: f64,
    pub lower_h: f64,
    pub open_u: f64,
    pub open_l: f64,
}

impl Mouth {
    /// The line where closed lips meet, bent up at the corners by a smile.
    pub fn line(&self, t: f64) -> f64 {
        self.cy - self.lift * t * t
    }

    fn gap(t: f64) -> f64 {
        let z = t / INNER_CORNER;
        (1.0 - z * z).max(0.0)
    }

    pub fn upper_outer(&self, t: f64) -> f64 {
        let q = (1.0 - t * t).max(0.0);
        // Cupid's bow: a dip at the philtrum between two peaks.
        let bow = q * (1.0 + 0.5 * t * t) * (1.0 - 0.22 * (-(t / 0.14).powi(2)).exp());
        self.line(t) - self.open_u * Self::gap(t) - self.upper_h * bow
    }

    pub fn upper_inner(&self, t: f64) -> f64 {
        self.line(t) - self.open_u * Self::gap(t)
    }

    pub fn lower_inner(&self, t: f64) -> f64 {
        self.line(t) + self.open_l * Self::gap(t)
    }

    pub fn lower_outer(&self, t: f64) -> f64 {
        let q = (1.0 - t * t).max(0.0);
        self.line(t) + self.open_l * Self::gap(t) + self.lower_h * q * (1.0 + 0.3 * t * t)
    }
}

/// Everything about one face at one expression, in the canonical frame.
#[derive(Clone, Debug)]
pub(crate) struct Geom {
    pub a0: f64,
    pub b_top: f64,
    pub b_bot: f64,
    pub taper: f64,
    pub eyes: [Eye; 2],
    pub brows: [Brow; 2],
    pub nose: Nose,
    pub mouth: Mouth,
}

fn clamp01(x: f64) -> f64 {
    if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

impl Geom {
    pub fn new(id: &Identity, ex: &Expression) -> Geom {
        let smile = clamp01(ex.smile);
        let jaw = clamp01(ex.jaw_open);
        let raise = clamp01(ex.brow_raise);
        let frown = clamp01(ex.frown);
        let blink = clamp01(ex.blink);
        let fw = id.face_width;
        let fh = id.face_height;

        let a0 = 0.5 * fw;
        let b_top = 0.80 * fh;
        let b_bot = 0.66 * fh + 0.09 * jaw;

        let ecx = 0.235 * id.eye_spacing * fw;
        let ehw = 0.1 * id.eye_size;
        // A smile pushes the cheeks up and narrows the eyes; a brow raise opens them a little.
        let open = ((1.0 - blink) * (1.0 - 0.28 * smile)).clamp(0.0, 1.0);
        let eyes = SIDES.map(|s| Eye {
            cx: s * ecx,
            cy: 0.0,
            hw: ehw,
            up: 0.042 * id.eye_size * (1.0 + 0.18 * raise),
            lo: 0.028 * id.eye_size,
            open,
            tilt: id.eye_tilt,
            side: s,
        });

        let brow_base = -0.105 - id.brow_height;
        let brows = SIDES.map(|s| Brow {
            x_out: s * (ecx + 1.25 * ehw),
            x_in: s * (ecx - 1.08 * ehw - 0.015 * frown),
            y_out: brow_base - id.brow_slant - 0.035 * raise + 0.006 * frown,
            y_in: brow_base + id.brow_slant - 0.055 * raise + 0.03 * frown,
            arch: id.brow_arch * (1.0 + 0.35 * raise - 0.3 * frown),
            th_out: 0.009 * id.brow_thickness,
            th_in: 0.017 * id.brow_thickness,
        });

        let tip_y = 0.23 * id.nose_length * fh;
        let base_y = tip_y + 0.04;
        let nose = Nose {
            top_y: -0.035,
            tip_y,
            base_y,
            wing_y: base_y - 0.016,
            hw: 0.085 * id.nose_width * (1.0 + 0.08 * smile),
        };

        let mouth = Mouth {
            cy: base_y + 0.115 * fh,
            hw: 0.17 * id.mouth_width * fw.sqrt() * (1.0 + 0.2 * smile - 0.05 * frown),
            lift: 0.032 * smile - 0.01 * frown,
            upper_h: 0.03 * id.lip_thickness * (1.0 - 0.3 * smile),
            lower_h: 0.04 * id.lip_thickness * (1.0 - 0.25 * smile),
            open_u: 0.012 * jaw + 0.008 * smile * jaw,
            open_l: 0.085 * jaw,
        };

        Geom {
            a0,
            b_top,
            b_bot,
            taper: id.jaw_taper,
            eyes,
            brows,
            nose,
            mouth,
        }
    }

    /// Half-width of the head at height y (the jaw narrows toward the chin).
    pub fn half_width(&self, y: f64) -> f64 {
        if y > 0.0 {
            let r = y / self.b_bot;
            self.a0 * (1.0 - self.taper * r * r)
        } else {
            self.a0
        }
    }

    /// Signed distance (approximate, canonical units) to the head contour; negative inside.
    pub fn head_sdf(&self, x: f64, y: f64) -> f64 {
        let a = self.half_width(y);
        let b = if y > 0.0 { self.b_bot } else { self.b_top };
        let ux = x / a;
        let uy = y / b;
        let g = (ux * ux + uy * uy).sqrt();
        if g < 1e-9 {
            return -a.min(b);
        }
        // d a / d y, for the gradient of the tapered ellipse.
        let da = if y > 0.0 {
            -self.a0 * self.taper * 2.0 * y / (self.b_bot * self.b_bot)
        } else {
            0.0
        };
        let gx = ux / a / g;
        let gy = (uy / b - ux * x * da / (a * a)) / g;
        (g - 1.0) / (gx * gx + gy * gy).sqrt().max(1e-9)
    }

    /// The 68 iBUG points in the canonical frame.
    pub fn landmarks(&self) -> Vec<[f64; 2]> {
        let mut p = Vec::with_capacity(68);
        // Jaw 0–16: image left to image right round the chin.
        for i in 0..17 {
            let phi = JAW_PHI0 + (std::f64::consts::PI - 2.0 * JAW_PHI0) * i as f64 / 16.0;
            let s = phi.sin();
            let y = if s > 0.0 {
                self.b_bot * s
            } else {
                self.b_top * s
            };
            let x = -self.half_width(y) * phi.cos();
            p.push([x, y]);
        }
        // Brows 17–21 (image-left, outer to inner) and 22–26 (image-right, inner to outer).
        for q in [0.0, 0.25, 0.5, 0.75, 1.0] {
            p.push(self.brows[0].centre(q));
        }
        for q in [1.0, 0.75, 0.5, 0.25, 0.0] {
            p.push(self.brows[1].centre(q));
        }
        // Nose bridge 27–30, then the base 31–35.
        let n = &self.nose;
        for k in 0..4 {
            p.push([0.0, n.top_y + (n.tip_y - n.top_y) * k as f64 / 3.0]);
        }
        let base = n.base_y - 0.005;
        p.push([-n.hw, n.wing_y]);
        p.push([-0.5 * n.hw, base]);
        p.push([0.0, n.base_y]);
        p.push([0.5 * n.hw, base]);
        p.push([n.hw, n.wing_y]);
        // Eyes 36–41 and 42–47: corner, two upper, corner, two lower (clockwise in the image).
        for e in &self.eyes {
            let first = e.corner(-1.0);
            p.push(first);
            for t in [-1.0 / 3.0, 1.0 / 3.0] {
                p.push([e.cx + t * e.hw, e.upper(t)]);
            }
            p.push(e.corner(1.0));
            for t in [1.0 / 3.0, -1.0 / 3.0] {
                p.push([e.cx + t * e.hw, e.lower(t)]);
            }
        }
        // Outer lips 48–59.
        let m = &self.mouth;
        p.push([-m.hw, m.line(-1.0)]);
        for t in UPPER_T {
            p.push([t * m.hw, m.upper_outer(t)]);
        }
        p.push([m.hw, m.line(1.0)]);
        for t in UPPER_T.iter().rev() {
            p.push([t * m.hw, m.lower_outer(*t)]);
        }
        // Inner lips 60–67.
        let ti = INNER_CORNER;
        p.push([-ti * m.hw, m.line(-ti)]);
        for t in [-0.5 * ti, 0.0, 0.5 * ti] {
            p.push([t * m.hw, m.upper_inner(t)]);
        }
        p.push([ti * m.hw, m.line(ti)]);
        for t in [0.5 * ti, 0.0, -0.5 * ti] {
            p.push([t * m.hw, m.lower_inner(t)]);
        }
        p
    }
}

/// Canonical → image similarity of a pose.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Similarity {
    pub c: f64,
    pub s: f64,
    pub scale: f64,
    pub tx: f64,
    pub ty: f64,
}

impl Similarity {
    pub fn new(pose: &Pose) -> Similarity {
        let scale = if pose.scale.is_finite() && pose.scale > 1e-6 {
            pose.scale
        } else {
            1e-6
        };
        let angle = if pose.angle.is_finite() {
            pose.angle
        } else {
            0.0
        };
        Similarity {
            c: angle.cos(),
            s: angle.sin(),
            scale,
            tx: pose.cx,
            ty: pose.cy,
        }
    }

    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.tx + self.scale * (self.c * p[0] - self.s * p[1]),
            self.ty + self.scale * (self.s * p[0] + self.c * p[1]),
        ]
    }

    pub fn invert(&self, x: f64, y: f64) -> [f64; 2] {
        let dx = (x - self.tx) / self.scale;
        let dy = (y - self.ty) / self.scale;
        [self.c * dx + self.s * dy, -self.s * dx + self.c * dy]
    }
}
