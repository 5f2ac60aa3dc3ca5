//! Loading training data: an 8-bit PNG (optionally blurred into several levels) or one colour
//! channel (or all three) of a `blur-pyramid` output.

use super::train::GridData;
use crate::filters::separable::{AxisOperator, Boundary, apply_separable};
use crate::{Error, Result};
use std::path::Path;

/// The truncation of the Gaussian kernels (scipy's default, as `blur-pyramid`).
const TRUNCATE: f64 = 4.0;

/// An image's pixels in [0, 1] (8-bit values / 255, no linearisation), (H, W, 3).
pub fn read_image(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let img = image::open(path).map_err(|e| Error::format(path, format!("cannot read the image: {e}")))?.to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(Error::format(path, "the image is empty"));
    }
    Ok((h, w, img.as_raw().iter().map(|&v| v as f32 / 255.0).collect()))
}

/// The image at Gaussian blurs of `levels` (SD in pixels; nearest-edge boundary), (level, pixel, 3).
pub fn image_data(path: &Path, levels: &[f64]) -> Result<GridData> {
    if levels.is_empty() || levels.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
        return Err(Error::setting("levels", "must be SDs in pixels, each ≥ 0"));
    }
    for &sd in levels {
        crate::filters::separable::gaussian_radius(sd, TRUNCATE).map_err(|e| {
            let why = match e {
                Error::Setting { message, .. } => message,
                other => other.to_string(),
            };
            Error::setting("levels", format!("level SD {sd} pixels: {why}"))
        })?;
    }
    let (h, w, pixels) = read_image(path)?;
    let cells = h * w;
    let mut values = vec![0.0f32; levels.len() * cells * 3];
    for (l, &sd) in levels.iter().enumerate() {
        let ops = [
            AxisOperator::identity(1),
            AxisOperator::gaussian(h, sd, TRUNCATE, Boundary::Nearest)?,
            AxisOperator::gaussian(w, sd, TRUNCATE, Boundary::Nearest)?,
        ];
        for c in 0..3 {
            let mut field: Vec<f64> = (0..cells).map(|i| pixels[i * 3 + c] as f64).collect();
            let mut scratch = Vec::new();
            if sd > 0.0 {
                apply_separable(&mut field, &mut scratch, [1, h, w], [&ops[0], &ops[1], &ops[2]]);
            }
            for (i, v) in field.iter().enumerate() {
                values[(l * cells + i) * 3 + c] = *v as f32;
            }
        }
    }
    Ok(GridData {
        shape: vec![h, w],
        level_sd: levels.to_vec(),
        outputs: 3,
        values,
        peak: vec![1.0; 3],
        clip: true,
        zero_faces: false,
    })
}

/// Which colour channel(s) of a pyramid: 0, 1, 2 (R, G, B) or all three (6 outputs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    One(usize),
    All,
}

impl std::str::FromStr for Channel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "0" | "r" | "red" => Ok(Channel::One(0)),
            "1" | "g" | "green" => Ok(Channel::One(1)),
            "2" | "b" | "blue" => Ok(Channel::One(2)),
            "all" | "rgb" => Ok(Channel::All),
            _ => Err(format!("channel must be 0, 1, 2 (r, g, b) or all, not {s:?}")),
        }
    }
}

impl Channel {
    pub fn output_names(self) -> Vec<String> {
        let names = ["R", "G", "B"];
        match self {
            Channel::One(_) => vec!["sigma_s".into(), "sigma_a".into()],
            Channel::All => names.iter().flat_map(|c| [format!("{c}.sigma_s"), format!("{c}.sigma_a")]).collect(),
        }
    }
}

/// One channel (or all) of a pyramid: float32 (3, levels, z, y, x, 2); level SDs from its sidecar
/// `P.json` (`pyramid.level_sizes_voxels`) when present, else 0, 1, 2, 4, … voxels.
pub fn pyramid_data(path: &Path, channel: Channel) -> Result<GridData> {
    let array = crate::io::npy::read_array_shaped::<f32>(path, &[Some(3), None, None, None, None, Some(2)])?;
    let s = &array.shape;
    let (levels, shape) = (s[1], vec![s[2], s[3], s[4]]);
    if levels == 0 || shape.contains(&0) {
        return Err(Error::format(path, format!("empty pyramid {s:?}")));
    }
    let mut level_sd: Vec<f64> = (0..levels).map(crate::filters::pyramid::gaussian_sd).collect();
    let sidecar = path.with_extension("json");
    if sidecar.exists() {
        let v: serde_json::Value = crate::io::json::read_json(&sidecar)?;
        if let Some(kernel) = v.pointer("/pyramid/settings/kernel") {
            let k = kernel.to_string().to_ascii_lowercase();
            if !k.contains("gauss") {
                return Err(Error::format(
                    &sidecar,
                    format!("the pyramid's kernel is {kernel}, the network models Gaussian levels"),
                ));
            }
        }
        if let Some(sizes) = v.pointer("/pyramid/level_sizes_voxels").and_then(|x| x.as_array()) {
            let sizes: Option<Vec<f64>> = sizes.iter().map(|x| x.as_f64()).collect();
            match sizes {
                Some(sz) if sz.len() == levels => level_sd = sz,
                _ => {
                    return Err(Error::format(
                        &sidecar,
                        format!("pyramid.level_sizes_voxels must list {levels} numbers"),
                    ));
                }
            }
        }
    }
    if array.data.iter().any(|v| !v.is_finite() || *v < 0.0) {
        return Err(Error::format(path, "the pyramid holds negative or non-finite coefficients"));
    }
    let cells: usize = shape.iter().product();
    let (chans, outputs): (Vec<usize>, usize) = match channel {
        Channel::One(c) => (vec![c], 2),
        Channel::All => (vec![0, 1, 2], 6),
    };
    let mut values = vec![0.0f32; levels * cells * outputs];
    for l in 0..levels {
        for (k, &c) in chans.iter().enumerate() {
            let block = &array.data[(c * levels + l) * cells * 2..(c * levels + l + 1) * cells * 2];
            for i in 0..cells {
                values[(l * cells + i) * outputs + 2 * k] = block[2 * i];
                values[(l * cells + i) * outputs + 2 * k + 1] = block[2 * i + 1];
            }
        }
    }
    let zero_faces = faces_are_zero(&array.data, [shape[0], shape[1], shape[2]]);
    let mut data = GridData { shape, level_sd, outputs, values, peak: vec![], clip: false, zero_faces };
    data.peak = data.output_max();
    Ok(data)
}

/// Whether every (channel, level) block of a (3, levels, z, y, x, 2) pyramid holds exactly 0 on
/// the volume's six faces: read from the data, so it holds whatever wrote the file.
fn faces_are_zero(pyramid: &[f32], shape: [usize; 3]) -> bool {
    let cells = shape.iter().product::<usize>();
    let faces: Vec<usize> = (0..cells).filter(|&c| !super::sampling::is_interior(shape, c)).collect();
    pyramid.chunks_exact(2 * cells).all(|block| faces.iter().all(|&c| block[2 * c] == 0.0 && block[2 * c + 1] == 0.0))
}
