//! A trained representation network with what it represents: the grid, the blur levels, the output
//! normalisation; saved as `config.json` + `weights.safetensors`, and queried in parallel batches.

use super::config::RepresentationConfig;
use super::grid::{self, FeatureGrid, GridWorkspace};
use super::network::{Network, Workspace};
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format tag of `config.json`.
pub const FORMAT: &str = "printvol-repnet-1";

/// Samples per parallel task in queries.
const QUERY_CHUNK: usize = 1024;

/// What the network represents (everything in `config.json` besides the network's settings).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// `image` or `volume`.
    pub kind: String,
    /// The grid's shape: (H, W) of an image or (z, y, x) of a volume; positions are normalised by
    /// it, cell centres at (i + 0.5)/n.
    pub shape: Vec<usize>,
    /// Gaussian SD of every level, in cells (pixels or voxels), the same on every axis.
    pub level_sd: Vec<f64>,
    /// Per output channel: the maximum of the training data (mapped to the top of `output_range`).
    pub output_max: Vec<f32>,
    /// Per output channel: its name (`R`, `G`, `B`, `sigma_s`, `sigma_a`, `R.sigma_s`, …).
    pub output_names: Vec<String>,
    /// The file it was trained on and, for volumes, the colour channel(s).
    pub source: String,
    /// A volume whose six faces are 0 by definition (the Gaussian pyramid's border reset): the
    /// model was trained inside them only, and [`super::RepnetStencils`] answers them with 0,
    /// interpolating towards them as the pyramid's stencils do. Absent (false) in older models.
    #[serde(default)]
    pub zero_faces: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    /// `mlp` or `grid`; absent in the files of the MLP written before the grid existed.
    #[serde(default = "default_representation")]
    representation: String,
    parameter_count: usize,
    config: serde_json::Value,
    domain: Domain,
}

fn default_representation() -> String {
    "mlp".into()
}

/// What stores the represented values.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per model; its size does not matter
pub enum Representation {
    /// The thesis's MLP with integrated positional encoding.
    Mlp(Network),
    /// A prefiltered multiresolution feature grid with a small decoder.
    Grid(FeatureGrid),
}

/// One forward and backward pass's buffers, of the model's representation.
#[derive(Debug, Clone)]
pub enum Scratch {
    Mlp(Workspace),
    Grid(GridWorkspace),
}

impl Representation {
    pub fn config(&self) -> RepresentationConfig {
        match self {
            Representation::Mlp(n) => RepresentationConfig::Mlp(n.config.clone()),
            Representation::Grid(g) => RepresentationConfig::Grid(g.config.clone()),
        }
    }

