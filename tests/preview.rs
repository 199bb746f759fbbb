//! The preview window on a real X server: Xvfb is started for each test, the window is shown there and
//! the screen is grabbed with ffmpeg's x11grab to check what a person would see. Tests that need Xvfb
//! print "skipping: Xvfb not installed" and pass when it is not on PATH; with xdotool installed as well,
//! keys are typed into the window.
//!
//! The window reads DISPLAY from the process environment, which all test threads share, so every test
//! here holds `X_LOCK` for its whole run.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use fat::frame::{ColorSpec, Yuv420};
use fat::preview::{Preview, PreviewConfig, PreviewError, PreviewEvent, View};

static X_LOCK: Mutex<()> = Mutex::new(());

const SCREEN: (usize, usize) = (1600, 900);

fn lock() -> MutexGuard<'static, ()> {
    X_LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn on_path(tool: &str) -> bool {
    std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
        .unwrap_or(false)
}

/// A running Xvfb, stopped on drop (also when the test fails).
struct Xvfb {
    child: Child,
    n: u32,
    display: String,
}

impl Xvfb {
    /// Starts Xvfb on the first free display from :90 and points DISPLAY at it; `None` (with the skip
    /// message) when Xvfb is not installed.
    fn start() -> Option<Xvfb> {
        if !on_path("Xvfb") {
            common::skip("skipping: Xvfb not installed");
            return None;
        }
        let screen = format!("{}x{}x24", SCREEN.0, SCREEN.1);
        for n in 90..140 {
            if display_in_use(n) {
                continue;
            }
            // `-displayfd 1`: Xvfb writes the display number to its stdout once it accepts
            // connections (a socket file alone may be a stale one).
            let mut child = Command::new("Xvfb")
                .arg(format!(":{n}"))
                .args([
                    "-screen",
                    "0",
                    &screen,
                    "-nolisten",
                    "tcp",
                    "-displayfd",
                    "1",
                ])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .expect("spawning Xvfb");
            let stdout = child.stdout.take().unwrap();
            let x = Xvfb {
                child,
                n,
                display: format!(":{n}"),
            };
            let (tx, rx) = std::sync::mpsc::channel();
            std::thread::spawn(move || {
                let mut line = String::new();
                let _ =
                    std::io::BufRead::read_line(&mut std::io::BufReader::new(stdout), &mut line);
                let _ = tx.send(line);
            });
            match rx.recv_timeout(Duration::from_secs(10)) {
                Ok(line) if line.trim() == n.to_string() => {
                    std::env::set_var("DISPLAY", &x.display);
                    return Some(x);
                }
                // Exited (lost a race for this display number) or hung: drop it, try the next.
                _ => continue,
            }
        }
        panic!("could not start Xvfb on any display from :90 to :139");
    }

