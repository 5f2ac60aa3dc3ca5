//! Separable linear filtering of 3D fields as matrix products.
//!
//! A 1D filter along an axis of n voxels is an n × n matrix once the boundary rule is folded in
//! (for `Nearest`, the weights that fall outside land on the edge voxel). Applying it is then a
//! matrix product over all lines of the field at once, which is exact for any kernel width, even
//! one much wider than the axis, and costs at most n multiply-adds per voxel. The matrix is banded
//! for narrow kernels, so it is applied in row blocks that skip the zeros.

use crate::{Error, Result};
use rayon::prelude::*;

/// The widest Gaussian kernel built: a radius of 2²⁰ voxels (a kernel of 16 MiB of f64). Far
/// wider than any axis a volume can have within the allocation limit's few GiB per field, so it
/// refuses only SDs or truncations that are mistakes (an SD of 10⁹ voxels, `--truncate 1e9`).
pub const MAX_KERNEL_RADIUS: usize = 1 << 20;

/// What a filter sees outside the field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Boundary {
    /// The nearest edge value (scipy's `mode='nearest'`; thesis §1.1 strategy 5).
    Nearest,
    /// Zero (scipy's `mode='constant', cval=0`).
    Zero,
}

/// A linear operator along one axis: out[i] = Σ_k matrix[i][k] · in[k], from n voxels to `rows`
/// outputs (n for a filter, fewer for a filter sampled at some positions).
#[derive(Debug, Clone)]
pub struct AxisOperator {
    n: usize,
    rows: usize,
    /// Row-major rows × n.
    matrix: Vec<f64>,
    /// Row blocks `(i0, i1, k0, k1)`: rows i0..i1 have their non-zeros within columns k0..k1.
    blocks: Vec<(usize, usize, usize, usize)>,
}

/// Radius of scipy's truncated Gaussian kernel: `int(truncate · σ + 0.5)`, or an error (naming
/// the setting "Gaussian kernel") where σ or `truncate` is not a finite number ≥ 0 (σ) or > 0
/// (`truncate`), or the radius exceeds [`MAX_KERNEL_RADIUS`].
pub fn gaussian_radius(sigma: f64, truncate: f64) -> Result<usize> {
    if !(sigma.is_finite() && sigma >= 0.0) {
        return Err(Error::setting(
            "Gaussian kernel",
            format!("the SD must be a finite number of voxels ≥ 0, got {sigma}"),
        ));
    }
    if !(truncate.is_finite() && truncate > 0.0) {
        return Err(Error::setting(
            "Gaussian kernel",
            format!("the truncation must be a positive number of SDs, got {truncate}"),
        ));
    }
    let radius = (truncate * sigma + 0.5).floor();
    if radius.is_nan() || radius > MAX_KERNEL_RADIUS as f64 {
        return Err(Error::setting(
            "Gaussian kernel",
            format!(
                "an SD of {sigma} voxels cut at {truncate} SDs needs a kernel radius of {radius:.3e} voxels, \
                 more than the limit of {MAX_KERNEL_RADIUS} voxels"
            ),
        ));
    }
    Ok(radius as usize)
}

/// The sampled Gaussian of SD `sigma`, truncated at `truncate · σ`, normalised to sum 1
/// (the kernel of `scipy.ndimage.gaussian_filter`). Index `radius` is the centre. Errors as
/// [`gaussian_radius`].
pub fn gaussian_kernel(sigma: f64, truncate: f64) -> Result<Vec<f64>> {
    let radius = gaussian_radius(sigma, truncate)? as i64;
    if radius == 0 {
        return Ok(vec![1.0]);
    }
    let weights: Vec<f64> = (-radius..=radius).map(|j| (-0.5 * (j * j) as f64 / (sigma * sigma)).exp()).collect();
    let sum: f64 = weights.iter().sum();
    Ok(weights.iter().map(|w| w / sum).collect())
}

