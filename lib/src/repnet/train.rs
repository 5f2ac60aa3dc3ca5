//! Training: samples drawn at random over positions and blur levels together (§3.1.2), optional
//! super-sampling of the finest level (§3.1.3), MSE loss, Adam, and the cosine schedule of Eq. 1.15
//! per step from `learning_rate` to 1/100 of it, with optional warm restarts.
//!
//! A step splits its batch into one chunk per thread; each chunk runs its forward and backward pass
//! into its own gradient buffer, and one parallel pass sums the buffers and applies Adam.

use super::model::{Model, Representation, Scratch};
use super::sampling::SamplePlan;
use crate::nn::adam::Adam;
use crate::rng::Pcg32;
use crate::{Error, Result};
use rayon::prelude::*;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::time::Instant;

/// Offset of the super-samples from the cell centre, in cells, per axis (near the corners).
pub const SUPER_SAMPLE_OFFSET: f64 = 0.375;

/// Gridded training data: an image (2D) or a volume (3D) at several blur levels.
#[derive(Debug, Clone)]
pub struct GridData {
    /// (H, W) or (z, y, x).
    pub shape: Vec<usize>,
    /// Gaussian SD of each level in cells.
    pub level_sd: Vec<f64>,
    pub outputs: usize,
    /// (level, cell, output), in data units.
    pub values: Vec<f32>,
    /// The value range per output for PSNR and normalised RMSE (1 for images, the maximum for volumes).
    pub peak: Vec<f32>,
    /// Clip predictions to [0, peak] before measuring (images).
    pub clip: bool,
    /// A volume whose six faces hold 0 at every level and output (a Gaussian pyramid's border
    /// reset): a value the representation need not learn, so it is trained inside them only and
    /// the stencil source answers them with 0 (`Domain::zero_faces`).
    pub zero_faces: bool,
}

