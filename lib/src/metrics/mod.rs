//! Comparing two results over the same positions: the numbers of thesis Tables 5.9 and 5.10 and
//! more.
//!
//! - RMSE of the values as stored (linear for appearance and images), and of their sRGB encoding
//!   for colour data;
//! - nRMSE: RMSE divided by the largest reference value (Table 5.9 normalises "to the largest
//!   value in the training data"); breakdowns divide by the same global maximum;
//! - PSNR (Eq. 1.8 with a range: −10·log10(MSE/range²)); the range is 1 for colour data, the
//!   reference maximum otherwise, or `--range`, and is reported;
//! - MAPE in percent (Eq. 1.9) over the elements whose reference is non-zero, the others counted;
//! - ΔE2000 per colour from linear RGB (→ XYZ D65 → CIELAB), mean and max;
//! - FLIP (LDR) for PNG images.
//!
//! Breakdowns per colour channel, per level and per coefficient (σs, σa) where the data has them
//! ([`layout`]). `exclude_empty` drops the sites the thesis's complex-volume RMSE dropped
//! (§5.4.2, "we excluded all empty voxels"): see [`Options::exclude_empty`].

pub mod color;
pub mod flip;
pub mod input;
pub mod layout;
pub mod report;
pub mod stats;

use crate::{Error, Result};
use input::Inputs;
use layout::{COEFFICIENT_NAMES, Kind, Layout};
use stats::{Accumulator, GroupMetrics, Scale};
use std::path::Path;

#[derive(Debug, Clone, Copy, Default)]
pub struct Options {
    /// The PSNR data range; default 1 for colour data, the reference maximum otherwise.
    pub range: Option<f64>,
    /// Drop empty sites: for appearance and images a sample or pixel whose reference and
    /// prediction are zero on every channel; for pyramids and stencils a voxel (or stencil cell) at
    /// one level whose *reference* σs and σa are zero on every channel (air in the target); for
    /// other arrays an element that is zero in both. FLIP, a spatial metric, always covers the
    /// whole image.
    pub exclude_empty: bool,
}

/// Where the PSNR range came from, for the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RangeSource {
    Given,
    ColourData,
    ReferenceMax,
    /// The reference maximum is ≤ 0 and no range was given: no PSNR.
    Undefined,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ColourDifference {
    pub mean: f64,
    pub max: f64,
}

/// Everything one comparison found.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub reference: String,
    pub prediction: String,
    pub kind: Kind,
    pub shape: Vec<usize>,
    pub axes: Vec<&'static str>,
    pub scale: Scale,
    pub range_source: RangeSource,
    /// (sites, elements) dropped by `exclude_empty`; `None` when it was not asked for.
    pub excluded: Option<(u64, u64)>,
    pub overall: GroupMetrics,
    pub de2000: Option<ColourDifference>,
    pub flip: Option<ColourDifference>,
    pub per_channel: Vec<(String, GroupMetrics)>,
    pub per_level: Vec<(String, GroupMetrics)>,
    pub per_coefficient: Vec<(String, GroupMetrics)>,
}

impl Report {
    /// Each colour channel's mean error (prediction − reference), R, G, B; `None` unless the data
    /// has three channels.
    pub fn rgb_mean_error(&self) -> Option<[f64; 3]> {
        let means: Option<Vec<f64>> = self.per_channel.iter().map(|(_, g)| g.mean_error).collect();
        means?.try_into().ok()
    }
}

/// Loads both files and compares them.
pub fn compare_files(reference: &Path, prediction: &Path, options: &Options) -> Result<Report> {
    let inputs = input::load_pair(reference, prediction)?;
    compare(&inputs, options)
}

