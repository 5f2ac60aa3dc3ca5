//! Box stencils of a continuous coefficient field, and their adjoint.
//!
//! Config A's stencils ([`BoxStencils`](crate::stencil::BoxStencils)) take exact label counts,
//! which only a discrete volume has. During optimisation each voxel holds an expected (σs, σa)
//! per channel (a mixture of materials), so the same cells are taken from a summed-area table of
//! that field, in f64: a cell's value is the box sum over its k³ voxels (clipped to the volume,
//! zero outside) divided by the full k³, as in Config A.
//!
//! A cell is linear in the field: with P the exclusive prefix sum at the (n + 1)³ corners,
//! cell = Σ over its 8 corners c of ±P[c] / k³ and P[c] = Σ_{v < c} field(v) per axis. The
//! adjoint (the gradient of a loss with respect to every voxel's field from its gradient with
//! respect to every cell) therefore scatters ±g/k³ onto the same clipped corners, into a
//! difference array D, and sums it from the far end: ∂L/∂field(v) = Σ_{c > v} D[c], with c > v on
//! every axis (tests check ⟨B x, y⟩ = ⟨x, Bᵀ y⟩ and equality with Config A's stencils).

use crate::filters::pyramid::LEVELS;
use crate::materials::{CHANNELS, Materials};
use crate::stencil::{PATCH, StencilSource, VALUES_PER_CELL, VALUES_PER_VOXEL, kernel, level_start, value_index};
use rayon::prelude::*;

/// Values per voxel of the field: (σs, σa) per channel, channel-major.
pub const FIELD_VALUES: usize = CHANNELS * VALUES_PER_CELL;

/// The field (σs, σa per channel) of one label; air and labels without a material give 0.
pub fn field_of(materials: &Materials, label: u8) -> [f64; FIELD_VALUES] {
    std::array::from_fn(|i| {
        let (s, a) = materials.coefficients_or_clear(label, i / VALUES_PER_CELL);
        if i % VALUES_PER_CELL == 0 { s } else { a }
    })
}

/// Corners per axis of a level (P + 1) and in all.
const CORNERS: [usize; 3] = [PATCH[0] + 1, PATCH[1] + 1, PATCH[2] + 1];
const CORNER_COUNT: usize = CORNERS[0] * CORNERS[1] * CORNERS[2];

/// Index of corner (z, y, x) of a level inside its [`CORNER_COUNT`] corners.
fn local_corner(z: usize, y: usize, x: usize) -> usize {
    (z * CORNERS[1] + y) * CORNERS[2] + x
}

/// The clipped corner coordinates per axis of `level` around `centre`, in the table's corners
/// (0 ..= n per axis).
fn clipped_corners(shape: [usize; 3], centre: [usize; 3], level: usize) -> [[usize; 10]; 3] {
    let k = kernel(level);
    std::array::from_fn(|a| {
        let start = level_start(centre[a] as i64, PATCH[a], level);
        std::array::from_fn(|i| (start + i as i64 * k).clamp(0, shape[a] as i64) as usize)
    })
}

/// The inclusion–exclusion signs of a cell's corners (dz, dy, dx) ∈ {0, 1}³: (−1)^(3 − dz − dy − dx).
const CORNER_SIGNS: [([usize; 3], f64); 8] = [
    ([1, 1, 1], 1.0),
    ([0, 1, 1], -1.0),
    ([1, 0, 1], -1.0),
    ([1, 1, 0], -1.0),
    ([0, 0, 1], 1.0),
    ([0, 1, 0], 1.0),
    ([1, 0, 0], 1.0),
    ([0, 0, 0], -1.0),
];

/// Flat index of corner `c` (0 ..= n per axis) in a table over `shape`.
fn corner_index(shape: [usize; 3], c: [usize; 3]) -> usize {
    (c[0] * (shape[1] + 1) + c[1]) * (shape[2] + 1) + c[2]
}

/// Box stencils of a field of [`FIELD_VALUES`] per voxel (z-y-x raster order), from its
/// summed-area table.
pub struct FieldStencils {
    shape: [usize; 3],
    /// Exclusive prefix sums at the (n + 1)³ corners, [`FIELD_VALUES`] per corner.
    table: Vec<[f64; FIELD_VALUES]>,
}

