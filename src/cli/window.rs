//! The preview window of `fat live` (adapter from `fat::preview` to `fat::live::Display`).

pub struct Window;

impl fat::live::Display for Window {
    fn show(
        &mut self,
        _source: Option<&fat::frame::Yuv420>,
        _output: &fat::frame::Yuv420,
        _color: fat::frame::ColorSpec,
        _overlay: &[String],
    ) -> Vec<fat::live::Control> {
        Vec::new()
    }
    fn wants_source(&self) -> bool {
        false
    }
}

pub fn open(_input: &str) -> anyhow::Result<Window> {
    anyhow::bail!("the preview window is not available yet: use --no-window")
}
