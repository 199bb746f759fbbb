//! Faces rolled by about a quarter turn: detectors trained on upright faces miss small faces rolled
//! 60–120° (CenterFace found none of a 75-px face at 60°, 90° and 120° on a frame of `obama/s01`,
//! while it found it upright, at 45° and upside down). [`BothWays`] searches the frame as it is and
//! turned a quarter turn clockwise, and maps the second search's boxes back: a roll r in the frame
//! is r − 90° in the turned copy, so the two searches together cover every roll. It costs two
//! searches.

use super::{DetectError, FaceBox, FaceFinder};
use crate::frame::Yuv420;
use crate::geometry::BBox;

/// A finder that searches each frame upright and turned a quarter turn (see the module docs).
pub struct BothWays {
    inner: Box<dyn FaceFinder>,
    turned: Yuv420,
}

impl BothWays {
    pub fn new(inner: Box<dyn FaceFinder>) -> BothWays {
        BothWays {
            inner,
            turned: Yuv420::new(0, 0),
        }
    }
}

impl FaceFinder for BothWays {
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
        let mut found = self.inner.find(img)?;
        turn(img, &mut self.turned);
        for f in self.inner.find(&self.turned)? {
            found.push(FaceBox {
                rect: unturn(&f.rect, img.height),
                ..f
            });
        }
        Ok(found)
    }

    fn min_face(&self, width: usize, height: usize) -> f64 {
        self.inner
            .min_face(width, height)
            .max(self.inner.min_face(height, width))
    }

    fn name(&self) -> &'static str {
        self.inner.name()
    }
}

/// `img`'s luma turned a quarter turn clockwise into `out` (`height × width`; neutral chroma, which
/// the finders do not read): the pixel at column x, row y goes to column `height - 1 - y`, row x.
fn turn(img: &Yuv420, out: &mut Yuv420) {
    let (w, h) = (img.width, img.height);
    if out.width != h || out.height != w {
        *out = Yuv420::new(h, w);
    }
    for y in 0..h {
        let row = &img.y[y * w..(y + 1) * w];
        let col = h - 1 - y;
        for (x, &p) in row.iter().enumerate() {
            out.y[x * h + col] = p;
        }
    }
}

/// A box of the turned copy of a frame `height` rows high, in the frame's coordinates (continuous:
/// pixel k covers [k, k + 1)).
fn unturn(r: &BBox, height: usize) -> BBox {
    let h = height as f64;
    BBox {
        x0: r.y0,
        x1: r.y1,
        y0: h - r.x1,
        y1: h - r.x0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Finds the brightest pixel of the luma as a 1-pixel face.
    struct Brightest;

    impl FaceFinder for Brightest {
        fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
            let (i, _) = img.y.iter().enumerate().max_by_key(|(_, &p)| p).unwrap();
            let (x, y) = ((i % img.width) as f64, (i / img.width) as f64);
            Ok(vec![FaceBox {
                rect: BBox {
                    x0: x,
                    y0: y,
                    x1: x + 1.0,
                    y1: y + 1.0,
                },
                score: 1.0,
            }])
        }
        fn min_face(&self, width: usize, _: usize) -> f64 {
            width as f64 / 10.0
        }
        fn name(&self) -> &'static str {
            "brightest"
        }
    }

    #[test]
    fn the_turned_search_finds_the_same_pixel_as_the_upright_one() {
        // Corners and an inner point of a frame that is wider than high, so that a swapped axis
        // or an off-by-one shows.
        let (w, h) = (40, 24);
        for (x, y) in [(0, 0), (39, 0), (0, 23), (39, 23), (7, 15)] {
            let mut img = Yuv420::new(w, h);
            img.y[y * w + x] = 250;
            let mut f = BothWays::new(Box::new(Brightest));
            let found = f.find(&img).unwrap();
            assert_eq!(found.len(), 2);
            let pixel = BBox {
                x0: x as f64,
                y0: y as f64,
                x1: x as f64 + 1.0,
                y1: y as f64 + 1.0,
            };
            assert_eq!(found[0].rect, pixel, "upright, ({x}, {y})");
            assert_eq!(found[1].rect, pixel, "turned and mapped back, ({x}, {y})");
            // The turned copy is the frame turned clockwise: its top row is the frame's left column
            // read from the bottom up.
            let mut img2 = Yuv420::new(w, h);
            for (k, p) in img2.y.iter_mut().enumerate() {
                *p = (k % 251) as u8;
            }
            let mut t = Yuv420::new(0, 0);
            turn(&img2, &mut t);
            assert_eq!((t.width, t.height), (h, w));
            for r in 0..h {
                assert_eq!(t.y[h - 1 - r], img2.y[r * w], "row {r} of the left column");
            }
        }
        let f = BothWays::new(Box::new(Brightest));
        assert_eq!(f.min_face(40, 24), 4.0);
    }
}