impl GridData {
    pub fn cells(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn levels(&self) -> usize {
        self.level_sd.len()
    }

    /// Per output: the maximum over all levels and cells (0 for an all-zero channel).
    pub fn output_max(&self) -> Vec<f32> {
        let mut max = vec![0.0f32; self.outputs];
        for row in self.values.chunks_exact(self.outputs) {
            for (m, &v) in max.iter_mut().zip(row) {
                *m = m.max(v);
            }
        }
        max
    }

    /// The cells the representation stands for, in C order: all of them, or those off the faces
    /// of a volume with zero faces.
    pub fn represented_cells(&self) -> Vec<usize> {
        match (self.zero_faces, self.volume_shape()) {
            (true, Some(shape)) => super::sampling::interior_cells(shape).collect(),
            _ => (0..self.cells()).collect(),
        }
    }

    /// Per level, the cells of a volume that the stencils of `centres` reach
    /// ([`super::stencil_region`]), less the faces of a volume with zero faces.
    pub fn stencil_region(&self, centres: &[[usize; 3]]) -> Result<Vec<Vec<u32>>> {
        let shape = self.volume_shape().ok_or_else(|| Error::invalid("a stencil region needs a volume"))?;
        let mut region = super::stencil_region(shape, centres, self.levels());
        if self.zero_faces {
            super::drop_faces(shape, &mut region);
        }
        Ok(region)
    }

    /// Per level, the cells trained on: the stencil region of `centres` if given, else the
    /// interior of a volume with zero faces; `None`: every cell.
    pub fn training_region(&self, centres: Option<&[[usize; 3]]>) -> Result<Option<Vec<Vec<u32>>>> {
        Ok(match (centres, self.volume_shape()) {
            (Some(centres), _) => Some(self.stencil_region(centres)?),
            (None, Some(shape)) if self.zero_faces => Some(super::interior_region(shape, self.levels())),
            (None, _) => None,
        })
    }

    /// (z, y, x) of volume data; `None` for an image.
    fn volume_shape(&self) -> Option<[usize; 3]> {
        match self.shape.as_slice() {
            &[nz, ny, nx] => Some([nz, ny, nx]),
            _ => None,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.values.len() != self.levels() * self.cells() * self.outputs || self.levels() == 0 {
            return Err(Error::invalid("training data: values do not match shape × levels × outputs"));
        }
        if self.values.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid("training data: values are not all finite"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Epochs (passes over every sample); with a time budget, an upper limit.
    pub epochs: usize,
    /// Seconds; the schedule runs on elapsed time and training ends inside the budget. It depends
    /// on the machine and its load: `sample_budget` is the reproducible budget.
    pub time_budget_s: Option<f64>,
    /// Training samples; the schedule runs on samples drawn and training ends after exactly this
    /// many (the last batch cut short). The same seed and budget give the same weights whatever
    /// the machine, its load or the thread count. With `time_budget_s` as well, the first reached.
    pub sample_budget: Option<u64>,
    pub seed: u64,
    /// Where to write checkpoints (the model files), and how often.
    pub checkpoint_dir: Option<PathBuf>,
    pub checkpoint_every_s: f64,
    /// Evaluate (PSNR per level, MAPE) about this often, on at most `eval_cells` cells per level.
    pub eval_every_s: f64,
    pub eval_cells: usize,
    pub quiet: bool,
    /// Which samples an epoch holds (default: every cell of every level, as the thesis).
    pub plan: SamplePlan,
    /// Per level, the cells to report `region_nrmse` over; `None`: the plan's region, if any.
    pub eval_region: Option<Vec<Vec<u32>>>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            epochs: 1,
            time_budget_s: None,
            sample_budget: None,
            seed: 0,
            checkpoint_dir: None,
            checkpoint_every_s: 60.0,
            eval_every_s: 5.0,
            eval_cells: 1 << 16,
            quiet: true,
            plan: SamplePlan::default(),
            eval_region: None,
        }
    }
}

/// The most chunks a batch is split into (one gradient buffer each), run on the rayon threads.
pub const MAX_CHUNKS: usize = 8;

/// Errors of one level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelMetrics {
    /// Mean squared error relative to the peak².
    pub mse: f64,
    /// −10·log10(mse).
    pub psnr: f64,
    /// RMSE / peak (thesis Table 5.9's normalised RMSE).
    pub nrmse: f64,
    /// Keras's MAPE in percent, on the network's normalised outputs (as the thesis logged it).
    pub mape: f64,
    /// The mean over the cells of each cell's own PSNR, −10·log10 of its squared error averaged
    /// over its outputs, on the network's normalised outputs (`output_range`): what a Keras metric
    /// function that returns one value per sample reports. It is not a PSNR of the image (the mean
    /// of logarithms is at least the logarithm of the mean), but it is the number the thesis's
    /// Table 5.1 result (33.8 dB) matches; docs/repnet.md, "Table 5.1 at the thesis's settings".
    /// A cell's squared error is floored at [`PER_SAMPLE_MSE_FLOOR`].
    pub psnr_per_sample: f64,
}

/// The least squared error of one cell in [`LevelMetrics::psnr_per_sample`] (100 dB), so that an
/// exactly reproduced cell does not make the mean infinite.
pub const PER_SAMPLE_MSE_FLOOR: f64 = 1e-10;

#[derive(Debug, Clone)]
pub struct TrainSummary {
    pub steps: u64,
    pub samples: u64,
    pub epochs: f64,
    pub seconds: f64,
    /// Training samples per second (evaluation and checkpoints excluded).
    pub samples_per_s: f64,
    pub final_loss: f64,
    /// Errors per level over (a random subset of at most `eval_cells` of) the whole grid.
    pub levels: Vec<LevelMetrics>,
    /// With a region in the plan: errors per level over (a subset of) that level's region.
    pub region_levels: Option<Vec<LevelMetrics>>,
}

/// The last line of a representation network's `log.jsonl`, written when its training finished
/// (`train-repnet`), and read back by `compare` for Config C's training epochs and time.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainingDone {
    /// Always `"done"`: the other lines of the log are progress and evaluation events.
    pub event: String,
    pub steps: u64,
    pub samples: u64,
    pub epochs: f64,
    pub seconds: f64,
    pub samples_per_s: f64,
    pub loss: f64,
    /// PSNR per level (`null` where the level is reproduced exactly).
    pub psnr: Vec<Option<f64>>,
    /// Per level: the mean of the cells' own PSNRs (`LevelMetrics::psnr_per_sample`); absent in
    /// logs written before it was recorded.
    #[serde(default)]
    pub psnr_per_sample: Vec<f64>,
    pub nrmse: Vec<f64>,
    /// Per level over the stencil region, when the plan has one.
    pub region_nrmse: Option<Vec<f64>>,
}

impl TrainingDone {
    pub const EVENT: &str = "done";

    pub fn of(summary: &TrainSummary) -> TrainingDone {
        TrainingDone {
            event: Self::EVENT.into(),
            steps: summary.steps,
            samples: summary.samples,
            epochs: summary.epochs,
            seconds: summary.seconds,
            samples_per_s: summary.samples_per_s,
            loss: summary.final_loss,
            psnr: summary.levels.iter().map(|m| Some(m.psnr).filter(|p| p.is_finite())).collect(),
            psnr_per_sample: summary.levels.iter().map(|m| m.psnr_per_sample).collect(),
            nrmse: summary.levels.iter().map(|m| m.nrmse).collect(),
            region_nrmse: summary.region_levels.as_ref().map(|r| r.iter().map(|m| m.nrmse).collect()),
        }
    }

    /// The last `done` line of a log's text; a line cut short by an interrupted run is skipped,
    /// a whole `done` line that is not this record is an error.
    pub fn last_in(log: &std::path::Path, text: &str) -> Result<Option<TrainingDone>> {
        #[derive(serde::Deserialize)]
        struct Event {
            event: Option<String>,
        }
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate().rev() {
            let Ok(Event { event }) = serde_json::from_str::<Event>(line) else { continue };
            if event.as_deref() == Some(Self::EVENT) {
                return serde_json::from_str(line)
                    .map(Some)
                    .map_err(|e| Error::format(log, format!("line {}: not a finished training's record: {e}", i + 1)));
            }
        }
        Ok(None)
    }
}

