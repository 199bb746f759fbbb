//! Contact sheets to look at, not tests (these were `#[ignore]`d tests that only wrote images;
//! issue 21): the synthetic renderer's faces and expressions, and faces normalized onto the
//! template by the dataset loader.
//!
//! `cargo run --release --example contact_sheets [DIR]` writes into DIR (default /tmp):
//! - `synth_sheet.png`: 8 identities × 4 expressions (rest; smile; brows up, mouth open; frown
//!   with a blink), and a column of frames of a synthetic clip;
//! - `synth_big.png`: a 640×480 target photo with its landmarks in green;
//! - `synth_old.png`: close-ups of an old face (the deepest expression lines) in the 4 expressions;
//! - `dataset_sheet.png`: 3 subjects of a tiny synthetic CK+ set (and of the London set, when
//!   ../shared/data/london is there), each its neutral and three expressive samples on the template.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use fat::appearance::template::GrayF32;
use fat::synth::dataset::{write_ck_dataset_with, CkSpec};
use fat::synth::{clip, render, target_photo, ClipSpec, Expression, Identity, Pose};

fn ident(seed: u64) -> Identity {
    Identity::random(&mut ChaCha8Rng::seed_from_u64(seed))
}

fn synth_sheets(out: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let (cw, ch) = (200u32, 200u32);
    let exprs = [
        Expression::default(),
        Expression {
            smile: 1.0,
            jaw_open: 0.3,
            ..Default::default()
        },
        Expression {
            brow_raise: 1.0,
            jaw_open: 0.8,
            ..Default::default()
        },
        Expression {
            frown: 1.0,
            blink: 1.0,
            ..Default::default()
        },
    ];
    let n_id = 8u32;
    let mut sheet = image::RgbImage::new(cw * (exprs.len() as u32 + 1), ch * n_id);
    for i in 0..n_id {
        let id = ident(i as u64 + 10);
        for (j, ex) in exprs.iter().enumerate() {
            let img = render(&id, ex, &Pose::framing(cw, ch), cw, ch);
            image::imageops::replace(&mut sheet, &img, (j as u32 * cw) as i64, (i * ch) as i64);
        }
    }
    let spec = ClipSpec {
        width: cw,
        height: ch,
        frames: 100,
        fps: 25.0,
        seed: 1,
    };
    for (k, (img, _)) in clip(&spec).step_by(13).take(n_id as usize).enumerate() {
        image::imageops::replace(
            &mut sheet,
            &img,
            (exprs.len() as u32 * cw) as i64,
            (k as u32 * ch) as i64,
        );
    }
    sheet.save(out.join("synth_sheet.png"))?;
    let (mut big, p) = target_photo(4, 640, 480);
    for q in p {
        if q[0] >= 0.0 && q[1] >= 0.0 && (q[0] as u32) < 640 && (q[1] as u32) < 480 {
            big.put_pixel(
                q[0].round() as u32,
                q[1].round() as u32,
                image::Rgb([0, 255, 0]),
            );
        }
    }
    big.save(out.join("synth_big.png"))?;
    let old = (0..200)
        .map(ident)
        .find(|id| id.wrinkle > 0.85)
        .ok_or("no old identity among the first 200 seeds")?;
    let pose = Pose::framing(640, 480);
    let mut row = image::RgbImage::new(4 * 300, 340);
    for (j, ex) in exprs.iter().enumerate() {
        let img = render(&old, ex, &pose, 640, 480);
        let crop = image::imageops::crop_imm(&img, 170, 40, 300, 340).to_image();
        image::imageops::replace(&mut row, &crop, (j * 300) as i64, 0);
    }
    row.save(out.join("synth_old.png"))?;
    Ok(())
}

fn dataset_sheet(out: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let dir = tempfile::tempdir()?;
    let spec = CkSpec {
        subjects: 3,
        seed: 7,
        width: 320,
        height: 245,
        sequences: (2, 2),
        frames: (4, 4),
        colour_fraction: 0.5,
    };
    write_ck_dataset_with(dir.path(), &spec, false)?;
    let mut sets = vec![fat::model::data::load(dir.path(), 100, false)?];
    let london = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/london");
    if london.join("manifest.csv").exists() {
        sets.push(fat::model::data::load(&london, 100, false)?);
    } else {
        eprintln!(
            "{}: not there; the sheet has the synthetic set only",
            london.display()
        );
    }
    let mut tiles: Vec<(usize, usize, Vec<f32>)> = Vec::new();
    for ds in &sets {
        let (w, h) = (ds.template.width, ds.template.height);
        for s in ds.subjects.iter().take(3) {
            let mut row = vec![&s.neutral_appearance];
            row.extend(s.samples.iter().rev().take(3).map(|x| &x.appearance));
            for a in row {
                let mut img = GrayF32::new(w, h);
                ds.template.to_image(a, &mut img);
                tiles.push((w, h, img.data));
            }
        }
    }
    let (tw, th) = (
        tiles.iter().map(|t| t.0).max().unwrap_or(1),
        tiles.iter().map(|t| t.1).max().unwrap_or(1),
    );
    let cols = 4;
    let rows = tiles.len().div_ceil(cols);
    let mut sheet = image::GrayImage::new((tw * cols) as u32, (th * rows) as u32);
    for (k, (w, h, data)) in tiles.iter().enumerate() {
        let (ox, oy) = ((k % cols) * tw, (k / cols) * th);
        for y in 0..*h {
            for x in 0..*w {
                let v = data[y * w + x].clamp(0.0, 255.0) as u8;
                sheet.put_pixel((ox + x) as u32, (oy + y) as u32, image::Luma([v]));
            }
        }
    }
    sheet.save(out.join("dataset_sheet.png"))?;
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("/tmp"), PathBuf::from);
    synth_sheets(&out)?;
    dataset_sheet(&out)?;
    println!(
        "wrote synth_sheet.png, synth_big.png, synth_old.png and dataset_sheet.png into {}",
        out.display()
    );
    Ok(())
}
