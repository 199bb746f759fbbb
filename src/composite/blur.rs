//! The blur of [`ObscureStyle::Blur`](super::ObscureStyle::Blur): three box blurs of one radius
//! over a box of a plane, in each direction, with the box's edges clamped. It must be cheap enough
//! for several faces per frame, so it runs only vectorizable column passes (the rows as the columns
//! of a transpose), on 16-bit sums where they fit, and divides by multiplying; it allocates nothing
//! once its per-thread scratch has grown.

use super::obscure::fill_mean;
use std::cell::RefCell;

/// The blur's buffers: two copies of the box (one transposed) and the running column sums.
#[derive(Default)]
struct Scratch {
    p: Vec<u8>,
    q: Vec<u8>,
    acc16: Vec<u16>,
    acc32: Vec<u32>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// Three box blurs of radius `r` over the box `[x0, y0, x1, y1]` of plane `p`, vertically then
/// horizontally, with the samples beyond the box's edges clamped to the edge (so nothing outside is
/// read or written). Each pass rounds to the nearest level, exactly.
///
/// Only columns are blurred, as running sums over whole rows, which vectorize (a running sum along
/// a row is one long dependency chain, and cost three times as much here): the rows are blurred as
/// the columns of the transposed box. The sums are 16-bit where they fit and divide exactly (every
/// radius up to 100, most up to 127), twice as fast again.
pub(super) fn blur(p: &mut [u8], stride: usize, bx: [usize; 4], r: usize) {
    SCRATCH.with(|s| blur_with(p, stride, bx, r, &mut s.borrow_mut()));
}

fn blur_with(p: &mut [u8], stride: usize, [x0, y0, x1, y1]: [usize; 4], r: usize, s: &mut Scratch) {
    let window = 2 * r as u32 + 1;
    let Some(d32) = <u32 as Acc>::divisor(window) else {
        // A window of 65536 samples or more (a frame over 160k px across): the blur's limit, a fill.
        fill_mean(p, stride, [x0, y0, x1, y1]);
        return;
    };
    let d16 = <u16 as Acc>::divisor(window);
    let (w, h) = (x1 - x0, y1 - y0);
    let off = y0 * stride + x0;
    let Scratch {
        p: a,
        q: b,
        acc16,
        acc32,
    } = s;
    a.resize(w * h, 0);
    b.resize(w * h, 0);
    let mut cols = |src: &[u8], ss: usize, dst: &mut [u8], ds: usize, w: usize, h: usize| match d16
    {
        Some(d) => box_cols(src, ss, dst, ds, [w, h], r, d, acc16),
        None => box_cols(src, ss, dst, ds, [w, h], r, d32, acc32),
    };
    // Columns: the box to `a` and back, and again (the box is overwritten at the end anyway).
    cols(&p[off..], stride, a, w, w, h);
    cols(a, w, &mut p[off..], stride, w, h);
    cols(&p[off..], stride, a, w, w, h);
    // Rows, as the columns of the transpose (w rows of h).
    transpose(a, w, b, h, w, h);
    cols(b, h, a, h, h, w);
    cols(a, h, b, h, h, w);
    cols(b, h, a, h, h, w);
    transpose(a, h, &mut p[off..], stride, h, w);
}

/// A running column sum: 16 or 32 bits wide.
trait Acc: Copy {
    /// How to divide the sums of a window of `d` samples, if this width can do it exactly.
    fn divisor(d: u32) -> Option<Divisor>;
    fn times(v: u8, k: u32) -> Self;
    fn plus(self, v: u8) -> Self;
    fn step(self, add: u8, sub: u8) -> Self;
    fn mean(self, d: Divisor) -> u8;
}

/// `⌊(a + half) / d⌋`, the rounded mean of a window of `d` samples, as `(a + half) · mul >> shift`:
/// a multiply is far cheaper than a division in vector code.
#[derive(Debug, Clone, Copy)]
struct Divisor {
    mul: u64,
    shift: u32,
    half: u64,
}

impl Divisor {
    /// `mul = ⌈2^shift / d⌉` for the largest `shift ≤ max_shift` with `mul < mul_limit` and every
    /// product `(a + half) · mul` of a sum `a ≤ 255 d` below `product_limit`, provided that shift is
    /// exact: with `mul · d = 2^shift + e`, `(a + half) · e < 2^shift` for every such sum.
    fn new(d: u32, max_shift: u32, mul_limit: u64, product_limit: u64) -> Option<Divisor> {
        let (d, half) = (d as u64, d as u64 / 2);
        let n_max = 255 * d + half;
        (1..=max_shift).rev().find_map(|shift| {
            let mul = (1u64 << shift).div_ceil(d);
            let e = mul * d - (1 << shift);
            (mul < mul_limit && n_max * mul < product_limit && n_max * e < 1 << shift)
                .then_some(Divisor { mul, shift, half })
        })
    }
}

impl Acc for u16 {
    /// The sum plus `half` must fit 16 bits (windows up to 255 samples); with a 16-bit multiplier
    /// and a 32-bit product, every window up to 201 samples and most above divide exactly.
    fn divisor(d: u32) -> Option<Divisor> {
        Divisor::new(d, 24, 1 << 16, 1 << 32).filter(|_| 255 * d + d / 2 <= u16::MAX as u32)
    }
    #[inline(always)]
    fn times(v: u8, k: u32) -> Self {
        v as u16 * k as u16
    }
    #[inline(always)]
    fn plus(self, v: u8) -> Self {
        self + v as u16
    }
    #[inline(always)]
    fn step(self, add: u8, sub: u8) -> Self {
        self + add as u16 - sub as u16
    }
    #[inline(always)]
    fn mean(self, d: Divisor) -> u8 {
        (((self + d.half as u16) as u32 * d.mul as u32) >> d.shift) as u8
    }
}

impl Acc for u32 {
    /// 64-bit products: exact for every window under 65536 samples.
    fn divisor(d: u32) -> Option<Divisor> {
        Divisor::new(d, 40, u64::MAX, u64::MAX)
    }
    #[inline(always)]
    fn times(v: u8, k: u32) -> Self {
        v as u32 * k
    }
    #[inline(always)]
    fn plus(self, v: u8) -> Self {
        self + v as u32
    }
    #[inline(always)]
    fn step(self, add: u8, sub: u8) -> Self {
        self + add as u32 - sub as u32
    }
    #[inline(always)]
    fn mean(self, d: Divisor) -> u8 {
        (((self as u64 + d.half) * d.mul) >> d.shift) as u8
    }
}

/// One vertical box blur of radius `r` of a `w`×`h` box, rows clamped to the box: `dst[y][x]` = the
/// rounded mean of `src[y - r..=y + r][x]`. `src` and `dst` start at the box's top-left corner, with
/// strides `ss` and `ds`; `d` is [`Acc::divisor`] of `2 r + 1`; `acc` holds the running sums.
#[allow(clippy::too_many_arguments)]
fn box_cols<A: Acc>(
    src: &[u8],
    ss: usize,
    dst: &mut [u8],
    ds: usize,
    [w, h]: [usize; 2],
    r: usize,
    d: Divisor,
    acc: &mut Vec<A>,
) {
    let last = h - 1;
    let row = |y: usize| &src[y * ss..y * ss + w];
    acc.clear();
    acc.extend(row(0).iter().map(|&v| A::times(v, r as u32 + 1)));
    for j in 1..=r {
        for (a, &v) in acc.iter_mut().zip(row(j.min(last))) {
            *a = a.plus(v);
        }
    }
    for y in 0..h {
        for (o, &a) in dst[y * ds..y * ds + w].iter_mut().zip(acc.iter()) {
            *o = a.mean(d);
        }
        let (add, sub) = (row((y + r + 1).min(last)), row(y.saturating_sub(r)));
        for ((a, &p), &m) in acc.iter_mut().zip(add).zip(sub) {
            *a = a.step(p, m);
        }
    }
}

/// `dst[x][y] = src[y][x]` for a `w`×`h` box of `src` (stride `ss`) into `dst` (stride `ds`, `w` rows
/// of `h`), by 8×8 tiles transposed in three rounds of byte swaps within u64 words.
fn transpose(src: &[u8], ss: usize, dst: &mut [u8], ds: usize, w: usize, h: usize) {
    let (w8, h8) = (w / 8 * 8, h / 8 * 8);
    for ty in (0..h8).step_by(8) {
        for tx in (0..w8).step_by(8) {
            let mut m: [u64; 8] = std::array::from_fn(|i| {
                let o = (ty + i) * ss + tx;
                u64::from_le_bytes(src[o..o + 8].try_into().unwrap())
            });
            // Byte j of word i is element (i, j): swap the off-diagonal 4×4, 2×2 and 1×1 blocks.
            for (k, mask) in [
                (4, 0x0000_0000_ffff_ffff_u64),
                (2, 0x0000_ffff_0000_ffff),
                (1, 0x00ff_00ff_00ff_00ff),
            ] {
                for i in (0..8).filter(|i| i & k == 0) {
                    let t = ((m[i] >> (8 * k)) ^ m[i + k]) & mask;
                    m[i] ^= t << (8 * k);
                    m[i + k] ^= t;
                }
            }
            for (j, v) in m.iter().enumerate() {
                let o = (tx + j) * ds + ty;
                dst[o..o + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
    }
    // The right and bottom remainders.
    for y in 0..h {
        let xs = if y < h8 { w8 } else { 0 };
        for x in xs..w {
            dst[x * ds + y] = src[y * ss + x];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::noise_frame;
    use super::*;

    #[test]
    fn blur_internals_are_exact() {
        // The multiply-and-shift division, for every sum of every 16-bit radius and some 32-bit ones.
        for d in (3u32..=257).step_by(2) {
            let Some(m) = <u16 as Acc>::divisor(d) else {
                assert!(d > 201, "no 16-bit divisor for {d}");
                continue;
            };
            assert!(
                (0..=255 * d).all(|a| (a as u16).mean(m) as u32 == (a + d / 2) / d),
                "{d}"
            );
        }
        assert!(
            <u16 as Acc>::divisor(257).is_none(),
            "the sums would overflow"
        );
        for d in [3u32, 203, 259, 433, 865, 2161, 65535] {
            let m = <u32 as Acc>::divisor(d).unwrap();
            assert!(
                (0..=255 * d).all(|a| a.mean(m) as u32 == (a + d / 2) / d),
                "{d}"
            );
        }
        // The 16- and 32-bit sums agree.
        let f = noise_frame(57, 41, 19);
        let (mut a, mut b) = (vec![0u8; 57 * 41], vec![0u8; 57 * 41]);
        let (d16, d32) = (<u16 as Acc>::divisor(61), <u32 as Acc>::divisor(61));
        box_cols::<u16>(
            &f.y,
            57,
            &mut a,
            57,
            [57, 41],
            30,
            d16.unwrap(),
            &mut Vec::new(),
        );
        box_cols::<u32>(
            &f.y,
            57,
            &mut b,
            57,
            [57, 41],
            30,
            d32.unwrap(),
            &mut Vec::new(),
        );
        assert_eq!(a, b);
        // The transpose, with remainders on both sides.
        for (w, h) in [(8, 8), (19, 13), (5, 3), (16, 9)] {
            let src = noise_frame(w + 3, h, 20).y;
            let mut dst = vec![0u8; w * h];
            transpose(&src, w + 3, &mut dst, h, w, h);
            for y in 0..h {
                for x in 0..w {
                    assert_eq!(dst[x * h + y], src[y * (w + 3) + x], "{w}x{h} at {x},{y}");
                }
            }
        }
    }
}
