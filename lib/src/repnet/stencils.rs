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
//! A model of a pyramid whose faces are 0 (`Domain::zero_faces`, the Gaussian pyramid's border
//! reset) was trained inside them only, and its stencils follow the pyramid's own rule there: a
//! cell centre on a face voxel is 0, and one between a face voxel and the first interior voxel
//! (at half a voxel, the coarse levels' centres) is the linear interpolation of the two, so the
//! model is asked at the interior voxel and its answer weighted by the interior voxel's share,
//! per axis. This matters most at the coarse levels, whose cells mostly lie outside the volume
//! and are clamped onto its faces: without the rule they carry the field from one voxel in.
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
    /// The models' `Domain::zero_faces` (they agree).
    zero_faces: bool,
    table: Option<QueryTable>,
}

/// One cell's query: the doubled centre the models are asked at, and the factor on their answer
/// (0, 1/2 or 1 per axis; 0: not asked at all).
#[derive(Clone, Copy, Debug, PartialEq)]
struct CellQuery {
    doubled: [i64; 3],
    weight: f32,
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
        let zero_faces = models[0].domain.zero_faces;
        if let Some(i) = models.iter().position(|m| m.domain.zero_faces != zero_faces) {
            return Err(Error::format(
                dir.join(i.to_string()).join("config.json"),
                "its zero_faces differs from channel 0's: the channels were trained on different pyramids",
            ));
        }
        if shape.iter().any(|&n| 2 * n >= 1 << KEY_BITS) {
            return Err(Error::invalid(format!(
                "volume shape {shape:?}: an axis of 2^20 voxels or more is not supported"
            )));
        }
        Ok(RepnetStencils { models, shape, zero_faces, table: None })
    }

    /// Queries every distinct cell centre of the stencils of `positions` once, so that `fill`
    /// only looks values up. Returns the number of network evaluations (all models); `progress`
    /// counts them. Without it, `fill` queries the networks per voxel (same values, more work).
    pub fn prepare(&mut self, positions: &[[usize; 3]], progress: &ProgressBar) -> u64 {
        let keys: Vec<Vec<u64>> = (0..LEVELS)
            .map(|level| {
                let mut keys: Vec<u64> = positions
                    .par_iter()
                    .flat_map_iter(|&c| self.cells(c, level).filter(|q| q.weight > 0.0).map(|q| pack(q.doubled)))
                    .collect();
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

    /// The queries of the 162 cells of `level` around `centre`, in cell order. A cell's centre is
    /// s + i·k + k/2, clamped to [0.5, n − 0.5] and doubled, which keeps it an integer (voxel v's
    /// centre is 2v + 1). With zero faces, a centre on a face voxel gets weight 0, and one half a
    /// voxel inside it is moved onto the first interior voxel's centre with weight 1/2.
    fn cells(&self, centre: [usize; 3], level: usize) -> impl Iterator<Item = CellQuery> + use<> {
        let k = kernel(level);
        let (shape, zero_faces) = (self.shape, self.zero_faces);
        let axis = move |a: usize, i: usize| -> (i64, f32) {
            let n = shape[a] as i64;
            let start = level_start(centre[a] as i64, PATCH[a], level);
            let doubled = (2 * (start + i as i64 * k) + k).clamp(1, 2 * n - 1);
            if !zero_faces {
                return (doubled, 1.0);
            }
            if n < 3 {
                return (doubled, 0.0);
            }
            // Half voxels from the nearer face voxel's centre, at most 2 (a whole voxel).
            let inside = (doubled - 1).min(2 * n - 1 - doubled).min(2);
            (doubled.clamp(3, 2 * n - 3), inside as f32 * 0.5)
        };
        (0..CELLS).map(move |cell| {
            let at = [cell / (PATCH[1] * PATCH[2]), cell / PATCH[2] % PATCH[1], cell % PATCH[2]];
            let [(z, wz), (y, wy), (x, wx)] = [0, 1, 2].map(|a| axis(a, at[a]));
            CellQuery { doubled: [z, y, x], weight: wz * wy * wx }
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
            // Values of the 9 × 162 cells, level-major, o per cell, weighted: looked up or queried now.
            let values: Vec<f32> = match &self.table {
                Some(table) => (0..LEVELS)
                    .flat_map(|level| {
                        let keys = &table.keys[level];
                        let values = &table.values[m][level];
                        self.cells(centre, level).flat_map(move |q| {
                            let row = (q.weight > 0.0).then(|| {
                                let i = keys
                                    .binary_search(&pack(q.doubled))
                                    .expect("prepare() saw every centre of these positions");
                                &values[i * o..(i + 1) * o]
                            });
                            (0..o).map(move |j| row.map_or(0.0, |r| q.weight * r[j]))
                        })
                    })
                    .collect(),
                None => {
                    let mut positions = Vec::with_capacity(LEVELS * CELLS * 3);
                    let mut sigma = Vec::with_capacity(LEVELS * CELLS * 3);
                    let mut weights = Vec::with_capacity(LEVELS * CELLS);
                    for level in 0..LEVELS {
                        let s = model.level_sigma(level);
                        for q in self.cells(centre, level) {
                            positions.extend_from_slice(&self.normalised(q.doubled));
                            sigma.extend_from_slice(&s);
                            weights.push(q.weight);
                        }
                    }
                    let mut values = model.query_flat(&positions, &sigma);
                    for (row, w) in values.chunks_exact_mut(o).zip(&weights) {
                        row.iter_mut().for_each(|v| *v *= w);
                    }
                    values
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
