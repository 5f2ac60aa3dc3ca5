//! The representation network's JSON configuration: the thesis's keys (Appendix A.2, Table A.1)
//! plus ours, with validation and the exact parameter count.
//!
//! # How the thesis's keys give its parameter counts
//!
//! With E = d + 2·d·`posenc_size` encoded inputs (d = 2 for images, 3 for volumes: the raw position,
//! then sin and cos of every axis at each of the `posenc_size` frequencies), the network is
//!
//! - `layer_depth` dense ReLU layers of `layer_width` (with biases); the first reads the E encoded
//!   inputs; after layer i (1-based) with i a multiple of `skip_connection` and i < `layer_depth`
//!   the encoded input is concatenated to the layer's output, so layer i + 1 reads
//!   `layer_width` + E values;
//! - `layer_depth_2` dense ReLU layers of `layer_width_2` (no skips);
//! - the output layer of `output_dimensions` with `final_activation`.
//!
//! The thesis's "Hidden layers 8+1" is `layer_depth` 8 + `layer_depth_2` 1, with `skip_connection`
//! 4. This reproduces every count of the thesis exactly: 23,683 (Table 5.1: d 2, L 16, 8 × 48,
//! 1 × 16, 3 outputs), 61,763 (Tables 5.2, 5.5: d 2, L 16, 12 × 64, 1 × 48, 3 outputs), 161,730
//! (Table 5.6: d 3, L 24, 8 × 128, 1 × 64, 2 outputs) and 2,367,234 (Table 5.8: d 3, L 64, 8 × 512,
//! 1 × 256, 2 outputs). The attenuation of Eq. 2.2 adds no inputs (it scales the sin/cos features).

use super::grid::GridConfig;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

fn default_skip() -> usize {
    4
}
pub(super) fn default_final() -> String {
    "sigmoid".into()
}
fn default_log() -> String {
    "No log".into()
}
pub(super) fn default_epochs() -> usize {
    15
}
pub(super) fn default_range() -> [f32; 2] {
    [0.05, 0.95]
}

/// One representation network's settings (thesis Table A.1 keys first, then ours).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The number of frequencies of the positional encoding (L of Eq. 2.1).
    pub posenc_size: usize,
    /// The spacing s of the frequencies: ω_j = s^j, j = 0…L−1.
    pub posenc_scale: f64,
    /// Hidden layers of the first block.
    pub layer_depth: usize,
    /// Width of the first block.
    pub layer_width: usize,
    /// The encoded input is concatenated to the output of every `skip_connection`-th layer of the
    /// first block (not after its last); 0 disables the skips.
    #[serde(default = "default_skip")]
    pub skip_connection: usize,
    /// Hidden layers of the second block.
    pub layer_depth_2: usize,
    /// Width of the second block.
    pub layer_width_2: usize,
    /// Outputs: 3 for an RGB image, 2 for (σs, σa), 6 for all three colour channels of a volume.
    pub output_dimensions: usize,
    pub batch_size: usize,
    /// The initial (maximal) learning rate of the cosine schedule; it decays to 1/100 of it.
    pub learning_rate: f64,
    /// `sigmoid`, `linear` (or `none`) or `relu`.
    #[serde(default = "default_final")]
    pub final_activation: String,
    /// The thesis's TensorBoard log path; accepted and ignored (we write `log.jsonl`).
    #[serde(default = "default_log")]
    pub log: String,

    // ---- ours ----
    /// 2 (image) or 3 (volume).
    #[serde(default)]
    pub input_dimensions: Option<usize>,
    /// Epochs when the command line does not say.
    #[serde(default = "default_epochs")]
    pub epochs: usize,
    /// Warm restarts of the cosine schedule: the schedule is split into `restarts` + 1 equal cycles.
    #[serde(default)]
    pub restarts: usize,
    /// Super-sampling of the finest level: 2^d extra samples per cell near its corners (§3.1.3).
    #[serde(default)]
    pub super_sampling: bool,
    /// The interval the outputs are mapped to from [0, max] (§3.1.3).
    #[serde(default = "default_range")]
    pub output_range: [f32; 2],
}

/// The output layer's activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Sigmoid,
    Linear,
    Relu,
}