/// Eq. 1.15 with ε_min = ε_max/100 and `restarts` warm restarts over `progress` ∈ [0, 1].
pub fn learning_rate(max: f64, progress: f64, restarts: usize) -> f64 {
    let min = max / 100.0;
    let cycles = (restarts + 1) as f64;
    let p = progress.clamp(0.0, 1.0) * cycles;
    let t = if p >= cycles { 1.0 } else { p.fract() };
    min + 0.5 * (max - min) * (1.0 + (std::f64::consts::PI * t).cos())
}

/// Builds the inputs and targets of sample indices: for the MLP its encoding, from per-axis sin/cos
/// tables; for the grid its query.
struct Sampler {
    dims: usize,
    shape: Vec<usize>,
    cells: usize,
    levels: usize,
    outputs: usize,
    /// MLP only: per axis, for index i and variant v (0 centre, 1 −offset, 2 +offset), 1 + 2L
    /// values: the position, then (sin, cos) per frequency.
    tables: Vec<Vec<f32>>,
    /// MLP only: per level, attenuation j·d + a.
    attenuation: Vec<Vec<f32>>,
    /// Per level: the SD per axis in normalised units.
    sigma: Vec<Vec<f32>>,
    /// Normalised targets (level, cell, output).
    targets: Vec<f32>,
    samples: usize,
    freqs: usize,
}

impl Sampler {
    fn new(model: &Model, data: &GridData, super_sampling: bool) -> Sampler {
        let d = data.shape.len();
        let (tables, attenuation, freqs) = match &model.representation {
            Representation::Mlp(network) => {
                let enc = &network.encoding;
                let l = enc.frequencies.len();
                let tables = data
                    .shape
                    .iter()
                    .map(|&n| {
                        let mut t = Vec::with_capacity(n * 3 * (1 + 2 * l));
                        for i in 0..n {
                            for off in [0.0, -SUPER_SAMPLE_OFFSET, SUPER_SAMPLE_OFFSET] {
                                let p = ((i as f64 + 0.5 + off) / n as f64) as f32;
                                t.push(p);
                                for &w in &enc.frequencies {
                                    let (s, c) = (w * p as f64).sin_cos();
                                    t.push(s as f32);
                                    t.push(c as f32);
                                }
                            }
                        }
                        t
                    })
                    .collect();
                let attenuation = (0..data.levels())
                    .map(|lv| {
                        let mut a = vec![0.0; d * l];
                        enc.attenuation(&model.level_sigma(lv), &mut a);
                        a
                    })
                    .collect();
                (tables, attenuation, l)
            }
            Representation::Grid(_) => (Vec::new(), Vec::new(), 0),
        };
        let o = data.outputs;
        let targets = data
            .values
            .chunks_exact(o)
            .flat_map(|row| (0..o).map(move |c| (c, row[c])))
            .map(|(c, v)| model.normalise(c, v))
            .collect();
        let cells = data.cells();
        let samples = data.levels() * cells + if super_sampling { cells << d } else { 0 };
        Sampler {
            dims: d,
            shape: data.shape.clone(),
            cells,
            levels: data.levels(),
            outputs: o,
            tables,
            attenuation,
            sigma: (0..data.levels()).map(|lv| model.level_sigma(lv)).collect(),
            targets,
            samples,
            freqs,
        }
    }

    /// Writes row `row`'s input and its normalised target (O values) for sample `index`.
    fn fill(&self, rep: &Representation, scratch: &mut Scratch, row: usize, index: usize, target: &mut [f32]) {
        let d = self.dims;
        let (level, cell, corner) = if index < self.levels * self.cells {
            (index / self.cells, index % self.cells, None)
        } else {
            let k = index - self.levels * self.cells;
            (0, k >> d, Some(k & ((1 << d) - 1)))
        };
        let o = self.outputs;
        let t = (level * self.cells + cell) * o;
        target.copy_from_slice(&self.targets[t..t + o]);
        let mut axis_index = [0usize; 3];
        let mut rest = cell;
        for a in (0..d).rev() {
            axis_index[a] = rest % self.shape[a];
            rest /= self.shape[a];
        }
        let variant = |a: usize| corner.map_or(0, |c| 1 + ((c >> (d - 1 - a)) & 1));
        match scratch {
            Scratch::Mlp(ws) => {
                let e = d * (1 + 2 * self.freqs);
                let enc = &mut ws.encoded[row * e..(row + 1) * e];
                let att = &self.attenuation[level];
                let width = 1 + 2 * self.freqs;
                for a in 0..d {
                    let at = (axis_index[a] * 3 + variant(a)) * width;
                    let tab = &self.tables[a][at..at + width];
                    enc[a] = tab[0];
                    for j in 0..self.freqs {
                        let k = att[j * d + a];
                        enc[d + 2 * d * j + a] = tab[1 + 2 * j] * k;
                        enc[d + 2 * d * j + d + a] = tab[2 + 2 * j] * k;
                    }
                }
            }
            Scratch::Grid(_) => {
                let offsets = [0.0, -SUPER_SAMPLE_OFFSET, SUPER_SAMPLE_OFFSET];
                let mut position = [0.0f32; 3];
                for a in 0..d {
                    let n = self.shape[a] as f64;
                    position[a] = ((axis_index[a] as f64 + 0.5 + offsets[variant(a)]) / n) as f32;
                }
                rep.set_query(scratch, row, &position[..d], &self.sigma[level], &mut []);
            }
        }
    }
}

