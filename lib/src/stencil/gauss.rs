//! Config B: the Gaussian pyramid of `blur-pyramid` sampled at the cells' centres.

use super::{PATCH, StencilSource, kernel, level_start, value_index};
use crate::filters::pyramid::LEVELS;
use crate::io::npy;
use crate::materials::CHANNELS;
use crate::{Error, Result};
use std::path::Path;

/// A Gaussian pyramid, float32 (3 channels, 9 levels, z, y, x, 2), level l blurred with SD
/// 0, 1, 2, 4, …, 128 voxels: stencil level l (k = 2^l) samples pyramid level l (SD k/2).
pub struct GaussStencils {
    shape: [usize; 3],
    data: Vec<f32>,
}

/// One axis of a sample: the one or two voxels around the clamped centre (as flat offsets along
/// that axis) and their weights; a single voxel when the centre is a voxel centre or clamped.
#[derive(Clone, Copy)]
struct Tap {
    n: usize,
    offset: [usize; 2],
    w: [f64; 2],
}

impl GaussStencils {
    /// Wraps a pyramid held in memory; `data` is (3, 9, z, y, x, 2) in C order and finite.
    pub fn new(shape: [usize; 3], data: Vec<f32>) -> Result<Self> {
        let want = CHANNELS * LEVELS * shape.iter().product::<usize>() * 2;
        if data.len() != want {
            return Err(Error::invalid(format!(
                "a pyramid of shape {shape:?} holds {want} values, not {}",
                data.len()
            )));
        }
        Ok(GaussStencils { shape, data })
    }

    /// Reads `path` and checks that it is the pyramid of a volume of `shape` with finite values.
    pub fn load(path: &Path, shape: [usize; 3]) -> Result<Self> {
        let dims = [CHANNELS, LEVELS, shape[0], shape[1], shape[2], 2].map(Some);
        let array = npy::read_array_shaped::<f32>(path, &dims).map_err(|e| match e {
            Error::Format { path, message } if message.starts_with("wrong shape") => Error::Format {
                path,
                message: format!(
                    "{message}: a pyramid (3 channels, 9 levels, z, y, x, 2) of the volume's shape {shape:?}"
                ),
            },
            e => e,
        })?;
        if let Some(i) = array.data.iter().position(|v| !v.is_finite()) {
            return Err(Error::format(path, format!("non-finite value {} at flat index {i}", array.data[i])));
        }
        Self::new(shape, array.data)
    }

    /// The taps of cell `i` of an axis of `n` voxels, `stride` values apart, with `cells` cells at
    /// `level` around `centre`.
    fn tap(centre: usize, cells: usize, n: usize, stride: usize, level: usize, i: usize) -> Tap {
        let taps = cell_taps(centre, cells, n, level, i);
        Tap { n: taps.count, offset: taps.voxel.map(|v| v * stride), w: taps.weight }
    }
}

/// The voxels along one axis whose values a cell's sample interpolates, and their weights.
#[derive(Clone, Copy, Debug)]
pub(super) struct CellTaps {
    /// 1 (the centre is a voxel centre, or clamped onto one) or 2.
    pub count: usize,
    pub voxel: [usize; 2],
    pub weight: [f64; 2],
}

/// The taps of cell `i` of the `cells` cells of `level` around `centre` on an axis of `n` voxels:
/// the cell's centre clamped to the edge voxels' centres, then linear interpolation.
pub(super) fn cell_taps(centre: usize, cells: usize, n: usize, level: usize, i: usize) -> CellTaps {
    let k = kernel(level);
    // Voxel v's centre is at v; the cell [s, s + k) has its centre at s + k/2 − 1/2.
    let first = level_start(centre as i64, cells, level) + i as i64 * k;
    let p = (first as f64 + 0.5 * k as f64 - 0.5).clamp(0.0, (n - 1) as f64);
    let lo = p.floor() as usize;
    let w = p - lo as f64;
    if w == 0.0 {
        CellTaps { count: 1, voxel: [lo, 0], weight: [1.0, 0.0] }
    } else {
        CellTaps { count: 2, voxel: [lo, (lo + 1).min(n - 1)], weight: [1.0 - w, w] }
    }
}

