//! Outward normals from the smoothed occupancy.

use super::{Face, FaceSet, is_material};
use crate::filters::separable::{AxisOperator, Boundary, apply_separable, gaussian_derivative_kernel, gaussian_kernel};
use crate::volume::Volume;
use crate::{Error, Result};
use rayon::prelude::*;

/// Gaussian kernels are truncated at this many SDs (scipy's default).
pub const TRUNCATE: f64 = 4.0;

/// Outward unit normals (z, y, x) at `positions`, in millimetre space.
///
/// The normal is −∇(G_σ * occupancy) / |…|, with occupancy 1 for material and 0 for air and
/// outside the array. σ is `sigma_mm` converted to voxels per axis, and each gradient component
/// is divided by that axis's voxel size, so anisotropic voxels give the normal of the printed
/// shape, not of the voxel grid. Where the gradient vanishes (a spot symmetric in all directions,
/// such as an isolated voxel), the normal is the sum of the normals of the voxel's faces in
/// `faces`, or, if those cancel (a one-voxel wall), the normal of its first face in `faces`.
///
/// An SD that is not a positive number of mm, or whose kernels cannot be built along some axis
/// (see [`check_sigma`]), is an error naming the setting "normal smoothing SD".
pub fn outward_normals(volume: &Volume, positions: &[[i32; 3]], faces: &[u8], sigma_mm: f64) -> Result<Vec<[f32; 3]>> {
    assert_eq!(positions.len(), faces.len());
    let kernels = check_sigma(volume, sigma_mm)?;
    let shape = volume.shape;
    let h = volume.voxel_size_zyx();
    let occupancy: Vec<f64> = volume.labels.par_iter().map(|&l| if is_material(l) { 1.0 } else { 0.0 }).collect();
    let indices: Vec<usize> =
        positions.iter().map(|p| volume.index(p[0] as usize, p[1] as usize, p[2] as usize)).collect();
    let mut gradient = vec![[0.0f64; 3]; positions.len()];
    let (mut field, mut scratch) = (Vec::new(), Vec::new());
    for axis in 0..3 {
        // ∂/∂axis of the blur: the derivative kernel along `axis`, the Gaussian along the others.
        let ops: [AxisOperator; 3] = std::array::from_fn(|b| {
            let kernel = if b == axis { &kernels[b].1 } else { &kernels[b].0 };
            AxisOperator::from_correlation(shape[b], kernel, Boundary::Zero)
        });
        field.clone_from(&occupancy);
        apply_separable(&mut field, &mut scratch, shape, [&ops[0], &ops[1], &ops[2]]);
        for (g, &i) in gradient.iter_mut().zip(&indices) {
            g[axis] = field[i] / h[axis];
        }
    }
    Ok(gradient.iter().zip(faces).map(|(g, &mask)| unit_outward(g, mask, sigma_mm)).collect())
}

/// The smoothing and derivative kernels per axis (z, y, x) for an SD of `sigma_mm`, or an error
/// naming the setting "normal smoothing SD" where it is not a positive number of mm or, in voxels
/// of some axis, too wide to build (more than `filters::separable::MAX_KERNEL_RADIUS`) or too
/// narrow to differentiate.
pub fn check_sigma(volume: &Volume, sigma_mm: f64) -> Result<[(Vec<f64>, Vec<f64>); 3]> {
    if !(sigma_mm.is_finite() && sigma_mm > 0.0) {
        return Err(Error::setting("normal smoothing SD", format!("must be a positive number of mm, got {sigma_mm}")));
    }
    let h = volume.voxel_size_zyx();
    let axis_kernels = |b: usize| -> Result<(Vec<f64>, Vec<f64>)> {
        let sigma = sigma_mm / h[b];
        let named = |e: Error| {
            let why = match e {
                Error::Setting { message, .. } => message,
                other => other.to_string(),
            };
            Error::setting(
                "normal smoothing SD",
                format!("{sigma_mm} mm is {sigma:.4e} voxels of {} mm along {}: {why}", h[b], ["z", "y", "x"][b]),
            )
        };
        Ok((
            gaussian_kernel(sigma, TRUNCATE).map_err(named)?,
            gaussian_derivative_kernel(sigma, TRUNCATE).map_err(named)?,
        ))
    };
    Ok([axis_kernels(0)?, axis_kernels(1)?, axis_kernels(2)?])
}

/// −g normalised, or the face-based fallback where g is rounding noise.
pub(super) fn unit_outward(g: &[f64; 3], mask: u8, sigma_mm: f64) -> [f32; 3] {
    // Across a surface the gradient is about 1/(√(2π)·σ) per mm; a billionth of that is noise.
    let outward = [-g[0], -g[1], -g[2]];
    if norm(&outward) * sigma_mm > 1e-9 {
        return normalise(&outward);
    }
    let exposed = || FaceSet(mask).faces();
    let sum = exposed().map(Face::normal).fold([0.0; 3], |s, n| [s[0] + n[0], s[1] + n[1], s[2] + n[2]]);
    // A sum of axis unit vectors is either zero or at least 1 long.
    if norm(&sum) > 0.5 {
        return normalise(&sum);
    }
    exposed().next().map_or([0.0; 3], |f| normalise(&f.normal()))
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn normalise(v: &[f64; 3]) -> [f32; 3] {
    let n = norm(v);
    [(v[0] / n) as f32, (v[1] / n) as f32, (v[2] / n) as f32]
}
