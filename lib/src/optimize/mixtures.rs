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

    /// For each of `targets` (linear RGB), the index of the mixture whose appearance is nearest it
    /// in ΔE2000; the first of equals.
    pub fn nearest(&self, targets: &[[f64; CHANNELS]]) -> Vec<usize> {
        use rayon::prelude::*;
        let labs: Vec<[f64; 3]> = self.mixtures.iter().map(|m| linear_rgb_to_lab(m.appearance)).collect();
        targets
            .par_iter()
            .map(|&rgb| {
                let lab = linear_rgb_to_lab(rgb);
                let mut best = (f64::INFINITY, 0);
                for (i, &m) in labs.iter().enumerate() {
                    let d = delta_e2000(lab, m);
                    if d < best.0 {
                        best = (d, i);
                    }
                }
                best.1
            })
            .collect()
    }

    /// The table on the finer grid of step 1/`steps`, a multiple of the table's own, each new
    /// mixture's appearance interpolated piecewise linearly, in `space`, between the measured ones
    /// over Kuhn's triangulation of the simplex grid, as a printer profile interpolates its
    /// measured chart; its standard error is the interpolation weights' propagation of theirs.
    /// The measured mixtures keep their values. An interpolated appearance is an estimate, not a
    /// measurement: a baseline built on one is judged by Monte Carlo. `path` names the table in
    /// errors.
    pub fn refined(&self, steps: u32, space: Interpolation, path: &Path) -> Result<MixtureTable> {
        if steps == 0 || !steps.is_multiple_of(self.steps) || steps > MAX_REFINED_STEPS {
            return Err(Error::setting(
                "naive steps",
                format!("{steps}: give a multiple of the table's {} steps, at most {MAX_REFINED_STEPS}", self.steps),
            ));
        }
        let measured: std::collections::HashMap<[u32; INKS.len()], &Mixture> =
            self.mixtures.iter().map(|m| (grid_counts(&m.fractions, self.steps), m)).collect();
        let mut mixtures = Vec::new();
        for fractions in simplex_grid(steps) {
            let vertices = kuhn_vertices(&fractions, self.steps);
            let mut found = Vec::with_capacity(vertices.len());
            for (counts, weight) in vertices {
                let m = measured.get(&counts).ok_or_else(|| {
                    let at = counts.map(|c| c as f64 / self.steps as f64);
                    Error::format(path, format!("the grid's mixture {at:?} is missing: cannot interpolate"))
                })?;
                found.push((*m, weight));
            }
            // A measured mixture is copied, not sent through the space and back (K/S would round).
            if let [(m, _)] = found[..] {
                mixtures.push(m.clone());
                continue;
            }
            let mut value = [0.0; CHANNELS];
            let mut variance = [0.0; CHANNELS];
            for (m, weight) in found {
                for c in 0..CHANNELS {
                    let (v, slope) = space.forward(m.appearance[c]);
                    value[c] += weight * v;
                    variance[c] += (weight * slope * m.stderr[c]).powi(2);
                }
            }
            let appearance = value.map(|v| space.inverse(v));
            // First order: the standard error in the space, back through the slope there.
            let stderr = std::array::from_fn(|c| variance[c].sqrt() / space.forward(appearance[c]).1);
            mixtures.push(Mixture { fractions, appearance, stderr });
        }
        Ok(MixtureTable { steps, mixtures, ..self.clone() })
    }
}

/// What [`MixtureTable::refined`] interpolates linearly in the fractions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// The appearance (linear RGB) itself.
    Appearance,
    /// Kubelka–Munk's K/S = (1 − R)² / 2R of each channel's reflectance R, linear in the
    /// concentrations of an ideal mixture (one-constant theory): a little of a dark material
    /// darkens a light mixture much more than its share, as K/S says and R does not.
    KubelkaMunk,
}

/// The reflectances K/S maps: from this (K/S = 5·10⁵) to 1 (K/S = 0).
const MIN_KM_REFLECTANCE: f64 = 1e-6;

