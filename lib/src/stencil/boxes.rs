//! Config A: exact box means from the label-count summed-area table.

use super::{CELLS, PATCH, StencilSource, VALUES_PER_CELL, kernel, level_start, value_index};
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
        let labels = self.coefficients.len();
        // prefix[corner][label]: count of the label in [0, corner) per axis, clipped to the volume.
        let mut prefix = vec![0u32; CORNER_COUNT * labels];
        let mut counts = vec![0u32; labels];
        for level in 0..LEVELS {
            let k = kernel(level);
            let start: [i64; 3] = std::array::from_fn(|a| level_start(centre[a] as i64, PATCH[a], level));
            // Corners clipped to the volume; a corner equal to its predecessor on an axis (both
            // clipped to the same face) repeats that predecessor's counts.
            let clipped: [[i64; 10]; 3] = std::array::from_fn(|a| {
                std::array::from_fn(|i| (start[a] + i as i64 * k).clamp(0, self.shape[a] as i64))
            });
            for cz in 0..CORNERS[0] {
                for cy in 0..CORNERS[1] {
                    for cx in 0..CORNERS[2] {
                        let at = ((cz * CORNERS[1] + cy) * CORNERS[2] + cx) * labels;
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
            let inverse_volume = 1.0 / (k * k * k) as f64;
            let corner = |z: usize, y: usize, x: usize| ((z * CORNERS[1] + y) * CORNERS[2] + x) * labels;
            for z in 0..PATCH[0] {
                for y in 0..PATCH[1] {
                    for x in 0..PATCH[2] {
                        let (c111, c011, c101, c110) = (
                            corner(z + 1, y + 1, x + 1),
                            corner(z, y + 1, x + 1),
                            corner(z + 1, y, x + 1),
                            corner(z + 1, y + 1, x),
                        );
                        let (c001, c010, c100, c000) =
                            (corner(z, y, x + 1), corner(z, y + 1, x), corner(z + 1, y, x), corner(z, y, x));
                        let mut any = false;
                        for (i, n) in counts.iter_mut().enumerate() {
                            // Inclusion–exclusion in wrapping arithmetic: the exact count fits.
                            *n = prefix[c111 + i]
                                .wrapping_sub(prefix[c011 + i])
                                .wrapping_sub(prefix[c101 + i])
                                .wrapping_sub(prefix[c110 + i])
                                .wrapping_add(prefix[c001 + i])
                                .wrapping_add(prefix[c010 + i])
                                .wrapping_add(prefix[c100 + i])
                                .wrapping_sub(prefix[c000 + i]);
                            any |= *n != 0;
                        }
                        for channel in 0..CHANNELS {
                            let (mut s, mut a) = (0.0f64, 0.0f64);
                            if any {
                                for (&n, c) in counts.iter().zip(&self.coefficients) {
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
        }
        debug_assert_eq!(CELLS * VALUES_PER_CELL * LEVELS * CHANNELS, out.len());
    }

    fn table_bytes(&self) -> Option<usize> {
        Some(self.sums.bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stencil::VALUES_PER_VOXEL;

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
}
