//! Config A: exact box means from the label-count summed-area table.

use super::{PATCH, StencilSource, VALUES_PER_VOXEL, kernel, level_start, value_index};
use crate::Result;
use crate::filters::box_sum::LabelBoxSums;
use crate::filters::pyramid::LEVELS;
use crate::materials::{CHANNELS, Materials};
use crate::volume::Volume;

/// Corners per axis of a level: P + 1; neighbouring cells share them.
const CORNERS: [usize; 3] = [PATCH[0] + 1, PATCH[1] + 1, PATCH[2] + 1];
const CORNER_COUNT: usize = CORNERS[0] * CORNERS[1] * CORNERS[2];

/// Box stencils of one volume: one count table per label that occurs and has a non-zero
/// coefficient (air and clear materials contribute nothing), and those labels' (σs, σa) per
/// channel. A cell's value is Σ_label count · σ_label / k³ in f64.
pub struct BoxStencils {
    shape: [usize; 3],
    sums: LabelBoxSums,
    /// `coefficients[label index][channel] = (σs, σa)`.
    coefficients: Vec<[(f64, f64); CHANNELS]>,
}

impl BoxStencils {
    /// `materials` must cover the volume's labels (see `Volume::load_checked`).
    pub fn new(volume: &Volume, materials: &Materials) -> Result<Self> {
        let present = volume.labels_present();
        let mut labels = Vec::new();
        let mut coefficients = Vec::new();
        for label in 0..=255u8 {
            if !present[label as usize] {
                continue;
            }
            let c: [(f64, f64); CHANNELS] = std::array::from_fn(|ch| materials.coefficients(label, ch));
            if c.iter().any(|&(s, a)| s != 0.0 || a != 0.0) {
                labels.push(label);
                coefficients.push(c);
            }
        }
        Ok(BoxStencils { shape: volume.shape, sums: LabelBoxSums::new(volume, &labels)?, coefficients })
    }
}

impl StencilSource for BoxStencils {
    fn fill(&self, centre: [usize; 3], out: &mut [f32]) {
        self.fill_group(&[centre], out);
    }

    /// Visits each corner of a level for every centre of the group in turn: neighbouring centres
    /// read the same cache lines of the tables, so the group reads them once from memory.
    fn fill_group(&self, centres: &[[usize; 3]], out: &mut [f32]) {
        let labels = self.coefficients.len();
        let per_centre = CORNER_COUNT * labels;
        // prefix[centre][corner][label]: count of the label in [0, corner) per axis, clipped to the volume.
        let mut prefix = vec![0u32; centres.len() * per_centre];
        let mut scratch = vec![0u32; per_centre];
        for level in 0..LEVELS {
            let k = kernel(level);
            // Corners clipped to the volume; a corner equal to its predecessor on an axis (both
            // clipped to the same face) repeats that predecessor's counts.
            let clipped: Vec<[[i64; 10]; 3]> = centres
                .iter()
                .map(|centre| {
                    std::array::from_fn(|a| {
                        let start = level_start(centre[a] as i64, PATCH[a], level);
                        std::array::from_fn(|i| (start + i as i64 * k).clamp(0, self.shape[a] as i64))
                    })
                })
                .collect();
            for cz in 0..CORNERS[0] {
                for cy in 0..CORNERS[1] {
                    for cx in 0..CORNERS[2] {
                        let at = ((cz * CORNERS[1] + cy) * CORNERS[2] + cx) * labels;
                        for (clipped, prefix) in clipped.iter().zip(prefix.chunks_exact_mut(per_centre)) {
                            let same = if cx > 0 && clipped[2][cx] == clipped[2][cx - 1] {
                                Some(at - labels)
                            } else if cy > 0 && clipped[1][cy] == clipped[1][cy - 1] {
                                Some(at - CORNERS[2] * labels)
                            } else if cz > 0 && clipped[0][cz] == clipped[0][cz - 1] {
                                Some(at - CORNERS[1] * CORNERS[2] * labels)
                            } else {
                                None
                            };
                            if let Some(from) = same {
                                prefix.copy_within(from..from + labels, at);
                            } else {
                                let corner = [clipped[0][cz], clipped[1][cy], clipped[2][cx]];
                                self.sums.prefix_all(corner, &mut prefix[at..at + labels]);
                            }
                        }
                    }
                }
            }
            let inverse_volume = 1.0 / (k * k * k) as f64;
            for (prefix, out) in prefix.chunks_exact_mut(per_centre).zip(out.chunks_exact_mut(VALUES_PER_VOXEL)) {
                let counts = cell_counts(prefix, &mut scratch, labels);
                for (cell, n) in counts.chunks_exact(labels).enumerate() {
                    let (z, y, x) = (cell / (PATCH[1] * PATCH[2]), cell / PATCH[2] % PATCH[1], cell % PATCH[2]);
                    let any = n.iter().any(|&n| n != 0);
                    for channel in 0..CHANNELS {
                        let (mut s, mut a) = (0.0f64, 0.0f64);
                        if any {
                            for (&n, c) in n.iter().zip(&self.coefficients) {
                                s += n as f64 * c[channel].0;
                                a += n as f64 * c[channel].1;
                            }
                        }
                        let o = value_index(channel, level, [z, y, x], 0);
                        out[o] = (s * inverse_volume) as f32;
                        out[o + 1] = (a * inverse_volume) as f32;
                    }
                }
            }
        }
        debug_assert_eq!(centres.len() * VALUES_PER_VOXEL, out.len());
    }