    pub fn kind(&self) -> &'static str {
        match self {
            Representation::Mlp(_) => "mlp",
            Representation::Grid(_) => grid::KIND,
        }
    }

    pub fn params(&self) -> &[f32] {
        match self {
            Representation::Mlp(n) => &n.params,
            Representation::Grid(g) => &g.params,
        }
    }

    pub fn params_mut(&mut self) -> &mut Vec<f32> {
        match self {
            Representation::Mlp(n) => &mut n.params,
            Representation::Grid(g) => &mut g.params,
        }
    }

    pub fn parameter_count(&self) -> usize {
        self.params().len()
    }

    pub fn outputs(&self) -> usize {
        match self {
            Representation::Mlp(n) => n.outputs(),
            Representation::Grid(g) => g.outputs(),
        }
    }

    pub fn workspace(&self, capacity: usize) -> Scratch {
        match self {
            Representation::Mlp(n) => Scratch::Mlp(n.workspace(capacity)),
            Representation::Grid(g) => Scratch::Grid(g.workspace(capacity)),
        }
    }

    /// Sets row `row`'s input: a position normalised to [0, 1] and the SD per axis (normalised).
    pub fn set_query(
        &self,
        scratch: &mut Scratch,
        row: usize,
        position: &[f32],
        sigma: &[f32],
        attenuation: &mut [f32],
    ) {
        match (self, scratch) {
            (Representation::Mlp(n), Scratch::Mlp(ws)) => {
                let e = n.encoding.size();
                n.encoding.attenuation(sigma, attenuation);
                n.encoding.encode(position, attenuation, &mut ws.encoded[row * e..(row + 1) * e]);
            }
            (Representation::Grid(g), Scratch::Grid(ws)) => g.set_query(ws, row, position, sigma),
            _ => unreachable!("a workspace of another representation"),
        }
    }

    /// Forward pass of `n` rows; the outputs are [`Self::output`].
    pub fn forward(&self, scratch: &mut Scratch, n: usize) {
        match (self, scratch) {
            (Representation::Mlp(net), Scratch::Mlp(ws)) => net.forward(ws, n),
            (Representation::Grid(g), Scratch::Grid(ws)) => g.forward(ws, n),
            _ => unreachable!("a workspace of another representation"),
        }
    }

    pub fn output<'a>(&self, scratch: &'a Scratch, n: usize) -> &'a [f32] {
        match scratch {
            Scratch::Mlp(ws) => &ws.activations.last().expect("a network has layers")[..n * self.outputs()],
            Scratch::Grid(ws) => &ws.decoder.activations.last().expect("a decoder has layers")[..n * self.outputs()],
        }
    }

    /// The outputs of the last forward pass and where dLoss/dOutput goes before [`Self::backward`].
    pub fn output_and_gradient<'a>(&self, scratch: &'a mut Scratch, n: usize) -> (&'a [f32], &'a mut [f32]) {
        let o = self.outputs();
        let ws = match scratch {
            Scratch::Mlp(ws) => ws,
            Scratch::Grid(ws) => &mut ws.decoder,
        };
        (&ws.activations.last().expect("a network has layers")[..n * o], &mut ws.grad_a[..n * o])
    }

    /// Backward pass after [`Self::forward`]: adds the parameter gradients to `grad`.
    pub fn backward(&self, scratch: &mut Scratch, n: usize, grad: &mut [f32]) {
        match (self, scratch) {
            (Representation::Mlp(net), Scratch::Mlp(ws)) => net.backward(ws, n, grad),
            (Representation::Grid(g), Scratch::Grid(ws)) => g.backward(ws, n, grad),
            _ => unreachable!("a workspace of another representation"),
        }
    }

    /// The parameters whose gradient training accumulates densely, per worker: all of the MLP's,
    /// the grid's decoder (its tables' gradient comes as a list: [`Self::backward_training`]).
    pub fn dense_parameters(&self) -> std::ops::Range<usize> {
        match self {
            Representation::Mlp(n) => 0..n.params.len(),
            Representation::Grid(g) => g.decoder_offset..g.params.len(),
        }
    }

    /// Backward pass for training: the gradient of [`Self::dense_parameters`] is added to
    /// `dense_grad`; a grid's table gradient is left in its workspace's list.
    pub fn backward_training(&self, scratch: &mut Scratch, n: usize, dense_grad: &mut [f32]) {
        match (self, scratch) {
            (Representation::Mlp(net), Scratch::Mlp(ws)) => net.backward(ws, n, dense_grad),
            (Representation::Grid(g), Scratch::Grid(ws)) => g.backward_sparse(ws, n, dense_grad),
            _ => unreachable!("a workspace of another representation"),
        }
    }

    /// The scratch size of [`Self::set_query`]'s attenuation buffer.
    fn attenuation_len(&self, dims: usize) -> usize {
        match self {
            Representation::Mlp(n) => dims * n.config.posenc_size,
            Representation::Grid(_) => 0,
        }
    }
}

/// A representation and its domain.
#[derive(Debug, Clone)]
pub struct Model {
    pub representation: Representation,
    pub domain: Domain,
}

fn weight_name(layer: usize, part: &str) -> String {
    format!("dense_{layer:02}/{part}")
}

impl Model {
    pub fn new(config: &RepresentationConfig, domain: Domain, seed: u64) -> Result<Model> {
        config.validate()?;
        let dims = domain.shape.len();
        if !(dims == 2 || dims == 3) || domain.shape.contains(&0) {
            return Err(Error::invalid(format!("grid shape {:?} must be 2D or 3D and not empty", domain.shape)));
        }
        if let RepresentationConfig::Mlp(c) = config
            && let Some(d) = c.input_dimensions
            && d != dims
        {
            return Err(Error::invalid(format!(
                "config key `input_dimensions` is {d} but the data is {dims}-dimensional"
            )));
        }
        if domain.output_max.len() != config.output_dimensions() {
            let key = if let RepresentationConfig::Grid(_) = config {
                "network.output_dimensions"
            } else {
                "output_dimensions"
            };
            return Err(Error::invalid(format!(
                "config key `{key}` is {} but the data has {} channels",
                config.output_dimensions(),
                domain.output_max.len()
            )));
        }
        let representation = match config {
            RepresentationConfig::Mlp(config) => Representation::Mlp(Network::new(config, dims, seed)),
            RepresentationConfig::Grid(g) => Representation::Grid(FeatureGrid::new(g, &domain.shape, seed)?),
        };
        Ok(Model { representation, domain })
    }

    pub fn dims(&self) -> usize {
        self.domain.shape.len()
    }

