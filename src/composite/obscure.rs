//! Obscuring (DESIGN §8, privacy fails closed): a face that cannot be replaced is still hidden, in
//! its region or, when that is unknown, in the whole frame, by a flat fill of the frame's YUV 4:2:0
//! planes on a box widened to whole 2×2 chroma blocks.

use super::meets;
use crate::frame::Yuv420;
use crate::geometry::BBox;

/// Fills `region` of the frame (None, or a region that is not finite: the whole frame), clipped to
/// the frame and widened to even coordinates, with the mean luma and chroma of that region: a flat
/// fill, so nothing of the face (no edge, no texture, no coarse layout as a mosaic would keep) survives.
/// Returns the filled box (None when the region misses the frame).
pub fn obscure(frame: &mut Yuv420, region: Option<BBox>) -> Option<BBox> {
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
    let (x0, y0, x1, y1) = match (region, finite) {
        (Some(_), Some(b)) if !meets(&b, fw, fh) => return None,
        (Some(_), Some(b)) => (
            (b.x0.floor().clamp(0.0, fw as f64) as usize) & !1,
            (b.y0.floor().clamp(0.0, fh as f64) as usize) & !1,
            (b.x1.ceil().clamp(0.0, fw as f64) as usize)
                .next_multiple_of(2)
                .min(fw),
            (b.y1.ceil().clamp(0.0, fh as f64) as usize)
                .next_multiple_of(2)
                .min(fh),
        ),
        // Fail closed: an unusable region means the whole frame.
        _ => (0, 0, fw, fh),
    };
    if x0 >= x1 || y0 >= y1 {
        return None;
    }
    fill_mean(&mut frame.y, fw, x0, y0, x1, y1);
    let (cx0, cy0, cx1, cy1) = (x0 / 2, y0 / 2, x1.div_ceil(2), y1.div_ceil(2));
    fill_mean(&mut frame.u, cw, cx0, cy0, cx1, cy1);
    fill_mean(&mut frame.v, cw, cx0, cy0, cx1, cy1);
    Some(BBox {
        x0: x0 as f64,
        y0: y0 as f64,
        x1: x1 as f64,
        y1: y1 as f64,
    })
}

fn fill_mean(p: &mut [u8], stride: usize, x0: usize, y0: usize, x1: usize, y1: usize) {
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

// TEMPORARY stub until the composite split lands (helper branch `composite`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ObscureStyle {
    #[default]
    Fill,
    Pixelate,
    Blur,
}

pub fn obscure_styled(
    frame: &mut Yuv420,
    region: Option<BBox>,
    _style: ObscureStyle,
) -> Option<BBox> {
    obscure(frame, region)
}

#[cfg(test)]
mod tests {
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
}
