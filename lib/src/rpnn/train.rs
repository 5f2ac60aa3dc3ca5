//! Training m34 (docs/rpnn.md §6): Keras Adam (lr 1e-3, β1 0.9, β2 0.999, ε 1e-7), batches of
//! 2000 samples, one network for R, G and B, on the stencils of a [`Dataset`] filled per batch from
//! its volumes' sources (never all held: a [`SourceCache`] keeps them up to a byte budget).
//!
//! An epoch is one pass over every training sample. Its order: the training volumes shuffled from
//! (seed, epoch), cut into windows whose sources fit the budget, and each window's samples
//! shuffled from (seed, epoch, window). When every volume fits (the usual case) there is one
//! window and the order is a plain shuffle of all samples; the sources are then built once. The
//! last batch of a window may be short.
//!
//! The loss ([`Loss`]) is the reference's MSE on linear values, or MSE on sRGB-encoded values, or
//! a log loss; the learning rate is constant (the reference) or follows a cosine from the rate to
//! a floor over a horizon of epochs, per step.
//!
//! After each epoch the model is evaluated exactly on every validation voxel and on a fixed subset
//! of the training voxels: RMSE, sRGB RMSE and ΔE2000 of R, G, B. The best epoch (lowest
//! validation RMSE, or training RMSE without a validation set) is kept.
//!
//! Everything is deterministic for a seed: the batch gradient is summed over fixed chunks in a
//! fixed order, and the order of an epoch depends only on (seed, epoch). So a run can stop at any
//! epoch's end and resume ([`Resume`]: the weights, Adam's moments and step count, the best epoch)
//! to exactly the weights one run would have reached.

use super::M34;
use super::dataset::{Dataset, Errors, SourceCache, windows};
use crate::materials::CHANNELS;
use crate::nn::adam::Adam;
use crate::rng::Pcg32;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

pub use super::dataset::{StencilInput, VolumeSamples};

/// The reference's batch size.
pub const BATCH_SIZE: usize = 2000;
/// Keras Adam's default learning rate.
pub const LEARNING_RATE: f64 = 1e-3;
/// Bytes of stencil sources held at once by default (the rest of training needs well under 1 GiB).
pub const MEMORY_BUDGET: usize = 2 << 30;
/// Training voxels evaluated exactly after each epoch, at most.
pub const EVAL_VOXELS: usize = 16_384;
/// Key of the per-epoch shuffles.
const SHUFFLE_STREAM: u64 = 0x0053_4855_4646_4C45;

/// The training loss per sample, of the prediction y and the target t (linear values).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// (y − t)², the reference's.
    Mse,
    /// (srgb(y) − srgb(t))²: weights dark values up, as the eye (and ΔE2000) does.
    Srgb,
    /// (ln(y + ε) − ln(t + ε))² with ε = [`LOG_EPSILON`]: a relative error. Biased by noisy
    /// targets: ln is concave, so its minimiser, exp(E[ln(t + ε)]) − ε, lies below E[t], by about
    /// Var(t) / (2 (t + ε)) (a few per cent at the darkest values of 128-spp targets).
    Log,
    /// ((y − t) / (ŷ + ε))², ŷ = y held constant in the derivative: the log loss's weighting of
    /// small errors, but least squares at each step, so the minimiser is E[t] however noisy the
    /// Monte Carlo targets are (the derivative is not the value's: it is that of the weighted
    /// squares at the current weights).
    Relative,
}

/// The offset of the log loss: a tenth of the darkest printable reflectance's order.
pub const LOG_EPSILON: f64 = 0.01;

impl Loss {
    pub fn parse(name: &str) -> Result<Loss> {
        match name {
            "mse" => Ok(Loss::Mse),
            "srgb" => Ok(Loss::Srgb),
            "log" => Ok(Loss::Log),
            "relative" => Ok(Loss::Relative),
            other => Err(Error::setting("loss", format!("'{other}' is not a loss: give mse, srgb, log or relative"))),
        }
    }

