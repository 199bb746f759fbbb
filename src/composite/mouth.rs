//! The mouth interior (as in the paper; see docs/ARCHITECTURE.md, 'Compositing'): the teeth and
//! tongue are not in the target's neutral photo, so the mouth triangles are drawn from the source
//! instead, either the frame being rendered (copied out first, since the face drawn over it may
//! overlap the source's mouth) or another image such as a held frame.

use super::even_box;
use super::warp::{Source, View};
use crate::frame::Yuv420;
use crate::geometry::{BBox, Mesh};
use crate::Point;

/// Where the mouth interior is taken from.
#[derive(Debug, Clone, Copy)]
pub enum MouthSource<'a> {
    /// From the target photo, like the rest of the face.
    None,
    /// From the frame being rendered, before it is overwritten, at these (source) landmarks.
    SameFrame(&'a [Point]),
    /// From another image at these landmarks (e.g. a held frame).
    Image(&'a Yuv420, &'a [Point]),
}

/// The source of the mouth triangles (drawn as they are: no colour map, no ΔY), or None for the
/// photo's mouth: when `mouth` is [`MouthSource::None`], its landmarks are too few (under
/// `min_points`) or not finite, its image is unusable, or the mouth misses the frame. For
/// [`MouthSource::SameFrame`] the mouth's box is copied out of `frame` into `copy`.
pub(super) fn select<'a>(
    frame: &Yuv420,
    mouth: MouthSource<'a>,
    mesh: &Mesh,
    min_points: usize,
    copy: &'a mut Yuv420,
) -> Option<Source<'a>> {
    let (view, points) = match mouth {
        MouthSource::None => return None,
        MouthSource::SameFrame(p) | MouthSource::Image(_, p)
            if p.len() < min_points || !p.iter().all(|q| q[0].is_finite() && q[1].is_finite()) =>
        {
            return None
        }
        MouthSource::SameFrame(p) => {
            let (ox, oy) = copy_mouth_region(frame, p, mesh, copy)?;
            (View::of(copy, ox, oy), p)
        }
        MouthSource::Image(img, p) => (View::checked(img, 0, 0)?, p),
    };
    Some(Source {
        view,
        points,
        gain: [1.0; 3],
        bias: [0.0; 3],
    })
}

/// Copies the bounding box of the mouth triangles of `pts` (plus a bilinear margin, even-aligned) out
/// of the frame into `copy`; returns the box's origin, or None when it misses the frame.
fn copy_mouth_region(
    frame: &Yuv420,
    pts: &[Point],
    mesh: &Mesh,
    copy: &mut Yuv420,
) -> Option<(usize, usize)> {
    let mut b: Option<BBox> = None;
    for (t, _) in mesh.triangles.iter().zip(&mesh.mouth).filter(|(_, m)| **m) {
        let tb = BBox::of(&[pts[t[0]], pts[t[1]], pts[t[2]]])?;
        b = Some(b.map_or(tb, |b| b.union(&tb)));
    }
    let b = b?;
    let (fw, fh) = (frame.width, frame.height);
    let [x0, y0, x1, y1] = even_box(&b, 2.0, 3.0, fw, fh)?;
    let (w, h) = (x1 - x0, y1 - y0);
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    copy.width = w;
    copy.height = h;
    // resize keeps the allocation once it is large enough.
    copy.y.resize(w * h, 0);
    copy.u.resize(cw * ch, 0);
    copy.v.resize(cw * ch, 0);
    for y in 0..h {
        let src = (y0 + y) * fw + x0;
        copy.y[y * w..(y + 1) * w].copy_from_slice(&frame.y[src..src + w]);
    }
    let fcw = frame.chroma_width();
    for y in 0..ch {
        let src = (y0 / 2 + y) * fcw + x0 / 2;
        copy.u[y * cw..(y + 1) * cw].copy_from_slice(&frame.u[src..src + cw]);
        copy.v[y * cw..(y + 1) * cw].copy_from_slice(&frame.v[src..src + cw]);
    }
    Some((x0, y0))
}

#[cfg(test)]
mod tests {
    use super::super::tests::{inside, raw, setup};
    use super::*;
    use crate::appearance::testutil::LIPS;
    use crate::composite::CompositeOptions;

    #[test]
    fn mouth_comes_from_the_source() {
        let mut s = setup(CompositeOptions {
            mouth_from_source: true,
            ..raw()
        });
        // The frame: a linear ramp, so that the translated mouth is predictable exactly.
        let mut frame = Yuv420::new(160, 160);
        for y in 0..160 {
            for x in 0..160 {
                frame.y[y * 160 + x] = (20 + x + y / 2) as u8;
            }
        }
        frame.u.fill(60);
        let orig = frame.clone();
        let n = s.neutral.clone();
        // The source's mouth is 5 px right and 3 px down of the output's: overlapping the output face,
        // so it must be read before the face is drawn.
        let src: Vec<Point> = n.iter().map(|p| [p[0] + 5.0, p[1] + 3.0]).collect();
        s.comp
            .render(&mut frame, None, &n, None, MouthSource::SameFrame(&src))
            .unwrap();
        let lips = &n[LIPS];
        let mut count = 0;
        for y in 0..160 {
            for x in 0..160 {
                if inside(lips, [x as f64, y as f64], 0.5) {
                    assert_eq!(
                        frame.y[y * 160 + x],
                        orig.y[(y + 3) * 160 + x + 5],
                        "{x},{y}"
                    );
                    count += 1;
                } else if inside(&n[..24], [x as f64, y as f64], 0.5)
                    && !inside(lips, [x as f64, y as f64], -1.5)
                {
                    assert!((frame.y[y * 160 + x] as i32 - s.tex.y[y * 160 + x] as i32).abs() <= 1);
                }
            }
        }
        assert!(count > 100, "{count}");
        let chroma_in = (0..80 * 80).filter(|&i| {
            inside(
                lips,
                [(i % 80 * 2) as f64 + 0.5, (i / 80 * 2) as f64 + 0.5],
                1.0,
            )
        });
        assert!(chroma_in.clone().count() > 20);
        assert!(chroma_in.into_iter().all(|i| frame.u[i] == 60));

        // From another image.
        let mut other = Yuv420::new(160, 160);
        other.y.fill(222);
        let mut frame = orig.clone();
        s.comp
            .render(&mut frame, None, &n, None, MouthSource::Image(&other, &src))
            .unwrap();
        let c = crate::geometry::centroid(lips);
        assert_eq!(
            frame.y[c[1].round() as usize * 160 + c[0].round() as usize],
            222
        );
    }
}
