//! Tests of the whole render, and the fixtures the other files' tests share: a synthetic face on a
//! smooth, colourful photo, and seeded noise frames.

use super::*;
use crate::appearance::testutil::{delaunay, synthetic_face, LIPS};
use rand::{Rng, SeedableRng};

const SPEC: ColorSpec = ColorSpec {
    matrix: crate::frame::ColorMatrix::Bt709,
    range: crate::frame::ColorRange::Limited,
};

/// A smooth, colourful photo with a face at `neutral`.
fn photo(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        let (x, y) = (x as f64, y as f64);
        image::Rgb([
            (150.0 + 60.0 * (x * 0.05).sin()) as u8,
            (110.0 + 50.0 * (y * 0.07).cos()) as u8,
            (90.0 + 40.0 * ((x + y) * 0.03).sin()) as u8,
        ])
    })
}

/// A compositor for the face of [`photo`], its neutral shape, and the photo in YUV.
pub(super) struct Setup {
    pub(super) comp: Compositor,
    pub(super) neutral: Vec<Point>,
    pub(super) tex: Yuv420,
}

pub(super) fn setup(options: CompositeOptions) -> Setup {
    let neutral = synthetic_face([80.0, 80.0], 1.2);
    let mesh = delaunay(&neutral);
    let template = Template::new(&neutral, &mesh, 48).unwrap();
    let texture = FaceTexture::new(&photo(160, 160), &neutral, SPEC);
    let tex = texture.image.clone();
    let comp = Compositor::new(mesh, template, texture, options).unwrap();
    Setup { comp, neutral, tex }
}

/// Hard edge, no colour match, no mouth from the source, no smoothing.
pub(super) fn raw() -> CompositeOptions {
    CompositeOptions {
        feather: 0.0,
        color_match: false,
        mouth_from_source: false,
        color_smoothing: 0.0,
        forehead: 0.0,
    }
}

/// Pixel centres at least `margin` px inside the convex polygon `ring`.
pub(super) fn inside(ring: &[Point], p: Point, margin: f64) -> bool {
    let c = crate::geometry::centroid(ring);
    (0..ring.len()).all(|i| {
        let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let len = (ex * ex + ey * ey).sqrt();
        let s = ((p[0] - a[0]) * ey - (p[1] - a[1]) * ex) / len;
        let sc = (c[0] - a[0]) * ey - (c[1] - a[1]) * ex;
        s * sc.signum() > margin
    })
}

/// A `w`×`h` frame of luma `y` and neutral chroma.
fn grey_frame(w: usize, h: usize, y: u8) -> Yuv420 {
    let mut f = Yuv420::new(w, h);
    f.y.fill(y);
    f
}

/// Seeded uniform noise in all three planes.
pub(super) fn noise_frame(w: usize, h: usize, seed: u64) -> Yuv420 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut f = Yuv420::new(w, h);
    f.y.iter_mut()
        .chain(f.u.iter_mut())
        .chain(f.v.iter_mut())
        .for_each(|v| *v = rng.gen());
    f
}

#[test]
fn identity_render_reproduces_the_photo() {
    let mut s = setup(raw());
    let mut frame = noise_frame(160, 160, 1);
    let bb = s
        .comp
        .render(
            &mut frame,
            None,
            &s.neutral.clone(),
            None,
            MouthSource::None,
        )
        .unwrap();
    assert!(bb.x0 >= 0.0 && bb.x1 <= 160.0);
    let ring = &s.neutral[..24];
    let mut n = 0;
    for y in 0..160 {
        for x in 0..160 {
            if inside(ring, [x as f64, y as f64], 0.5) {
                // Identity affine: samples fall on pixel centres, exact up to f32 rounding.
                assert!(
                    (frame.y[y * 160 + x] as i32 - s.tex.y[y * 160 + x] as i32).abs() <= 1,
                    "{x},{y}"
                );
                n += 1;
            }
            let (cx, cy) = (x / 2, y / 2);
            if x % 2 == 0
                && y % 2 == 0
                && inside(ring, [2.0 * cx as f64 + 0.5, 2.0 * cy as f64 + 0.5], 0.5)
            {
                let i = cy * 80 + cx;
                assert!((frame.u[i] as i32 - s.tex.u[i] as i32).abs() <= 1);
                assert!((frame.v[i] as i32 - s.tex.v[i] as i32).abs() <= 1);
            }
        }
    }
    assert!(n > 7000, "{n}");
}

