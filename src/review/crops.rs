//! The pictures of the contact sheet: the frames nearest re-identification (the audit's worst) and
//! the frames in which the run held a face or its verifier caught one, cut from the output (and, with
//! `--show-original`, from the original at the same place) in one more decode of each video.
//!
//! Each tile is a PNG of its own with its frame and square in `data-` attributes, so that a reader (or
//! a test) can cut the same square from the original and compare.

use image::RgbImage;

use super::runlog::{FramesLog, Status};
use super::ReviewError;
use crate::audit::report::kept_figures;
use crate::audit::worst::{picture_at, square_around};
use crate::audit::{Audit, SAME_PERSON};
use crate::geometry::BBox;
use crate::video::Decoder;

/// Held and caught frames shown, at most, each.
const EACH_KIND: usize = 4;

/// Why a tile is on the sheet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Why {
    /// Among the output faces nearest their person (to the recognizer).
    Nearest {
        reidentified: bool,
        leaked: bool,
    },
    Held,
    Caught,
}

/// One tile: where it was cut, why, and the pictures.
#[derive(Debug, Clone)]
pub struct Tile {
    /// 0-based.
    pub frame: u64,
    /// The audit's face id (nearest) or the run's (held), none for a catch.
    pub face: Option<i64>,
    pub square: BBox,
    pub why: Why,
    /// The recognizer's distance of the output face to the person, when measured.
    pub distance: Option<f64>,
    pub output: Option<RgbImage>,
    pub original: Option<RgbImage>,
}

/// The tiles to show: the audit's worst faces, then up to [`EACH_KIND`] held and caught frames of the
/// log, spread over the video.
pub fn choose(audit: &Audit, log: Option<&FramesLog>) -> Vec<Tile> {
    let mut tiles: Vec<Tile> = audit
        .worst
        .iter()
        .filter_map(|k| {
            let f = audit
                .faces
                .iter()
                .find(|f| f.frame == k.frame && f.id == k.id)?;
            let (d, leaked) = kept_figures(k, &audit.faces);
            Some(Tile {
                frame: k.frame,
                face: Some(k.id),
                square: square_around(&BBox::of(&f.original)?),
                why: Why::Nearest {
                    reidentified: d.is_some_and(|d| d < SAME_PERSON),
                    leaked,
                },
                distance: d,
                output: None,
                original: None,
            })
        })
        .collect();
    let last = audit.report.frames_original;
    for (status, why) in [(Status::Held, Why::Held), (Status::Caught, Why::Caught)] {
        let rows: Vec<_> = log
            .into_iter()
            .flat_map(|l| &l.rows)
            .filter(|r| r.status == status && r.frame >= 1 && r.frame <= last)
            .filter_map(|r| Some((r, r.bbox?)))
            .collect();
        let step = rows.len().div_ceil(EACH_KIND).max(1);
        for (r, b) in rows.iter().step_by(step) {
            tiles.push(Tile {
                frame: r.frame - 1,
                face: r.face,
                square: square_around(b),
                why,
                distance: None,
                output: None,
                original: None,
            });
        }
    }
    tiles
}

/// Cuts each tile's square from the frames of the video at `path`; `original` says which picture
/// of the tile it fills.
pub fn cut(path: &str, tiles: &mut [Tile], original: bool) -> Result<(), ReviewError> {
    let Some(last) = tiles.iter().map(|t| t.frame).max() else {
        return Ok(());
    };
    let err = |e: crate::video::VideoError| ReviewError::Video {
        path: path.to_string(),
        message: e.to_string(),
    };
    let mut video = Decoder::open(path, None).map_err(err)?;
    let color = video.info().color;
    let mut recycled = None;
    while let Some(f) = video.next_frame(recycled.take()).map_err(err)? {
        for t in tiles.iter_mut().filter(|t| t.frame == f.index) {
            let pic = picture_at(&f.image, color, &t.square);
            if original {
                t.original = pic;
            } else {
                t.output = pic;
            }
        }
        if f.index >= last {
            break;
        }
        recycled = Some(f.image);
    }
    Ok(())
}
