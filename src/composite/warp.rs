//! The warp itself (see docs/ARCHITECTURE.md, 'Appearance on the template', Resolution): the photo
//! is drawn triangle by triangle straight into the frame's YUV 4:2:0 planes, never through the
//! small template, and the predicted luminance change ΔY, smooth and upsampled from the template,
//! is added to luma only. One affine map per triangle and plane; every pixel is sampled bilinearly
//! and blended with the feathered mask. This is the hot loop of compositing, so the common case
//! (source inside the image, alpha exactly 1) runs in fixed point without clamps or blending.

use super::mask::Mask;
use crate::appearance::raster::{for_each_span, Clip};
use crate::appearance::template::bilinear;
use crate::appearance::GrayF32;
use crate::frame::Yuv420;
use crate::geometry::{Affine, Mesh};
use crate::Point;

/// What a set of triangles is drawn from: an image, the shape's points in it, and the per-channel
/// (Y, Cb, Cr) colour map `value · gain + bias`.
pub(super) struct Source<'a> {
    pub(super) view: View<'a>,
    pub(super) points: &'a [Point],
    pub(super) gain: [f32; 3],
    pub(super) bias: [f32; 3],
}

/// What [`warp_face`] draws: the triangles of `mesh` at `out_shape`, the mouth triangles from `mouth`
/// when there is one (as they are, without ΔY), the triangles from index `strip.1` on from `strip.0`
/// when given (the forehead's, without ΔY), the others from `photo` plus ΔY when `delta` gives it (a
/// template image and the template shape it is drawn on).
pub(super) struct Face<'a> {
    pub(super) mesh: &'a Mesh,
    pub(super) out_shape: &'a [Point],
    pub(super) photo: &'a Source<'a>,
    pub(super) mouth: Option<&'a Source<'a>>,
    pub(super) strip: Option<(&'a Source<'a>, usize)>,
    pub(super) delta: Option<(&'a GrayF32, &'a [Point])>,
}

/// Where [`warp_face`] draws, shared by its triangles: the even box in luma and in chroma pixels,
/// ΔY in fixed point, and the feathered mask.
struct Canvas<'a> {
    luma_clip: Clip,
    chroma_clip: Clip,
    dq: &'a [i16],
    mask: &'a Mask,
}

/// Draws `face` into `frame`, within the even box `bx` (`[x0, y0, x1, y1]`, luma px), blended with
/// `mask`. `dq` is scratch for ΔY in fixed point.
pub(super) fn warp_face(
    frame: &mut Yuv420,
    bx: [usize; 4],
    face: &Face,
    dq: &mut Vec<i16>,
    mask: &Mask,
) {
    let [x0, y0, x1, y1] = bx;
    dq.clear();
    if let Some((d, _)) = face.delta {
        dq.extend(
            d.data
                .iter()
                .map(|v| (v * 16.0).round().clamp(-2047.0, 2047.0) as i16),
        );
    }
    let at = Canvas {
        luma_clip: Clip {
            x0: x0 as i64,
            y0: y0 as i64,
            x1: x1 as i64,
            y1: y1 as i64,
        },
        chroma_clip: Clip {
            x0: (x0 / 2) as i64,
            y0: (y0 / 2) as i64,
            x1: x1.div_ceil(2) as i64,
            y1: y1.div_ceil(2) as i64,
        },
        dq,
        mask,
    };
    for (j, t) in face.mesh.triangles.iter().enumerate() {
        draw_triangle(frame, face, &at, j, t);
    }
}

