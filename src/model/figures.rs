//! Figures of the evaluation: the per-image RAE of each method over a test set (the paper's Fig. 4)
//! and a grid source | target | Copy | Generic | Personal | truth on the template (Fig. 5).
//!
//! Plots are drawn with plain pixels (no font): the colours are listed in `figures.txt`, written
//! beside the PNGs.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::appearance::template::GrayF32;
use crate::model::data::Dataset;
use crate::model::eval::{EvalResult, METHODS};
use crate::model::regress::SizeMismatch;

const COLOURS: [[u8; 3]; 5] = [
    [120, 120, 120],
    [230, 150, 30],
    [200, 40, 40],
    [40, 160, 60],
    [40, 80, 220],
];

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
        for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
            let (px, py) = (x as i64 + dx, y as i64 + dy);
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                img.put_pixel(px as u32, py as u32, Rgb(c));
            }
        }
    }
}

/// Fig. 4: per-image RAE (y, 0 to 2) of each method over the last split's test images (x), sorted by
/// the Generic RAE so that the curves can be compared.
pub fn rae_plot(result: &EvalResult) -> RgbImage {
    let (w, h, m) = (900u32, 420u32, 30.0);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let mut ims: Vec<_> = result.last.iter().collect();
    ims.sort_by(|a, b| a.rae["generic"].total_cmp(&b.rae["generic"]));
    let n = ims.len().max(2);
    let xs = |i: usize| m + (w as f64 - 2.0 * m) * i as f64 / (n - 1) as f64;
    let ys = |r: f64| h as f64 - m - (h as f64 - 2.0 * m) * (r.clamp(0.0, 2.0) / 2.0);
    // Axes and the RAE = 1 (direct warp) and 0.5 grid lines.
    line(&mut img, (m, ys(0.0)), (w as f64 - m, ys(0.0)), [0, 0, 0]);
    line(&mut img, (m, ys(0.0)), (m, ys(2.0)), [0, 0, 0]);
    for r in [0.5, 1.5] {
        line(&mut img, (m, ys(r)), (w as f64 - m, ys(r)), [225, 225, 225]);
    }
    for (mi, method) in METHODS.iter().enumerate() {
        let mut prev: Option<(f64, f64)> = None;
        for (i, im) in ims.iter().enumerate() {
            let r = im.rae[method];
            if !r.is_finite() {
                prev = None;
                continue;
            }
            let p = (xs(i), ys(r));
            if let Some(q) = prev {
                line(&mut img, q, p, COLOURS[mi]);
            }
            prev = Some(p);
        }
    }
    img
}

fn template_tile(values: &[f64], data: &Dataset, scale: u32) -> RgbImage {
    let t = &data.template;
    let v32: Vec<f32> = values.iter().map(|&v| v as f32).collect();
    let mut g = GrayF32::new(t.width, t.height);
    t.to_image(&v32, &mut g);
    RgbImage::from_fn(t.width as u32 * scale, t.height as u32 * scale, |x, y| {
        let v =
            g.data[(y / scale) as usize * t.width + (x / scale) as usize].clamp(0.0, 255.0) as u8;
        Rgb([v, v, v])
    })
}

/// Fig. 5: for up to `rows` test images of the last split: the Copy source's expressive face, the
/// target's neutral, Copy, Generic, Personal, and the target's real expression, on the template.
pub fn grid(result: &EvalResult, data: &Dataset, rows: usize) -> Result<RgbImage, SizeMismatch> {
    let t = &data.template;
    let scale = 2u32;
    let (tw, th) = (t.width as u32 * scale, t.height as u32 * scale);
    // The most expressive images (largest change) of distinct subjects.
    let mut ims: Vec<_> = result
        .last
        .iter()
        .filter(|im| im.copy_source.is_some())
        .collect();
    ims.sort_by(|a, b| b.denominator.total_cmp(&a.denominator));
    let mut seen = std::collections::BTreeSet::new();
    ims.retain(|im| seen.insert(im.subject));
    ims.truncate(rows);
    let mut img = RgbImage::from_pixel(
        6 * (tw + 4),
        ims.len().max(1) as u32 * (th + 4),
        Rgb([255, 255, 255]),
    );
    for (r, im) in ims.iter().enumerate() {
        let s = &data.subjects[im.subject];
        let sample = &s.samples[im.sample];
        let neu: Vec<f64> = s.neutral_appearance.iter().map(|&v| v as f64).collect();
        let dx: Vec<f64> = sample
            .shape
            .iter()
            .zip(&s.neutral_shape)
            .map(|(a, b)| a - b)
            .collect();
        let (so, sk) = im.copy_source.unwrap_or((im.subject, im.sample));
        let src = &data.subjects[so];
        let source_face: Vec<f64> = src.samples[sk]
            .appearance
            .iter()
            .map(|&v| v as f64)
            .collect();
        let copy: Vec<f64> = neu
            .iter()
            .zip(
                src.samples[sk]
                    .appearance
                    .iter()
                    .zip(&src.neutral_appearance),
            )
            .map(|(n, (a, b))| n + (*a as f64 - *b as f64))
            .collect();
        let mut tiles = vec![source_face, neu.clone(), copy];
        if let Some((generic, _, personal)) = result.last_regressors.get(&im.subject) {
            for reg in [generic, personal] {
                let mut d = vec![0.0; neu.len()];
                reg.predict(&dx, &mut d)?;
                tiles.push(neu.iter().zip(&d).map(|(a, b)| a + b).collect());
            }
        }
        tiles.push(sample.appearance.iter().map(|&v| v as f64).collect());
        for (c, values) in tiles.iter().enumerate() {
            let tile = template_tile(values, data, scale);
            image::imageops::replace(
                &mut img,
                &tile,
                (c as u32 * (tw + 4)) as i64,
                (r as u32 * (th + 4)) as i64,
            );
        }
    }
    Ok(img)
}

/// Writes `fig4_rae.png`, `fig5_grid.png` and `figures.txt` into `dir`.
pub fn write(dir: &Path, result: &EvalResult, data: &Dataset) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let err = |e: crate::outfile::OutError| std::io::Error::other(e.to_string());
    crate::outfile::save_image(&dir.join("fig4_rae.png"), &rae_plot(result), &[]).map_err(err)?;
    let sheet = grid(result, data, 6).map_err(std::io::Error::other)?;
    crate::outfile::save_image(&dir.join("fig5_grid.png"), &sheet, &[]).map_err(err)?;
    let mut txt = String::from(
        "fig4_rae.png: per-image RAE (y from 0 to 2; grid lines at 0.5 and 1.5, the direct warp is 1) over the\n\
         last split's test images (x), sorted by the Generic RAE. Colours:\n",
    );
    for (m, c) in METHODS.iter().zip(COLOURS) {
        txt += &format!("  {m}: rgb({}, {}, {})\n", c[0], c[1], c[2]);
    }
    txt += "fig5_grid.png: columns: source expression (the Copy source) | target neutral | Copy | Generic | \
            Personal | the target's real expression; one row per test subject (its most expressive image).\n";
    crate::outfile::write_bytes(&dir.join("figures.txt"), txt.as_bytes(), &[]).map_err(err)
}
