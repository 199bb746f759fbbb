//! The live preview window of `fat live`: the camera's frame and its de-identified version side by side,
//! with a text overlay of the caller's statistics, and a few keys.
//!
//! The module only draws and reads keys; the live pipeline paces it (one [`Preview::show`] per displayed
//! frame, nothing here sleeps) and composes the overlay lines. Keys, reported by `show`:
//!
//! | key        | effect                                                                        |
//! |------------|-------------------------------------------------------------------------------|
//! | `q`, `Esc` | [`PreviewEvent::Quit`] (so does closing the window)                           |
//! | `space`    | toggles [`View::SideBySide`] / [`View::OutputOnly`], at once, inside `show`   |
//! | `m`        | [`PreviewEvent::CycleMethod`]                                                 |
//! | `s`        | saves what is on screen as a PNG: [`PreviewEvent::Saved`] or `SaveFailed`     |
//!
//! [`View::OutputOnly`] never draws a pixel of the source, so it is the view to use when sharing the
//! screen.
//!
//! The window is an X11 window (minifb, whose x11-dl backend loads `libX11.so.6` and `libXcursor.so.1`
//! at run time, so building needs no X development package). Without an X display, [`Preview::open`]
//! fails with [`PreviewError::NoDisplay`]; Xvfb is a display.
//!
//! Frames go from YUV 4:2:0 straight into the window's 0RGB buffer ([`blit_yuv`]): nearest-sample
//! downscaling and integer table arithmetic whose coefficients come from [`ColorSpec::yuv_to_rgb`], so
//! the colours are those of [`Yuv420::to_rgb`] (within ±1) at a fraction of its cost.

use std::cell::RefCell;
use std::fs::OpenOptions;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{SystemTime, UNIX_EPOCH};

use font8x8::UnicodeFonts;
use image::ImageEncoder;
use minifb::{InputCallback, Key, ScaleMode, Window, WindowOptions};

use crate::frame::{ColorSpec, Yuv420};

/// Errors of the preview window. Messages start with "preview".
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    /// There is no X display to connect to (DISPLAY unset, or no server behind it).
    #[error("preview: no display for the window ({reason}); run with --no-window, or under Xvfb (e.g. `xvfb-run fat live …`)")]
    NoDisplay { reason: String },
    /// The window system refused the window.
    #[error("preview: cannot open a {width}x{height} window: {message}")]
    Window {
        width: usize,
        height: usize,
        message: String,
    },
    #[error("preview config error: {field} {value} (expected {expected})")]
    Config {
        field: &'static str,
        value: usize,
        expected: &'static str,
    },
    /// A frame given to [`Preview::show`] does not have the size the window was opened for, or its
    /// planes do not match its size.
    #[error("preview: {which} frame {got}, expected {expected}")]
    Frame {
        which: &'static str,
        got: String,
        expected: String,
    },
    #[error("preview: cannot update the window: {0}")]
    Update(String),
    #[error("preview: cannot save {}: {message}", path.display())]
    Save { path: PathBuf, message: String },
}

/// How the window is set up. `PreviewConfig::new(title)` gives the defaults below.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PreviewConfig {
    /// The window's title.
    pub title: String,
    /// A frame wider than this is shown downscaled (aspect kept) so that one pane is at most this wide.
    /// Default 640, so a 720p pair makes a 1280x360 window. Frames are never upscaled.
    pub max_pane_width: usize,
    /// Likewise for the height (for portrait video). Default 720.
    pub max_pane_height: usize,
    /// Where `s` writes its PNGs. Default `.`, the current directory.
    pub save_dir: PathBuf,
}

impl Default for PreviewConfig {
    fn default() -> Self {
        PreviewConfig::new("fat live")
    }
}

impl PreviewConfig {
    /// Smallest accepted `max_pane_width` / `max_pane_height`.
    pub const MIN_PANE: usize = 16;

    pub fn new(title: impl Into<String>) -> Self {
        PreviewConfig {
            title: title.into(),
            max_pane_width: 640,
            max_pane_height: 720,
            save_dir: PathBuf::from("."),
        }
    }

