//! Covering the path of a face that moved fast (`crate::track::motion`): in a frame that it passed
//! through, the box of its path is obscured, whatever was decided for the face there.

use crate::geometry::BBox;
use crate::privacy::{near, Cover, Decision, Rejection};

use super::composite::head;
use super::Frame;

/// Covers face `id` (its target `target`) at `rect` in `f`: a face drawn where `rect` is not (its
/// landmarks' centre farther from the path box's than a hold may be: `privacy::near`) is
/// obscured there and at `rect`; a face
/// obscured by boxes gets `rect` too; a face that `f` does not hold is obscured at `rect`.
pub(crate) fn cover(f: &mut Frame, id: i64, target: Option<usize>, rect: BBox) {
    let mut held = false;
    for slot in f.faces.iter_mut().filter(|s| s.id == id) {
        held = true;
        match &mut slot.decision {
            Decision::Obscure(Cover::Boxes(boxes), _) => {
                if !boxes.iter().any(|b| contains(b, &rect)) {
                    boxes.push(rect);
                }
            }
            Decision::Obscure(Cover::Frame, _) => {}
            d => {
                let Some(drawn) = d.shape().and_then(BBox::of) else {
                    continue;
                };
                // The path's box is centred on where the face is taken to be: drawn there (as near
                // as a hold must be to its face) or not drawn.
                if near(&drawn, &rect) {
                    continue;
                }
                tracing::debug!(
                    frame = f.index,
                    id,
                    ?drawn,
                    ?rect,
                    "drawn off its path: obscured"
                );
                slot.obscure_misplaced(vec![head(drawn), rect]);
            }
        }
    }
    if !held {
        f.push_face(
            id,
            target,
            Decision::Obscure(Cover::Boxes(vec![rect]), Rejection::Missing),
        );
    }
}

/// Whether `a` holds `b`.
fn contains(a: &BBox, b: &BBox) -> bool {
    a.x0 <= b.x0 && a.y0 <= b.y0 && a.x1 >= b.x1 && a.y1 >= b.y1
}

#[cfg(test)]
mod tests {
    use super::super::FaceStatus;
    use super::*;

    fn b(x: f64, y: f64, s: f64) -> BBox {
        BBox {
            x0: x,
            y0: y,
            x1: x + s,
            y1: y + s,
        }
    }

    fn square(x: f64, y: f64, s: f64) -> Vec<crate::Point> {
        (0..66)
            .map(|k| {
                let t = k as f64 / 65.0;
                [x + s * t, y + s * (1.0 - t) * t * 4.0]
            })
            .collect()
    }

    #[test]
    fn a_path_box_is_added_to_a_fill_and_a_face_drawn_elsewhere_is_obscured() {
        let decoded = crate::video::DecodedFrame {
            index: 5,
            pts: None,
            duration: None,
            image: crate::frame::Yuv420::new(1280, 720),
            passthrough: Vec::new(),
        };
        let mut f = Frame::reuse(None, decoded, None);
        f.push_face(
            0,
            Some(0),
            Decision::Obscure(Cover::Boxes(vec![b(0.0, 0.0, 50.0)]), Rejection::Missing),
        );
        f.push_face(1, Some(1), Decision::Replace(square(500.0, 100.0, 80.0)));
        f.push_face(2, Some(2), Decision::Replace(square(900.0, 100.0, 80.0)));
        cover(&mut f, 0, Some(0), b(300.0, 300.0, 60.0));
        // Drawn where the path is: kept. Drawn elsewhere: obscured, at both places.
        cover(&mut f, 1, Some(1), b(510.0, 110.0, 60.0));
        cover(&mut f, 2, Some(2), b(100.0, 400.0, 60.0));
        // Drawn half a face width from where the path puts it (inside its head box, as a hold of
        // a fast face is): obscured too.
        f.push_face(4, Some(3), Decision::Replace(square(500.0, 300.0, 80.0)));
        cover(&mut f, 4, Some(3), b(550.0, 310.0, 60.0));
        // Not in the frame: obscured at the path.
        cover(&mut f, 3, None, b(700.0, 500.0, 60.0));
        let boxes = |i: usize| match &f.faces[i].decision {
            Decision::Obscure(Cover::Boxes(v), _) => v.clone(),
            d => panic!("face {i}: {d:?}"),
        };
        assert_eq!(boxes(0), vec![b(0.0, 0.0, 50.0), b(300.0, 300.0, 60.0)]);
        assert!(matches!(f.faces[1].decision, Decision::Replace(_)));
        assert_eq!(boxes(2).len(), 2);
        assert_eq!(boxes(2)[1], b(100.0, 400.0, 60.0));
        assert_eq!(f.faces[2].status, FaceStatus::Obscured);
        assert_eq!(boxes(3).len(), 2);
        assert_eq!((f.faces[4].id, boxes(4)), (3, vec![b(700.0, 500.0, 60.0)]));
    }
}