/// The derivative of [`gaussian_kernel`] with respect to position (per voxel), for gradients:
/// convolving with it gives d/dx of the blurred field. Needs σ > 0.
pub fn gaussian_derivative_kernel(sigma: f64, truncate: f64) -> Result<Vec<f64>> {
    if sigma.is_nan() || sigma <= 0.0 {
        return Err(Error::setting("Gaussian kernel", format!("a derivative kernel needs an SD > 0, got {sigma}")));
    }
    let g = gaussian_kernel(sigma, truncate)?;
    let radius = (g.len() / 2) as i64;
    if radius == 0 {
        return Err(Error::setting(
            "Gaussian kernel",
            format!("an SD of {sigma} voxels cut at {truncate} SDs is too narrow for a derivative (radius 0)"),
        ));
    }
    // out[i] = Σ_j w[j] in[i + j] is a correlation; d/di of Σ_t G(t) in(i − t) correlates with −G'(j)
    // at offset +j, and −G'(j) = (j/σ²)·G(j).
    // Normalised by Σ j²·G(j) instead of σ² so that a linear ramp is differentiated exactly
    // despite sampling and truncation.
    let second_moment: f64 = g.iter().enumerate().map(|(idx, w)| ((idx as i64 - radius) as f64).powi(2) * w).sum();
    Ok(g.iter().enumerate().map(|(idx, w)| (idx as i64 - radius) as f64 * w / second_moment).collect())
}

/// The kernel restricted to the offsets an axis of `n` voxels can see, −(n − 1)..=(n − 1): with
/// `Nearest` every weight further out lands on the edge voxel as the one at ±(n − 1) does, so
/// it is added to that one; with `Zero` it never lands inside and is dropped. The operator is
/// the same; building it costs n · (2n − 1) instead of n · kernel length.
fn fold_kernel(n: usize, kernel: &[f64], boundary: Boundary) -> std::borrow::Cow<'_, [f64]> {
    let r = kernel.len() / 2;
    if r < n {
        return std::borrow::Cow::Borrowed(kernel);
    }
    let keep = n - 1;
    let mut folded = kernel[r - keep..=r + keep].to_vec();
    if boundary == Boundary::Nearest {
        folded[0] += kernel[..r - keep].iter().sum::<f64>();
        folded[2 * keep] += kernel[r + keep + 1..].iter().sum::<f64>();
    }
    std::borrow::Cow::Owned(folded)
}

impl AxisOperator {
    pub fn identity(n: usize) -> Self {
        Self::from_correlation(n, &[1.0], Boundary::Zero)
    }

    /// The correlation `out[i] = Σ_j kernel[j] · in[i + j − r]` (r = kernel.len() / 2) with `boundary`.
    pub fn from_correlation(n: usize, kernel: &[f64], boundary: Boundary) -> Self {
        assert!(n > 0 && kernel.len() % 2 == 1, "axis must be non-empty and the kernel of odd length");
        let kernel = &*fold_kernel(n, kernel, boundary);
        let r = (kernel.len() / 2) as i64;
        let mut matrix = vec![0.0; n * n];
        for i in 0..n {
            let row = &mut matrix[i * n..(i + 1) * n];
            for (j, &w) in kernel.iter().enumerate() {
                let k = i as i64 + j as i64 - r;
                let k = match boundary {
                    Boundary::Nearest => k.clamp(0, n as i64 - 1),
                    Boundary::Zero if k < 0 || k >= n as i64 => continue,
                    Boundary::Zero => k,
                };
                row[k as usize] += w;
            }
        }
        Self::from_matrix(n, n, matrix, kernel.len())
    }

    /// Wraps a row-major rows × n matrix, cut into row blocks of about `band` rows (the kernel's
    /// width) that skip the zero columns.
    fn from_matrix(n: usize, rows: usize, matrix: Vec<f64>, band: usize) -> Self {
        let block = band.clamp(8, 64);
        let blocks = (0..rows)
            .step_by(block)
            .map(|i0| {
                let i1 = (i0 + block).min(rows);
                let row = |i: usize| &matrix[i * n..(i + 1) * n];
                let k0 = (i0..i1).filter_map(|i| row(i).iter().position(|&w| w != 0.0)).min().unwrap_or(i0.min(n));
                let k1 = (i0..i1).filter_map(|i| row(i).iter().rposition(|&w| w != 0.0)).max().map_or(k0, |k| k + 1);
                (i0, i1, k0, k1)
            })
            .collect();
        AxisOperator { n, rows, matrix, blocks }
    }

