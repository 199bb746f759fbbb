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
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{SystemTime, UNIX_EPOCH};

use minifb::{InputCallback, Key, ScaleMode, Window, WindowOptions};

use crate::frame::{ColorSpec, Yuv420};

mod blit;
mod snapshot;
#[cfg(test)]
mod tests;
mod text;

pub use blit::blit_yuv;
#[cfg(test)]
use blit::sample_positions;
pub(crate) use snapshot::civil_from_days;
use snapshot::{encode_png, snapshot_name};
#[cfg(test)]
use text::glyph;
use text::{draw_overlay, LABEL_COLOR, OVERLAY_PAD};
pub use text::{draw_text, TEXT_COLOR};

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

        self.redraw(source, output, color, overlay)?;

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
                        self.redraw(source, output, color, overlay)?;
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
        let png =
            encode_png(&self.buf, self.layout.width, self.layout.height).map_err(|message| {
                PreviewError::Save {
                    path: dir.join(snapshot_name(secs, 1)),
                    message,
                }
            })?;
        for n in 1..=1000 {
            let path = dir.join(snapshot_name(secs, n));
            // Created only under a name that does not exist yet (so never over a file), removed
            // again if the write fails.
            match crate::outfile::create_exclusive(&path, &png) {
                Ok(true) => return Ok(path),
                Ok(false) => continue,
                Err(e) => {
                    let message = match e {
                        crate::outfile::OutError::Io { source, .. } => source.to_string(),
                        e => e.to_string(),
                    };
                    return Err(PreviewError::Save { path, message });
                }
            }
        }
        Err(PreviewError::Save {
            path: dir.join(snapshot_name(secs, 1)),
            message: "1000 snapshots already exist for this second".into(),
        })
    }

    /// Composes the frame pair in the current view and shows it.
    fn redraw(
        &mut self,
        source: Option<&Yuv420>,
        output: &Yuv420,
        color: ColorSpec,
        overlay: &[String],
    ) -> Result<(), PreviewError> {
        compose(
            &mut self.buf,
            &self.layout,
            self.view,
            source,
            output,
            color,
            overlay,
        );
        self.present()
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