#[test]
fn pixels_outside_the_box_are_untouched_and_no_holes_inside() {
    let mut s = setup(CompositeOptions::default());
    let (w, h) = (301, 203); // odd sizes: chroma planes have a half block at the edge
    let orig = noise_frame(w, h, 2);
    let mut frame = orig.clone();
    let out: Vec<Point> = s
        .neutral
        .iter()
        .map(|p| [p[0] * 1.3 + 60.0, p[1] * 1.1 + 5.0])
        .collect();
    let src: Vec<Point> = out.iter().map(|p| [p[0] + 3.0, p[1] - 2.0]).collect();
    let delta = GrayF32 {
        width: 60,
        height: 70,
        data: vec![5.0; 4200],
    };
    let bb = s
        .comp
        .render(
            &mut frame,
            Some(&src),
            &out,
            Some(&delta),
            MouthSource::SameFrame(&src),
        )
        .unwrap();
    let (x0, y0, x1, y1) = (
        bb.x0 as usize,
        bb.y0 as usize,
        bb.x1 as usize,
        bb.y1 as usize,
    );
    for y in 0..h {
        for x in 0..w {
            if !(x0..x1).contains(&x) || !(y0..y1).contains(&y) {
                assert_eq!(frame.y[y * w + x], orig.y[y * w + x], "{x},{y}");
            }
        }
    }
    let cw = frame.chroma_width();
    for cy in 0..frame.chroma_height() {
        for cx in 0..cw {
            if !(x0 / 2..x1.div_ceil(2)).contains(&cx) || !(y0 / 2..y1.div_ceil(2)).contains(&cy) {
                assert_eq!(frame.u[cy * cw + cx], orig.u[cy * cw + cx]);
                assert_eq!(frame.v[cy * cw + cx], orig.v[cy * cw + cx]);
            }
        }
    }
    // Deep inside, the frame is replaced by the smooth face: no noise pixel survives (a hole).
    let ring: Vec<Point> = out[..24].to_vec();
    let feather = 0.06 * 1.3 * 96.0;
    for y in 0..h {
        for x in 1..w - 1 {
            let q = [x as f64, y as f64];
            if inside(&ring, q, feather + 2.0) && !inside(&out[LIPS], q, -3.0) {
                let (a, b, c) = (
                    frame.y[y * w + x - 1] as i32,
                    frame.y[y * w + x] as i32,
                    frame.y[y * w + x + 1] as i32,
                );
                assert!((2 * b - a - c).abs() < 30, "rough at {x},{y}: {a} {b} {c}");
            }
        }
    }
}

#[test]
fn constant_delta_raises_luma_inside() {
    let mut s = setup(raw());
    let mut base = Yuv420::new(160, 160);
    s.comp
        .render(&mut base, None, &s.neutral.clone(), None, MouthSource::None)
        .unwrap();
    let mut lifted = Yuv420::new(160, 160);
    let t = s.comp.template().clone();
    let mut delta = GrayF32::new(1, 1);
    t.to_image(&vec![12.0; t.d()], &mut delta);
    s.comp
        .render(
            &mut lifted,
            None,
            &s.neutral.clone(),
            Some(&delta),
            MouthSource::None,
        )
        .unwrap();
    let ring = &s.neutral[..24];
    let mut n = 0;
    for y in 0..160 {
        for x in 0..160 {
            // The template image is zero outside its mask: stay 3 px (> 1 template px) inside.
            if inside(ring, [x as f64, y as f64], 3.0) && base.y[y * 160 + x] < 230 {
                let d = lifted.y[y * 160 + x] as i32 - base.y[y * 160 + x] as i32;
                assert!((d - 12).abs() <= 1, "{x},{y}: {d}");
                n += 1;
            }
        }
    }
    assert!(n > 5000);
    assert_eq!(base.u, lifted.u, "ΔY must not touch chroma");
}