    /// The Gaussian blur of SD `sigma` voxels with the nearest-edge boundary, evaluated only at
    /// the voxel coordinates `positions`, which may lie outside 0..n (there it is the blur of the
    /// edge-extended field): a positions.len() × n operator. Row i equals row `positions[i]` of
    /// [`Self::gaussian`] where that is inside the axis. Errors as [`gaussian_radius`].
    pub fn gaussian_at(n: usize, sigma: f64, truncate: f64, positions: &[i64]) -> Result<Self> {
        assert!(n > 0 && !positions.is_empty(), "axis and positions must be non-empty");
        let kernel = gaussian_kernel(sigma, truncate)?;
        let r = (kernel.len() / 2) as i64;
        let mut matrix = vec![0.0; positions.len() * n];
        for (row, &p) in matrix.chunks_exact_mut(n).zip(positions) {
            for (j, &w) in kernel.iter().enumerate() {
                row[(p + j as i64 - r).clamp(0, n as i64 - 1) as usize] += w;
            }
        }
        Ok(Self::from_matrix(n, positions.len(), matrix, kernel.len()))
    }

    /// Gaussian blur of SD `sigma` voxels (identity for σ = 0); errors as [`gaussian_radius`].
    pub fn gaussian(n: usize, sigma: f64, truncate: f64, boundary: Boundary) -> Result<Self> {
        Ok(Self::from_correlation(n, &gaussian_kernel(sigma, truncate)?, boundary))
    }

    /// Voxels in (the axis it applies to).
    pub fn len(&self) -> usize {
        self.n
    }

    /// Values out.
    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    pub fn weight(&self, i: usize, k: usize) -> f64 {
        assert!(i < self.rows && k < self.n, "weight ({i}, {k}) of a {} × {} operator", self.rows, self.n);
        self.matrix[i * self.n + k]
    }
}

/// A raw pointer that may cross threads: each task writes a disjoint part of the output.
#[derive(Clone, Copy)]
struct SharedMut(*mut f64);
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}

/// Applies `op` along `axis` (0 = z, 1 = y, 2 = x) of a C-order (z, y, x) field of `shape` into
/// `out`, whose shape is `shape` with that axis `op.rows()` long.
pub fn apply_axis(input: &[f64], out: &mut [f64], shape: [usize; 3], axis: usize, op: &AxisOperator) {
    let [nz, ny, nx] = shape;
    assert_eq!(input.len(), nz * ny * nx);
    assert_eq!(op.n, shape[axis], "operator length does not match axis {axis}");
    assert_eq!(out.len(), input.len() / op.n * op.rows, "output length for axis {axis}");
    let n = op.n;
    let rows_out = op.rows;
    let m = op.matrix.as_ptr() as usize;
    let src = input.as_ptr() as usize;
    let dst = SharedMut(out.as_mut_ptr());
    // SAFETY (all three arms): every pointer stays inside its buffer (block bounds are within the
    // axis, chunk bounds within the lines), and parallel tasks write disjoint ranges of `out`.
    match axis {
        2 => {
            // out[r, i] = Σ_k in[r, k] · M[i, k] over the rows r of length nx.
            let rows = nz * ny;
            let chunk = 256;
            (0..rows.div_ceil(chunk)).into_par_iter().for_each(|c| {
                let r0 = c * chunk;
                let mrows = chunk.min(rows - r0);
                for &(i0, i1, k0, k1) in &op.blocks {
                    unsafe {
                        matrixmultiply::dgemm(
                            mrows,
                            k1 - k0,
                            i1 - i0,
                            1.0,
                            (src as *const f64).add(r0 * nx + k0),
                            nx as isize,
                            1,
                            (m as *const f64).add(i0 * n + k0),
                            1,
                            n as isize,
                            0.0,
                            { dst }.0.add(r0 * rows_out + i0),
                            rows_out as isize,
                            1,
                        );
                    }
                }
            });
        }
        1 => {
            // For each z: out[i, x] = Σ_k M[i, k] · in[k, x].
            (0..nz).into_par_iter().for_each(|z| {
                let (base, base_out) = (z * ny * nx, z * rows_out * nx);
                for &(i0, i1, k0, k1) in &op.blocks {
                    unsafe {
                        matrixmultiply::dgemm(
                            i1 - i0,
                            k1 - k0,
                            nx,
                            1.0,
                            (m as *const f64).add(i0 * n + k0),
                            n as isize,
                            1,
                            (src as *const f64).add(base + k0 * nx),
                            nx as isize,
                            1,
                            0.0,
                            { dst }.0.add(base_out + i0 * nx),
                            nx as isize,
                            1,
                        );
                    }
                }
            });
        }
        0 => {
            // out[i, c] = Σ_k M[i, k] · in[k, c] over the columns c of a (z, y·x) matrix.
            let cols = ny * nx;
            let chunk = 512;
            (0..cols.div_ceil(chunk)).into_par_iter().for_each(|c| {
                let c0 = c * chunk;
                let ncols = chunk.min(cols - c0);
                for &(i0, i1, k0, k1) in &op.blocks {
                    unsafe {
                        matrixmultiply::dgemm(
                            i1 - i0,
                            k1 - k0,
                            ncols,
                            1.0,
                            (m as *const f64).add(i0 * n + k0),
                            n as isize,
                            1,
                            (src as *const f64).add(k0 * cols + c0),
                            cols as isize,
                            1,
                            0.0,
                            { dst }.0.add(i0 * cols + c0),
                            cols as isize,
                            1,
                        );
                    }
                }
            });
        }
        _ => panic!("axis must be 0, 1 or 2"),
    }
}

