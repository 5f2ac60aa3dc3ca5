//! The 9-level pyramid of (σs, σa) per colour channel that the stencils sample.
//!
//! - Gaussian (default, Configs B and C): level l is the volume's coefficients blurred by a
//!   Gaussian of SD 0, 1, 2, 4, …, 128 voxels (thesis Table 5.7), each level from the original,
//!   truncated at `truncate`·SD like scipy, with the nearest-edge boundary (thesis §1.1 strategy 5);
//!   afterwards the voxels on the array's faces are reset to air (thesis §3.2).
//! - Box (Config A): level l is the mean over the k³ box (k = 2^l) starting at v − floor(k/2) per
//!   axis, zero outside the volume, divided by the full k³, from exact label counts.
//!
//! Both are linear in the labels' indicator fields, so only the fields a scene needs are filtered:
//! one indicator per material that occurs and scatters or absorbs (air costs nothing), or the six
//! coefficient fields directly when more than six materials occur.

use crate::filters::box_sum::LabelBoxSums;
use crate::filters::separable::{AxisOperator, Boundary, apply_separable};
use crate::materials::{CHANNELS, Materials};
use crate::volume::Volume;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Levels of the pyramid (the appearance network's stencil levels).
pub const LEVELS: usize = 9;

/// (σs, σa) per channel: the six outputs of the pyramid per voxel.
pub const OUTPUTS: usize = 2 * CHANNELS;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    Gauss,
    Box,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PyramidSettings {
    pub kernel: Kernel,
    /// Gaussian kernels are cut at `truncate`·SD (scipy's default 4.0).
    pub truncate: f64,
    /// Reset the voxels on the array's faces to air after blurring (thesis §3.2).
    pub reset_border: bool,
}

impl PyramidSettings {
    pub fn new(kernel: Kernel) -> Self {
        PyramidSettings { kernel, truncate: 4.0, reset_border: kernel == Kernel::Gauss }
    }
}

/// SD in voxels of Gaussian level `l`: 0, 1, 2, 4, …, 128.
pub fn gaussian_sd(level: usize) -> f64 {
    if level == 0 { 0.0 } else { (1u64 << (level - 1)) as f64 }
}

/// Edge length in voxels of box level `l`: 1, 2, 4, …, 256.
pub fn box_size(level: usize) -> usize {
    1 << level
}

/// The fields that are filtered and how the six outputs combine them (linear).
pub(crate) struct Basis {
    /// Labels whose indicator is a field; empty when the coefficient fields are filtered directly.
    pub(crate) labels: Vec<u8>,
    /// `weights[f][o]`: contribution of filtered field f to output o = 2·channel + (0 σs | 1 σa).
    pub(crate) weights: Vec<[f64; OUTPUTS]>,
}

impl Basis {
    /// `counts_only`: the box pyramid needs label indicators (it counts labels) whatever their number.
    pub(crate) fn for_volume(volume: &Volume, materials: &Materials, counts_only: bool) -> Basis {
        let present = volume.labels_present();
        let coefficients = |label: u8| -> [f64; OUTPUTS] {
            std::array::from_fn(|o| {
                let (s, a) = materials.coefficients(label, o / 2);
                if o % 2 == 0 { s } else { a }
            })
        };
        let labels: Vec<u8> =
            (0..=255u8).filter(|&l| present[l as usize] && coefficients(l).iter().any(|&c| c != 0.0)).collect();
        if labels.len() <= OUTPUTS || counts_only {
            Basis { weights: labels.iter().map(|&l| coefficients(l)).collect(), labels }
        } else {
            Basis {
                labels: Vec::new(),
                weights: (0..OUTPUTS).map(|o| std::array::from_fn(|p| (o == p) as u8 as f64)).collect(),
            }
        }
    }

    /// Field `f` before filtering.
    pub(crate) fn field(&self, f: usize, volume: &Volume, materials: &Materials) -> Vec<f64> {
        if let Some(&label) = self.labels.get(f) {
            volume.labels.par_iter().map(|&l| (l == label) as u8 as f64).collect()
        } else {
            let table = materials.coefficient_table(f / 2);
            volume
                .labels
                .par_iter()
                .map(|&l| if f.is_multiple_of(2) { table[l as usize].0 } else { table[l as usize].1 })
                .collect()
        }
    }
}

/// What was modelled, for the settings JSON and the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PyramidSummary {
    pub settings: PyramidSettings,
    pub levels: usize,
    /// SD per level (Gaussian) or box edge per level (box), in voxels.
    pub level_sizes_voxels: Vec<f64>,
    /// Labels filtered as indicator fields (empty: the six coefficient fields were filtered).
    pub labels_modelled: Vec<u8>,
    pub fields_filtered: usize,
}

