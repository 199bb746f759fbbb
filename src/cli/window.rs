//! The preview window of `fat live`: [`fat::preview::Preview`] behind [`fat::live::Display`]. The
//! window opens with the first frame (its size is the input's); it lives on the sink's thread.

use fat::frame::{ColorSpec, Yuv420};
use fat::live::{Control, Display};
use fat::preview::{Preview, PreviewConfig, PreviewEvent, View};

pub struct Window {
    title: String,
    preview: Option<Preview>,
}

/// Checks that there is a display to open a window on (the window itself opens with the first frame).
pub fn open(input: &str) -> anyhow::Result<Window> {
    if std::env::var_os("DISPLAY").is_none_or(|d| d.is_empty()) {
        anyhow::bail!(
            "no display for the preview window (DISPLAY is not set): run with --no-window, or under \
             Xvfb (e.g. `xvfb-run fat live …`)"
        );
    }
    Ok(Window {
        title: format!("fat live: {input}  (q quit, space source/output, m method, s save)"),
        preview: None,
    })
}

impl Display for Window {
    fn show(
        &mut self,
        source: Option<&Yuv420>,
        output: &Yuv420,
        color: ColorSpec,
        overlay: &[String],
    ) -> Result<Vec<Control>, String> {
        if self.preview.is_none() {
            let p = Preview::open(
                PreviewConfig::new(self.title.clone()),
                output.width,
                output.height,
            )
            .map_err(|e| e.to_string())?;
            self.preview = Some(p);
        }
        let Some(p) = self.preview.as_mut() else {
            return Ok(Vec::new());
        };
        let mut lines = overlay.to_vec();
        lines.push("q quit  space source/output  m method  s save".into());
        let events = p
            .show(source, output, color, &lines)
            .map_err(|e| e.to_string())?;
        let mut controls = Vec::new();
        for e in events {
            match e {
                PreviewEvent::Quit => controls.push(Control::Quit),
                PreviewEvent::CycleMethod => controls.push(Control::CycleMethod),
                PreviewEvent::Saved(path) => eprintln!("fat live: saved {}", path.display()),
                PreviewEvent::SaveFailed(e) => eprintln!("fat live: could not save the PNG: {e}"),
            }
        }
        Ok(controls)
    }

    fn wants_source(&self) -> bool {
        // Until the window is open, assume the default side-by-side view.
        self.preview
            .as_ref()
            .is_none_or(|p| p.view() == View::SideBySide)
    }
}