impl StencilSource for GaussStencils {
    fn fill(&self, centre: [usize; 3], out: &mut [f32]) {
        let [nz, ny, nx] = self.shape;
        let voxels = nz * ny * nx;
        let strides = [ny * nx * 2, nx * 2, 2];
        let empty = Tap { n: 0, offset: [0; 2], w: [0.0; 2] };
        let mut taps = [[empty; 9]; 3];
        for level in 0..LEVELS {
            for a in 0..3 {
                for (i, tap) in taps[a].iter_mut().enumerate().take(PATCH[a]) {
                    *tap = Self::tap(centre[a], PATCH[a], self.shape[a], strides[a], level, i);
                }
            }
            for channel in 0..CHANNELS {
                let block = &self.data[(channel * LEVELS + level) * voxels * 2..][..voxels * 2];
                for (z, tz) in taps[0][..PATCH[0]].iter().enumerate() {
                    for (y, ty) in taps[1][..PATCH[1]].iter().enumerate() {
                        for (x, tx) in taps[2][..PATCH[2]].iter().enumerate() {
                            let (mut s, mut a) = (0.0f64, 0.0f64);
                            for iz in 0..tz.n {
                                for iy in 0..ty.n {
                                    let row = tz.offset[iz] + ty.offset[iy];
                                    let wzy = tz.w[iz] * ty.w[iy];
                                    for ix in 0..tx.n {
                                        let o = row + tx.offset[ix];
                                        let w = wzy * tx.w[ix];
                                        s += w * block[o] as f64;
                                        a += w * block[o + 1] as f64;
                                    }
                                }
                            }
                            let o = value_index(channel, level, [z, y, x], 0);
                            out[o] = s as f32;
                            out[o + 1] = a as f32;
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stencil::VALUES_PER_VOXEL;

    /// A pyramid whose value is an affine function of the voxel index, so trilinear sampling
    /// is exact and clamping is visible.
    fn affine(shape: [usize; 3]) -> GaussStencils {
        let mut data = Vec::new();
        for c in 0..CHANNELS {
            for l in 0..LEVELS {
                for z in 0..shape[0] {
                    for y in 0..shape[1] {
                        for x in 0..shape[2] {
                            let base =
                                (z as f32) * 100.0 + (y as f32) * 10.0 + x as f32 + (c * 1000 + l * 10000) as f32;
                            data.push(base);
                            data.push(-base);
                        }
                    }
                }
            }
        }
        GaussStencils::new(shape, data).unwrap()
    }

    #[test]
    fn samples_cell_centres_with_clamping() {
        let shape = [40, 30, 50];
        let source = affine(shape);
        let mut out = vec![0f32; VALUES_PER_VOXEL];
        let c = [20, 15, 25];
        source.fill(c, &mut out);
        let base = |c: usize, l: usize| (c * 1000 + l * 10000) as f64;
        // Level 0, cell (4, 1, 3) is voxel c itself.
        assert_eq!(out[value_index(2, 0, [4, 1, 3], 0)] as f64, base(2, 0) + 2000.0 + 150.0 + 25.0);
        assert_eq!(out[value_index(2, 0, [4, 1, 3], 1)] as f64, -(base(2, 0) + 2175.0));
        // Level 1 (k = 2): z cells start at c − 9; cell 0 covers [11, 13), centre 11.5.
        // y starts at 15 − 3 = 12, cell 0 centre 12.5; x starts at 25 − 6 = 19, centre 19.5.
        let want = base(0, 1) + 1150.0 + 125.0 + 19.5;
        assert!((out[value_index(0, 1, [0, 0, 0], 0)] as f64 - want).abs() < 1e-3);
        // Level 3 (k = 8): z cell 0 starts at 20 − 36 = −16, centre −12.5 → clamped to 0;
        // x cell 5 covers [25 + 16, 25 + 24), centre 44.5.
        let want = base(1, 3) + 0.0 + (15.0 - 12.0 + 3.5) * 10.0 + 44.5;
        assert!(
            (out[value_index(1, 3, [0, 0, 5], 0)] as f64 - want).abs() < 1e-3,
            "{}",
            out[value_index(1, 3, [0, 0, 5], 0)]
        );
        // Level 8: everything clamps to a corner or edge.
        let want = base(1, 8) + 39.0 * 100.0 + 29.0 * 10.0 + 49.0;
        assert_eq!(out[value_index(1, 8, [8, 2, 5], 0)] as f64, want);
    }
}