/// Appends the sample indices (of [`Sampler::fill`]'s index space) of one epoch under `plan`,
/// unshuffled: per level its region (or every cell), whole or as a random draw of the level's
/// count, then the super-samples of the finest level's cells.
fn plan_indices(
    plan: &SamplePlan,
    sampler: &Sampler,
    level_sd: &[f64],
    super_sampling: bool,
    rng: &mut Pcg32,
    out: &mut Vec<u32>,
) {
    out.clear();
    let (cells, d) = (sampler.cells, sampler.dims);
    for (level, &sd) in level_sd.iter().enumerate() {
        let pool = plan.pool(level, cells);
        let count = plan.level_count(level, sd, d, cells);
        let cell_at = |k: usize| -> usize { plan.region.as_ref().map_or(k, |r| r[level][k] as usize) };
        if count >= pool {
            out.extend((0..pool).map(|k| (level * cells + cell_at(k)) as u32));
        } else {
            for _ in 0..count {
                let k = ((rng.next_u32() as u64 * pool as u64) >> 32) as usize;
                out.push((level * cells + cell_at(k)) as u32);
            }
        }
    }
    if super_sampling {
        let base = sampler.levels * cells;
        let pool = plan.pool(0, cells);
        for k in 0..pool {
            let cell = plan.region.as_ref().map_or(k, |r| r[0][k] as usize);
            out.extend((0..1usize << d).map(|corner| (base + (cell << d) + corner) as u32));
        }
    }
}

/// Adam over a feature grid's tables, whose gradient arrives as per-worker lists of rows: one dense
/// buffer holds their sum, instead of one buffer per worker (the tables are most of the
/// parameters, a step touches few of their rows). Every row steps, touched or not: lazy Adam,
/// which steps only the touched rows, gave 3× the level-0 error of sphere5mm9 after 20 M samples
/// (docs/repnet.md, section 5), as a row seen once then moves one step instead of coasting on its
/// moments.
struct TableOptimiser {
    adam: Adam,
    /// The summed gradient of the rows touched this step (zero elsewhere).
    gradient: Vec<f32>,
    touched: Vec<u32>,
    is_touched: Vec<bool>,
}

impl TableOptimiser {
    fn new(grid: &super::grid::FeatureGrid, dense: &Adam) -> Self {
        let mut adam = Adam::new(grid.decoder_offset, dense.learning_rate);
        (adam.beta2, adam.epsilon) = (dense.beta2, dense.epsilon);
        TableOptimiser {
            adam,
            gradient: vec![0.0; grid.decoder_offset],
            touched: Vec::new(),
            is_touched: vec![false; grid.table_rows()],
        }
    }

    /// Sums the workers' lists in worker order (so the sums do not depend on the threads) and
    /// steps.
    fn step<'a>(&mut self, grid: &mut super::grid::FeatureGrid, workers: impl Iterator<Item = &'a Scratch>, lr: f64) {
        let f = grid.config.encoding.features_per_level;
        for scratch in workers {
            let Scratch::Grid(ws) = scratch else { unreachable!("a grid's worker holds a grid workspace") };
            for (&row, values) in ws.table_rows.iter().zip(ws.table_grads.chunks_exact(f)) {
                if !std::mem::replace(&mut self.is_touched[row as usize], true) {
                    self.touched.push(row);
                }
                for (g, &v) in self.gradient[row as usize * f..(row as usize + 1) * f].iter_mut().zip(values) {
                    *g += v;
                }
            }
        }
        let tables = grid.decoder_offset;
        self.adam.step_summed(&mut grid.params[..tables], &[&self.gradient], lr);
        for &row in &self.touched {
            self.is_touched[row as usize] = false;
            self.gradient[row as usize * f..(row as usize + 1) * f].fill(0.0);
        }
        self.touched.clear();
    }
}

struct Worker {
    ws: Scratch,
    grad: Vec<f32>,
    target: Vec<f32>,
    loss: f64,
}

/// Errors per level at the centres of `cells` (cell indices; all cells when `None`).
pub fn evaluate(model: &Model, data: &GridData, cells: Option<&[usize]>) -> Vec<LevelMetrics> {
    let all: Vec<usize>;
    let cells = match cells {
        Some(c) => c,
        None => {
            all = (0..data.cells()).collect();
            &all
        }
    };
    (0..data.levels()).map(|level| level_metrics(model, data, level, cells)).collect()
}