    pub fn with_max_pane_size(mut self, width: usize, height: usize) -> Self {
        self.max_pane_width = width;
        self.max_pane_height = height;
        self
    }

    pub fn with_save_dir(mut self, dir: impl Into<PathBuf>) -> Self {
        self.save_dir = dir.into();
        self
    }

    pub fn validate(&self) -> Result<(), PreviewError> {
        for (field, value) in [
            ("max_pane_width", self.max_pane_width),
            ("max_pane_height", self.max_pane_height),
        ] {
            if !(Self::MIN_PANE..=8192).contains(&value) {
                return Err(PreviewError::Config {
                    field,
                    value,
                    expected: ">= 16, <= 8192",
                });
            }
        }
        Ok(())
    }
}

/// What the window shows. `space` toggles it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Source on the left, output on the right.
    SideBySide,
    /// Only the output, centred; nothing of the source is drawn (safe for screen sharing).
    OutputOnly,
}

impl View {
    pub fn toggled(self) -> View {
        match self {
            View::SideBySide => View::OutputOnly,
            View::OutputOnly => View::SideBySide,
        }
    }
}

/// What the user asked for, as reported by [`Preview::show`] in the order of the key presses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PreviewEvent {
    /// `q`, `Esc`, or the window was closed. Reported at most once per `show`.
    Quit,
    /// `m`: switch to the next appearance method (the caller owns the list).
    CycleMethod,
    /// `s`: the screen was saved to this PNG.
    Saved(PathBuf),
    /// `s`: saving failed; the message is the [`PreviewError`]'s.
    SaveFailed(String),
}

/// Sizes of the window and of its two panes, for frames of a given size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub frame_width: usize,
    pub frame_height: usize,
    /// One pane: the frame downscaled to fit the config's maximum pane size.
    pub pane_width: usize,
    pub pane_height: usize,
    /// The window: two panes side by side.
    pub width: usize,
    pub height: usize,
}

impl Layout {
    pub fn new(frame_width: usize, frame_height: usize, max_pane: (usize, usize)) -> Layout {
        let (fw, fh) = (frame_width.max(1), frame_height.max(1));
        let (mw, mh) = max_pane;
        let (pw, ph) = if fw <= mw && fh <= mh {
            (fw, fh)
        } else if fw * mh >= fh * mw {
            // Width is the binding limit.
            (mw, ((fh * mw + fw / 2) / fw).clamp(1, mh))
        } else {
            (((fw * mh + fh / 2) / fh).clamp(1, mw), mh)
        };
        Layout {
            frame_width,
            frame_height,
            pane_width: pw,
            pane_height: ph,
            width: 2 * pw,
            height: ph,
        }
    }

    /// The overlay's text scale: 2 once a 64-character line fits at 2x in one pane, else 1. It depends
    /// on the window only, so the text does not change size from frame to frame.
    pub fn overlay_scale(&self) -> usize {
        if self.pane_width >= 2 * 8 * 64 + 2 * OVERLAY_PAD && self.pane_height >= 360 {
            2
        } else {
            1
        }
    }
}

/// The overlay's text colour (0RGB).
pub const TEXT_COLOR: u32 = 0x00F0_F0F0;
const LABEL_COLOR: u32 = 0x0090_9090;
const OVERLAY_PAD: usize = 4;

/// An open preview window. It is tied to the thread that opened it (X11 window handles are not `Send`):
/// open it on the thread that will call `show`. Dropping it closes the window.
pub struct Preview {
    window: Window,
    layout: Layout,
    buf: Vec<u32>,
    view: View,
    keys: Rc<RefCell<KeyTaps>>,
    save_dir: PathBuf,
    open: bool,
}

impl std::fmt::Debug for Preview {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Preview")
            .field("layout", &self.layout)
            .field("view", &self.view)
            .field("open", &self.open)
            .finish_non_exhaustive()
    }
}

