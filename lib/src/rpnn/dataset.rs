//! The appearance network's training data: the folders of `make-training-set` (DIR/manifest.json,
//! DIR/volumes/<id>.npy, DIR/<id>_positions.npy (K, 3) int32, DIR/<id>_appearance.npy (K, 3)
//! float32, DIR/<id>_stderr.npy), with stencils computed when they are needed, never all held.
//!
//! A stencil is 8,748 floats (35 KB) per voxel: a million voxels would need 35 GB. What is held
//! instead is each volume's stencil *source* ([`StencilInput`]): its label-count summed-area
//! tables (Config A's box stencils, 4 B per voxel and label that scatters or absorbs), its
//! Gaussian pyramid (Config B, 216 B per voxel) or its representation networks with the values at
//! the distinct cell centres of its voxels (Config C). Sources are built on demand and held in a
//! [`SourceCache`] up to a byte budget; a batch's stencils are filled from them in parallel.
//!
//! A *sample* is one (voxel, channel): sample s = 3·voxel + channel, whose input is that channel's
//! 2,916 floats of the voxel's stencil.
//!
//! The validation split is by volume and does not depend on the training seed: volumes are ranked
//! by a hash of (set seed, id) and the first round(fraction · volumes) (at least one when the
//! fraction is positive and there are two or more volumes; never all) validate.

use super::{INPUTS, Predict};
use crate::filters::pyramid::{Kernel, PyramidSettings, block_offset, build_pyramid, pyramid_shape};
use crate::generate::training_set::{MANIFEST_FILE, TrainingManifest};
use crate::io::npy::read_array_shaped;
use crate::materials::{CHANNELS, Materials};
use crate::metrics::input::Inputs;
use crate::metrics::stats::{mean_square_noise, noise_free_rmse};
use crate::metrics::{Options, compare};
use crate::repnet::RepnetStencils;
use crate::rng::splitmix64;
use crate::stencil::{BoxStencils, GaussStencils, StencilSource, VALUES_PER_VOXEL, compute_stencils, read_positions};
use crate::volume::Volume;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Key of the validation ranking.
const SPLIT_KEY: u64 = 0x5641_4C49_4441_5445;
/// Voxels whose stencils are filled at once when a model is evaluated.
const EVAL_CHUNK: usize = 512;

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
    let manifest = TrainingManifest::read(dir)?;
    let manifest_path = dir.join(MANIFEST_FILE);
    if manifest.items.is_empty() {
        return Err(Error::format(&manifest_path, "the training set has no items"));
    }
    let mut files = Vec::with_capacity(manifest.items.len());
    for item in &manifest.items {
        let path = |key: &str, name: &str| -> Result<PathBuf> {
            let p = dir.join(name);
            if !p.is_file() {
                return Err(Error::format(
                    &p,
                    format!("missing: field `{key}` of item {:?} of {} lists it", item.id, manifest_path.display()),
                ));
            }
            Ok(p)
        };
        files.push(ItemFiles {
            volume: path("volume", &item.volume)?,
            positions: path("positions", &item.positions)?,
            appearance: path("appearance", &item.appearance)?,
            stderr: match &item.stderr {
                Some(name) => Some(path("stderr", name)?),
                None => None,
            },
            id: item.id.clone(),
        });
    }
    let materials = manifest.materials_file().map(|m| {
        let p = PathBuf::from(m);
        if p.is_file() { p } else { dir.join(m) }
    });
    Ok(SetFiles { dir: dir.to_path_buf(), seed: manifest.seed, materials, items: files })
}

