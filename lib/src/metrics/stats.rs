//! The signal metrics of thesis §1.1 over a group of elements: RMSE (Eq. 1.6), the normalised
//! RMSE of Table 5.9, PSNR (Eq. 1.8, with a stated data range) and MAPE (Eq. 1.9).

use serde::{Deserialize, Serialize};

/// Sums over one group of elements, in f64 whatever the input precision.
#[derive(Debug, Clone, Copy, Default)]
pub struct Accumulator {
    pub elements: u64,
    sum_sq: f64,
    sum_sq_srgb: f64,
    sum_ape: f64,
    /// Σ (prediction − reference).
    sum_signed: f64,
    /// Elements whose reference is zero: MAPE is undefined there, so they are left out of it
    /// and counted instead.
    pub zero_reference: u64,
}

impl Accumulator {
    #[inline]
    pub fn add(&mut self, reference: f64, prediction: f64) {
        let d = reference - prediction;
        self.elements += 1;
        self.sum_sq += d * d;
        self.sum_signed -= d;
        if reference == 0.0 {
            self.zero_reference += 1;
        } else {
            self.sum_ape += (d / reference).abs();
        }
    }

    #[inline]
    pub fn add_srgb(&mut self, reference: f64, prediction: f64) {
        let d = reference - prediction;
        self.sum_sq_srgb += d * d;
    }

    pub fn finish(&self, scale: &Scale, srgb: bool) -> GroupMetrics {
        let n = self.elements as f64;
        let mse = self.sum_sq / n;
        let mse_srgb = self.sum_sq_srgb / n;
        let mape_n = self.elements - self.zero_reference;
        GroupMetrics {
            elements: self.elements,
            rmse: mse.sqrt(),
            rmse_srgb: srgb.then(|| mse_srgb.sqrt()),
            nrmse: (scale.reference_max > 0.0).then(|| mse.sqrt() / scale.reference_max),
            psnr: scale.psnr_range.map(|r| psnr(mse, r)),
            // sRGB values lie in [0, 1] whatever the linear range.
            psnr_srgb: srgb.then(|| psnr(mse_srgb, 1.0)),
            mape: (mape_n > 0).then(|| 100.0 * self.sum_ape / mape_n as f64),
            zero_reference: self.zero_reference,
            mean_error: Some(self.sum_signed / n),
        }
    }
}

/// −10·log10(MSE / range²); infinite for identical inputs.
pub fn psnr(mse: f64, range: f64) -> f64 {
    -10.0 * (mse / (range * range)).log10()
}

/// mean(stderr²), summed in f64: the mean squared error that a Monte Carlo reference's own noise
/// adds to any comparison with it (0 for no values).
pub fn mean_square_noise(stderr: &[f32]) -> f64 {
    stderr.iter().map(|&s| s as f64 * s as f64).sum::<f64>() / stderr.len().max(1) as f64
}

/// A prediction's RMSE against the noise-free truth, from its RMSE against a noisy reference
/// whose noise has mean square `mean_square_noise`: the two are independent, so their mean
/// squares add, e_true = sqrt(max(0, RMSE² − noise²)).
pub fn noise_free_rmse(rmse: f64, mean_square_noise: f64) -> f64 {
    (rmse * rmse - mean_square_noise).max(0.0).sqrt()
}

/// The normalisers shared by every group of one comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    /// Largest value of the reference data (nRMSE divides by it).
    pub reference_max: f64,
    /// The data range of PSNR; `None` where none is defined (a reference whose maximum is ≤ 0
    /// and no `--range`).
    pub psnr_range: Option<f64>,
}

/// The metrics of one group. Options are `None` where the metric does not apply; in JSON they are
/// then absent, and a non-finite value (an infinite PSNR of identical data) is `null`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GroupMetrics {
    pub elements: u64,
    #[serde(deserialize_with = "number_or_nan")]
    pub rmse: f64,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "number_or_infinity")]
    pub rmse_srgb: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "number_or_infinity")]
    pub nrmse: Option<f64>,
    /// Infinite when the group is identical.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "number_or_infinity")]
    pub psnr: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "number_or_infinity")]
    pub psnr_srgb: Option<f64>,
    /// In percent, as Eq. 1.9; `None` when every reference value of the group is zero.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "number_or_infinity")]
    pub mape: Option<f64>,
    /// Reference values that are zero (MAPE leaves them out).
    #[serde(rename = "mape_zero_reference")]
    pub zero_reference: u64,
    /// Mean of prediction − reference: the bias that the RMSE hides (negative: the prediction is
    /// darker). Noise in the reference averages out of it. `None` in records written before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_error: Option<f64>,
}

/// A metric that JSON holds as `null` when it was not finite: read back as NaN.
fn number_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// An optional metric present as `null`: it was infinite (JSON has no infinity; only PSNR and
/// ratios of a zero error can be).
fn number_or_infinity<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    Ok(Some(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas() {
        let mut acc = Accumulator::default();
        for (r, p) in [(1.0, 0.5), (2.0, 2.5), (0.0, 0.25)] {
            acc.add(r, p);
        }
        let scale = Scale { reference_max: 2.0, psnr_range: Some(2.0) };
        let m = acc.finish(&scale, false);
        let mse: f64 = (0.25 + 0.25 + 0.0625) / 3.0;
        assert!((m.rmse - mse.sqrt()).abs() < 1e-15);
        assert!((m.nrmse.unwrap() - mse.sqrt() / 2.0).abs() < 1e-15);
        assert!((m.psnr.unwrap() + 10.0 * (mse / 4.0).log10()).abs() < 1e-12);
        assert!((m.mape.unwrap() - 100.0 * (0.5 + 0.25) / 2.0).abs() < 1e-12);
        assert_eq!(m.zero_reference, 1);
        assert_eq!(m.rmse_srgb, None);
        // (−0.5 + 0.5 + 0.25) / 3: the prediction is lighter on average.
        assert!((m.mean_error.unwrap() - 0.25 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn all_zero_reference_has_no_mape() {
        let mut acc = Accumulator::default();
        acc.add(0.0, 1.0);
        let m = acc.finish(&Scale { reference_max: 0.0, psnr_range: None }, false);
        assert_eq!((m.mape, m.nrmse, m.psnr, m.zero_reference), (None, None, None, 1));
    }
}
