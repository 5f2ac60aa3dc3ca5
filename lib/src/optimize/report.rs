//! The files of an optimisation folder (`optimize-print -o DIR`), and the judgement of its two
//! prints by Monte Carlo (`optimize-print report`).

use crate::io::npy;
use crate::metrics::color::{delta_e2000, linear_rgb_to_lab};
use crate::surface::Positions;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The print as optimised and as the naive baseline makes it.
pub const OPTIMIZED_VOLUME: &str = "optimized_discrete_volume.gz";
pub const NAIVE_VOLUME: &str = "naive_discrete_volume.gz";
/// (N, 3) int32 (z, y, x): the surface voxels that carry the target.
pub const POSITIONS: &str = "positions.npy";
/// (N, 3) float32 linear RGB in the order of the positions: the target after the media mapping.
pub const TARGET: &str = "target.npy";
/// (N, 3) float32 linear RGB: what the descent aimed the prediction at, the target itself or,
/// with `--correct-by`, the target corrected by an earlier run's Monte Carlo ([`corrected_target`]).
pub const AIM: &str = "aim.npy";
/// (N, 3) float32 predictions (box stencils, m34): the relaxed optimum, and the two prints.
pub const PREDICTED_RELAXED: &str = "predicted_relaxed.npy";
pub const PREDICTED_OPTIMIZED: &str = "predicted_optimized.npy";
pub const PREDICTED_NAIVE: &str = "predicted_naive.npy";
/// (K,) int32: the rows of the positions that Monte Carlo judges ([`super::Layout::judged`]), and
/// (K, 3) int32 their positions, mc-render's input.
pub const JUDGED: &str = "judged.npy";
pub const JUDGED_POSITIONS: &str = "judged_positions.npy";
/// The run: settings, loss per iteration, times ([`Summary`]).
pub const SUMMARY: &str = "optimize.json";
/// Monte Carlo of the two prints at the judged positions (mc-render's output, written by the
/// make target).
pub const MC_OPTIMIZED: &str = "optimized_mc.npy";
pub const MC_NAIVE: &str = "naive_mc.npy";
/// The judgement ([`Report`]) and its picture.
pub const REPORT: &str = "report.json";
pub const PICTURE: &str = "optimize.png";

/// One iteration of the descent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Iteration {
    pub iteration: usize,
    /// [`super::Relaxation::name`] of this iteration's evaluation.
    pub relaxation: String,
    /// Mean ΔE76² against the target, and mean ΔE2000, of the prediction (of the mixtures, or of
    /// the print, as `relaxation` says).
    pub loss: f64,
    pub de2000: f64,
    pub seconds: f64,
    /// For a round of discrete refinement (relaxation "discrete"): its swaps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub swaps: Option<RoundSwaps>,
}

/// What a round of [`super::refine`] did ([`super::Round`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundSwaps {
    pub proposed: usize,
    pub kept: usize,
    pub accepted: bool,
}