impl FieldStencils {
    /// The table of `field` (one entry per voxel of `shape`).
    pub fn new(shape: [usize; 3], field: &[[f64; FIELD_VALUES]]) -> Self {
        let [nz, ny, nx] = shape;
        assert_eq!(field.len(), nz * ny * nx, "field stencils: the field does not fill the shape");
        let mut table = vec![[0.0; FIELD_VALUES]; (nz + 1) * (ny + 1) * (nx + 1)];
        // Plane by plane: the 2D prefix of each z plane, then the running sum over z.
        let plane = (ny + 1) * (nx + 1);
        for z in 0..nz {
            let (before, rest) = table.split_at_mut((z + 1) * plane);
            let previous = &before[z * plane..];
            let current = &mut rest[..plane];
            for y in 0..ny {
                let mut row = [0.0; FIELD_VALUES];
                for x in 0..nx {
                    let f = &field[(z * ny + y) * nx + x];
                    for v in 0..FIELD_VALUES {
                        row[v] += f[v];
                    }
                    let at = (y + 1) * (nx + 1) + x + 1;
                    let above = current[y * (nx + 1) + x + 1];
                    for v in 0..FIELD_VALUES {
                        current[at][v] = above[v] + row[v];
                    }
                }
            }
            for (c, p) in current.iter_mut().zip(previous) {
                for v in 0..FIELD_VALUES {
                    c[v] += p[v];
                }
            }
        }
        FieldStencils { shape, table }
    }
}

