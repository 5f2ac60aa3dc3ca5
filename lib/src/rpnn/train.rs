//! Training m34 as the reference did (rpnn-reference.md §8): MSE on the scalar output against the
//! Monte Carlo value of one colour channel, Keras Adam (lr 1e-3, β1 0.9, β2 0.999, ε 1e-7, no
//! schedule), batches of 2000, one network for R, G and B.
//!
//! Data are the folders of `make-training-set` (DIR/manifest.json, DIR/volumes/<id>.npy,
//! DIR/<id>_positions.npy (K, 3) int32, DIR/<id>_appearance.npy (K, 3) float32). Every volume's
//! stencils are computed once at load and held in memory, from the [`StencilInput`] asked for: the
//! box stencils of Config A ([`BoxStencils`], how the reference trained), or, for fine-tuning
//! (thesis §5.4, §6: the appearance network is sensitive to small input errors), the Gaussian
//! pyramid's (Config B) or the representation networks' (Config C) of the same voxels:
//! 8,748 floats (35 KB) per voxel, so 10,000 voxels hold 350 MB. A *sample* is one (voxel,
//! channel); its input is that channel's 2,916 floats, which are consecutive in the voxel's
//! stencil, so sample s = 3·voxel + channel is row s of the (3N × 2,916) matrix the stencils form.
//!
//! The validation split is by volume and does not depend on the training seed: volumes are ranked
//! by a hash of (set seed, id) and the first round(fraction · volumes) (at least one when the
//! fraction is positive and there are two or more volumes; never all) validate.
//!
//! An epoch is one pass over every training sample in an order shuffled from (seed, epoch); the
//! last batch may be short. The reported training RMSE of an epoch is that of its batches as they
//! were trained (Keras's running loss); the validation RMSE is exact, over every validation sample,
//! after the epoch. The best epoch (lowest validation RMSE, or lowest training RMSE without a
//! validation set) is kept and returned. Everything is deterministic for a seed: the batch gradient
//! is summed over fixed chunks in a fixed order.

use super::{INPUTS, M34};
use crate::filters::pyramid::{Kernel, PyramidSettings, block_offset, build_pyramid, pyramid_shape};
use crate::io::json::read_json;
use crate::io::npy::read_array_shaped;
use crate::materials::{CHANNELS, Materials};
use crate::nn::adam::Adam;
use crate::rng::{Pcg32, splitmix64};
use crate::stencil::{
    BoxStencils, GaussStencils, RepnetStencils, StencilSource, VALUES_PER_VOXEL, compute_stencils, read_positions,
};
use crate::volume::Volume;
use crate::{Error, Result};
use serde::Serialize;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The reference's batch size.
pub const BATCH_SIZE: usize = 2000;
/// Keras Adam's default learning rate.
pub const LEARNING_RATE: f64 = 1e-3;
/// Key of the per-epoch shuffles.
const SHUFFLE_STREAM: u64 = 0x5348_5546_464C_45;
/// Key of the validation ranking.
const SPLIT_KEY: u64 = 0x5641_4C49_4441_5445;

/// The files of one item of a training set, checked to exist.
#[derive(Clone, Debug)]
pub struct ItemFiles {
    pub id: String,
    pub volume: PathBuf,
    pub positions: PathBuf,
    pub appearance: PathBuf,
    /// The ground truth's per-value Monte Carlo standard error, where the set has one.
    pub stderr: Option<PathBuf>,
}

/// A training set's manifest, its items' files checked to exist.
#[derive(Clone, Debug)]
pub struct SetFiles {
    pub dir: PathBuf,
    pub seed: u64,
    /// The materials the ground truth was rendered with: `None` for the built-in thesis table.
    pub materials: Option<PathBuf>,
    pub items: Vec<ItemFiles>,
}

