//! The Gaussian pyramid of Config B at the resolution each level's blur allows, and only where
//! the stencils look (issue 13: the full pyramid is 216 B per voxel).
//!
//! Level l ≥ 1 (SD 2^(l−1) voxels) is the blurred (σs, σa) of the three channels on a grid of
//! nodes [`level_stride`] voxels apart: SD/2^q for a quality q, half that from level 5 on, at
//! least one voxel. Only the blocks of [`BLOCK`]³ nodes that the caller marked (those its queries
//! read) are kept, and within a block only the product of the z, y and x node coordinates marked
//! there (a flat face's stencils read 2 of every 2^l layers of level l along its normal). Node j
//! of an axis sits at voxel coordinate (j − 1)·stride, so an axis of n voxels has
//! (n − 1)/stride + 4 nodes: one before the first voxel and two after the last, what cubic
//! interpolation needs anywhere in [0, n − 1]. Nodes outside the volume hold the blur of the
//! edge-extended field (the pyramid's nearest-edge boundary). The values are the blur *before* the
//! full pyramid's border reset: the reader drops the face voxels itself
//! (`stencil::CompactGaussStencils`). Level 0 is not stored (it is the labels' coefficients).
//!
//! Each level is built from the label indicators like `pyramid::build_pyramid`, with the blur
//! evaluated only at the nodes (`AxisOperator::gaussian_at`), so a coarse level costs a fraction
//! of a full-resolution one; the six outputs are summed over the fields in f32 (at most five
//! terms, about 2 ulp against the full pyramid's single rounding from f64).

use crate::filters::pyramid::{Basis, LEVELS, OUTPUTS, PyramidSettings, gaussian_sd};
use crate::filters::separable::{AxisOperator, apply_separable};
use crate::materials::Materials;
use crate::volume::Volume;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::ops::Range;
use std::sync::atomic::{AtomicU8, Ordering};

/// Nodes per block edge.
pub const BLOCK: usize = 8;
/// Offset of a block that is not stored.
const ABSENT: u64 = u64::MAX;

/// The first level whose nodes are one quality step finer: from SD 16 voxels on, the grids are
/// small (under 3 B per voxel) and the relative error at the same SD/stride is larger (the five
/// test volumes, README "At print size").
pub const FINER_FROM_LEVEL: usize = 5;

/// Voxels between the nodes of level `level` ≥ 1 at quality `quality`: SD/2^quality =
/// 2^(level − 1 − quality), and half that from [`FINER_FROM_LEVEL`] on; at least 1.
pub fn level_stride(level: usize, quality: u32) -> usize {
    let finer = (level >= FINER_FROM_LEVEL) as i64;
    1 << (level as i64 - 1 - quality as i64 - finer).clamp(0, 30)
}

/// One level's node grid: which nodes of which blocks are stored, and their values.
pub struct SampledLevel {
    stride: usize,
    nodes: [usize; 3],
    blocks: [usize; 3],
    /// Per block (z, y, x order): the index of its first node in `values`, or [`ABSENT`].
    offsets: Vec<u64>,
    /// Per block: bit i of axis a set where the block's i-th node coordinate on that axis is
    /// stored; the block holds the product of the three sets, in (z, y, x) order.
    masks: Vec<[u8; 3]>,
    /// The stored nodes, each with the six outputs (σs, σa of channel 0, 1, 2).
    values: Vec<f32>,
    /// The masks while the layout is being collected.
    marks: Vec<[AtomicU8; 3]>,
}

/// What was stored, per level, for the log.
#[derive(Debug, Clone, Serialize)]
pub struct LevelSummary {
    pub level: usize,
    pub sd_voxels: f64,
    pub stride_voxels: usize,
    pub nodes_zyx: [usize; 3],
    pub blocks_stored: usize,
    pub blocks_total: usize,
    pub nodes_stored: usize,
    pub bytes: usize,
}