impl StencilSource for FieldStencils {
    fn fill(&self, centre: [usize; 3], out: &mut [f32]) {
        debug_assert_eq!(out.len(), VALUES_PER_VOXEL);
        let mut corners = [[0.0; FIELD_VALUES]; CORNER_COUNT];
        for level in 0..LEVELS {
            let clipped = clipped_corners(self.shape, centre, level);
            for z in 0..CORNERS[0] {
                for y in 0..CORNERS[1] {
                    for x in 0..CORNERS[2] {
                        corners[local_corner(z, y, x)] =
                            self.table[corner_index(self.shape, [clipped[0][z], clipped[1][y], clipped[2][x]])];
                    }
                }
            }
            let inverse_volume = 1.0 / kernel(level).pow(3) as f64;
            for z in 0..PATCH[0] {
                for y in 0..PATCH[1] {
                    for x in 0..PATCH[2] {
                        let mut sum = [0.0; FIELD_VALUES];
                        for &([dz, dy, dx], sign) in &CORNER_SIGNS {
                            let c = &corners[local_corner(z + dz, y + dy, x + dx)];
                            for v in 0..FIELD_VALUES {
                                sum[v] += sign * c[v];
                            }
                        }
                        for channel in 0..CHANNELS {
                            for v in 0..VALUES_PER_CELL {
                                let value = sum[channel * VALUES_PER_CELL + v] * inverse_volume;
                                out[value_index(channel, level, [z, y, x], v)] = value as f32;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Voxels whose corner gradients are gathered in parallel before being added to the difference
/// array in order (9 levels × 280 corners × 6 f64 = 121 kB each).
const ADJOINT_BLOCK: usize = 256;

/// The adjoint of [`FieldStencils`]: collects the gradients of many voxels' stencils and returns
/// the gradient with respect to every voxel's field.
pub struct FieldAdjoint {
    shape: [usize; 3],
    /// The difference array at the (n + 1)³ corners.
    difference: Vec<[f64; FIELD_VALUES]>,
}

impl FieldAdjoint {
    pub fn new(shape: [usize; 3]) -> Self {
        let [nz, ny, nx] = shape;
        FieldAdjoint { shape, difference: vec![[0.0; FIELD_VALUES]; (nz + 1) * (ny + 1) * (nx + 1)] }
    }

    /// Adds the stencils' gradients `gradients` (one [`VALUES_PER_VOXEL`] block per centre, in
    /// the file's order) of the stencils centred on `centres`. The result does not depend on the
    /// thread count: blocks are added in order.
    pub fn add(&mut self, centres: &[[usize; 3]], gradients: &[f32]) {
        assert_eq!(gradients.len(), centres.len() * VALUES_PER_VOXEL, "field adjoint: gradients and centres differ");
        let shape = self.shape;
        for (centres, gradients) in
            centres.chunks(ADJOINT_BLOCK).zip(gradients.chunks(ADJOINT_BLOCK * VALUES_PER_VOXEL))
        {
            let parts: Vec<Vec<(usize, [f64; FIELD_VALUES])>> = centres
                .par_iter()
                .zip(gradients.par_chunks(VALUES_PER_VOXEL))
                .map(|(&centre, g)| corner_gradients(shape, centre, g))
                .collect();
            for part in parts {
                for (at, g) in part {
                    let d = &mut self.difference[at];
                    for v in 0..FIELD_VALUES {
                        d[v] += g[v];
                    }
                }
            }
        }
    }

    /// The gradient with respect to every voxel's field (z-y-x raster order).
    pub fn finish(mut self) -> Vec<[f64; FIELD_VALUES]> {
        let [nz, ny, nx] = self.shape;
        let (py, px) = (ny + 1, nx + 1);
        let d = &mut self.difference;
        // Sums from the far end along x, then y, then z: S[c] = Σ_{c' ≥ c} D[c'].
        for row in d.chunks_mut(px) {
            for x in (0..nx).rev() {
                let next = row[x + 1];
                for v in 0..FIELD_VALUES {
                    row[x][v] += next[v];
                }
            }
        }
        for plane in d.chunks_mut(py * px) {
            for y in (0..ny).rev() {
                for x in 0..px {
                    let next = plane[(y + 1) * px + x];
                    for v in 0..FIELD_VALUES {
                        plane[y * px + x][v] += next[v];
                    }
                }
            }
        }
        for z in (0..nz).rev() {
            let (lower, upper) = d.split_at_mut((z + 1) * py * px);
            for (c, n) in lower[z * py * px..].iter_mut().zip(&upper[..py * px]) {
                for v in 0..FIELD_VALUES {
                    c[v] += n[v];
                }
            }
        }
        // ∂L/∂field(v) = S[v + 1].
        let mut gradient = Vec::with_capacity(nz * ny * nx);
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    gradient.push(d[corner_index(self.shape, [z + 1, y + 1, x + 1])]);
                }
            }
        }
        gradient
    }
}

/// One voxel's stencil gradient `g` as (corner index, ±g/k³ summed over the cells sharing it).
fn corner_gradients(shape: [usize; 3], centre: [usize; 3], g: &[f32]) -> Vec<(usize, [f64; FIELD_VALUES])> {
    let mut out = Vec::with_capacity(LEVELS * CORNER_COUNT);
    let mut local = [[0.0; FIELD_VALUES]; CORNER_COUNT];
    for level in 0..LEVELS {
        local.iter_mut().for_each(|c| *c = [0.0; FIELD_VALUES]);
        let inverse_volume = 1.0 / kernel(level).pow(3) as f64;
        for z in 0..PATCH[0] {
            for y in 0..PATCH[1] {
                for x in 0..PATCH[2] {
                    let mut cell = [0.0; FIELD_VALUES];
                    for channel in 0..CHANNELS {
                        for v in 0..VALUES_PER_CELL {
                            cell[channel * VALUES_PER_CELL + v] =
                                g[value_index(channel, level, [z, y, x], v)] as f64 * inverse_volume;
                        }
                    }
                    if cell.iter().all(|&v| v == 0.0) {
                        continue;
                    }
                    for &([dz, dy, dx], sign) in &CORNER_SIGNS {
                        let c = &mut local[local_corner(z + dz, y + dy, x + dx)];
                        for v in 0..FIELD_VALUES {
                            c[v] += sign * cell[v];
                        }
                    }
                }
            }
        }
        let clipped = clipped_corners(shape, centre, level);
        for z in 0..CORNERS[0] {
            for y in 0..CORNERS[1] {
                for x in 0..CORNERS[2] {
                    let c = local[local_corner(z, y, x)];
                    if c.iter().any(|&v| v != 0.0) {
                        out.push((corner_index(shape, [clipped[0][z], clipped[1][y], clipped[2][x]]), c));
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;
    use crate::stencil::BoxStencils;
    use crate::volume::Volume;

    fn random_volume(shape: [usize; 3], seed: u64) -> Volume {
        let mut rng = Pcg32::new(seed, 3);
        let labels = (0..shape.iter().product::<usize>()).map(|_| (rng.next_u32() % 6) as u8).collect();
        Volume::new(shape, labels, [0.04, 0.08, 0.03])
    }

    #[test]
    fn a_discrete_volume_gives_config_a_stencils() {
        let volume = random_volume([13, 9, 21], 1);
        let materials = Materials::thesis_table();
        let exact = BoxStencils::new(&volume, &materials).unwrap();
        let values: Vec<[f64; FIELD_VALUES]> = volume.labels.iter().map(|&l| field_of(&materials, l)).collect();
        let field = FieldStencils::new(volume.shape, &values);
        let (mut a, mut b) = (vec![0f32; VALUES_PER_VOXEL], vec![0f32; VALUES_PER_VOXEL]);
        for centre in [[0, 0, 0], [6, 4, 10], [12, 8, 20], [3, 0, 17]] {
            exact.fill(centre, &mut a);
            field.fill(centre, &mut b);
            for (i, (&x, &y)) in a.iter().zip(&b).enumerate() {
                // Both round one f64 value to f32; the table's sums differ from the counts' by
                // f64 rounding, far below an f32 step.
                assert!((x - y).abs() <= 1e-6 * x.abs().max(1e-3), "centre {centre:?} value {i}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn the_adjoint_is_the_transpose() {
        // ⟨B x, y⟩ = ⟨x, Bᵀ y⟩ for a random field x and random stencil gradients y.
        let shape = [11, 7, 15];
        let mut rng = Pcg32::new(2, 5);
        let n = shape.iter().product::<usize>();
        let x: Vec<[f64; FIELD_VALUES]> = (0..n).map(|_| std::array::from_fn(|_| rng.range(0.0, 3.0))).collect();
        let centres = [[0, 0, 0], [5, 3, 7], [10, 6, 14], [10, 0, 3], [5, 3, 7]];
        let y: Vec<f32> = (0..centres.len() * VALUES_PER_VOXEL).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        let stencils = FieldStencils::new(shape, &x);
        let mut bx = vec![0f32; VALUES_PER_VOXEL];
        let mut left = 0.0;
        for (i, &c) in centres.iter().enumerate() {
            // The forward without the f32 rounding: the same sums in f64.
            stencils.fill(c, &mut bx);
            left += bx
                .iter()
                .zip(&y[i * VALUES_PER_VOXEL..][..VALUES_PER_VOXEL])
                .map(|(&b, &y)| b as f64 * y as f64)
                .sum::<f64>();
        }
        let mut adjoint = FieldAdjoint::new(shape);
        adjoint.add(&centres, &y);
        let bty = adjoint.finish();
        let right: f64 = x.iter().zip(&bty).map(|(a, b)| a.iter().zip(b).map(|(a, b)| a * b).sum::<f64>()).sum();
        assert!((left - right).abs() <= 1e-6 * left.abs().max(1.0), "⟨Bx, y⟩ {left} vs ⟨x, Bᵀy⟩ {right}");
        // A voxel no stencil reaches at any level would get 0; every voxel here is reached at the
        // coarse levels, so every gradient is non-zero.
        assert!(bty.iter().all(|g| g.iter().any(|&v| v != 0.0)));
    }

    #[test]
    fn one_cell_gradient_reaches_exactly_its_voxels() {
        // A gradient of 1 on cell (4, 1, 3) of level 1 (k = 2) of channel 0's σs: each voxel of
        // that 2³ box gets 1/8, every other voxel 0.
        let shape = [8, 6, 9];
        let centre = [4, 3, 4];
        let mut g = vec![0f32; VALUES_PER_VOXEL];
        g[value_index(0, 1, [4, 1, 3], 0)] = 1.0;
        let mut adjoint = FieldAdjoint::new(shape);
        adjoint.add(&[centre], &g);
        let grad = adjoint.finish();
        let start: [i64; 3] = std::array::from_fn(|a| level_start(centre[a] as i64, PATCH[a], 1));
        let lo = [start[0] + 8, start[1] + 2, start[2] + 6];
        for z in 0..shape[0] {
            for y in 0..shape[1] {
                for x in 0..shape[2] {
                    let p = [z as i64, y as i64, x as i64];
                    let inside = (0..3).all(|a| p[a] >= lo[a] && p[a] < lo[a] + 2);
                    let v = grad[(z * shape[1] + y) * shape[2] + x];
                    assert_eq!(v[0], if inside { 0.125 } else { 0.0 }, "voxel {p:?}");
                    assert!(v[1..].iter().all(|&w| w == 0.0));
                }
            }
        }
    }
}
