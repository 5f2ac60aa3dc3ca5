//! Config B from the compact pyramid (`--source gauss-compact`): the same cells as
//! [`GaussStencils`](super::GaussStencils) reads from the full pyramid, from levels stored at the
//! resolution their blur allows and only where these positions' stencils look
//! ([`CompactPyramid`]), built from the volume in memory.
//!
//! Per axis a cell's sample is the full pyramid's: the one or two voxels around its clamped centre
//! ([`cell_taps`]). The full pyramid resets its face voxels to air after blurring, so taps on a
//! face add nothing here. Each remaining tap is read from the level's nodes: at stride 1 the node
//! is the voxel itself (exact, up to the f32 sum of the fields); at stride s ≥ 2 it is the
//! Catmull–Rom cubic through the four nodes around it (error O((s/SD)³) of the level's range,
//! measured in README "At print size"). Level 0 is each voxel's own coefficients from the labels,
//! as in the full pyramid.

use super::gauss::{CellTaps, cell_taps};
use super::{PATCH, StencilSource, value_index};
use crate::filters::compact_pyramid::{BLOCK, CompactPyramid, LevelSummary, SampledLevel};
use crate::filters::pyramid::{Kernel, LEVELS, OUTPUTS, PyramidSettings};
use crate::materials::{CHANNELS, Materials};
use crate::volume::Volume;
use crate::{Error, Result};
use rayon::prelude::*;
use std::ops::Range;

/// The quality of Config B's compact pyramid: nodes SD/4 apart (README "At print size").
pub const DEFAULT_QUALITY: u32 = 2;

/// The highest quality accepted: nodes SD/2^6 apart (every level at stride 1 from 6 on).
pub const MAX_QUALITY: u32 = 7;

/// Gaussian stencils from a [`CompactPyramid`] of the volume, for the positions it was built for.
pub struct CompactGaussStencils {
    shape: [usize; 3],
    labels: Vec<u8>,
    /// Level 0: each label's six outputs, as the full pyramid rounds them.
    coefficients: Box<[[f32; OUTPUTS]; 256]>,
    pyramid: CompactPyramid,
}

/// The nodes along one axis that a cell reads, `first .. first + count`, and their weights;
/// `count` is 0 where every tap lies on a face (the cell is air).
#[derive(Clone, Copy, Debug)]
struct AxisNodes {
    first: usize,
    count: usize,
    weight: [f64; 5],
}

/// Catmull–Rom weights of the nodes at −1, 0, 1, 2 strides for a point `u` ∈ [0, 1) of the way
/// from node 0 to node 1: exact at the nodes (u = 0 gives 0, 1, 0, 0) and for quadratics.
fn catmull_rom(u: f64) -> [f64; 4] {
    let (u2, u3) = (u * u, u * u * u);
    [0.5 * (-u3 + 2.0 * u2 - u), 0.5 * (3.0 * u3 - 5.0 * u2 + 2.0), 0.5 * (-3.0 * u3 + 4.0 * u2 + u), 0.5 * (u3 - u2)]
}

/// The node weights of a cell's taps on an axis of `n` voxels for a level with `stride`. Node j
/// sits at voxel (j − 1)·stride ([`SampledLevel::node_position`]).
fn axis_nodes(taps: CellTaps, n: usize, stride: usize) -> AxisNodes {
    let mut weight = [0.0; 6];
    let kept = (0..taps.count).map(|t| (taps.voxel[t], taps.weight[t])).filter(|&(v, _)| v > 0 && v + 1 < n);
    let base = match kept.clone().map(|(v, _)| v / stride).min() {
        Some(j) => j,
        None => return AxisNodes { first: 0, count: 0, weight: [0.0; 5] },
    };
    for (v, w) in kept {
        let j = v / stride;
        if stride == 1 {
            // Node v + 1 is voxel v.
            weight[j - base + 1] += w;
        } else {
            let u = (v % stride) as f64 / stride as f64;
            for (m, c) in catmull_rom(u).into_iter().enumerate() {
                weight[j - base + m] += w * c;
            }
        }
    }
    // Nodes base .. base + 5 hold the weights; keep the span from the first to the last non-zero.
    let lo = weight.iter().position(|&w| w != 0.0).unwrap_or(0);
    let hi = weight.iter().rposition(|&w| w != 0.0).unwrap_or(0);
    let mut kept_weight = [0.0; 5];
    kept_weight[..=hi - lo].copy_from_slice(&weight[lo..=hi]);
    AxisNodes { first: base + lo, count: hi - lo + 1, weight: kept_weight }
}