    /// The whole screen as RGB bytes, row by row (ffmpeg's x11grab, without the pointer).
    fn screenshot(&self) -> Vec<u8> {
        let size = format!("{}x{}", SCREEN.0, SCREEN.1);
        let out = Command::new("ffmpeg")
            .args([
                "-nostdin",
                "-loglevel",
                "error",
                "-f",
                "x11grab",
                "-draw_mouse",
                "0",
            ])
            .args(["-video_size", &size, "-i", &self.display])
            .args(["-frames:v", "1", "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .output()
            .expect("running ffmpeg (needed for the screenshot)");
        assert!(
            out.status.success(),
            "ffmpeg x11grab failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(out.stdout.len(), SCREEN.0 * SCREEN.1 * 3);
        out.stdout
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        // SIGTERM, so that Xvfb removes its socket and lock file; SIGKILL only if it does not stop.
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        let lock = PathBuf::from(format!("/tmp/.X{}-lock", self.n));
        if std::fs::read_to_string(&lock).is_ok_and(|s| s.trim() == pid) {
            let _ = std::fs::remove_file(&lock);
            let _ = std::fs::remove_file(format!("/tmp/.X11-unix/X{}", self.n));
        }
    }
}

/// Whether display `n` has a live server: its lock file names a running process. (A stale lock or
/// socket is no obstacle: Xvfb replaces them.)
fn display_in_use(n: u32) -> bool {
    std::fs::read_to_string(format!("/tmp/.X{n}-lock"))
        .is_ok_and(|pid| Path::new(&format!("/proc/{}", pid.trim())).exists())
}

fn solid(w: usize, h: usize, rgb: [u8; 3], spec: ColorSpec) -> Yuv420 {
    let img = image::RgbImage::from_pixel(w as u32, h as u32, image::Rgb(rgb));
    Yuv420::from_rgb(&img, spec)
}

fn rgb_of(p: u32) -> [u8; 3] {
    [(p >> 16) as u8, (p >> 8) as u8, p as u8]
}

fn close(a: [u8; 3], b: [u8; 3], tol: i32) -> bool {
    (0..3).all(|c| (a[c] as i32 - b[c] as i32).abs() <= tol)
}

/// The bounding box `(x0, y0, x1, y1)` (exclusive ends) and count of the screen's pixels of colour `c`.
fn find(shot: &[u8], c: [u8; 3]) -> Option<(usize, usize, usize, usize, usize)> {
    let mut bb: Option<(usize, usize, usize, usize, usize)> = None;
    for (i, p) in shot.chunks_exact(3).enumerate() {
        if p == c {
            let (x, y) = (i % SCREEN.0, i / SCREEN.0);
            let b = bb.get_or_insert((x, y, x + 1, y + 1, 0));
            *b = (
                b.0.min(x),
                b.1.min(y),
                b.2.max(x + 1),
                b.3.max(y + 1),
                b.4 + 1,
            );
        }
    }
    bb
}

fn save_shot(shot: &[u8], path: &Path) {
    image::RgbImage::from_raw(SCREEN.0 as u32, SCREEN.1 as u32, shot.to_vec())
        .unwrap()
        .save(path)
        .unwrap();
}

/// Shows the pair until `done` says so or `timeout` passes, gathering the events.
fn show_until(
    preview: &mut Preview,
    frames: (&Yuv420, &Yuv420),
    overlay: &[String],
    timeout: Duration,
    mut done: impl FnMut(&Preview, &[PreviewEvent]) -> bool,
) -> Vec<PreviewEvent> {
    let mut events = Vec::new();
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        let ev = preview
            .show(Some(frames.0), frames.1, ColorSpec::default(), overlay)
            .unwrap();
        events.extend(ev);
        if done(preview, &events) {
            break;
        }
        std::thread::sleep(Duration::from_millis(15));
    }
    events
}

#[test]
fn window_under_xvfb_shows_source_and_output_side_by_side_with_the_overlay() {
    let _guard = lock();
    let Some(x) = Xvfb::start() else { return };
    let spec = ColorSpec::default();
    let (src_rgb, out_rgb) = ([210, 60, 40], [40, 80, 220]);
    let src = solid(320, 240, src_rgb, spec);
    let out = solid(320, 240, out_rgb, spec);
    let overlay = vec!["fps 30.0".to_string()];
    let dir = tempfile::tempdir().unwrap();
    let config = PreviewConfig::new("fat preview test").with_save_dir(dir.path());
    let mut preview = Preview::open(config, 320, 240).unwrap();
    let layout = preview.layout();
    assert_eq!((layout.width, layout.height), (640, 240));

    show_until(
        &mut preview,
        (&src, &out),
        &overlay,
        Duration::from_millis(200),
        |_, _| false,
    );
    // What the window was given: the pane colours are those of `to_rgb` (the fast path's promise).
    let buf = preview.frame_buffer().to_vec();
    let src_px = rgb_of(buf[239 * 640 + 160]);
    let out_px = rgb_of(buf[239 * 640 + 480]);
    assert!(close(src_px, src.to_rgb(spec).get_pixel(0, 0).0, 1));
    assert!(close(out_px, out.to_rgb(spec).get_pixel(0, 0).0, 1));

    // The X server draws asynchronously: grab until the window is there.
    let mut shot = x.screenshot();
    for _ in 0..50 {
        if find(&shot, src_px).is_some() && find(&shot, out_px).is_some() {
            break;
        }
        preview.show(Some(&src), &out, spec, &overlay).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        shot = x.screenshot();
    }
    let shot_path = std::env::temp_dir().join("preview_shot.png");
    save_shot(&shot, &shot_path);
    eprintln!("screenshot: {}", shot_path.display());

    let (sx0, sy0, sx1, sy1, sn) = find(&shot, src_px).expect("source colour not on screen");
    let (ox0, oy0, ox1, oy1, on) = find(&shot, out_px).expect("output colour not on screen");
    assert_eq!((sx1 - sx0, sy1 - sy0), (320, 240), "source pane's extent");
    assert_eq!((ox1 - ox0, oy1 - oy0), (320, 240), "output pane's extent");
    assert_eq!(
        (ox0, oy0),
        (sx0 + 320, sy0),
        "output is right of the source"
    );
    assert_eq!(on, 320 * 240, "the output pane is whole");
    assert!(
        sn < 320 * 240 && sn > 300 * 240,
        "the overlay covers a corner of the source only"
    );

    // Light text on a dark box in the top-left corner of the window.
    let at = |x: usize, y: usize| {
        let i = 3 * (y * SCREEN.0 + x);
        [shot[i], shot[i + 1], shot[i + 2]]
    };
    let light = (0..90 * 20)
        .filter(|i| at(sx0 + i % 90, sy0 + i / 90).iter().all(|&c| c >= 0xE0))
        .count();
    assert!(light > 40, "only {light} light overlay pixels");
    assert!(at(sx0 + 1, sy0 + 1)[0] < src_px[0] / 2, "the box is dark");

    // The screen is the frame buffer, pixel for pixel, and `s` saves exactly that.
    for (i, &p) in buf.iter().enumerate() {
        let (x, y) = (i % 640, i / 640);
        assert_eq!(at(sx0 + x, sy0 + y), rgb_of(p), "screen ({x}, {y})");
    }
    let saved = preview.save_png(dir.path()).unwrap();
    let name = saved.file_name().unwrap().to_str().unwrap().to_string();
    assert!(
        name.starts_with("fat-preview-") && name.ends_with("-1.png"),
        "{name}"
    );
    let png = image::open(&saved).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (640, 240));
    for (x, y, p) in png.enumerate_pixels() {
        assert_eq!(
            p.0,
            at(sx0 + x as usize, sy0 + y as usize),
            "saved ({x}, {y})"
        );
    }
    // A second save in the same second does not overwrite the first.
    let again = preview.save_png(dir.path()).unwrap();
    assert_ne!(again, saved);

    // A frame of the wrong size is an error, not a panic.
    let small = Yuv420::new(160, 120);
    let e = preview.show(None, &small, spec, &[]).unwrap_err();
    assert!(matches!(e, PreviewError::Frame { .. }), "{e}");
    assert!(e.to_string().contains("160x120"), "{e}");
    assert!(preview.is_open());
}

#[test]
fn keys_typed_into_the_window_toggle_the_view_cycle_save_and_quit() {
    let _guard = lock();
    let Some(x) = Xvfb::start() else { return };
    if !on_path("xdotool") {
        common::skip("skipping: xdotool not installed");
        return;
    }
    let spec = ColorSpec::default();
    let src = solid(320, 240, [210, 60, 40], spec);
    let out = solid(320, 240, [40, 80, 220], spec);
    let dir = tempfile::tempdir().unwrap();
    let title = "fat preview keys";
    let config = PreviewConfig::new(title).with_save_dir(dir.path());
    let mut preview = Preview::open(config, 320, 240).unwrap();
    preview.show(Some(&src), &out, spec, &[]).unwrap();
    let src_px = rgb_of(preview.frame_buffer()[239 * 640 + 160]);

    // No window manager runs, so xdotool gives the window the focus itself; `key` sends a press and
    // its release at once, which the preview must not miss.
    let typed = |keys: &[&str]| {
        let status = Command::new("xdotool")
            .args(["search", "--sync", "--name", title, "windowfocus", "--sync"])
            .arg("key")
            .args(keys)
            .env("DISPLAY", &x.display)
            .status()
            .expect("running xdotool");
        assert!(status.success());
    };
    let frames = (&src, &out);
    let timeout = Duration::from_secs(5);

    typed(&["space"]);
    show_until(&mut preview, frames, &[], timeout, |p, _| {
        p.view() == View::OutputOnly
    });
    assert_eq!(preview.view(), View::OutputOnly);
    assert!(
        !preview.frame_buffer().iter().any(|&p| rgb_of(p) == src_px),
        "the output-only view still shows source pixels"
    );
    // And so does the screen.
    std::thread::sleep(Duration::from_millis(100));
    preview.show(Some(&src), &out, spec, &[]).unwrap();
    let mut gone = false;
    for _ in 0..20 {
        if find(&x.screenshot(), src_px).is_none() {
            gone = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        gone,
        "source pixels still on screen in the output-only view"
    );

    typed(&["m", "s"]);
    let events = show_until(&mut preview, frames, &[], timeout, |_, ev| ev.len() >= 2);
    assert_eq!(events.len(), 2, "{events:?}");
    assert_eq!(events[0], PreviewEvent::CycleMethod);
    let PreviewEvent::Saved(path) = &events[1] else {
        panic!("expected Saved, got {:?}", events[1]);
    };
    assert!(path.starts_with(dir.path()) && path.is_file(), "{path:?}");

    typed(&["space"]);
    show_until(&mut preview, frames, &[], timeout, |p, _| {
        p.view() == View::SideBySide
    });
    assert_eq!(preview.view(), View::SideBySide);

    typed(&["q"]);
    let events = show_until(&mut preview, frames, &[], timeout, |_, ev| !ev.is_empty());
    assert_eq!(events, vec![PreviewEvent::Quit]);
    typed(&["Escape"]);
    let events = show_until(&mut preview, frames, &[], timeout, |_, ev| !ev.is_empty());
    assert_eq!(events, vec![PreviewEvent::Quit]);
}

#[test]
fn opening_without_a_display_says_to_use_no_window_or_xvfb() {
    let _guard = lock();
    let saved = std::env::var_os("DISPLAY");
    // A display number with no server behind it, and no DISPLAY at all.
    std::env::set_var("DISPLAY", ":12345");
    let nothing_there = Preview::open(PreviewConfig::default(), 320, 240).unwrap_err();
    std::env::remove_var("DISPLAY");
    let unset = Preview::open(PreviewConfig::default(), 320, 240).unwrap_err();
    if let Some(d) = saved {
        std::env::set_var("DISPLAY", d);
    }
    for e in [nothing_there, unset] {
        assert!(matches!(e, PreviewError::NoDisplay { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains("--no-window") && msg.contains("Xvfb"), "{msg}");
    }
}

/// `fat live` itself under Xvfb: the window shows source | output, and `q` (typed with xdotool when
/// it is installed, else Ctrl-C) ends the run cleanly with its report.
#[test]
fn fat_live_opens_its_window_under_xvfb_and_quits_on_q() {
    let _guard = lock();
    let Some(x) = Xvfb::start() else { return };
    let samples = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples");
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("t.fatt");
    let st = Command::new(env!("CARGO_BIN_EXE_fat"))
        .args(["-q", "target", "--image"])
        .arg(samples.join("target.png"))
        .arg("--landmarks")
        .arg(samples.join("target.pts"))
        .arg("-o")
        .arg(&target)
        .status()
        .unwrap();
    assert!(st.success());
    let report = dir.path().join("live.json");
    let title_hint = "fat live";
    let mut child = Command::new(env!("CARGO_BIN_EXE_fat"))
        .args(["-q", "live", "--realtime", "--loop", "-i"])
        .arg(samples.join("clip.mp4"))
        .arg("--landmarks")
        .arg(samples.join("clip.csv"))
        .arg("--target")
        .arg(&target)
        .arg("--report")
        .arg(&report)
        .env("DISPLAY", &x.display)
        .current_dir(dir.path())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The 480x360 clip gives a 960x360 window: wait until the screen shows it.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut wide = 0;
    let mut shot = Vec::new();
    while Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(300));
        shot = x.screenshot();
        let row = SCREEN.1 / 2;
        wide = (0..SCREEN.0)
            .filter(|&c| {
                let p = &shot[(row * SCREEN.0 + c) * 3..][..3];
                p.iter().map(|&v| v as u32).sum::<u32>() > 30
            })
            .count();
        if wide >= 900 {
            break;
        }
    }
    save_shot(&shot, Path::new("/tmp/fat_live_shot.png"));
    assert!(
        (900..=980).contains(&wide),
        "the window is not on screen ({wide} lit pixels across the middle row)"
    );
    // Let it play for a moment (at 24 fps, about 20 frames) before quitting.
    std::thread::sleep(Duration::from_millis(800));
    if on_path("xdotool") {
        let status = Command::new("xdotool")
            .args([
                "search",
                "--sync",
                "--name",
                title_hint,
                "windowfocus",
                "--sync",
            ])
            .args(["key", "q"])
            .env("DISPLAY", &x.display)
            .status()
            .unwrap();
        assert!(status.success());
    } else {
        eprintln!("xdotool not installed: ending with Ctrl-C instead of q");
        let _ = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status();
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "fat live did not end on q");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{err}");
    let v = common::read_json(&report);
    assert!(v["frames"].as_u64().unwrap() > 5, "{v}");
    assert!(v["replaced"].as_u64().unwrap() > 5, "{v}");
}