/// Errors per level, each level at the centres of its own cells (`cells[level]`).
pub fn evaluate_per_level(model: &Model, data: &GridData, cells: &[Vec<usize>]) -> Vec<LevelMetrics> {
    assert_eq!(cells.len(), data.levels(), "evaluate_per_level: one cell list per level");
    (0..data.levels()).map(|level| level_metrics(model, data, level, &cells[level])).collect()
}

/// Errors of one level at the centres of `cells`.
pub fn level_metrics(model: &Model, data: &GridData, level: usize, cells: &[usize]) -> LevelMetrics {
    let d = data.shape.len();
    let o = data.outputs;
    let mut positions = Vec::with_capacity(cells.len() * d);
    let mut idx = vec![0usize; d];
    for &cell in cells {
        let mut rest = cell;
        for a in (0..d).rev() {
            idx[a] = rest % data.shape[a];
            rest /= data.shape[a];
        }
        for (&i, &n) in idx.iter().zip(&data.shape) {
            positions.push(((i as f64 + 0.5) / n as f64) as f32);
        }
    }
    let pred = model.query_normalised(&positions, &model.level_sigma(level));
    let (mut se, mut ape, mut per_sample) = (0.0f64, 0.0f64, 0.0f64);
    for (k, &cell) in cells.iter().enumerate() {
        let base = (level * data.cells() + cell) * o;
        let mut se_normalised = 0.0f64;
        for c in 0..o {
            let yn = pred[k * o + c];
            let truth = data.values[base + c];
            let tn = model.normalise(c, truth);
            ape += ((yn - tn).abs() / tn.abs().max(1e-7)) as f64;
            se_normalised += ((yn - tn) as f64).powi(2);
            let peak = data.peak[c];
            if peak > 0.0 {
                let mut y = model.denormalise(c, yn);
                if data.clip {
                    y = y.clamp(0.0, peak);
                }
                se += (((y - truth) / peak) as f64).powi(2);
            }
        }
        per_sample += -10.0 * (se_normalised / o.max(1) as f64).max(PER_SAMPLE_MSE_FLOOR).log10();
    }
    let count = (cells.len() * o).max(1) as f64;
    let mse = se / count;
    LevelMetrics {
        mse,
        psnr: -10.0 * mse.max(1e-30).log10(),
        nrmse: mse.sqrt(),
        mape: 100.0 * ape / count,
        psnr_per_sample: per_sample / cells.len().max(1) as f64,
    }
}