/// Applies one operator per axis (z, y, x) in turn; `field` holds the result, `scratch` is reused.
/// Returns the result's shape: `shape` with each axis `rows()` of its operator long.
pub fn apply_separable(
    field: &mut Vec<f64>,
    scratch: &mut Vec<f64>,
    shape: [usize; 3],
    ops: [&AxisOperator; 3],
) -> [usize; 3] {
    let mut shape = shape;
    for (axis, op) in ops.iter().enumerate() {
        let mut out_shape = shape;
        out_shape[axis] = op.rows;
        scratch.resize(out_shape.iter().product(), 0.0);
        apply_axis(field, scratch, shape, axis, op);
        std::mem::swap(field, scratch);
        shape = out_shape;
    }
    shape
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct evaluation of the correlation with the boundary rule, for comparison.
    fn direct(line: &[f64], kernel: &[f64], boundary: Boundary) -> Vec<f64> {
        let n = line.len() as i64;
        let r = (kernel.len() / 2) as i64;
        (0..n)
            .map(|i| {
                kernel
                    .iter()
                    .enumerate()
                    .map(|(j, w)| {
                        let k = i + j as i64 - r;
                        match boundary {
                            Boundary::Nearest => w * line[k.clamp(0, n - 1) as usize],
                            Boundary::Zero if (0..n).contains(&k) => w * line[k as usize],
                            Boundary::Zero => 0.0,
                        }
                    })
                    .sum()
            })
            .collect()
    }

    #[test]
    fn every_axis_matches_direct_correlation_even_for_kernels_wider_than_the_axis() {
        let shape = [7, 5, 9];
        let field: Vec<f64> = (0..7 * 5 * 9).map(|i| ((i * 37 % 11) as f64).sin()).collect();
        for sigma in [0.0, 1.0, 3.0, 40.0] {
            for boundary in [Boundary::Nearest, Boundary::Zero] {
                let kernel = gaussian_kernel(sigma, 4.0).unwrap();
                for axis in 0..3 {
                    let op = AxisOperator::from_correlation(shape[axis], &kernel, boundary);
                    let mut out = vec![0.0; field.len()];
                    apply_axis(&field, &mut out, shape, axis, &op);
                    let strides = [45, 9, 1];
                    for a in 0..shape[(axis + 1) % 3] {
                        for b in 0..shape[(axis + 2) % 3] {
                            let base = a * strides[(axis + 1) % 3] + b * strides[(axis + 2) % 3];
                            let line: Vec<f64> = (0..shape[axis]).map(|i| field[base + i * strides[axis]]).collect();
                            let want = direct(&line, &kernel, boundary);
                            for i in 0..shape[axis] {
                                let got = out[base + i * strides[axis]];
                                assert!((got - want[i]).abs() < 1e-12, "σ {sigma} axis {axis}: {got} vs {}", want[i]);
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_sampled_gaussian_is_the_blur_of_the_edge_extended_field_at_its_positions() {
        let shape = [6, 7, 11];
        let field: Vec<f64> = (0..6 * 7 * 11).map(|i| ((i * 29 % 13) as f64).cos()).collect();
        for sigma in [1.0, 2.0, 16.0] {
            let kernel = gaussian_kernel(sigma, 4.0).unwrap();
            let positions: [Vec<i64>; 3] = [vec![-1, 0, 2, 5, 7], vec![-3, 3, 9], vec![-2, 0, 1, 4, 10, 12]];
            let ops: [AxisOperator; 3] =
                std::array::from_fn(|a| AxisOperator::gaussian_at(shape[a], sigma, 4.0, &positions[a]).unwrap());
            let (mut out, mut scratch) = (field.clone(), Vec::new());
            let out_shape = apply_separable(&mut out, &mut scratch, shape, [&ops[0], &ops[1], &ops[2]]);
            assert_eq!(out_shape, [5, 3, 6]);
            // Direct: the separable sum over the clamped (edge-extended) field.
            let r = (kernel.len() / 2) as i64;
            let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
            for (iz, &pz) in positions[0].iter().enumerate() {
                for (iy, &py) in positions[1].iter().enumerate() {
                    for (ix, &px) in positions[2].iter().enumerate() {
                        let mut want = 0.0;
                        for (jz, wz) in kernel.iter().enumerate() {
                            for (jy, wy) in kernel.iter().enumerate() {
                                for (jx, wx) in kernel.iter().enumerate() {
                                    let z = clamp(pz + jz as i64 - r, 6);
                                    let y = clamp(py + jy as i64 - r, 7);
                                    let x = clamp(px + jx as i64 - r, 11);
                                    want += wz * wy * wx * field[(z * 7 + y) * 11 + x];
                                }
                            }
                        }
                        let got = out[(iz * 3 + iy) * 6 + ix];
                        assert!((got - want).abs() < 1e-12, "σ {sigma} at ({pz}, {py}, {px}): {got} vs {want}");
                    }
                }
            }
            let square = AxisOperator::gaussian(11, sigma, 4.0, Boundary::Nearest).unwrap();
            for (i, &p) in positions[2].iter().enumerate().filter(|(_, p)| (0..11).contains(*p)) {
                for k in 0..11 {
                    assert!((ops[2].weight(i, k) - square.weight(p as usize, k)).abs() < 1e-15);
                }
            }
        }
    }

    #[test]
    fn nearest_rows_sum_to_one() {
        let op = AxisOperator::gaussian(59, 128.0, 4.0, Boundary::Nearest).unwrap();
        for i in 0..59 {
            let s: f64 = (0..59).map(|k| op.weight(i, k)).sum();
            assert!((s - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn derivative_kernel_differentiates_a_ramp() {
        let k = gaussian_derivative_kernel(2.0, 4.0).unwrap();
        let line: Vec<f64> = (0..40).map(|i| 3.0 * i as f64).collect();
        let d = direct(&line, &k, Boundary::Zero);
        assert!((d[20] - 3.0).abs() < 1e-12, "{}", d[20]);
    }

    #[test]
    fn folding_a_kernel_wider_than_the_axis_changes_nothing() {
        let line: Vec<f64> = (0..6).map(|i| ((i * 7 % 5) as f64).cos()).collect();
        let kernel = gaussian_kernel(30.0, 4.0).unwrap();
        for boundary in [Boundary::Nearest, Boundary::Zero] {
            let op = AxisOperator::from_correlation(6, &kernel, boundary);
            let mut out = vec![0.0; 6];
            apply_axis(&line, &mut out, [1, 1, 6], 2, &op);
            let want = direct(&line, &kernel, boundary);
            for i in 0..6 {
                assert!((out[i] - want[i]).abs() < 1e-12, "{boundary:?} {i}: {} vs {}", out[i], want[i]);
            }
        }
    }

    #[test]
    fn absurd_kernels_are_errors_not_panics() {
        for (sigma, truncate, needle) in [
            (1e303, 4.0, "more than the limit"),
            (1.0, 1e9 * 1e9, "more than the limit"),
            (f64::NAN, 4.0, "SD"),
            (-1.0, 4.0, "SD"),
            (1.0, f64::NAN, "truncation"),
            (1.0, 0.0, "truncation"),
        ] {
            let err = gaussian_kernel(sigma, truncate).unwrap_err().to_string();
            assert!(err.contains("Gaussian kernel") && err.contains(needle), "σ {sigma} t {truncate}: {err}");
        }
        assert!(gaussian_derivative_kernel(0.0, 4.0).is_err());
        assert_eq!(gaussian_kernel(0.0, 4.0).unwrap(), vec![1.0]);
    }
}