    /// The loss of one sample and its derivative in y. y ≥ 0 (m34 ends in a ReLU); t ≥ 0.
    pub fn value_and_derivative(self, y: f64, t: f64) -> (f64, f64) {
        match self {
            Loss::Mse => {
                let e = y - t;
                (e * e, 2.0 * e)
            }
            Loss::Srgb => {
                let (sy, dy) = srgb_encode(y);
                let e = sy - srgb_encode(t).0;
                (e * e, 2.0 * e * dy)
            }
            Loss::Log => {
                let e = (y + LOG_EPSILON).ln() - (t + LOG_EPSILON).ln();
                (e * e, 2.0 * e / (y + LOG_EPSILON))
            }
            Loss::Relative => {
                let w = 1.0 / (y + LOG_EPSILON);
                let e = (y - t) * w;
                (e * e, 2.0 * e * w)
            }
        }
    }
}

/// The sRGB transfer function of a linear value clamped to [0, 1], and its derivative (0 outside).
fn srgb_encode(x: f64) -> (f64, f64) {
    if x <= 0.0031308 {
        if x < 0.0 { (0.0, 0.0) } else { (12.92 * x, 12.92) }
    } else if x >= 1.0 {
        (1.0, 0.0)
    } else {
        let p = x.powf(1.0 / 2.4);
        (1.055 * p - 0.055, 1.055 / 2.4 * p / x)
    }
}

/// The learning rate over training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Schedule {
    Constant,
    /// From the rate at epoch 0 to `floor` at `epochs`, half a cosine, per step; `floor` after.
    Cosine {
        epochs: usize,
        floor: f64,
    },
}

impl Schedule {
    /// The rate after `progress` epochs (fractional) of a run at `rate`.
    pub fn rate(&self, rate: f64, progress: f64) -> f64 {
        match *self {
            Schedule::Constant => rate,
            Schedule::Cosine { epochs, floor } => {
                let f = (progress / epochs as f64).clamp(0.0, 1.0);
                floor + (rate - floor) * 0.5 * (1.0 + (std::f64::consts::PI * f).cos())
            }
        }
    }
}

/// How an epoch orders a window of volumes' samples before cutting it into batches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleOrder {
    /// Every (voxel, channel) sample shuffled on its own, as the reference did.
    #[default]
    Samples,
    /// The voxels shuffled, each one's three channels consecutive: a voxel's stencils are filled
    /// once for its three samples (the summed-area lookups are most of a fill, the channels' sums
    /// little), so a batch of 2 000 holds about 667 voxels.
    Voxels,
}

impl SampleOrder {
    pub fn parse(name: &str) -> Result<SampleOrder> {
        match name {
            "samples" => Ok(SampleOrder::Samples),
            "voxels" => Ok(SampleOrder::Voxels),
            other => Err(Error::setting("sample order", format!("unknown order {other:?} (samples or voxels)"))),
        }
    }
}

/// Settings of a training run. All but `epochs` and `time_budget_s` must be equal for a run to
/// resume another.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Train until this many epochs are done (counting those of a resumed run).
    pub epochs: usize,
    /// Stop at the end of the epoch during which this many seconds (of this run) pass.
    pub time_budget_s: Option<f64>,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub schedule: Schedule,
    pub loss: Loss,
    pub seed: u64,
    /// Bytes of stencil sources held at once.
    pub memory_budget: usize,
    /// Training voxels evaluated exactly after each epoch, at most.
    pub eval_voxels: usize,
    /// Absent in checkpoints written before it existed, which used `Samples`.
    #[serde(default)]
    pub order: SampleOrder,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            epochs: 10,
            time_budget_s: None,
            batch_size: BATCH_SIZE,
            learning_rate: LEARNING_RATE,
            schedule: Schedule::Constant,
            loss: Loss::Mse,
            seed: 0,
            memory_budget: MEMORY_BUDGET,
            eval_voxels: EVAL_VOXELS,
            order: SampleOrder::Samples,
        }
    }
}

