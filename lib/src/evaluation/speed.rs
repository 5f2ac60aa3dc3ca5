//! Speed against error: what Monte Carlo (Config D) would cost to be as accurate as a prediction.
//!
//! D is the reference, but it is noisy: per value its standard error is known. The prediction's
//! error and D's noise are independent, so their mean squared errors add:
//! RMSE_vs_D² = e_true² + mean(stderr²), and the prediction's error against the noise-free truth is
//! e_true = sqrt(max(0, RMSE_vs_D² − mean(stderr²))).
//!
//! D's noise falls as 1/n: at n samples per value its mean squared error is V/n, with V the
//! variance of one sample, mean(stderr²)·spp_D for a run of spp_D samples per value (in general
//! mean(stderr_i²·samples_i), which also covers runs whose sample counts vary). D matches the
//! prediction's error at n_eq = V/e_true² samples per value; its time grows linearly in the
//! samples, t_D·n_eq/spp_D, and the speed-up at equal error is that time over the prediction's.

use crate::metrics::stats::{mean_square_noise, noise_free_rmse};
use serde::{Deserialize, Serialize};

/// The noise of the Monte Carlo reference and what it cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct McNoise {
    /// mean(stderr²) over all values: the MSE that D's own noise adds to any comparison with it.
    pub mean_stderr_sq: f64,
    /// sqrt(mean(stderr²)): D's noise as an RMSE.
    pub noise_rmse: f64,
    /// Samples per value that D used (the mean of `appearance.samples.npy` where present, else the
    /// `spp` setting).
    pub spp: f64,
    /// The variance of one sample, mean(stderr²·samples) (mean(stderr²)·spp for a fixed spp).
    pub variance_per_sample: f64,
    /// D's wall time (s); `None` where unknown.
    pub seconds: Option<f64>,
}

impl McNoise {
    /// From per-value standard errors and, where known, per-value sample counts.
    pub fn from_stderr(stderr: &[f32], samples: Option<&[f64]>, spp: f64, seconds: Option<f64>) -> McNoise {
        let n = stderr.len() as f64;
        let mean_stderr_sq = mean_square_noise(stderr);
        let (spp, variance_per_sample) = match samples {
            Some(k) => {
                debug_assert_eq!(k.len(), stderr.len());
                let v = stderr.iter().zip(k).map(|(&s, &k)| (s as f64) * (s as f64) * k).sum::<f64>() / n;
                (k.iter().sum::<f64>() / n, v)
            }
            None => (spp, mean_stderr_sq * spp),
        };
        McNoise { mean_stderr_sq, noise_rmse: mean_stderr_sq.sqrt(), spp, variance_per_sample, seconds }
    }
}

/// The prediction's RMSE against the noise-free truth, from its RMSE against D.
pub fn true_error(rmse_vs_d: f64, noise: &McNoise) -> f64 {
    noise_free_rmse(rmse_vs_d, noise.mean_stderr_sq)
}

/// Whether D's cost at equal error could be worked out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EqualErrorStatus {
    /// n_eq ≥ 1 sample per value: the numbers are D's cost at the prediction's error.
    Ok,
    /// n_eq < 1: D at a single sample per value is already more accurate; the numbers are what
    /// the formula gives below one sample (an upper bound on the prediction's advantage).
    BelowOneSpp,
    /// RMSE_vs_D² ≤ mean(stderr²): the prediction's error is hidden in D's noise, e_true = 0;
    /// no cost can be given.
    BelowNoise,
}

/// Monte Carlo's cost at the prediction's error, and the prediction's speed-up over it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EqualError {
    pub status: EqualErrorStatus,
    /// n_eq = V / e_true² samples per value; `None` when below D's noise.
    pub spp: Option<f64>,
    /// t_D · n_eq / spp_D; `None` when below D's noise or D's time is unknown.
    pub seconds: Option<f64>,
    /// `seconds` over the prediction's wall time; `None` where either is unknown.
    pub speedup: Option<f64>,
}

