//! The `grid` representation (issue 14): a multiresolution feature grid, prefiltered by the query's
//! blur, with a small MLP decoder; the alternative to the thesis's MLP ([`super::network`]) that the
//! thesis itself names as the way forward (§6: grid and hash encodings, Karnewar et al. 2022,
//! Müller et al. 2022).
//!
//! # The encoding
//!
//! Grid level k has nodes every h_k = `base_spacing`·2^k voxels (or pixels) on every axis, node 0 at
//! the centre of the first voxel, and `features_per_level` values per node. A query at voxel
//! coordinate u (voxel v's centre is u = v) reads each level by d-linear interpolation of the 2^d
//! nodes around u. A level with more nodes than 2^`log2_hashmap_size` stores them in a table of
//! that size, indexed by the spatial hash of Müller et al. 2022 (collisions are resolved by
//! training, not avoided); the coarse levels stay dense.
//!
//! # Prefiltering
//!
//! A query carries the Gaussian SD σ of its blur level (in voxels). Interpolated features of level
//! k are scaled by w_k = exp(−½·(c·σ/h_k)²), the Gaussian's attenuation at the level's band
//! frequency ω_k = c/h_k (c = `prefilter_scale`, π/2 by default: half the level's Nyquist
//! frequency), the way integrated positional encoding attenuates its frequencies: features finer
//! than the blur fade out and a blurred query is not a point sample of the fine levels. The
//! decoder reads the G·F scaled features and the G factors w_k themselves (which say the blur
//! level, smoothly in σ), so the output is differentiable in the position, in σ and in every
//! parameter ([`FeatureGrid::input_gradient`], checked against finite differences in the tests).
//!
//! # Parameters
//!
//! One flat buffer: the tables of levels 0…G−1 (entries × F, node-major), then the decoder's layers
//! in [`super::network`]'s layout. Saved as `grid_KK/features` (entries, F) and `dense_NN/kernel`,
//! `dense_NN/bias`.

use super::config::Config;
use super::network::{Network, Workspace};
use crate::rng::Pcg32;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// The value of the `representation` key.
pub const KIND: &str = "grid";

fn default_spacing() -> f64 {
    1.0
}
fn default_prefilter_scale() -> f64 {
    std::f64::consts::FRAC_PI_2
}
fn default_init_range() -> f64 {
    1e-4
}
fn default_beta2() -> f64 {
    0.99
}
fn default_epsilon() -> f64 {
    1e-15
}

