//! The voxel medium of one colour channel, seen by the random walk: per-label optical
//! properties, and a coarse grid of super-voxels with their majorants.
//!
//! A super-voxel is "pure" when it is all material or all air: no refractive interface lies inside
//! it, so free flights cross it by delta tracking against its own majorant (the largest σt inside;
//! 0 for air, which is then crossed in one step), and a weakly scattering region costs no null
//! collisions at the densest material's rate. In super-voxels that mix air and material, a
//! material voxel whose *clearance* c ≥ 1 (the box of ±c voxels around it holds no air) is crossed
//! the same way inside that box, against the largest σt of the channel; only voxels next to air are
//! walked one at a time, so that every material–air face is met exactly.

use crate::materials::{AIR, Materials};
use crate::volume::Volume;

pub struct Medium<'a> {
    pub shape: [usize; 3],
    labels: &'a [u8],
    /// Voxel size (z, y, x) in mm and its inverse.
    pub voxel_mm: [f64; 3],
    pub inv_voxel_mm: [f64; 3],
    pub sigma_t: [f64; 256],
    pub albedo: [f64; 256],
    pub anisotropy: [f64; 256],
    pub is_material: [bool; 256],
    /// Refractive index of every material (air is 1).
    pub ior: f64,
    /// Super-voxel edge in voxels (z, y, x) and the grid's shape.
    pub sv_size: [usize; 3],
    pub sv_shape: [usize; 3],
    sv_majorant: Vec<f64>,
    sv_pure: Vec<bool>,
    /// Super-voxel coordinate of every voxel coordinate, per axis (a lookup instead of a division).
    sv_of: [Vec<u32>; 3],
    /// Per voxel: the largest c ≤ [`MAX_CLEARANCE`] such that the box of ±c voxels around it holds no
    /// air and lies inside the volume (0 for air and for material next to air).
    clearance: &'a [u8],
    /// The largest σt of any material in the volume (the majorant of clearance boxes).
    pub material_majorant: f64,
}

/// Clearance boxes are at most ±8 voxels: larger regions are pure super-voxels anyway.
pub const MAX_CLEARANCE: u8 = 8;

impl<'a> Medium<'a> {
    /// The medium of `channel`; super-voxels are about `supervoxel_mm` on each side.
    /// `clearance` is [`clearance_map`] of the volume, shared by the channels.
    pub fn new(
        volume: &'a Volume,
        clearance: &'a [u8],
        materials: &Materials,
        channel: usize,
        ior: f64,
        supervoxel_mm: f64,
    ) -> Self {
        let voxel_mm = volume.voxel_size_zyx();
        let mut sigma_t = [0.0; 256];
        let mut albedo = [0.0; 256];
        let mut anisotropy = [0.0; 256];
        let mut is_material = [true; 256];
        is_material[AIR as usize] = false;
        for label in 0..=255u8 {
            let (s, a) = materials.coefficients_or_clear(label, channel);
            sigma_t[label as usize] = s + a;
            albedo[label as usize] = if s + a > 0.0 { s / (s + a) } else { 1.0 };
            anisotropy[label as usize] = materials.get(label).map_or(0.0, |m| m.anisotropy[channel]);
        }
        let sv_size: [usize; 3] =
            std::array::from_fn(|a| ((supervoxel_mm / voxel_mm[a]).round() as usize).clamp(1, volume.shape[a]));
        let sv_shape: [usize; 3] = std::array::from_fn(|a| volume.shape[a].div_ceil(sv_size[a]));
        let count = sv_shape.iter().product();
        let mut sv_majorant = vec![0.0f64; count];
        let mut has_material = vec![false; count];
        let mut has_air = vec![false; count];
        let [_, ny, nx] = volume.shape;
        let sv_of: [Vec<u32>; 3] =
            std::array::from_fn(|a| (0..volume.shape[a]).map(|i| (i / sv_size[a]) as u32).collect());
        for z in 0..volume.shape[0] {
            for y in 0..ny {
                let row = &volume.labels[(z * ny + y) * nx..(z * ny + y + 1) * nx];
                let base = (sv_of[0][z] as usize * sv_shape[1] + sv_of[1][y] as usize) * sv_shape[2];
                for (x, &label) in row.iter().enumerate() {
                    let s = base + sv_of[2][x] as usize;
                    sv_majorant[s] = sv_majorant[s].max(sigma_t[label as usize]);
                    has_material[s] |= is_material[label as usize];
                    has_air[s] |= !is_material[label as usize];
                }
            }
        }
        let sv_pure = has_material.iter().zip(&has_air).map(|(&m, &a)| !(m && a)).collect();
        let present = volume.labels_present();
        let material_majorant = (0..=255u8)
            .filter(|&l| is_material[l as usize] && present[l as usize])
            .map(|l| sigma_t[l as usize])
            .fold(0.0, f64::max);
        Medium {
            clearance,
            material_majorant,
            shape: volume.shape,
            labels: &volume.labels,
            voxel_mm,
            inv_voxel_mm: voxel_mm.map(|h| 1.0 / h),
            sigma_t,
            albedo,
            anisotropy,
            is_material,
            ior,
            sv_size,
            sv_shape,
            sv_majorant,
            sv_pure,
            sv_of: std::array::from_fn(|a| (0..volume.shape[a]).map(|i| (i / sv_size[a]) as u32).collect()),
        }
    }

