//! A training run's checkpoint, `MODEL_DIR/checkpoint/`: the weights after the latest epoch (a
//! model folder of its own, usable as `--init`), Adam's moments (`optimiser.safetensors`, tensors
//! `m` and `v`) and `state.json` ([`CheckpointState`]: the epoch reached, Adam's step count, the
//! best epoch, the settings and the identity of the training data). `train-rpnn --resume` reads it
//! and continues to exactly the weights one longer run would have reached.
//!
//! The folder is replaced whole: written as `checkpoint.new/`, then renamed over the old one (kept
//! as `checkpoint.old/` for the moment between the two renames), so an interrupted run leaves one
//! complete checkpoint.

use super::train::{Progress, TrainOptions};
use super::{M34, ModelConfig, load_model, save_model};
use crate::io::json::{read_json, write_json};
use crate::io::tensors::{TensorFile, write_f32_tensors};
use crate::nn::adam::Adam;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const CHECKPOINT_DIR: &str = "checkpoint";
pub const OPTIMISER_FILE: &str = "optimiser.safetensors";
pub const STATE_FILE: &str = "state.json";

/// What a checkpoint's run was trained on: checked on resume, so a run continues only on the
/// data it started with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DataIdentity {
    pub sets: Vec<PathBuf>,
    pub stencil_source: String,
    pub validation_fraction: f64,
    pub volumes: usize,
    pub voxels: usize,
    /// [`super::dataset::Dataset::fingerprint`].
    pub fingerprint: u64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointState {
    pub progress: Progress,
    /// Adam's step count (its moments are in the optimiser file).
    pub adam_steps: u64,
    pub options: TrainOptions,
    pub data: DataIdentity,
}

/// Writes `model_dir/checkpoint/` whole (see the module docs).
pub fn save_checkpoint(
    model_dir: &Path,
    model: &M34,
    config: &ModelConfig,
    adam: &Adam,
    state: &CheckpointState,
) -> Result<()> {
    let dir = model_dir.join(CHECKPOINT_DIR);
    let new = model_dir.join(format!("{CHECKPOINT_DIR}.new"));
    let old = model_dir.join(format!("{CHECKPOINT_DIR}.old"));
    if new.exists() {
        std::fs::remove_dir_all(&new).map_err(|e| Error::io(&new, e))?;
    }
    save_model(&new, model, config)?;
    let len = adam.len();
    write_f32_tensors(
        &new.join(OPTIMISER_FILE),
        &[("m".into(), vec![len], &adam.m[..]), ("v".into(), vec![len], &adam.v[..])],
        &[("optimiser", "adam")],
    )?;
    write_json(&new.join(STATE_FILE), state)?;
    if dir.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
        }
        std::fs::rename(&dir, &old).map_err(|e| Error::io(&dir, e))?;
    }
    std::fs::rename(&new, &dir).map_err(|e| Error::io(&dir, e))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
    }
    Ok(())
}

/// Reads `model_dir/checkpoint/` (or `checkpoint.old/` when a run stopped between the renames):
/// the latest epoch's weights, Adam at `learning_rate`, and the state.
pub fn load_checkpoint(model_dir: &Path, learning_rate: f64) -> Result<(M34, Adam, CheckpointState)> {
    let mut dir = model_dir.join(CHECKPOINT_DIR);
    if !dir.is_dir() {
        let old = model_dir.join(format!("{CHECKPOINT_DIR}.old"));
        if !old.is_dir() {
            return Err(Error::format(
                &dir,
                "no checkpoint to resume (train-rpnn writes one after every epoch; is this a model folder of train-rpnn?)",
            ));
        }
        dir = old;
    }
    let (model, _) = load_model(&dir)?;
    let state_path = dir.join(STATE_FILE);
    let state: CheckpointState = read_json(&state_path)?;
    let weights = dir.join(OPTIMISER_FILE);
    let file = TensorFile::open(&weights)?;
    let mut adam = Adam::new(model.parameter_count(), learning_rate);
    file.read_into("m", &[adam.len()], &mut adam.m)?;
    file.read_into("v", &[adam.len()], &mut adam.v)?;
    adam.t = state.adam_steps;
    if state.progress.epochs_done == 0 {
        return Err(Error::format(&state_path, "field `progress.epochs_done` is 0: no epoch to resume from"));
    }
    Ok((model, adam, state))
}
