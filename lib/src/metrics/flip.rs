//! LDR-FLIP (Andersson et al. 2020) through NVIDIA's own C++ implementation (crate `nv-flip`),
//! on the 8-bit sRGB images as `flip-evaluator` reads PNGs.

use crate::io::png::Rgb8;

/// flip-evaluator's default: 0.7 m from a 0.7 m wide 3840-pixel monitor, ≈ 67.02 pixels per degree.
pub const PIXELS_PER_DEGREE: f32 = nv_flip::DEFAULT_PIXELS_PER_DEGREE;

#[derive(Debug, Clone, PartialEq)]
pub struct FlipResult {
    pub mean: f64,
    pub max: f64,
    /// The per-pixel error map in [0, 1], row-major.
    pub map: Vec<f32>,
}

/// FLIP error of `test` against `reference` (same size, checked by the caller).
pub fn flip_ldr(reference: &Rgb8, test: &Rgb8) -> FlipResult {
    assert_eq!((reference.width, reference.height), (test.width, test.height), "FLIP needs images of one size");
    let image = |img: &Rgb8| nv_flip::FlipImageRgb8::with_data(img.width as u32, img.height as u32, &img.data);
    let map = nv_flip::flip(image(reference), image(test), PIXELS_PER_DEGREE).to_vec();
    let mean = map.iter().map(|&v| v as f64).sum::<f64>() / map.len() as f64;
    let max = map.iter().fold(0.0f32, |m, &v| m.max(v)) as f64;
    FlipResult { mean, max, map }
}