#[test]
fn partial_and_degenerate_faces_do_not_panic() {
    let mut s = setup(CompositeOptions::default());
    let n = s.neutral.clone();
    let mut frame = noise_frame(100, 90, 3);
    for (dx, dy) in [
        (-60.0, 0.0),
        (0.0, -70.0),
        (40.0, 30.0),
        (-79.0, -79.0),
        (15.0, 10.0),
    ] {
        let out: Vec<Point> = n.iter().map(|p| [p[0] + dx, p[1] + dy]).collect();
        let b = s
            .comp
            .render(
                &mut frame,
                Some(&out),
                &out,
                None,
                MouthSource::SameFrame(&out),
            )
            .unwrap();
        assert!(b.x0 >= 0.0 && b.y0 >= 0.0 && b.x1 <= 100.0 && b.y1 <= 90.0);
    }
    let orig = frame.clone();
    let far: Vec<Point> = n.iter().map(|p| [p[0] + 1000.0, p[1]]).collect();
    let same = vec![[50.0, 50.0]; n.len()];
    let mut nan = n.clone();
    nan[7] = [f64::NAN, 3.0];
    let huge: Vec<Point> = n.iter().map(|p| [p[0] * 1e12, p[1] * 1e12]).collect();
    let line: Vec<Point> = n.iter().map(|p| [p[0], 40.0]).collect();
    for out in [&far, &same, &nan, &huge, &n[..10].to_vec(), &line] {
        assert!(s
            .comp
            .render(
                &mut frame,
                Some(out),
                out,
                None,
                MouthSource::SameFrame(out)
            )
            .is_none());
    }
    assert_eq!(frame, orig, "a refused render touched the frame");
    // Bad side inputs are ignored, not fatal.
    let d = GrayF32 {
        width: 0,
        height: 0,
        data: vec![],
    };
    assert!(s
        .comp
        .render(
            &mut frame,
            Some(&nan),
            &n,
            Some(&d),
            MouthSource::SameFrame(&nan)
        )
        .is_some());
    let tiny = Yuv420::new(1, 1);
    assert!(s
        .comp
        .render(
            &mut frame,
            Some(&same),
            &n,
            None,
            MouthSource::Image(&tiny, &n)
        )
        .is_some());
}

/// A larger scene for looking at: `cargo test --lib composite -- --ignored --nocapture`.
fn big_scene(
    frame_w: usize,
    frame_h: usize,
    face_scale: f64,
) -> (Compositor, Yuv420, Vec<Point>, Vec<Point>, GrayF32) {
    let neutral = synthetic_face([256.0, 256.0], 3.5);
    let mesh = delaunay(&neutral);
    let template = Template::new(&neutral, &mesh, 128).unwrap();
    let texture = FaceTexture::new(&photo(512, 512), &neutral, SPEC);
    let comp =
        Compositor::new(mesh, template.clone(), texture, CompositeOptions::default()).unwrap();
    let mut frame = Yuv420::new(frame_w, frame_h);
    for y in 0..frame_h {
        for x in 0..frame_w {
            frame.y[y * frame_w + x] = (60 + (x / 8 + y / 8) % 2 * 80) as u8;
        }
    }
    frame.u.fill(100);
    frame.v.fill(150);
    let (c, sn) = (0.15f64.cos(), 0.15f64.sin());
    let center = [frame_w as f64 / 2.0, frame_h as f64 / 2.0];
    let out: Vec<Point> = synthetic_face([0.0, 0.0], face_scale)
        .iter()
        .enumerate()
        .map(|(i, p)| {
            // Open the mouth a little: the lower lip points move down.
            let p = if LIPS.contains(&i) && p[1] > 25.0 * face_scale {
                [p[0], p[1] * 1.2]
            } else {
                *p
            };
            [
                center[0] + c * p[0] - sn * p[1],
                center[1] + sn * p[0] + c * p[1],
            ]
        })
        .collect();
    let mut delta = GrayF32::new(1, 1);
    let vals: Vec<f32> = template
        .pixels
        .iter()
        .map(|&p| 25.0 * ((p as usize % template.width) as f32 * 0.2).sin().max(0.0))
        .collect();
    template.to_image(&vals, &mut delta);
    (comp, frame, out.clone(), out, delta)
}