impl Config {
    /// Reads and validates a configuration file; errors name the file.
    pub fn read(path: &Path) -> Result<Config> {
        let config: Config = crate::io::json::read_json(path)?;
        config.validate().map_err(|e| Error::format(path, e.to_string()))?;
        Ok(config)
    }

    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: &str| Err(Error::invalid(format!("config key `{key}`: {why}")));
        if self.posenc_size > 256 {
            return bad("posenc_size", "must be at most 256");
        }
        if !(self.posenc_scale.is_finite() && self.posenc_scale > 0.0) {
            return bad("posenc_scale", "must be a positive number");
        }
        if self.layer_depth == 0 || self.layer_depth > 64 {
            return bad("layer_depth", "must be 1…64");
        }
        if self.layer_width == 0 || self.layer_width > 8192 {
            return bad("layer_width", "must be 1…8192");
        }
        if self.layer_depth_2 > 64 {
            return bad("layer_depth_2", "must be 0…64");
        }
        if self.layer_depth_2 > 0 && (self.layer_width_2 == 0 || self.layer_width_2 > 8192) {
            return bad("layer_width_2", "must be 1…8192");
        }
        if self.output_dimensions == 0 || self.output_dimensions > 64 {
            return bad("output_dimensions", "must be 1…64");
        }
        if self.batch_size == 0 || self.batch_size > 1 << 20 {
            return bad("batch_size", "must be 1…1048576");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", "must be a positive number");
        }
        if self.activation().is_none() {
            return bad("final_activation", "must be sigmoid, linear, none or relu");
        }
        if let Some(d) = self.input_dimensions
            && !(d == 2 || d == 3)
        {
            return bad("input_dimensions", "must be 2 or 3");
        }
        let [lo, hi] = self.output_range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return bad("output_range", "must be [low, high] with low < high");
        }
        self.check_size()
    }

    /// Most trainable parameters a configuration may have (the thesis's largest has 2.4 M).
    pub const MAX_PARAMETERS: u128 = 1 << 28;

    /// Bytes of training state per parameter: the value, its gradient and Adam's two moments (f32).
    pub const BYTES_PER_PARAMETER: u128 = 16;

    /// The parameters (checked arithmetic, for the larger of 2 and 3 input dimensions) against
    /// [`Self::MAX_PARAMETERS`], and their training state and one batch's activations against
    /// [`crate::limits::check_bytes`]; the error names the keys that make the network large.
    fn check_size(&self) -> Result<()> {
        let dims = self.input_dimensions.unwrap_or(3) as u128;
        let (l, w, d) = (self.posenc_size as u128, self.layer_width as u128, self.layer_depth as u128);
        let (w2, d2, out) = (self.layer_width_2 as u128, self.layer_depth_2 as u128, self.output_dimensions as u128);
        let size = || -> Option<(u128, u128)> {
            let e = dims.checked_mul(l.checked_mul(2)?.checked_add(1)?)?;
            // First layer, the rest of the first block (each may also read the encoded input), the
            // second block, the output layer; each with biases.
            let first = e.checked_add(1)?.checked_mul(w)?;
            let block = d.checked_sub(1)?.checked_mul(w.checked_add(e)?.checked_add(1)?.checked_mul(w)?)?;
            let last = if d2 > 0 { w2 } else { w };
            let second = if d2 > 0 {
                w.checked_add(1)?
                    .checked_mul(w2)?
                    .checked_add(d2.checked_sub(1)?.checked_mul(w2.checked_add(1)?.checked_mul(w2)?)?)?
            } else {
                0
            };
            let output = last.checked_add(1)?.checked_mul(out)?;
            let params = first.checked_add(block)?.checked_add(second)?.checked_add(output)?;
            // Activations of one batch, forward and backward.
            let widths = d.checked_mul(w.checked_add(e)?)?.checked_add(d2.checked_mul(w2)?)?.checked_add(out)?;
            let activations = (self.batch_size as u128).checked_mul(widths)?.checked_mul(8)?;
            Some((params, params.checked_mul(Self::BYTES_PER_PARAMETER)?.checked_add(activations)?))
        };
        let keys = "`layer_depth`, `layer_width` (and `layer_depth_2`, `layer_width_2`, `posenc_size`)";
        let shape = format!(
            "layer_depth {} × layer_width {} + layer_depth_2 {} × layer_width_2 {}",
            self.layer_depth, self.layer_width, self.layer_depth_2, self.layer_width_2
        );
        let Some((params, bytes)) = size() else {
            return Err(Error::invalid(format!("config keys {keys}: {shape}: the parameter count overflows")));
        };
        if params > Self::MAX_PARAMETERS {
            return Err(Error::invalid(format!(
                "config keys {keys}: {shape} gives about {params} parameters, more than {}",
                Self::MAX_PARAMETERS
            )));
        }
        crate::limits::check_bytes(&format!("config keys {keys}: {shape} ({params} parameters) for training"), bytes)
    }

    pub fn activation(&self) -> Option<Activation> {
        match self.final_activation.to_ascii_lowercase().as_str() {
            "sigmoid" => Some(Activation::Sigmoid),
            "linear" | "none" | "identity" => Some(Activation::Linear),
            "relu" => Some(Activation::Relu),
            _ => None,
        }
    }

    /// Encoded inputs for `dims` input dimensions: d + 2·d·L.
    pub fn encoded_size(&self, dims: usize) -> usize {
        dims * (1 + 2 * self.posenc_size)
    }

    /// Input dimensions: the configured ones or, for a config that does not say, `default`.
    pub fn dims_or(&self, default: usize) -> usize {
        self.input_dimensions.unwrap_or(default)
    }

    /// Whether the encoded input is concatenated to the output of first-block layer `i` (1-based).
    pub fn skip_after(&self, i: usize) -> bool {
        self.skip_connection > 0 && i.is_multiple_of(self.skip_connection) && i < self.layer_depth
    }

    /// (inputs from the previous layer, whether the encoded input is appended, outputs) per layer.
    pub fn layer_shapes(&self, dims: usize) -> Vec<(usize, bool, usize)> {
        let e = self.encoded_size(dims);
        let mut shapes = vec![(e, false, self.layer_width)];
        for i in 1..self.layer_depth {
            shapes.push((self.layer_width, self.skip_after(i), self.layer_width));
        }
        let mut last = self.layer_width;
        for _ in 0..self.layer_depth_2 {
            shapes.push((last, false, self.layer_width_2));
            last = self.layer_width_2;
        }
        shapes.push((last, false, self.output_dimensions));
        shapes
    }

    /// Trainable parameters (weights and biases) for `dims` input dimensions.
    pub fn parameter_count(&self, dims: usize) -> usize {
        let e = self.encoded_size(dims);
        self.layer_shapes(dims).iter().map(|&(i, skip, o)| (i + if skip { e } else { 0 }) * o + o).sum()
    }
}