/// D's cost at error `e_true`, against a prediction that took `seconds`.
pub fn equal_error(e_true: f64, noise: &McNoise, seconds: Option<f64>) -> EqualError {
    // Zero, or NaN from a broken input: nothing to resolve.
    if e_true.is_nan() || e_true <= 0.0 {
        return EqualError { status: EqualErrorStatus::BelowNoise, spp: None, seconds: None, speedup: None };
    }
    let n_eq = noise.variance_per_sample / (e_true * e_true);
    let mc_seconds = noise.seconds.filter(|_| noise.spp > 0.0).map(|t| t * n_eq / noise.spp);
    let speedup = match (mc_seconds, seconds) {
        (Some(mc), Some(s)) if s > 0.0 => Some(mc / s),
        _ => None,
    };
    let status = if n_eq < 1.0 { EqualErrorStatus::BelowOneSpp } else { EqualErrorStatus::Ok };
    EqualError { status, spp: Some(n_eq), seconds: mc_seconds, speedup }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_spp() {
        let stderr = [0.01f32, 0.03, 0.02, 0.02];
        let noise = McNoise::from_stderr(&stderr, None, 64.0, Some(100.0));
        let mean_sq = (1e-4 + 9e-4 + 4e-4 + 4e-4) / 4.0;
        assert!((noise.mean_stderr_sq - mean_sq).abs() < 1e-9);
        assert!((noise.variance_per_sample - 64.0 * mean_sq).abs() < 1e-7);
        let rmse: f64 = 0.05;
        let e = true_error(rmse, &noise);
        assert!((e - (rmse * rmse - mean_sq).sqrt()).abs() < 1e-9);
        let eq = equal_error(e, &noise, Some(2.0));
        assert_eq!(eq.status, EqualErrorStatus::Ok);
        let n_eq = 64.0 * mean_sq / (e * e);
        assert!((eq.spp.unwrap() - n_eq).abs() < 1e-6);
        assert!((eq.seconds.unwrap() - 100.0 * n_eq / 64.0).abs() < 1e-6);
        assert!((eq.speedup.unwrap() - 50.0 * n_eq / 64.0).abs() < 1e-6);
    }

    #[test]
    fn varying_samples_reduce_to_fixed() {
        let stderr = [0.01f32, 0.02];
        let uniform = McNoise::from_stderr(&stderr, Some(&[16.0, 16.0]), 16.0, None);
        let fixed = McNoise::from_stderr(&stderr, None, 16.0, None);
        assert!((uniform.variance_per_sample - fixed.variance_per_sample).abs() < 1e-12);
        // Twice the samples at half the variance per value: the same variance per sample.
        let varying = McNoise::from_stderr(&[0.02f32, 0.02 / 2f32.sqrt()], Some(&[16.0, 32.0]), 16.0, None);
        assert!((varying.variance_per_sample - 16.0 * 4e-4).abs() < 1e-9);
        assert!((varying.spp - 24.0).abs() < 1e-12);
    }

    #[test]
    fn guards() {
        let noise = McNoise::from_stderr(&[0.1f32; 4], None, 4.0, Some(8.0));
        assert_eq!(true_error(0.05, &noise), 0.0);
        let below = equal_error(0.0, &noise, Some(1.0));
        assert_eq!((below.status, below.spp, below.speedup), (EqualErrorStatus::BelowNoise, None, None));
        // V = 0.04; e = 0.5 needs 0.16 spp.
        let tiny = equal_error(0.5, &noise, Some(1.0));
        assert_eq!(tiny.status, EqualErrorStatus::BelowOneSpp);
        assert!((tiny.spp.unwrap() - 0.16).abs() < 1e-6);
        let no_time = equal_error(0.01, &McNoise { seconds: None, ..noise }, Some(1.0));
        assert_eq!((no_time.seconds, no_time.speedup), (None, None));
    }
}