#[test]
#[ignore = "writes pictures to look at, asserts nothing; it stays here until Compositor and the test faces have a `bench`-feature surface an example can use"]
fn render_png_for_inspection() {
    let (mut comp, mut frame, out, src, delta) = big_scene(640, 480, 3.2);
    comp.render(
        &mut frame,
        Some(&src),
        &out,
        Some(&delta),
        MouthSource::SameFrame(&src),
    )
    .unwrap();
    let path = std::env::temp_dir().join("fat_composite.png");
    let rgb = frame.to_rgb(SPEC);
    rgb.save(&path).unwrap();
    // The jaw edge, 4× nearest-neighbour, to look for seams.
    let crop = image::imageops::crop_imm(&rgb, 200, 300, 140, 110).to_image();
    let zoom = image::imageops::resize(&crop, 560, 440, image::imageops::FilterType::Nearest);
    zoom.save(std::env::temp_dir().join("fat_composite_jaw.png"))
        .unwrap();
    // A flat photo with a hard edge: a hole or a double blend on a shared edge would show.
    let (mut comp, mut frame, out, src, _) = big_scene(640, 480, 3.2);
    comp.texture.image.y.fill(180);
    comp.texture.image.u.fill(128);
    comp.texture.image.v.fill(128);
    comp.options = raw();
    comp.render(&mut frame, Some(&src), &out, None, MouthSource::None)
        .unwrap();
    let flat = std::env::temp_dir().join("fat_composite_flat.png");
    frame.to_rgb(SPEC).save(&flat).unwrap();
    eprintln!("wrote {} (+ _jaw, _flat)", path.display());
}