impl Preview {
    /// Opens the window for frames of `width`x`height` (shown black until the first `show`).
    ///
    /// Fails with [`PreviewError::NoDisplay`] when there is no X display (e.g. DISPLAY unset): the
    /// message says to use `--no-window` or to run under Xvfb.
    pub fn open(
        config: PreviewConfig,
        width: usize,
        height: usize,
    ) -> Result<Preview, PreviewError> {
        config.validate()?;
        if width == 0 || height == 0 {
            return Err(PreviewError::Frame {
                which: "requested",
                got: format!("size {width}x{height}"),
                expected: "a non-empty frame".into(),
            });
        }
        check_display(std::env::var_os("DISPLAY"))?;
        let layout = Layout::new(
            width,
            height,
            (config.max_pane_width, config.max_pane_height),
        );
        let options = WindowOptions {
            // The buffer is exactly the window's size; UpperLeft is a plain copy, Stretch would
            // resample it again.
            scale_mode: ScaleMode::UpperLeft,
            ..WindowOptions::default()
        };
        let mut window = Window::new(&config.title, layout.width, layout.height, options)
            .map_err(|e| window_error(e, layout))?;
        // The caller paces the frames; minifb's own limiter would sleep inside `show`.
        window.set_target_fps(0);
        let keys = Rc::new(RefCell::new(KeyTaps::default()));
        window.set_input_callback(Box::new(KeyTapCallback(keys.clone())));
        let mut preview = Preview {
            window,
            layout,
            buf: vec![0; layout.width * layout.height],
            view: View::SideBySide,
            keys,
            save_dir: config.save_dir,
            open: true,
        };
        preview.present()?;
        Ok(preview)
    }

    /// Draws one frame pair with the overlay `lines` (top left, one string a line) and handles the keys
    /// pressed since the last call; returns what the user asked for, in order.
    ///
    /// `source` may be `None`: the left pane is then black with "source hidden". A `space` press
    /// redraws at once in the new view, and an `s` press saves exactly what is then on screen. Nothing
    /// here sleeps. Keys are only read here, so call it at least every ~100 ms for a responsive window.
    /// On a closed window this draws nothing and returns `[Quit]`.
    pub fn show(
        &mut self,
        source: Option<&Yuv420>,
        output: &Yuv420,
        color: ColorSpec,
        overlay: &[String],
    ) -> Result<Vec<PreviewEvent>, PreviewError> {
        if !self.open {
            return Ok(vec![PreviewEvent::Quit]);
        }
        let (w, h) = (self.layout.frame_width, self.layout.frame_height);
        if let Some(source) = source {
            check_frame("source", source, w, h)?;
        }
        check_frame("output", output, w, h)?;

        compose(
            &mut self.buf,
            &self.layout,
            self.view,
            source,
            output,
            color,
            overlay,
        );
        self.present()?;

        let mut events = Vec::new();
        loop {
            let taps = std::mem::take(&mut self.keys.borrow_mut().pressed);
            if taps.is_empty() {
                break;
            }
            for key in taps {
                match key {
                    Key::Q | Key::Escape => push_quit(&mut events),
                    Key::M => events.push(PreviewEvent::CycleMethod),
                    Key::Space => {
                        self.view = self.view.toggled();
                        compose(
                            &mut self.buf,
                            &self.layout,
                            self.view,
                            source,
                            output,
                            color,
                            overlay,
                        );
                        self.present()?;
                    }
                    Key::S => events.push(match self.save_png(&self.save_dir) {
                        Ok(path) => PreviewEvent::Saved(path),
                        Err(e) => PreviewEvent::SaveFailed(e.to_string()),
                    }),
                    _ => {}
                }
            }
        }
        if !self.window.is_open() {
            self.open = false;
            push_quit(&mut events);
        }
        Ok(events)
    }

    /// False once the user has closed the window.
    pub fn is_open(&self) -> bool {
        self.open && self.window.is_open()
    }

    pub fn view(&self) -> View {
        self.view
    }