/// Where a [`Dataset`]'s stencils come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// The stencil source by name (box, gauss or repnet) with the representation networks' folder.
    pub fn from_args(source: &str, repnet_models: Option<&Path>) -> Result<StencilInput> {
        match (source, repnet_models) {
            ("box", None) => Ok(StencilInput::Box),
            ("gauss", None) => Ok(StencilInput::Gauss),
            ("repnet", Some(dir)) => Ok(StencilInput::Repnet(dir.to_path_buf())),
            ("repnet", None) => {
                Err(Error::setting("representation networks", "representation-network stencils need their folder"))
            }
            ("box" | "gauss", Some(_)) => {
                Err(Error::setting("representation networks", "only representation-network stencils use them"))
            }
            (other, _) => {
                Err(Error::setting("stencil source", format!("'{other}' is not a source: give box, gauss or repnet")))
            }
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

    /// Bytes the source of `volume` with `labels` scattering or absorbing labels and `positions`
    /// voxels holds (an upper bound for the representation networks' table).
    pub fn source_bytes(&self, volume: &Volume, labels: usize, positions: usize) -> usize {
        let corners: usize = volume.shape.iter().map(|n| n + 1).product();
        match self {
            StencilInput::Box => corners * labels * std::mem::size_of::<u32>(),
            StencilInput::Gauss => pyramid_shape(volume).iter().product::<usize>() * std::mem::size_of::<f32>(),
            // Per level and cell centre: an 8-byte key and (σs, σa) of each channel.
            StencilInput::Repnet(_) => positions * VALUES_PER_VOXEL / CHANNELS / 2 * (8 + 4 * 2 * CHANNELS),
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
    pub volume: PathBuf,
    /// Index of its set in the dataset (for the set's materials).
    #[serde(skip)]
    pub set_index: usize,
    pub shape: [usize; 3],
    /// Rank key of the validation split.
    #[serde(skip)]
    pub split_key: u64,
    /// Its voxels' indices in the dataset.
    pub voxels: Range<usize>,
    /// The ground truth's per-value standard error, where the set lists one.
    pub stderr: Option<PathBuf>,
    /// Bytes its stencil source holds.
    pub source_bytes: usize,
    pub validation: bool,
}

/// Every volume's sampled voxels and their Monte Carlo targets; the stencils come from
/// [`SourceCache`].
pub struct Dataset {
    /// N voxels: (z, y, x) in their volume.
    pub positions: Vec<[usize; 3]>,
    /// N voxels × 3: linear R, G, B.
    pub targets: Vec<f32>,
    /// N voxels: index of the voxel's volume in `volumes`.
    pub voxel_volume: Vec<u32>,
    pub volumes: Vec<VolumeSamples>,
    pub input: StencilInput,
    materials: Vec<Materials>,
}

impl Dataset {
    /// Reads the sets: each volume's positions, ground truth and shape, with its labels checked
    /// against the materials (`materials` overrides the sets' own). `on_volume(done, total)`
    /// reports progress. Every file of every set is checked to exist before any volume is read.
    pub fn load(
        dirs: &[PathBuf],
        materials: Option<&Path>,
        input: &StencilInput,
        on_volume: &mut dyn FnMut(usize, usize),
    ) -> Result<Self> {
        if dirs.is_empty() {
            return Err(Error::setting("training sets", "none given"));
        }
        let sets = dirs.iter().map(|d| read_set(d)).collect::<Result<Vec<_>>>()?;
        let total: usize = sets.iter().map(|s| s.items.len()).sum();
        let mut data = Dataset {
            positions: Vec::new(),
            targets: Vec::new(),
            voxel_volume: Vec::new(),
            volumes: Vec::new(),
            input: input.clone(),
            materials: Vec::new(),
        };
        let mut done = 0;
        for (set_index, set) in sets.iter().enumerate() {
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
                let present = volume.labels_present();
                let labels = (0..=255u8)
                    .filter(|&l| present[l as usize] && (0..CHANNELS).any(|c| mats.coefficients(l, c) != (0.0, 0.0)))
                    .count();
                let start = data.voxels();
                data.voxel_volume.extend(std::iter::repeat_n(data.volumes.len() as u32, k));
                data.positions.extend_from_slice(&positions);
                data.targets.extend_from_slice(&appearance.data);
                data.volumes.push(VolumeSamples {
                    set: set.dir.clone(),
                    id: item.id.clone(),
                    volume: item.volume.clone(),
                    set_index,
                    shape: volume.shape,
                    split_key: splitmix64(splitmix64(set.seed ^ SPLIT_KEY) ^ fnv1a(item.id.as_bytes())),
                    voxels: start..start + k,
                    stderr: item.stderr.clone(),
                    source_bytes: input.source_bytes(&volume, labels, k),
                    validation: false,
                });
                done += 1;
                on_volume(done, total);
            }
            data.materials.push(mats);
        }
        if data.volumes.len() > u32::MAX as usize {
            return Err(Error::invalid("more than 2^32 training volumes"));
        }
        Ok(data)
    }

    pub fn voxels(&self) -> usize {
        self.positions.len()
    }

    /// Bytes held for every voxel (positions, targets, volume index), stencils not included.
    pub fn bytes(&self) -> usize {
        self.voxels() * (std::mem::size_of::<[usize; 3]>() + CHANNELS * 4 + 4)
    }

    /// A hash of what the training sees: every volume's set, id, voxel count and split, the
    /// stencil source and the targets' bits. Equal for the same sets loaded twice.
    pub fn fingerprint(&self) -> u64 {
        let mut h = fnv1a(self.input.describe().as_bytes());
        for v in &self.volumes {
            h = splitmix64(h ^ fnv1a(v.set.to_string_lossy().as_bytes()));
            h = splitmix64(h ^ fnv1a(v.id.as_bytes()));
            h = splitmix64(h ^ v.voxels.len() as u64 ^ (u64::from(v.validation) << 63));
        }
        self.targets.chunks(4096).fold(h, |h, c| splitmix64(h ^ fnv1a_f32(c)))
    }

    /// Marks round(`fraction` · volumes) volumes (≥ 1 when `fraction` > 0 and there are ≥ 2
    /// volumes; never all) as validation, by their split key.
    pub fn split(&mut self, fraction: f64) -> Result<()> {
        if !(0.0..1.0).contains(&fraction) {
            return Err(Error::setting("validation fraction", "must be in [0, 1)"));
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

    /// Indices of the training or the validation volumes.
    pub fn volume_indices(&self, validation: bool) -> Vec<usize> {
        (0..self.volumes.len()).filter(|&i| self.volumes[i].validation == validation).collect()
    }

    /// Sample indices (3·voxel + channel) of the training or the validation volumes.
    pub fn samples(&self, validation: bool) -> Vec<u32> {
        self.volumes
            .iter()
            .filter(|v| v.validation == validation)
            .flat_map(|v| (v.voxels.start * CHANNELS) as u32..(v.voxels.end * CHANNELS) as u32)
            .collect()
    }

    /// Builds volume `v`'s stencil source (reads the volume again).
    pub fn source(&self, v: usize) -> Result<Box<dyn StencilSource>> {
        let info = &self.volumes[v];
        let materials = &self.materials[info.set_index];
        let volume = Volume::load_checked(&info.volume, materials)?;
        if volume.shape != info.shape {
            return Err(Error::format(&info.volume, "the volume changed while training read it"));
        }
        self.input.source(&info.id, &volume, materials, &self.positions[info.voxels.clone()])
    }

    /// The full stencils (3 channels) of volume `v`'s voxels, as query-stencils writes them.
    pub fn volume_stencils(&self, v: usize) -> Result<Vec<f32>> {
        let source = self.source(v)?;
        Ok(compute_stencils(&self.positions[self.volumes[v].voxels.clone()], source.as_ref()))
    }
}

/// Stencil sources of a [`Dataset`]'s volumes, built on demand and held up to a byte budget.
pub struct SourceCache<'a> {
    data: &'a Dataset,
    budget: usize,
    held: Vec<Option<Box<dyn StencilSource>>>,
    bytes: usize,
    /// Sources built so far (a volume built twice counts twice).
    pub builds: usize,
}

impl<'a> SourceCache<'a> {
    pub fn new(data: &'a Dataset, budget: usize) -> Self {
        SourceCache { data, budget, held: (0..data.volumes.len()).map(|_| None).collect(), bytes: 0, builds: 0 }
    }

    /// Bytes of the sources held now.
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Makes sure every volume of `group` has its source; drops the others first when holding
    /// them all would pass the budget. A group over the budget on its own is still built.
    pub fn hold(&mut self, group: &[usize]) -> Result<()> {
        let missing: Vec<usize> = group.iter().copied().filter(|&v| self.held[v].is_none()).collect();
        let need: usize = missing.iter().map(|&v| self.data.volumes[v].source_bytes).sum();
        if self.bytes + need > self.budget {
            let mut keep = vec![false; self.held.len()];
            group.iter().for_each(|&v| keep[v] = true);
            for (v, slot) in self.held.iter_mut().enumerate() {
                if !keep[v] && slot.take().is_some() {
                    self.bytes -= self.data.volumes[v].source_bytes;
                }
            }
        }
        let built: Vec<(usize, Box<dyn StencilSource>)> =
            missing.par_iter().map(|&v| Ok((v, self.data.source(v)?))).collect::<Result<_>>()?;
        for (v, source) in built {
            self.bytes += self.data.volumes[v].source_bytes;
            self.builds += 1;
            self.held[v] = Some(source);
        }
        Ok(())
    }

    fn get(&self, v: usize) -> &dyn StencilSource {
        self.held[v].as_deref().expect("hold() the volume's source before filling its stencils")
    }

    /// Fills `x` (samples × [`INPUTS`]) with the inputs of `samples`, whose volumes are held.
    /// Consecutive samples of one voxel share one fill of its stencils.
    pub fn gather(&self, samples: &[u32], x: &mut [f32]) {
        let data = self.data;
        let mut runs: Vec<(&[u32], &mut [f32])> = Vec::new();
        let mut rows = &mut x[..samples.len() * INPUTS];
        for run in samples.chunk_by(|a, b| a / CHANNELS as u32 == b / CHANNELS as u32) {
            let (these, rest) = std::mem::take(&mut rows).split_at_mut(run.len() * INPUTS);
            runs.push((run, these));
            rows = rest;
        }
        // Filled in voxel order (a volume's voxels are consecutive), each into its own rows: the
        // workers then read one volume's tables at a time, not the window's in shuffled order.
        runs.sort_unstable_by_key(|(run, _)| run[0]);
        runs.into_par_iter().for_each_init(
            || vec![0f32; VALUES_PER_VOXEL],
            |stencil, (run, rows)| {
                let voxel = run[0] as usize / CHANNELS;
                self.get(data.voxel_volume[voxel] as usize).fill(data.positions[voxel], stencil);
                for (row, &s) in rows.chunks_exact_mut(INPUTS).zip(run) {
                    row.copy_from_slice(&stencil[(s as usize % CHANNELS) * INPUTS..][..INPUTS]);
                }
            },
        );
    }

    /// The model's (non-negative) predictions of R, G, B at `voxels`, in their order; the
    /// sources are held window by window (consecutive voxels of one volume share one).
    pub fn predict(&mut self, model: &dyn Predict, voxels: &[usize]) -> Result<Vec<f32>> {
        let data = self.data;
        let mut out = vec![0f32; voxels.len() * CHANNELS];
        let mut volumes: Vec<usize> = voxels.iter().map(|&i| data.voxel_volume[i] as usize).collect();
        volumes.dedup();
        for window in windows(&volumes, |v| data.volumes[v].source_bytes, self.budget) {
            self.hold(window)?;
            let in_window = |i: usize| window.contains(&(data.voxel_volume[i] as usize));
            let rows: Vec<usize> = (0..voxels.len()).filter(|&r| in_window(voxels[r])).collect();
            let mut stencils = vec![0f32; EVAL_CHUNK * VALUES_PER_VOXEL];
            let mut y = vec![0f32; EVAL_CHUNK * CHANNELS];
            for chunk in rows.chunks(EVAL_CHUNK) {
                let x = &mut stencils[..chunk.len() * VALUES_PER_VOXEL];
                x.par_chunks_mut(VALUES_PER_VOXEL).zip(chunk.par_iter()).for_each(|(o, &r)| {
                    let i = voxels[r];
                    self.get(data.voxel_volume[i] as usize).fill(data.positions[i], o);
                });
                let y = &mut y[..chunk.len() * CHANNELS];
                model.predict_into(x, y);
                for (k, &r) in chunk.iter().enumerate() {
                    for c in 0..CHANNELS {
                        out[r * CHANNELS + c] = y[k * CHANNELS + c].max(0.0);
                    }
                }
            }
        }
        Ok(out)
    }
}

/// Consecutive runs of `order` whose bytes sum to at most `budget` (one volume at least).
pub fn windows(order: &[usize], bytes: impl Fn(usize) -> usize, budget: usize) -> Vec<&[usize]> {
    let mut out = Vec::new();
    let (mut start, mut sum) = (0, 0usize);
    for (i, &v) in order.iter().enumerate() {
        let b = bytes(v);
        if i > start && sum + b > budget {
            out.push(&order[start..i]);
            (start, sum) = (i, 0);
        }
        sum += b;
    }
    if start < order.len() {
        out.push(&order[start..]);
    }
    out
}

/// Errors of predictions against a ground truth (both (n, 3) linear RGB), through `metrics`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Errors {
    pub rmse: f64,
    pub rmse_srgb: Option<f64>,
    pub de2000_mean: Option<f64>,
    /// Mean of prediction − truth per channel (`None` in records written before it).
    #[serde(default)]
    pub mean_error: Option<[f64; CHANNELS]>,
}

impl Errors {
    pub fn of(name: &Path, truth: Vec<f32>, prediction: Vec<f32>) -> Result<Errors> {
        let n = truth.len() / CHANNELS;
        let inputs = Inputs::from_arrays(name, Path::new("the model's prediction"), &[n, CHANNELS], truth, prediction)?;
        let report = compare(&inputs, &Options::default())?;
        Ok(Errors {
            rmse: report.overall.rmse,
            rmse_srgb: report.overall.rmse_srgb,
            de2000_mean: report.de2000.as_ref().map(|d| d.mean),
            mean_error: report.rgb_mean_error(),
        })
    }
}

/// A model's errors on a group of voxels against a set's Monte Carlo ground truth, with that
/// ground truth's own noise, sqrt(mean(stderr²)), and the error it leaves once that noise is
/// taken out, e_true = sqrt(max(0, RMSE² − noise²)): a prediction's error and the Monte Carlo
/// noise are independent, so their mean squares add. The noise is known only where every volume
/// of the group lists its standard errors.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Score {
    /// (voxel, channel) values scored.
    pub values: usize,
    pub rmse: f64,
    pub rmse_srgb: Option<f64>,
    pub de2000_mean: Option<f64>,
    pub ground_truth_noise_rmse: Option<f64>,
    pub e_true: Option<f64>,
    /// Mean of prediction − truth per channel (R, G, B), linear: the bias that the RMSE hides
    /// (a model too dark has it negative). The Monte Carlo noise averages out of it.
    #[serde(default)]
    pub mean_error: Option<[f64; CHANNELS]>,
}

impl Score {
    pub fn of(name: &Path, truth: Vec<f32>, prediction: Vec<f32>, stderr: Option<&[f32]>) -> Result<Score> {
        let values = truth.len();
        let errors = Errors::of(name, truth, prediction)?;
        let noise_sq = stderr.map(mean_square_noise);
        Ok(Score {
            values,
            rmse: errors.rmse,
            rmse_srgb: errors.rmse_srgb,
            de2000_mean: errors.de2000_mean,
            ground_truth_noise_rmse: noise_sq.map(f64::sqrt),
            e_true: noise_sq.map(|n| noise_free_rmse(errors.rmse, n)),
            mean_error: errors.mean_error,
        })
    }
}

/// A model's [`Score`] on every volume of a [`Dataset`] (in its order) and on all of them pooled.
#[derive(Clone, Debug)]
pub struct SetScore {
    pub volumes: Vec<Score>,
    pub pooled: Score,
    /// The predictions, (voxels, 3) linear RGB: the volumes in the dataset's order, each in the
    /// order of its positions.
    pub prediction: Vec<f32>,
}

impl SourceCache<'_> {
    /// Scores `model` on every voxel of the dataset, volume by volume, against its ground truth.
    pub fn score(&mut self, model: &dyn Predict) -> Result<SetScore> {
        let data = self.data;
        if data.volumes.is_empty() {
            return Err(Error::invalid("the training sets hold no volumes"));
        }
        let (mut all_truth, mut all_prediction, mut all_stderr) = (Vec::new(), Vec::new(), Some(Vec::new()));
        let mut volumes = Vec::with_capacity(data.volumes.len());
        for v in &data.volumes {
            let k = v.voxels.len();
            let prediction = self.predict(model, &v.voxels.clone().collect::<Vec<_>>())?;
            let truth = data.targets[v.voxels.start * CHANNELS..v.voxels.end * CHANNELS].to_vec();
            let stderr = match &v.stderr {
                Some(path) => Some(read_array_shaped::<f32>(path, &[Some(k), Some(CHANNELS)])?.data),
                None => None,
            };
            volumes.push(Score::of(&v.set.join(&v.id), truth.clone(), prediction.clone(), stderr.as_deref())?);
            all_truth.extend(truth);
            all_prediction.extend(prediction);
            all_stderr = all_stderr.zip(stderr).map(|(mut all, e)| {
                all.extend(e);
                all
            });
        }
        let pooled = Score::of(Path::new("all volumes"), all_truth, all_prediction.clone(), all_stderr.as_deref())?;
        Ok(SetScore { volumes, pooled, prediction: all_prediction })
    }
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

fn fnv1a_f32(values: &[f32]) -> u64 {
    values.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| (h ^ v.to_bits() as u64).wrapping_mul(0x0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_respect_the_budget_and_cover_the_order() {
        let order = [3, 1, 4, 0, 2];
        let bytes = |v: usize| [5, 10, 20, 5, 30][v];
        // Volumes 3, 1, 4, 0, 2 hold 5, 10, 30, 5, 20 bytes.
        let w = windows(&order, bytes, 25);
        assert_eq!(w, vec![&[3, 1][..], &[4][..], &[0, 2][..]]);
        // One volume over the budget still gets a window of its own; a large budget gives one.
        assert_eq!(windows(&order, bytes, 1).len(), 5);
        assert_eq!(windows(&order, bytes, 1000), vec![&order[..]]);
        assert!(windows(&[], bytes, 10).is_empty());
    }
}
