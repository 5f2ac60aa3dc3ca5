//! The appearance of homogeneous mixtures of the printing materials, measured by Monte Carlo on
//! slabs: the naive baseline's lookup table and the printer's black and white.
//!
//! A mixture is a fraction per material on a simplex grid of step 1/`steps`. Its slab is the
//! mixture halftoned by the vector error diffusion of the test volumes over every voxel of a box
//! (`slab_mm`, x y z, at the printer's voxel size) in an air border, and its appearance is the mean
//! Monte Carlo appearance (mc-render's quantity) of the top-face voxels in the central
//! `patch_mm` square, far enough from the slab's sides that light lost through them does not
//! matter. `stderr` is the standard error of that mean over the patch's voxels, so it holds both
//! the Monte Carlo noise and the halftone's voxel-to-voxel variation.

use crate::generate::halftone::error_diffuse;
use crate::materials::{AIR, BLACK, CHANNELS, CYAN, MAGENTA, Materials, WHITE, YELLOW};
use crate::metrics::color::{delta_e2000, linear_rgb_to_lab};
use crate::surface::{FaceSet, exposed_by_flood};
use crate::transport::render::{RenderSettings, render};
use crate::volume::Volume;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The printing materials the optimiser mixes, in the order of every fraction vector.
pub const INKS: [u8; 5] = [CYAN, MAGENTA, YELLOW, BLACK, WHITE];

/// The CMYK coverage of a fraction vector (white is no ink), as the error diffusion takes it.
pub fn coverage(fractions: &[f64; INKS.len()]) -> [f64; 4] {
    [fractions[0], fractions[1], fractions[2], fractions[3]]
}

/// One measured mixture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mixture {
    /// Fraction of each material, in [`INKS`] order; they sum to 1.
    pub fractions: [f64; INKS.len()],
    /// Mean appearance of the patch (linear RGB) and its standard error.
    pub appearance: [f64; CHANNELS],
    pub stderr: [f64; CHANNELS],
}

/// `measure-mixtures`'s file: the mixtures and how they were measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MixtureTable {
    pub tool: String,
    /// The materials file, or a note that the built-in thesis table was used.
    pub materials: String,
    /// Slab size (x, y, z) and the central patch's side, mm; voxel size (x, y, z), mm.
    pub slab_mm: [f64; 3],
    pub patch_mm: f64,
    pub voxel_mm: [f64; 3],
    /// Denominator of the simplex grid.
    pub steps: u32,
    pub settings: RenderSettings,
    pub quantity: String,
    pub mixtures: Vec<Mixture>,
}

/// Every fraction vector with entries in multiples of 1/`steps` summing to 1, in lexicographic
/// order of the counts: C(steps + 4, 4) of them.
pub fn simplex_grid(steps: u32) -> Vec<[f64; INKS.len()]> {
    let mut out = Vec::new();
    let s = steps;
    for c in 0..=s {
        for m in 0..=s - c {
            for y in 0..=s - c - m {
                for k in 0..=s - c - m - y {
                    let w = s - c - m - y - k;
                    out.push([c, m, y, k, w].map(|n| n as f64 / s as f64));
                }
            }
        }
    }
    out
}

/// The slab of one mixture: `slab_mm` (x, y, z) of voxels of `voxel_mm` (x, y, z), halftoned,
/// inside a border of 2 air voxels.
pub fn mixture_slab(fractions: &[f64; INKS.len()], slab_mm: [f64; 3], voxel_mm: [f64; 3]) -> Volume {
    const BORDER: usize = 2;
    let inner: [usize; 3] = std::array::from_fn(|a| ((slab_mm[2 - a] / voxel_mm[2 - a]).round() as usize).max(1));
    let shape = inner.map(|n| n + 2 * BORDER);
    let mut volume = Volume::filled(shape, AIR, voxel_mm);
    let mut group = vec![0u8; volume.len()];
    for z in BORDER..BORDER + inner[0] {
        for y in BORDER..BORDER + inner[1] {
            for x in BORDER..BORDER + inner[2] {
                let i = volume.index(z, y, x);
                group[i] = 1;
                volume.labels[i] = WHITE;
            }
        }
    }
    let want = coverage(fractions);
    error_diffuse(shape, &group, |_, _, _| want, &mut volume.labels);
    volume
}