    pub fn set_view(&mut self, view: View) {
        self.view = view;
    }

    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// What is on screen: `layout().width` x `layout().height` pixels, 0RGB, row by row.
    pub fn frame_buffer(&self) -> &[u32] {
        &self.buf
    }

    /// Saves what is on screen as `dir/fat-preview-YYYYMMDD-HHMMSSZ-N.png` (UTC; N counts up from 1 so
    /// that no file is overwritten) and returns the path. This is what `s` does, with the config's
    /// `save_dir`.
    pub fn save_png(&self, dir: &Path) -> Result<PathBuf, PreviewError> {
        let secs = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs() as i64)
            .unwrap_or(0);
        for n in 1..=1000 {
            let path = dir.join(snapshot_name(secs, n));
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => {
                    return write_png(&self.buf, self.layout.width, self.layout.height, file)
                        .map(|()| path.clone())
                        .map_err(|message| PreviewError::Save { path, message });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => {
                    return Err(PreviewError::Save {
                        path,
                        message: e.to_string(),
                    })
                }
            }
        }
        Err(PreviewError::Save {
            path: dir.join(snapshot_name(secs, 1)),
            message: "1000 snapshots already exist for this second".into(),
        })
    }

    fn present(&mut self) -> Result<(), PreviewError> {
        self.window
            .update_with_buffer(&self.buf, self.layout.width, self.layout.height)
            .map_err(|e| PreviewError::Update(e.to_string()))
    }
}

fn push_quit(events: &mut Vec<PreviewEvent>) {
    if !events.contains(&PreviewEvent::Quit) {
        events.push(PreviewEvent::Quit);
    }
}

/// Key-down edges as they arrive from the window system. minifb's own `get_keys_pressed` compares key
/// levels between two updates and so loses a tap that is pressed and released in between (a stalled
/// pipeline, a fast typist); its input callback sees every event.
#[derive(Default)]
struct KeyTaps {
    down: Vec<Key>,
    pressed: Vec<Key>,
}

struct KeyTapCallback(Rc<RefCell<KeyTaps>>);

impl InputCallback for KeyTapCallback {
    fn add_char(&mut self, _uni_char: u32) {}

    fn set_key_state(&mut self, key: Key, state: bool) {
        let mut taps = self.0.borrow_mut();
        let was_down = taps.down.contains(&key);
        if state && !was_down {
            // Auto-repeat sends more presses without releases: only the first one counts.
            taps.down.push(key);
            taps.pressed.push(key);
        } else if !state {
            taps.down.retain(|k| *k != key);
        }
    }
}

/// Whether `display` (the value of `DISPLAY`) names an X display to connect to.
#[cfg(all(unix, not(target_os = "macos")))]
fn check_display(display: Option<std::ffi::OsString>) -> Result<(), PreviewError> {
    match display {
        Some(d) if !d.is_empty() => Ok(()),
        _ => Err(PreviewError::NoDisplay {
            reason: "DISPLAY is not set".into(),
        }),
    }
}

#[cfg(not(all(unix, not(target_os = "macos"))))]
fn check_display(_display: Option<std::ffi::OsString>) -> Result<(), PreviewError> {
    Ok(())
}

fn window_error(e: minifb::Error, layout: Layout) -> PreviewError {
    let message = e.to_string();
    if message.contains("XOpenDisplay") {
        let display = std::env::var("DISPLAY").unwrap_or_default();
        return PreviewError::NoDisplay {
            reason: format!("cannot connect to X display {display:?}"),
        };
    }
    let hint = if message.contains("Xlib") || message.contains("XCursor") {
        " (the window needs the libx11-6 and libxcursor1 packages)"
    } else {
        ""
    };
    PreviewError::Window {
        width: layout.width,
        height: layout.height,
        message: format!("{message}{hint}"),
    }
}