    pub fn outputs(&self) -> usize {
        self.representation.outputs()
    }

    pub fn levels(&self) -> usize {
        self.domain.level_sd.len()
    }

    /// The settings the model was trained with.
    pub fn training(&self) -> crate::repnet::config::TrainingSettings {
        self.representation.config().training()
    }

    /// The SD of `level` per axis in normalised units.
    pub fn level_sigma(&self, level: usize) -> Vec<f32> {
        let sd = self.domain.level_sd[level];
        self.domain.shape.iter().map(|&n| (sd / n as f64) as f32).collect()
    }

    /// Maps data values to the network's range: [0, max] → `output_range`.
    pub fn normalise(&self, channel: usize, value: f32) -> f32 {
        let [lo, hi] = self.output_range();
        let max = self.domain.output_max[channel];
        if max > 0.0 { lo + (hi - lo) * value / max } else { lo }
    }

    /// The inverse of [`Self::normalise`] (0 for a channel whose maximum is 0).
    pub fn denormalise(&self, channel: usize, value: f32) -> f32 {
        let [lo, hi] = self.output_range();
        let max = self.domain.output_max[channel];
        if max > 0.0 { (value - lo) / (hi - lo) * max } else { 0.0 }
    }

    /// Network outputs (normalised) for N positions (N × d, normalised to [0, 1]) and SDs
    /// (N × d, or one d-vector for all), batched and in parallel.
    pub fn query_normalised(&self, positions: &[f32], sigma: &[f32]) -> Vec<f32> {
        let d = self.dims();
        let o = self.outputs();
        assert_eq!(positions.len() % d, 0, "query: positions must be N × {d}");
        let n = positions.len() / d;
        let per_sample = sigma.len() == n * d && n != 1;
        assert!(per_sample || sigma.len() == d, "query: sigma must be N × {d} or {d}");
        let mut out = vec![0.0f32; n * o];
        let rep = &self.representation;
        positions.par_chunks(QUERY_CHUNK * d).zip(out.par_chunks_mut(QUERY_CHUNK * o)).enumerate().for_each_init(
            || (rep.workspace(QUERY_CHUNK), vec![0.0f32; rep.attenuation_len(d)]),
            |(ws, att), (chunk, (pos, out))| {
                let m = pos.len() / d;
                for i in 0..m {
                    let s = if per_sample {
                        let k = (chunk * QUERY_CHUNK + i) * d;
                        &sigma[k..k + d]
                    } else {
                        sigma
                    };
                    rep.set_query(ws, i, &pos[i * d..(i + 1) * d], s, att);
                }
                rep.forward(ws, m);
                out.copy_from_slice(rep.output(ws, m));
            },
        );
        out
    }

    /// De-normalised values (N × O) at N positions (N × d, normalised) for SDs per axis in
    /// normalised units (N × d, or one d-vector for all).
    pub fn query_flat(&self, positions: &[f32], sigma: &[f32]) -> Vec<f32> {
        let o = self.outputs();
        let mut out = self.query_normalised(positions, sigma);
        for row in out.chunks_exact_mut(o) {
            for (c, v) in row.iter_mut().enumerate() {
                *v = self.denormalise(c, *v);
            }
        }
        out
    }

    /// (σs, σa) at normalised 3D (z, y, x) positions for one SD per axis (normalised units).
    pub fn query(&self, positions: &[[f32; 3]], sigma: [f32; 3]) -> Vec<[f32; 2]> {
        assert_eq!(self.dims(), 3, "query: the model is not a volume");
        assert_eq!(self.outputs(), 2, "query: the model does not have 2 outputs; use query_flat");
        let flat: Vec<f32> = positions.iter().flatten().copied().collect();
        self.query_flat(&flat, &sigma).chunks_exact(2).map(|c| [c[0], c[1]]).collect()
    }

    /// De-normalised values at the centres of the given cells (N × d integer indices) of `level`.
    pub fn query_cells(&self, cells: &[i64], level: usize) -> Vec<f32> {
        let shape = &self.domain.shape;
        let d = shape.len();
        let positions: Vec<f32> =
            cells.iter().enumerate().map(|(k, &i)| ((i as f64 + 0.5) / shape[k % d] as f64) as f32).collect();
        self.query_flat(&positions, &self.level_sigma(level))
    }