/// `optimize.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub tool: String,
    pub volume: std::path::PathBuf,
    pub target_image: std::path::PathBuf,
    pub model: std::path::PathBuf,
    pub mixtures: std::path::PathBuf,
    /// The grid step 1/`naive_steps` of the table the baseline picks from
    /// ([`super::MixtureTable::refined`]); 0, in files older than the option, is the table's own.
    #[serde(default)]
    pub naive_steps: u32,
    /// What the finer grid interpolates ([`super::Interpolation::name`]); absent where the
    /// baseline used the table's own grid or the file is older than the option ("appearance").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub naive_interpolation: Option<String>,
    pub materials: String,
    pub face: String,
    pub depth_mm: f64,
    pub iterations: usize,
    pub learning_rate: f64,
    /// The last iterations that were straight-through ([`super::Settings::straight_through`]).
    pub straight_through: usize,
    /// Rounds of discrete refinement after the descent ([`super::refine`]); 0 in older files.
    #[serde(default)]
    pub refine_rounds: usize,
    pub positions: usize,
    pub variables: usize,
    /// The judged positions: every `judge_stride`-th pixel of the face per axis, `judged` of them.
    pub judge_stride: usize,
    pub judged: usize,
    /// The media mapping's black and white (the solid mixtures' appearance).
    pub black: [f64; 3],
    pub white: [f64; 3],
    /// Predicted mean ΔE2000 against the target: the naive print, the relaxed optimum, the
    /// optimised print.
    pub predicted_de2000_naive: f64,
    pub predicted_de2000_relaxed: f64,
    pub predicted_de2000_optimized: f64,
    /// With refinement: the predicted mean ΔE2000 of the print before it (the descent's
    /// optimum made discrete); `predicted_de2000_optimized` is after it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predicted_de2000_discretized: Option<f64>,
    pub history: Vec<Iteration>,
    pub seconds: f64,
    pub peak_rss_mib: Option<f64>,
    /// The earlier run whose Monte Carlo corrected the aim ([`corrected_target`]); then the
    /// predicted ΔE2000s above are against the corrected aim, `target.npy` is the target itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corrected_by: Option<std::path::PathBuf>,
}

/// `path`: (rows, 3) float32 linear RGB, every value finite.
pub fn read_rgb(path: &Path, rows: usize) -> Result<Vec<f32>> {
    let data = npy::read_array_shaped::<f32>(path, &[Some(rows), Some(3)])?.data;
    match data.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Error::format(path, format!("non-finite value at row {}", i / 3))),
        None => Ok(data),
    }
}

/// The aim of a run corrected by Monte Carlo (`optimize-print --correct-by DIR`): at every
/// position, `target` less the network's error on DIR's optimised print, its Monte Carlo
/// appearance less its prediction, clamped to [0, 1]. Where the network's error is a smooth
/// function of the print (it is mostly a bias, paler or darker by region), aiming the prediction
/// there puts the print's real appearance on the target: one step of Sumin et al. 2019's Monte
/// Carlo in the loop, at the cost of one render. DIR must be a run over the same `positions`
/// (z, y, x within `shape`), judged at every one of them.
pub fn corrected_target(
    dir: &Path,
    positions: &[[usize; 3]],
    shape: [usize; 3],
    target: &[[f64; 3]],
) -> Result<Vec<[f64; 3]>> {
    let summary_path = dir.join(SUMMARY);
    let summary: Summary = crate::io::json::read_json(&summary_path)?;
    let n = positions.len();
    if summary.judged != summary.positions || summary.positions != n {
        return Err(Error::format(
            &summary_path,
            format!(
                "judged {} of its {} positions, and this run has {n}: a correction needs Monte Carlo at every \
                 position of a run on the same face (--judge-stride 1)",
                summary.judged, summary.positions
            ),
        ));
    }
    let positions_path = dir.join(POSITIONS);
    if Positions::read(&positions_path, Some(shape))?.indices() != positions {
        return Err(Error::format(&positions_path, "its positions are not this run's: another volume, face or depth"));
    }
    let predicted = read_rgb(&dir.join(PREDICTED_OPTIMIZED), n)?;
    let mc = read_rgb(&dir.join(MC_OPTIMIZED), n)?;
    Ok(target
        .iter()
        .enumerate()
        .map(|(i, t)| std::array::from_fn(|c| (t[c] - (mc[3 * i + c] - predicted[3 * i + c]) as f64).clamp(0.0, 1.0)))
        .collect())
}

/// Mean and 95th percentile of a per-voxel ΔE2000.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    pub p95: f64,
}