impl TrainOptions {
    pub fn check(&self) -> Result<()> {
        if self.epochs == 0 {
            return Err(Error::setting("epochs", "must be at least 1"));
        }
        if self.batch_size == 0 {
            return Err(Error::setting("batch size", "must be at least 1"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(Error::setting("learning rate", "must be a positive number"));
        }
        if let Schedule::Cosine { epochs, floor } = self.schedule
            && (epochs == 0 || !(floor.is_finite() && floor >= 0.0 && floor <= self.learning_rate))
        {
            return Err(Error::setting(
                "cosine schedule",
                "its length must be at least 1 epoch and its floor between 0 and the learning rate",
            ));
        }
        if let Some(s) = self.time_budget_s
            && !(s.is_finite() && s > 0.0)
        {
            return Err(Error::setting("time budget", "must be a positive number of seconds"));
        }
        if self.memory_budget == 0 {
            return Err(Error::setting("memory budget", "must be at least 1 byte"));
        }
        if self.eval_voxels == 0 {
            return Err(Error::setting("evaluation voxels", "must be at least 1"));
        }
        Ok(())
    }

    /// The settings in which `self` and `other` differ, other than the run's length.
    pub fn differences(&self, other: &TrainOptions) -> Vec<&'static str> {
        let fields: [(&'static str, bool); 8] = [
            ("batch_size", self.batch_size == other.batch_size),
            ("learning_rate", self.learning_rate == other.learning_rate),
            ("schedule", self.schedule == other.schedule),
            ("loss", self.loss == other.loss),
            ("seed", self.seed == other.seed),
            ("memory_budget", self.memory_budget == other.memory_budget),
            ("eval_voxels", self.eval_voxels == other.eval_voxels),
            ("order", self.order == other.order),
        ];
        fields.into_iter().filter(|(_, same)| !same).map(|(name, _)| name).collect()
    }
}

/// What one epoch did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpochReport {
    /// From 1.
    pub epoch: usize,
    pub steps: usize,
    pub samples: usize,
    /// Mean loss of the epoch's batches as trained (Keras's running loss).
    pub train_loss: f64,
    /// The learning rate at the epoch's first and last step.
    pub learning_rate: [f64; 2],
    /// Exact errors after the epoch: the training subset and every validation voxel.
    pub train: Errors,
    pub validation: Option<Errors>,
    /// `train.rmse`, `validation.rmse` and their ΔE2000 means, for the learning curves.
    pub train_rmse: f64,
    pub validation_rmse: Option<f64>,
    pub train_de2000: Option<f64>,
    pub validation_de2000: Option<f64>,
    /// Seconds of training steps in this epoch (with the stencils they filled), and training
    /// samples per second over them.
    pub train_seconds: f64,
    pub samples_per_s: f64,
    /// Seconds of the evaluation after the epoch.
    pub eval_seconds: f64,
    /// Windows of volumes the epoch went through, and stencil sources built for it.
    pub windows: usize,
    pub sources_built: usize,
    pub peak_rss_mib: Option<f64>,
    /// Whether this epoch is the best so far.
    pub best: bool,
}

/// The best epoch so far: its number and score (validation RMSE, or training RMSE).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Best {
    pub epoch: usize,
    pub score: f64,
    pub train_rmse: f64,
}

/// Where a run stands at an epoch's end: with the weights and Adam's state, enough to resume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub epochs_done: usize,
    pub steps: u64,
    pub samples: u64,
    pub train_seconds: f64,
    pub best: Option<Best>,
}

/// A run to continue: the weights of its latest epoch (the model passed to [`train`]), its
/// optimiser, its progress, and the best epoch's weights.
pub struct Resume {
    pub adam: Adam,
    pub progress: Progress,
    pub best_model: M34,
}

/// What a whole run did.
#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    /// Epochs done in all (with a resumed run's), and in this run.
    pub epochs: usize,
    pub epochs_this_run: usize,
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
    fn step(&mut self, _samples_done: usize, _batch_loss: f64) {}
    /// `model` holds the weights after the epoch, `adam` and `progress` the rest of a checkpoint.
    fn epoch_end(&mut self, _report: &EpochReport, _model: &M34, _adam: &Adam, _progress: &Progress) -> Result<()> {
        Ok(())
    }
}

impl Observer for () {}