    /// The whole grid at `level`, C order, O values per cell.
    pub fn render(&self, level: usize) -> Vec<f32> {
        let shape = &self.domain.shape;
        let d = shape.len();
        let total: usize = shape.iter().product();
        let mut positions = Vec::with_capacity(total * d);
        for flat in 0..total {
            let mut rest = flat;
            let mut idx = vec![0usize; d];
            for a in (0..d).rev() {
                idx[a] = rest % shape[a];
                rest /= shape[a];
            }
            for a in 0..d {
                positions.push(((idx[a] as f64 + 0.5) / shape[a] as f64) as f32);
            }
        }
        self.query_flat(&positions, &self.level_sigma(level))
    }

    /// The output normalisation's interval.
    fn output_range(&self) -> [f32; 2] {
        match &self.representation {
            Representation::Mlp(n) => n.config.output_range,
            Representation::Grid(g) => g.config.optimiser.output_range,
        }
    }

    /// Writes `dir/config.json` and `dir/weights.safetensors` (each atomically).
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let tensors: Vec<(String, Vec<usize>, &[f32])> = match &self.representation {
            Representation::Mlp(net) => net
                .layers
                .iter()
                .enumerate()
                .flat_map(|(l, layer)| {
                    let fan_in = (layer.bias - layer.weight) / layer.outputs;
                    [
                        (weight_name(l, "kernel"), vec![fan_in, layer.outputs], &net.params[layer.weight..layer.bias]),
                        (
                            weight_name(l, "bias"),
                            vec![layer.outputs],
                            &net.params[layer.bias..layer.bias + layer.outputs],
                        ),
                    ]
                })
                .collect(),
            Representation::Grid(g) => g.tensors(),
        };
        crate::io::tensors::write_f32_tensors(&dir.join("weights.safetensors"), &tensors, &[("format", FORMAT)])?;
        let file = ModelFile {
            format: FORMAT.into(),
            representation: self.representation.kind().into(),
            parameter_count: self.representation.parameter_count(),
            config: self.representation.config().to_value(),
            domain: self.domain.clone(),
        };
        crate::io::json::write_json(&dir.join("config.json"), &file)
    }

    /// Reads a model written by [`Self::save`]; errors name the file, and a folder of another kind
    /// (an appearance network's, say) is named as what it is.
    pub fn load(dir: &Path) -> Result<Model> {
        let config_path = dir.join("config.json");
        if !config_path.exists() {
            return Err(Error::format(dir, "not a representation model: it has no config.json"));
        }
        let value: serde_json::Value = crate::io::json::read_json(&config_path)?;
        let format = value.get("format").and_then(|f| f.as_str()).map(str::to_owned);
        if format.as_deref() != Some(FORMAT) {
            let found = match (&format, value.get("architecture").and_then(|a| a.as_str())) {
                (_, Some(arch)) => format!("an appearance network (RPNN) model, architecture {arch:?}"),
                (Some(f), None) => format!("a file of format {f:?}"),
                (None, None) => "a config.json without a format".to_string(),
            };
            return Err(Error::format(
                &config_path,
                format!("needs a representation model ({FORMAT:?}, train-repnet's output); this folder holds {found}"),
            ));
        }
        let file: ModelFile = serde_json::from_value(value).map_err(|e| Error::format(&config_path, e.to_string()))?;
        let config =
            RepresentationConfig::from_value(file.config).map_err(|e| Error::format(&config_path, e.to_string()))?;
        if config.kind() != file.representation {
            return Err(Error::format(
                &config_path,
                format!("representation is {:?} but its config is a {}'s", file.representation, config.kind()),
            ));
        }
        config.validate().map_err(|e| Error::format(&config_path, e.to_string()))?;
        if file.domain.level_sd.is_empty() {
            return Err(Error::format(&config_path, "domain.level_sd is empty"));
        }
        let mut model = Model::new(&config, file.domain, 0).map_err(|e| Error::format(&config_path, e.to_string()))?;
        let weights = dir.join("weights.safetensors");
        let tensors = crate::io::tensors::TensorFile::open(&weights)?;
        match &mut model.representation {
            Representation::Mlp(net) => {
                for (l, layer) in net.layers.clone().iter().enumerate() {
                    let fan_in = (layer.bias - layer.weight) / layer.outputs;
                    tensors.read_into(
                        &weight_name(l, "kernel"),
                        &[fan_in, layer.outputs],
                        &mut net.params[layer.weight..layer.bias],
                    )?;
                    tensors.read_into(
                        &weight_name(l, "bias"),
                        &[layer.outputs],
                        &mut net.params[layer.bias..layer.bias + layer.outputs],
                    )?;
                }
            }
            Representation::Grid(g) => g.read_tensors(&tensors)?,
        }
        if model.representation.params().iter().any(|v| !v.is_finite()) {
            return Err(Error::format(&weights, "weights are not all finite"));
        }
        Ok(model)
    }
}