/// Draws triangle `j` (`t`, its corners' indices) of `face` into the three planes of `frame`, from
/// the source it takes (mouth, forehead strip or photo).
fn draw_triangle(frame: &mut Yuv420, face: &Face, at: &Canvas, j: usize, t: &[usize; 3]) {
    let (fw, cw) = (frame.width, frame.chroma_width());
    let to_chroma = |p: Point, o: [f64; 2]| [(p[0] - o[0] - 0.5) / 2.0, (p[1] - o[1] - 0.5) / 2.0];
    let out_shape = face.out_shape;
    let dest = [out_shape[t[0]], out_shape[t[1]], out_shape[t[2]]];
    let (source, delta) = match (face.mouth, face.strip) {
        (Some(m), _) if face.mesh.mouth[j] => (m, None),
        (_, Some((s, first))) if j >= first => (s, None),
        _ => (face.photo, face.delta),
    };
    let (view, src_pts) = (&source.view, source.points);
    let src = [src_pts[t[0]], src_pts[t[1]], src_pts[t[2]]];
    let off = [view.ox as f64, view.oy as f64];
    let Some(m) = Affine::between(dest, src.map(|p| [p[0] - off[0], p[1] - off[1]])) else {
        return;
    };
    // Triangles beyond the template's points (the forehead's) get no ΔY.
    let tmpl = delta
        .filter(|(_, ts)| t.iter().all(|&i| i < ts.len()))
        .and_then(|(d, ts)| Affine::between(dest, [ts[t[0]], ts[t[1]], ts[t[2]]]).map(|a| (d, a)));
    let luma = Paint {
        gain: source.gain[0],
        bias: source.bias[0],
        delta: tmpl,
        dq: at.dq,
        mask: at.mask,
        to_luma: (1.0, 0.0),
    };
    let sampler = Sampler {
        plane: view.y,
        w: view.w,
        h: view.h,
        map: m,
    };
    draw(&mut frame.y, fw, at.luma_clip, dest, sampler, &luma);
    let dest_c = dest.map(|p| to_chroma(p, [0.0, 0.0]));
    let Some(mc) = Affine::between(dest_c, src.map(|p| to_chroma(p, off))) else {
        return;
    };
    for (plane, sp, c) in [(&mut frame.u, view.u, 1), (&mut frame.v, view.v, 2)] {
        let s = Sampler {
            plane: sp,
            w: view.cw,
            h: view.ch,
            map: mc,
        };
        let chroma = Paint {
            gain: source.gain[c],
            bias: source.bias[c],
            delta: None,
            dq: &[],
            mask: at.mask,
            to_luma: (2.0, 0.5),
        };
        draw(plane, cw, at.chroma_clip, dest_c, s, &chroma);
    }
}

/// A read-only YUV image placed at luma offset (ox, oy) (even) of the coordinate frame it samples.
pub(super) struct View<'a> {
    y: &'a [u8],
    u: &'a [u8],
    v: &'a [u8],
    w: usize,
    h: usize,
    cw: usize,
    ch: usize,
    ox: usize,
    oy: usize,
}