impl SampledLevel {
    fn new(shape: [usize; 3], stride: usize) -> Result<Self> {
        let nodes = shape.map(|n| (n - 1) / stride + 4);
        let blocks = nodes.map(|n| n.div_ceil(BLOCK));
        let count = blocks.iter().try_fold(1usize, |a, &b| a.checked_mul(b));
        let count = count.ok_or_else(|| {
            Error::invalid(format!("a volume of shape {shape:?} has too many blocks for a compact pyramid"))
        })?;
        crate::limits::check_bytes("the compact pyramid's block table", count as u128 * 14)?;
        Ok(SampledLevel {
            stride,
            nodes,
            blocks,
            offsets: vec![ABSENT; count],
            masks: vec![[0; 3]; count],
            values: Vec::new(),
            marks: (0..count).map(|_| std::array::from_fn(|_| AtomicU8::new(0))).collect(),
        })
    }

    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Nodes per axis (z, y, x).
    pub fn nodes(&self) -> [usize; 3] {
        self.nodes
    }

    /// The voxel coordinate of node `j` on an axis.
    pub fn node_position(&self, j: usize) -> i64 {
        (j as i64 - 1) * self.stride as i64
    }

    /// Marks the nodes that one query reads: every node whose z, y and x coordinates lie in
    /// `spans[0]`, `spans[1]` and `spans[2]` (node index ranges, clamped to the grid). Safe to
    /// call from several threads.
    pub fn mark(&self, spans: [&[Range<usize>]; 3]) {
        // Per axis, the blocks the spans meet and the bits of their nodes there, in block order.
        let per_axis: [Vec<(usize, u8)>; 3] = std::array::from_fn(|a| {
            let mut bits: Vec<(usize, u8)> = Vec::new();
            for span in spans[a] {
                for node in span.start.min(self.nodes[a])..span.end.min(self.nodes[a]) {
                    let (block, bit) = (node / BLOCK, 1u8 << (node % BLOCK));
                    match bits.iter_mut().find(|(b, _)| *b == block) {
                        Some((_, set)) => *set |= bit,
                        None => bits.push((block, bit)),
                    }
                }
            }
            bits
        });
        for &(bz, z_bits) in &per_axis[0] {
            for &(by, y_bits) in &per_axis[1] {
                for &(bx, x_bits) in &per_axis[2] {
                    let marks = &self.marks[(bz * self.blocks[1] + by) * self.blocks[2] + bx];
                    for (mark, bits) in marks.iter().zip([z_bits, y_bits, x_bits]) {
                        // Most calls find their bits already set: read before writing.
                        if mark.load(Ordering::Relaxed) & bits != bits {
                            mark.fetch_or(bits, Ordering::Relaxed);
                        }
                    }
                }
            }
        }
    }

    /// The six outputs at node (z, y, x), or None where it is not stored (never for a node that
    /// was marked).
    #[inline]
    pub fn node(&self, node: [usize; 3]) -> Option<&[f32]> {
        self.row(node, 1)
    }

    /// The values of the `count` nodes (z, y, x .. x + count), six each, where they lie in one
    /// block and are all stored: a block stores its marked nodes as a sub-grid, x fastest, so they
    /// are consecutive. None otherwise (where they cross a block, [`node`](Self::node) still finds
    /// each one that is stored).
    #[inline]
    pub fn row(&self, node: [usize; 3], count: usize) -> Option<&[f32]> {
        if count == 0 || node[2] % BLOCK + count > BLOCK {
            return None;
        }
        let block = ((node[0] / BLOCK) * self.blocks[1] + node[1] / BLOCK) * self.blocks[2] + node[2] / BLOCK;
        let first = *self.offsets.get(block)?;
        if first == ABSENT {
            return None;
        }
        let masks = self.masks[block];
        let run = ((1u16 << count) - 1) << (node[2] % BLOCK);
        if masks[2] as u16 & run != run {
            return None;
        }
        let mut index = 0usize;
        for (a, mask) in masks.iter().enumerate() {
            let bit = node[a] % BLOCK;
            if mask & (1 << bit) == 0 {
                return None;
            }
            index = index * mask.count_ones() as usize + (mask & ((1u8 << bit) - 1)).count_ones() as usize;
        }
        let at = (first as usize + index) * OUTPUTS;
        self.values.get(at..at + count * OUTPUTS)
    }

    fn stored_blocks(&self) -> usize {
        self.offsets.iter().filter(|&&o| o != ABSENT).count()
    }

    fn bytes(&self) -> usize {
        self.values.len() * 4 + self.offsets.len() * (8 + 3)
    }

