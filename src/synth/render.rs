//! The per-pixel painter of the parametric face in `face.rs`.
//!
//! Every pixel is mapped back into the canonical frame and coloured there by a stack of layers
//! (background, hair, neck and clothes, ears, head, then the features), each gated by a cheap bounding
//! test so a 640×480 frame costs a few milliseconds. Edges are anti-aliased analytically: a layer's
//! coverage of a pixel comes from a signed distance measured in pixels, not from supersampling.
//! Expression lines are multiplicative luminance terms whose depth is `Identity::fold_gain`, so that
//! the same expression changes an old face more than a young one, and a light skin more, in absolute
//! terms, than a dark one.

use super::face::{Geom, Similarity, INNER_CORNER, SIDES};
use super::{Expression, HairStyle, Identity, Pose};

type Rgb = [f64; 3];

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale(a: Rgb, f: f64) -> Rgb {
    [a[0] * f, a[1] * f, a[2] * f]
}

/// Shading that keeps shadows warm, as skin does (light scattered under the surface is reddish).
fn shade_skin(a: Rgb, f: f64) -> Rgb {
    let f = f.max(0.0);
    [a[0] * f.powf(0.85), a[1] * f, a[2] * f.powf(1.1)]
}

fn hash(ix: i64, iy: i64, seed: u64) -> f64 {
    let mut z = seed
        ^ (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// Value noise in 0..1, smooth between integer lattice points.
fn noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (x - fx, y - fy);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = hash(ix, iy, seed);
    let b = hash(ix + 1, iy, seed);
    let c = hash(ix, iy + 1, seed);
    let d = hash(ix + 1, iy + 1, seed);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

/// Light from the upper left, in front of the face.
const LIGHT: [f64; 3] = [-0.3, -0.4, 0.866];

/// Lambert shading of an ellipsoid-like surface with normal (nx, ny, ·), 1 where it faces the viewer.
fn lambert(nx: f64, ny: f64) -> f64 {
    let r2 = (nx * nx + ny * ny).min(1.0);
    let nz = (1.0 - r2).sqrt();
    let ndl = (LIGHT[0] * nx + LIGHT[1] * ny + LIGHT[2] * nz).max(0.0);
    (0.45 + 0.55 * ndl) / (0.45 + 0.55 * LIGHT[2])
}

pub(crate) struct Renderer<'a> {
    id: &'a Identity,
    g: Geom,
    sim: Similarity,
    /// Canonical units per pixel: the width over which edges are anti-aliased.
    px: f64,
    ex: Expression,
    hair: HairShell,
    seed: u64,
    /// Line depths from `fold_gain`, per expression.
    nasolabial: f64,
    crow: f64,
    forehead: f64,
    glabella: f64,
    under_eye: f64,
}

/// The hair volume around the head: an ellipse over the crown, and for long styles a hanging part.
struct HairShell {
    cy: f64,
    rx: f64,
    ry: f64,
    /// Lowest y of the hanging part (none for short styles).
    hang_to: f64,
    /// Hair outside the head is cut off below this y.
    cut: f64,
    /// Receding: hair only beyond this |x|.
    min_abs_x: f64,
}

impl HairShell {
    fn new(id: &Identity, g: &Geom) -> HairShell {
        let vol = id.hair_volume;
        let side = 0.015 + 0.6 * vol;
        let cy = -0.1;
        let (hang_to, cut, min_abs_x, rx, ry) = match id.hair_style {
            HairStyle::Short => (cy, 0.02, 0.0, g.a0 + side, g.b_top + vol + cy),
            HairStyle::Bob => (
                0.45 * g.b_bot,
                1.0,
                0.0,
                g.a0 + side + 0.02,
                g.b_top + vol + cy,
            ),
            HairStyle::Long => (
                g.b_bot + 0.5,
                2.0,
                0.0,
                g.a0 + side + 0.02,
                g.b_top + vol + cy,
            ),
            HairStyle::Receding => (cy, 0.02, 0.78 * g.a0, g.a0 + 0.02, g.b_top - 0.05 + cy),
        };
        HairShell {
            cy,
            rx,
            ry: ry.max(0.2),
            hang_to,
            cut,
            min_abs_x,
        }
    }

    /// Half-width of the hanging part at y (it flares a little toward the ends).
    fn hang_half_width(&self, y: f64) -> f64 {
        self.rx * (1.0 + 0.12 * (y - self.cy).max(0.0))
    }

    fn sdf(&self, x: f64, y: f64) -> f64 {
        let ex = x / self.rx;
        let ey = (y - self.cy) / self.ry;
        let mut d = ((ex * ex + ey * ey).sqrt() - 1.0) * self.rx.min(self.ry);
        if self.hang_to > self.cy && y > self.cy {
            let hw = self.hang_half_width(y);
            // Rounded ends: the strands at the edges are shorter.
            let end = self.hang_to - 0.12 * (x / hw).powi(2);
            let dr = (x.abs() - hw).max(y - end);
            d = d.min(dr);
        }
        d = d.max(y - self.cut);
        if self.min_abs_x > 0.0 {
            d = d.max(self.min_abs_x - x.abs()).max(-0.45 - y);
        }
        d
    }
}

impl<'a> Renderer<'a> {
    pub fn new(id: &'a Identity, ex: &Expression, pose: &Pose) -> Renderer<'a> {
        let g = Geom::new(id, ex);
        let sim = Similarity::new(pose);
        let c = |x: f64| x.clamp(0.0, 1.0);
        let ex = Expression {
            smile: c(ex.smile),
            jaw_open: c(ex.jaw_open),
            brow_raise: c(ex.brow_raise),
            frown: c(ex.frown),
            blink: c(ex.blink),
        };
        Renderer {
            id,
            hair: HairShell::new(id, &g),
            px: 1.0 / sim.scale,
            sim,
            seed: id.texture_seed,
            nasolabial: id.fold_gain(ex.smile),
            crow: id.fold_gain(ex.smile),
            forehead: id.fold_gain(ex.brow_raise),
            glabella: id.fold_gain(ex.frown),
            under_eye: id.fold_gain(0.6 * ex.smile),
            g,
            ex,
        }
    }

    /// Coverage of a pixel by the inside (d < 0) of an edge at signed distance d (canonical units).
    fn cov(&self, d: f64) -> f64 {
        (0.5 - d / self.px).clamp(0.0, 1.0)
    }

    /// Coverage with an edge at least `soft` wide (canonical units) — for hair, brows, lip borders.
    fn cov_soft(&self, d: f64, soft: f64) -> f64 {
        let w = soft.max(self.px);
        (0.5 - d / w).clamp(0.0, 1.0)
    }

    pub fn render(&self, width: u32, height: u32) -> image::RgbImage {
        let mut img = image::RgbImage::new(width, height);
        let hinv = 1.0 / height.max(1) as f64;
        for (x, y, p) in img.enumerate_pixels_mut() {
            let [u, v] = self.sim.invert(x as f64, y as f64);
            let c = self.pixel(u, v, y as f64 * hinv);
            *p = image::Rgb(c.map(|ch| (ch.clamp(0.0, 1.0) * 255.0 + 0.5) as u8));
        }
        img
    }

    fn pixel(&self, u: f64, v: f64, row: f64) -> Rgb {
        let g = &self.g;
        let mut c = scale(self.id.background_rgb, 1.08 - 0.16 * row);
        if u.abs() > 2.5 || v < -1.4 {
            return c;
        }
        // A soft shadow of the head on the wall behind, offset away from the light.
        if u.abs() < 1.0 && v < 1.2 {
            let d = g.head_sdf(u - 0.06, v - 0.04).max(0.0);
            c = scale(c, 1.0 - 0.22 * (-d / 0.05).exp());
        }
        let hd = self.hair.sdf(u, v);
        if hd < self.px {
            let a = self.cov_soft(hd, 2.0 * self.px);
            c = mix(c, self.hair_colour(u, v), a);
        }
        c = self.body(u, v, c);
        if matches!(self.id.hair_style, HairStyle::Short | HairStyle::Receding) {
            c = self.ears(u, v, c);
        }
        if u.abs() < g.a0 + 0.05 && v > -g.b_top - 0.05 && v < g.b_bot + 0.05 {
            let d = g.head_sdf(u, v);
            if d < self.px {
                c = mix(c, self.face(u, v), self.cov(d));
            }
        }
        c
    }

    fn hair_colour(&self, u: f64, v: f64) -> Rgb {
        let h = &self.hair;
        // Strands run from the crown outward; streaks vary across them, slowly along them.
        let crown = [0.0, -self.g.b_top * 1.5];
        let ang = u.atan2(v - crown[1]);
        let r = ((u - crown[0]).powi(2) + (v - crown[1]).powi(2)).sqrt();
        let streak = noise(ang * 70.0, r * 6.0, self.seed ^ 0x11) * 0.6
            + noise(ang * 190.0, r * 14.0, self.seed ^ 0x12) * 0.4;
        let nx = (u / h.rx).clamp(-1.0, 1.0);
        let ny = ((v - h.cy) / h.ry).clamp(-1.0, 1.0) * 0.7;
        let light = lambert(nx, ny);
        // A sheen band, which even very dark hair shows.
        let sheen = 0.08 * (-((v - h.cy + 0.55 * h.ry) / 0.06).powi(2)).exp();
        let base = scale(self.id.hair_rgb, light * (0.72 + 0.45 * streak));
        [base[0] + sheen, base[1] + sheen, base[2] + sheen]
    }

    fn body(&self, u: f64, v: f64, mut c: Rgb) -> Rgb {
        let g = &self.g;
        let skin = self.id.skin_rgb;
        let neck_hw = 0.25 * self.id.face_width;
        if v > 0.1 && u.abs() < neck_hw + 0.01 {
            let a = self.cov(u.abs() - neck_hw);
            let f = lambert(u / (neck_hw * 1.4), 0.0)
                * (0.62 + 0.2 * smoothstep(g.b_bot - 0.05, g.b_bot + 0.3, v));
            c = mix(c, shade_skin(skin, f), a);
        }
        // Shoulders under a shirt with a round neckline.
        let ys = g.b_bot + 0.16;
        if v > ys - 0.05 {
            let ax = u.abs();
            let top = ys + 0.22 * (ax - 0.2).max(0.0).powf(1.3);
            let side = 0.9 + 0.35 * (v - ys).max(0.0);
            let neckline =
                ((u / (neck_hw * 1.05)).powi(2) + ((v - ys) / 0.13).powi(2)).sqrt() - 1.0;
            let d = (top - v).max(ax - side).max(-neckline * 0.12);
            if d < self.px {
                let fold = noise(u * 8.0, v * 3.0, self.seed ^ 0x21);
                let f = lambert((u / 1.1).clamp(-1.0, 1.0), -0.3) * (0.85 + 0.2 * fold);
                c = mix(c, scale(self.id.shirt_rgb, f), self.cov(d));
            }
        }
        c
    }

    fn ears(&self, u: f64, v: f64, mut c: Rgb) -> Rgb {
        let g = &self.g;
        let ey = 0.06;
        if v < ey - 0.13 || v > ey + 0.13 {
            return c;
        }
        for s in SIDES {
            let ex = s * (g.half_width(ey) + 0.004);
            let (rx, ry) = (0.055, 0.105);
            let (dx, dy) = ((u - ex) / rx, (v - ey) / ry);
            let r = (dx * dx + dy * dy).sqrt();
            let d = (r - 1.0) * rx;
            if d < self.px {
                // The concha: a darker hollow inside the rim.
                let hollow = (-((r - 0.5) / 0.2).powi(2)).exp() * smoothstep(0.0, 0.4, -dx * s);
                let f = 0.82 * (1.0 - 0.3 * hollow) * lambert(s * 0.6, dy * 0.5);
                c = mix(c, shade_skin(self.id.skin_rgb, f), self.cov(d));
            }
        }
        c
    }

    /// Height of the hairline at x, and the hair that hangs in front of the face's sides.
    fn hair_on_face(&self, u: f64, v: f64) -> f64 {
        let g = &self.g;
        let soft = 2.0 * self.px;
        match self.id.hair_style {
            HairStyle::Receding => {
                let d = (0.86 * g.half_width(v) - u.abs())
                    .max(-0.45 - v)
                    .max(v - 0.0);
                self.cov_soft(d, soft)
            }
            style => {
                let y0 = -g.b_top * self.id.hairline;
                let wave = 0.012 * (u * 38.0 + (self.seed % 1000) as f64 * 0.0063).sin();
                let yh = y0 + 0.7 * u * u + wave;
                let mut d = v - yh;
                if matches!(style, HairStyle::Bob | HairStyle::Long) {
                    // Strands framing the face down to the cheeks.
                    let frame = 0.9 * g.half_width(v) - u.abs() + 0.3 * (v - 0.2).max(0.0);
                    d = d.min(frame.max(v - 0.2));
                }
                self.cov_soft(d, soft)
            }
        }
    }

    fn face(&self, u: f64, v: f64) -> Rgb {
        let g = &self.g;
        let id = self.id;
        let by = if v < 0.08 { g.b_top } else { g.b_bot };
        let mut f = lambert(u / (g.a0 * 1.08), (v - 0.08) / (by * 1.08));
        f *= 1.0 + 0.05 * (noise(u * 90.0, v * 90.0, self.seed) - 0.5);

        for e in &g.eyes {
            if (u - e.cx).abs() < 0.22 && v > -0.16 && v < 0.12 {
                f *= self.eye_surround(e, u, v);
            }
        }
        self.forehead_lines(u, v, &mut f);
        self.nose_shading(u, v, &mut f);
        self.folds(u, v, &mut f);
        let m = &g.mouth;
        let in_mouth_box =
            u.abs() < m.hw * 1.15 && v > m.upper_outer(0.0) - 0.03 && v < m.lower_outer(0.0) + 0.06;
        if in_mouth_box {
            let t = (u / m.hw).clamp(-1.0, 1.0);
            let d = v - m.lower_outer(t);
            // The hollow under the lower lip.
            f *= 1.0 - 0.14 * (-((d - 0.014) / 0.012).powi(2)).exp() * (1.0 - t * t);
        }

        let mut c = shade_skin(id.skin_rgb, f);
        // Cheeks are a little redder.
        for s in SIDES {
            let (dx, dy) = ((u - s * 0.21) / 0.1, (v - 0.2) / 0.08);
            let blush = (-(dx * dx + dy * dy)).exp() * (0.5 + 0.5 * self.ex.smile);
            c[0] *= 1.0 + 0.05 * blush;
            c[1] *= 1.0 - 0.03 * blush;
        }

        for b in &g.brows {
            c = self.brow(b, u, v, c);
        }
        for e in &g.eyes {
            if (u - e.cx).abs() < e.hw * 1.15 && (v - e.cy).abs() < 0.08 {
                c = self.eye(e, u, v, c);
            }
        }
        c = self.nostrils(u, v, c);
        if in_mouth_box {
            c = self.mouth(u, v, c);
        }
        if v < 0.3 {
            let a = self.hair_on_face(u, v);
            if a > 0.0 {
                c = mix(c, self.hair_colour(u, v), a);
            }
        }
        c
    }

    /// Shading factor around an eye: the socket, the lid crease, crow's feet and the under-eye line.
    fn eye_surround(&self, e: &super::face::Eye, u: f64, v: f64) -> f64 {
        let mut f = 1.0;
        let (dx, dy) = ((u - e.cx) / 0.12, (v - e.cy + 0.01) / 0.06);
        f *= 1.0 - 0.1 * (-(dx * dx + dy * dy)).exp();
        let t = (u - e.cx) / e.hw;
        if t.abs() < 1.25 {
            let tc = t.clamp(-1.0, 1.0);
            let fade = 1.0 - smoothstep(0.9, 1.25, t.abs());
            let crease = e.upper_open(tc) - 0.016 - 0.006 * (1.0 - tc * tc);
            f *= 1.0 - 0.12 * (-((v - crease) / 0.005).powi(2)).exp() * fade;
            // Lid above the lashes is lit, the crease above it in shadow.
            let lid = (v - crease).max(0.0) * (e.upper(tc) - v).max(0.0);
            f *= 1.0 + 40.0 * lid * fade;
            let under = e.cy + e.lo * e.profile(tc) + 0.024;
            let depth = 0.05 + 0.3 * self.under_eye;
            f *=
                1.0 - depth * (-((v - under) / 0.007).powi(2)).exp() * fade * (1.0 - 0.3 * tc * tc);
        }
        // Crow's feet fan out from the outer corner.
        let s = e.side;
        let cx = e.cx + s * (e.hw + 0.012);
        let cy = e.cy - 0.5 * e.tilt;
        let ox = (u - cx) * s;
        let oy = v - cy;
        if self.crow > 0.0 && ox > -0.01 && ox < 0.085 && oy.abs() < 0.075 {
            let r = (ox * ox + oy * oy).sqrt();
            let ang = oy.atan2(ox + 0.012);
            let phase = (self.seed % 7) as f64 * 0.4;
            let rays = (0.5 + 0.5 * (7.0 * ang + phase).cos()).powi(10);
            let fade = smoothstep(0.006, 0.02, r)
                * (1.0 - smoothstep(0.045, 0.08, r))
                * (1.0 - smoothstep(0.8, 1.2, ang.abs()));
            f *= 1.0 - 0.35 * self.crow * rays * fade;
        }
        f
    }

    fn forehead_lines(&self, u: f64, v: f64, f: &mut f64) {
        let g = &self.g;
        let b = &g.brows[0];
        let top_of_brows = 0.5 * (b.y_in + b.y_out) - b.arch - b.th_in;
        let hairline = -g.b_top * self.id.hairline;
        if v > top_of_brows - 0.015 || v < hairline || u.abs() > 0.32 {
            return;
        }
        // Lines follow the brows' arch and wobble a little; up to four, fainter upward.
        let yy = v - 0.25 * u * u + 0.004 * (u * 23.0 + (self.seed % 13) as f64).sin();
        let spacing = 0.032;
        let k = (top_of_brows - 0.01 - yy) / spacing;
        if !(0.5..4.5).contains(&k) {
            return;
        }
        let fr = (k - k.floor() - 0.5) * spacing;
        let line = (-(fr / 0.0035).powi(2)).exp();
        let lit = (-((fr + 0.008) / 0.005).powi(2)).exp();
        let fade = (1.0 - smoothstep(0.14, 0.3, u.abs()))
            * (1.0 - 0.15 * k)
            * smoothstep(hairline, hairline + 0.05, v);
        let depth = 0.4 * self.forehead * fade;
        *f *= (1.0 - depth * line) * (1.0 + 0.3 * depth * lit);
    }

    fn nose_shading(&self, u: f64, v: f64, f: &mut f64) {
        let g = &self.g;
        let n = &g.nose;
        if u.abs() > 0.17 || v < n.top_y - 0.03 || v > n.base_y + 0.07 {
            self.glabella_lines(u, v, f);
            return;
        }
        self.glabella_lines(u, v, f);
        let along = smoothstep(n.top_y, n.top_y + 0.08, v)
            * (1.0 - smoothstep(n.tip_y - 0.01, n.tip_y + 0.03, v));
        *f *= 1.0 - 0.17 * (-((u - 0.045) / 0.018).powi(2)).exp() * along;
        *f *= 1.0 - 0.06 * (-((u + 0.047) / 0.02).powi(2)).exp() * along;
        *f *= 1.0 + 0.07 * (-((u + 0.008) / 0.012).powi(2)).exp() * along;
        // Tip: a lit ball with the wings (alae) on either side, each outlined by a crease.
        let (tx, ty) = (u + 0.006, v - n.tip_y + 0.004);
        *f *= 1.0 + 0.09 * (-(tx * tx + ty * ty) / (0.03 * 0.03)).exp();
        for s in SIDES {
            let (ax, ay) = (u - s * (n.hw - 0.024), v - (n.wing_y - 0.006));
            let r = (ax * ax + ay * ay).sqrt();
            let upper = 1.0 - smoothstep(-0.005, 0.015, ay);
            *f *= 1.0 - 0.2 * (-((r - 0.028) / 0.006).powi(2)).exp() * upper;
            *f *= 1.0 - (0.05 + 0.05 * s) * (-(r / 0.028).powi(2)).exp();
        }
        let w = (1.0 - (u / (n.hw * 1.1)).powi(2)).max(0.0);
        *f *= 1.0 - 0.18 * (-((v - n.base_y - 0.01) / 0.014).powi(2)).exp() * w;
        // The philtrum groove down to the upper lip.
        let m = &g.mouth;
        let lip_top = m.upper_outer(0.0);
        if v > n.base_y && v < lip_top {
            let p = smoothstep(n.base_y, n.base_y + 0.02, v)
                * (1.0 - smoothstep(lip_top - 0.01, lip_top, v));
            *f *= 1.0 - 0.06 * (-(u / 0.011).powi(2)).exp() * p;
        }
    }

    fn glabella_lines(&self, u: f64, v: f64, f: &mut f64) {
        if self.glabella <= 0.0 || u.abs() > 0.06 {
            return;
        }
        let y_in = self.g.brows[0].y_in;
        if v < y_in - 0.07 || v > y_in + 0.03 {
            return;
        }
        let fade =
            smoothstep(y_in - 0.07, y_in - 0.045, v) * (1.0 - smoothstep(y_in, y_in + 0.03, v));
        let x = 0.02 + 0.006 * (1.0 - self.ex.frown);
        let line = (-((u.abs() - x - 0.8 * (v - y_in).powi(2)) / 0.006).powi(2)).exp();
        // Between the lines the skin bunches up and catches the light.
        let bulge = (-(u / 0.012).powi(2)).exp();
        let depth = 0.35 * self.glabella * fade;
        *f *= (1.0 - depth * line) * (1.0 + 0.25 * depth * bulge);
    }

    /// Nasolabial folds and the cheek bulge of a smile.
    fn folds(&self, u: f64, v: f64, f: &mut f64) {
        let g = &self.g;
        let (n, m) = (&g.nose, &g.mouth);
        let smile = self.ex.smile;
        for s in SIDES {
            let (x0, y0) = (s * (n.hw + 0.018), n.wing_y - 0.02);
            let (x1, y1) = (s * (m.hw + 0.04 + 0.015 * smile), m.cy + 0.05);
            if (u - 0.5 * (x0 + x1)).abs() > 0.16 || v < y0 - 0.01 || v > y1 + 0.01 {
                continue;
            }
            let r = (v - y0) / (y1 - y0);
            if (0.0..=1.0).contains(&r) {
                let bow = 0.02 + 0.012 * smile;
                let xf = x0 + (x1 - x0) * r + s * bow * (std::f64::consts::PI * r).sin();
                let d = (u - xf) * s;
                let w = 0.008 * (1.0 + 0.5 * self.nasolabial.min(1.0));
                let crease = (-(d / w).powi(2)).exp();
                let cheek = (-((d - 0.026) / 0.018).powi(2)).exp();
                let inner = (-((d + 0.012) / 0.01).powi(2)).exp();
                let fade = smoothstep(0.0, 0.2, r) * (1.0 - smoothstep(0.55, 1.0, r));
                let depth = self.nasolabial * fade;
                *f *= (1.0 - 0.3 * depth * crease)
                    * (1.0 + 0.12 * depth * cheek)
                    * (1.0 - 0.08 * depth * inner);
            }
        }
        if smile > 0.0 {
            for s in SIDES {
                let (dx, dy) = ((u - s * 0.19) / 0.08, (v - 0.17 + 0.02 * smile) / 0.065);
                let r2 = dx * dx + dy * dy;
                if r2 < 9.0 {
                    let gain = smile * (0.6 + 0.4 * self.id.wrinkle);
                    *f *= 1.0 + 0.07 * gain * (-r2).exp();
                    // The bulge's lower edge throws a soft shadow.
                    *f *= 1.0 - 0.04 * gain * (-(dx * dx + ((dy - 1.2) / 0.5).powi(2))).exp();
                }
            }
        }
    }

    fn brow(&self, b: &super::face::Brow, u: f64, v: f64, c: Rgb) -> Rgb {
        let span = b.x_in - b.x_out;
        let q = (u - b.x_out) / span;
        if !(-0.1..=1.06).contains(&q) {
            return c;
        }
        let [_, yc] = b.centre(q.clamp(0.0, 1.0));
        let th = b.half_thickness(q);
        let dy = (v - yc).abs();
        if dy > th + 0.01 {
            return c;
        }
        let soft = 0.004_f64.max(self.px);
        let body = 1.0 - smoothstep(th - soft, th + soft, dy);
        let ends = smoothstep(-0.08, 0.05, q) * (1.0 - smoothstep(0.97, 1.06, q));
        // Hairs slant outward and up; the brow is denser in its middle.
        let dir = span.signum();
        let hairs = noise((u * dir) * 260.0 + v * 90.0, v * 30.0, self.seed ^ 0x31);
        let a = body
            * ends
            * (0.7 + 0.3 * (std::f64::consts::PI * q.clamp(0.0, 1.0)).sin())
            * (0.65 + 0.35 * hairs);
        mix(c, scale(self.id.brow_rgb, 0.85 + 0.3 * hairs), a.min(0.95))
    }

    fn eye(&self, e: &super::face::Eye, u: f64, v: f64, mut c: Rgb) -> Rgb {
        let t = (u - e.cx) / e.hw;
        let tc = t.clamp(-1.0, 1.0);
        let yu = e.upper(tc);
        let yl = e.lower(tc);
        let slope = |fun: &dyn Fn(f64) -> f64| {
            let h = 0.02;
            let (a, b) = ((tc - h).max(-1.0), (tc + h).min(1.0));
            (fun(b) - fun(a)) / ((b - a) * e.hw)
        };
        let su = (1.0 + slope(&|x| e.upper(x)).powi(2)).sqrt();
        let sl = (1.0 + slope(&|x| e.lower(x)).powi(2)).sqrt();
        let a =
            self.cov((yu - v) / su) * self.cov((v - yl) / sl) * self.cov((t.abs() - 1.0) * e.hw);
        if a > 0.0 {
            let mut ball = scale([0.93, 0.9, 0.87], 0.7 + 0.3 * (1.0 - tc * tc));
            // Pink caruncle at the inner corner.
            let car = (-((t + e.side) / 0.12).powi(2)).exp();
            ball = mix(ball, [0.82, 0.52, 0.5], 0.7 * car);
            let ri = 0.41 * e.hw;
            let (ix, iy) = (e.cx, e.cy + 0.004);
            let di = ((u - ix).powi(2) + (v - iy).powi(2)).sqrt();
            if di < ri + self.px {
                let rr = di / ri;
                let fibres = noise((v - iy).atan2(u - ix) * 9.0, rr * 3.0, self.seed ^ 0x41);
                let mut iris = scale(self.id.iris_rgb, (0.6 + 0.5 * rr) * (0.8 + 0.4 * fibres));
                iris = scale(iris, 1.0 - 0.55 * smoothstep(0.8, 1.0, rr));
                let pupil = self.cov(di - 0.42 * ri);
                iris = mix(iris, [0.03, 0.03, 0.035], pupil);
                ball = mix(ball, iris, self.cov(di - ri));
            }
            let (hx, hy) = (ix - 0.32 * ri, iy - 0.35 * ri);
            let dh = ((u - hx).powi(2) + (v - hy).powi(2)).sqrt();
            ball = mix(ball, [0.97, 0.97, 0.97], 0.9 * self.cov(dh - 0.17 * ri));
            // The upper lid's shadow on the eyeball.
            ball = scale(ball, 1.0 - 0.45 * (-(v - yu).max(0.0) / 0.014).exp());
            c = mix(c, ball, a);
        }
        if t.abs() < 1.1 {
            let fade = 1.0 - smoothstep(0.95, 1.1, t.abs());
            let o = -e.side * t;
            let w = 0.004 + 0.002 * (o + 1.0);
            let lash = [0.06, 0.045, 0.04];
            let up = (-((v - yu + 0.0025) / w).powi(2)).exp() * fade;
            c = mix(c, lash, 0.85 * up);
            let lo = (-((v - yl - 0.001) / 0.0028).powi(2)).exp() * fade * e.open;
            c = mix(c, lash, 0.35 * lo);
        }
        c
    }

    fn nostrils(&self, u: f64, v: f64, mut c: Rgb) -> Rgb {
        let n = &self.g.nose;
        if (v - n.base_y).abs() > 0.03 || u.abs() > n.hw {
            return c;
        }
        for s in SIDES {
            let (dx, dy) = (
                (u - s * 0.45 * n.hw) / (0.3 * n.hw),
                (v - n.base_y + 0.011) / 0.011,
            );
            let r = (dx * dx + dy * dy).sqrt();
            let a = 1.0 - smoothstep(0.55, 1.1, r);
            c = mix(c, scale(self.id.skin_rgb, 0.3), 0.65 * a);
        }
        c
    }

    fn mouth(&self, u: f64, v: f64, mut c: Rgb) -> Rgb {
        let m = &self.g.mouth;
        let t = u / m.hw;
        let tc = t.clamp(-1.0, 1.0);
        let (yuo, yui, yli, ylo) = (
            m.upper_outer(tc),
            m.upper_inner(tc),
            m.lower_inner(tc),
            m.lower_outer(tc),
        );
        let lip_soft = 1.3 * self.px;
        let across = self.cov((t.abs() - 1.0) * m.hw);
        let lips = across * self.cov_soft(yuo - v, lip_soft) * self.cov_soft(v - ylo, lip_soft);
        if lips > 0.0 {
            let ti = INNER_CORNER;
            let mid = m.line(tc) + 0.5 * (m.open_l - m.open_u) * (1.0 - (tc / ti).powi(2)).max(0.0);
            let lip = if v < mid {
                scale(self.id.lip_rgb, 0.8 * (0.9 + 0.1 * (1.0 - tc * tc)))
            } else {
                let hi =
                    (-((v - 0.5 * (yli + ylo) + 0.004) / 0.01).powi(2) - (t / 0.45).powi(2)).exp();
                scale(self.id.lip_rgb, 0.95 + 0.18 * hi)
            };
            let lit = lambert(u / (self.g.a0 * 1.08), 0.3);
            c = mix(c, scale(lip, lit), lips);
            // The opening: dark, with the upper teeth below the upper lip and a tongue below.
            let inside = self.cov((t.abs() - ti) * m.hw) * self.cov(yui - v) * self.cov(v - yli);
            if inside > 0.0 {
                let mut mouth = [0.16, 0.05, 0.05];
                let gap = (yli - yui).max(1e-6);
                let depth_t = ((v - yui) / gap).clamp(0.0, 1.0);
                let tongue = smoothstep(0.55, 1.0, depth_t);
                mouth = mix(mouth, [0.45, 0.16, 0.16], 0.6 * tongue);
                let teeth_h = 0.02 + 0.004 * self.ex.smile;
                if v - yui < teeth_h + self.px && t.abs() < 0.75 {
                    let gaps = 1.0 - 0.3 * (-(((t * 6.5).fract() - 0.5) / 0.07).powi(2)).exp();
                    let tooth = scale([0.9, 0.88, 0.8], (1.0 - 0.5 * t * t) * gaps);
                    let a = self.cov(v - yui - teeth_h) * self.cov((t.abs() - 0.75) * m.hw);
                    mouth = mix(mouth, tooth, a);
                }
                if yli - v < 0.01 && t.abs() < 0.55 {
                    mouth = mix(mouth, [0.7, 0.67, 0.6], 0.5 * self.cov(yli - 0.01 - v));
                }
                mouth = scale(mouth, 1.0 - 0.4 * (-(v - yui).max(0.0) / 0.01).exp());
                c = mix(c, mouth, inside);
            }
        }
        // The line where the lips meet, darkest at the corners.
        let d = v - m.line(tc);
        if t.abs() < 1.08 && d.abs() < 0.02 {
            let fade = 1.0 - smoothstep(0.98, 1.08, t.abs());
            let corner = smoothstep(0.6, 1.0, t.abs());
            let w = 0.003 + 0.002 * corner;
            let a = (-(d / w).powi(2)).exp() * fade * (0.55 + 0.3 * corner);
            c = mix(c, scale(self.id.lip_rgb, 0.35), a);
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_continuous() {
        for i in 0..200 {
            let x = i as f64 * 0.137;
            let n = noise(x, 0.5 * x, 7);
            assert!((0.0..=1.0).contains(&n));
            // Lipschitz bound of bilinear smooth value noise: < 1.5 per unit in each axis.
            let m = noise(x + 1e-3, 0.5 * x, 7);
            assert!((n - m).abs() < 3e-3);
        }
    }

    #[test]
    fn lambert_is_one_facing_the_viewer_and_darker_at_the_rim() {
        assert!((lambert(0.0, 0.0) - 1.0).abs() < 1e-12);
        assert!(lambert(0.99, 0.0) < 0.75);
        // The light comes from the upper left.
        assert!(lambert(-0.5, 0.0) > lambert(0.5, 0.0));
    }
}