    /// Voxel coordinate along `axis` of a position in mm. Positions inside the box are ≥ 0, so
    /// truncation is the floor (and compiles to one instruction, unlike `f64::floor` on baseline
    /// x86-64); callers clamp the result to the cell they know the point is in.
    #[inline]
    pub fn voxel_coordinate(&self, mm: f64, axis: usize) -> i64 {
        (mm * self.inv_voxel_mm[axis]) as i64
    }

    #[inline]
    pub fn clearance(&self, v: [i64; 3]) -> u8 {
        self.clearance[((v[0] as usize * self.shape[1]) + v[1] as usize) * self.shape[2] + v[2] as usize]
    }

    #[inline]
    pub fn label(&self, v: [i64; 3]) -> u8 {
        self.labels[((v[0] as usize * self.shape[1]) + v[1] as usize) * self.shape[2] + v[2] as usize]
    }

    #[inline]
    pub fn inside(&self, v: [i64; 3]) -> bool {
        (0..3).all(|a| v[a] >= 0 && (v[a] as usize) < self.shape[a])
    }

    /// Super-voxel index of voxel `v`.
    #[inline]
    pub fn supervoxel(&self, v: [i64; 3]) -> usize {
        let s: [usize; 3] = std::array::from_fn(|a| self.sv_of[a][v[a] as usize] as usize);
        (s[0] * self.sv_shape[1] + s[1]) * self.sv_shape[2] + s[2]
    }

    /// Whether super-voxel `s` is all material or all air, and its majorant σt.
    #[inline]
    pub fn supervoxel_info(&self, s: usize) -> (bool, f64) {
        (self.sv_pure[s], self.sv_majorant[s])
    }

    /// Voxel range `[lo, hi)` per axis of the super-voxel that holds `v`.
    #[inline]
    pub fn supervoxel_range(&self, v: [i64; 3]) -> ([i64; 3], [i64; 3]) {
        let lo: [i64; 3] = std::array::from_fn(|a| (self.sv_of[a][v[a] as usize] as usize * self.sv_size[a]) as i64);
        let hi: [i64; 3] = std::array::from_fn(|a| (lo[a] as usize + self.sv_size[a]).min(self.shape[a]) as i64);
        (lo, hi)
    }

    /// Refractive index of the medium in voxel `v` (outside the volume is air).
    #[inline]
    pub fn index_of(&self, material: bool) -> f64 {
        if material { self.ior } else { 1.0 }
    }

    /// Fraction of pure super-voxels (for the log).
    pub fn pure_fraction(&self) -> f64 {
        self.sv_pure.iter().filter(|&&p| p).count() as f64 / self.sv_pure.len() as f64
    }
}

/// Clearance of every voxel (see [`Medium`]): repeated erosion of the material mask by one voxel
/// along each axis in turn, which erodes by the 3 × 3 × 3 cube; outside the volume counts as air.
pub fn clearance_map(volume: &Volume) -> Vec<u8> {
    let [nz, ny, nx] = volume.shape;
    let mut inside: Vec<bool> = volume.labels.iter().map(|&l| l != AIR).collect();
    let mut previous = inside.clone();
    let mut result = vec![0u8; inside.len()];
    for step in 1..=MAX_CLEARANCE {
        for (axis, stride) in [(0, ny * nx), (1, nx), (2, 1)] {
            previous.copy_from_slice(&inside);
            let n = volume.shape[axis];
            for z in 0..nz {
                for y in 0..ny {
                    for x in 0..nx {
                        let k = [z, y, x][axis];
                        let i = (z * ny + y) * nx + x;
                        inside[i] = previous[i] && k > 0 && k + 1 < n && previous[i - stride] && previous[i + stride];
                    }
                }
            }
        }
        let mut any = false;
        for (r, &ok) in result.iter_mut().zip(&inside) {
            if ok {
                *r = step;
                any = true;
            }
        }
        if !any {
            break;
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Clearance against its definition: the largest c ≤ MAX_CLEARANCE whose ±c box lies inside the
    /// volume and holds no air, by brute force.
    #[test]
    fn clearance_matches_brute_force() {
        let shape = [14, 9, 23];
        let mut state = 7u64;
        let labels: Vec<u8> = (0..shape.iter().product::<usize>())
            .map(|_| {
                state = crate::rng::splitmix64(state);
                if state.is_multiple_of(97) { AIR } else { (state % 5) as u8 }
            })
            .collect();
        let volume = Volume::new(shape, labels, [0.1, 0.2, 0.3]);
        let map = clearance_map(&volume);
        let is_air = |z: i64, y: i64, x: i64| {
            let inside = z >= 0
                && y >= 0
                && x >= 0
                && (z as usize) < shape[0]
                && (y as usize) < shape[1]
                && (x as usize) < shape[2];
            !inside || volume.get(z as usize, y as usize, x as usize) == AIR
        };
        for z in 0..shape[0] as i64 {
            for y in 0..shape[1] as i64 {
                for x in 0..shape[2] as i64 {
                    let clear = |c: i64| {
                        (-c..=c).all(|dz| (-c..=c).all(|dy| (-c..=c).all(|dx| !is_air(z + dz, y + dy, x + dx))))
                    };
                    let want = (0..=MAX_CLEARANCE as i64).take_while(|&c| clear(c)).last().unwrap_or(0);
                    let got = map[volume.index(z as usize, y as usize, x as usize)] as i64;
                    assert_eq!(got, want, "voxel ({z}, {y}, {x})");
                }
            }
        }
        assert!(map.iter().any(|&c| c >= 2), "the test volume should have some clearance");
    }
}