/// Renders the central `patch_mm` square of the top (+z) face of `volume` and returns its mean
/// appearance and the standard error of that mean over the voxels.
pub fn measure_patch(
    volume: &Volume,
    materials: &Materials,
    patch_mm: f64,
    settings: &RenderSettings,
) -> Result<([f64; CHANNELS], [f64; CHANNELS])> {
    let masks = exposed_by_flood(volume, FaceSet::ALL);
    let top = crate::surface::Face::new(0, true).bit();
    let [_, ny, nx] = volume.shape;
    let voxel = volume.voxel_size_zyx();
    let (cy, cx) = (ny as f64 / 2.0, nx as f64 / 2.0);
    let (hy, hx) = (patch_mm / 2.0 / voxel[1], patch_mm / 2.0 / voxel[2]);
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    for (i, &m) in masks.iter().enumerate() {
        let (z, y, x) = (i / (ny * nx), i / nx % ny, i % nx);
        let inside = ((y as f64 + 0.5) - cy).abs() <= hy && ((x as f64 + 0.5) - cx).abs() <= hx;
        if m & top != 0 && inside {
            positions.push([z as i32, y as i32, x as i32]);
            faces.push(m);
        }
    }
    if positions.len() < 2 {
        return Err(Error::setting(
            "patch",
            format!("{patch_mm} mm holds {} top voxels; need 2 or more", positions.len()),
        ));
    }
    let appearance = render(volume, materials, &positions, &faces, settings, &|_, _| {})?;
    let n = positions.len() as f64;
    let mut mean = [0.0; CHANNELS];
    let mut stderr = [0.0; CHANNELS];
    for c in 0..CHANNELS {
        let values: Vec<f64> = appearance.mean.iter().map(|v| v[c] as f64).collect();
        mean[c] = values.iter().sum::<f64>() / n;
        let variance = values.iter().map(|v| (v - mean[c]).powi(2)).sum::<f64>() / (n - 1.0);
        stderr[c] = (variance / n).sqrt();
    }
    Ok((mean, stderr))
}

impl MixtureTable {
    /// Reads and checks a table: at least one mixture, fractions in [0, 1] summing to 1,
    /// finite non-negative appearances, and solid black and solid white among the mixtures.
    pub fn load(path: &Path) -> Result<MixtureTable> {
        let table: MixtureTable = crate::io::json::read_json(path)?;
        if table.mixtures.is_empty() {
            return Err(Error::format(path, "no mixtures"));
        }
        for (i, m) in table.mixtures.iter().enumerate() {
            let sum: f64 = m.fractions.iter().sum();
            if m.fractions.iter().any(|f| !(0.0..=1.0).contains(f)) || (sum - 1.0).abs() > 1e-6 {
                return Err(Error::format(path, format!("mixture {i}: fractions {:?} are not a mixture", m.fractions)));
            }
            if m.appearance.iter().chain(&m.stderr).any(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(Error::format(
                    path,
                    format!("mixture {i}: appearance {:?} is not finite and ≥ 0", m.appearance),
                ));
            }
        }
        for (ink, name) in [(BLACK, "black"), (WHITE, "white")] {
            if table.solid(ink).is_none() {
                return Err(Error::format(path, format!("no solid {name} among the mixtures")));
            }
        }
        Ok(table)
    }

    /// The mixture of `ink` alone.
    pub fn solid(&self, ink: u8) -> Option<&Mixture> {
        let slot = INKS.iter().position(|&i| i == ink)?;
        self.mixtures.iter().find(|m| m.fractions[slot] == 1.0)
    }

    /// The mixture whose appearance is nearest `rgb` (linear RGB) in ΔE2000; the first of equals.
    pub fn nearest(&self, rgb: [f64; CHANNELS]) -> &Mixture {
        let lab = linear_rgb_to_lab(rgb);
        let mut best = (f64::INFINITY, &self.mixtures[0]);
        for m in &self.mixtures {
            let d = delta_e2000(lab, linear_rgb_to_lab(m.appearance));
            if d < best.0 {
                best = (d, m);
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_holds_every_mixture_once() {
        let grid = simplex_grid(4);
        assert_eq!(grid.len(), 70); // C(8, 4)
        for f in &grid {
            assert!((f.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!(f.iter().all(|v| (v * 4.0).fract() == 0.0));
        }
        let mut sorted: Vec<String> = grid.iter().map(|f| format!("{f:?}")).collect();
        sorted.dedup();
        assert_eq!(sorted.len(), 70);
        assert_eq!(simplex_grid(1).len(), 5);
    }

    #[test]
    fn a_slab_carries_its_fractions() {
        let fractions = [0.25, 0.0, 0.5, 0.0, 0.25];
        let slab = mixture_slab(&fractions, [2.0, 2.0, 0.5], crate::volume::PRINTER_VOXEL_MM_XYZ);
        let counts = slab.label_counts();
        let material = slab.material_voxels() as f64;
        for (slot, &ink) in INKS.iter().enumerate() {
            let share = counts[ink as usize] as f64 / material;
            assert!((share - fractions[slot]).abs() < 0.01, "ink {ink}: {share} vs {}", fractions[slot]);
        }
    }
}
