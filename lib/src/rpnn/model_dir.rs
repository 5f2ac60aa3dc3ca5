//! The model folder: `config.json` (what the model is, trained or not) and `weights.safetensors`
//! (the 15 tensors `W1 b1 W2 b2 A P p Q q D1 d1 D2 d2 D3 d3`, float32, kernels (in, out) — the
//! reference's names and order, docs/rpnn.md §4.2, so that its published Keras weights can be
//! converted by a script).

use super::{M34, PARAMETERS, TENSOR_NAMES};
use crate::io::tensors::{TensorFile, write_f32_tensors};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const CONFIG_FILE: &str = "config.json";
pub const WEIGHTS_FILE: &str = "weights.safetensors";
/// The `architecture` of an m34 model.
pub const ARCHITECTURE: &str = "m34";

/// `config.json` of a model folder. Fields other tools add (training settings, logs) are kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Always "m34" (`3d_radial_symmetry_4_level_shared`).
    pub architecture: String,
    pub name: String,
    /// False for an initialised but untrained model, whose predictions mean nothing.
    pub trained: bool,
    pub parameters: usize,
    #[serde(default)]
    pub description: String,
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl ModelConfig {
    /// The config of an untrained model made by [`M34::init`] with `seed`.
    pub fn untrained(seed: u64) -> Self {
        let mut extra = serde_json::Map::new();
        extra.insert("reference_id".into(), "3d_radial_symmetry_4_level_shared".into());
        extra.insert(
            "initialisation".into(),
            serde_json::json!({"kernels": "TruncatedNormal(0, 0.006) truncated at ±2σ", "biases": "zeros",
                               "rng": "printvol::rng::Pcg32, keyed by seed and layer", "seed": seed}),
        );
        extra.insert("patch_size_zyx".into(), serde_json::json!([9, 3, 6]));
        extra.insert("levels".into(), serde_json::json!(9));
        extra.insert("stencil_channels".into(), serde_json::json!(["scattering", "absorption"]));
        extra.insert("input_multiplier".into(), "k/128 per level, k = 2^level".into());
        extra.insert("tensors".into(), serde_json::json!(TENSOR_NAMES));
        ModelConfig {
            architecture: ARCHITECTURE.into(),
            name: format!("m34-untrained-seed{seed}"),
            trained: false,
            parameters: PARAMETERS,
            description: "UNTRAINED: the reference initialisation only, so that the pipeline can run before a \
                          trained model exists; its predictions are meaningless"
                .into(),
            extra,
        }
    }
}

/// Writes `dir/weights.safetensors` then `dir/config.json`, each atomically (`dir` is created).
pub fn save_model(dir: &Path, model: &M34, config: &ModelConfig) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let tensors: Vec<(String, Vec<usize>, &[f32])> =
        model.tensors().into_iter().map(|(name, shape, values)| (name.to_string(), shape, values)).collect();
    write_f32_tensors(&dir.join(WEIGHTS_FILE), &tensors, &[("architecture", ARCHITECTURE)])?;
    crate::io::json::write_json(&dir.join(CONFIG_FILE), config)
}

/// Reads a model folder; errors name the file and the tensor.
pub fn load_model(dir: &Path) -> Result<(M34, ModelConfig)> {
    let config_path = dir.join(CONFIG_FILE);
    let config: ModelConfig = crate::io::json::read_json(&config_path)?;
    if config.architecture != ARCHITECTURE {
        return Err(Error::format(
            &config_path,
            format!("architecture is {:?}; this tool runs {ARCHITECTURE:?}", config.architecture),
        ));
    }
    let weights = dir.join(WEIGHTS_FILE);
    let file = TensorFile::open(&weights)?;
    for name in file.names()? {
        if !TENSOR_NAMES.contains(&name.as_str()) {
            return Err(Error::format(&weights, format!("unexpected tensor {name:?}; m34 has {TENSOR_NAMES:?}")));
        }
    }
    let mut model = M34::zeros();
    for (name, shape, values) in model.tensors_mut() {
        file.read_into(name, &shape, values)?;
    }
    Ok((model, config))
}