impl CompactGaussStencils {
    /// Lays out the compact pyramid of `volume` at `quality` (nodes SD/2^quality apart, at least
    /// one voxel), marks the blocks the stencils of `positions` read, and computes them.
    /// `materials` must cover the volume's labels (see `Volume::load_checked`).
    pub fn new(volume: &Volume, materials: &Materials, positions: &[[usize; 3]], quality: u32) -> Result<Self> {
        if quality > MAX_QUALITY {
            return Err(Error::setting(
                "compact pyramid quality",
                format!("{quality} is more than {MAX_QUALITY} (nodes SD/2^{MAX_QUALITY} apart, every level exact)"),
            ));
        }
        let shape = volume.shape;
        if let Some(p) = positions.iter().find(|p| (0..3).any(|a| p[a] >= shape[a])) {
            return Err(Error::invalid(format!("position {p:?} lies outside the volume of shape {shape:?}")));
        }
        let pyramid = CompactPyramid::layout(shape, quality)?;
        positions.par_iter().for_each(|&centre| {
            for level in 1..LEVELS {
                let grid = pyramid.level(level);
                let spans: [Vec<Range<usize>>; 3] = std::array::from_fn(|a| {
                    (0..PATCH[a])
                        .map(|i| {
                            axis_nodes(cell_taps(centre[a], PATCH[a], shape[a], level, i), shape[a], grid.stride())
                        })
                        .filter(|nodes| nodes.count > 0)
                        .map(|nodes| nodes.first..nodes.first + nodes.count)
                        .collect()
                });
                // Where every cell of the level is air on some axis, nothing is read.
                if spans.iter().all(|s| !s.is_empty()) {
                    grid.mark([&spans[0], &spans[1], &spans[2]]);
                }
            }
        });
        let pyramid = pyramid.build(volume, materials, &PyramidSettings::new(Kernel::Gauss))?;
        let mut coefficients = Box::new([[0.0f32; OUTPUTS]; 256]);
        for channel in 0..CHANNELS {
            for (label, &(s, a)) in materials.coefficient_table(channel).iter().enumerate() {
                coefficients[label][2 * channel] = s as f32;
                coefficients[label][2 * channel + 1] = a as f32;
            }
        }
        Ok(CompactGaussStencils { shape, labels: volume.labels.clone(), coefficients, pyramid })
    }

    /// What each level stores.
    pub fn summary(&self) -> Vec<LevelSummary> {
        self.pyramid.summary()
    }

    fn fill_level_zero(&self, centre: [usize; 3], out: &mut [f32]) {
        let [_, ny, nx] = self.shape;
        for z in 0..PATCH[0] {
            for y in 0..PATCH[1] {
                for x in 0..PATCH[2] {
                    let voxel: [usize; 3] = std::array::from_fn(|a| {
                        cell_taps(centre[a], PATCH[a], self.shape[a], 0, [z, y, x][a]).voxel[0]
                    });
                    // The faces are air in the full pyramid (its border reset).
                    let on_face = (0..3).any(|a| voxel[a] == 0 || voxel[a] + 1 == self.shape[a]);
                    let values = if on_face {
                        [0.0; OUTPUTS]
                    } else {
                        self.coefficients[self.labels[(voxel[0] * ny + voxel[1]) * nx + voxel[2]] as usize]
                    };
                    for channel in 0..CHANNELS {
                        let o = value_index(channel, 0, [z, y, x], 0);
                        out[o] = values[2 * channel];
                        out[o + 1] = values[2 * channel + 1];
                    }
                }
            }
        }
    }