/// `OUT.json` beside `blur-pyramid`'s `OUT.npy`: the input, the layout of the array and the time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PyramidSidecar {
    pub tool: String,
    pub volume: PathBuf,
    /// The materials file, or a note that the built-in thesis table was used.
    pub materials: String,
    pub volume_shape_zyx: [usize; 3],
    pub voxel_size_mm_xyz: [f64; 3],
    pub output: PathBuf,
    pub output_shape: [usize; 6],
    /// The meaning of each axis of the output.
    pub axes: Vec<String>,
    pub pyramid: PyramidSummary,
    /// Wall time of the whole tool, reading and writing included.
    pub seconds: f64,
}

impl PyramidSidecar {
    pub const AXES: [&str; 6] = ["channel (R, G, B)", "level", "z", "y", "x", "(sigma_s, sigma_a) in 1/mm"];
}

/// Computes the pyramid level by level; `sink(level, channel, values)` receives each channel's
/// level as interleaved (σs, σa) in (z, y, x) order (length 2·voxels). Memory stays at a few
/// fields of the volume's size, whatever the number of levels.
pub fn build_pyramid(
    volume: &Volume,
    materials: &Materials,
    settings: &PyramidSettings,
    mut sink: impl FnMut(usize, usize, &[f32]) -> Result<()>,
) -> Result<PyramidSummary> {
    if volume.is_empty() {
        return Err(Error::invalid("cannot build a pyramid of an empty volume"));
    }
    if !(settings.truncate > 0.0 && settings.truncate.is_finite()) {
        return Err(Error::setting(
            "Gaussian truncation",
            format!("must be a positive number of SDs, got {}", settings.truncate),
        ));
    }
    if settings.kernel == Kernel::Gauss {
        // The widest level decides whether every kernel can be built.
        let sd = gaussian_sd(LEVELS - 1);
        crate::filters::separable::gaussian_radius(sd, settings.truncate).map_err(|_| {
            Error::setting(
                "Gaussian truncation",
                format!(
                    "{} SDs of the widest level ({sd} voxels) give a kernel radius over the limit of {} voxels",
                    settings.truncate,
                    crate::filters::separable::MAX_KERNEL_RADIUS
                ),
            )
        })?;
    }
    let basis = Basis::for_volume(volume, materials, settings.kernel == Kernel::Box);
    let n = volume.len();
    // The largest working buffer (the per-field blurs are a sixth of it each): a volume that a
    // reader accepts may still be too large to blur.
    crate::limits::check_bytes(
        &format!("the pyramid's working values for {n} voxels"),
        n as u128 * std::mem::size_of::<[f64; OUTPUTS]>() as u128,
    )?;
    let mut outputs = vec![[0.0f64; OUTPUTS]; n];
    let box_sums = match settings.kernel {
        Kernel::Box => Some(LabelBoxSums::new(volume, &basis.labels)?),
        Kernel::Gauss => None,
    };
    let fields: Vec<Vec<f64>> = match settings.kernel {
        Kernel::Gauss => (0..basis.weights.len()).map(|f| basis.field(f, volume, materials)).collect(),
        Kernel::Box => Vec::new(),
    };
    let mut blurred = Vec::new();
    let mut scratch = Vec::new();
    for level in 0..LEVELS {
        outputs.par_iter_mut().for_each(|o| *o = [0.0; OUTPUTS]);
        match &box_sums {
            Some(sums) => accumulate_box_level(volume, sums, &basis, box_size(level), &mut outputs),
            None => {
                let sd = gaussian_sd(level);
                let [oz, oy, ox] = std::array::from_fn(|a| {
                    AxisOperator::gaussian(volume.shape[a], sd, settings.truncate, Boundary::Nearest)
                });
                let ops = [oz?, oy?, ox?];
                for (f, field) in fields.iter().enumerate() {
                    blurred.clone_from(field);
                    if sd > 0.0 {
                        apply_separable(&mut blurred, &mut scratch, volume.shape, [&ops[0], &ops[1], &ops[2]]);
                    }
                    let w = basis.weights[f];
                    outputs.par_iter_mut().zip(blurred.par_iter()).for_each(|(o, &b)| {
                        for (acc, wo) in o.iter_mut().zip(w) {
                            *acc += wo * b;
                        }
                    });
                }
            }
        }
        if settings.reset_border {
            reset_border(&mut outputs, volume.shape);
        }
        for channel in 0..CHANNELS {
            let values: Vec<f32> =
                outputs.par_iter().flat_map_iter(|o| [o[2 * channel] as f32, o[2 * channel + 1] as f32]).collect();
            sink(level, channel, &values)?;
        }
    }
    let level_sizes_voxels = (0..LEVELS)
        .map(|l| match settings.kernel {
            Kernel::Gauss => gaussian_sd(l),
            Kernel::Box => box_size(l) as f64,
        })
        .collect();
    Ok(PyramidSummary {
        settings: settings.clone(),
        levels: LEVELS,
        level_sizes_voxels,
        labels_modelled: basis.labels.clone(),
        fields_filtered: basis.weights.len(),
    })
}