/// A `grid` representation's settings: `{"representation": "grid", "encoding": {…}, "network":
/// {…}, "optimiser": {…}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridConfig {
    /// Always `"grid"`.
    pub representation: String,
    pub encoding: GridEncoding,
    pub network: Decoder,
    pub optimiser: Optimiser,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridEncoding {
    /// Grid levels G; level k has a node every `base_spacing`·2^k cells.
    pub levels: usize,
    /// Features F per node.
    pub features_per_level: usize,
    #[serde(default = "default_spacing")]
    pub base_spacing: f64,
    /// Levels with more nodes than 2^this are hashed into a table of that size; absent: every level
    /// dense.
    #[serde(default)]
    pub log2_hashmap_size: Option<u32>,
    /// c of the prefilter w_k = exp(−½·(c·σ/h_k)²); 0 turns prefiltering off (point samples).
    #[serde(default = "default_prefilter_scale")]
    pub prefilter_scale: f64,
    /// Features start uniform in [−x, x].
    #[serde(default = "default_init_range")]
    pub init_range: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Decoder {
    /// Hidden ReLU layers (at least 1).
    pub hidden_layers: usize,
    pub width: usize,
    /// 2 for (σs, σa), 6 for all three colour channels, 3 for an RGB image.
    pub output_dimensions: usize,
    #[serde(default = "super::config::default_final")]
    pub final_activation: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Optimiser {
    /// The initial (maximal) rate of the cosine schedule; it decays to 1/100 of it.
    pub learning_rate: f64,
    pub batch_size: usize,
    /// Adam's β2 and ε (Müller et al. 2022 use 0.99 and 10⁻¹⁵ for grids; β1 is 0.9).
    #[serde(default = "default_beta2")]
    pub beta2: f64,
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
    #[serde(default = "super::config::default_epochs")]
    pub epochs: usize,
    #[serde(default)]
    pub restarts: usize,
    #[serde(default)]
    pub super_sampling: bool,
    #[serde(default = "super::config::default_range")]
    pub output_range: [f32; 2],
}

impl GridConfig {
    /// Checks every value that does not depend on the grid's shape; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| Err(Error::invalid(format!("config key `{key}`: {why}")));
        if self.representation != KIND {
            return bad("representation", "must be \"grid\" (or absent, for the thesis's MLP)");
        }
        let e = &self.encoding;
        if e.levels == 0 || e.levels > 24 {
            return bad("encoding.levels", "must be 1…24");
        }
        if e.features_per_level == 0 || e.features_per_level > 64 {
            return bad("encoding.features_per_level", "must be 1…64");
        }
        if !(e.base_spacing.is_finite() && e.base_spacing >= 0.25 && e.base_spacing <= 1e6) {
            return bad("encoding.base_spacing", "must be a number of cells in [0.25, 10⁶]");
        }
        if let Some(t) = e.log2_hashmap_size
            && !(4..=30).contains(&t)
        {
            return bad("encoding.log2_hashmap_size", "must be 4…30");
        }
        if !(e.prefilter_scale.is_finite() && e.prefilter_scale >= 0.0) {
            return bad("encoding.prefilter_scale", "must be a number ≥ 0");
        }
        if !(e.init_range.is_finite() && e.init_range >= 0.0) {
            return bad("encoding.init_range", "must be a number ≥ 0");
        }
        let n = &self.network;
        if n.hidden_layers == 0 || n.hidden_layers > 16 {
            return bad("network.hidden_layers", "must be 1…16");
        }
        if n.width == 0 || n.width > 4096 {
            return bad("network.width", "must be 1…4096");
        }
        if n.output_dimensions == 0 || n.output_dimensions > 64 {
            return bad("network.output_dimensions", "must be 1…64");
        }
        let o = &self.optimiser;
        if !(o.beta2.is_finite() && o.beta2 > 0.0 && o.beta2 < 1.0) {
            return bad("optimiser.beta2", "must be in (0, 1)");
        }
        if !(o.epsilon.is_finite() && o.epsilon > 0.0) {
            return bad("optimiser.epsilon", "must be a positive number");
        }
        // The decoder's own checks, under this file's key names.
        self.decoder_config().validate().map_err(|e| {
            let mut text = e.to_string();
            for (mlp, grid) in [
                ("`final_activation`", "`network.final_activation`"),
                ("`batch_size`", "`optimiser.batch_size`"),
                ("`learning_rate`", "`optimiser.learning_rate`"),
                ("`output_range`", "`optimiser.output_range`"),
            ] {
                text = text.replace(mlp, grid);
            }
            Error::invalid(text)
        })
    }

    /// Decoder inputs: G·F interpolated, prefiltered features and the G prefilter factors.
    pub fn decoder_inputs(&self) -> usize {
        self.encoding.levels * (self.encoding.features_per_level + 1)
    }

    /// The decoder as the thesis MLP's settings without an encoding (its inputs are read raw).
    fn decoder_config(&self) -> Config {
        let (n, o) = (&self.network, &self.optimiser);
        Config {
            posenc_size: 0,
            posenc_scale: 1.0,
            layer_depth: n.hidden_layers,
            layer_width: n.width,
            skip_connection: 0,
            layer_depth_2: 0,
            layer_width_2: 0,
            output_dimensions: n.output_dimensions,
            batch_size: o.batch_size,
            learning_rate: o.learning_rate,
            final_activation: n.final_activation.clone(),
            log: "No log".into(),
            input_dimensions: None,
            epochs: o.epochs,
            restarts: o.restarts,
            super_sampling: o.super_sampling,
            output_range: o.output_range,
        }
    }

    /// The levels' geometry for a grid of `shape` cells.
    pub fn levels_for(&self, shape: &[usize]) -> Result<Vec<GridLevel>> {
        let e = &self.encoding;
        let mut offset = 0u128;
        let mut levels = Vec::with_capacity(e.levels);
        for k in 0..e.levels {
            let spacing = e.base_spacing * 2f64.powi(k as i32);
            let nodes: Vec<usize> = shape.iter().map(|&n| ((n - 1) as f64 / spacing).floor() as usize + 2).collect();
            let dense: u128 = nodes.iter().map(|&n| n as u128).product();
            let (entries, hashed) = match e.log2_hashmap_size {
                Some(t) if dense > 1u128 << t => (1u128 << t, true),
                _ => (dense, false),
            };
            let d = nodes.len();
            let corner_offsets = (0..1usize << d)
                .map(|corner| (0..d).fold(0, |flat, a| flat * nodes[a] + ((corner >> (d - 1 - a)) & 1)))
                .collect();
            levels.push(GridLevel {
                spacing,
                nodes,
                hashed,
                entries: entries as usize,
                offset: offset as usize,
                corner_offsets,
            });
            offset += entries * e.features_per_level as u128;
            if offset > Config::MAX_PARAMETERS {
                break;
            }
        }
        Ok(levels)
    }

    /// Trainable parameters for a grid of `shape` cells (grid tables, then the decoder).
    pub fn parameter_count(&self, shape: &[usize]) -> Result<usize> {
        let levels = self.levels_for(shape)?;
        let tables: u128 =
            levels.iter().map(|l| l.entries as u128).sum::<u128>() * self.encoding.features_per_level as u128;
        let decoder = self.decoder_config().parameter_count(self.decoder_inputs()) as u128;
        let total = tables + decoder;
        // Value, Adam's two moments, and one gradient per training chunk (at most 8), f32 each.
        let bytes = total * (12 + 4 * super::train::MAX_CHUNKS as u128);
        if total > Config::MAX_PARAMETERS {
            return Err(Error::invalid(format!(
                "config keys `encoding.levels`, `encoding.features_per_level`, `encoding.log2_hashmap_size`: \
                 a grid of {shape:?} cells needs {total} parameters ({:.1} GiB to train), more than {}",
                bytes as f64 / (1u128 << 30) as f64,
                Config::MAX_PARAMETERS
            )));
        }
        crate::limits::check_bytes(
            &format!(
                "config keys `encoding.levels`, `encoding.features_per_level`, `encoding.log2_hashmap_size`: \
                 a grid of {shape:?} cells with {total} parameters, for training"
            ),
            bytes,
        )?;
        Ok(total as usize)
    }
}

/// One grid level's place and shape.
#[derive(Debug, Clone, PartialEq)]
pub struct GridLevel {
    /// Node spacing in cells.
    pub spacing: f64,
    /// Nodes per axis (of the dense grid, hashed or not).
    pub nodes: Vec<usize>,
    pub hashed: bool,
    /// Table entries (nodes, or the hash table's size).
    pub entries: usize,
    /// Offset of the table in the parameter buffer.
    pub offset: usize,
    /// Dense levels: each corner's entry relative to the cell's first corner.
    pub corner_offsets: Vec<usize>,
}

/// The hash of Müller et al. 2022 (§3): XOR of the coordinates times large primes, per axis (the
/// last axis, x, with prime 1).
const HASH_PRIMES: [u64; 3] = [805_459_861, 2_654_435_761, 1];

impl GridLevel {
    /// The table entry of node `index` (per axis).
    fn entry(&self, index: &[usize]) -> usize {
        if self.hashed {
            let d = index.len();
            let mut h = 0u64;
            for (a, &i) in index.iter().enumerate() {
                h ^= (i as u64).wrapping_mul(HASH_PRIMES[3 - d + a]);
            }
            (h % self.entries as u64) as usize
        } else {
            index.iter().zip(&self.nodes).fold(0, |flat, (&i, &n)| flat * n + i)
        }
    }
}

/// A feature grid with its decoder over one flat parameter buffer.
#[derive(Debug, Clone)]
pub struct FeatureGrid {
    pub config: GridConfig,
    /// The represented grid's shape in cells.
    pub shape: Vec<usize>,
    pub levels: Vec<GridLevel>,
    /// The decoder (its own `params` are empty: its parameters live in `params`).
    pub decoder: Network,
    /// Offset of the decoder's parameters in `params`.
    pub decoder_offset: usize,
    pub params: Vec<f32>,
}

/// Buffers for a forward and backward pass of up to `capacity` samples.
#[derive(Debug, Clone)]
pub struct GridWorkspace {
    /// The decoder's; its `encoded` rows are the decoder inputs.
    pub decoder: Workspace,
    /// Per sample: the voxel coordinate u per axis (voxel v's centre at u = v).
    pub coords: Vec<f32>,
    /// Per sample: the blur SD in cells.
    pub sd: Vec<f32>,
    /// Per sample, level and corner (the forward pass's, for the backward pass): the table row
    /// (parameter index / F) and its weight, the prefilter factor times the d-linear weight.
    rows: Vec<u32>,
    weights: Vec<f32>,
    /// The table gradient of the last [`FeatureGrid::backward_sparse`]: per contribution its row
    /// and F values, in sample order.
    pub table_rows: Vec<u32>,
    pub table_grads: Vec<f32>,
}

/// The 2^d corners' weights and table entries around one coordinate, per level.
struct Corners {
    /// Per axis: the fractional position t ∈ [0, 1] in the cell and whether u was clamped.
    t: [f64; 3],
    inside: [bool; 3],
    /// Per corner: the table entry.
    entry: [usize; 8],
}

impl FeatureGrid {
    pub fn new(config: &GridConfig, shape: &[usize], seed: u64) -> Result<FeatureGrid> {
        config.validate()?;
        if !(shape.len() == 2 || shape.len() == 3) || shape.contains(&0) {
            return Err(Error::invalid(format!("grid shape {shape:?} must be 2D or 3D and not empty")));
        }
        let total = config.parameter_count(shape)?;
        let levels = config.levels_for(shape)?;
        let inputs = config.decoder_inputs();
        let mut decoder = Network::new(&config.decoder_config(), inputs, seed);
        let decoder_offset = levels.iter().map(|l| l.entries).sum::<usize>() * config.encoding.features_per_level;
        let mut params = Vec::with_capacity(total);
        let mut rng = Pcg32::keyed(seed, [0x6772_6964, shape.len() as u64, decoder_offset as u64]);
        let r = config.encoding.init_range;
        params.extend((0..decoder_offset).map(|_| rng.range(-r, r) as f32));
        params.append(&mut decoder.params);
        debug_assert_eq!(params.len(), total);
        Ok(FeatureGrid { config: config.clone(), shape: shape.to_vec(), levels, decoder, decoder_offset, params })
    }

    pub fn dims(&self) -> usize {
        self.shape.len()
    }

    pub fn outputs(&self) -> usize {
        self.decoder.outputs()
    }

    pub fn parameter_count(&self) -> usize {
        self.params.len()
    }

    fn features(&self) -> usize {
        self.config.encoding.features_per_level
    }

    pub fn workspace(&self, capacity: usize) -> GridWorkspace {
        let corners = (capacity * self.levels.len()) << self.dims();
        GridWorkspace {
            decoder: self.decoder.workspace(capacity),
            coords: vec![0.0; capacity * self.dims()],
            sd: vec![0.0; capacity],
            rows: vec![0; corners],
            weights: vec![0.0; corners],
            table_rows: Vec::new(),
            table_grads: Vec::new(),
        }
    }

    /// Sets sample `row`'s query: a position normalised to [0, 1] per axis (cell i's centre at
    /// (i + 0.5)/n) and the blur SD per axis in normalised units (their root mean square, in
    /// cells, is the SD the prefilter uses).
    pub fn set_query(&self, ws: &mut GridWorkspace, row: usize, position: &[f32], sigma: &[f32]) {
        let d = self.dims();
        let mut sd2 = 0.0f64;
        for a in 0..d {
            let n = self.shape[a] as f64;
            ws.coords[row * d + a] = (position[a] as f64 * n - 0.5) as f32;
            sd2 += (sigma[a] as f64 * n).powi(2);
        }
        ws.sd[row] = (sd2 / d as f64).sqrt() as f32;
    }

    /// Sets sample `row`'s query in cells: coordinate u per axis (cell v's centre at u = v), SD.
    pub fn set_query_cells(&self, ws: &mut GridWorkspace, row: usize, coords: &[f32], sd: f32) {
        let d = self.dims();
        ws.coords[row * d..(row + 1) * d].copy_from_slice(&coords[..d]);
        ws.sd[row] = sd;
    }

    /// The prefilter factor of `level` for SD `sd` cells and its derivative in `sd`.
    fn prefilter(&self, level: &GridLevel, sd: f64) -> (f64, f64) {
        let c = self.config.encoding.prefilter_scale / level.spacing;
        let w = (-0.5 * (c * sd).powi(2)).exp();
        (w, -w * c * c * sd)
    }

    fn corners(&self, level: &GridLevel, coords: &[f32]) -> Corners {
        let d = self.dims();
        let mut c = Corners { t: [0.0; 3], inside: [false; 3], entry: [0; 8] };
        let mut base = [0usize; 3];
        for a in 0..d {
            let max = (self.shape[a] - 1) as f64;
            let u = coords[a] as f64;
            c.inside[a] = (0.0..=max).contains(&u);
            let g = u.clamp(0.0, max) / level.spacing;
            let i = (g.floor() as usize).min(level.nodes[a] - 2);
            base[a] = i;
            c.t[a] = g - i as f64;
        }
        if level.hashed {
            let mut index = [0usize; 3];
            for corner in 0..1usize << d {
                for a in 0..d {
                    index[a] = base[a] + ((corner >> (d - 1 - a)) & 1);
                }
                c.entry[corner] = level.entry(&index[..d]);
            }
        } else {
            let first = level.entry(&base[..d]);
            for (entry, &offset) in c.entry.iter_mut().zip(&level.corner_offsets) {
                *entry = first + offset;
            }
        }
        c
    }

    /// The d-linear weight of `corner` and its derivative along each axis's t.
    fn corner_weight(d: usize, t: &[f64; 3], corner: usize) -> (f64, [f64; 3]) {
        let mut w = 1.0;
        let mut dw = [1.0f64; 3];
        for (a, &ta) in t.iter().enumerate().take(d) {
            let bit = (corner >> (d - 1 - a)) & 1 == 1;
            let (f, df) = if bit { (ta, 1.0) } else { (1.0 - ta, -1.0) };
            w *= f;
            for (b, g) in dw.iter_mut().enumerate().take(d) {
                *g *= if b == a { df } else { f };
            }
        }
        (w, dw)
    }

    /// Forward pass of `n` samples set by [`Self::set_query`]; the outputs (n × O) are
    /// [`Self::output`]. A sample's decoder inputs: per level its F interpolated features times
    /// the level's prefilter factor, then the G factors.
    pub fn forward_with(&self, params: &[f32], ws: &mut GridWorkspace, n: usize) {
        let (d, f, g, i) = (self.dims(), self.features(), self.levels.len(), self.config.decoder_inputs());
        let corners = 1usize << d;
        // The prefilter factors of the last SD seen (a batch's samples share a few SDs).
        let (mut factors_sd, mut factors) = (f32::NAN, vec![0.0f64; g]);
        for r in 0..n {
            let coords = &ws.coords[r * d..(r + 1) * d];
            if ws.sd[r].to_bits() != factors_sd.to_bits() {
                factors_sd = ws.sd[r];
                for (w, level) in factors.iter_mut().zip(&self.levels) {
                    *w = self.prefilter(level, factors_sd as f64).0;
                }
            }
            let inputs = &mut ws.decoder.encoded[r * i..(r + 1) * i];
            for (k, level) in self.levels.iter().enumerate() {
                let w = factors[k];
                let c = self.corners(level, coords);
                // The d-linear weights times w, corner bits axis 0 first (as `corner_weight`).
                let mut weights = [0.0f32; 8];
                weights[0] = w as f32;
                for a in 0..d {
                    let t = c.t[a] as f32;
                    for j in (0..1usize << a).rev() {
                        weights[2 * j + 1] = weights[j] * t;
                        weights[2 * j] = weights[j] * (1.0 - t);
                    }
                }
                let at = (r * g + k) * corners;
                let feature = &mut inputs[k * f..(k + 1) * f];
                feature.fill(0.0);
                for (corner, &weight) in weights.iter().enumerate().take(corners) {
                    let row = (level.offset / f + c.entry[corner]) as u32;
                    ws.rows[at + corner] = row;
                    ws.weights[at + corner] = weight;
                    let values = &params[row as usize * f..(row as usize + 1) * f];
                    for (x, &v) in feature.iter_mut().zip(values) {
                        *x += weight * v;
                    }
                }
                inputs[g * f + k] = w as f32;
            }
        }
        self.decoder.forward_with(&params[self.decoder_offset..], &mut ws.decoder, n);
    }

    pub fn forward(&self, ws: &mut GridWorkspace, n: usize) {
        self.forward_with(&self.params, ws, n)
    }

    /// The outputs of the last forward pass.
    pub fn output<'a>(&self, ws: &'a GridWorkspace, n: usize) -> &'a [f32] {
        &ws.decoder.activations.last().expect("a decoder has layers")[..n * self.outputs()]
    }

    /// Where the caller writes dLoss/dOutput (n × O) before [`Self::backward`].
    pub fn output_gradient<'a>(&self, ws: &'a mut GridWorkspace, n: usize) -> &'a mut [f32] {
        &mut ws.decoder.grad_a[..n * self.outputs()]
    }

    /// The backward pass after a forward pass: the decoder's gradient is added to `decoder_grad`,
    /// and `table` receives every (row, corner weight · dLoss/dFeatures) of the tables, in sample,
    /// level and corner order.
    fn backward_into(
        &self,
        params: &[f32],
        ws: &mut GridWorkspace,
        n: usize,
        decoder_grad: &mut [f32],
        table: &mut dyn FnMut(u32, f32, &[f32]),
    ) {
        let (d, f, g, i) = (self.dims(), self.features(), self.levels.len(), self.config.decoder_inputs());
        let corners = 1usize << d;
        self.decoder.backward_to_input(&params[self.decoder_offset..], &mut ws.decoder, n, decoder_grad);
        for r in 0..n {
            let d_inputs = &ws.decoder.grad_a[r * i..(r + 1) * i];
            for k in 0..g {
                let at = (r * g + k) * corners;
                for corner in 0..corners {
                    let weight = ws.weights[at + corner];
                    if weight != 0.0 {
                        table(ws.rows[at + corner], weight, &d_inputs[k * f..(k + 1) * f]);
                    }
                }
            }
        }
    }

    /// Backward pass after [`Self::forward`]: adds every parameter's gradient to `grad`.
    pub fn backward_with(&self, params: &[f32], ws: &mut GridWorkspace, n: usize, grad: &mut [f32]) {
        let f = self.features();
        let (tables, decoder) = grad.split_at_mut(self.decoder_offset);
        self.backward_into(params, ws, n, decoder, &mut |row, weight, d_feature| {
            let at = row as usize * f;
            for (x, &dv) in tables[at..at + f].iter_mut().zip(d_feature) {
                *x += weight * dv;
            }
        });
    }

    pub fn backward(&self, ws: &mut GridWorkspace, n: usize, grad: &mut [f32]) {
        self.backward_with(&self.params, ws, n, grad)
    }

    /// Backward pass for training: the decoder's gradient is added to `decoder_grad`, the tables'
    /// is left as a list in `ws.table_rows` and `ws.table_grads` (a step touches a few rows of
    /// large tables, whose gradient one buffer per worker would mostly hold zeros).
    pub fn backward_sparse(&self, ws: &mut GridWorkspace, n: usize, decoder_grad: &mut [f32]) {
        let (mut rows, mut grads) = (std::mem::take(&mut ws.table_rows), std::mem::take(&mut ws.table_grads));
        rows.clear();
        grads.clear();
        self.backward_into(&self.params, ws, n, decoder_grad, &mut |row, weight, d_feature| {
            rows.push(row);
            grads.extend(d_feature.iter().map(|&dv| weight * dv));
        });
        (ws.table_rows, ws.table_grads) = (rows, grads);
    }

    /// Rows of table parameters (F each) before the decoder's.
    pub fn table_rows(&self) -> usize {
        self.decoder_offset / self.features()
    }

    /// The gradient of Σ_o `d_output`[o]·output[o] for one query (cells: coordinate u per axis and
    /// SD) with respect to u (per axis) and the SD; zero along an axis where u is outside the grid
    /// (it is clamped there).
    pub fn input_gradient(&self, coords: &[f32], sd: f32, d_output: &[f32]) -> (Vec<f64>, f64) {
        let (d, f, g, i) = (self.dims(), self.features(), self.levels.len(), self.config.decoder_inputs());
        let mut ws = self.workspace(1);
        self.set_query_cells(&mut ws, 0, coords, sd);
        self.forward(&mut ws, 1);
        self.output_gradient(&mut ws, 1).copy_from_slice(d_output);
        let mut scratch = vec![0.0f32; self.params.len() - self.decoder_offset];
        self.decoder.backward_to_input(&self.params[self.decoder_offset..], &mut ws.decoder, 1, &mut scratch);
        let din = &ws.decoder.grad_a[..i];
        let (mut d_coords, mut d_sd) = (vec![0.0f64; d], 0.0f64);
        for (k, level) in self.levels.iter().enumerate() {
            let (w, dw) = self.prefilter(level, sd as f64);
            let c = self.corners(level, coords);
            let mut value = [0.0f64; 64];
            let mut slope = [[0.0f64; 64]; 3];
            for corner in 0..1usize << d {
                let (cw, dcw) = Self::corner_weight(d, &c.t, corner);
                let row = &self.params[level.offset + c.entry[corner] * f..level.offset + (c.entry[corner] + 1) * f];
                for (j, &v) in row.iter().enumerate() {
                    value[j] += cw * v as f64;
                    for a in 0..d {
                        slope[a][j] += dcw[a] * v as f64;
                    }
                }
            }
            for j in 0..f {
                let dj = din[k * f + j] as f64;
                d_sd += dj * dw * value[j];
                for a in 0..d {
                    if c.inside[a] {
                        d_coords[a] += dj * w * slope[a][j] / level.spacing;
                    }
                }
            }
            d_sd += din[g * f + k] as f64 * dw;
        }
        (d_coords, d_sd)
    }

    /// The tensors to save: `grid_KK/features` (entries, F) per level, then the decoder's.
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, &[f32])> {
        let f = self.features();
        let mut out: Vec<(String, Vec<usize>, &[f32])> = self
            .levels
            .iter()
            .enumerate()
            .map(|(k, l)| {
                (format!("grid_{k:02}/features"), vec![l.entries, f], &self.params[l.offset..l.offset + l.entries * f])
            })
            .collect();
        out.extend(self.decoder_tensors().into_iter().map(|(name, shape, range)| (name, shape, &self.params[range])));
        out
    }

    /// The decoder's tensors: name, shape and range in `params`.
    fn decoder_tensors(&self) -> Vec<(String, Vec<usize>, std::ops::Range<usize>)> {
        let base = self.decoder_offset;
        let mut out = Vec::new();
        for (l, layer) in self.decoder.layers.iter().enumerate() {
            let fan_in = (layer.bias - layer.weight) / layer.outputs;
            out.push((
                format!("dense_{l:02}/kernel"),
                vec![fan_in, layer.outputs],
                base + layer.weight..base + layer.bias,
            ));
            out.push((
                format!("dense_{l:02}/bias"),
                vec![layer.outputs],
                base + layer.bias..base + layer.bias + layer.outputs,
            ));
        }
        out
    }

    /// Reads every tensor of [`Self::tensors`] from `file`.
    pub fn read_tensors(&mut self, file: &crate::io::tensors::TensorFile) -> Result<()> {
        let f = self.features();
        for (k, l) in self.levels.clone().iter().enumerate() {
            file.read_into(
                &format!("grid_{k:02}/features"),
                &[l.entries, f],
                &mut self.params[l.offset..l.offset + l.entries * f],
            )?;
        }
        for (name, shape, range) in self.decoder_tensors() {
            file.read_into(&name, &shape, &mut self.params[range])?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(hash: Option<u32>, prefilter: f64) -> GridConfig {
        GridConfig {
            representation: KIND.into(),
            encoding: GridEncoding {
                levels: 3,
                features_per_level: 2,
                base_spacing: 1.0,
                log2_hashmap_size: hash,
                prefilter_scale: prefilter,
                init_range: 0.5,
            },
            network: Decoder { hidden_layers: 2, width: 5, output_dimensions: 2, final_activation: "sigmoid".into() },
            optimiser: Optimiser {
                learning_rate: 1e-2,
                batch_size: 8,
                beta2: 0.99,
                epsilon: 1e-15,
                epochs: 1,
                restarts: 0,
                super_sampling: false,
                output_range: [0.05, 0.95],
            },
        }
    }

    /// The decoder's inputs for one query (coordinates in cells, SD in cells).
    fn decoder_inputs(grid: &FeatureGrid, coords: [f32; 3], sd: f32) -> Vec<f32> {
        let mut ws = grid.workspace(1);
        grid.set_query_cells(&mut ws, 0, &coords, sd);
        grid.forward(&mut ws, 1);
        ws.decoder.encoded[..grid.config.decoder_inputs()].to_vec()
    }

    #[test]
    fn geometry_dense_and_hashed() {
        let c = tiny(None, 1.5);
        let levels = c.levels_for(&[5, 4, 9]).unwrap();
        assert_eq!(levels[0].nodes, vec![6, 5, 10]);
        assert_eq!(levels[1].nodes, vec![4, 3, 6]);
        assert_eq!(levels[2].nodes, vec![3, 2, 4]);
        assert!(levels.iter().all(|l| !l.hashed));
        let hashed = tiny(Some(5), 1.5).levels_for(&[5, 4, 9]).unwrap();
        assert!(hashed[0].hashed && hashed[0].entries == 32 && !hashed[2].hashed);
        // Dense entries are C-order node indices.
        assert_eq!(levels[0].entry(&[1, 2, 3]), (5 + 2) * 10 + 3);
        let grid = FeatureGrid::new(&c, &[5, 4, 9], 1).unwrap();
        assert_eq!(grid.parameter_count(), c.parameter_count(&[5, 4, 9]).unwrap());
    }

    /// At σ = 0, a node's own coordinate reads exactly its features (scaled by w = 1).
    #[test]
    fn nodes_are_read_exactly_at_their_coordinates() {
        let grid = FeatureGrid::new(&tiny(None, 1.5), &[5, 4, 9], 3).unwrap();
        let out = decoder_inputs(&grid, [2.0, 3.0, 4.0], 0.0);
        let l0 = &grid.levels[0];
        let e = l0.entry(&[2, 3, 4]);
        assert_eq!(&out[..2], &grid.params[e * 2..e * 2 + 2]);
        // Level 1 (spacing 2): (1, 1.5, 2) in its nodes: the mean of nodes (1, 1, 2) and (1, 2, 2).
        let l1 = &grid.levels[1];
        let a = l1.offset + l1.entry(&[1, 1, 2]) * 2;
        let b = l1.offset + l1.entry(&[1, 2, 2]) * 2;
        let mean = 0.5 * (grid.params[a] + grid.params[b]);
        assert!((out[2] - mean).abs() < 1e-6, "{} vs {mean}", out[2]);
        assert_eq!(&out[6..9], &[1.0, 1.0, 1.0]);
    }

    /// The prefilter: a blur of SD σ scales level k by exp(−½·(c·σ/h_k)²).
    #[test]
    fn blurred_queries_attenuate_the_fine_levels() {
        let grid = FeatureGrid::new(&tiny(None, 1.5), &[5, 4, 9], 3).unwrap();
        let out = decoder_inputs(&grid, [2.0, 1.0, 4.0], 2.0);
        for k in 0..3 {
            let expected = (-0.5 * (1.5 * 2.0 / 2f64.powi(k)).powi(2)).exp();
            assert!((out[6 + k as usize] as f64 - expected).abs() < 1e-6);
        }
        assert!(out[6] < 0.02 && out[8] > 0.5);
    }

    fn loss(grid: &FeatureGrid, params: &[f32], queries: &[([f32; 3], f32)], c: &[f32]) -> f64 {
        let mut ws = grid.workspace(queries.len());
        for (r, (u, sd)) in queries.iter().enumerate() {
            grid.set_query_cells(&mut ws, r, u, *sd);
        }
        grid.forward_with(params, &mut ws, queries.len());
        grid.output(&ws, queries.len()).iter().zip(c).map(|(&y, &k)| y as f64 * k as f64).sum()
    }

    /// The parameter gradient (grid tables and decoder) against central differences, dense and
    /// hashed.
    #[test]
    fn parameter_gradient_matches_finite_differences() {
        for hash in [None, Some(4)] {
            let grid = FeatureGrid::new(&tiny(hash, 1.5), &[5, 4, 9], 7).unwrap();
            let mut rng = Pcg32::new(9, 2);
            let queries: Vec<([f32; 3], f32)> = (0..6)
                .map(|i| {
                    let u = [rng.range(0.0, 4.0) as f32, rng.range(0.0, 3.0) as f32, rng.range(0.0, 8.0) as f32];
                    (u, [0.0, 0.5, 1.0, 2.0, 0.0, 4.0][i])
                })
                .collect();
            let c: Vec<f32> = (0..queries.len() * 2).map(|_| rng.range(-1.0, 1.0) as f32).collect();
            let mut ws = grid.workspace(queries.len());
            for (r, (u, sd)) in queries.iter().enumerate() {
                grid.set_query_cells(&mut ws, r, u, *sd);
            }
            grid.forward(&mut ws, queries.len());
            grid.output_gradient(&mut ws, queries.len()).copy_from_slice(&c);
            let mut grad = vec![0.0f32; grid.parameter_count()];
            grid.backward(&mut ws, queries.len(), &mut grad);
            let h = 1e-2f32;
            let (mut checked, mut nonzero_grid) = (0, 0);
            for i in 0..grid.parameter_count() {
                let mut p = grid.params.clone();
                p[i] += h;
                let plus = loss(&grid, &p, &queries, &c);
                p[i] -= 2.0 * h;
                let minus = loss(&grid, &p, &queries, &c);
                let base = loss(&grid, &grid.params, &queries, &c);
                let (fwd, bwd) = ((plus - base) / h as f64, (base - minus) / h as f64);
                // A ReLU kink within ±h shows as one-sided slopes that disagree; a kink that
                // moves the central difference by up to half that disagreement is skipped too.
                if (fwd - bwd).abs() > 2e-3 * (1.0 + fwd.abs()) {
                    continue;
                }
                let numeric = (plus - minus) / (2.0 * h as f64);
                let analytic = grad[i] as f64;
                assert!(
                    (analytic - numeric).abs() <= 2e-3 * (1.0 + numeric.abs()),
                    "{hash:?}: param {i}: analytic {analytic} vs numeric {numeric}"
                );
                checked += 1;
                if i < grid.decoder_offset && analytic.abs() > 1e-5 {
                    nonzero_grid += 1;
                }
            }
            assert!(checked > grid.parameter_count() * 9 / 10 && nonzero_grid > 20, "{checked} {nonzero_grid}");
        }
    }

    /// Training's list of table rows sums to the exact backward pass's table gradient, and the
    /// decoder's part is the same.
    #[test]
    fn the_sparse_table_gradient_is_the_exact_one() {
        let grid = FeatureGrid::new(&tiny(Some(5), 1.5), &[5, 4, 9], 2).unwrap();
        let queries = [([1.2f32, 0.4, 7.7], 0.0f32), ([3.9, 2.5, 0.1], 1.0), ([2.0, 2.0, 4.0], 4.0)];
        let mut ws = grid.workspace(3);
        for (r, (u, sd)) in queries.iter().enumerate() {
            grid.set_query_cells(&mut ws, r, u, *sd);
        }
        let c = [0.3f32, -0.7, 1.1, 0.2, -0.4, 0.9];
        let mut exact = vec![0.0f32; grid.parameter_count()];
        grid.forward(&mut ws, 3);
        grid.output_gradient(&mut ws, 3).copy_from_slice(&c);
        grid.backward(&mut ws, 3, &mut exact);
        let mut decoder = vec![0.0f32; grid.parameter_count() - grid.decoder_offset];
        grid.forward(&mut ws, 3);
        grid.output_gradient(&mut ws, 3).copy_from_slice(&c);
        grid.backward_sparse(&mut ws, 3, &mut decoder);
        let f = grid.features();
        let mut tables = vec![0.0f32; grid.decoder_offset];
        for (&row, values) in ws.table_rows.iter().zip(ws.table_grads.chunks_exact(f)) {
            for (g, &v) in tables[row as usize * f..(row as usize + 1) * f].iter_mut().zip(values) {
                *g += v;
            }
        }
        assert_eq!(&exact[..grid.decoder_offset], &tables[..]);
        assert_eq!(&exact[grid.decoder_offset..], &decoder[..]);
        assert!(tables.iter().filter(|&&g| g != 0.0).count() > 20);
    }

    /// The input gradient (coordinates and SD) against central differences.
    #[test]
    fn input_gradient_matches_finite_differences() {
        let grid = FeatureGrid::new(&tiny(None, 1.5), &[5, 4, 9], 5).unwrap();
        let mut rng = Pcg32::new(3, 4);
        let mut informative = 0;
        for _ in 0..20 {
            let u = [rng.range(0.1, 3.9) as f32, rng.range(0.1, 2.9) as f32, rng.range(0.1, 7.9) as f32];
            let sd = rng.range(0.2, 3.0) as f32;
            let c = [rng.range(-1.0, 1.0) as f32, rng.range(-1.0, 1.0) as f32];
            let (d_coords, d_sd) = grid.input_gradient(&u, sd, &c);
            let f = |u: [f32; 3], sd: f32| loss(&grid, &grid.params, &[(u, sd)], &c);
            let h = 1e-3f32;
            for a in 0..3 {
                // Skip a query whose ±h step crosses a node plane of some level (a kink).
                if (0..3).any(|k| {
                    let s = 2f32.powi(k);
                    ((u[a] - h) / s).floor() != ((u[a] + h) / s).floor()
                }) {
                    continue;
                }
                let (mut p, mut m) = (u, u);
                p[a] += h;
                m[a] -= h;
                let numeric = (f(p, sd) - f(m, sd)) / (2.0 * h as f64);
                assert!(
                    (d_coords[a] - numeric).abs() <= 1e-2 * (1e-3 + numeric.abs()) + 1e-4,
                    "axis {a}: {} vs {numeric}",
                    d_coords[a]
                );
                informative += (numeric.abs() > 1e-4) as usize;
            }
            let numeric = (f(u, sd + h) - f(u, sd - h)) / (2.0 * h as f64);
            assert!((d_sd - numeric).abs() <= 1e-2 * (1e-3 + numeric.abs()) + 1e-4, "sd: {d_sd} vs {numeric}");
        }
        assert!(informative > 20, "{informative}");
    }

    #[test]
    fn bad_settings_name_their_key_and_the_memory() {
        let mut c = tiny(None, 1.5);
        c.encoding.features_per_level = 0;
        assert!(c.validate().unwrap_err().to_string().contains("encoding.features_per_level"));
        let mut c = tiny(None, 1.5);
        c.representation = "mesh".into();
        assert!(c.validate().unwrap_err().to_string().contains("representation"));
        let mut c = tiny(None, 1.5);
        c.encoding.features_per_level = 64;
        c.encoding.levels = 1;
        let e = FeatureGrid::new(&c, &[4000, 4000, 4000], 1).unwrap_err().to_string();
        assert!(e.contains("GiB") && e.contains("encoding.features_per_level"), "{e}");
    }
}
