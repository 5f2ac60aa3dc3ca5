//! A small neural-network engine: dense layers with their backward passes, ReLU, and the matrix
//! product they share, over the `gemm` crate (f32, run-time CPU dispatch, rayon for large products).
//!
//! Everything here works on caller-owned, row-major `f32` buffers, so the hot loops allocate nothing;
//! the representation network (`repnet`) and the appearance network build on these pieces.

pub mod adam;
pub mod amx;
pub mod dense;

pub use dense::{Dense, bias_relu, bias_residual_relu, column_sums, relu, relu_backward};

/// Products with at least this many multiply-adds use rayon inside `gemm` (when not already on a
/// rayon worker thread, where the caller parallelises over the batch instead).
const PARALLEL_FLOPS: usize = 1 << 21;

/// C (m × n) = beta_c·C + A (m × k) · B (k × n), every matrix given by its pointer and its row and
/// column strides (in elements). `accumulate` false means C is overwritten (beta_c = 0).
///
/// # Safety
/// The strides must describe memory inside the slices' bounds; checked by the callers below.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn matmul(
    m: usize,
    n: usize,
    k: usize,
    c: &mut [f32],
    c_rs: usize,
    accumulate: bool,
    a: &[f32],
    a_rs: usize,
    a_cs: usize,
    b: &[f32],
    b_rs: usize,
    b_cs: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(c.len() >= (m - 1) * c_rs + n, "matmul: C too small");
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                c[i * c_rs..i * c_rs + n].fill(0.0);
            }
        }
        return;
    }
    assert!(a.len() > (m - 1) * a_rs + (k - 1) * a_cs, "matmul: A too small");
    assert!(b.len() > (k - 1) * b_rs + (n - 1) * b_cs, "matmul: B too small");
    let parallelism = if m * n * k >= PARALLEL_FLOPS && rayon::current_thread_index().is_none() {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the asserts above bound every element the strides can reach.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            c_rs as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}