impl Interpolation {
    pub fn parse(text: &str) -> Result<Interpolation> {
        match text {
            "appearance" => Ok(Interpolation::Appearance),
            "ks" => Ok(Interpolation::KubelkaMunk),
            _ => Err(Error::setting("naive interpolation", format!("{text:?}: give appearance or ks"))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Interpolation::Appearance => "appearance",
            Interpolation::KubelkaMunk => "ks",
        }
    }

    /// A reflectance's value in the space and the slope |d value / d R| there.
    fn forward(self, r: f64) -> (f64, f64) {
        match self {
            Interpolation::Appearance => (r, 1.0),
            Interpolation::KubelkaMunk => {
                let r = r.clamp(MIN_KM_REFLECTANCE, 1.0);
                ((1.0 - r).powi(2) / (2.0 * r), ((1.0 - r * r) / (2.0 * r * r)).max(f64::MIN_POSITIVE))
            }
        }
    }

    /// The reflectance of a value in the space.
    fn inverse(self, v: f64) -> f64 {
        match self {
            Interpolation::Appearance => v,
            // The root in (0, 1] of R² − 2(1 + q)R + 1 = 0, written to keep its digits at large q.
            Interpolation::KubelkaMunk => {
                let q = v.max(0.0);
                1.0 / (1.0 + q + (q * q + 2.0 * q).sqrt())
            }
        }
    }
}

/// The finest grid [`MixtureTable::refined`] makes: C(36, 4) = 58 905 mixtures.
pub const MAX_REFINED_STEPS: u32 = 32;

/// The counts (multiples of 1/`steps`) of a grid mixture's fractions.
fn grid_counts(fractions: &[f64; INKS.len()], steps: u32) -> [u32; INKS.len()] {
    fractions.map(|f| (f * steps as f64).round() as u32)
}

/// The vertices (grid counts at step 1/`steps`) and barycentric weights of the simplex of Kuhn's
/// triangulation that holds `fractions`. In cumulative coordinates y_j = steps · (f_0 + … + f_j),
/// j < 4, the grid's mixtures are the integer points with 0 ≤ y_0 ≤ … ≤ y_3 ≤ steps; the point
/// lies in the unit cube at ⌊y⌋, whose Kuhn simplex is walked from ⌊y⌋ by adding the unit
/// vectors in decreasing order of the fractional parts. Ties go to the larger index, so that
/// every vertex keeps y's order and is a mixture. Vertices of zero weight are left out.
fn kuhn_vertices(fractions: &[f64; INKS.len()], steps: u32) -> Vec<([u32; INKS.len()], f64)> {
    const D: usize = INKS.len() - 1;
    let mut y = [0.0; D];
    let mut sum = 0.0;
    for j in 0..D {
        sum += fractions[j] * steps as f64;
        // A grid point's coordinates are integers up to rounding; snap them so that floor is exact.
        y[j] = if (sum - sum.round()).abs() < 1e-9 { sum.round() } else { sum }.clamp(0.0, steps as f64);
    }
    let base: [u32; D] = y.map(|v| v.floor() as u32);
    let t: [f64; D] = std::array::from_fn(|j| y[j] - base[j] as f64);
    let mut order: [usize; D] = std::array::from_fn(|j| j);
    order.sort_by(|&a, &b| t[b].total_cmp(&t[a]).then(b.cmp(&a)));
    let mut vertex = base;
    let mut out = Vec::with_capacity(D + 1);
    for k in 0..=D {
        let upper = if k == 0 { 1.0 } else { t[order[k - 1]] };
        let lower = if k == D { 0.0 } else { t[order[k]] };
        let weight = upper - lower;
        if weight > 1e-12 {
            let mut counts = [0u32; INKS.len()];
            let mut previous = 0;
            for j in 0..D {
                // Never below 0 by the order above; saturating, an impossible vertex is not a
                // mixture of the table, and the caller names it rather than panicking.
                counts[j] = vertex[j].saturating_sub(previous);
                previous = vertex[j];
            }
            counts[D] = steps.saturating_sub(previous);
            out.push((counts, weight));
        }
        if k < D {
            vertex[order[k]] += 1;
        }
    }
    out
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

    /// A table of the grid at `steps` whose appearance is an affine function of the fractions.
    fn affine_table(steps: u32) -> MixtureTable {
        let appearance = |f: &[f64; 5]| -> [f64; 3] {
            std::array::from_fn(|c| 0.05 + (0..5).map(|i| f[i] * (0.1 + 0.17 * ((i + 2 * c) % 5) as f64)).sum::<f64>())
        };
        MixtureTable {
            tool: "test".into(),
            materials: "test".into(),
            slab_mm: [1.0; 3],
            patch_mm: 1.0,
            voxel_mm: [0.1; 3],
            steps,
            settings: RenderSettings::default(),
            quantity: "test".into(),
            mixtures: simplex_grid(steps)
                .iter()
                .map(|f| Mixture { fractions: *f, appearance: appearance(f), stderr: [0.01; 3] })
                .collect(),
        }
    }

    #[test]
    fn kuhn_weights_are_barycentric_coordinates_of_the_point() {
        let mut rng = crate::rng::Pcg32::new(7, 1);
        for trial in 0..2000 {
            // Random points, half of them on faces and edges of the simplex (zero fractions).
            let mut raw: [f64; 5] = std::array::from_fn(|_| rng.uniform());
            if trial % 2 == 0 {
                raw[trial / 2 % 5] = 0.0;
                raw[(trial / 2 + 2) % 5] = 0.0;
            }
            let sum: f64 = raw.iter().sum();
            let f = raw.map(|v| v / sum);
            let vertices = kuhn_vertices(&f, 4);
            assert!(!vertices.is_empty() && vertices.len() <= 5);
            let total: f64 = vertices.iter().map(|v| v.1).sum();
            assert!((total - 1.0).abs() < 1e-12, "{f:?}: weights sum to {total}");
            for (counts, weight) in &vertices {
                assert_eq!(counts.iter().sum::<u32>(), 4, "{f:?}: vertex {counts:?}");
                assert!(*weight > 0.0);
            }
            for i in 0..5 {
                let back: f64 = vertices.iter().map(|(c, w)| w * c[i] as f64 / 4.0).sum();
                assert!((back - f[i]).abs() < 1e-12, "{f:?}: fraction {i} comes back as {back}");
            }
        }
        // A grid point is its own single vertex.
        assert_eq!(kuhn_vertices(&[0.25, 0.0, 0.5, 0.0, 0.25], 4), vec![([1, 0, 2, 0, 1], 1.0)]);
    }

    #[test]
    fn refining_keeps_the_measured_mixtures_and_is_exact_for_affine_appearance() {
        let table = affine_table(4);
        let path = Path::new("table.json");
        for space in [Interpolation::Appearance, Interpolation::KubelkaMunk] {
            assert_eq!(table.refined(4, space, path).unwrap(), table);
        }
        let fine = table.refined(12, Interpolation::Appearance, path).unwrap();
        let exact = affine_table(12);
        assert_eq!(fine.mixtures.len(), 1820); // C(16, 4)
        for (got, want) in fine.mixtures.iter().zip(&exact.mixtures) {
            assert_eq!(got.fractions, want.fractions);
            for c in 0..3 {
                assert!((got.appearance[c] - want.appearance[c]).abs() < 1e-12, "{:?}", got.fractions);
            }
            // Interpolating between independent measurements averages their noise down.
            assert!(got.stderr.iter().all(|&s| s > 0.0 && s <= 0.01 + 1e-15));
        }
        // Measured mixtures appear unchanged in the refined table.
        for m in &table.mixtures {
            assert!(fine.mixtures.contains(m));
        }
    }

    #[test]
    fn kubelka_munk_round_trips_and_interpolates_k_over_s() {
        for r in [1e-6, 0.012, 0.1, 0.5, 0.88, 0.999, 1.0] {
            let (q, slope) = Interpolation::KubelkaMunk.forward(r);
            assert!((Interpolation::KubelkaMunk.inverse(q) - r).abs() < 1e-12 * r.max(1e-3), "{r}");
            assert!(slope > 0.0 && slope.is_finite());
        }
        // Half-way between black (R 0.01) and white (R 0.9) in K/S: far darker than half-way in R.
        let mut table = affine_table(1);
        for m in &mut table.mixtures {
            m.appearance = if m.fractions[4] == 1.0 { [0.9; 3] } else { [0.01; 3] };
        }
        let fine = table.refined(2, Interpolation::KubelkaMunk, Path::new("t.json")).unwrap();
        let half = fine.mixtures.iter().find(|m| m.fractions == [0.0, 0.0, 0.0, 0.5, 0.5]).unwrap();
        let q = |r: f64| (1.0 - r).powi(2) / (2.0 * r);
        let want = Interpolation::KubelkaMunk.inverse((q(0.01) + q(0.9)) / 2.0);
        assert!((half.appearance[0] - want).abs() < 1e-12 && want < 0.03, "{:?} vs {want}", half.appearance);
        assert!(half.stderr[0] > 0.0 && half.stderr[0].is_finite());
    }

    #[test]
    fn refining_refuses_other_steps_and_an_incomplete_grid() {
        let table = affine_table(4);
        let path = Path::new("table.json");
        for steps in [0, 6, 36] {
            let e = table.refined(steps, Interpolation::Appearance, path).unwrap_err().to_string();
            assert!(e.contains("multiple of the table's 4 steps"), "{e}");
        }
        let mut holey = table.clone();
        holey.mixtures.retain(|m| m.fractions != [0.25, 0.25, 0.25, 0.0, 0.25]);
        let e = holey.refined(8, Interpolation::KubelkaMunk, path).unwrap_err().to_string();
        assert!(e.contains("table.json") && e.contains("missing"), "{e}");
    }

    #[test]
    fn nearest_is_the_brute_force_minimum() {
        let table = affine_table(4);
        let targets = [[0.3, 0.4, 0.5], [0.05, 0.05, 0.05], [0.9, 0.2, 0.6]];
        let found = table.nearest(&targets);
        for (t, &i) in targets.iter().zip(&found) {
            let lab = linear_rgb_to_lab(*t);
            let d = |m: &Mixture| delta_e2000(lab, linear_rgb_to_lab(m.appearance));
            assert!(table.mixtures.iter().all(|m| d(&table.mixtures[i]) <= d(m)));
        }
    }
}