impl<'a> View<'a> {
    pub(super) fn of(img: &'a Yuv420, ox: usize, oy: usize) -> View<'a> {
        View {
            y: &img.y,
            u: &img.u,
            v: &img.v,
            w: img.width,
            h: img.height,
            cw: img.chroma_width(),
            ch: img.chroma_height(),
            ox,
            oy,
        }
    }

    /// [`View::of`] for an image whose planes might not match its size.
    pub(super) fn checked(img: &'a Yuv420, ox: usize, oy: usize) -> Option<View<'a>> {
        let v = View::of(img, ox, oy);
        (v.w > 0
            && v.h > 0
            && v.y.len() >= v.w * v.h
            && v.u.len() >= v.cw * v.ch
            && v.v.len() >= v.cw * v.ch)
            .then_some(v)
    }
}

/// A plane and the map from destination pixels to its sample coordinates.
struct Sampler<'a> {
    plane: &'a [u8],
    w: usize,
    h: usize,
    map: Affine,
}

/// How [`draw`] paints a plane: the colour map `(sample + ΔY)·gain + bias`, ΔY when given (the
/// template image, the map from destination pixels to it, and `dq`, the image in fixed point), and
/// the mask's alpha. `to_luma` = (s, o) maps this plane's coordinates to luma ones (s·x + o) for
/// the mask lookup.
struct Paint<'a> {
    gain: f32,
    bias: f32,
    delta: Option<(&'a GrayF32, Affine)>,
    dq: &'a [i16],
    mask: &'a Mask,
    to_luma: (f64, f64),
}

/// Rasterizes `dest` (in this plane's pixel coordinates) into `dst`, blending the sample painted as
/// `paint` says over the existing pixels with the mask's alpha.
///
/// Each span is split where the mask is exactly 1 (most of the face), which skips the mask lookup and
/// the blend there; a triangle whose source lies inside the sampled image skips the border clamps.
fn draw(dst: &mut [u8], stride: usize, clip: Clip, dest: [Point; 3], src: Sampler, paint: &Paint) {
    if src.w < 2 || src.h < 2 || src.plane.len() < src.w * src.h {
        return;
    }
    let delta = paint.delta;
    let fast = fast_path(dest, &src, delta);
    let mut ctx = Run::start(&src.map, paint);
    let empty = GrayF32 {
        width: 0,
        height: 0,
        data: Vec::new(),
    };
    let d_img = delta.map_or(&empty, |(d, _)| d);
    for_each_span(dest, clip, 1, |y, xs, xe| {
        ctx.begin_row(&src.map, paint, y, xs);
        let n = xe - xs;
        let cuts = full_alpha(paint, y, xs, n);
        let row = &mut dst[y * stride + xs..y * stride + xe];
        match (delta.is_some(), fast) {
            (false, false) => spans::<false, false>(&ctx, &src, d_img, paint, row, cuts),
            (false, true) => spans::<false, true>(&ctx, &src, d_img, paint, row, cuts),
            (true, false) => spans::<true, false>(&ctx, &src, d_img, paint, row, cuts),
            (true, true) => spans::<true, true>(&ctx, &src, d_img, paint, row, cuts),
        }
    });
}

/// Whether a triangle at `dest` can take the fixed-point path without clamps: its source positions
/// (and template ones, with `delta`) lie inside the images, at moderate scales.
fn fast_path(dest: [Point; 3], src: &Sampler, delta: Option<(&GrayF32, Affine)>) -> bool {
    // Source positions of the pixel centres lie in the source triangle (up to rounding).
    let interior = |pts: [[f64; 2]; 3], w: usize, h: usize| {
        pts.iter().all(|p| {
            w < 16384
                && h < 16384
                && p[0] >= 0.05
                && p[1] >= 0.05
                && p[0] <= w as f64 - 1.05
                && p[1] <= h as f64 - 1.05
        })
    };
    let src_tri = dest.map(|p| src.map.apply(p[0], p[1]));
    // Fixed-point steps need moderate scales (a sliver can map onto a huge source region).
    let moderate = |a: &Affine| {
        [a.0[0], a.0[1], a.0[3], a.0[4]]
            .iter()
            .all(|v| v.abs() < 64.0)
    };
    interior(src_tri, src.w, src.h)
        && moderate(&src.map)
        && delta.is_none_or(|(d, tm)| {
            d.data.len() >= d.width * d.height
                && moderate(&tm)
                && interior(dest.map(|p| tm.apply(p[0], p[1])), d.width, d.height)
        })
}

/// The pixels of a span of `n` from `xs` on row `y` where the mask's alpha is exactly 1, as offsets
/// `[a, b)` from `xs` (`a == b == n` when there are none), with `n`: `[a, b, n]`.
#[inline(always)]
fn full_alpha(paint: &Paint, y: usize, xs: usize, n: usize) -> [usize; 3] {
    let to_luma = paint.to_luma;
    let (lo, hi) = paint.mask.full_span_of_row(to_luma.0 > 1.5, y);
    // Clamped only after rounding: an interval that ends left of this span must leave the
    // span's first pixel to the blend (clamping first made it `0..1`, drawn at full alpha).
    let to_k = |x: f64| (x - to_luma.1) / to_luma.0 - xs as f64;
    let (a, b) = if lo <= hi {
        (
            to_k(lo).ceil().clamp(0.0, n as f64) as usize,
            (to_k(hi).floor() + 1.0).clamp(0.0, n as f64) as usize,
        )
    } else {
        (0, 0)
    };
    let (a, b) = if a < b { (a, b) } else { (n, n) };
    [a, b, n]
}

/// One span of `row`, in three parts (`cuts` = `[a, b, n]`): blended `0..a`, at full alpha `a..b`,
/// blended `b..n`. DELTA and FAST as for [`Run::go`].
#[inline(always)]
fn spans<const DELTA: bool, const FAST: bool>(
    ctx: &Run,
    src: &Sampler,
    d_img: &GrayF32,
    paint: &Paint,
    row: &mut [u8],
    [a, b, n]: [usize; 3],
) {
    let (p, w, h, dq, mask) = (src.plane, src.w, src.h, paint.dq, paint.mask);
    ctx.go::<DELTA, true, FAST>(p, w, h, d_img, dq, mask, row, 0, a);
    ctx.go::<DELTA, false, FAST>(p, w, h, d_img, dq, mask, row, a, b);
    ctx.go::<DELTA, true, FAST>(p, w, h, d_img, dq, mask, row, b, n);
}

/// The per-row state of [`draw`]: start positions and per-pixel steps of the source, the template
/// and the mask, and the colour map. The `q` fields are the same positions in 16.16 fixed point for
/// the unclamped path, where integer stepping and 8-bit weights are about twice as fast as floats.
#[derive(Default, Clone, Copy)]
struct Run {
    sx0: f32,
    sy0: f32,
    sdx: f32,
    sdy: f32,
    sxq: i32,
    syq: i32,
    sdxq: i32,
    sdyq: i32,
    tx0: f32,
    ty0: f32,
    tdx: f32,
    tdy: f32,
    txq: i32,
    tyq: i32,
    tdxq: i32,
    tdyq: i32,
    /// Mask column position and step (16.16).
    auq: i32,
    adq: i32,
    /// Mask row offsets (top, bottom) and vertical weight for this row.
    ar0: usize,
    ar1: usize,
    afy: f32,
    gain: f32,
    bias: f32,
}

/// 16.16 fixed point.
const Q: f64 = 65536.0;

/// `v` in 16.16 fixed point, rounded (by hand: `f64::round` is a library call without SSE4.1, and
/// this runs once per span).
#[inline(always)]
fn fixed(v: f64) -> i32 {
    let q = v * Q;
    (q + 0.5f64.copysign(q)) as i32
}

impl Run {
    /// The state of a triangle drawn with source map `map`, before its first row: the per-pixel
    /// steps and the colour map.
    #[inline(always)]
    fn start(map: &Affine, paint: &Paint) -> Run {
        let m = map.0;
        let mut ctx = Run {
            sdx: m[0] as f32,
            sdy: m[3] as f32,
            sdxq: fixed(m[0]),
            sdyq: fixed(m[3]),
            gain: paint.gain,
            bias: paint.bias,
            ..Run::default()
        };
        if let Some((_, tm)) = paint.delta {
            (ctx.tdx, ctx.tdy) = (tm.0[0] as f32, tm.0[3] as f32);
            (ctx.tdxq, ctx.tdyq) = (fixed(tm.0[0]), fixed(tm.0[3]));
        }
        ctx
    }

