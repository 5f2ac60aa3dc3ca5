//! Which samples an epoch holds: "model only what a scene needs" (issue 4, item 6).
//!
//! The thesis trained every level at every voxel (9 × the voxel count, plus 8 super-samples per
//! voxel of the finest level). Two options cut that down:
//!
//! - **bandwidth-matched counts** ([`SamplePlan::bandwidth_stride`]): level l, blurred with a
//!   Gaussian of SD σ_l cells, is band-limited, so it is sampled on average once per stride^d cells
//!   with stride = max(1, factor·σ_l) (factor 0.5: a grid of stride SD/2), with a floor of
//!   [`SamplePlan::min_level_samples`] per level. The cells are drawn afresh at random every
//!   epoch, so over many epochs every cell is visited;
//! - **the stencil region** ([`stencil_region`]): the appearance stage only reads the stencils
//!   around the requested surface voxels. The level-l stencil of centre c spans, per axis a with
//!   P = (9, 3, 6) cells of k = 2^l voxels, the voxels [c − ⌊P_a·k/2⌋, c − ⌊P_a·k/2⌋ + P_a·k) (the
//!   stencil module's `level_start`), so level l is trained only on the union of those boxes,
//!   clipped to the volume.
//!
//! Both combine: the per-level counts then apply to the region's cells.
//!
//! A volume whose faces are 0 by definition (`GridData::zero_faces`) is trained inside them only
//! ([`drop_faces`], [`interior_region`]): the step from the blurred field one voxel in to the
//! face's 0 is no part of the field, and a grid with nodes 16–64 voxels apart cannot make it.

use crate::stencil::PATCH;

/// The sampling of one training epoch.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SamplePlan {
    /// Per level: the cells (flat C-order indices) that may be sampled; `None`: every cell.
    pub region: Option<Vec<Vec<u32>>>,
    /// `Some(factor)`: sample level l once per stride^d cells on average, stride =
    /// max(1, factor·SD_l); `None`: every cell of every level once per epoch.
    pub bandwidth_stride: Option<f64>,
    /// The least samples of a level per epoch with bandwidth-matched counts.
    pub min_level_samples: usize,
}

impl SamplePlan {
    /// Whether this is the thesis's plain sampling (every cell of every level).
    pub fn is_plain(&self) -> bool {
        self.region.is_none() && self.bandwidth_stride.is_none()
    }

    /// The cells a level may draw from: its region's size, or all `cells`.
    pub fn pool(&self, level: usize, cells: usize) -> usize {
        self.region.as_ref().map_or(cells, |r| r[level].len())
    }

    /// Samples of `level` (SD `sd` cells, `dims` axes) per epoch.
    pub fn level_count(&self, level: usize, sd: f64, dims: usize, cells: usize) -> usize {
        let pool = self.pool(level, cells);
        match self.bandwidth_stride {
            None => pool,
            Some(f) => {
                let stride = (f * sd).max(1.0);
                let n = (pool as f64 / stride.powi(dims as i32)).ceil() as usize;
                n.max(self.min_level_samples).min(pool)
            }
        }
    }
}

/// For each level 0…`levels`−1, the cells of `shape` (z, y, x) that the level-l stencils
/// (P = (9, 3, 6) cells of 2^l voxels) of `centres` reach, clipped to the volume, in C order.
pub fn stencil_region(shape: [usize; 3], centres: &[[usize; 3]], levels: usize) -> Vec<Vec<u32>> {
    let cells = shape[0] * shape[1] * shape[2];
    let mut seed = vec![false; cells];
    for c in centres {
        if c[0] < shape[0] && c[1] < shape[1] && c[2] < shape[2] {
            seed[(c[0] * shape[1] + c[1]) * shape[2] + c[2]] = true;
        }
    }
    let strides = [shape[1] * shape[2], shape[2], 1];
    (0..levels)
        .map(|level| {
            let mut mask = seed.clone();
            for (a, &cells_a) in PATCH.iter().enumerate() {
                let span = cells_a as i64 * (1i64 << level.min(40));
                // Voxel v is covered by centre c iff c − ⌊span/2⌋ ≤ v < c − ⌊span/2⌋ + span,
                // i.e. c ∈ [v + ⌊span/2⌋ − span + 1, v + ⌊span/2⌋].
                let (lo_off, hi_off) = (span / 2 - span + 1, span / 2);
                dilate_axis(&mut mask, shape, strides, a, lo_off, hi_off);
            }
            mask.iter().enumerate().filter(|(_, m)| **m).map(|(i, _)| i as u32).collect()
        })
        .collect()
}

/// Removes the cells on the six faces of `shape` (z, y, x) from every level's list.
pub fn drop_faces(shape: [usize; 3], region: &mut [Vec<u32>]) {
    for cells in region.iter_mut() {
        cells.retain(|&c| is_interior(shape, c as usize));
    }
}