/// Either representation's settings, as a config file gives them: a file with
/// `"representation": "grid"` is a [`GridConfig`]; any other (the thesis's keys, optionally with
/// `"representation": "mlp"`) is the thesis's MLP.
#[derive(Debug, Clone, PartialEq)]
pub enum RepresentationConfig {
    Mlp(Config),
    Grid(GridConfig),
}

/// The settings the training loop needs, whichever the representation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainingSettings {
    pub batch_size: usize,
    pub learning_rate: f64,
    pub restarts: usize,
    pub super_sampling: bool,
    pub epochs: usize,
    pub output_range: [f32; 2],
    /// Adam's β2 and ε.
    pub beta2: f64,
    pub epsilon: f64,
}

impl RepresentationConfig {
    /// `mlp` or `grid`.
    pub fn kind(&self) -> &'static str {
        match self {
            RepresentationConfig::Mlp(_) => "mlp",
            RepresentationConfig::Grid(_) => super::grid::KIND,
        }
    }

    /// Reads and validates a configuration file of either kind; errors name the file and the key.
    pub fn read(path: &Path) -> Result<RepresentationConfig> {
        let value: serde_json::Value = crate::io::json::read_json(path)?;
        let config = Self::from_value(value).map_err(|e| Error::format(path, e.to_string()))?;
        config.validate().map_err(|e| Error::format(path, e.to_string()))?;
        Ok(config)
    }

    /// Parses either kind (not validated).
    pub fn from_value(mut value: serde_json::Value) -> Result<RepresentationConfig> {
        let kind = value.get("representation").map(|k| k.as_str().map(str::to_owned));
        let parse_error = |e: serde_json::Error| Error::invalid(e.to_string());
        match kind {
            Some(Some(k)) if k == super::grid::KIND => {
                Ok(RepresentationConfig::Grid(serde_json::from_value(value).map_err(parse_error)?))
            }
            None => Ok(RepresentationConfig::Mlp(serde_json::from_value(value).map_err(parse_error)?)),
            Some(Some(k)) if k == "mlp" => {
                value.as_object_mut().expect("has a key").remove("representation");
                Ok(RepresentationConfig::Mlp(serde_json::from_value(value).map_err(parse_error)?))
            }
            Some(k) => Err(Error::invalid(format!(
                "config key `representation`: {} is not a representation: `mlp` (the thesis's network) or `grid`",
                k.map_or("a non-string".to_string(), |k| format!("{k:?}"))
            ))),
        }
    }

    /// The file's JSON (the MLP's without a `representation` key, as the thesis wrote it).
    pub fn to_value(&self) -> serde_json::Value {
        match self {
            RepresentationConfig::Mlp(c) => serde_json::to_value(c),
            RepresentationConfig::Grid(g) => serde_json::to_value(g),
        }
        .expect("configs serialise")
    }

    pub fn validate(&self) -> Result<()> {
        match self {
            RepresentationConfig::Mlp(c) => c.validate(),
            RepresentationConfig::Grid(g) => g.validate(),
        }
    }

    pub fn training(&self) -> TrainingSettings {
        match self {
            RepresentationConfig::Mlp(c) => TrainingSettings {
                batch_size: c.batch_size,
                learning_rate: c.learning_rate,
                restarts: c.restarts,
                super_sampling: c.super_sampling,
                epochs: c.epochs,
                output_range: c.output_range,
                beta2: crate::nn::adam::BETA2,
                epsilon: crate::nn::adam::EPSILON,
            },
            RepresentationConfig::Grid(g) => {
                let o = &g.optimiser;
                TrainingSettings {
                    batch_size: o.batch_size,
                    learning_rate: o.learning_rate,
                    restarts: o.restarts,
                    super_sampling: o.super_sampling,
                    epochs: o.epochs,
                    output_range: o.output_range,
                    beta2: o.beta2,
                    epsilon: o.epsilon,
                }
            }
        }
    }

    /// Overrides the batch size and the learning rate (command-line flags).
    pub fn set_optimiser(&mut self, batch_size: Option<usize>, learning_rate: Option<f64>) {
        let (b, lr) = match self {
            RepresentationConfig::Mlp(c) => (&mut c.batch_size, &mut c.learning_rate),
            RepresentationConfig::Grid(g) => (&mut g.optimiser.batch_size, &mut g.optimiser.learning_rate),
        };
        if let Some(v) = batch_size {
            *b = v;
        }
        if let Some(v) = learning_rate {
            *lr = v;
        }
    }

    /// The outputs the config declares.
    pub fn output_dimensions(&self) -> usize {
        match self {
            RepresentationConfig::Mlp(c) => c.output_dimensions,
            RepresentationConfig::Grid(g) => g.network.output_dimensions,
        }
    }
}

