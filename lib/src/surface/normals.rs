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
    normals_in_slabs(volume, positions, faces, sigma_mm, SLAB_BYTES)
}

/// [`outward_normals`] with slabs of about `slab_bytes`.
pub(super) fn normals_in_slabs(
    volume: &Volume,
    positions: &[[i32; 3]],
    faces: &[u8],
    sigma_mm: f64,
    slab_bytes: usize,
) -> Result<Vec<[f32; 3]>> {
    assert_eq!(positions.len(), faces.len());
    let kernels = check_sigma(volume, sigma_mm)?;
    let [nz, ny, nx] = volume.shape;
    let h = volume.voxel_size_zyx();
    let halo = kernels[0].0.len().max(kernels[0].1.len()) / 2;
    // The blur runs over slabs of whole z layers with `halo` layers of input on either side, so its
    // memory is bounded whatever the volume's depth; the values at the slab's own layers are those
    // of the blur of the whole volume (test), since a layer's output reads input within `halo`.
    let plane_bytes = (ny * nx * 3 * std::mem::size_of::<f64>()).max(1);
    let planes = (slab_bytes / plane_bytes).max(2 * halo + 1);
    let step = (planes - 2 * halo).clamp(1, nz.max(1));
    let mut gradient = vec![[0.0f64; 3]; positions.len()];
    let mut order: Vec<usize> = (0..positions.len()).collect();
    order.sort_by_key(|&i| positions[i][0]);
    let (mut occupancy, mut field, mut scratch) = (Vec::new(), Vec::new(), Vec::new());
    let mut next = 0;
    for z0 in (0..nz).step_by(step) {
        let z1 = (z0 + step).min(nz);
        let take = order[next..].iter().take_while(|&&i| (positions[i][0] as usize) < z1).count();
        let in_slab = &order[next..next + take];
        next += take;
        if in_slab.is_empty() {
            continue;
        }
        let (za, zb) = (z0.saturating_sub(halo), (z1 + halo).min(nz));
        let shape = [zb - za, ny, nx];
        occupancy.clear();
        occupancy.par_extend(
            volume.labels[za * ny * nx..zb * ny * nx].par_iter().map(|&l| if is_material(l) { 1.0 } else { 0.0 }),
        );
        for axis in 0..3 {
            // ∂/∂axis of the blur: the derivative kernel along `axis`, the Gaussian along the others.
            let ops: [AxisOperator; 3] = std::array::from_fn(|b| {
                let kernel = if b == axis { &kernels[b].1 } else { &kernels[b].0 };
                AxisOperator::from_correlation(shape[b], kernel, Boundary::Zero)
            });
            field.clone_from(&occupancy);
            apply_separable(&mut field, &mut scratch, shape, [&ops[0], &ops[1], &ops[2]]);
            for &i in in_slab {
                let p = positions[i];
                let at = ((p[0] as usize - za) * ny + p[1] as usize) * nx + p[2] as usize;
                gradient[i][axis] = field[at] / h[axis];
            }
        }
    }
    Ok(gradient.iter().zip(faces).map(|(g, &mask)| unit_outward(g, mask, sigma_mm)).collect())
}

/// About how much memory the blur of one slab of z layers may take (three f64 fields).
const SLAB_BYTES: usize = 384 << 20;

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