/// Reads `dir/manifest.json` and checks that every file it lists exists.
pub fn read_set(dir: &Path) -> Result<SetFiles> {
    if !dir.is_dir() {
        return Err(Error::format(dir, "no such training-set folder (make one with make-training-set)"));
    }
    let manifest_path = dir.join("manifest.json");
    let manifest: serde_json::Value = read_json(&manifest_path)?;
    let bad = |message: String| Error::format(&manifest_path, message);
    let items = manifest["items"].as_array().ok_or_else(|| bad("no `items` list".into()))?;
    if items.is_empty() {
        return Err(bad("the training set has no items".into()));
    }
    let mut files = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let field = |key: &str| {
            item[key].as_str().map(str::to_string).ok_or_else(|| bad(format!("item {i} has no string `{key}`")))
        };
        let id = field("id")?;
        let path = |key: &str| -> Result<PathBuf> {
            let p = dir.join(field(key)?);
            if !p.is_file() {
                return Err(Error::format(&p, format!("missing: item {id:?} of {} lists it", manifest_path.display())));
            }
            Ok(p)
        };
        files.push(ItemFiles {
            volume: path("volume")?,
            positions: path("positions")?,
            appearance: path("appearance")?,
            stderr: if item["stderr"].is_string() { Some(path("stderr")?) } else { None },
            id,
        });
    }
    let materials = match manifest["materials"].as_str() {
        None => None,
        Some(m) if m.starts_with("thesis Table 3.1") => None,
        Some(m) => {
            let p = PathBuf::from(m);
            Some(if p.is_file() { p } else { dir.join(m) })
        }
    };
    Ok(SetFiles { dir: dir.to_path_buf(), seed: manifest["seed"].as_u64().unwrap_or(0), materials, items: files })
}

/// Where a [`Dataset`]'s stencils come from.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum StencilInput {
    /// Exact box means (Config A).
    Box,
    /// The Gaussian pyramid of each volume, built in memory as `blur-pyramid --kernel gauss`
    /// would (Config B).
    Gauss,
    /// Representation networks trained on each volume: `DIR/<volume id>/{0,1,2}` as `make
    /// config-c` trains them (Config C).
    Repnet(PathBuf),
}

impl StencilInput {
    /// The command lines' `--source box|gauss|repnet` with `--repnet-models DIR`.
    pub fn from_args(source: &str, repnet_models: Option<&Path>) -> Result<StencilInput> {
        match (source, repnet_models) {
            ("box", None) => Ok(StencilInput::Box),
            ("gauss", None) => Ok(StencilInput::Gauss),
            ("repnet", Some(dir)) => Ok(StencilInput::Repnet(dir.to_path_buf())),
            ("repnet", None) => Err(Error::invalid("--source repnet needs --repnet-models DIR")),
            ("box" | "gauss", Some(_)) => Err(Error::invalid("--repnet-models is only used by --source repnet")),
            (other, _) => Err(Error::invalid(format!("--source {other}: give box, gauss or repnet"))),
        }
    }

    /// Its name in logs and model descriptions.
    pub fn describe(&self) -> String {
        match self {
            StencilInput::Box => "box (Config A)".into(),
            StencilInput::Gauss => "gauss (Config B)".into(),
            StencilInput::Repnet(dir) => format!("repnet (Config C) from {}", dir.display()),
        }
    }

    /// The source of one volume's stencils.
    fn source(
        &self,
        id: &str,
        volume: &Volume,
        materials: &Materials,
        positions: &[[usize; 3]],
    ) -> Result<Box<dyn StencilSource>> {
        Ok(match self {
            StencilInput::Box => Box::new(BoxStencils::new(volume, materials)?),
            StencilInput::Gauss => {
                let mut data = vec![0f32; pyramid_shape(volume).iter().product()];
                build_pyramid(volume, materials, &PyramidSettings::new(Kernel::Gauss), |level, channel, values| {
                    let at = block_offset(volume, channel, level);
                    data[at..at + values.len()].copy_from_slice(values);
                    Ok(())
                })?;
                Box::new(GaussStencils::new(volume.shape, data)?)
            }
            StencilInput::Repnet(dir) => {
                let mut source = RepnetStencils::load(&dir.join(id), volume.shape)?;
                source.prepare(positions, &indicatif::ProgressBar::hidden());
                Box::new(source)
            }
        })
    }
}

