//! Planar YUV 4:2:0 images: the pixel format that flows between decode and encode.
//!
//! Planes are tightly packed (stride = width of the plane). Chroma planes have
//! `(width + 1) / 2 × (height + 1) / 2` samples. The pipeline composites directly in this format so that
//! no full-frame colour conversion is needed (see docs/ARCHITECTURE.md, 'Speed').

/// The YCbCr matrix of a video (or of the conversion of an RGB photo into one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ColorMatrix {
    Bt601,
    Bt709,
}

/// The value range of the YCbCr samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ColorRange {
    /// Y in 16..=235, Cb/Cr in 16..=240 ("TV", "MPEG").
    Limited,
    /// 0..=255 ("PC", "JPEG").
    Full,
}

/// How the Y'CbCr samples of a video relate to R'G'B'.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColorSpec {
    pub matrix: ColorMatrix,
    pub range: ColorRange,
}

impl Default for ColorSpec {
    fn default() -> Self {
        ColorSpec {
            matrix: ColorMatrix::Bt709,
            range: ColorRange::Limited,
        }
    }
}

impl ColorSpec {
    fn kr_kb(&self) -> (f64, f64) {
        match self.matrix {
            ColorMatrix::Bt601 => (0.299, 0.114),
            ColorMatrix::Bt709 => (0.2126, 0.0722),
        }
    }

    /// R'G'B' in 0..=255 → (Y, Cb, Cr) as stored in the planes (floating point, not rounded).
    pub fn rgb_to_yuv(&self, rgb: [f64; 3]) -> [f64; 3] {
        let (kr, kb) = self.kr_kb();
        let kg = 1.0 - kr - kb;
        let [r, g, b] = [rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0];
        let y = kr * r + kg * g + kb * b;
        let cb = (b - y) / (2.0 * (1.0 - kb));
        let cr = (r - y) / (2.0 * (1.0 - kr));
        match self.range {
            ColorRange::Limited => [16.0 + 219.0 * y, 128.0 + 224.0 * cb, 128.0 + 224.0 * cr],
            ColorRange::Full => [255.0 * y, 128.0 + 255.0 * cb, 128.0 + 255.0 * cr],
        }
    }

    /// The inverse of [`ColorSpec::rgb_to_yuv`]; the result is not clamped.
    pub fn yuv_to_rgb(&self, yuv: [f64; 3]) -> [f64; 3] {
        let (kr, kb) = self.kr_kb();
        let kg = 1.0 - kr - kb;
        let (y, cb, cr) = match self.range {
            ColorRange::Limited => (
                (yuv[0] - 16.0) / 219.0,
                (yuv[1] - 128.0) / 224.0,
                (yuv[2] - 128.0) / 224.0,
            ),
            ColorRange::Full => (
                yuv[0] / 255.0,
                (yuv[1] - 128.0) / 255.0,
                (yuv[2] - 128.0) / 255.0,
            ),
        };
        let r = y + 2.0 * (1.0 - kr) * cr;
        let b = y + 2.0 * (1.0 - kb) * cb;
        let g = (y - kr * r - kb * b) / kg;
        [r * 255.0, g * 255.0, b * 255.0]
    }
}

/// A planar 8-bit YUV 4:2:0 image with tightly packed planes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Yuv420 {
    pub width: usize,
    pub height: usize,
    pub y: Vec<u8>,
    pub u: Vec<u8>,
    pub v: Vec<u8>,
}

impl Yuv420 {
    /// A black (limited range) image.
    pub fn new(width: usize, height: usize) -> Self {
        let (cw, ch) = Self::chroma_dims(width, height);
        Yuv420 {
            width,
            height,
            y: vec![16; width * height],
            u: vec![128; cw * ch],
            v: vec![128; cw * ch],
        }
    }

    /// The size of the chroma planes for a luma size.
    pub fn chroma_dims(width: usize, height: usize) -> (usize, usize) {
        (width.div_ceil(2), height.div_ceil(2))
    }

    pub fn chroma_width(&self) -> usize {
        self.width.div_ceil(2)
    }

    pub fn chroma_height(&self) -> usize {
        self.height.div_ceil(2)
    }

    /// Converts an RGB image; chroma is the mean of each 2×2 block.
    pub fn from_rgb(img: &image::RgbImage, spec: ColorSpec) -> Self {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let mut out = Yuv420::new(w, h);
        let (cw, ch) = (out.chroma_width(), out.chroma_height());
        let mut acc = vec![[0.0f64; 3]; cw * ch];
        for (x, y, p) in img.enumerate_pixels() {
            let yuv = spec.rgb_to_yuv([p[0] as f64, p[1] as f64, p[2] as f64]);
            out.y[y as usize * w + x as usize] = yuv[0].round().clamp(0.0, 255.0) as u8;
            let c = &mut acc[(y as usize / 2) * cw + x as usize / 2];
            c[0] += yuv[1];
            c[1] += yuv[2];
            c[2] += 1.0;
        }
        for (i, c) in acc.iter().enumerate() {
            out.u[i] = (c[0] / c[2]).round().clamp(0.0, 255.0) as u8;
            out.v[i] = (c[1] / c[2]).round().clamp(0.0, 255.0) as u8;
        }
        out
    }

    /// Converts to RGB (nearest chroma sample).
    pub fn to_rgb(&self, spec: ColorSpec) -> image::RgbImage {
        let cw = self.chroma_width();
        image::RgbImage::from_fn(self.width as u32, self.height as u32, |x, y| {
            let (x, y) = (x as usize, y as usize);
            let ci = (y / 2) * cw + x / 2;
            let rgb = spec.yuv_to_rgb([
                self.y[y * self.width + x] as f64,
                self.u[ci] as f64,
                self.v[ci] as f64,
            ]);
            image::Rgb([
                rgb[0].round().clamp(0.0, 255.0) as u8,
                rgb[1].round().clamp(0.0, 255.0) as u8,
                rgb[2].round().clamp(0.0, 255.0) as u8,
            ])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb_yuv_round_trip_is_identity() {
        for matrix in [ColorMatrix::Bt601, ColorMatrix::Bt709] {
            for range in [ColorRange::Limited, ColorRange::Full] {
                let spec = ColorSpec { matrix, range };
                for rgb in [
                    [0.0, 0.0, 0.0],
                    [255.0, 255.0, 255.0],
                    [200.0, 120.0, 40.0],
                    [3.0, 250.0, 99.0],
                ] {
                    let back = spec.yuv_to_rgb(spec.rgb_to_yuv(rgb));
                    for c in 0..3 {
                        assert!(
                            (back[c] - rgb[c]).abs() < 1e-9,
                            "{spec:?} {rgb:?} -> {back:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn white_and_black_hit_the_range_ends() {
        let spec = ColorSpec {
            matrix: ColorMatrix::Bt709,
            range: ColorRange::Limited,
        };
        let w = spec.rgb_to_yuv([255.0; 3]);
        let b = spec.rgb_to_yuv([0.0; 3]);
        assert!((w[0] - 235.0).abs() < 1e-9 && (b[0] - 16.0).abs() < 1e-9);
        assert!((w[1] - 128.0).abs() < 1e-9 && (w[2] - 128.0).abs() < 1e-9);
    }
}