    /// Allocates the marked nodes and fills them with level `level` of the pyramid.
    fn fill(
        &mut self,
        level: usize,
        volume: &Volume,
        materials: &Materials,
        basis: &Basis,
        truncate: f64,
    ) -> Result<()> {
        let mut stored = Vec::new();
        let mut total = 0u64;
        for (b, marks) in std::mem::take(&mut self.marks).iter().enumerate() {
            let masks = marks.each_ref().map(|m| m.load(Ordering::Relaxed));
            let count: u64 = masks.iter().map(|m| m.count_ones() as u64).product();
            if count > 0 {
                (self.offsets[b], self.masks[b]) = (total, masks);
                stored.push(b);
                total += count;
            }
        }
        let floats = total as u128 * OUTPUTS as u128;
        crate::limits::check_bytes(&format!("level {level} of the compact pyramid"), floats * 4)?;
        self.values = vec![0.0; floats as usize];
        if stored.is_empty() {
            return Ok(());
        }
        let sd = gaussian_sd(level);
        let positions: [Vec<i64>; 3] =
            std::array::from_fn(|a| (0..self.nodes[a]).map(|j| self.node_position(j)).collect());
        let [oz, oy, ox] =
            std::array::from_fn(|a| AxisOperator::gaussian_at(volume.shape[a], sd, truncate, &positions[a]));
        let ops = [oz?, oy?, ox?];
        let mut scratch = Vec::new();
        let (nodes, blocks, masks) = (self.nodes, self.blocks, &self.masks);
        for (f, weights) in basis.weights.iter().enumerate() {
            let mut grid = basis.field(f, volume, materials);
            let grid_shape = apply_separable(&mut grid, &mut scratch, volume.shape, [&ops[0], &ops[1], &ops[2]]);
            debug_assert_eq!(grid_shape, nodes);
            // Each stored block's values, as disjoint slices for the workers.
            let mut parts = Vec::with_capacity(stored.len());
            let mut rest = self.values.as_mut_slice();
            for &b in &stored {
                let count: usize = masks[b].iter().map(|m| m.count_ones() as usize).product();
                let (part, tail) = rest.split_at_mut(count * OUTPUTS);
                parts.push((b, part));
                rest = tail;
            }
            parts.into_par_iter().for_each(|(b, out)| {
                let origin =
                    [b / (blocks[1] * blocks[2]) * BLOCK, b / blocks[2] % blocks[1] * BLOCK, b % blocks[2] * BLOCK];
                let coordinates =
                    |a: usize| (0..BLOCK).filter(move |&i| masks[b][a] & (1 << i) != 0).map(move |i| origin[a] + i);
                let mut at = 0;
                for z in coordinates(0) {
                    for y in coordinates(1) {
                        let row = (z * nodes[1] + y) * nodes[2];
                        for x in coordinates(2) {
                            let value = grid[row + x];
                            for (o, w) in out[at..at + OUTPUTS].iter_mut().zip(weights) {
                                *o = (*o as f64 + w * value) as f32;
                            }
                            at += OUTPUTS;
                        }
                    }
                }
            });
        }
        Ok(())
    }

    fn summary(&self, level: usize) -> LevelSummary {
        LevelSummary {
            level,
            sd_voxels: gaussian_sd(level),
            stride_voxels: self.stride,
            nodes_zyx: self.nodes,
            blocks_stored: self.stored_blocks(),
            blocks_total: self.offsets.len(),
            nodes_stored: self.values.len() / OUTPUTS,
            bytes: self.bytes(),
        }
    }
}

/// Levels 1 … 8 of the pyramid on their node grids. Built in three steps: [`Self::layout`], the
/// caller marks the nodes it will read ([`SampledLevel::mark`]), then [`Self::build`].
pub struct CompactPyramid {
    shape: [usize; 3],
    quality: u32,
    /// Levels 1 … 8 (index level − 1).
    levels: Vec<SampledLevel>,
}

impl CompactPyramid {
    /// The empty grids of a volume of `shape` (nothing marked, nothing stored).
    pub fn layout(shape: [usize; 3], quality: u32) -> Result<Self> {
        if shape.contains(&0) {
            return Err(Error::invalid("cannot build a pyramid of an empty volume"));
        }
        let levels = (1..LEVELS).map(|l| SampledLevel::new(shape, level_stride(l, quality))).collect::<Result<_>>()?;
        Ok(CompactPyramid { shape, quality, levels })
    }

    /// Level `level` ≥ 1.
    pub fn level(&self, level: usize) -> &SampledLevel {
        &self.levels[level - 1]
    }

