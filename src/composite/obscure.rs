//! Obscuring (see docs/ARCHITECTURE.md, 'Privacy fails closed'): a face that cannot be replaced is
//! still hidden, in its region or, when that is unknown, in the whole frame. A flat fill is the
//! default and the only style that is safe against a face recognizer; a coarse mosaic is nearly as
//! safe; a blur is offered for looks, not for privacy. All styles work in the frame's YUV 4:2:0
//! planes on a box widened to whole 2×2 chroma blocks, and touch nothing outside it.

use super::blur::blur;
use super::{even_box, meets};
use crate::frame::Yuv420;
use crate::geometry::BBox;

/// How [`obscure_styled`] hides a region.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ObscureStyle {
    /// One flat colour, the region's mean luma and chroma: no edge, no texture and no coarse layout
    /// survives. The safe default.
    #[default]
    Fill,
    /// A coarse mosaic: square blocks of side max(8, the region's shorter side / 6) px (rounded up to
    /// even, so that the chroma blocks are exactly half as large), tiled from the region's top-left
    /// corner (the last row and column of blocks may be cut short), each filled with its mean. With
    /// about six blocks across the region, no feature of a face (eye, nose, mouth) is resolved.
    Pixelate,
    /// A strong blur: a separable box blur of radius max(8, shorter side / 5) px (half that, rounded
    /// up, in chroma), three times (close to a Gaussian), with the samples beyond the region's edges
    /// clamped to the edge. **Not safe**: a face can be re-identified through a blur (a box blur of
    /// radius 20 on a 720p talking head is still recognized by dlib's face recognizer in about 60%
    /// of frames in a design-time measurement); use it only where that is acceptable.
    Blur,
}

/// Fills `region` of the frame (None, or a region that is not finite: the whole frame), clipped to
/// the frame and widened to even coordinates, with the mean luma and chroma of that region: a flat
/// fill, so nothing of the face (no edge, no texture, no coarse layout as a mosaic would keep) survives.
/// Returns the filled box (None when the region misses the frame). The same as [`obscure_styled`]
/// with [`ObscureStyle::Fill`].
pub fn obscure(frame: &mut Yuv420, region: Option<BBox>) -> Option<BBox> {
    obscure_styled(frame, region, ObscureStyle::Fill)
}

/// Obscures `region` (clipped to the frame, chroma-aligned as [`obscure`] does) in `style`; `None`
/// region = the whole frame, and so is a region that is not finite (fail closed). Returns the box
/// really changed (integer-valued, half-open, even corners except at an odd frame edge), `None` when
/// the region misses the frame or the frame's planes do not match its size. The mosaic's block and
/// the blur's radius follow the shorter side of that box.
///
/// [`ObscureStyle::Fill`] is the safe default. [`ObscureStyle::Blur`] can be re-identified: a box
/// blur of radius 20 on a 720p talking head is still recognized by dlib's face recognizer in about
/// 60% of frames (see docs/ARCHITECTURE.md, 'Privacy fails closed').
///
/// Cost on a 300×300 region of a 720p frame (one core of the 2-core development machine, best of
/// 20 batches of 20; now `cargo bench --bench stages -- obscure`): Fill 0.023 ms, Pixelate 0.028 ms,
/// Blur 0.38 ms; on the whole 720p frame 0.23, 0.21 and 4.9 ms (the blur's sums need 32 bits at
/// that radius). Nothing is allocated per call; the blur keeps a scratch buffer per thread, grown
/// to the largest region seen.
pub fn obscure_styled(
    frame: &mut Yuv420,
    region: Option<BBox>,
    style: ObscureStyle,
) -> Option<BBox> {
    let (fw, fh) = (frame.width, frame.height);
    let (cw, ch) = (frame.chroma_width(), frame.chroma_height());
    if fw == 0
        || fh == 0
        || frame.y.len() < fw * fh
        || frame.u.len() < cw * ch
        || frame.v.len() < cw * ch
    {
        return None;
    }
    let finite = region.filter(|b| [b.x0, b.y0, b.x1, b.y1].iter().all(|v| v.is_finite()));
    let luma = match (region, finite) {
        (Some(_), Some(b)) if !meets(&b, fw, fh) => return None,
        (Some(_), Some(b)) => even_box(&b, 0.0, 0.0, fw, fh)?,
        // Fail closed: an unusable region means the whole frame.
        _ => [0, 0, fw, fh],
    };
    let [x0, y0, x1, y1] = luma;
    let chroma = [x0 / 2, y0 / 2, x1.div_ceil(2), y1.div_ceil(2)];
    let short = (x1 - x0).min(y1 - y0);
    match style {
        ObscureStyle::Fill => {
            fill_mean(&mut frame.y, fw, luma);
            fill_mean(&mut frame.u, cw, chroma);
            fill_mean(&mut frame.v, cw, chroma);
        }
        ObscureStyle::Pixelate => {
            let side = (short / 6).max(8).next_multiple_of(2);
            pixelate(&mut frame.y, fw, luma, side);
            pixelate(&mut frame.u, cw, chroma, side / 2);
            pixelate(&mut frame.v, cw, chroma, side / 2);
        }
        ObscureStyle::Blur => {
            let radius = (short / 5).max(8);
            blur(&mut frame.y, fw, luma, radius);
            blur(&mut frame.u, cw, chroma, radius.div_ceil(2));
            blur(&mut frame.v, cw, chroma, radius.div_ceil(2));
        }
    }
    Some(BBox {
        x0: x0 as f64,
        y0: y0 as f64,
        x1: x1 as f64,
        y1: y1 as f64,
    })
}