/// At most `max` distinct cells drawn at random from `pool` (all of it when it is small enough), sorted.
pub fn subsample(pool: &[usize], max: usize, seed: u64, key: u64) -> Vec<usize> {
    if pool.len() <= max {
        return pool.to_vec();
    }
    let mut r = Pcg32::keyed(seed, [0x6576_616c, pool.len() as u64, key]);
    let mut v: Vec<usize> = (0..max).map(|_| pool[(r.uniform() * pool.len() as f64) as usize]).collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// Trains `model` on `data`; `sink` receives every log record (also sent to `log`).
pub fn train(
    model: &mut Model,
    data: &GridData,
    options: &TrainOptions,
    log: &crate::log::Log,
    sink: &mut dyn FnMut(&Value) -> Result<()>,
) -> Result<TrainSummary> {
    data.validate()?;
    if data.shape != model.domain.shape || data.outputs != model.outputs() || data.level_sd != model.domain.level_sd {
        return Err(Error::invalid("training data and model disagree in shape, outputs or levels"));
    }
    let config = model.training();
    let sampler = Sampler::new(model, data, config.super_sampling);
    if sampler.samples > u32::MAX as usize {
        let n = sampler.samples;
        return Err(Error::invalid(format!("{n} training samples are too many (at most 2^32)")));
    }
    let plan = &options.plan;
    if let Some(region) = &plan.region
        && (region.len() != data.levels() || region.iter().flatten().any(|&c| c as usize >= data.cells()))
    {
        return Err(Error::invalid("sample plan: the region must list cells of the grid for every level"));
    }
    if let Some(f) = plan.bandwidth_stride
        && !(f.is_finite() && f > 0.0)
    {
        return Err(Error::invalid("sample plan: the bandwidth stride factor must be positive"));
    }
    let mut rng = Pcg32::keyed(options.seed, [0x74_7261_696e, sampler.samples as u64, 1]);
    let mut order: Vec<u32> = if plan.is_plain() {
        (0..sampler.samples as u32).collect()
    } else {
        let mut v = Vec::new();
        plan_indices(plan, &sampler, &data.level_sd, config.super_sampling, &mut rng, &mut v);
        v
    };
    let n = order.len();
    if n == 0 {
        return Err(Error::invalid("sample plan: an epoch holds no samples (empty region?)"));
    }
    let batch = config.batch_size.min(n);
    let steps_per_epoch = n.div_ceil(batch);
    let total_steps = options.epochs.max(1).saturating_mul(steps_per_epoch) as u64;
    let threads = rayon::current_num_threads().max(1);
    // A batch is split into a fixed number of chunks, whatever the thread count, so that the
    // gradients are summed in the same order (and the weights come out the same) on any machine.
    let chunks = (batch / 16).clamp(1, MAX_CHUNKS);
    let chunk = batch.div_ceil(chunks);
    let o = model.outputs();
    let dense = model.representation.dense_parameters();
    let mut workers: Vec<Worker> = (0..chunks)
        .map(|_| Worker {
            ws: model.representation.workspace(chunk),
            grad: vec![0.0; dense.len()],
            target: vec![0.0; chunk * o],
            loss: 0.0,
        })
        .collect();
    let mut adam = Adam::new(dense.len(), config.learning_rate);
    adam.beta2 = config.beta2;
    adam.epsilon = config.epsilon;
    let mut tables = match &model.representation {
        Representation::Grid(g) => Some(TableOptimiser::new(g, &adam)),
        Representation::Mlp(_) => None,
    };
    let p = model.representation.parameter_count();
    let mut sorted_batch: Vec<u32> = Vec::new();
    let eval_cells = subsample(&data.represented_cells(), options.eval_cells, options.seed, 2);
    if let Some(region) = &options.eval_region
        && (region.len() != data.levels() || region.iter().flatten().any(|&c| c as usize >= data.cells()))
    {
        return Err(Error::invalid("eval region: it must list cells of the grid for every level"));
    }
    let region_eval: Option<Vec<Vec<usize>>> = options.eval_region.as_ref().or(plan.region.as_ref()).map(|r| {
        r.iter()
            .enumerate()
            .map(|(l, cells)| {
                let pool: Vec<usize> = cells.iter().map(|&c| c as usize).collect();
                subsample(&pool, options.eval_cells, options.seed, 3 + l as u64)
            })
            .collect()
    });
    let start = Instant::now();
    let mut overhead = 0.0f64; // seconds spent evaluating and checkpointing
    let mut last_eval = 0.0f64;
    let mut last_checkpoint = 0.0f64;
    let (mut step, mut samples) = (0u64, 0u64);
    let (mut loss_sum, mut loss_steps) = (0.0f64, 0u64);
    let mut last_loss = f64::NAN;
    let bar = log.progress(1000, "train-repnet");
    let budget = options.time_budget_s;
    let sample_budget = options.sample_budget;
    if sample_budget == Some(0) {
        return Err(Error::invalid("the sample budget must be at least 1"));
    }
    let mut lr = config.learning_rate;
    sink(&json!({"event": "start", "samples_per_epoch": n, "batch_size": batch, "steps_per_epoch": steps_per_epoch,
        "parameters": p, "threads": threads, "chunks": chunks, "time_budget_s": budget, "sample_budget": sample_budget,
        "epochs": options.epochs}))?;
    'outer: loop {
        if !plan.is_plain() && step > 0 {
            plan_indices(plan, &sampler, &data.level_sd, config.super_sampling, &mut rng, &mut order);
        }
        // A fresh permutation per epoch (Fisher–Yates).
        for i in (1..n).rev() {
            let j = ((rng.next_u32() as u64 * (i as u64 + 1)) >> 32) as usize;
            order.swap(i, j);
        }
        for s in 0..steps_per_epoch {
            let elapsed = start.elapsed().as_secs_f64();
            // Samples first: with both budgets the schedule follows the samples unless time
            // runs out first.
            let progress = match (sample_budget, budget) {
                (Some(b), Some(t)) => (samples as f64 / b as f64).max(elapsed / t),
                (Some(b), None) => samples as f64 / b as f64,
                (None, Some(t)) => elapsed / t,
                (None, None) => step as f64 / total_steps as f64,
            };
            if progress >= 1.0 || step >= total_steps {
                break 'outer;
            }
            lr = learning_rate(config.learning_rate, progress, config.restarts);
            let lo = s * batch;
            let mut hi = (lo + batch).min(n);
            if let Some(b) = sample_budget {
                hi = hi.min(lo + (b - samples) as usize);
            }
            let indices: &[u32] = if tables.is_some() {
                // A grid's batch in index order (level, then cell): neighbouring samples read and
                // update neighbouring table rows, which keeps the gathers and the gradient sums in
                // cache. The batch's gradient is the same sum in another (fixed) order.
                sorted_batch.clear();
                sorted_batch.extend_from_slice(&order[lo..hi]);
                sorted_batch.sort_unstable();
                &sorted_batch
            } else {
                &order[lo..hi]
            };
            let m = hi - lo;
            let scale = 2.0 / (m * o) as f32;
            workers.par_iter_mut().enumerate().for_each(|(k, w)| {
                let a = (k * chunk).min(m);
                let b = ((k + 1) * chunk).min(m);
                let rows = b - a;
                w.loss = 0.0;
                if rows == 0 {
                    w.grad.fill(0.0);
                    if let Scratch::Grid(ws) = &mut w.ws {
                        ws.table_rows.clear();
                        ws.table_grads.clear();
                    }
                    return;
                }
                let rep = &model.representation;
                for (r, &idx) in indices[a..b].iter().enumerate() {
                    sampler.fill(rep, &mut w.ws, r, idx as usize, &mut w.target[r * o..(r + 1) * o]);
                }
                rep.forward(&mut w.ws, rows);
                let (y, dy) = rep.output_and_gradient(&mut w.ws, rows);
                let mut loss = 0.0f64;
                for ((g, &yv), &t) in dy.iter_mut().zip(y).zip(&w.target[..rows * o]) {
                    let diff = yv - t;
                    loss += (diff * diff) as f64;
                    *g = scale * diff;
                }
                w.loss = loss;
                w.grad.fill(0.0);
                rep.backward_training(&mut w.ws, rows, &mut w.grad);
            });
            let step_loss = workers.iter().map(|w| w.loss).sum::<f64>() / (m * o) as f64;
            if !step_loss.is_finite() {
                return Err(Error::invalid(format!("training diverged at step {step} (loss {step_loss})")));
            }
            let grads: Vec<&[f32]> = workers.iter().map(|w| w.grad.as_slice()).collect();
            adam.step_summed(&mut model.representation.params_mut()[dense.clone()], &grads, lr);
            if let (Some(tables), Representation::Grid(grid)) = (&mut tables, &mut model.representation) {
                tables.step(grid, workers.iter().map(|w| &w.ws), lr);
            }
            loss_sum += step_loss;
            loss_steps += 1;
            step += 1;
            samples += m as u64;
            if step % 16 == 0 {
                bar.set_position((progress * 1000.0) as u64);
                let now = start.elapsed().as_secs_f64();
                if now - last_eval >= options.eval_every_s {
                    let t0 = Instant::now();
                    last_loss = loss_sum / loss_steps.max(1) as f64;
                    let metrics = evaluate(model, data, Some(&eval_cells));
                    let region = region_eval.as_ref().map(|c| evaluate_per_level(model, data, c));
                    record(
                        sink,
                        log,
                        "progress",
                        step,
                        samples,
                        n,
                        last_loss,
                        lr,
                        &metrics,
                        region.as_deref(),
                        now - overhead,
                        now,
                    )?;
                    loss_sum = 0.0;
                    loss_steps = 0;
                    overhead += t0.elapsed().as_secs_f64();
                    last_eval = start.elapsed().as_secs_f64();
                }
                if let Some(dir) = &options.checkpoint_dir
                    && now - last_checkpoint >= options.checkpoint_every_s
                {
                    let t0 = Instant::now();
                    model.save(dir)?;
                    overhead += t0.elapsed().as_secs_f64();
                    last_checkpoint = start.elapsed().as_secs_f64();
                }
            }
        }
    }
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    if loss_steps > 0 {
        last_loss = loss_sum / loss_steps as f64;
    }
    let train_seconds = (seconds - overhead).max(1e-9);
    let metrics = evaluate(model, data, Some(&eval_cells));
    let region_levels = region_eval.as_ref().map(|c| evaluate_per_level(model, data, c));
    record(
        sink,
        log,
        "trained",
        step,
        samples,
        n,
        last_loss,
        lr,
        &metrics,
        region_levels.as_deref(),
        train_seconds,
        seconds,
    )?;
    if let Some(dir) = &options.checkpoint_dir {
        model.save(dir)?;
    }
    Ok(TrainSummary {
        steps: step,
        samples,
        epochs: samples as f64 / n as f64,
        seconds,
        samples_per_s: samples as f64 / train_seconds,
        final_loss: last_loss,
        levels: metrics,
        region_levels,
    })
}