/// One volume's voxels in a [`Dataset`].
#[derive(Clone, Debug, Serialize)]
pub struct VolumeSamples {
    pub set: PathBuf,
    pub id: String,
    /// Rank key of the validation split.
    #[serde(skip)]
    pub split_key: u64,
    /// Its voxels' indices in the dataset.
    pub voxels: Range<usize>,
    /// The ground truth's per-value standard error, where the set lists one.
    pub stderr: Option<PathBuf>,
    pub validation: bool,
}

/// Every volume's box stencils and Monte Carlo targets, in memory.
pub struct Dataset {
    /// N voxels × [`VALUES_PER_VOXEL`]: (channel, level, z, y, x, (σs, σa)) per voxel.
    pub stencils: Vec<f32>,
    /// N voxels × 3: linear R, G, B.
    pub targets: Vec<f32>,
    pub volumes: Vec<VolumeSamples>,
}

impl Dataset {
    /// Loads the sets: for each volume, its stencils from `input` at its positions and its ground
    /// truth. `materials` overrides the sets' own. `on_volume(done, total)` reports progress. All
    /// files of all sets are checked to exist before any stencil is computed.
    pub fn load(
        dirs: &[PathBuf],
        materials: Option<&Path>,
        input: &StencilInput,
        on_volume: &mut dyn FnMut(usize, usize),
    ) -> Result<Self> {
        if dirs.is_empty() {
            return Err(Error::invalid("no training set given (--data DIR)"));
        }
        let sets = dirs.iter().map(|d| read_set(d)).collect::<Result<Vec<_>>>()?;
        let total: usize = sets.iter().map(|s| s.items.len()).sum();
        let (mut stencils, mut targets, mut volumes) = (Vec::new(), Vec::new(), Vec::new());
        let mut done = 0;
        for set in &sets {
            let mats = Materials::load_or_default(materials.or(set.materials.as_deref()))?;
            for item in &set.items {
                let volume = Volume::load_checked(&item.volume, &mats)?;
                let positions = read_positions(&item.positions, volume.shape)?;
                let k = positions.len();
                let appearance = read_array_shaped::<f32>(&item.appearance, &[Some(k), Some(CHANNELS)])?;
                if let Some(bad) = appearance.data.iter().find(|v| !v.is_finite() || **v < 0.0) {
                    return Err(Error::format(
                        &item.appearance,
                        format!("ground truth {bad} is not a finite value ≥ 0"),
                    ));
                }
                let source = input.source(&item.id, &volume, &mats, &positions)?;
                let start = targets.len() / CHANNELS;
                stencils.extend_from_slice(&compute_stencils(&positions, source.as_ref()));
                targets.extend_from_slice(&appearance.data);
                volumes.push(VolumeSamples {
                    set: set.dir.clone(),
                    id: item.id.clone(),
                    split_key: splitmix64(splitmix64(set.seed ^ SPLIT_KEY) ^ fnv1a(item.id.as_bytes())),
                    voxels: start..start + k,
                    stderr: item.stderr.clone(),
                    validation: false,
                });
                done += 1;
                on_volume(done, total);
            }
        }
        Ok(Dataset { stencils, targets, volumes })
    }

    pub fn voxels(&self) -> usize {
        self.targets.len() / CHANNELS
    }

    /// Bytes of stencils and targets held.
    pub fn bytes(&self) -> usize {
        (self.stencils.len() + self.targets.len()) * std::mem::size_of::<f32>()
    }

