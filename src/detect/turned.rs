//! Faces at any roll: detectors trained on upright faces miss small faces rolled far from upright.
//! Measured with CenterFace (run by ONNX Runtime for the study) on a frame of `obama/s01` shrunk so that the face is 60, 75 or 100 px wide
//! and rolled in steps of 15°: upright, it finds the 75-px face rolled up to about 60° each way (and
//! upside down); upright and turned one quarter turn, it still misses it rolled 150–285°
//! counter-clockwise (heatmap peaks 0.07–0.45 against a threshold of 0.5). Searched upright, turned
//! a quarter turn each way and upside down, the weakest of the four peaks over all rolls was 0.65 at
//! 60 px, 0.75 at 75 px and 0.82 at 100 px: every roll is covered from about 60 px (at 48 px, rolls
//! near the diagonals peaked at 0.21–0.35: missed). [`QuarterTurns`] runs those four searches, each
//! with a finder of its own (OpenCV builds a new network whenever a CenterFace's input size
//! changes, 16 ms, and the turns alternate between two sizes), and maps the turned searches' boxes
//! back. Turning is a transpose of the luma, not a resampling: the four cost four searches of the
//! frame's size. [`QuarterTurns::on_two_threads`] searches two of them on a second thread: the
//! small-face check's frames wait for it, and with it on one thread the check held the second pass
//! to one core (`docs/profile.md`).

use super::{DetectError, FaceBox, FaceFinder};
use crate::frame::Yuv420;
use crate::geometry::BBox;

/// The turns searched, clockwise, in quarter turns.
const TURNS: [usize; 4] = [0, 1, 2, 3];

/// A finder that searches each frame upright, turned a quarter turn each way and upside down (see
/// the module docs).
pub struct QuarterTurns {
    finders: Vec<Box<dyn FaceFinder>>,
    /// A turned copy of the frame for each thread.
    turned: [Yuv420; 2],
    /// Search turns 2 and 3 on a second thread while this one searches 0 and 1.
    two_threads: bool,
}

impl QuarterTurns {
    /// Four finders made by `make`, one for each turn, searched one after the other.
    pub fn new(
        mut make: impl FnMut() -> Result<Box<dyn FaceFinder>, DetectError>,
    ) -> Result<QuarterTurns, DetectError> {
        Ok(QuarterTurns {
            finders: TURNS.iter().map(|_| make()).collect::<Result<_, _>>()?,
            turned: [Yuv420::new(0, 0), Yuv420::new(0, 0)],
            two_threads: false,
        })
    }

    /// Searches half of the turns on a second thread (started for each frame, joined before
    /// `find` returns): the four searches then take the time of two when a core is free. The
    /// faces found, and their order, are those of one thread.
    pub fn on_two_threads(mut self) -> QuarterTurns {
        self.two_threads = true;
        self
    }
}

/// The faces that `finders` find in `img` turned by each of `turns`, mapped back to the frame.
fn search(
    img: &Yuv420,
    turns: &[usize],
    finders: &mut [Box<dyn FaceFinder>],
    turned: &mut Yuv420,
) -> Result<Vec<FaceBox>, DetectError> {
    let mut found = Vec::new();
    for (&quarters, finder) in turns.iter().zip(finders) {
        let faces = if quarters == 0 {
            finder.find(img)?
        } else {
            turn(img, quarters, turned);
            finder.find(turned)?
        };
        found.extend(faces.into_iter().map(|f| FaceBox {
            rect: unturn(&f.rect, quarters, img.width, img.height),
            ..f
        }));
    }
    Ok(found)
}

impl FaceFinder for QuarterTurns {
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
        let [near, far] = &mut self.turned;
        if !self.two_threads {
            return search(img, &TURNS, &mut self.finders, near);
        }
        // Each thread searches one turn of each shape (0 and 1, 2 and 3): equal work.
        let (first, second) = self.finders.split_at_mut(2);
        std::thread::scope(|s| {
            let other = std::thread::Builder::new()
                .name("fat-face-search-2".into())
                .spawn_scoped(s, || search(img, &TURNS[2..], second, far));
            let mut found = search(img, &TURNS[..2], first, near)?;
            let rest = match other {
                Ok(handle) => handle.join().unwrap_or_else(|_| {
                    Err(DetectError::Backend {
                        backend: "quarter turns",
                        message: "the second search thread panicked".into(),
                    })
                }),
                Err(e) => Err(DetectError::Backend {
                    backend: "quarter turns",
                    message: format!("cannot start the second search thread: {e}"),
                }),
            };
            found.extend(rest?);
            Ok(found)
        })
    }

    fn min_face(&self, width: usize, height: usize) -> f64 {
        let f = &self.finders[0];
        f.min_face(width, height).max(f.min_face(height, width))
    }

    fn name(&self) -> &'static str {
        self.finders[0].name()
    }
}

/// `img`'s luma turned `quarters` quarter turns clockwise into `out` (neutral chroma, which the
/// finders do not read). One quarter: the pixel at column x, row y goes to column `height - 1 - y`,
/// row x; two: to `(width - 1 - x, height - 1 - y)`; three: to column y, row `width - 1 - x`.
fn turn(img: &Yuv420, quarters: usize, out: &mut Yuv420) {
    let (w, h) = (img.width, img.height);
    let (ow, oh) = if quarters % 2 == 1 { (h, w) } else { (w, h) };
    if out.width != ow || out.height != oh {
        *out = Yuv420::new(ow, oh);
    }
    for y in 0..h {
        let row = &img.y[y * w..(y + 1) * w];
        for (x, &p) in row.iter().enumerate() {
            let at = match quarters % 4 {
                1 => x * ow + (h - 1 - y),
                2 => (h - 1 - y) * ow + (w - 1 - x),
                3 => (w - 1 - x) * ow + y,
                _ => y * ow + x,
            };
            out.y[at] = p;
        }
    }
}

