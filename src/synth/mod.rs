//! Synthetic faces: a renderer driven by landmarks, used for the samples, the demo and the tests.

pub struct ClipSpec { pub width: u32, pub height: u32, pub frames: usize, pub fps: f64, pub seed: u64 }
pub fn clip(spec: &ClipSpec) -> impl Iterator<Item = (image::RgbImage, Vec<[f64; 2]>)> {
    let _ = spec;
    std::iter::empty()
}
pub fn target_photo(seed: u64, width: u32, height: u32) -> (image::RgbImage, Vec<[f64; 2]>) {
    let _ = (seed, width, height);
    unimplemented!()
}
