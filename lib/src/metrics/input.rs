//! Loading the two results to compare: both `.npy` float32 arrays of one shape, or both 8-bit
//! sRGB PNGs of one size. Every fault names the file it is in.

use crate::io::npy::read_array;
use crate::io::png::{Rgb8, read_png};
use crate::metrics::color::srgb_to_linear;
use crate::metrics::layout::Layout;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// A reference and a prediction, ready for the metrics.
pub struct Inputs {
    pub reference_path: PathBuf,
    pub prediction_path: PathBuf,
    pub layout: Layout,
    /// The values compared by RMSE, PSNR and MAPE: as stored for arrays, linear for images.
    pub reference: Vec<f32>,
    pub prediction: Vec<f32>,
    /// sRGB-encoded values in [0, 1] for colour data (the PNG bytes / 255 for images, the
    /// clamped sRGB transfer of the linear values for appearance).
    pub srgb: Option<(Vec<f32>, Vec<f32>)>,
    /// The PNGs themselves, for FLIP.
    pub images: Option<(Rgb8, Rgb8)>,
}

#[derive(PartialEq)]
enum Format {
    Npy,
    Png,
}

fn format_of(path: &Path) -> Result<Format> {
    match path.extension().map(|e| e.to_string_lossy().to_lowercase()).as_deref() {
        Some("npy") => Ok(Format::Npy),
        Some("png") => Ok(Format::Png),
        _ => Err(Error::format(path, "unsupported input: metrics compares .npy (float32) arrays or .png images")),
    }
}

pub fn load_pair(reference: &Path, prediction: &Path) -> Result<Inputs> {
    let format = format_of(reference)?;
    if format_of(prediction)? != format {
        return Err(Error::format(
            prediction,
            format!("is not the same kind of file as the reference {} (both .npy or both .png)", reference.display()),
        ));
    }
    match format {
        Format::Npy => load_npy_pair(reference, prediction),
        Format::Png => load_png_pair(reference, prediction),
    }
}

fn load_npy_pair(reference: &Path, prediction: &Path) -> Result<Inputs> {
    let r = read_array::<f32>(reference)?;
    let p = read_array::<f32>(prediction)?;
    if r.shape != p.shape {
        return Err(Error::format(
            prediction,
            format!("shape {:?} differs from the reference {}'s {:?}", p.shape, reference.display(), r.shape),
        ));
    }
    Inputs::from_arrays(reference, prediction, &r.shape, r.data, p.data)
}

impl Inputs {
    /// Two arrays of one `shape` held in memory (C order), named by the paths they stand for in
    /// messages: checked non-empty and finite, laid out as `.npy` inputs of that shape are.
    pub fn from_arrays(
        reference_path: &Path,
        prediction_path: &Path,
        shape: &[usize],
        reference: Vec<f32>,
        prediction: Vec<f32>,
    ) -> Result<Inputs> {
        let len: usize = shape.iter().product();
        if reference.len() != len || prediction.len() != len {
            return Err(Error::invalid(format!(
                "{} and {}: {} and {} values for the shape {shape:?}",
                reference_path.display(),
                prediction_path.display(),
                reference.len(),
                prediction.len()
            )));
        }
        if reference.is_empty() {
            return Err(Error::format(reference_path, format!("empty array of shape {shape:?}: nothing to compare")));
        }
        check_finite(reference_path, &reference, shape)?;
        check_finite(prediction_path, &prediction, shape)?;
        let layout = Layout::of_npy(shape);
        let srgb = layout.kind.is_colour().then(|| {
            let encode =
                |v: &[f32]| v.iter().map(|&x| crate::metrics::color::linear_to_srgb(x as f64) as f32).collect();
            (encode(&reference), encode(&prediction))
        });
        Ok(Inputs {
            reference_path: reference_path.to_path_buf(),
            prediction_path: prediction_path.to_path_buf(),
            layout,
            reference,
            prediction,
            srgb,
            images: None,
        })
    }
}

fn check_finite(path: &Path, data: &[f32], shape: &[usize]) -> Result<()> {
    let bad = data.iter().filter(|v| !v.is_finite()).count();
    if let Some(first) = data.iter().position(|v| !v.is_finite()) {
        let mut index = vec![0; shape.len()];
        let mut rest = first;
        for a in (0..shape.len()).rev() {
            index[a] = rest % shape[a];
            rest /= shape[a];
        }
        return Err(Error::format(
            path,
            format!("{bad} non-finite value(s) (NaN or infinity); the first is {} at index {index:?}", data[first]),
        ));
    }
    Ok(())
}

fn load_png_pair(reference: &Path, prediction: &Path) -> Result<Inputs> {
    let r = read_png(reference)?;
    let p = read_png(prediction)?;
    if (r.width, r.height) != (p.width, p.height) {
        return Err(Error::format(
            prediction,
            format!(
                "size {}×{} differs from the reference {}'s {}×{}",
                p.width,
                p.height,
                reference.display(),
                r.width,
                r.height
            ),
        ));
    }
    // One decode table for the 256 codes keeps linear and sRGB values exactly consistent.
    let linear: Vec<f32> = (0..=255u8).map(|b| srgb_to_linear(b as f64 / 255.0) as f32).collect();
    let decode = |img: &Rgb8| img.data.iter().map(|&b| linear[b as usize]).collect::<Vec<f32>>();
    let encoded = |img: &Rgb8| img.data.iter().map(|&b| (b as f64 / 255.0) as f32).collect::<Vec<f32>>();
    Ok(Inputs {
        reference_path: reference.to_path_buf(),
        prediction_path: prediction.to_path_buf(),
        layout: Layout::image(r.height, r.width),
        reference: decode(&r),
        prediction: decode(&p),
        srgb: Some((encoded(&r), encoded(&p))),
        images: Some((r, p)),
    })
}
