//! Shot changes: a cut changes most of the frame at once, a moving face a small part of it. The
//! pipeline's landmark stage restarts the tracker and the privacy gates after one; the audit
//! restarts its trackers.

/// Detects shot changes from the difference of consecutive frames' coarse luma (16×9 block means):
/// a cut changes most blocks at once, a moving face a few.
#[derive(Debug, Default)]
pub struct ShotDetector {
    prev: Vec<f32>,
    cur: Vec<f32>,
    counts: Vec<u32>,
}

impl ShotDetector {
    const BX: usize = 16;
    const BY: usize = 9;
    /// Mean absolute difference of the block means (grey levels) above which a frame is a cut.
    const THRESHOLD: f32 = 24.0;

    /// Whether `img` starts a new shot (never the first frame).
    pub fn is_cut(&mut self, luma: &[u8], width: usize, height: usize) -> bool {
        self.cur.clear();
        self.cur.resize(Self::BX * Self::BY, 0.0);
        if width < Self::BX || height < Self::BY || luma.len() < width * height {
            return false;
        }
        // Every 4th pixel of every 4th row is plenty for block means.
        let counts = &mut self.counts;
        counts.clear();
        counts.resize(Self::BX * Self::BY, 0);
        for y in (0..height).step_by(4) {
            let by = y * Self::BY / height;
            let row = &luma[y * width..(y + 1) * width];
            for x in (0..width).step_by(4) {
                let i = by * Self::BX + x * Self::BX / width;
                self.cur[i] += row[x] as f32;
                counts[i] += 1;
            }
        }
        for (v, &n) in self.cur.iter_mut().zip(counts.iter()) {
            *v /= n.max(1) as f32;
        }
        let cut = self.prev.len() == self.cur.len()
            && self
                .prev
                .iter()
                .zip(&self.cur)
                .map(|(a, b)| (a - b).abs())
                .sum::<f32>()
                / self.cur.len() as f32
                > Self::THRESHOLD;
        std::mem::swap(&mut self.prev, &mut self.cur);
        cut
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cut_is_detected_and_a_moving_face_is_not() {
        let (w, h) = (160, 90);
        let mut img = vec![60u8; w * h];
        let mut s = ShotDetector::default();
        assert!(!s.is_cut(&img, w, h), "the first frame is no cut");
        // A bright square moving by a few pixels: no cut.
        for step in 0..5 {
            img.iter_mut().for_each(|p| *p = 60);
            for y in 30..60 {
                for x in (40 + 4 * step)..(70 + 4 * step) {
                    img[y * w + x] = 220;
                }
            }
            assert!(!s.is_cut(&img, w, h), "step {step}");
        }
        // Another scene: most of the frame changes.
        for (i, p) in img.iter_mut().enumerate() {
            *p = if (i / w) < h / 2 { 200 } else { 10 };
        }
        assert!(s.is_cut(&img, w, h));
        assert!(!s.is_cut(&img, w, h), "the same frame again");
    }
}
