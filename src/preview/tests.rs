//! The preview's drawing, colours, keys, layout and snapshot names (the window itself is tested
//! under Xvfb by `tests/preview.rs`).

use super::*;
use crate::frame::{ColorMatrix, ColorRange};
use rand::{Rng, SeedableRng};

fn random_frame(w: usize, h: usize, seed: u64) -> Yuv420 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut f = Yuv420::new(w, h);
    for p in f.y.iter_mut().chain(f.u.iter_mut()).chain(f.v.iter_mut()) {
        *p = rng.gen();
    }
    f
}

fn specs() -> Vec<ColorSpec> {
    let mut v = Vec::new();
    for matrix in [ColorMatrix::Bt601, ColorMatrix::Bt709] {
        for range in [ColorRange::Limited, ColorRange::Full] {
            v.push(ColorSpec { matrix, range });
        }
    }
    v
}

fn channels(p: u32) -> [u8; 3] {
    [(p >> 16) as u8, (p >> 8) as u8, p as u8]
}

fn assert_close(got: u32, want: &image::Rgb<u8>, tol: i32, at: &str) {
    let g = channels(got);
    for c in 0..3 {
        assert!(
            (g[c] as i32 - want[c] as i32).abs() <= tol,
            "{at}: fast path {g:?}, to_rgb {:?} (tolerance ±{tol})",
            want.0
        );
    }
}

#[test]
fn fast_path_matches_to_rgb_at_full_size() {
    // Odd sizes exercise the last chroma column and row.
    let f = random_frame(67, 41, 7);
    for spec in specs() {
        let want = f.to_rgb(spec);
        let mut buf = vec![0u32; 67 * 41];
        blit_yuv(&f, spec, &mut buf, 67, 0, 0, 67, 41);
        for (x, y, p) in want.enumerate_pixels() {
            let at = format!("{spec:?} ({x}, {y})");
            assert_close(buf[y as usize * 67 + x as usize], p, 1, &at);
        }
    }
}

#[test]
fn fast_path_matches_to_rgb_when_downscaled_into_a_larger_buffer() {
    let f = random_frame(160, 90, 11);
    let spec = ColorSpec::default();
    let want = f.to_rgb(spec);
    let (stride, x0, y0, w, h) = (100, 30, 5, 64, 36);
    let mut buf = vec![0xDEAD_BEEFu32; stride * 50];
    blit_yuv(&f, spec, &mut buf, stride, x0, y0, w, h);
    let (xs, ys) = (sample_positions(160, w), sample_positions(90, h));
    for (i, p) in buf.iter().enumerate() {
        let (x, y) = (i % stride, i / stride);
        if (x0..x0 + w).contains(&x) && (y0..y0 + h).contains(&y) {
            let (sx, sy) = (xs[x - x0], ys[y - y0]);
            assert_close(*p, want.get_pixel(sx as u32, sy as u32), 2, "in the pane");
        } else {
            assert_eq!(*p, 0xDEAD_BEEF, "({x}, {y}) outside the pane was written");
        }
    }
}

#[test]
fn downscaling_samples_the_centre_of_each_footprint() {
    assert_eq!(sample_positions(5, 5), vec![0, 1, 2, 3, 4]);
    assert_eq!(sample_positions(1280, 640)[..3], [1, 3, 5]);
    assert_eq!(*sample_positions(1280, 640).last().unwrap(), 1279);
    assert_eq!(sample_positions(720, 360)[0], 1);
}

#[test]
fn layout_fits_the_pane_limits_and_never_upscales() {
    let l = Layout::new(1280, 720, (640, 720));
    assert_eq!(
        (l.pane_width, l.pane_height, l.width, l.height),
        (640, 360, 1280, 360)
    );
    let l = Layout::new(320, 240, (640, 720));
    assert_eq!((l.pane_width, l.pane_height, l.width), (320, 240, 640));
    let l = Layout::new(720, 1280, (640, 720));
    assert_eq!((l.pane_width, l.pane_height), (405, 720));
    assert_eq!(Layout::new(1280, 720, (640, 720)).overlay_scale(), 1);
    assert_eq!(Layout::new(3840, 2160, (1920, 1080)).overlay_scale(), 2);
}

#[test]
fn config_rejects_tiny_panes_with_the_value_and_range() {
    let e = PreviewConfig::new("t")
        .with_max_pane_size(8, 480)
        .validate()
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "preview config error: max_pane_width 8 (expected >= 16, <= 8192)"
    );
    assert!(PreviewConfig::default().validate().is_ok());
}

#[test]
fn draw_text_writes_a_glyph_and_nothing_for_a_space() {
    let (w, h) = (40, 20);
    let mut buf = vec![0u32; w * h];
    draw_text(&mut buf, w, h, 2, 3, " ", 1, 0xFFFFFF);
    assert!(buf.iter().all(|&p| p == 0), "a space wrote pixels");

    draw_text(&mut buf, w, h, 2, 3, "A", 1, 0xFFFFFF);
    let set: Vec<(usize, usize)> = (0..w * h)
        .filter(|&i| buf[i] != 0)
        .map(|i| (i % w, i / w))
        .collect();
    assert!(set.len() > 10, "only {} pixels for 'A'", set.len());
    assert!(set
        .iter()
        .all(|&(x, y)| (2..10).contains(&x) && (3..11).contains(&y)));
    assert!(set.iter().all(|&(x, y)| buf[y * w + x] == 0xFFFFFF));

    // At 2x the same glyph covers four times the pixels.
    let mut big = vec![0u32; w * h];
    draw_text(&mut big, w, h, 0, 0, "A", 2, 1);
    assert_eq!(big.iter().filter(|&&p| p != 0).count(), 4 * set.len());
}

