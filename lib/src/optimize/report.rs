//! The files of an optimisation folder (`optimize-print -o DIR`), and the judgement of its two
//! prints by Monte Carlo (`optimize-print report`).

use crate::metrics::color::{delta_e2000, linear_rgb_to_lab};
use serde::{Deserialize, Serialize};

/// The print as optimised and as the naive baseline makes it.
pub const OPTIMIZED_VOLUME: &str = "optimized_discrete_volume.gz";
pub const NAIVE_VOLUME: &str = "naive_discrete_volume.gz";
/// (N, 3) int32 (z, y, x): the surface voxels that carry the target.
pub const POSITIONS: &str = "positions.npy";
/// (N, 3) float32 linear RGB in the order of the positions: the target after the media mapping.
pub const TARGET: &str = "target.npy";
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
    /// Mean ΔE76² against the target, and mean ΔE2000, of the relaxed prediction.
    pub loss: f64,
    pub de2000: f64,
    pub seconds: f64,
}

/// `optimize.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub tool: String,
    pub volume: std::path::PathBuf,
    pub target_image: std::path::PathBuf,
    pub model: std::path::PathBuf,
    pub mixtures: std::path::PathBuf,
    pub materials: String,
    pub face: String,
    pub depth_mm: f64,
    pub iterations: usize,
    pub learning_rate: f64,
    /// [`super::Relaxation::name`].
    pub relaxation: String,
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
    pub history: Vec<Iteration>,
    pub seconds: f64,
    pub peak_rss_mib: Option<f64>,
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
    /// de2000_mc_optimized / de2000_mc_naive.
    pub gain: f64,
    pub mc_naive: Spread,
    pub mc_optimized: Spread,
    pub pred_vs_mc_optimized: Spread,
    pub pred_vs_mc_naive: Spread,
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

impl Report {
    /// From the target, the optimised print's prediction and both prints' Monte Carlo, all (N, 3).
    pub fn new(
        target: &[f32],
        predicted_optimized: &[f32],
        predicted_naive: &[f32],
        mc_optimized: &[f32],
        mc_naive: &[f32],
    ) -> Report {
        let mc_naive_s = spread(&delta_e(mc_naive, target));
        let mc_optimized_s = spread(&delta_e(mc_optimized, target));
        let pred_opt = spread(&delta_e(predicted_optimized, mc_optimized));
        let pred_naive = spread(&delta_e(predicted_naive, mc_naive));
        Report {
            voxels: target.len() / 3,
            de2000_mc_naive: mc_naive_s.mean,
            de2000_mc_optimized: mc_optimized_s.mean,
            de2000_pred_vs_mc_optimized: pred_opt.mean,
            de2000_pred_vs_mc_naive: pred_naive.mean,
            gain: mc_optimized_s.mean / mc_naive_s.mean,
            mc_naive: mc_naive_s,
            mc_optimized: mc_optimized_s,
            pred_vs_mc_optimized: pred_opt,
            pred_vs_mc_naive: pred_naive,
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
        let r = Report::new(&t, &t, &t, &t, &[0.25, 0.3, 0.4, 0.5, 0.1, 0.05]);
        assert_eq!(r.de2000_mc_optimized, 0.0);
        assert_eq!(r.de2000_pred_vs_mc_optimized, 0.0);
        assert!(r.de2000_mc_naive > 0.0 && r.gain == 0.0);
    }
}