fn check_frame(which: &'static str, f: &Yuv420, w: usize, h: usize) -> Result<(), PreviewError> {
    if f.width != w || f.height != h {
        return Err(PreviewError::Frame {
            which,
            got: format!("is {}x{}", f.width, f.height),
            expected: format!("{w}x{h}, the size the window was opened for"),
        });
    }
    let c = f.chroma_width() * f.chroma_height();
    if f.y.len() != w * h || f.u.len() != c || f.v.len() != c {
        return Err(PreviewError::Frame {
            which,
            got: format!(
                "has planes of {}/{}/{} samples",
                f.y.len(),
                f.u.len(),
                f.v.len()
            ),
            expected: format!("{}/{c}/{c} for {w}x{h}", w * h),
        });
    }
    Ok(())
}

/// Draws everything into `buf` (`layout.width` x `layout.height`): the panes for `view`, then the
/// overlay. Frames must have the layout's frame size.
pub fn compose(
    buf: &mut [u32],
    layout: &Layout,
    view: View,
    source: Option<&Yuv420>,
    output: &Yuv420,
    color: ColorSpec,
    overlay: &[String],
) {
    let (w, h) = (layout.width, layout.height);
    let (pw, ph) = (layout.pane_width, layout.pane_height);
    let scale = layout.overlay_scale();
    match view {
        View::SideBySide => {
            match source {
                Some(source) => blit_yuv(source, color, buf, w, 0, 0, pw, ph),
                None => {
                    fill_rect(buf, w, 0, 0, pw, ph, 0);
                    let label = "source hidden";
                    let tw = label.len() * 8 * scale;
                    let x = pw.saturating_sub(tw) / 2;
                    let y = ph.saturating_sub(8 * scale) / 2;
                    draw_text(buf, w, h, x, y, label, scale, LABEL_COLOR);
                }
            }
            blit_yuv(output, color, buf, w, pw, 0, pw, ph);
        }
        View::OutputOnly => {
            let x0 = (w - pw) / 2;
            fill_rect(buf, w, 0, 0, x0, h, 0);
            fill_rect(buf, w, x0 + pw, 0, w - x0 - pw, h, 0);
            blit_yuv(output, color, buf, w, x0, 0, pw, ph);
        }
    }
    draw_overlay(buf, w, h, overlay, scale);
}

fn fill_rect(buf: &mut [u32], stride: usize, x: usize, y: usize, w: usize, h: usize, c: u32) {
    for row in buf.chunks_exact_mut(stride).skip(y).take(h) {
        row[x..x + w].fill(c);
    }
}

/// Fixed-point (16 fractional bits) YUV → RGB tables: channel `c` of a pixel is
/// `(y[c][Y] + u[c][U] + v[c][V]) >> 16`, clamped. Built from [`ColorSpec::yuv_to_rgb`], which is affine
/// in (Y, U, V), so the matrix and range are exactly those of [`Yuv420::to_rgb`].
struct RgbTables {
    y: [[i32; 256]; 3],
    u: [[i32; 256]; 3],
    v: [[i32; 256]; 3],
    /// Clamping by table: out-of-gamut pixels are common in noisy or saturated video, and LLVM turns
    /// every arithmetic clamp into branches, whose mispredictions cost 5x the whole conversion on
    /// random input.
    sat: [u8; Self::SAT_LEN],
}

impl RgbTables {
    const ONE: f64 = 65536.0;
    /// `sat[v + SAT_OFFSET]` for integer values `v` in `-SAT_OFFSET..SAT_LEN - SAT_OFFSET`, which holds
    /// every matrix and range (sums reach about -290 and 550; checked in `new`).
    const SAT_OFFSET: i32 = 384;
    const SAT_LEN: usize = 1024;

    #[inline(always)]
    fn saturate(&self, v: i32) -> u32 {
        self.sat[((v >> 16) + Self::SAT_OFFSET) as usize & (Self::SAT_LEN - 1)] as u32
    }