    fn fill_level(&self, level: usize, grid: &SampledLevel, centre: [usize; 3], out: &mut [f32]) {
        let empty = AxisNodes { first: 0, count: 0, weight: [0.0; 5] };
        let mut axes = [[empty; 9]; 3];
        for a in 0..3 {
            for (i, nodes) in axes[a][..PATCH[a]].iter_mut().enumerate() {
                *nodes =
                    axis_nodes(cell_taps(centre[a], PATCH[a], self.shape[a], level, i), self.shape[a], grid.stride());
            }
        }
        for (z, nz) in axes[0][..PATCH[0]].iter().enumerate() {
            for (y, ny) in axes[1][..PATCH[1]].iter().enumerate() {
                for (x, nx) in axes[2][..PATCH[2]].iter().enumerate() {
                    let mut sum = [0.0f64; OUTPUTS];
                    for iz in 0..nz.count {
                        for iy in 0..ny.count {
                            let wzy = nz.weight[iz] * ny.weight[iy];
                            // The x nodes one block at a time: one lookup each, in the same
                            // order as node by node, so the same sums.
                            let mut ix = 0;
                            while ix < nx.count {
                                let first = nx.first + ix;
                                let len = (BLOCK - first % BLOCK).min(nx.count - ix);
                                // A node outside the stored blocks cannot happen (the layout marked
                                // every node these cells read); should it, the stencil is NaN and
                                // write_stencils reports it.
                                match grid.row([nz.first + iz, ny.first + iy, first], len) {
                                    Some(row) => {
                                        for (values, &wx) in row.chunks_exact(OUTPUTS).zip(&nx.weight[ix..]) {
                                            let w = wzy * wx;
                                            for (s, &v) in sum.iter_mut().zip(values) {
                                                *s += w * v as f64;
                                            }
                                        }
                                    }
                                    None => sum = [f64::NAN; OUTPUTS],
                                }
                                ix += len;
                            }
                        }
                    }
                    for channel in 0..CHANNELS {
                        let o = value_index(channel, level, [z, y, x], 0);
                        out[o] = sum[2 * channel] as f32;
                        out[o + 1] = sum[2 * channel + 1] as f32;
                    }
                }
            }
        }
    }
}

impl StencilSource for CompactGaussStencils {
    fn fill(&self, centre: [usize; 3], out: &mut [f32]) {
        self.fill_level_zero(centre, out);
        for level in 1..LEVELS {
            self.fill_level(level, self.pyramid.level(level), centre, out);
        }
    }

    fn table_bytes(&self) -> Option<usize> {
        Some(self.pyramid.bytes() + self.labels.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catmull_rom_reproduces_quadratics_and_sums_to_one() {
        for u in [0.0, 0.25, 0.5, 0.9] {
            let w = catmull_rom(u);
            let at = |f: &dyn Fn(f64) -> f64| (0..4).map(|m| w[m] * f(m as f64 - 1.0)).sum::<f64>();
            assert!((at(&|_| 1.0) - 1.0).abs() < 1e-15);
            assert!((at(&|t| 3.0 * t - 2.0) - (3.0 * u - 2.0)).abs() < 1e-14);
            assert!((at(&|t| t * t) - u * u).abs() < 1e-14);
        }
        assert_eq!(catmull_rom(0.0), [0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn face_taps_are_dropped_and_exact_levels_read_the_voxel() {
        let two = CellTaps { count: 2, voxel: [0, 1], weight: [0.5, 0.5] };
        let nodes = axis_nodes(two, 10, 1);
        assert_eq!((nodes.first, nodes.count), (2, 1));
        assert_eq!(nodes.weight[0], 0.5);
        let clamped = CellTaps { count: 1, voxel: [9, 0], weight: [1.0, 0.0] };
        assert_eq!(axis_nodes(clamped, 10, 4).count, 0);
        let inner = CellTaps { count: 2, voxel: [4, 5], weight: [0.5, 0.5] };
        let nodes = axis_nodes(inner, 10, 1);
        assert_eq!((nodes.first, nodes.count, nodes.weight[..2].to_vec()), (5, 2, vec![0.5, 0.5]));
        // Stride 2: voxel 4 is node 3 exactly, voxel 5 halfway between nodes 3 and 4.
        let nodes = axis_nodes(inner, 10, 2);
        assert_eq!((nodes.first, nodes.count), (2, 4));
        let cr = catmull_rom(0.5);
        let want = [0.5 * cr[0], 0.5 + 0.5 * cr[1], 0.5 * cr[2], 0.5 * cr[3]];
        for (got, want) in nodes.weight.iter().zip(want) {
            assert!((got - want).abs() < 1e-15, "{:?} vs {want}", nodes.weight);
        }
    }
}
