//! Text on the window: the 8x8 bitmap font of font8x8 (fat embeds no font file, so a TrueType
//! renderer such as imageproc's or ab_glyph has nothing to draw with), drawn pixel by pixel.

use font8x8::UnicodeFonts;

/// The overlay's text colour (0RGB).
pub const TEXT_COLOR: u32 = 0x00F0_F0F0;
/// The colour of the "source hidden" label.
pub(super) const LABEL_COLOR: u32 = 0x0090_9090;
/// The overlay box's margin around its text, in pixels.
pub(super) const OVERLAY_PAD: usize = 4;

/// The 8x8 glyph of `c` (row by row, bit 0 leftmost), `?` for characters the font lacks.
pub(super) fn glyph(c: char) -> [u8; 8] {
    font8x8::BASIC_FONTS
        .get(c)
        .or_else(|| font8x8::LATIN_FONTS.get(c))
        .or_else(|| font8x8::GREEK_FONTS.get(c))
        .or_else(|| font8x8::BOX_FONTS.get(c))
        .or_else(|| font8x8::BASIC_FONTS.get('?'))
        .unwrap_or([0; 8])
}

/// Draws `text` in the 8x8 bitmap font (font8x8) at (`x`, `y`), each font pixel a `scale`x`scale`
/// square of `color`, into `buf` (`w`x`h`, row by row). One character is `8 * scale` pixels wide; there is
/// no wrapping. Whatever falls outside the buffer is clipped; only the glyphs' set pixels are written.
#[allow(clippy::too_many_arguments)]
pub fn draw_text(
    buf: &mut [u32],
    w: usize,
    h: usize,
    x: usize,
    y: usize,
    text: &str,
    scale: usize,
    color: u32,
) {
    // Beyond 64x a glyph is larger than any window; the bound keeps the arithmetic from overflowing.
    let scale = scale.clamp(1, 64);
    if buf.len() < w * h {
        return;
    }
    for (i, c) in text.chars().enumerate() {
        let gx = x.saturating_add(i.saturating_mul(8 * scale));
        if gx >= w {
            break;
        }
        if c == ' ' {
            continue;
        }
        for (r, bits) in glyph(c).iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 0 {
                    continue;
                }
                let px = gx + col * scale;
                let py = y.saturating_add(r * scale);
                for yy in py..(py.saturating_add(scale)).min(h) {
                    let row = &mut buf[yy * w..(yy + 1) * w];
                    for p in row
                        .iter_mut()
                        .take(px.saturating_add(scale).min(w))
                        .skip(px)
                    {
                        *p = color;
                    }
                }
            }
        }
    }
}

/// Draws `lines` at the top left on a translucent dark box (the picture shows through at 3/8).
pub(super) fn draw_overlay(buf: &mut [u32], w: usize, h: usize, lines: &[String], scale: usize) {
    let longest = lines.iter().map(|l| l.chars().count()).max().unwrap_or(0);
    if longest == 0 {
        return;
    }
    let line_h = 10 * scale;
    let bw = (longest * 8 * scale + 2 * OVERLAY_PAD).min(w);
    let bh = (lines.len() * line_h - 2 * scale + 2 * OVERLAY_PAD).min(h);
    for row in buf.chunks_exact_mut(w).take(bh) {
        for p in &mut row[..bw] {
            *p = ((*p >> 2) & 0x003F_3F3F) + ((*p >> 3) & 0x001F_1F1F);
        }
    }
    for (i, line) in lines.iter().enumerate() {
        let y = OVERLAY_PAD + i * line_h;
        if y >= h {
            break;
        }
        draw_text(buf, w, h, OVERLAY_PAD, y, line, scale, TEXT_COLOR);
    }
}