/// A box of a copy of a `width × height` frame turned `quarters` quarter turns clockwise, in the
/// frame's coordinates (continuous: pixel k covers [k, k + 1)).
fn unturn(r: &BBox, quarters: usize, width: usize, height: usize) -> BBox {
    let (w, h) = (width as f64, height as f64);
    match quarters % 4 {
        1 => BBox {
            x0: r.y0,
            x1: r.y1,
            y0: h - r.x1,
            y1: h - r.x0,
        },
        2 => BBox {
            x0: w - r.x1,
            x1: w - r.x0,
            y0: h - r.y1,
            y1: h - r.y0,
        },
        3 => BBox {
            x0: w - r.y1,
            x1: w - r.y0,
            y0: r.x0,
            y1: r.x1,
        },
        _ => *r,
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

    fn brightest() -> Result<Box<dyn FaceFinder>, DetectError> {
        Ok(Box::new(Brightest))
    }

    #[test]
    fn each_turned_search_finds_the_same_pixel_as_the_upright_one() {
        // Corners and an inner point of a frame that is wider than high, so that a swapped axis
        // or an off-by-one shows.
        let (w, h) = (40, 24);
        for (x, y) in [(0, 0), (39, 0), (0, 23), (39, 23), (7, 15)] {
            let mut img = Yuv420::new(w, h);
            img.y[y * w + x] = 250;
            let mut f = QuarterTurns::new(brightest).unwrap();
            let found = f.find(&img).unwrap();
            assert_eq!(found.len(), 4);
            let pixel = BBox {
                x0: x as f64,
                y0: y as f64,
                x1: x as f64 + 1.0,
                y1: y as f64 + 1.0,
            };
            for (q, f) in found.iter().enumerate() {
                assert_eq!(f.rect, pixel, "{q} quarter turns and back, ({x}, {y})");
            }
        }
        let f = QuarterTurns::new(brightest).unwrap();
        assert_eq!(f.min_face(40, 24), 4.0);
    }

    #[test]
    fn two_threads_find_what_one_finds_in_the_same_order() {
        let (w, h) = (40, 24);
        let mut one = QuarterTurns::new(brightest).unwrap();
        let mut two = QuarterTurns::new(brightest).unwrap().on_two_threads();
        for (x, y) in [(0, 0), (39, 23), (7, 15)] {
            let mut img = Yuv420::new(w, h);
            img.y[y * w + x] = 250;
            // A second bright pixel, seen first by some turns and not by others (the
            // brightest's first pixel in each turned copy's reading order).
            img.y[(h - 1 - y) * w + (w - 1 - x)] = 250;
            let a = one.find(&img).unwrap();
            assert_eq!(a.len(), 4);
            assert_eq!(a, two.find(&img).unwrap(), "({x}, {y})");
        }
    }

    /// Fails on the second call.
    struct FailsLater(u32);

    impl FaceFinder for FailsLater {
        fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
            self.0 += 1;
            if self.0 > 1 {
                return Err(DetectError::Frame {
                    width: img.width,
                    height: img.height,
                    message: "test".into(),
                });
            }
            Ok(Vec::new())
        }
        fn min_face(&self, _: usize, _: usize) -> f64 {
            1.0
        }
        fn name(&self) -> &'static str {
            "fails later"
        }
    }

    #[test]
    fn an_error_on_the_second_thread_is_the_search_s_error() {
        let mut k = 0;
        // Turn 3 (on the second thread) fails from its second search on.
        let mut f = QuarterTurns::new(|| {
            k += 1;
            Ok(if k == 4 {
                Box::new(FailsLater(0)) as Box<dyn FaceFinder>
            } else {
                Box::new(Brightest)
            })
        })
        .unwrap()
        .on_two_threads();
        let img = Yuv420::new(8, 6);
        assert!(f.find(&img).is_ok());
        assert!(matches!(f.find(&img), Err(DetectError::Frame { .. })));
    }

    #[test]
    fn the_turned_copies_are_the_frame_turned_clockwise() {
        let (w, h) = (5, 3);
        let mut img = Yuv420::new(w, h);
        for (k, p) in img.y.iter_mut().enumerate() {
            *p = k as u8;
        }
        let mut t = Yuv420::new(0, 0);
        // A quarter turn: the top row is the left column read from the bottom up.
        turn(&img, 1, &mut t);
        assert_eq!((t.width, t.height), (3, 5));
        assert_eq!(&t.y[..3], &[10, 5, 0]);
        // Upside down: the rows reversed and read backwards.
        turn(&img, 2, &mut t);
        assert_eq!((t.width, t.height), (5, 3));
        assert_eq!(&t.y[..5], &[14, 13, 12, 11, 10]);
        // Three quarters: the top row is the right column read from the top down.
        turn(&img, 3, &mut t);
        assert_eq!((t.width, t.height), (3, 5));
        assert_eq!(&t.y[..3], &[4, 9, 14]);
        // Three quarter turns after one are the frame again.
        let mut back = Yuv420::new(0, 0);
        turn(&img, 1, &mut t);
        turn(&t, 3, &mut back);
        assert_eq!(back.y, img.y);
    }
}