#[allow(clippy::too_many_arguments)]
fn record(
    sink: &mut dyn FnMut(&Value) -> Result<()>,
    log: &crate::log::Log,
    event: &str,
    step: u64,
    samples: u64,
    per_epoch: usize,
    loss: f64,
    lr: f64,
    metrics: &[LevelMetrics],
    region: Option<&[LevelMetrics]>,
    train_seconds: f64,
    elapsed: f64,
) -> Result<()> {
    let round = |x: f64, k: f64| (x * k).round() / k;
    let psnr: Vec<f64> = metrics.iter().map(|m| round(m.psnr, 1e3)).collect();
    let nrmse: Vec<f64> = metrics.iter().map(|m| round(m.nrmse, 1e6)).collect();
    let psnr_per_sample: Vec<f64> = metrics.iter().map(|m| round(m.psnr_per_sample, 1e3)).collect();
    let mape = metrics.iter().map(|m| m.mape).sum::<f64>() / metrics.len().max(1) as f64;
    let fields = json!({
        "step": step, "samples": samples, "epoch": round(samples as f64 / per_epoch as f64, 1e3),
        "loss": loss, "psnr": psnr, "psnr_per_sample": psnr_per_sample, "nrmse": nrmse, "mape": round(mape, 1e4), "lr": lr,
        "samples_per_s": round(samples as f64 / train_seconds.max(1e-9), 1.0), "elapsed_s": round(elapsed, 1e3),
    });
    let mut fields = fields;
    if let Some(r) = region {
        fields["region_nrmse"] = json!(r.iter().map(|m| round(m.nrmse, 1e6)).collect::<Vec<f64>>());
    }
    let mut line = json!({"event": event});
    line.as_object_mut().unwrap().extend(fields.as_object().unwrap().clone());
    sink(&line)?;
    log.event(event, fields);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_schedule_with_restarts() {
        assert!((learning_rate(1.0, 0.0, 0) - 1.0).abs() < 1e-12);
        assert!((learning_rate(1.0, 1.0, 0) - 0.01).abs() < 1e-12);
        assert!((learning_rate(1.0, 0.5, 0) - 0.505).abs() < 1e-12);
        // One restart: back to the maximum at the half.
        assert!((learning_rate(1.0, 0.5, 1) - 1.0).abs() < 1e-12);
        assert!((learning_rate(1.0, 0.25, 1) - 0.505).abs() < 1e-12);
        assert!((learning_rate(1.0, 1.0, 1) - 0.01).abs() < 1e-12);
    }

    /// A network whose weights are all zero outputs sigmoid(0) = 0.5 everywhere; every metric is
    /// then known in closed form, the per-sample PSNR (the mean of the cells' own PSNRs, on the
    /// normalised outputs) included.
    #[test]
    fn per_sample_psnr_is_the_mean_of_the_cells_own_psnr() {
        use super::super::config::Config;
        use super::super::model::Domain;
        let config = Config {
            posenc_size: 2,
            posenc_scale: 2.0,
            layer_depth: 2,
            layer_width: 4,
            skip_connection: 0,
            layer_depth_2: 0,
            layer_width_2: 0,
            output_dimensions: 2,
            batch_size: 4,
            learning_rate: 1e-3,
            final_activation: "sigmoid".into(),
            log: "No log".into(),
            input_dimensions: Some(2),
            epochs: 1,
            restarts: 0,
            super_sampling: false,
            output_range: [0.0, 1.0],
        };
        // 1 × 2 cells, 2 outputs, maxima 1: cell 0 = (0.5, 0.4), cell 1 = (1.0, 1.0).
        let values = vec![0.5, 0.4, 1.0, 1.0];
        let data = GridData {
            shape: vec![1, 2],
            level_sd: vec![0.0],
            outputs: 2,
            values,
            peak: vec![1.0; 2],
            clip: false,
            zero_faces: false,
        };
        let domain = Domain {
            kind: "image".into(),
            shape: vec![1, 2],
            level_sd: vec![0.0],
            output_max: data.output_max(),
            output_names: vec!["a".into(), "b".into()],
            source: "test".into(),
            zero_faces: false,
        };
        let mut model = Model::new(&config.into(), domain, 1).unwrap();
        model.representation.params_mut().fill(0.0);
        let m = level_metrics(&model, &data, 0, &[0, 1]);
        // Squared errors: cell 0 (0, 0.01), cell 1 (0.25, 0.25).
        let (mse0, mse1): (f64, f64) = (0.01 / 2.0, 0.25);
        let mse: f64 = (0.01 + 0.5) / 4.0;
        assert!((m.psnr - -10.0 * mse.log10()).abs() < 1e-5, "{m:?}");
        let per_sample = -5.0 * (mse0.log10() + mse1.log10());
        assert!((m.psnr_per_sample - per_sample).abs() < 1e-5, "{m:?}");
        assert!(m.psnr_per_sample > m.psnr + 5.0, "{m:?}");
        // An exactly reproduced cell counts as 100 dB (the floor), not as infinity.
        let exact = GridData { values: vec![0.5, 0.5, 0.5, 0.5], ..data };
        let m = level_metrics(&model, &exact, 0, &[0, 1]);
        assert!((m.psnr_per_sample - 100.0).abs() < 1e-9, "{m:?}");
    }
}