/// `report.json`: each print's Monte Carlo appearance against the target, and the optimised
/// print's prediction against its Monte Carlo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub voxels: usize,
    pub de2000_mc_naive: f64,
    pub de2000_mc_optimized: f64,
    pub de2000_pred_vs_mc_optimized: f64,
    pub de2000_pred_vs_mc_naive: f64,
    /// de2000_mc_optimized / de2000_mc_naive (absent where the naive print is exact).
    pub gain: Option<f64>,
    pub mc_naive: Spread,
    pub mc_optimized: Spread,
    pub pred_vs_mc_optimized: Spread,
    pub pred_vs_mc_naive: Spread,
    /// The mixture table's own quantisation: the measured appearance of the mixture the naive
    /// baseline picks, on its thick slab, against the target. What the naive print would show if
    /// no light crossed between columns; most of its error where this is close to
    /// `mc_naive`, which then says more about the table's steps than about scattering.
    pub naive_table: Spread,
    /// The same as seen at a viewing resolution: linear RGB averaged over blocks of about
    /// `block_mm` square of the face (`block_voxels` (right, up) voxels), the target too, then
    /// ΔE2000 per block. A halftone varies from voxel to voxel on a scale the eye does not
    /// resolve; the blocks keep what it does (and average out Monte Carlo noise).
    pub block_mm: f64,
    pub block_voxels: [usize; 2],
    pub blocks: usize,
    pub blocks_mc_naive: Spread,
    pub blocks_mc_optimized: Spread,
    pub blocks_pred_vs_mc_optimized: Spread,
}

/// The side of a viewing block: 0.17 mm, a pixel at 150 dpi (four printer voxels in x).
pub const BLOCK_MM: f64 = 0.17;

/// The block of each pixel (column, row) for blocks of `voxels` (right, up) pixels, numbered
/// densely in order of first appearance, and their count.
pub fn blocks_of(pixels: &[(usize, usize)], voxels: [usize; 2]) -> (Vec<usize>, usize) {
    let mut ids = std::collections::HashMap::new();
    let block = pixels
        .iter()
        .map(|&(c, r)| {
            let key = (c / voxels[0].max(1), r / voxels[1].max(1));
            let next = ids.len();
            *ids.entry(key).or_insert(next)
        })
        .collect();
    (block, ids.len())
}

/// The mean of (N, 3) rows per block.
fn block_means(values: &[f32], block: &[usize], blocks: usize) -> Vec<f32> {
    let mut sums = vec![[0.0f64; 3]; blocks];
    let mut counts = vec![0usize; blocks];
    for (row, &b) in values.chunks_exact(3).zip(block) {
        for c in 0..3 {
            sums[b][c] += row[c] as f64;
        }
        counts[b] += 1;
    }
    sums.iter().zip(&counts).flat_map(|(s, &n)| s.map(|v| (v / n as f64) as f32)).collect()
}

/// ΔE2000 of every row of two (N, 3) linear RGB arrays.
pub fn delta_e(a: &[f32], b: &[f32]) -> Vec<f64> {
    let rgb = |v: &[f32]| [v[0] as f64, v[1] as f64, v[2] as f64];
    a.chunks_exact(3)
        .zip(b.chunks_exact(3))
        .map(|(a, b)| delta_e2000(linear_rgb_to_lab(rgb(a)), linear_rgb_to_lab(rgb(b))))
        .collect()
}

