//! Raster helpers of the audit's pictures: an RGB crop of a video frame, and lines, boxes and text
//! (the 8x8 bitmap font of `font8x8`, no system font) on an `image::RgbImage`.

use font8x8::UnicodeFonts;
use image::{Rgb, RgbImage};

pub use crate::recognize::rgb_crop;

/// Fills the rectangle `[x0, x1) × [y0, y1)` (clipped).
pub fn fill(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb<u8>) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    for y in y0.max(0)..y1.min(h) {
        for x in x0.max(0)..x1.min(w) {
            img.put_pixel(x as u32, y as u32, c);
        }
    }
}

/// The outline of a rectangle, `t` pixels thick, inside `[x0, x1) × [y0, y1)`.
pub fn frame(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, t: i64, c: Rgb<u8>) {
    fill(img, x0, y0, x1, y0 + t, c);
    fill(img, x0, y1 - t, x1, y1, c);
    fill(img, x0, y0, x0 + t, y1, c);
    fill(img, x1 - t, y0, x1, y1, c);
}

/// A line from `a` to `b`, about `t` pixels thick (square dots stepped along it).
pub fn line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], t: f64, c: Rgb<u8>) {
    if !(a.iter().chain(&b).all(|v| v.is_finite() && v.abs() < 1e6)) {
        return;
    }
    let steps = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as usize).max(1);
    let r = (t / 2.0).max(0.5);
    for i in 0..=steps {
        let f = i as f64 / steps as f64;
        let (x, y) = (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]));
        fill(
            img,
            (x - r).round() as i64,
            (y - r).round() as i64,
            (x + r).round() as i64,
            (y + r).round() as i64,
            c,
        );
    }
}

fn glyph(ch: char) -> [u8; 8] {
    font8x8::BASIC_FONTS
        .get(ch)
        .or_else(|| font8x8::LATIN_FONTS.get(ch))
        .or_else(|| font8x8::GREEK_FONTS.get(ch))
        .or_else(|| font8x8::BASIC_FONTS.get('?'))
        .unwrap_or([0; 8])
}

/// `text` at (`x`, `y`) (its top-left corner), each font pixel `scale`x`scale`; clipped.
pub fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, scale: i64, c: Rgb<u8>) {
    let scale = scale.clamp(1, 16);
    for (i, ch) in s.chars().enumerate() {
        let gx = x + i as i64 * 8 * scale;
        for (r, bits) in glyph(ch).iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    let (px, py) = (gx + col * scale, y + r as i64 * scale);
                    fill(img, px, py, px + scale, py + scale, c);
                }
            }
        }
    }
}

/// The width of `s` in pixels at `scale`.
pub fn text_width(s: &str, scale: i64) -> i64 {
    s.chars().count() as i64 * 8 * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_sets_pixels_of_the_glyph_only_and_clips() {
        let mut img = RgbImage::new(40, 10);
        text(&mut img, 1, 1, "A", 1, Rgb([255, 0, 0]));
        let set = img.pixels().filter(|p| p[0] == 255).count();
        assert!(set > 10 && set < 64, "{set}");
        // Clipped at every edge without a panic.
        text(&mut img, -5, -5, "WWWWWWWW", 3, Rgb([0, 255, 0]));
        line(
            &mut img,
            [-100.0, -100.0],
            [100.0, 100.0],
            3.0,
            Rgb([0, 0, 255]),
        );
        line(&mut img, [f64::NAN, 0.0], [1.0, 1.0], 3.0, Rgb([0, 0, 255]));
    }
}