    /// Marks round(`fraction` · volumes) volumes (≥ 1 when `fraction` > 0 and there are ≥ 2
    /// volumes; never all) as validation, by their split key.
    pub fn split(&mut self, fraction: f64) -> Result<()> {
        if !(0.0..1.0).contains(&fraction) {
            return Err(Error::invalid("--validation-fraction must be in [0, 1)"));
        }
        let n = self.volumes.len();
        let mut count = (fraction * n as f64).round() as usize;
        if fraction > 0.0 && n >= 2 {
            count = count.max(1);
        }
        count = count.min(n.saturating_sub(1));
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| (self.volumes[i].split_key, i));
        for v in &mut self.volumes {
            v.validation = false;
        }
        for &i in &order[..count] {
            self.volumes[i].validation = true;
        }
        Ok(())
    }

    /// Sample indices (3·voxel + channel) of the training or the validation volumes.
    pub fn samples(&self, validation: bool) -> Vec<u32> {
        self.volumes
            .iter()
            .filter(|v| v.validation == validation)
            .flat_map(|v| (v.voxels.start * CHANNELS) as u32..(v.voxels.end * CHANNELS) as u32)
            .collect()
    }

    /// The input of sample `s`: its channel's 2,916 stencil floats.
    pub fn input(&self, s: u32) -> &[f32] {
        &self.stencils[s as usize * INPUTS..][..INPUTS]
    }

    /// RMSE of `model` over the training or validation volumes (`None` when there are none).
    pub fn rmse(&self, model: &M34, validation: bool) -> Option<f64> {
        let (mut sum, mut n) = (0f64, 0usize);
        for v in self.volumes.iter().filter(|v| v.validation == validation) {
            let r = v.voxels.clone();
            let y = model.predict(&self.stencils[r.start * VALUES_PER_VOXEL..r.end * VALUES_PER_VOXEL]);
            for (p, t) in y.iter().zip(&self.targets[r.start * CHANNELS..r.end * CHANNELS]) {
                sum += (*p as f64 - *t as f64).powi(2);
            }
            n += y.len();
        }
        (n > 0).then(|| (sum / n as f64).sqrt())
    }
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// Settings of a training run.
#[derive(Clone, Debug, Serialize)]
pub struct TrainOptions {
    /// Upper limit of epochs.
    pub epochs: usize,
    /// Stop after the step that reaches this many seconds (the epoch then ends early).
    pub time_budget_s: Option<f64>,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub seed: u64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions { epochs: 10, time_budget_s: None, batch_size: BATCH_SIZE, learning_rate: LEARNING_RATE, seed: 0 }
    }
}