/// Mean and nearest-rank 95th percentile of `values` (non-empty).
pub fn spread(values: &[f64]) -> Spread {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((0.95 * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Spread { mean: values.iter().sum::<f64>() / values.len() as f64, p95: sorted[rank - 1] }
}

/// The arrays a report compares, (N, 3) linear RGB each, in the order of the judged voxels.
pub struct Judged<'a> {
    pub target: &'a [f32],
    pub predicted_optimized: &'a [f32],
    pub predicted_naive: &'a [f32],
    pub mc_optimized: &'a [f32],
    pub mc_naive: &'a [f32],
    /// The measured appearance (the mixture table's) of the mixture the naive baseline gives
    /// each voxel's column.
    pub naive_table: &'a [f32],
}

impl Report {
    /// From the judged arrays, and each voxel's viewing block (`block`, `blocks` of them, of
    /// `block_voxels` voxels).
    pub fn new(j: &Judged, block: &[usize], blocks: usize, block_voxels: [usize; 2]) -> Report {
        let mc_naive = spread(&delta_e(j.mc_naive, j.target));
        let mc_optimized = spread(&delta_e(j.mc_optimized, j.target));
        let pred_vs_mc_optimized = spread(&delta_e(j.predicted_optimized, j.mc_optimized));
        let pred_vs_mc_naive = spread(&delta_e(j.predicted_naive, j.mc_naive));
        let naive_table = spread(&delta_e(j.naive_table, j.target));
        let means = |v: &[f32]| block_means(v, block, blocks);
        let target = means(j.target);
        let (mc_opt, mc_nai) = (means(j.mc_optimized), means(j.mc_naive));
        Report {
            voxels: j.target.len() / 3,
            de2000_mc_naive: mc_naive.mean,
            de2000_mc_optimized: mc_optimized.mean,
            de2000_pred_vs_mc_optimized: pred_vs_mc_optimized.mean,
            de2000_pred_vs_mc_naive: pred_vs_mc_naive.mean,
            gain: (mc_naive.mean > 0.0).then(|| mc_optimized.mean / mc_naive.mean),
            mc_naive,
            mc_optimized,
            pred_vs_mc_optimized,
            pred_vs_mc_naive,
            naive_table,
            block_mm: BLOCK_MM,
            block_voxels,
            blocks,
            blocks_mc_naive: spread(&delta_e(&mc_nai, &target)),
            blocks_mc_optimized: spread(&delta_e(&mc_opt, &target)),
            blocks_pred_vs_mc_optimized: spread(&delta_e(&means(j.predicted_optimized), &mc_opt)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_the_mean_and_the_nearest_rank_percentile() {
        let values: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(spread(&values), Spread { mean: 50.5, p95: 95.0 });
        assert_eq!(spread(&[3.0]), Spread { mean: 3.0, p95: 3.0 });
    }

    #[test]
    fn a_perfect_print_scores_zero() {
        let t = [0.2f32, 0.3, 0.4, 0.5, 0.1, 0.05];
        let naive = [0.25, 0.3, 0.4, 0.5, 0.1, 0.05];
        let j = Judged {
            target: &t,
            predicted_optimized: &t,
            predicted_naive: &t,
            mc_optimized: &t,
            mc_naive: &naive,
            naive_table: &naive,
        };
        let r = Report::new(&j, &[0, 1], 2, [1, 1]);
        assert_eq!(r.de2000_mc_optimized, 0.0);
        assert_eq!(r.de2000_pred_vs_mc_optimized, 0.0);
        assert!(r.de2000_mc_naive > 0.0 && r.gain == Some(0.0));
        assert_eq!(r.blocks_mc_naive, r.mc_naive);
        assert_eq!(r.naive_table, r.mc_naive);
    }

    #[test]
    fn blocks_average_what_the_eye_does_not_resolve() {
        // A checker of two colours whose mean is the target: every voxel is off, every 2 × 1
        // block is exact.
        let (a, b) = ([0.1f32, 0.2, 0.3], [0.3f32, 0.4, 0.5]);
        let print: Vec<f32> = [a, b, a, b].concat();
        let target: Vec<f32> = [[0.2f32, 0.3, 0.4]; 4].concat();
        let pixels = [(0, 0), (1, 0), (0, 1), (1, 1)];
        let (block, blocks) = blocks_of(&pixels, [2, 1]);
        assert_eq!((block.clone(), blocks), (vec![0, 0, 1, 1], 2));
        let j = Judged {
            target: &target,
            predicted_optimized: &print,
            predicted_naive: &print,
            mc_optimized: &print,
            mc_naive: &print,
            naive_table: &print,
        };
        let r = Report::new(&j, &block, blocks, [2, 1]);
        assert!(r.de2000_mc_optimized > 1.0);
        assert!(r.blocks_mc_optimized.mean < 0.01, "{:?}", r.blocks_mc_optimized);
    }
}
