//! Normalization onto the common template: the Procrustes mean of the neutral shapes that defines
//! the template, the alignment of each face to it, the luminance of an image (BT.601), and the
//! decoding of the images on a few threads, each reduced at once to its d values on the template so
//! that no full image is kept.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::Entry;
use crate::appearance::{GrayF32, Template};
use crate::geometry::{Mesh, Similarity};
use crate::Point;

/// The Procrustes mean of shapes: each aligned (similarity, all points) to the current mean, averaged,
/// and the mean put back in the reference's frame, three times, starting from `reference`.
pub(super) fn procrustes_mean(shapes: &[Vec<Point>], reference: &[Point]) -> Option<Vec<Point>> {
    let mut mean = reference.to_vec();
    for _ in 0..3 {
        let mut acc = vec![[0.0; 2]; reference.len()];
        let mut n = 0usize;
        for s in shapes {
            if let Some(sim) = Similarity::fit(s, &mean, None) {
                for (a, p) in acc.iter_mut().zip(sim.apply_all(s)) {
                    a[0] += p[0];
                    a[1] += p[1];
                }
                n += 1;
            }
        }
        if n == 0 {
            return None;
        }
        let avg: Vec<Point> = acc
            .iter()
            .map(|a| [a[0] / n as f64, a[1] / n as f64])
            .collect();
        // Without re-anchoring, the mean's scale and rotation would drift between rounds.
        mean = Similarity::fit(&avg, reference, None)?.apply_all(&avg);
    }
    Some(mean)
}

/// The mesh of the mean neutral shape (its mouth closed; see [`Mesh::of_neutral`]).
pub(super) fn mesh_of_mean(mean: &[Point]) -> Result<Mesh, crate::geometry::GeometryError> {
    Mesh::of_neutral(mean)
}

/// The face's landmarks in the template's frame.
pub(super) fn to_template(template: &Template, points: &[Point]) -> Option<Vec<Point>> {
    Similarity::fit(points, &template.shape, None).map(|s| s.apply_all(points))
}

/// Image luminance on a 0..255 scale (BT.601 weights for colour).
pub fn luma_of(img: &image::DynamicImage) -> GrayF32 {
    luminance(img.clone())
}

/// Image luminance on a 0..255 scale (BT.601 weights for colour).
pub(super) fn luminance(img: image::DynamicImage) -> GrayF32 {
    use image::DynamicImage as D;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f32> = match img {
        D::ImageLuma8(g) => g.into_raw().into_iter().map(f32::from).collect(),
        D::ImageLuma16(g) => g
            .into_raw()
            .into_iter()
            .map(|v| f32::from(v) / 257.0)
            .collect(),
        D::ImageLumaA8(g) => g.pixels().map(|p| f32::from(p[0])).collect(),
        other => other
            .to_rgb8()
            .pixels()
            .map(|p| 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
            .collect(),
    };
    GrayF32 {
        width: w,
        height: h,
        data,
    }
}

/// Decodes one image and warps its luminance onto the template.
pub(super) fn read_appearance(
    template: &Template,
    image: &Path,
    points: &[Point],
) -> Result<Vec<f32>, String> {
    let img = image::open(image).map_err(|e| format!("cannot decode image: {e}"))?;
    let grey = luminance(img);
    let bb = crate::geometry::BBox::of(points).ok_or("landmarks not finite")?;
    if bb.x1 < 0.0 || bb.y1 < 0.0 || bb.x0 >= grey.width as f64 || bb.y0 >= grey.height as f64 {
        return Err(format!(
            "landmarks lie outside the {}x{} image",
            grey.width, grey.height
        ));
    }
    let mut out = vec![0.0f32; template.d()];
    template.warp_from(&grey, points, &mut out);
    Ok(out)
}

pub(super) fn progress_bar(len: usize) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len as u64);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} images ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    pb.set_message("loading");
    pb
}

/// Decodes `jobs` (entry index, points) on the machine's cores; results in `jobs` order.
pub(super) fn decode_all(
    template: &Template,
    entries: &[Entry],
    jobs: &[(usize, Vec<Point>)],
    progress: bool,
) -> Vec<Result<Vec<f32>, String>> {
    let bar = progress.then(|| progress_bar(jobs.len()));
    let threads = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .clamp(1, 8)
        .min(jobs.len().max(1));
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<Result<Vec<f32>, String>>> = vec![None; jobs.len()];
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some((i, pts)) = jobs.get(k) else {
                            break;
                        };
                        mine.push((k, read_appearance(template, &entries[*i].image, pts)));
                        if let Some(pb) = &bar {
                            pb.inc(1);
                        }
                    }
                    mine
                })
            })
            .collect();
        for h in handles {
            // A panicking decoder leaves its jobs as None, reported below as skips.
            if let Ok(mine) = h.join() {
                for (k, r) in mine {
                    results[k] = Some(r);
                }
            }
        }
    });
    if let Some(pb) = bar {
        pb.finish_and_clear();
    }
    results
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err("image decoder failed".into())))
        .collect()
}
