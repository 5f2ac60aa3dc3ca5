//! Config C: the representation networks of the three colour channels queried at the cells'
//! centres with the level's attenuation (thesis §3.2).
//!
//! A model folder of `train-repnet volume` holds one channel; the source reads `DIR/0`, `DIR/1`,
//! `DIR/2` (R, G, B), each with two outputs (σs, σa), or a single model at `DIR` trained with
//! `--channel all` (six outputs, channel-major). Stencil level l uses the network's level l (SD k/2
//! voxels). Cell centres are continuous voxel coordinates s + k/2 (voxel v spans [v, v + 1)),
//! clamped to the centres of the edge voxels, exactly as `--source gauss` clamps, then normalised by
//! the axis length. (The thesis clamps normalised positions to [0, 1], half a voxel further out;
//! clamping like Config B keeps B and C comparable. The volume's border is air either way.)
//!
//! Neighbouring surface voxels ask for many of the same centres (every centre is a multiple of
//! half a voxel, and clamping folds the outer cells of the coarse levels onto the faces), so
//! [`RepnetStencils::prepare`] collects the distinct centres of a whole position set per level and
//! queries each once: 9.6 times fewer network evaluations on sphere5mm9, 46 times on the slabs,
//! with the same inputs to the network and so the same values.

use super::Model;
use crate::filters::pyramid::LEVELS;
use crate::materials::CHANNELS;
use crate::stencil::{CELLS, PATCH, StencilSource, kernel, level_start, value_index};
use crate::{Error, Result};
use indicatif::ProgressBar;
use rayon::prelude::*;
use std::path::Path;

/// Bits per axis of a packed centre key (doubled coordinates up to 2^21 − 1).
const KEY_BITS: u32 = 21;
/// Network queries per call while preparing (the progress bar's step).
const PREPARE_BLOCK: usize = 1 << 16;

pub struct RepnetStencils {
    /// Either three two-output models (R, G, B) or one six-output model.
    models: Vec<Model>,
    shape: [usize; 3],
    table: Option<QueryTable>,
}

/// The distinct cell centres of a position set and the networks' values there.
struct QueryTable {
    /// Per level: sorted distinct packed centres.
    keys: Vec<Vec<u64>>,
    /// Per model and level: the outputs at each key, key-major.
    values: Vec<Vec<Vec<f32>>>,
}

impl RepnetStencils {
    pub fn load(dir: &Path, shape: [usize; 3]) -> Result<Self> {
        let models = if dir.join("config.json").exists() {
            vec![Model::load(dir)?]
        } else {
            (0..CHANNELS).map(|c| Model::load(&dir.join(c.to_string()))).collect::<Result<Vec<_>>>()?
        };
        let outputs_wanted = if models.len() == 1 { 2 * CHANNELS } else { 2 };
        for (i, m) in models.iter().enumerate() {
            let at = if models.len() == 1 { dir.to_path_buf() } else { dir.join(i.to_string()) };
            if m.dims() != 3 || m.domain.shape != shape || m.outputs() != outputs_wanted || m.levels() < LEVELS {
                return Err(Error::format(
                    at.join("config.json"),
                    format!(
                        "needs a volume model of shape {shape:?} with {outputs_wanted} outputs and {LEVELS} levels; \
                         this one is {}-D of shape {:?} with {} outputs and {} levels",
                        m.dims(),
                        m.domain.shape,
                        m.outputs(),
                        m.levels()
                    ),
                ));
            }
        }
        if shape.iter().any(|&n| 2 * n >= 1 << KEY_BITS) {
            return Err(Error::invalid(format!(
                "volume shape {shape:?}: an axis of 2^20 voxels or more is not supported"
            )));
        }
        Ok(RepnetStencils { models, shape, table: None })
    }