    fn table_bytes(&self) -> Option<usize> {
        Some(self.sums.bytes())
    }
}

/// The cells' label counts, (z, y, x, label) in the stencil's cell order, from the prefix counts
/// at the corners: differences along x, then y, then z (inclusion–exclusion done one axis at a
/// time, 582 subtractions per label instead of 8 reads per cell and label), in wrapping
/// arithmetic, where the exact count fits. Overwrites both buffers; the result borrows one.
fn cell_counts<'a>(prefix: &'a mut [u32], scratch: &'a mut [u32], labels: usize) -> &'a [u32] {
    let difference = |to: &mut [u32], from: &[u32], step: usize| {
        for (d, (&high, &low)) in to.iter_mut().zip(from[step..].iter().zip(from)) {
            *d = high.wrapping_sub(low);
        }
    };
    // Along x, row by row: (CZ, CY, CX, L) → (CZ, CY, CX − 1, L) in scratch.
    let (row_in, row_out) = (CORNERS[2] * labels, PATCH[2] * labels);
    for (to, from) in scratch.chunks_exact_mut(row_out).zip(prefix.chunks_exact(row_in)).take(CORNERS[0] * CORNERS[1]) {
        difference(to, from, labels);
    }
    // Along y, plane by plane: → (CZ, CY − 1, CX − 1, L) in prefix.
    let (plane_in, plane_out) = (CORNERS[1] * row_out, PATCH[1] * row_out);
    for (to, from) in prefix.chunks_exact_mut(plane_out).zip(scratch.chunks_exact(plane_in)).take(CORNERS[0]) {
        difference(to, &from[..plane_in], row_out);
    }
    // Along z, all at once: → (CZ − 1, CY − 1, CX − 1, L) in scratch.
    let cells = PATCH[0] * plane_out;
    difference(&mut scratch[..cells], &prefix[..cells + plane_out], plane_out);
    &scratch[..cells]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::materials::{AIR, BLACK, CYAN, WHITE};
    use crate::rng::Pcg32;

    #[test]
    fn one_voxel_of_white_in_air_shows_up_in_every_level() {
        let mut volume = Volume::filled([5, 5, 5], crate::materials::AIR, [1.0; 3]);
        let i = volume.index(2, 2, 2);
        volume.labels[i] = crate::materials::WHITE;
        let materials = Materials::thesis_table();
        let source = BoxStencils::new(&volume, &materials).unwrap();
        let mut out = vec![0f32; VALUES_PER_VOXEL];
        source.fill([2, 2, 2], &mut out);
        let (s, a) = materials.coefficients(crate::materials::WHITE, 1);
        // Level 0: the centre voxel is cell (4, 1, 3).
        assert_eq!(out[value_index(1, 0, [4, 1, 3], 0)], s as f32);
        assert_eq!(out[value_index(1, 0, [4, 1, 3], 1)], a as f32);
        // Level 3 (k = 8): voxel c lies in cell (4, 1, 3) too, at 1/512 weight.
        assert_eq!(out[value_index(1, 3, [4, 1, 3], 0)], (s / 512.0) as f32);
        let total: f64 = out.iter().map(|&v| v as f64).sum();
        let per_level: f64 = (0..CHANNELS)
            .map(|c| {
                let (s, a) = materials.coefficients(crate::materials::WHITE, c);
                s + a
            })
            .sum();
        let want: f64 = (0..LEVELS).map(|l| per_level / (kernel(l).pow(3) as f64)).sum();
        assert!((total - want).abs() < 1e-4 * want, "{total} vs {want}");
    }

    /// Each cell's label counts by visiting its k³ voxels, mixed by the same formula.
    fn direct(volume: &Volume, source: &BoxStencils, labels: &[u8], centre: [usize; 3]) -> Vec<f32> {
        let mut out = vec![0f32; VALUES_PER_VOXEL];
        for level in 0..LEVELS {
            let k = kernel(level);
            let start: [i64; 3] = std::array::from_fn(|a| level_start(centre[a] as i64, PATCH[a], level));
            for z in 0..PATCH[0] {
                for y in 0..PATCH[1] {
                    for x in 0..PATCH[2] {
                        let lo = [start[0] + z as i64 * k, start[1] + y as i64 * k, start[2] + x as i64 * k];
                        let mut counts = vec![0u32; labels.len()];
                        for vz in lo[0]..lo[0] + k {
                            for vy in lo[1]..lo[1] + k {
                                for vx in lo[2]..lo[2] + k {
                                    let inside =
                                        [vz, vy, vx].iter().zip(volume.shape).all(|(&v, n)| (0..n as i64).contains(&v));
                                    if !inside {
                                        continue;
                                    }
                                    let label = volume.labels[volume.index(vz as usize, vy as usize, vx as usize)];
                                    if let Some(i) = labels.iter().position(|&l| l == label) {
                                        counts[i] += 1;
                                    }
                                }
                            }
                        }
                        for channel in 0..CHANNELS {
                            let (mut s, mut a) = (0.0f64, 0.0f64);
                            for (&n, c) in counts.iter().zip(&source.coefficients) {
                                s += n as f64 * c[channel].0;
                                a += n as f64 * c[channel].1;
                            }
                            let o = value_index(channel, level, [z, y, x], 0);
                            out[o] = (s / (k * k * k) as f64) as f32;
                            out[o + 1] = (a / (k * k * k) as f64) as f32;
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn grouped_fills_equal_cell_by_cell_counts() {
        // Random labels (air among them) over more than one 16-voxel tile per axis; centres at
        // the faces and corners as well as inside.
        let shape = [21, 18, 35];
        let mut rng = Pcg32::new(11, 3);
        let palette = [AIR, CYAN, BLACK, WHITE, WHITE];
        let labels: Vec<u8> =
            (0..shape.iter().product::<usize>()).map(|_| palette[(rng.next_u32() % 5) as usize]).collect();
        let volume = Volume::new(shape, labels, [1.0; 3]);
        let materials = Materials::thesis_table();
        let source = BoxStencils::new(&volume, &materials).unwrap();
        let present = [CYAN, BLACK, WHITE];
        let mut centres: Vec<[usize; 3]> = vec![[0, 0, 0], [20, 17, 34], [0, 17, 5], [10, 0, 34]];
        while centres.len() < 11 {
            centres.push(std::array::from_fn(|a| (rng.next_u32() as usize) % shape[a]));
        }
        let mut grouped = vec![0f32; centres.len() * VALUES_PER_VOXEL];
        source.fill_group(&centres, &mut grouped);
        for (c, &centre) in centres.iter().enumerate() {
            let want = direct(&volume, &source, &present, centre);
            let got = &grouped[c * VALUES_PER_VOXEL..(c + 1) * VALUES_PER_VOXEL];
            let mut single = vec![0f32; VALUES_PER_VOXEL];
            source.fill(centre, &mut single);
            assert_eq!(got, &single[..], "centre {centre:?}: group and single fill differ");
            for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
                // The same counts and the same sum; only k³'s reciprocal against a division may
                // move the last bit.
                assert!((g - w).abs() <= 1e-6 * w.abs(), "centre {centre:?} value {i}: {g} against {w}");
            }
        }
    }
}
