//! Grayscale images as the face detectors and the tracker see them: the borrowed 8-bit image
//! ([`Gray`]) that dlib's detector and shape predictor read, the resampler that makes the downscaled
//! copies and crops they search, and the overlap of two face boxes ([`iou`]).
//!
//! A leaf: `detect` (the whole-frame finders) and `track` (the trackers) both use these, and this
//! module uses neither, so that the two depend one way only (`track` on `detect`).

use std::ffi::c_long;

use crate::geometry::BBox;

mod resample;

pub(crate) use resample::Resampler;

/// A borrowed 8-bit grayscale image: `height` rows of `width` samples, `stride` bytes apart.
#[derive(Debug, Clone, Copy)]
pub struct Gray<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> Gray<'a> {
    /// `None` when the buffer is too short for the size, or the size is empty or beyond `c_long`.
    pub fn new(data: &'a [u8], width: usize, height: usize, stride: usize) -> Option<Gray<'a>> {
        let limit = c_long::MAX as usize / 4;
        let ok = width > 0
            && height > 0
            && stride >= width
            && width < limit
            && height < limit
            && stride < limit
            && stride
                .checked_mul(height - 1)
                .and_then(|n| n.checked_add(width))
                .is_some_and(|n| n <= data.len());
        ok.then_some(Gray {
            data,
            width,
            height,
            stride,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn stride(&self) -> usize {
        self.stride
    }

    pub fn data(&self) -> &'a [u8] {
        self.data
    }
}

/// Intersection over union of two boxes (0 when either is empty).
pub fn iou(a: &BBox, b: &BBox) -> f64 {
    let inter = a.intersection_area(b);
    let union = a.width() * a.height() + b.width() * b.height() - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_boxes() {
        let a = BBox {
            x0: 0.0,
            y0: 0.0,
            x1: 10.0,
            y1: 10.0,
        };
        let b = BBox {
            x0: 5.0,
            y0: 0.0,
            x1: 15.0,
            y1: 10.0,
        };
        assert!((iou(&a, &a) - 1.0).abs() < 1e-12);
        assert!((iou(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
        let far = BBox {
            x0: 20.0,
            x1: 30.0,
            ..a
        };
        assert_eq!(iou(&a, &far), 0.0);
    }
}