    pub fn shape(&self) -> [usize; 3] {
        self.shape
    }

    pub fn quality(&self) -> u32 {
        self.quality
    }

    /// Computes the marked blocks of every level from `volume` (of the layout's shape) with the
    /// Gaussian pyramid's settings (`settings.kernel` must be Gaussian; the border reset is the
    /// reader's).
    pub fn build(mut self, volume: &Volume, materials: &Materials, settings: &PyramidSettings) -> Result<Self> {
        if volume.shape != self.shape {
            return Err(Error::invalid(format!(
                "a compact pyramid laid out for shape {:?} cannot be built from a volume of shape {:?}",
                self.shape, volume.shape
            )));
        }
        let basis = Basis::for_volume(volume, materials, false);
        for (i, level) in self.levels.iter_mut().enumerate() {
            level.fill(i + 1, volume, materials, &basis, settings.truncate)?;
        }
        Ok(self)
    }

    /// Bytes held by the stored blocks and the block tables.
    pub fn bytes(&self) -> usize {
        self.levels.iter().map(SampledLevel::bytes).sum()
    }

    pub fn summary(&self) -> Vec<LevelSummary> {
        self.levels.iter().enumerate().map(|(i, l)| l.summary(i + 1)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strides_follow_the_sd_and_the_quality() {
        let strides: Vec<usize> = (1..LEVELS).map(|l| level_stride(l, 2)).collect();
        assert_eq!(strides, [1, 1, 1, 2, 2, 4, 8, 16]);
        let strides: Vec<usize> = (1..LEVELS).map(|l| level_stride(l, 0)).collect();
        assert_eq!(strides, [1, 2, 4, 8, 8, 16, 32, 64]);
        assert!((1..LEVELS).all(|l| level_stride(l, 7) == 1));
    }

    #[test]
    fn a_row_is_its_nodes_one_by_one() {
        let shape = [40, 20, 30];
        let labels = (0..shape.iter().product::<usize>()).map(|i| [0u8, 1, 3, 5][(i * 7 + i / 13) % 4]).collect();
        let volume = Volume::new(shape, labels, [1.0; 3]);
        let pyramid = CompactPyramid::layout(shape, 2).unwrap();
        for level in 1..LEVELS {
            let spans = [vec![1..4, 9..12], vec![0..3, 5..6], vec![2..7, 7..9, 14..15]];
            pyramid.level(level).mark([&spans[0], &spans[1], &spans[2]]);
        }
        let pyramid = pyramid
            .build(&volume, &Materials::thesis_table(), &PyramidSettings::new(crate::filters::pyramid::Kernel::Gauss))
            .unwrap();
        let (mut rows, mut whole) = (0, 0);
        for level in 1..LEVELS {
            let grid = pyramid.level(level);
            let n = grid.nodes();
            for z in 0..n[0] {
                for y in 0..n[1] {
                    for x in 0..n[2] {
                        for count in 1..=BLOCK {
                            let nodes: Option<Vec<Vec<f32>>> =
                                (x..x + count).map(|x| grid.node([z, y, x]).map(<[f32]>::to_vec)).collect();
                            let in_one_block = x % BLOCK + count <= BLOCK;
                            match grid.row([z, y, x], count) {
                                Some(row) => {
                                    assert_eq!(
                                        Some(row.to_vec()),
                                        nodes.as_ref().map(|v| v.concat()),
                                        "{level} {z} {y} {x} {count}"
                                    );
                                    rows += 1;
                                }
                                None => assert!(nodes.is_none() || !in_one_block, "{level} {z} {y} {x} {count}"),
                            }
                            whole += (nodes.is_some() && in_one_block) as usize;
                        }
                    }
                }
            }
        }
        assert!(rows > 100 && rows == whole, "{rows} rows of {whole}");
    }

    #[test]
    fn nodes_cover_the_axis_with_room_for_cubic_interpolation() {
        let level = SampledLevel::new([10, 1, 17], 4).unwrap();
        // (n − 1)/4 + 4 nodes from −4: 10 voxels → −4 … 16, 1 → −4 … 8, 17 → −4 … 24.
        assert_eq!(level.nodes(), [6, 4, 8]);
        assert_eq!(level.node_position(0), -4);
        assert_eq!(level.node_position(5), 16);
    }
}
