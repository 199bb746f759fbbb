//! `--plot`: the four action curves of one face over time, the original's against the output's, as a
//! PNG (drawn with `image` and the `font8x8` bitmap font: no plotting crate, no system font).
//!
//! One panel per action, stacked; each panel's vertical scale spans both curves, and its title gives
//! the correlation and the gain. The face shown is the one with the most frames with landmarks in
//! both videos.

use std::path::Path;

use image::{Rgb, RgbImage};

use super::draw::{fill, frame, line, text, text_width};
use super::motion::{self, ACTION_NAMES};
use super::scan::Audit;
use super::AuditError;

const WIDTH: u32 = 1200;
const PANEL: u32 = 210;
const TOP: u32 = 46;
const LEFT: i64 = 70;
const RIGHT: i64 = 20;
const BG: Rgb<u8> = Rgb([255, 255, 255]);
const AXIS: Rgb<u8> = Rgb([90, 90, 90]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);
const ORIGINAL: Rgb<u8> = Rgb([40, 90, 200]);
const OUTPUT: Rgb<u8> = Rgb([230, 110, 20]);
const INK: Rgb<u8> = Rgb([20, 20, 20]);

/// One face's series: times, and the original's and the output's actions.
pub struct Curves {
    pub id: i64,
    pub time: Vec<f64>,
    pub original: Vec<motion::Actions>,
    pub output: Vec<motion::Actions>,
}

/// The curves of the face with the most frames that both videos have landmarks of.
pub fn curves(audit: &Audit) -> Option<Curves> {
    let mut counts = std::collections::BTreeMap::<i64, usize>::new();
    for f in audit.faces.iter().filter(|f| f.output.is_some()) {
        *counts.entry(f.id).or_default() += 1;
    }
    let id = counts
        .iter()
        .max_by_key(|(id, n)| (**n, -**id))?
        .0
        .to_owned();
    curves_of(audit, id)
}

/// The curves of face `id` over the frames that both videos have its landmarks in.
pub fn curves_of(audit: &Audit, id: i64) -> Option<Curves> {
    let mut c = Curves {
        id,
        time: Vec::new(),
        original: Vec::new(),
        output: Vec::new(),
    };
    for f in audit.faces.iter().filter(|f| f.id == id) {
        let Some(out) = &f.output else { continue };
        if let (Some(a), Some(b)) = (motion::actions(&f.original), motion::actions(out)) {
            c.time.push(f.time);
            c.original.push(a);
            c.output.push(b);
        }
    }
    (!c.time.is_empty()).then_some(c)
}