    /// Queries every distinct cell centre of the stencils of `positions` once, so that `fill`
    /// only looks values up. Returns the number of network evaluations (all models); `progress`
    /// counts them. Without it, `fill` queries the networks per voxel (same values, more work).
    pub fn prepare(&mut self, positions: &[[usize; 3]], progress: &ProgressBar) -> u64 {
        let keys: Vec<Vec<u64>> = (0..LEVELS)
            .map(|level| {
                let mut keys: Vec<u64> =
                    positions.par_iter().flat_map_iter(|&c| self.centres(c, level).map(pack)).collect();
                keys.par_sort_unstable();
                keys.dedup();
                keys
            })
            .collect();
        let evaluations = keys.iter().map(|k| k.len() as u64).sum::<u64>() * self.models.len() as u64;
        progress.set_length(evaluations);
        let values = self
            .models
            .iter()
            .map(|model| {
                keys.iter()
                    .enumerate()
                    .map(|(level, level_keys)| {
                        let sigma = model.level_sigma(level);
                        let mut values = Vec::with_capacity(level_keys.len() * model.outputs());
                        for block in level_keys.chunks(PREPARE_BLOCK) {
                            let positions: Vec<f32> =
                                block.iter().flat_map(|&key| self.normalised(unpack(key))).collect();
                            values.extend(model.query_flat(&positions, &sigma));
                            progress.inc(block.len() as u64);
                        }
                        values
                    })
                    .collect()
            })
            .collect();
        self.table = Some(QueryTable { keys, values });
        evaluations
    }

    /// The doubled, clamped centres (z, y, x) of the 162 cells of `level` around `centre`, in
    /// cell order. Doubling keeps them integers: a centre is s + i·k + k/2, clamped to
    /// [0.5, n − 0.5].
    fn centres(&self, centre: [usize; 3], level: usize) -> impl Iterator<Item = [i64; 3]> + use<> {
        let k = kernel(level);
        let shape = self.shape;
        let axis = move |a: usize, i: usize| {
            let start = level_start(centre[a] as i64, PATCH[a], level);
            (2 * (start + i as i64 * k) + k).clamp(1, 2 * shape[a] as i64 - 1)
        };
        (0..CELLS).map(move |cell| {
            [axis(0, cell / (PATCH[1] * PATCH[2])), axis(1, cell / PATCH[2] % PATCH[1]), axis(2, cell % PATCH[2])]
        })
    }

    /// A doubled centre in the network's normalised coordinates.
    fn normalised(&self, doubled: [i64; 3]) -> [f32; 3] {
        std::array::from_fn(|a| (doubled[a] as f64 * 0.5 / self.shape[a] as f64) as f32)
    }
}

fn pack(doubled: [i64; 3]) -> u64 {
    ((doubled[0] as u64) << (2 * KEY_BITS)) | ((doubled[1] as u64) << KEY_BITS) | doubled[2] as u64
}

fn unpack(key: u64) -> [i64; 3] {
    let mask = (1u64 << KEY_BITS) - 1;
    [(key >> (2 * KEY_BITS)) as i64, ((key >> KEY_BITS) & mask) as i64, (key & mask) as i64]
}

impl StencilSource for RepnetStencils {
    fn fill(&self, centre: [usize; 3], out: &mut [f32]) {
        for (m, model) in self.models.iter().enumerate() {
            let o = model.outputs();
            // Values of the 9 × 162 cells, level-major, o per cell: looked up or queried now.
            let values: Vec<f32> = match &self.table {
                Some(table) => (0..LEVELS)
                    .flat_map(|level| {
                        let keys = &table.keys[level];
                        let values = &table.values[m][level];
                        self.centres(centre, level).flat_map(move |c| {
                            let i =
                                keys.binary_search(&pack(c)).expect("prepare() saw every centre of these positions");
                            values[i * o..(i + 1) * o].iter().copied()
                        })
                    })
                    .collect(),
                None => {
                    let mut positions = Vec::with_capacity(LEVELS * CELLS * 3);
                    let mut sigma = Vec::with_capacity(LEVELS * CELLS * 3);
                    for level in 0..LEVELS {
                        let s = model.level_sigma(level);
                        for c in self.centres(centre, level) {
                            positions.extend_from_slice(&self.normalised(c));
                            sigma.extend_from_slice(&s);
                        }
                    }
                    model.query_flat(&positions, &sigma)
                }
            };
            for level in 0..LEVELS {
                for cell in 0..CELLS {
                    let at = [cell / (PATCH[1] * PATCH[2]), cell / PATCH[2] % PATCH[1], cell % PATCH[2]];
                    let row = &values[(level * CELLS + cell) * o..(level * CELLS + cell + 1) * o];
                    for (out_index, &v) in row.iter().enumerate() {
                        // Single-channel model m: outputs (σs, σa); six-output model: channel-major.
                        let channel = if self.models.len() == 1 { out_index / 2 } else { m };
                        out[value_index(channel, level, at, out_index % 2)] = v.max(0.0);
                    }
                }
            }
        }
    }
}
