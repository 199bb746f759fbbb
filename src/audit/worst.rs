//! The pictures of the worst output faces, for `--sheet`. While scanning, the audit keeps the faces
//! that rank worst against the identity known so far (leaks first, then the closest to their
//! source); at the end they are ranked again against the final identity.

use std::collections::HashMap;

use image::RgbImage;

use super::judge::FaceFrame;
use super::report::{identities, to_source};
use crate::frame::{ColorSpec, Yuv420};
use crate::geometry::BBox;
use crate::recognize::{distance, Embedding};

/// The side of a kept picture.
pub const PICTURE: u32 = 160;

/// A picture of an output face.
#[derive(Debug, Clone)]
pub struct Kept {
    pub frame: u64,
    pub id: i64,
    /// The output around the face (the original's landmark box grown 1.6 times), square.
    pub picture: RgbImage,
    rank: (bool, f64),
}

/// Whether rank `p` is worse (to be shown first) than `q`: leaks first, then closer to the source.
fn worse(p: (bool, f64), q: (bool, f64)) -> bool {
    p.0 && !q.0 || p.0 == q.0 && p.1 < q.1
}

/// Keeps the pictures of the `keep` faces that rank worst so far.
#[derive(Debug, Default)]
pub struct Worst {
    keep: usize,
    kept: Vec<Kept>,
    /// Per face id: the sum and count of its original embeddings so far.
    identity: HashMap<i64, ([f64; 128], usize)>,
}

impl Worst {
    pub fn new(keep: usize) -> Worst {
        Worst {
            keep,
            ..Worst::default()
        }
    }

    /// Adds an original embedding of face `id` to its identity so far.
    pub fn identity(&mut self, id: i64, e: &Embedding) {
        let (sum, n) = self.identity.entry(id).or_insert(([0.0; 128], 0));
        sum.iter_mut().zip(e).for_each(|(s, v)| *s += *v as f64);
        *n += 1;
    }

    /// Considers `record`, whose output frame is `image`.
    pub fn consider(&mut self, record: &FaceFrame, image: &Yuv420, color: ColorSpec) {
        if self.keep == 0 {
            return;
        }
        let d = match (self.identity.get(&record.id), &record.output_embedding) {
            (Some((sum, n)), Some(e)) => {
                let mut m = [0.0f32; 128];
                m.iter_mut()
                    .zip(sum)
                    .for_each(|(o, s)| *o = (s / *n as f64) as f32);
                distance(&m, e)
            }
            _ => f64::INFINITY,
        };
        let rank = (record.leaked(), d);
        let best = (0..self.kept.len()).reduce(|i, j| {
            if worse(self.kept[i].rank, self.kept[j].rank) {
                j
            } else {
                i
            }
        });
        let slot = match best {
            _ if self.kept.len() < self.keep => None,
            Some(i) if worse(rank, self.kept[i].rank) => Some(i),
            _ => return,
        };
        let Some(picture) = picture(record, image, color) else {
            return;
        };
        let k = Kept {
            frame: record.frame,
            id: record.id,
            picture,
            rank,
        };
        match slot {
            Some(i) => self.kept[i] = k,
            None => self.kept.push(k),
        }
    }

    /// The `n` worst pictures against the final identities, worst first.
    pub fn finish(self, faces: &[FaceFrame], n: usize) -> Vec<Kept> {
        let ids = identities(faces);
        let mut scored: Vec<((bool, f64), Kept)> = self
            .kept
            .into_iter()
            .map(|k| {
                let f = faces.iter().find(|f| f.frame == k.frame && f.id == k.id);
                let rank = (
                    f.is_some_and(|f| f.leaked()),
                    f.and_then(|f| to_source(f, &ids)).unwrap_or(f64::INFINITY),
                );
                (rank, k)
            })
            .collect();
        scored.sort_by(|a, b| {
            b.0 .0
                .cmp(&a.0 .0)
                .then(a.0 .1.total_cmp(&b.0 .1))
                .then(a.1.frame.cmp(&b.1.frame))
        });
        scored.into_iter().take(n).map(|(_, k)| k).collect()
    }
}

/// The output around the face, padded to a square where it leaves the frame.
fn picture(record: &FaceFrame, image: &Yuv420, color: ColorSpec) -> Option<RgbImage> {
    picture_at(image, color, &square_around(&BBox::of(&record.original)?))
}

/// The square a picture of the face in box `b` shows: its longer side grown 1.6 times.
pub fn square_around(b: &BBox) -> BBox {
    let side = b.width().max(b.height()) * 1.6;
    let [cx, cy] = b.center();
    BBox {
        x0: cx - side / 2.0,
        y0: cy - side / 2.0,
        x1: cx + side / 2.0,
        y1: cy + side / 2.0,
    }
}

/// `image` inside `square`, padded dark grey where it leaves the frame, [`PICTURE`] pixels a side.
pub fn picture_at(image: &Yuv420, color: ColorSpec, square: &BBox) -> Option<RgbImage> {
    let side = square.width();
    let (crop, x0, y0) = super::draw::rgb_crop(image, color, square)?;
    let s = side.ceil().max(2.0) as u32;
    let mut padded = RgbImage::from_pixel(s, s, image::Rgb([40, 40, 40]));
    let (dx, dy) = (x0 as f64 - square.x0, y0 as f64 - square.y0);
    image::imageops::overlay(&mut padded, &crop, dx.round() as i64, dy.round() as i64);
    Some(image::imageops::resize(
        &padded,
        PICTURE,
        PICTURE,
        image::imageops::FilterType::Triangle,
    ))
}