impl TrainOptions {
    pub fn check(&self) -> Result<()> {
        if self.epochs == 0 {
            return Err(Error::invalid("--epochs must be at least 1"));
        }
        if self.batch_size == 0 {
            return Err(Error::invalid("--batch-size must be at least 1"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(Error::invalid("--learning-rate must be a positive number"));
        }
        if let Some(s) = self.time_budget_s
            && !(s.is_finite() && s > 0.0)
        {
            return Err(Error::invalid("--time-budget must be a positive number of seconds"));
        }
        Ok(())
    }
}

/// What one epoch did.
#[derive(Clone, Debug, Serialize)]
pub struct EpochReport {
    /// From 1.
    pub epoch: usize,
    pub steps: usize,
    pub samples: usize,
    /// RMSE of the epoch's batches as trained.
    pub train_rmse: f64,
    pub validation_rmse: Option<f64>,
    /// Seconds of training steps in this epoch, and training samples per second over them.
    pub train_seconds: f64,
    pub samples_per_s: f64,
    /// Seconds of the validation pass.
    pub validation_seconds: f64,
    /// Whether this epoch is the best so far.
    pub best: bool,
    /// Whether the time budget cut the epoch short.
    pub partial: bool,
}

/// What a whole run did.
#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    pub epochs: usize,
    pub steps: u64,
    pub samples: u64,
    pub seconds: f64,
    pub train_seconds: f64,
    pub samples_per_s: f64,
    pub best_epoch: usize,
    /// Of the best epoch.
    pub train_rmse: f64,
    pub validation_rmse: Option<f64>,
    pub train_samples: usize,
    pub validation_samples: usize,
}

/// Hooks of a training run: progress, and the end of each epoch (logs and checkpoints).
pub trait Observer {
    fn epoch_start(&mut self, _epoch: usize, _samples: usize) {}
    fn step(&mut self, _samples_done: usize, _batch_mse: f64) {}
    /// `model` holds the weights after the epoch.
    fn epoch_end(&mut self, _report: &EpochReport, _model: &M34) -> Result<()> {
        Ok(())
    }
}

impl Observer for () {}

/// Trains `model` on the training volumes of `data`; on return `model` holds the best epoch's
/// weights.
pub fn train(
    model: &mut M34,
    data: &Dataset,
    options: &TrainOptions,
    observer: &mut dyn Observer,
) -> Result<TrainSummary> {
    options.check()?;
    let start = Instant::now();
    let mut order = data.samples(false);
    if order.is_empty() {
        return Err(Error::invalid("no training samples (every volume validates?)"));
    }
    let validation_samples = data.samples(true).len();
    let count = model.parameter_count();
    let mut adam = Adam::new(count, options.learning_rate);
    let mut grads = M34::zeros();
    let batch = options.batch_size.min(order.len());
    let mut x = vec![0f32; batch * INPUTS];
    let mut t = vec![0f32; batch];
    let (mut steps, mut samples, mut train_seconds) = (0u64, 0u64, 0f64);
    let mut best: Option<(f64, M34, EpochReport)> = None;
    let mut epochs = 0;
    let mut out_of_time = false;
    for epoch in 1..=options.epochs {
        shuffle(&mut order, Pcg32::keyed(options.seed, [SHUFFLE_STREAM, epoch as u64, 0]));
        observer.epoch_start(epoch, order.len());
        let epoch_start = Instant::now();
        let (mut sse, mut done, mut epoch_steps) = (0f64, 0usize, 0usize);
        for chunk in order.chunks(batch) {
            let b = chunk.len();
            for (i, &s) in chunk.iter().enumerate() {
                x[i * INPUTS..(i + 1) * INPUTS].copy_from_slice(data.input(s));
                t[i] = data.targets[s as usize];
            }
            let mse = model.mse_gradient(&x[..b * INPUTS], &t[..b], &mut grads);
            if !mse.is_finite() {
                return Err(Error::invalid(format!(
                    "the training loss became {mse} at epoch {epoch}, step {steps}: lower --learning-rate"
                )));
            }
            adam.step_segments(
                model.tensors_mut().into_iter().map(|(_, _, p)| p).zip(grads.tensors().into_iter().map(|(_, _, g)| g)),
            );
            sse += mse * b as f64;
            done += b;
            epoch_steps += 1;
            steps += 1;
            samples += b as u64;
            observer.step(done, mse);
            if let Some(budget) = options.time_budget_s
                && start.elapsed().as_secs_f64() >= budget
            {
                out_of_time = true;
                break;
            }
        }
        let epoch_train_s = epoch_start.elapsed().as_secs_f64();
        train_seconds += epoch_train_s;
        let validation_start = Instant::now();
        let validation_rmse = data.rmse(model, true);
        let train_rmse = (sse / done as f64).sqrt();
        let score = validation_rmse.unwrap_or(train_rmse);
        let is_best = best.as_ref().is_none_or(|(s, _, _)| score < *s);
        let report = EpochReport {
            epoch,
            steps: epoch_steps,
            samples: done,
            train_rmse,
            validation_rmse,
            train_seconds: epoch_train_s,
            samples_per_s: done as f64 / epoch_train_s.max(1e-9),
            validation_seconds: validation_start.elapsed().as_secs_f64(),
            best: is_best,
            partial: out_of_time && done < order.len(),
        };
        epochs = epoch;
        observer.epoch_end(&report, model)?;
        if is_best {
            best = Some((score, model.clone(), report));
        }
        if out_of_time {
            break;
        }
    }
    let (_, best_model, best_report) = best.expect("at least one epoch ran");
    *model = best_model;
    Ok(TrainSummary {
        epochs,
        steps,
        samples,
        seconds: start.elapsed().as_secs_f64(),
        train_seconds,
        samples_per_s: samples as f64 / train_seconds.max(1e-9),
        best_epoch: best_report.epoch,
        train_rmse: best_report.train_rmse,
        validation_rmse: best_report.validation_rmse,
        train_samples: order.len(),
        validation_samples,
    })
}

/// Fisher–Yates with the multiply-shift bounded draw.
fn shuffle(values: &mut [u32], mut rng: Pcg32) {
    for i in (1..values.len()).rev() {
        let j = ((rng.next_u32() as u64 * (i as u64 + 1)) >> 32) as usize;
        values.swap(i, j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn synthetic(voxels_per_volume: &[usize], seed: u64) -> Dataset {
        let n: usize = voxels_per_volume.iter().sum();
        let mut rng = Pcg32::new(seed, 1);
        let stencils: Vec<f32> = (0..n * VALUES_PER_VOXEL).map(|_| rng.uniform() as f32 * 20.0).collect();
        // A smooth target of the input: a function of the finest level's mean, per channel.
        let targets: Vec<f32> = (0..n * CHANNELS)
            .map(|s| {
                let row = &stencils[s * INPUTS..][..324];
                0.2 + 0.01 * row.iter().sum::<f32>() / 324.0
            })
            .collect();
        let mut volumes = Vec::new();
        let mut at = 0;
        for (i, &k) in voxels_per_volume.iter().enumerate() {
            volumes.push(VolumeSamples {
                set: PathBuf::from("synthetic"),
                id: format!("v{i}"),
                split_key: splitmix64(i as u64),
                voxels: at..at + k,
                stderr: None,
                validation: false,
            });
            at += k;
        }
        Dataset { stencils, targets, volumes }
    }

    #[test]
    fn the_split_is_by_volume_and_never_takes_all() {
        let mut d = synthetic(&[2, 3, 4, 5], 1);
        d.split(0.1).unwrap();
        assert_eq!(d.volumes.iter().filter(|v| v.validation).count(), 1);
        d.split(0.5).unwrap();
        assert_eq!(d.volumes.iter().filter(|v| v.validation).count(), 2);
        let train = d.samples(false).len();
        let val = d.samples(true).len();
        assert_eq!(train + val, 14 * 3);
        d.split(0.0).unwrap();
        assert!(d.samples(true).is_empty());
        let mut one = synthetic(&[3], 1);
        one.split(0.5).unwrap();
        assert!(one.samples(true).is_empty());
        assert!(d.split(1.0).is_err());
    }

    #[test]
    fn samples_index_the_channel_rows() {
        let d = synthetic(&[2], 3);
        let s = 4; // voxel 1, channel 1
        assert_eq!(d.input(s).as_ptr(), d.stencils[VALUES_PER_VOXEL + INPUTS..].as_ptr());
    }

    #[test]
    fn shuffling_is_a_permutation() {
        let mut v: Vec<u32> = (0..100).collect();
        shuffle(&mut v, Pcg32::new(5, 5));
        assert_ne!(v, (0..100).collect::<Vec<u32>>());
        v.sort_unstable();
        assert_eq!(v, (0..100).collect::<Vec<u32>>());
    }

    #[test]
    fn training_lowers_the_loss_and_is_reproducible() {
        let data = synthetic(&[4, 4], 2);
        let options = TrainOptions { epochs: 4, batch_size: 8, learning_rate: 1e-3, ..Default::default() };
        let run = || {
            let mut model = M34::init(3);
            let before = data.rmse(&model, false).unwrap();
            let summary = train(&mut model, &data, &options, &mut ()).unwrap();
            (model, before, summary)
        };
        let (a, before, summary) = run();
        let after = data.rmse(&a, false).unwrap();
        assert!(after < before, "training RMSE {before} → {after}");
        assert_eq!(summary.steps, 4 * 3);
        let (b, _, _) = run();
        assert_eq!(a, b, "the same seed gave different weights");
    }
}