/// Fills the box `[x0, y0, x1, y1]` of plane `p` with its rounded mean.
pub(super) fn fill_mean(p: &mut [u8], stride: usize, [x0, y0, x1, y1]: [usize; 4]) {
    let mut sum = 0u64;
    for y in y0..y1 {
        sum += p[y * stride + x0..y * stride + x1]
            .iter()
            .map(|&v| v as u64)
            .sum::<u64>();
    }
    let n = ((x1 - x0) * (y1 - y0)) as u64;
    let mean = ((sum + n / 2) / n.max(1)) as u8;
    for y in y0..y1 {
        p[y * stride + x0..y * stride + x1].fill(mean);
    }
}

/// Fills each `side`×`side` block of the box, tiled from its top-left corner, with the block's mean.
fn pixelate(p: &mut [u8], stride: usize, [x0, y0, x1, y1]: [usize; 4], side: usize) {
    for by in (y0..y1).step_by(side) {
        let ey = (by + side).min(y1);
        for bx in (x0..x1).step_by(side) {
            fill_mean(p, stride, [bx, by, (bx + side).min(x1), ey]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::noise_frame;
    use super::*;

    #[test]
    fn obscure_leaves_no_trace() {
        let mut frame = Yuv420::new(99, 77);
        for y in 0..77 {
            for x in 0..99 {
                frame.y[y * 99 + x] = if (x / 3 + y / 3) % 2 == 0 { 16 } else { 235 };
            }
        }
        frame
            .u
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = if i % 2 == 0 { 40 } else { 200 });
        let orig = frame.clone();
        let b = obscure(
            &mut frame,
            Some(BBox {
                x0: 10.3,
                y0: -5.0,
                x1: 60.0,
                y1: 40.5,
            }),
        )
        .unwrap();
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (10.0, 0.0, 60.0, 42.0));
        let region: Vec<u8> = (0..42)
            .flat_map(|y| (10..60).map(move |x| (x, y)))
            .map(|(x, y)| frame.y[y * 99 + x])
            .collect();
        assert!(region.iter().all(|&v| v == region[0]), "luma not flat");
        assert!((region[0] as i32 - 125).abs() <= 3, "mean {}", region[0]);
        let cw = frame.chroma_width();
        let cr: Vec<u8> = (0..21)
            .flat_map(|y| (5..30).map(move |x| y * cw + x))
            .map(|i| frame.u[i])
            .collect();
        assert!(cr.iter().all(|&v| v == cr[0]));
        for y in 0..77 {
            for x in 0..99 {
                if !(10..60).contains(&x) || y >= 42 {
                    assert_eq!(frame.y[y * 99 + x], orig.y[y * 99 + x]);
                }
            }
        }
        // None and a non-finite region: the whole frame.
        let mut f = orig.clone();
        obscure(&mut f, None).unwrap();
        assert!(f.y.iter().all(|&v| v == f.y[0]) && f.u.iter().all(|&v| v == f.u[0]));
        let mut f = orig.clone();
        obscure(
            &mut f,
            Some(BBox {
                x0: f64::NAN,
                y0: 0.0,
                x1: 5.0,
                y1: 5.0,
            }),
        )
        .unwrap();
        assert!(f.y.iter().all(|&v| v == f.y[0]));
        assert!(obscure(
            &mut orig.clone(),
            Some(BBox {
                x0: 200.0,
                y0: 0.0,
                x1: 300.0,
                y1: 5.0
            })
        )
        .is_none());
    }

    const STYLES: [ObscureStyle; 3] = [
        ObscureStyle::Fill,
        ObscureStyle::Pixelate,
        ObscureStyle::Blur,
    ];

    fn bbox(x0: f64, y0: f64, x1: f64, y1: f64) -> Option<BBox> {
        Some(BBox { x0, y0, x1, y1 })
    }

    /// The integer box of a returned region: luma `[x0, x1) × [y0, y1)` and its chroma box.
    fn boxes(b: BBox) -> ([usize; 4], [usize; 4]) {
        let l = [b.x0, b.y0, b.x1, b.y1].map(|v| v as usize);
        (l, [l[0] / 2, l[1] / 2, l[2].div_ceil(2), l[3].div_ceil(2)])
    }

    /// Asserts that nothing outside the box changed and that every row of the box, in every plane,
    /// changed somewhere (unless the plane's box is a single sample).
    fn check_changes(orig: &Yuv420, got: &Yuv420, b: BBox, what: &str) {
        let (l, c) = boxes(b);
        let (cw, chh) = (orig.chroma_width(), orig.chroma_height());
        for (o, g, stride, rows, [x0, y0, x1, y1]) in [
            (&orig.y, &got.y, orig.width, orig.height, l),
            (&orig.u, &got.u, cw, chh, c),
            (&orig.v, &got.v, cw, chh, c),
        ] {
            for y in 0..rows {
                let (ro, rg) = (
                    &o[y * stride..(y + 1) * stride],
                    &g[y * stride..(y + 1) * stride],
                );
                if (y0..y1).contains(&y) {
                    // A box of one sample is its own mean and blur.
                    if (x1 - x0) * (y1 - y0) > 1 {
                        assert_ne!(ro[x0..x1], rg[x0..x1], "{what}: row {y} survived");
                    }
                    assert_eq!(
                        ro[..x0],
                        rg[..x0],
                        "{what}: row {y} touched left of the box"
                    );
                    assert_eq!(
                        ro[x1..],
                        rg[x1..],
                        "{what}: row {y} touched right of the box"
                    );
                } else {
                    assert_eq!(ro, rg, "{what}: row {y} outside the box touched");
                }
            }
        }
    }

    #[test]
    fn every_style_changes_every_row_of_the_region_and_nothing_else() {
        let orig = noise_frame(301, 203, 11);
        let regions = [
            // (region, the box it must become)
            (bbox(40.3, 21.7, 151.2, 120.9), [40.0, 20.0, 152.0, 122.0]),
            (bbox(-30.0, 150.0, 80.5, 260.0), [0.0, 150.0, 82.0, 203.0]),
            (bbox(250.0, -9.0, 400.0, 60.0), [250.0, 0.0, 301.0, 60.0]),
            (bbox(101.0, 50.0, 104.0, 51.0), [100.0, 50.0, 104.0, 52.0]),
            (None, [0.0, 0.0, 301.0, 203.0]),
        ];
        for style in STYLES {
            for (region, want) in regions {
                let mut f = orig.clone();
                let b = obscure_styled(&mut f, region, style).unwrap();
                assert_eq!([b.x0, b.y0, b.x1, b.y1], want, "{style:?} {region:?}");
                check_changes(&orig, &f, b, &format!("{style:?} {region:?}"));
            }
        }
    }

    #[test]
    fn regions_outside_the_frame_change_nothing() {
        let orig = noise_frame(64, 48, 12);
        for style in STYLES {
            for region in [
                bbox(64.0, 0.0, 100.0, 40.0),
                bbox(-50.0, 10.0, -0.5, 40.0),
                bbox(10.0, -30.0, 40.0, -1.0),
                bbox(10.0, 47.5, 40.0, 90.0),
            ] {
                let mut f = orig.clone();
                assert_eq!(obscure_styled(&mut f, region, style), None, "{style:?}");
                assert_eq!(f, orig, "{style:?} {region:?}");
            }
            // A frame whose planes do not match its size is refused, not indexed out of bounds.
            let mut bad = orig.clone();
            bad.v.pop();
            assert_eq!(obscure_styled(&mut bad, None, style), None);
        }
    }

    #[test]
    fn tiny_regions_and_frames() {
        let orig = noise_frame(33, 21, 13);
        for style in STYLES {
            // 1×1 and 2×2 regions grow to one 2×2 chroma block; one at the odd right edge stays 1 wide.
            for (region, want) in [
                (bbox(7.2, 7.2, 7.8, 7.8), [6.0, 6.0, 8.0, 8.0]),
                (bbox(8.0, 4.0, 10.0, 6.0), [8.0, 4.0, 10.0, 6.0]),
                (bbox(32.0, 20.0, 33.0, 21.0), [32.0, 20.0, 33.0, 21.0]),
            ] {
                let mut f = orig.clone();
                let b = obscure_styled(&mut f, region, style).unwrap();
                assert_eq!([b.x0, b.y0, b.x1, b.y1], want, "{style:?}");
                check_changes(&orig, &f, b, &format!("{style:?} {region:?}"));
            }
            // Tiny frames: the whole frame, no panic; a single pixel keeps its value.
            for (w, h) in [(1, 1), (2, 1), (1, 3), (2, 2), (3, 3)] {
                let o = noise_frame(w, h, 14);
                let mut f = o.clone();
                let b = obscure_styled(&mut f, None, style).unwrap();
                assert_eq!([b.x0, b.y0, b.x1, b.y1], [0.0, 0.0, w as f64, h as f64]);
                if w * h == 1 {
                    assert_eq!(f, o);
                }
            }
        }
    }

    #[test]
    fn none_and_non_finite_regions_mean_the_whole_frame() {
        let orig = noise_frame(90, 61, 15);
        for style in STYLES {
            for region in [
                None,
                bbox(f64::NAN, 0.0, 5.0, 5.0),
                bbox(0.0, 0.0, f64::INFINITY, 5.0),
            ] {
                let mut f = orig.clone();
                let b = obscure_styled(&mut f, region, style).unwrap();
                assert_eq!([b.x0, b.y0, b.x1, b.y1], [0.0, 0.0, 90.0, 61.0]);
                check_changes(&orig, &f, b, &format!("{style:?} {region:?}"));
            }
        }
        // `obscure` is the fill.
        let (mut a, mut b) = (orig.clone(), orig.clone());
        let r = bbox(10.5, 3.0, 70.0, 44.4);
        assert_eq!(
            obscure(&mut a, r),
            obscure_styled(&mut b, r, ObscureStyle::Fill)
        );
        assert_eq!(a, b);
        assert_eq!(ObscureStyle::default(), ObscureStyle::Fill);
    }

    /// The mosaic against block means computed here pixel by pixel: the block of a pixel is its offset
    /// from the box's corner divided by the side, and every pixel must equal the rounded mean of the
    /// original pixels of its block.
    #[test]
    fn pixelate_blocks_are_their_exact_means() {
        // (frame, region, expected luma block side): the minimum side, a larger one, one rounded up
        // to even (66 / 6 = 11 -> 12), and a whole odd-sized frame.
        for (w, h, region, side) in [
            (40, 30, None, 8),
            (130, 110, bbox(4.0, 6.0, 124.0, 106.0), 16),
            (101, 90, bbox(20.0, 10.0, 100.0, 76.0), 12),
            (37, 23, None, 8),
        ] {
            let orig = noise_frame(w, h, 16);
            let mut f = orig.clone();
            let b = obscure_styled(&mut f, region, ObscureStyle::Pixelate).unwrap();
            let (l, c) = boxes(b);
            let cw = orig.chroma_width();
            for (o, g, stride, [x0, y0, x1, y1], s) in [
                (&orig.y, &f.y, w, l, side),
                (&orig.u, &f.u, cw, c, side / 2),
                (&orig.v, &f.v, cw, c, side / 2),
            ] {
                let (nbx, nby) = ((x1 - x0).div_ceil(s), (y1 - y0).div_ceil(s));
                let mut sums = vec![(0u64, 0u64); nbx * nby];
                for y in y0..y1 {
                    for x in x0..x1 {
                        let e = &mut sums[(y - y0) / s * nbx + (x - x0) / s];
                        e.0 += o[y * stride + x] as u64;
                        e.1 += 1;
                    }
                }
                for y in y0..y1 {
                    for x in x0..x1 {
                        let (sum, n) = sums[(y - y0) / s * nbx + (x - x0) / s];
                        let mean = ((sum + n / 2) / n) as u8;
                        assert_eq!(g[y * stride + x], mean, "{w}x{h} {region:?} at {x},{y}");
                    }
                }
            }
        }
    }

    #[test]
    fn blur_flattens_a_checkerboard() {
        let variance = |p: &[u8], stride: usize, [x0, y0, x1, y1]: [usize; 4]| {
            let vals: Vec<f64> = (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| p[y * stride + x] as f64))
                .collect();
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            vals.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / vals.len() as f64
        };
        for cell in [1, 4, 8] {
            let (w, h) = (200, 160);
            let mut orig = Yuv420::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    orig.y[y * w + x] = if (x / cell + y / cell) % 2 == 0 {
                        16
                    } else {
                        235
                    };
                }
            }
            let cw = orig.chroma_width();
            for y in 0..orig.chroma_height() {
                for x in 0..cw {
                    let even = (x / cell + y / cell) % 2 == 0;
                    orig.u[y * cw + x] = if even { 40 } else { 210 };
                    orig.v[y * cw + x] = if even { 200 } else { 60 };
                }
            }
            let mut f = orig.clone();
            let b =
                obscure_styled(&mut f, bbox(30.0, 20.0, 150.0, 140.0), ObscureStyle::Blur).unwrap();
            check_changes(&orig, &f, b, "blur");
            let (l, c) = boxes(b);
            for (what, before, after) in [
                ("luma", variance(&orig.y, w, l), variance(&f.y, w, l)),
                ("chroma", variance(&orig.u, cw, c), variance(&f.u, cw, c)),
            ] {
                assert!(
                    after < 0.1 * before,
                    "cell {cell} {what}: {before} -> {after}"
                );
            }
        }
    }

    /// The blur against a direct computation: each pass sums the clamped window of every sample and
    /// rounds, columns three times, then rows three times.
    #[test]
    fn blur_matches_a_direct_computation() {
        let pass = |p: &[u8], w: usize, h: usize, r: usize, vertical: bool| -> Vec<u8> {
            let d = 2 * r + 1;
            let mut out = vec![0u8; w * h];
            for y in 0..h {
                for x in 0..w {
                    let sum: usize = (-(r as i64)..=r as i64)
                        .map(|k| {
                            let (xx, yy) = if vertical {
                                (x as i64, (y as i64 + k).clamp(0, h as i64 - 1))
                            } else {
                                ((x as i64 + k).clamp(0, w as i64 - 1), y as i64)
                            };
                            p[yy as usize * w + xx as usize] as usize
                        })
                        .sum();
                    out[y * w + x] = ((sum + d / 2) / d) as u8;
                }
            }
            out
        };
        let orig = noise_frame(75, 58, 18);
        // A region with a radius above the minimum (the box is 72×58: 58 / 5 = 11), and one at it.
        for (region, r) in [
            (bbox(3.0, 1.0, 73.0, 57.0), 11),
            (bbox(10.0, 20.0, 31.0, 31.0), 8),
        ] {
            let mut f = orig.clone();
            let b = obscure_styled(&mut f, region, ObscureStyle::Blur).unwrap();
            let (l, c) = boxes(b);
            assert_eq!(r, ((l[2] - l[0]).min(l[3] - l[1]) / 5).max(8));
            let cw = orig.chroma_width();
            for (o, g, stride, [x0, y0, x1, y1], r) in [
                (&orig.y, &f.y, orig.width, l, r),
                (&orig.u, &f.u, cw, c, r.div_ceil(2)),
                (&orig.v, &f.v, cw, c, r.div_ceil(2)),
            ] {
                let (w, h) = (x1 - x0, y1 - y0);
                let crop = |p: &[u8]| -> Vec<u8> {
                    (y0..y1)
                        .flat_map(|y| p[y * stride + x0..y * stride + x1].to_vec())
                        .collect()
                };
                let mut want = crop(o);
                for vertical in [true, true, true, false, false, false] {
                    want = pass(&want, w, h, r, vertical);
                }
                let got = crop(g);
                let bad = got.iter().zip(&want).filter(|(a, b)| a != b).count();
                assert_eq!(
                    bad,
                    0,
                    "{region:?} r {r}: {bad} of {} samples differ",
                    want.len()
                );
            }
        }
    }

    /// A region so large that its sums need 32 bits (radius 132): flat stays flat, noise is gone.
    #[test]
    fn blur_of_a_large_region() {
        let mut flat = Yuv420::new(700, 660);
        flat.y.fill(77);
        let want = flat.clone();
        obscure_styled(&mut flat, None, ObscureStyle::Blur).unwrap();
        assert_eq!(flat, want);
        let orig = noise_frame(700, 660, 21);
        let mut f = orig.clone();
        let b = obscure_styled(&mut f, None, ObscureStyle::Blur).unwrap();
        check_changes(&orig, &f, b, "large blur");
        let variance = |p: &[u8]| {
            let m = p.iter().map(|&v| v as f64).sum::<f64>() / p.len() as f64;
            p.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / p.len() as f64
        };
        let (before, after) = (variance(&orig.y), variance(&f.y));
        assert!(after < 0.01 * before, "{before} -> {after}");
    }
}