/// Trains `model` on the training volumes of `data` (continuing `resume` when given); on return
/// `model` holds the best epoch's weights.
pub fn train(
    model: &mut M34,
    data: &Dataset,
    options: &TrainOptions,
    resume: Option<Resume>,
    observer: &mut dyn Observer,
) -> Result<TrainSummary> {
    options.check()?;
    let start = Instant::now();
    let train_volumes = data.volume_indices(false);
    let validation_volumes = data.volume_indices(true);
    let train_samples: usize = train_volumes.iter().map(|&v| data.volumes[v].voxels.len() * CHANNELS).sum();
    if train_samples == 0 {
        return Err(Error::invalid("no training samples (every volume validates?)"));
    }
    let validation_samples: usize = validation_volumes.iter().map(|&v| data.volumes[v].voxels.len() * CHANNELS).sum();
    let eval_train = eval_subset(data, &train_volumes, options.eval_voxels);
    let validation_voxels: Vec<usize> =
        validation_volumes.iter().flat_map(|&v| data.volumes[v].voxels.clone()).collect();

    let (mut adam, mut progress, mut best_model) = match resume {
        Some(r) => (r.adam, r.progress, r.best_model),
        None => (
            Adam::new(model.parameter_count(), options.learning_rate),
            Progress { epochs_done: 0, steps: 0, samples: 0, train_seconds: 0.0, best: None },
            model.clone(),
        ),
    };
    if adam.len() != model.parameter_count() {
        return Err(Error::invalid("the optimiser state does not fit the model"));
    }
    let first_epoch = progress.epochs_done + 1;
    if first_epoch > options.epochs {
        return Err(Error::setting(
            "epochs",
            format!("nothing to do: the run already has {} epochs (give a larger total)", progress.epochs_done),
        ));
    }
    let mut cache = SourceCache::new(data, options.memory_budget);
    let mut grads = M34::zeros();
    let batch = options.batch_size.min(train_samples);
    let mut x = vec![0f32; batch * super::INPUTS];
    let mut t = vec![0f32; batch];
    let loss = options.loss;
    let loss_fn = move |y: f64, t: f64| loss.value_and_derivative(y, t);
    for epoch in first_epoch..=options.epochs {
        observer.epoch_start(epoch, train_samples);
        crate::log::reset_peak_rss();
        let builds_before = cache.builds;
        let epoch_start = Instant::now();
        let mut volumes = train_volumes.clone();
        shuffle(&mut volumes, Pcg32::keyed(options.seed, [SHUFFLE_STREAM, epoch as u64, 0]));
        let groups = windows(&volumes, |v| data.volumes[v].source_bytes, options.memory_budget);
        let (mut loss_sum, mut done, mut epoch_steps) = (0f64, 0usize, 0usize);
        let mut rates = [f64::NAN; 2];
        for (w, group) in groups.iter().enumerate() {
            cache.hold(group)?;
            let order = window_order(
                data,
                group,
                options.order,
                Pcg32::keyed(options.seed, [SHUFFLE_STREAM, epoch as u64, w as u64 + 1]),
            );
            for chunk in order.chunks(batch) {
                let b = chunk.len();
                cache.gather(chunk, &mut x);
                for (ti, &s) in t.iter_mut().zip(chunk) {
                    *ti = data.targets[s as usize];
                }
                let batch_loss = model.loss_gradient(&x[..b * super::INPUTS], &t[..b], &loss_fn, &mut grads);
                if !batch_loss.is_finite() {
                    return Err(Error::setting(
                        "learning rate",
                        format!(
                            "the training loss became {batch_loss} at epoch {epoch}, step {}: lower it",
                            progress.steps
                        ),
                    ));
                }
                let at = (epoch - 1) as f64 + done as f64 / train_samples as f64;
                adam.learning_rate = options.schedule.rate(options.learning_rate, at);
                if epoch_steps == 0 {
                    rates[0] = adam.learning_rate;
                }
                rates[1] = adam.learning_rate;
                model.adam_step(&mut adam, &grads);
                loss_sum += batch_loss * b as f64;
                done += b;
                epoch_steps += 1;
                progress.steps += 1;
                progress.samples += b as u64;
                observer.step(done, batch_loss);
            }
        }
        let epoch_train_s = epoch_start.elapsed().as_secs_f64();
        progress.train_seconds += epoch_train_s;
        progress.epochs_done = epoch;
        let eval_start = Instant::now();
        let errors = |cache: &mut SourceCache, voxels: &[usize], name: &str| -> Result<Errors> {
            let prediction = cache.predict(model, voxels)?;
            let truth = voxels.iter().flat_map(|&i| data.targets[i * CHANNELS..][..CHANNELS].to_vec()).collect();
            Errors::of(Path::new(name), truth, prediction)
        };
        let train_errors = errors(&mut cache, &eval_train, "the training subset")?;
        let validation_errors = if validation_voxels.is_empty() {
            None
        } else {
            Some(errors(&mut cache, &validation_voxels, "the validation volumes")?)
        };
        let score = validation_errors.map_or(train_errors.rmse, |e| e.rmse);
        let is_best = progress.best.is_none_or(|b| score < b.score);
        if is_best {
            progress.best = Some(Best { epoch, score, train_rmse: train_errors.rmse });
            best_model.clone_from(model);
        }
        let report = EpochReport {
            epoch,
            steps: epoch_steps,
            samples: done,
            train_loss: loss_sum / done as f64,
            learning_rate: rates,
            train: train_errors,
            validation: validation_errors,
            train_rmse: train_errors.rmse,
            validation_rmse: validation_errors.map(|e| e.rmse),
            train_de2000: train_errors.de2000_mean,
            validation_de2000: validation_errors.and_then(|e| e.de2000_mean),
            train_seconds: epoch_train_s,
            samples_per_s: done as f64 / epoch_train_s.max(1e-9),
            eval_seconds: eval_start.elapsed().as_secs_f64(),
            windows: groups.len(),
            sources_built: cache.builds - builds_before,
            peak_rss_mib: crate::log::peak_rss_mib(),
            best: is_best,
        };
        observer.epoch_end(&report, model, &adam, &progress)?;
        if let Some(budget) = options.time_budget_s
            && start.elapsed().as_secs_f64() >= budget
        {
            break;
        }
    }
    let best = progress.best.expect("an epoch ran");
    let epochs_this_run = progress.epochs_done + 1 - first_epoch;
    *model = best_model;
    let validation_rmse = (!validation_voxels.is_empty()).then_some(best.score);
    Ok(TrainSummary {
        epochs: progress.epochs_done,
        epochs_this_run,
        steps: progress.steps,
        samples: progress.samples,
        seconds: start.elapsed().as_secs_f64(),
        train_seconds: progress.train_seconds,
        samples_per_s: progress.samples as f64 / progress.train_seconds.max(1e-9),
        best_epoch: best.epoch,
        train_rmse: best.train_rmse,
        validation_rmse,
        train_samples,
        validation_samples,
    })
}