/// Draws the curves (see the module docs).
pub fn render(c: &Curves) -> RgbImage {
    let height = TOP + 4 * PANEL + 30;
    let mut img = RgbImage::from_pixel(WIDTH, height, BG);
    let title = format!(
        "fat audit, face {}: actions (inter-ocular units), time (s)",
        c.id
    );
    text(&mut img, LEFT, 6, &title, 2, INK);
    let legend_x = WIDTH as i64 - RIGHT - 270;
    fill(&mut img, legend_x, 32, legend_x + 24, 36, ORIGINAL);
    text(&mut img, legend_x + 30, 30, "original", 1, INK);
    fill(&mut img, legend_x + 130, 32, legend_x + 154, 36, OUTPUT);
    text(&mut img, legend_x + 160, 30, "de-identified", 1, INK);
    let (t0, t1) = (
        c.time.iter().copied().fold(f64::MAX, f64::min),
        c.time.iter().copied().fold(f64::MIN, f64::max),
    );
    let span = (t1 - t0).max(1e-6);
    let (x0, x1) = (LEFT, WIDTH as i64 - RIGHT);
    for k in 0..4 {
        let a: Vec<f64> = c.original.iter().map(|v| v[k]).collect();
        let b: Vec<f64> = c.output.iter().map(|v| v[k]).collect();
        let py = (TOP + k as u32 * PANEL) as i64;
        let (y0, y1) = (py + 22, py + PANEL as i64 - 22);
        let label = format!(
            "{}   r {}   gain {}",
            ACTION_NAMES[k],
            fmt(motion::pearson(&a, &b)),
            fmt(motion::gain(&a, &b))
        );
        text(&mut img, x0, py + 6, &label, 1, INK);
        let lo = a.iter().chain(&b).copied().fold(f64::MAX, f64::min);
        let hi = a.iter().chain(&b).copied().fold(f64::MIN, f64::max);
        let (lo, hi) = if hi - lo < 1e-6 {
            (lo - 0.05, hi + 0.05)
        } else {
            (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        };
        for g in 0..=4 {
            let y = y1 - (y1 - y0) * g / 4;
            fill(&mut img, x0, y, x1, y + 1, GRID);
            let v = lo + (hi - lo) * g as f64 / 4.0;
            let s = format!("{v:.2}");
            text(&mut img, x0 - 6 - text_width(&s, 1), y - 4, &s, 1, AXIS);
        }
        frame(&mut img, x0, y0, x1, y1 + 1, 1, AXIS);
        let px = |t: f64| x0 as f64 + (t - t0) / span * (x1 - x0) as f64;
        let py_of = |v: f64| y1 as f64 - (v - lo) / (hi - lo) * (y1 - y0) as f64;
        for (series, colour) in [(&a, ORIGINAL), (&b, OUTPUT)] {
            for i in 1..series.len() {
                line(
                    &mut img,
                    [px(c.time[i - 1]), py_of(series[i - 1])],
                    [px(c.time[i]), py_of(series[i])],
                    2.0,
                    colour,
                );
            }
        }
    }
    // The time axis under the last panel.
    let ty = (TOP + 4 * PANEL) as i64 - 16;
    for g in 0..=6 {
        let t = t0 + span * g as f64 / 6.0;
        let x = x0 + (x1 - x0) * g / 6;
        let s = format!("{t:.1}");
        text(&mut img, x - text_width(&s, 1) / 2, ty + 4, &s, 1, AXIS);
    }
    img
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

/// Writes the plot of `audit` as a PNG at `path`.
pub fn write(audit: &Audit, path: &Path) -> Result<(), AuditError> {
    let err = |message: String| AuditError::Write {
        path: path.to_path_buf(),
        message,
    };
    let img = match curves(audit) {
        Some(c) => render(&c),
        None => {
            // Nothing to draw (every face obscured, say): a picture that says so.
            let mut img = RgbImage::from_pixel(WIDTH, 120, BG);
            let msg = "fat audit: no frame has a face in both videos: no action curves";
            text(&mut img, LEFT, 50, msg, 2, INK);
            img
        }
    };
    crate::outfile::save_image(path, &img, &[]).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curves_are_drawn_in_their_colours_inside_the_panels() {
        let n = 40;
        let c = Curves {
            id: 0,
            time: (0..n).map(|i| i as f64 * 0.1).collect(),
            original: (0..n)
                .map(|i| [0.0, 0.1, 0.2, 0.3].map(|o| o + 0.05 * (i as f64 * 0.4).sin()))
                .collect(),
            output: (0..n)
                .map(|i| [0.0, 0.1, 0.2, 0.3].map(|o| o + 0.1 + 0.04 * (i as f64 * 0.4).cos()))
                .collect(),
        };
        let img = render(&c);
        assert_eq!(img.width(), WIDTH);
        let count = |col: Rgb<u8>, y0: u32, y1: u32| {
            (y0..y1)
                .flat_map(|y| (0..WIDTH).map(move |x| (x, y)))
                .filter(|&(x, y)| *img.get_pixel(x, y) == col)
                .count()
        };
        // Every panel holds both curves.
        for k in 0..4 {
            let (y0, y1) = (TOP + k * PANEL, TOP + (k + 1) * PANEL);
            assert!(count(ORIGINAL, y0, y1) > 500, "panel {k}: original");
            assert!(count(OUTPUT, y0, y1) > 500, "panel {k}: output");
        }
    }
}