    /// Starts the span at `xs` on row `y`: the source, template and mask positions there, and the
    /// mask rows it reads.
    #[inline(always)]
    fn begin_row(&mut self, map: &Affine, paint: &Paint, y: usize, xs: usize) {
        let (to_luma, mask) = (paint.to_luma, paint.mask);
        let yf = y as f64;
        let [sx0, sy0] = map.apply(xs as f64, yf);
        (self.sx0, self.sy0) = (sx0 as f32, sy0 as f32);
        (self.sxq, self.syq) = (fixed(sx0), fixed(sy0));
        if let Some((_, tm)) = paint.delta {
            let [tx0, ty0] = tm.apply(xs as f64, yf);
            (self.tx0, self.ty0) = (tx0 as f32, ty0 as f32);
            (self.txq, self.tyq) = (fixed(tx0), fixed(ty0));
        }
        let (ax0, ay0, adx) = mask.row(
            xs as f64 * to_luma.0 + to_luma.1,
            yf * to_luma.0 + to_luma.1,
            to_luma.0,
        );
        (self.auq, self.adq) = (fixed(ax0 as f64), fixed(adx as f64));
        if mask.on {
            let v = ay0.clamp(0.0, (mask.ny - 1) as f32);
            let j0 = (v as i32 as usize).min(mask.ny - 2);
            (self.ar0, self.ar1, self.afy) = (j0 * mask.nx, (j0 + 1) * mask.nx, v - j0 as f32);
        }
    }
    /// Pixels `k0..k1` of `row`. DELTA: add ΔY; MASK: blend with the mask's alpha (else alpha = 1);
    /// FAST: positions are known to be inside the images, skip the clamps.
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    #[inline(always)]
    fn go<const DELTA: bool, const MASK: bool, const FAST: bool>(
        &self,
        p: &[u8],
        w: usize,
        h: usize,
        d: &GrayF32,
        dq: &[i16],
        mask: &Mask,
        row: &mut [u8],
        k0: usize,
        k1: usize,
    ) {
        let mut xq = self.sxq.wrapping_add((k0 as i32).wrapping_mul(self.sdxq));
        let mut yq = self.syq.wrapping_add((k0 as i32).wrapping_mul(self.sdyq));
        let mut txq = self.txq.wrapping_add((k0 as i32).wrapping_mul(self.tdxq));
        let mut tyq = self.tyq.wrapping_add((k0 as i32).wrapping_mul(self.tdyq));
        let mut uq = self.auq.wrapping_add((k0 as i32).wrapping_mul(self.adq));
        let (mut cell, mut a0, mut slope) = (usize::MAX, 0.0f32, 0.0f32);
        for k in k0..k1 {
            let kf = k as f32;
            let mut val = if FAST {
                let (xi, yi) = ((xq >> 16) as usize, (yq >> 16) as usize);
                let (fx, fy) = ((xq >> 8) & 0xff, (yq >> 8) & 0xff);
                xq = xq.wrapping_add(self.sdxq);
                yq = yq.wrapping_add(self.sdyq);
                let i = yi * w + xi;
                let (r0, r1) = (&p[i..i + 2], &p[i + w..i + w + 2]);
                let top = ((r0[0] as i32) << 8) + (r0[1] as i32 - r0[0] as i32) * fx;
                let bot = ((r1[0] as i32) << 8) + (r1[1] as i32 - r1[0] as i32) * fx;
                ((top << 8) + (bot - top) * fy) as f32 * (1.0 / 65536.0)
            } else {
                bilinear(p, w, h, self.sx0 + kf * self.sdx, self.sy0 + kf * self.sdy)
            };
            if DELTA {
                let (tx, ty) = (self.tx0 + kf * self.tdx, self.ty0 + kf * self.tdy);
                val += if FAST && dq.len() == d.data.len() {
                    // ΔY in 12.4 fixed point with 8-bit weights, as the photo: a third of the
                    // float path's cost, and ΔY is smooth and well within ±128 levels.
                    let (xi, yi) = ((txq >> 16) as usize, (tyq >> 16) as usize);
                    let (fx, fy) = ((txq >> 8) & 0xff, (tyq >> 8) & 0xff);
                    txq = txq.wrapping_add(self.tdxq);
                    tyq = tyq.wrapping_add(self.tdyq);
                    let i = yi * d.width + xi;
                    let (r0, r1) = (&dq[i..i + 2], &dq[i + d.width..i + d.width + 2]);
                    let top = ((r0[0] as i32) << 8) + (r0[1] as i32 - r0[0] as i32) * fx;
                    let bot = ((r1[0] as i32) << 8) + (r1[1] as i32 - r1[0] as i32) * fx;
                    ((top << 8) + (bot - top) * fy) as f32 * (1.0 / (65536.0 * 16.0))
                } else if FAST {
                    let (xi, yi) = ((txq >> 16) as usize, (tyq >> 16) as usize);
                    let (fx, fy) = (
                        (txq & 0xffff) as f32 * (1.0 / 65536.0),
                        (tyq & 0xffff) as f32 * (1.0 / 65536.0),
                    );
                    txq = txq.wrapping_add(self.tdxq);
                    tyq = tyq.wrapping_add(self.tdyq);
                    let i = yi * d.width + xi;
                    let (r0, r1) = (&d.data[i..i + 2], &d.data[i + d.width..i + d.width + 2]);
                    let top = r0[0] + fx * (r0[1] - r0[0]);
                    let bot = r1[0] + fx * (r1[1] - r1[0]);
                    top + fy * (bot - top)
                } else {
                    bilinear(&d.data, d.width, d.height, tx, ty)
                };
            }
            val = val * self.gain + self.bias;
            if MASK {
                // Along a row alpha is linear within each mask cell: refetch only on a new cell.
                let uqc = uq.max(0);
                uq = uq.wrapping_add(self.adq);
                let i0 = ((uqc >> 16) as usize).min(mask.nx - 2);
                if i0 != cell {
                    cell = i0;
                    let (r0, r1) = (
                        &mask.data[self.ar0 + i0..self.ar0 + i0 + 2],
                        &mask.data[self.ar1 + i0..self.ar1 + i0 + 2],
                    );
                    a0 = r0[0] + self.afy * (r1[0] - r0[0]);
                    slope = r0[1] + self.afy * (r1[1] - r0[1]) - a0;
                }
                let fu = ((uqc - ((i0 as i32) << 16)) as f32 * (1.0 / 65536.0)).min(1.0);
                let alpha = a0 + fu * slope;
                let o = row[k] as f32;
                val = o + alpha * (val - o);
            }
            row[k] = (val + 0.5).clamp(0.0, 255.0) as i32 as u8;
        }
    }
}