/// The samples (3·voxel + channel) of a window's volumes in the order `order` asks for.
fn window_order(data: &Dataset, group: &[usize], order: SampleOrder, rng: Pcg32) -> Vec<u32> {
    let voxels = || group.iter().flat_map(|&v| data.volumes[v].voxels.clone());
    match order {
        SampleOrder::Samples => {
            let mut samples: Vec<u32> =
                voxels().flat_map(|i| (i * CHANNELS) as u32..((i + 1) * CHANNELS) as u32).collect();
            shuffle(&mut samples, rng);
            samples
        }
        SampleOrder::Voxels => {
            let mut shuffled: Vec<u32> = voxels().map(|i| i as u32).collect();
            shuffle(&mut shuffled, rng);
            shuffled.iter().flat_map(|&i| i * CHANNELS as u32..(i + 1) * CHANNELS as u32).collect()
        }
    }
}

/// At most `count` training voxels, spread evenly over the training volumes' voxels.
fn eval_subset(data: &Dataset, volumes: &[usize], count: usize) -> Vec<usize> {
    let all: Vec<usize> = volumes.iter().flat_map(|&v| data.volumes[v].voxels.clone()).collect();
    let stride = all.len().div_ceil(count).max(1);
    all.into_iter().step_by(stride).collect()
}