    fn new(spec: ColorSpec) -> RgbTables {
        let at = |y: f64, u: f64, v: f64| spec.yuv_to_rgb([y, u, v]);
        let base = at(0.0, 128.0, 128.0);
        let (dy, du, dv) = (
            at(1.0, 128.0, 128.0),
            at(0.0, 129.0, 128.0),
            at(0.0, 128.0, 129.0),
        );
        let mut t = RgbTables {
            y: [[0; 256]; 3],
            u: [[0; 256]; 3],
            v: [[0; 256]; 3],
            sat: [0; Self::SAT_LEN],
        };
        for (i, s) in t.sat.iter_mut().enumerate() {
            *s = (i as i32 - Self::SAT_OFFSET).clamp(0, 255) as u8;
        }
        for c in 0..3 {
            let (ky, ku, kv) = (dy[c] - base[c], du[c] - base[c], dv[c] - base[c]);
            for i in 0..256 {
                let s = i as f64;
                // The constant term and the rounding half ride on the luma table.
                t.y[c][i] = ((base[c] + ky * s + 0.5) * Self::ONE).round() as i32;
                t.u[c][i] = (ku * (s - 128.0) * Self::ONE).round() as i32;
                t.v[c][i] = (kv * (s - 128.0) * Self::ONE).round() as i32;
            }
            let lo = |a: &[i32; 256]| *a.iter().min().unwrap() >> 16;
            let hi = |a: &[i32; 256]| *a.iter().max().unwrap() >> 16;
            let (min, max) = (
                lo(&t.y[c]) + lo(&t.u[c]) + lo(&t.v[c]),
                hi(&t.y[c]) + hi(&t.u[c]) + hi(&t.v[c]) + 2,
            );
            assert!(
                min >= -Self::SAT_OFFSET && max < Self::SAT_LEN as i32 - Self::SAT_OFFSET,
                "{spec:?} channel {c} reaches {min}..={max}, beyond the clamping table"
            );
        }
        t
    }
}

/// The source index sampled for each of `dst` output positions over `src` input positions: the input
/// sample under the centre of each output pixel (the identity when the sizes are equal).
fn sample_positions(src: usize, dst: usize) -> Vec<usize> {
    (0..dst)
        .map(|i| ((2 * i + 1) * src / (2 * dst)).min(src - 1))
        .collect()
}

/// Converts `frame` to 0RGB and draws it, resized to `w`x`h` (nearest sample), into the rectangle at
/// (`x0`, `y0`) of `dst`, a buffer `stride` pixels wide. The colours are those of
/// [`Yuv420::to_rgb`]`(spec)` within ±1 per channel. The rectangle must lie inside `dst`.
#[allow(clippy::too_many_arguments)]
pub fn blit_yuv(
    frame: &Yuv420,
    spec: ColorSpec,
    dst: &mut [u32],
    stride: usize,
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
) {
    if w == 0 || h == 0 || frame.width == 0 || frame.height == 0 {
        return;
    }
    let t = RgbTables::new(spec);
    let cols: Vec<(usize, usize)> = sample_positions(frame.width, w)
        .into_iter()
        .map(|x| (x, x / 2))
        .collect();
    let rows = sample_positions(frame.height, h);
    let cw = frame.chroma_width();
    for (dy, &sy) in rows.iter().enumerate() {
        let yrow = &frame.y[sy * frame.width..(sy + 1) * frame.width];
        let crow = (sy / 2) * cw;
        let urow = &frame.u[crow..crow + cw];
        let vrow = &frame.v[crow..crow + cw];
        let start = (y0 + dy) * stride + x0;
        let out = &mut dst[start..start + w];
        for (o, &(sx, cx)) in out.iter_mut().zip(&cols) {
            let (y, u, v) = (yrow[sx] as usize, urow[cx] as usize, vrow[cx] as usize);
            let r = t.saturate(t.y[0][y] + t.u[0][u] + t.v[0][v]);
            let g = t.saturate(t.y[1][y] + t.u[1][u] + t.v[1][v]);
            let b = t.saturate(t.y[2][y] + t.u[2][u] + t.v[2][v]);
            *o = (r << 16) | (g << 8) | b;
        }
    }
}

