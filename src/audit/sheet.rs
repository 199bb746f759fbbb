//! `--sheet`: a contact sheet of the worst output frames: faces that leak first, then the output
//! faces closest to their source's identity. Each tile is the de-identified output around the face
//! (never the original: the sheet may be shared with the video), captioned with the frame (1-based),
//! the face id, its distance to the source identity, and RE-ID or LEAK in red when it fails.
//!
//! While scanning, the audit keeps pictures of the faces that rank worst against the identity known
//! so far (twice as many as shown, at least 16); at the end they are ranked again against the final
//! identity.

use std::path::Path;

use image::{Rgb, RgbImage};

use super::draw::{fill, frame, text};
use super::report::kept_figures;
use super::scan::Audit;
use super::AuditError;
use crate::recognize::SAME_PERSON;

const TILE: u32 = 160;
const CAPTION: u32 = 30;
const PAD: u32 = 8;
const HEAD: u32 = 30;
const COLUMNS: usize = 4;
const BG: Rgb<u8> = Rgb([245, 245, 245]);
const INK: Rgb<u8> = Rgb([20, 20, 20]);
const BAD: Rgb<u8> = Rgb([210, 20, 20]);
const OK: Rgb<u8> = Rgb([30, 140, 50]);

/// The sheet of `audit.worst`.
pub fn render(audit: &Audit) -> RgbImage {
    let n = audit.worst.len().max(1);
    let cols = n.min(COLUMNS) as u32;
    let rows = n.div_ceil(COLUMNS) as u32;
    let (w, h) = (
        PAD + cols * (TILE + PAD),
        HEAD + PAD + rows * (TILE + CAPTION + PAD),
    );
    let mut img = RgbImage::from_pixel(w.max(560), h, BG);
    let title = format!(
        "fat audit: worst frames (leaks, then closest to the source; re-identified below {SAME_PERSON})"
    );
    text(&mut img, PAD as i64, 10, &title, 1, INK);
    if audit.worst.is_empty() {
        text(
            &mut img,
            PAD as i64,
            (HEAD + PAD) as i64,
            "no output face to show",
            1,
            INK,
        );
    }
    for (i, k) in audit.worst.iter().enumerate() {
        let (c, r) = ((i % COLUMNS) as u32, (i / COLUMNS) as u32);
        let x = (PAD + c * (TILE + PAD)) as i64;
        let y = (HEAD + PAD + r * (TILE + CAPTION + PAD)) as i64;
        image::imageops::overlay(&mut img, &k.picture, x, y);
        let (d, leaked) = kept_figures(k, &audit.faces);
        let reid = d.is_some_and(|d| d < SAME_PERSON);
        let colour = if leaked || reid { BAD } else { OK };
        frame(
            &mut img,
            x - 2,
            y - 2,
            x + TILE as i64 + 2,
            y + TILE as i64 + 2,
            2,
            colour,
        );
        let first = format!("frame {} face {}", k.frame + 1, k.id);
        text(&mut img, x, y + TILE as i64 + 6, &first, 1, INK);
        let second = match d {
            Some(d) => format!("d {d:.3}"),
            None => "d -".into(),
        };
        text(&mut img, x, y + TILE as i64 + 18, &second, 1, INK);
        let flag = match (leaked, reid) {
            (true, _) => "LEAK",
            (false, true) => "RE-ID",
            _ => "",
        };
        if !flag.is_empty() {
            fill(
                &mut img,
                x + 80,
                y + TILE as i64 + 16,
                x + 84 + 8 * flag.len() as i64,
                y + TILE as i64 + 27,
                BG,
            );
            text(&mut img, x + 82, y + TILE as i64 + 18, flag, 1, BAD);
        }
    }
    img
}

/// Writes the sheet of `audit` as a PNG at `path`.
pub fn write(audit: &Audit, path: &Path) -> Result<(), AuditError> {
    crate::outfile::save_image(path, &render(audit), &[]).map_err(|e| AuditError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