/// Fisher–Yates with the multiply-shift bounded draw.
fn shuffle<T>(values: &mut [T], mut rng: Pcg32) {
    for i in (1..values.len()).rev() {
        let j = ((rng.next_u32() as u64 * (i as u64 + 1)) >> 32) as usize;
        values.swap(i, j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shuffling_is_a_permutation() {
        let mut v: Vec<u32> = (0..100).collect();
        shuffle(&mut v, Pcg32::new(5, 5));
        assert_ne!(v, (0..100).collect::<Vec<u32>>());
        v.sort_unstable();
        assert_eq!(v, (0..100).collect::<Vec<u32>>());
    }

    #[test]
    fn loss_derivatives_match_finite_differences() {
        for loss in [Loss::Mse, Loss::Srgb, Loss::Log] {
            for (y, t) in [(0.002, 0.01), (0.2, 0.05), (0.6, 0.7), (0.05, 0.05)] {
                let (_, d) = loss.value_and_derivative(y, t);
                let h = 1e-7;
                let fd = (loss.value_and_derivative(y + h, t).0 - loss.value_and_derivative(y - h, t).0) / (2.0 * h);
                assert!((d - fd).abs() <= 1e-5 * (1.0 + fd.abs()), "{loss:?} at ({y}, {t}): {d} vs {fd}");
            }
            assert_eq!(loss.value_and_derivative(0.3, 0.3), (0.0, 0.0), "{loss:?}");
        }
        // sRGB weights dark errors more than bright ones of the same linear size.
        let dark = Loss::Srgb.value_and_derivative(0.02, 0.01).0;
        let bright = Loss::Srgb.value_and_derivative(0.61, 0.6).0;
        assert!(dark > 5.0 * bright, "{dark} vs {bright}");
    }

    /// The mean derivative over a noisy target's two equally likely values, at y.
    fn mean_derivative(loss: Loss, y: f64, (a, b): (f64, f64)) -> f64 {
        0.5 * (loss.value_and_derivative(y, a).1 + loss.value_and_derivative(y, b).1)
    }

    #[test]
    fn the_relative_loss_is_unbiased_by_noisy_targets_where_the_log_loss_is_not() {
        // A dark value seen through Monte Carlo noise: 0.02 ± 0.015, the mean 0.02.
        let noisy = (0.005, 0.035);
        // The relative loss's steps vanish at the mean; the log loss's push below it.
        assert!(mean_derivative(Loss::Relative, 0.02, noisy).abs() < 1e-12);
        assert!(mean_derivative(Loss::Log, 0.02, noisy) > 1.0);
        let (mut lo, mut hi) = (0.0, 0.02);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if mean_derivative(Loss::Log, mid, noisy) > 0.0 { hi = mid } else { lo = mid }
        }
        // exp(E[ln(t + ε)]) − ε = sqrt(0.015 · 0.045) − 0.01 = 0.01598: 20 % below the mean.
        assert!((lo - 0.01598).abs() < 1e-4, "{lo}");
        // Its small errors are weighted as the log loss's: relative to the value.
        for (y, t) in [(0.0101, 0.01), (0.505, 0.5)] {
            let (r, l) = (Loss::Relative.value_and_derivative(y, t).0, Loss::Log.value_and_derivative(y, t).0);
            assert!((r / l - 1.0).abs() < 0.02, "{r} vs {l}");
        }
        assert_eq!(Loss::Relative.value_and_derivative(0.3, 0.3), (0.0, 0.0));
        assert!(Loss::parse("relative").unwrap() == Loss::Relative && Loss::parse("rel").is_err());
    }

    #[test]
    fn the_cosine_falls_from_the_rate_to_the_floor() {
        let s = Schedule::Cosine { epochs: 4, floor: 1e-5 };
        assert_eq!(s.rate(1e-3, 0.0), 1e-3);
        assert!((s.rate(1e-3, 2.0) - (1e-5 + 0.5 * (1e-3 - 1e-5))).abs() < 1e-15);
        assert!((s.rate(1e-3, 4.0) - 1e-5).abs() < 1e-15);
        assert!((s.rate(1e-3, 9.0) - 1e-5).abs() < 1e-15);
        assert!(s.rate(1e-3, 1.0) > s.rate(1e-3, 1.5));
        assert_eq!(Schedule::Constant.rate(2e-3, 7.0), 2e-3);
    }
}