/// The 8x8 glyph of `c` (row by row, bit 0 leftmost), `?` for characters the font lacks.
fn glyph(c: char) -> [u8; 8] {
    font8x8::BASIC_FONTS
        .get(c)
        .or_else(|| font8x8::LATIN_FONTS.get(c))
        .or_else(|| font8x8::GREEK_FONTS.get(c))
        .or_else(|| font8x8::BOX_FONTS.get(c))
        .or_else(|| font8x8::BASIC_FONTS.get('?'))
        .unwrap_or([0; 8])
}

/// Draws `text` in the 8x8 bitmap font (font8x8) at (`x`, `y`), each font pixel a `scale`x`scale`
/// square of `color`, into `buf` (`w`x`h`, row by row). One character is `8 * scale` pixels wide; there is
/// no wrapping. Whatever falls outside the buffer is clipped; only the glyphs' set pixels are written.
#[allow(clippy::too_many_arguments)]
pub fn draw_text(
    buf: &mut [u32],
    w: usize,
    h: usize,
    x: usize,
    y: usize,
    text: &str,
    scale: usize,
    color: u32,
) {
    // Beyond 64x a glyph is larger than any window; the bound keeps the arithmetic from overflowing.
    let scale = scale.clamp(1, 64);
    if buf.len() < w * h {
        return;
    }
    for (i, c) in text.chars().enumerate() {
        let gx = x.saturating_add(i.saturating_mul(8 * scale));
        if gx >= w {
            break;
        }
        if c == ' ' {
            continue;
        }
        for (r, bits) in glyph(c).iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 0 {
                    continue;
                }
                let px = gx + col * scale;
                let py = y.saturating_add(r * scale);
                for yy in py..(py.saturating_add(scale)).min(h) {
                    let row = &mut buf[yy * w..(yy + 1) * w];
                    for p in row
                        .iter_mut()
                        .take(px.saturating_add(scale).min(w))
                        .skip(px)
                    {
                        *p = color;
                    }
                }
            }
        }
    }
}

/// Draws `lines` at the top left on a translucent dark box (the picture shows through at 3/8).
fn draw_overlay(buf: &mut [u32], w: usize, h: usize, lines: &[String], scale: usize) {
    let longest = lines.iter().map(|l| l.chars().count()).max().unwrap_or(0);
    if longest == 0 {
        return;
    }
    let line_h = 10 * scale;
    let bw = (longest * 8 * scale + 2 * OVERLAY_PAD).min(w);
    let bh = (lines.len() * line_h - 2 * scale + 2 * OVERLAY_PAD).min(h);
    for row in buf.chunks_exact_mut(w).take(bh) {
        for p in &mut row[..bw] {
            *p = ((*p >> 2) & 0x003F_3F3F) + ((*p >> 3) & 0x001F_1F1F);
        }
    }
    for (i, line) in lines.iter().enumerate() {
        let y = OVERLAY_PAD + i * line_h;
        if y >= h {
            break;
        }
        draw_text(buf, w, h, OVERLAY_PAD, y, line, scale, TEXT_COLOR);
    }
}

/// Encodes a 0RGB buffer as an RGB PNG.
fn write_png(buf: &[u32], w: usize, h: usize, file: std::fs::File) -> Result<(), String> {
    let rgb: Vec<u8> = buf
        .iter()
        .flat_map(|p| [(p >> 16) as u8, (p >> 8) as u8, *p as u8])
        .collect();
    image::codecs::png::PngEncoder::new(BufWriter::new(file))
        .write_image(&rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())
}

/// `fat-preview-YYYYMMDD-HHMMSSZ-N.png` for a UTC time in seconds since the Unix epoch.
fn snapshot_name(unix_secs: i64, n: u32) -> String {
    let (days, secs) = (unix_secs.div_euclid(86_400), unix_secs.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    format!(
        "fat-preview-{y:04}{m:02}{d:02}-{:02}{:02}{:02}Z-{n}.png",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// The proleptic Gregorian date of a day count from 1970-01-01 (H. Hinnant's `civil_from_days`).
pub(crate) fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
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
}