// The loop indices also address the flat arrays, so they stay indices.
#[allow(clippy::needless_range_loop)]
pub fn compare(inputs: &Inputs, options: &Options) -> Result<Report> {
    let l = &inputs.layout;
    let (r, p) = (&inputs.reference, &inputs.prediction);
    if let Some(range) = options.range
        && !(range.is_finite() && range > 0.0)
    {
        return Err(Error::setting("PSNR range", format!("must be a positive number, got {range}")));
    }
    let reference_max = r.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64));
    let (psnr_range, range_source) = match options.range {
        Some(range) => (Some(range), RangeSource::Given),
        None if l.kind.is_colour() => (Some(1.0), RangeSource::ColourData),
        None if reference_max > 0.0 => (Some(reference_max), RangeSource::ReferenceMax),
        None => (None, RangeSource::Undefined),
    };
    let scale = Scale { reference_max, psnr_range };

    let excluded = options.exclude_empty.then(|| empty_sites(l, r, p));
    let mid = l.levels * l.inner;
    let mut overall = Accumulator::default();
    let mut per_channel = vec![Accumulator::default(); l.channels];
    let mut per_level = vec![Accumulator::default(); l.levels];
    let mut per_coefficient = vec![Accumulator::default(); l.coefficients];
    let srgb = inputs.srgb.as_ref();
    for o in 0..l.outer {
        for c in 0..l.channels {
            for m in 0..mid {
                if excluded.as_ref().is_some_and(|e| e[o * mid + m]) {
                    continue;
                }
                let level = m / l.inner;
                for k in 0..l.coefficients {
                    let i = l.index(o, c, m, k);
                    let (rv, pv) = (r[i] as f64, p[i] as f64);
                    let groups = [&mut overall, &mut per_channel[c], &mut per_level[level], &mut per_coefficient[k]];
                    for g in groups {
                        g.add(rv, pv);
                        if let Some((rs, ps)) = srgb {
                            g.add_srgb(rs[i] as f64, ps[i] as f64);
                        }
                    }
                }
            }
        }
    }
    if overall.elements == 0 {
        return Err(Error::format(
            &inputs.reference_path,
            "every site is empty: nothing is left to compare once the empty ones are dropped",
        ));
    }

    let colour = l.kind.is_colour();
    let named = |accs: &[Accumulator], name: &dyn Fn(usize) -> String, show: bool| -> Vec<(String, GroupMetrics)> {
        if !show {
            return Vec::new();
        }
        accs.iter().enumerate().map(|(i, a)| (name(i), a.finish(&scale, colour))).collect()
    };
    let excluded_counts = excluded.as_ref().map(|e| {
        let sites = e.iter().filter(|&&x| x).count() as u64;
        (sites, l.len() as u64 - overall.elements)
    });
    Ok(Report {
        reference: inputs.reference_path.display().to_string(),
        prediction: inputs.prediction_path.display().to_string(),
        kind: l.kind,
        shape: l.shape.clone(),
        axes: l.axes(),
        scale,
        range_source,
        excluded: excluded_counts,
        overall: overall.finish(&scale, colour),
        de2000: colour.then(|| delta_e(l, r, p, excluded.as_deref())),
        flip: inputs.images.as_ref().map(|(a, b)| {
            let f = flip::flip_ldr(a, b);
            ColourDifference { mean: f.mean, max: f.max }
        }),
        per_channel: named(&per_channel, &|c| l.channel_name(c), l.has_channels()),
        per_level: named(&per_level, &|i| i.to_string(), l.has_levels()),
        per_coefficient: named(&per_coefficient, &|k| COEFFICIENT_NAMES[k].to_string(), l.has_coefficients()),
    })
}

/// Which sites `exclude_empty` drops (see [`Options::exclude_empty`]).
fn empty_sites(l: &Layout, r: &[f32], p: &[f32]) -> Vec<bool> {
    let reference_only = matches!(l.kind, Kind::Pyramid | Kind::Stencils);
    let mid = l.levels * l.inner;
    let mut empty = vec![true; l.sites()];
    for o in 0..l.outer {
        for c in 0..l.channels {
            for m in 0..mid {
                let site = &mut empty[o * mid + m];
                for k in 0..l.coefficients {
                    let i = l.index(o, c, m, k);
                    if r[i] != 0.0 || (!reference_only && p[i] != 0.0) {
                        *site = false;
                    }
                }
            }
        }
    }
    empty
}

/// ΔE2000 per colour (a row of appearance, a pixel of an image), from linear RGB.
fn delta_e(l: &Layout, r: &[f32], p: &[f32], excluded: Option<&[bool]>) -> ColourDifference {
    debug_assert!(l.channels == 3 && l.levels * l.inner * l.coefficients == 1);
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
    for o in 0..l.outer {
        if excluded.is_some_and(|e| e[o]) {
            continue;
        }
        let rgb = |v: &[f32]| -> [f64; 3] { std::array::from_fn(|c| v[3 * o + c] as f64) };
        let de = color::delta_e2000_linear_rgb(rgb(r), rgb(p));
        sum += de;
        max = max.max(de);
        n += 1;
    }
    ColourDifference { mean: sum / n as f64, max }
}