/// For each of `levels` levels, every cell of `shape` off its six faces, in C order.
pub fn interior_region(shape: [usize; 3], levels: usize) -> Vec<Vec<u32>> {
    vec![interior_cells(shape).map(|c| c as u32).collect(); levels]
}

/// The flat C-order indices of the cells of `shape` (z, y, x) off its six faces, ascending.
pub fn interior_cells(shape: [usize; 3]) -> impl Iterator<Item = usize> {
    (0..shape.iter().product::<usize>()).filter(move |&c| is_interior(shape, c))
}

/// Whether flat cell `flat` of `shape` (z, y, x) lies off the six faces.
pub fn is_interior(shape: [usize; 3], flat: usize) -> bool {
    let [_, ny, nx] = shape;
    let at = [flat / (ny * nx), flat / nx % ny, flat % nx];
    (0..3).all(|a| at[a] > 0 && at[a] + 1 < shape[a])
}

/// Along axis `a`: v ← any(mask[c] for c ∈ [v + lo, v + hi]) (clipped), via prefix counts.
fn dilate_axis(mask: &mut [bool], shape: [usize; 3], strides: [usize; 3], a: usize, lo: i64, hi: i64) {
    let n = shape[a];
    let others: Vec<usize> = (0..3).filter(|&b| b != a).collect();
    let mut prefix = vec![0u32; n + 1];
    for i in 0..shape[others[0]] {
        for j in 0..shape[others[1]] {
            let base = i * strides[others[0]] + j * strides[others[1]];
            for v in 0..n {
                prefix[v + 1] = prefix[v] + mask[base + v * strides[a]] as u32;
            }
            for v in 0..n as i64 {
                let from = (v + lo).clamp(0, n as i64) as usize;
                let to = (v + hi + 1).clamp(0, n as i64) as usize;
                mask[base + v as usize * strides[a]] = to > from && prefix[to] > prefix[from];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn region_is_the_union_of_the_stencil_boxes() {
        let shape = [40, 20, 30];
        let c = [20usize, 10, 15];
        let r = stencil_region(shape, &[c], 4);
        // Level 0: z [20 − 4, 20 − 4 + 9) = [16, 25), y [9, 12), x [12, 18).
        assert_eq!(r[0].len(), 9 * 3 * 6);
        let idx = |z: usize, y: usize, x: usize| ((z * 20 + y) * 30 + x) as u32;
        assert!(r[0].contains(&idx(16, 9, 12)) && r[0].contains(&idx(24, 11, 17)));
        assert!(!r[0].contains(&idx(25, 11, 17)) && !r[0].contains(&idx(15, 9, 12)));
        // Level 1: z [20 − 9, 20 + 9) = [11, 29), y [7, 13), x [9, 21).
        assert_eq!(r[1].len(), 18 * 6 * 12);
        // Level 3: z [20 − 36, …) clipped to [0, 40), y [10 − 12, 10 + 12) → [0, 20), x [−9, 39) → all.
        assert_eq!(r[3].len(), 40 * 20 * 30);
        // A second centre adds its box; overlaps are counted once; sorted C order.
        let r2 = stencil_region(shape, &[c, [0, 0, 0]], 1);
        assert_eq!(r2[0].len(), 9 * 3 * 6 + 5 * 2 * 3);
        assert!(r2[0].windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn faces_are_dropped() {
        let shape = [3, 4, 5];
        let interior = interior_region(shape, 2);
        // Only z = 1, y ∈ {1, 2}, x ∈ {1, 2, 3}.
        let want: Vec<u32> = [1, 2].iter().flat_map(|&y| (1..4).map(move |x| (20 + y * 5 + x) as u32)).collect();
        assert_eq!(interior, vec![want.clone(), want.clone()]);
        let mut all = vec![(0..60).collect::<Vec<u32>>()];
        drop_faces(shape, &mut all);
        assert_eq!(all[0], want);
        assert!(interior_region([2, 5, 5], 1)[0].is_empty());
    }

    #[test]
    fn bandwidth_counts_fall_with_the_sd() {
        let plan = SamplePlan { region: None, bandwidth_stride: Some(0.5), min_level_samples: 100 };
        let cells = 64 * 64 * 64;
        assert_eq!(plan.level_count(0, 0.0, 3, cells), cells);
        assert_eq!(plan.level_count(2, 2.0, 3, cells), cells);
        assert_eq!(plan.level_count(3, 4.0, 3, cells), cells / 8);
        assert_eq!(plan.level_count(4, 8.0, 3, cells), cells / 64);
        assert_eq!(plan.level_count(8, 128.0, 3, cells), 100); // the floor
        assert_eq!(plan.level_count(8, 128.0, 3, 50), 50); // never above the pool
        assert!(!plan.is_plain() && SamplePlan::default().is_plain());
    }
}