#[cfg(test)]
mod done_record_tests {
    use super::TrainingDone;
    use std::path::Path;

    #[test]
    fn the_last_done_line_is_read_and_a_cut_line_skipped() {
        let done = TrainingDone {
            event: "done".into(),
            steps: 10,
            samples: 100,
            epochs: 1.5,
            seconds: 2.0,
            samples_per_s: 50.0,
            loss: 0.1,
            psnr: vec![Some(30.0), None],
            psnr_per_sample: vec![41.0, 100.0],
            nrmse: vec![0.01, 0.0],
            region_nrmse: None,
        };
        let line = serde_json::to_string(&done).unwrap();
        let text = format!("{{\"event\":\"progress\",\"epoch\":1}}\n{line}\n{{\"event\":\"do");
        assert_eq!(TrainingDone::last_in(Path::new("log.jsonl"), &text).unwrap(), Some(done));
        assert_eq!(TrainingDone::last_in(Path::new("log.jsonl"), "{\"event\":\"progress\"}\n").unwrap(), None);
        let e = TrainingDone::last_in(Path::new("log.jsonl"), "{\"event\":\"done\",\"steps\":1}\n").unwrap_err();
        assert!(e.to_string().contains("log.jsonl: line 1") && e.to_string().contains("samples"), "{e}");
    }
}