#[test]
fn draw_text_clips_at_every_edge() {
    let (w, h) = (20, 10);
    let mut buf = vec![0u32; w * h];
    // Starting inside, running off the right and bottom edges.
    draw_text(&mut buf, w, h, 14, 6, "WWWW", 2, 7);
    assert!(buf.contains(&7));
    // Entirely outside, and at absurd coordinates.
    let before = buf.clone();
    draw_text(&mut buf, w, h, 20, 0, "x", 1, 9);
    draw_text(&mut buf, w, h, 0, 10, "x", 1, 9);
    draw_text(&mut buf, w, h, usize::MAX, usize::MAX, "xyz", 3, 9);
    draw_text(&mut buf, w, h, 0, 0, "x", usize::MAX / 4, 9);
    assert!(buf[..].iter().zip(&before).all(|(a, b)| a == b || *a == 9));
    // A buffer smaller than w*h is left alone rather than indexed out of bounds.
    draw_text(&mut [0u32; 3], 20, 10, 0, 0, "x", 1, 9);
}

#[test]
fn unknown_characters_draw_as_a_question_mark() {
    assert_eq!(glyph('\u{2603}'), glyph('?'));
    assert_ne!(glyph('µ'), glyph('?'));
}

fn solid(w: usize, h: usize, rgb: [u8; 3], spec: ColorSpec) -> Yuv420 {
    Yuv420::from_rgb(
        &image::RgbImage::from_pixel(w as u32, h as u32, image::Rgb(rgb)),
        spec,
    )
}

#[test]
fn compose_places_panes_and_overlay_and_output_only_hides_the_source() {
    let spec = ColorSpec::default();
    let layout = Layout::new(320, 240, (640, 720));
    let src = solid(320, 240, [200, 40, 40], spec);
    let out = solid(320, 240, [40, 60, 200], spec);
    let (sc, oc) = (src.to_rgb(spec), out.to_rgb(spec));
    let (sc, oc) = (sc.get_pixel(0, 0), oc.get_pixel(0, 0));
    let mut buf = vec![0u32; layout.width * layout.height];
    let lines = vec!["fps 30.0".to_string()];
    compose(
        &mut buf,
        &layout,
        View::SideBySide,
        Some(&src),
        &out,
        spec,
        &lines,
    );
    let w = layout.width;
    let at = |buf: &[u32], x: usize, y: usize| buf[y * w + x];
    assert_close(at(&buf, 100, 200), sc, 1, "source pane");
    assert_close(at(&buf, 500, 200), oc, 1, "output pane");
    let light = (0..60 * 20)
        .filter(|i| at(&buf, i % 60, i / 60) == TEXT_COLOR)
        .count();
    assert!(light > 20, "{light} overlay text pixels");
    // The box darkens the picture under it.
    assert!(channels(at(&buf, 60, 2))[0] < sc[0] / 2);

    compose(
        &mut buf,
        &layout,
        View::OutputOnly,
        Some(&src),
        &out,
        spec,
        &[],
    );
    let src_px = buf.iter().filter(|&&p| {
        let c = channels(p);
        (c[0] as i32 - sc[0] as i32).abs() <= 2 && (c[1] as i32 - sc[1] as i32).abs() <= 2
    });
    assert_eq!(src_px.count(), 0, "output-only view shows source pixels");
    assert_close(at(&buf, 320, 120), oc, 1, "centred output");
    assert_eq!(at(&buf, 10, 120), 0);
    assert_eq!(at(&buf, 630, 120), 0);

    compose(&mut buf, &layout, View::SideBySide, None, &out, spec, &[]);
    assert!((0..320 * 240).any(|i| at(&buf, i % 320, i / 320) == LABEL_COLOR));
    assert_eq!(at(&buf, 5, 5), 0);
}

#[test]
fn snapshot_names_are_utc_timestamps() {
    assert_eq!(snapshot_name(0, 1), "fat-preview-19700101-000000Z-1.png");
    // 2024-02-29 12:34:56 UTC, a leap day.
    assert_eq!(
        snapshot_name(1_709_210_096, 3),
        "fat-preview-20240229-123456Z-3.png"
    );
    assert_eq!(civil_from_days(-1), (1969, 12, 31));
    assert_eq!(civil_from_days(11_016), (2000, 2, 29));
}

#[test]
fn key_taps_count_each_press_once_and_survive_a_release_before_the_poll() {
    let taps = Rc::new(RefCell::new(KeyTaps::default()));
    let mut cb = KeyTapCallback(taps.clone());
    cb.set_key_state(Key::Space, true);
    cb.set_key_state(Key::Space, true); // auto-repeat
    cb.set_key_state(Key::Space, false);
    cb.set_key_state(Key::Q, true);
    cb.set_key_state(Key::Q, false);
    cb.set_key_state(Key::Space, true);
    assert_eq!(taps.borrow().pressed, vec![Key::Space, Key::Q, Key::Space]);
}

#[test]
#[cfg(all(unix, not(target_os = "macos")))]
fn open_without_display_is_a_clear_error() {
    // The check `Preview::open` makes, on the values DISPLAY may have (the environment, which
    // other tests' threads share, is left alone).
    for unset in [None, Some("".into())] {
        let e = check_display(unset).unwrap_err();
        assert!(matches!(e, PreviewError::NoDisplay { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains("--no-window") && msg.contains("Xvfb"), "{msg}");
    }
    assert!(check_display(Some(":99".into())).is_ok());
}