/// Box means of one level from the exact label counts. Along a row the boxes' x faces are the
/// clipped coordinates 0..=nx, so each row takes every label's prefix counts at its four (z, y)
/// corner lines once per x (`prefix_all`) and each box's counts by inclusion–exclusion from them.
fn accumulate_box_level(volume: &Volume, sums: &LabelBoxSums, basis: &Basis, k: usize, outputs: &mut [[f64; OUTPUTS]]) {
    let [nz, ny, nx] = volume.shape;
    let half = (k / 2) as i64;
    let inv_volume = 1.0 / (k as f64).powi(3);
    let labels = sums.labels().len();
    let clip = |v: i64, n: usize| v.clamp(0, n as i64);
    outputs.par_chunks_mut(nx).enumerate().for_each(|(row, out)| {
        let (z, y) = ((row / ny) as i64, (row % ny) as i64);
        let (z0, z1) = (clip(z - half, nz), clip(z - half + k as i64, nz));
        let (y0, y1) = (clip(y - half, ny), clip(y - half + k as i64, ny));
        // lines[(2·zi + yi)·(nx + 1) + x][label]: prefix counts at ([z0, z1][zi], [y0, y1][yi], x).
        let mut lines = vec![0u32; 4 * (nx + 1) * labels];
        for (line, (zc, yc)) in [(z0, y0), (z0, y1), (z1, y0), (z1, y1)].into_iter().enumerate() {
            for x in 0..=nx {
                let at = (line * (nx + 1) + x) * labels;
                sums.prefix_all([zc, yc, x as i64], &mut lines[at..at + labels]);
            }
        }
        let at = |line: usize, x: i64| (line * (nx + 1) + x as usize) * labels;
        let mut counts = vec![0u32; labels];
        for (x, o) in out.iter_mut().enumerate() {
            let (x0, x1) = (clip(x as i64 - half, nx), clip(x as i64 - half + k as i64, nx));
            let (c000, c001, c010, c011) = (at(0, x0), at(0, x1), at(1, x0), at(1, x1));
            let (c100, c101, c110, c111) = (at(2, x0), at(2, x1), at(3, x0), at(3, x1));
            for (i, n) in counts.iter_mut().enumerate() {
                // Inclusion–exclusion in wrapping arithmetic: the exact count fits (0 for a box
                // outside the volume, where the clipped faces coincide).
                *n = lines[c111 + i]
                    .wrapping_sub(lines[c011 + i])
                    .wrapping_sub(lines[c101 + i])
                    .wrapping_sub(lines[c110 + i])
                    .wrapping_add(lines[c001 + i])
                    .wrapping_add(lines[c010 + i])
                    .wrapping_add(lines[c100 + i])
                    .wrapping_sub(lines[c000 + i]);
            }
            for (&n, w) in counts.iter().zip(&basis.weights) {
                let fraction = n as f64 * inv_volume;
                for (acc, wo) in o.iter_mut().zip(w) {
                    *acc += wo * fraction;
                }
            }
        }
    });
}

/// Zeroes the voxels on the six faces of the array.
fn reset_border(outputs: &mut [[f64; OUTPUTS]], shape: [usize; 3]) {
    let [nz, ny, nx] = shape;
    outputs.par_chunks_mut(nx).enumerate().for_each(|(row, out)| {
        let (z, y) = (row / ny, row % ny);
        if z == 0 || z == nz - 1 || y == 0 || y == ny - 1 {
            out.iter_mut().for_each(|o| *o = [0.0; OUTPUTS]);
        } else {
            out[0] = [0.0; OUTPUTS];
            out[nx - 1] = [0.0; OUTPUTS];
        }
    });
}

/// Shape of the pyramid array: (channels, levels, z, y, x, 2).
pub fn pyramid_shape(volume: &Volume) -> [usize; 6] {
    [CHANNELS, LEVELS, volume.shape[0], volume.shape[1], volume.shape[2], 2]
}

/// Flat offset of block (channel, level) in the pyramid array.
pub fn block_offset(volume: &Volume, channel: usize, level: usize) -> usize {
    (channel * LEVELS + level) * volume.len() * 2
}
