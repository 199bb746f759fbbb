//! Compositing (stub until the appearance helper's version lands).

use crate::appearance::template::GrayF32;
use crate::appearance::Template;
use crate::frame::{ColorSpec, Yuv420};
use crate::geometry::{BBox, Mesh};
use crate::Point;

#[derive(Debug, Clone)]
pub struct CompositeOptions {
    pub feather: f64,
    pub color_match: bool,
    pub mouth_from_source: bool,
    pub color_smoothing: f64,
}

impl Default for CompositeOptions {
    fn default() -> Self {
        CompositeOptions { feather: 0.08, color_match: true, mouth_from_source: true, color_smoothing: 0.2 }
    }
}

pub struct FaceTexture {}

impl FaceTexture {
    pub fn new(photo: &image::RgbImage, neutral: &[Point], spec: ColorSpec) -> Self {
        let _ = (photo, neutral, spec);
        unimplemented!()
    }
}

pub enum MouthSource<'a> {
    None,
    SameFrame(&'a [Point]),
    Image(&'a Yuv420, &'a [Point]),
}

pub struct Compositor {}

impl Compositor {
    pub fn new(mesh: Mesh, template: Template, texture: FaceTexture, options: CompositeOptions) -> Self {
        let _ = (mesh, template, texture, options);
        unimplemented!()
    }

    pub fn render(
        &mut self,
        frame: &mut Yuv420,
        source_shape: Option<&[Point]>,
        out_shape: &[Point],
        delta_y: Option<&GrayF32>,
        mouth: MouthSource,
    ) -> Option<BBox> {
        let _ = (frame, source_shape, out_shape, delta_y, mouth);
        unimplemented!()
    }
}

pub fn obscure(frame: &mut Yuv420, region: Option<BBox>) {
    let _ = (frame, region);
    unimplemented!()
}