#[test]
#[ignore = "prints a time, asserts nothing; belongs in benches/stages.rs once Compositor and the test faces have a `bench`-feature surface"]
fn render_timing_500px_face_1080p() {
    let (mut comp, frame, out, src, delta) = big_scene(1920, 1080, 5.0);
    let mut f = frame.clone();
    for (name, opts, with_delta) in [
        ("default + ΔY", CompositeOptions::default(), true),
        ("default", CompositeOptions::default(), false),
        (
            "default, hard edge",
            CompositeOptions {
                feather: 0.0,
                ..CompositeOptions::default()
            },
            false,
        ),
        ("hard edge, no colour, no mouth", raw(), false),
    ] {
        comp.options = opts;
        // The machine is shared: report the best of 10 batches of 10 (and the median).
        let mut bb = None;
        let mut times: Vec<f64> = (0..10)
            .map(|_| {
                let t0 = std::time::Instant::now();
                for _ in 0..10 {
                    bb = comp.render(
                        &mut f,
                        Some(&src),
                        &out,
                        with_delta.then_some(&delta),
                        MouthSource::SameFrame(&src),
                    );
                }
                t0.elapsed().as_secs_f64() / 10.0 * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        eprintln!(
            "render ({name}): best {:.3} ms, median {:.3} ms per frame, box {:?}",
            times[0], times[5], bb
        );
    }
}

/// The reference face 120 px across in a 240×240 photo whose rows are bright skin up to `skin_top`
/// and dark hair above it, with its compositor, its shape and the forehead's extended shapes.
fn forehead_scene(height: f64, streaks: bool) -> (Compositor, Vec<Point>, Vec<Point>, Vec<Point>) {
    let shape: Vec<Point> = crate::geometry::reference::neutral_66()
        .iter()
        .map(|p| [120.0 + 120.0 * p[0], 130.0 + 120.0 * p[1]])
        .collect();
    let mesh = Mesh::from_shape(&shape).unwrap();
    let strip = forehead::Forehead::of(&mesh, 66).unwrap();
    let (mut out, mut on_photo) = (Vec::new(), Vec::new());
    assert!(strip.extend(&shape, height, &mut out, Some(&mut Vec::new())));
    assert!(strip.extend(&shape, height * PHOTO_HEIGHT, &mut on_photo, None));
    // Skin up to 0.35 eye distances above the photo's strip (beyond the reach of the strip's blur,
    // three box blurs of a tenth of it), hair above that.
    let iod = forehead::eye_distance(&shape);
    let skin_top = on_photo[66..].iter().map(|p| p[1]).fold(f64::MAX, f64::min) - 0.35 * iod;
    assert!(
        skin_top > out[66..].iter().map(|p| p[1]).fold(f64::MAX, f64::min) + 5.0,
        "the output's strip must reach into the photo's hair for the test to mean anything"
    );
    // With `streaks`, a fringe's strands over the skin above the brows: a dark column every 8 px.
    let brow_top = shape[17..27].iter().map(|p| p[1]).fold(f64::MAX, f64::min);
    let photo = image::RgbImage::from_fn(240, 240, |x, y| {
        let strand = streaks && x % 8 == 0 && (y as f64) < brow_top - 1.0;
        let v = if (y as f64) < skin_top || strand {
            30
        } else {
            200
        };
        image::Rgb([v, v, v])
    });
    let template = Template::new(&shape, &mesh, 48).unwrap();
    let texture = FaceTexture::new(&photo, &shape, SPEC);
    let comp = Compositor::new(
        mesh,
        template,
        texture,
        CompositeOptions {
            forehead: height,
            ..raw()
        },
    )
    .unwrap();
    (comp, shape, out, on_photo)
}

#[test]
fn the_forehead_is_drawn_above_the_brows_from_the_photos_skin_not_its_hair() {
    let (mut comp, shape, out, _) = forehead_scene(0.9, false);
    let grey = |f: &Yuv420, p: Point| f.y[p[1].round() as usize * f.width + p[0].round() as usize];
    let blank = grey_frame(240, 240, 128);
    let skin = Yuv420::from_rgb(
        &image::RgbImage::from_pixel(2, 2, image::Rgb([200; 3])),
        SPEC,
    )
    .y[0];
    let mut f = blank.clone();
    let bb = comp
        .render(&mut f, None, &shape, None, MouthSource::None)
        .unwrap();
    // The strip between each boundary point and its point above: the photo's skin, never its hair.
    let n = out.len() - 66;
    let lows = &out[..66];
    let mut checked = 0;
    for (k, hi) in out[66..].iter().enumerate() {
        if k == 0 || k == n - 1 {
            continue; // the jaw ends' strip is thin
        }
        // The boundary point below is the one whose strip point this is: straight below (level eyes).
        let lo = lows
            .iter()
            .filter(|p| (p[0] - hi[0]).abs() < 1e-6)
            .fold([0.0, f64::MIN], |a, p| if p[1] > a[1] { *p } else { a });
        for t in [0.25, 0.5, 0.75] {
            let p = [hi[0], lo[1] + t * (hi[1] - lo[1])];
            let v = grey(&f, p);
            assert!(
                (v as i32 - skin as i32).abs() <= 2,
                "{p:?}: {v} (skin {skin})"
            );
            checked += 1;
        }
    }
    assert!(checked >= 24, "{checked}");
    // The touched box reaches the strip's top; above it, nothing is touched.
    let top = out[66..].iter().map(|p| p[1]).fold(f64::MAX, f64::min);
    assert!(bb.y0 <= top && bb.y0 > top - 4.0, "{} vs {top}", bb.y0);
    for y in 0..(top - 2.0) as usize {
        assert!(
            f.y[y * 240..(y + 1) * 240].iter().all(|&v| v == 128),
            "row {y}"
        );
    }

    // Without the forehead nothing above the brows is drawn.
    comp.set_options(raw());
    let mut g = blank.clone();
    comp.render(&mut g, None, &shape, None, MouthSource::None)
        .unwrap();
    let brow_top = shape[17..27].iter().map(|p| p[1]).fold(f64::MAX, f64::min);
    for y in 0..(brow_top - 1.0) as usize {
        assert!(
            g.y[y * 240..(y + 1) * 240].iter().all(|&v| v == 128),
            "row {y}"
        );
    }
}

#[test]
fn the_predicted_change_fades_out_up_the_forehead_without_a_seam() {
    // ΔY is defined on the template's face only: the strip must not index past it (a panic) and
    // gets none of it, and ΔY must not be cut off at the brows (a seam), while the face below the
    // brows gets all of it.
    let (mut comp, shape, out, _) = forehead_scene(0.9, false);
    let t = comp.template().clone();
    let mut delta = GrayF32::new(t.width, t.height);
    t.to_image(&vec![20.0; t.d()], &mut delta);
    let mut f = grey_frame(240, 240, 128);
    comp.render(&mut f, None, &shape, Some(&delta), MouthSource::None)
        .unwrap();
    let skin = Yuv420::from_rgb(
        &image::RgbImage::from_pixel(2, 2, image::Rgb([200; 3])),
        SPEC,
    )
    .y[0];
    let at =
        |x: f64, y: f64| f.y[y.round() as usize * 240 + x.round() as usize] as i32 - skin as i32;
    // Between the eyes (the nose's top point): the skin plus the change.
    let bridge = shape[27];
    assert!(
        (at(bridge[0], bridge[1]) - 20).abs() <= 2,
        "{}",
        at(bridge[0], bridge[1])
    );
    // Up the middle of the face from the bridge to the strip's top: the change falls from all of it
    // to none, a little at a time (a seam would be all of it at once).
    let mid = out[66 + (out.len() - 66) / 2];
    assert!(
        at(mid[0], mid[1] + 2.0).abs() <= 1,
        "{}",
        at(mid[0], mid[1] + 2.0)
    );
    let column: Vec<i32> = ((mid[1] + 2.0) as usize..bridge[1] as usize)
        .map(|y| at(mid[0], y as f64))
        .collect();
    for w in column.windows(2) {
        assert!(
            w[1] >= w[0] - 1 && w[1] - w[0] <= 4,
            "a step {w:?} in {column:?}"
        );
    }
    // A face moved up so that its forehead leaves the frame is still drawn, clipped.
    let up: Vec<Point> = shape.iter().map(|p| [p[0], p[1] - 60.0]).collect();
    let mut g = f.clone();
    assert!(comp
        .render(&mut g, None, &up, Some(&delta), MouthSource::None)
        .is_some());
}

#[test]
fn every_pixel_of_the_feathered_edge_is_blended_by_its_own_alpha() {
    // A white photo drawn on a black frame with a wide feather: each pixel must be black + α·white
    // with α the smoothstep of its distance inside the hull over the feather width, computed here
    // directly. (A span that began right of a row's fully-opaque interval once drew its first pixel
    // at full alpha: thin bright lines along the triangles' edges in the feathered band.)
    let neutral = synthetic_face([80.0, 80.0], 1.2);
    let mesh = delaunay(&neutral);
    let template = Template::new(&neutral, &mesh, 48).unwrap();
    let white = image::RgbImage::from_pixel(160, 160, image::Rgb([255; 3]));
    let texture = FaceTexture::new(&white, &neutral, SPEC);
    let options = CompositeOptions {
        feather: 0.2,
        ..raw()
    };
    let mut comp = Compositor::new(mesh, template, texture, options).unwrap();
    // The face a little turned and off-centre, so that spans start all along the band.
    let (c, th) = ([80.0, 80.0], 0.3f64);
    let out: Vec<Point> = neutral
        .iter()
        .map(|p| {
            let (x, y) = (p[0] - c[0], p[1] - c[1]);
            [
                83.3 + x * th.cos() - y * th.sin(),
                78.6 + x * th.sin() + y * th.cos(),
            ]
        })
        .collect();
    let mut frame = grey_frame(160, 160, 16);
    comp.render(&mut frame, None, &out, None, MouthSource::None)
        .unwrap();
    let ring: Vec<Point> = out[..24].to_vec(); // the outline is the hull (see mask.rs's test)
    let bb = BBox::of(&out).unwrap();
    let feather = 0.2 * bb.width().max(bb.height());
    let (mut band, mut worst) = (0, 0.0f64);
    for y in 0..160 {
        for x in 0..160 {
            let p = [x as f64, y as f64];
            if !inside(&ring, p, 0.0) {
                continue;
            }
            let d = (0..ring.len())
                .map(|i| {
                    let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
                    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
                    ((p[0] - a[0]) * ey - (p[1] - a[1]) * ex).abs() / ex.hypot(ey)
                })
                .fold(f64::MAX, f64::min);
            let t = (d / feather).clamp(0.0, 1.0);
            let alpha = t * t * (3.0 - 2.0 * t);
            let want = 16.0 + alpha * 219.0;
            let got = frame.y[y * 160 + x] as f64;
            if alpha < 0.95 {
                band += 1;
            }
            worst = worst.max((got - want).abs());
        }
    }
    assert!(band > 500, "the band holds {band} pixels");
    assert!(worst <= 12.0, "a pixel is {worst} levels off its blend");
}

#[test]
fn a_fringe_over_the_photos_forehead_does_not_become_streaks() {
    // Dark strands every 8 px over the photo's skin above the brows: stretched up the strip as they
    // are, they would be dark streaks; the strip's photo is blurred, so a row across the strip's
    // middle varies by a fraction of the strands' contrast (170 levels).
    let (mut comp, shape, out, _) = forehead_scene(0.9, true);
    let mut f = grey_frame(240, 240, 128);
    comp.render(&mut f, None, &shape, None, MouthSource::None)
        .unwrap();
    let mid = out[66 + (out.len() - 66) / 2];
    let brow_top = shape[17..27].iter().map(|p| p[1]).fold(f64::MAX, f64::min);
    let y = ((mid[1] + brow_top) / 2.0).round() as usize;
    let xs = (mid[0] - 25.0) as usize..(mid[0] + 25.0) as usize;
    let row: Vec<u8> = xs.map(|x| f.y[y * 240 + x]).collect();
    let (lo, hi) = (*row.iter().min().unwrap(), *row.iter().max().unwrap());
    assert!(hi - lo <= 25, "row {y}: {row:?}");
    assert!(lo > 128, "drawn: {row:?}");
}