impl From<Config> for RepresentationConfig {
    fn from(c: Config) -> Self {
        RepresentationConfig::Mlp(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn thesis(l: usize, s: f64, depth: usize, w: usize, w2: usize, out: usize, dims: usize) -> Config {
        Config {
            posenc_size: l,
            posenc_scale: s,
            layer_depth: depth,
            layer_width: w,
            skip_connection: 4,
            layer_depth_2: 1,
            layer_width_2: w2,
            output_dimensions: out,
            batch_size: 64,
            learning_rate: 5e-5,
            final_activation: "sigmoid".into(),
            log: "No log".into(),
            input_dimensions: Some(dims),
            epochs: 500,
            restarts: 0,
            super_sampling: false,
            output_range: [0.05, 0.95],
        }
    }

    #[test]
    fn the_thesis_parameter_counts() {
        assert_eq!(thesis(16, 2.0, 8, 48, 16, 3, 2).parameter_count(2), 23_683);
        assert_eq!(thesis(16, 1.75, 12, 64, 48, 3, 2).parameter_count(2), 61_763);
        assert_eq!(thesis(24, 1.2, 8, 128, 64, 2, 3).parameter_count(3), 161_730);
        assert_eq!(thesis(64, 1.15, 8, 512, 256, 2, 3).parameter_count(3), 2_367_234);
    }

    #[test]
    fn skips_inside_the_first_block_only() {
        let c = thesis(16, 1.75, 12, 64, 48, 3, 2);
        let skips: Vec<usize> = (1..=12).filter(|&i| c.skip_after(i)).collect();
        assert_eq!(skips, vec![4, 8]);
        let c8 = thesis(16, 2.0, 8, 48, 16, 3, 2);
        assert_eq!((1..=8).filter(|&i| c8.skip_after(i)).collect::<Vec<_>>(), vec![4]);
    }

    #[test]
    fn bad_values_name_their_key() {
        let mut c = thesis(16, 2.0, 8, 48, 16, 3, 2);
        c.final_activation = "tanhh".into();
        assert!(c.validate().unwrap_err().to_string().contains("final_activation"));
        let mut c = thesis(16, 2.0, 8, 48, 16, 3, 2);
        c.batch_size = 0;
        assert!(c.validate().unwrap_err().to_string().contains("batch_size"));
        let mut c = thesis(16, 2.0, 8, 48, 16, 3, 2);
        c.learning_rate = -1.0;
        assert!(c.validate().unwrap_err().to_string().contains("learning_rate"));
    }

    #[test]
    fn a_network_too_large_to_allocate_is_refused_at_validation() {
        let mut c = thesis(64, 1.15, 64, 8192, 256, 2, 3);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("layer_width") && e.contains("layer_depth") && e.contains("parameters"), "{e}");
        c.layer_depth = 8;
        c.layer_width = 512;
        c.validate().unwrap();
        // The bound is no looser than the exact count.
        let exact = c.parameter_count(3) as u128;
        assert!(exact <= Config::MAX_PARAMETERS);
    }
}
