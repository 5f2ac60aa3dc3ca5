//! bf16 matrix products on Intel AMX (AMX-TILE, AMX-BF16) with f32 accumulation, and the
//! AVX-512 conversions around them, for inference where bf16 inputs are good enough.
//!
//! Detected at run time ([`available`]: the CPU's CPUID bits, AVX512-BF16 for the conversions, and
//! the Linux kernel's permission for the tile state, asked for once with `arch_prctl`); nothing
//! here runs elsewhere. The products take their left operand as bf16 rows and their right operand
//! pre-packed ([`PackedBf16`]) in AMX's VNNI tile layout; each output element is the f32 sum of
//! bf16 × bf16 products (exact), so the only rounding beyond f32's is the inputs' to bf16
//! (8 significant bits, relative 2⁻⁹).
//!
//! The kernel: 2 × 2 tiles of 16 × 16 f32 outputs (tmm0–3) from two 16 × 32 bf16 row tiles (tmm4,
//! tmm5) and two 32 × 16 weight tiles (tmm6, tmm7) per 32 of the inner dimension.

use std::marker::PhantomData;

/// One 64-byte line: the alignment the tile loads want.
#[repr(C, align(64))]
#[derive(Clone, Copy)]
struct Line([u8; 64]);

/// Element types an [`Aligned`] buffer can hold (all bit patterns valid, no drop).
pub trait Plain: Copy + Default + 'static {}
impl Plain for f32 {}
impl Plain for u16 {}

/// A zero-initialised buffer of `len` elements starting on a 64-byte boundary.
pub struct Aligned<T: Plain> {
    lines: Vec<Line>,
    len: usize,
    _t: PhantomData<T>,
}

impl<T: Plain> Aligned<T> {
    pub fn zeros(len: usize) -> Self {
        let bytes = len * std::mem::size_of::<T>();
        Aligned { lines: vec![Line([0; 64]); bytes.div_ceil(64)], len, _t: PhantomData }
    }

    pub fn as_slice(&self) -> &[T] {
        // SAFETY: the lines hold at least len × size_of::<T>() initialised bytes, aligned to 64,
        // and every bit pattern is a valid T (Plain: f32, u16).
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr() as *const T, self.len) }
    }

    pub fn as_mut_slice(&mut self) -> &mut [T] {
        // SAFETY: as in as_slice, borrowed mutably.
        unsafe { std::slice::from_raw_parts_mut(self.lines.as_mut_ptr() as *mut T, self.len) }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// f32 → bf16, rounding to nearest even (finite inputs).
pub fn to_bf16(x: f32) -> u16 {
    let b = x.to_bits();
    ((b + 0x7FFF + ((b >> 16) & 1)) >> 16) as u16
}

/// bf16 → f32 (exact).
pub fn from_bf16(x: u16) -> f32 {
    f32::from_bits((x as u32) << 16)
}

/// The right operand of [`matmul_bf16`]: a k × n matrix (both padded to multiples of 32 with
/// zeros) in VNNI tiles: tile (column block jt of 16, inner block kk of 32) holds 16 rows of
/// 16 pairs (W[kk·32 + 2r + p][jt·16 + c], p = 0, 1).
pub struct PackedBf16 {
    k: usize,
    n: usize,
    data: Aligned<u16>,
}

impl PackedBf16 {
    /// A zero k × n matrix (k and n rounded up to multiples of 32).
    pub fn zeros(k: usize, n: usize) -> Self {
        let (k, n) = (k.next_multiple_of(32), n.next_multiple_of(32));
        PackedBf16 { k, n, data: Aligned::zeros(k * n) }
    }

    /// Writes `weight` (inputs × outputs, row-major) into rows `row0 …` and columns `0 … outputs`.
    pub fn set(&mut self, row0: usize, weight: &[f32], inputs: usize, outputs: usize) {
        assert_eq!(weight.len(), inputs * outputs, "PackedBf16::set: weight has the wrong size");
        assert!(row0 + inputs <= self.k && outputs <= self.n, "PackedBf16::set: block outside the matrix");
        let kb = self.k / 32;
        let data = self.data.as_mut_slice();
        for i in 0..inputs {
            let k = row0 + i;
            let (kk, r, p) = (k / 32, (k % 32) / 2, k % 2);
            for (o, &w) in weight[i * outputs..(i + 1) * outputs].iter().enumerate() {
                let (jt, c) = (o / 16, o % 16);
                data[(jt * kb + kk) * 512 + r * 32 + c * 2 + p] = to_bf16(w);
            }
        }
    }

    /// Rows (inner dimension), a multiple of 32.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Columns, a multiple of 32.
    pub fn n(&self) -> usize {
        self.n
    }
}

/// Whether this machine runs [`matmul_bf16`] and the conversions: x86-64 Linux with AMX-TILE,
/// AMX-BF16, AVX512-BF16 and AVX512-BW, and the kernel's permission for the tile state (asked
/// for once per process).
pub fn available() -> bool {
    static AVAILABLE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AVAILABLE.get_or_init(imp::detect)
}

/// c (m × w.n(), row stride ldc) = a (m × k bf16, row stride lda) · w[..k] (or c += … with
/// `accumulate`). m and k multiples of 32, k ≤ w.k(); lda a multiple of 32 and ldc of 16, and
/// `a` and `c` starting on 64-byte boundaries (as [`Aligned`] buffers do). Panics unless
/// [`available`].
#[allow(clippy::too_many_arguments)]
pub fn matmul_bf16(
    m: usize,
    k: usize,
    a: &[u16],
    lda: usize,
    w: &PackedBf16,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    assert!(available(), "matmul_bf16: AMX-BF16 is not available on this machine");
    let n = w.n;
    assert!(m.is_multiple_of(32) && k.is_multiple_of(32) && k <= w.k, "matmul_bf16: m {m}, k {k} (packed k {})", w.k);
    assert!(
        lda.is_multiple_of(32) && lda >= k && ldc.is_multiple_of(16) && ldc >= n,
        "matmul_bf16: strides {lda}, {ldc}"
    );
    assert!(
        (a.as_ptr() as usize).is_multiple_of(64) && (c.as_ptr() as usize).is_multiple_of(64),
        "matmul_bf16: operands not 64-byte aligned"
    );
    if m == 0 || k == 0 {
        if !accumulate {
            for i in 0..m {
                c[i * ldc..i * ldc + n].fill(0.0);
            }
        }
        return;
    }
    assert!(a.len() >= (m - 1) * lda + k, "matmul_bf16: a too small");
    assert!(c.len() >= (m - 1) * ldc + n, "matmul_bf16: c too small");
    // SAFETY: available() holds (CPU features and the kernel's permission), and the asserts bound
    // every tile row the kernel loads or stores: rows i … i+31 < m of a (k columns) and of c (n
    // columns), and the packed tiles of w up to k.
    unsafe { imp::matmul(m, k, a.as_ptr(), lda, w, c.as_mut_ptr(), ldc, accumulate) }
}

/// dst[i] = bf16(max(src[i] + bias[i], 0)) for i < bias.len(), per row: `rows` rows of src
/// (stride src_stride) into rows of dst (stride dst_stride). Panics unless [`available`].
pub fn bias_relu_bf16(src: &[f32], src_stride: usize, bias: &[f32], dst: &mut [u16], dst_stride: usize, rows: usize) {
    assert!(available(), "bias_relu_bf16: AVX512-BF16 is not available on this machine");
    let n = bias.len();
    if rows == 0 {
        return;
    }
    assert!(src.len() >= (rows - 1) * src_stride + n && dst.len() >= (rows - 1) * dst_stride + n);
    // SAFETY: available() includes AVX512-F, -BW, -VL and -BF16.
    unsafe { imp::bias_relu_bf16(src, src_stride, bias, dst, dst_stride, rows) }
}

/// h[i] ← max(q[i] + bias[i] + h[i]·residual, 0) (f32, `residual` false ignores h), and
/// dst[i] = bf16(h[i]), for rows of bias.len() (h contiguous, dst with stride dst_stride).
pub fn residual_relu_bf16(q: &[f32], bias: &[f32], h: &mut [f32], residual: bool, dst: &mut [u16], dst_stride: usize) {
    assert!(available(), "residual_relu_bf16: AVX512-BF16 is not available on this machine");
    let n = bias.len();
    let rows = h.len() / n;
    assert!(q.len() >= rows * n && (rows == 0 || dst.len() >= (rows - 1) * dst_stride + n));
    // SAFETY: available() includes AVX512-F, -BW, -VL and -BF16.
    unsafe { imp::residual_relu_bf16(q, bias, h, residual, dst, dst_stride) }
}

/// A gather of `rows` rows of `used` values from a source of at least `source_len` floats into
/// rows of `row` bf16 (`used` ≤ `row`; positions past `used` are left alone): see [`gather_bf16`].
pub struct GatherTable {
    index: Vec<i32>,
    rows: usize,
    row: usize,
    used: usize,
    source_len: usize,
}

impl GatherTable {
    /// `index[r][i]`: the source index of value i of row r. Panics on an index ≥ `source_len`.
    pub fn new(index: &[Vec<usize>], row: usize, source_len: usize) -> Self {
        let used = index.first().map_or(0, Vec::len);
        assert!(used <= row && index.iter().all(|r| r.len() == used), "GatherTable: rows of unequal length");
        assert!(index.iter().flatten().all(|&i| i < source_len), "GatherTable: index outside the source");
        assert!(source_len <= i32::MAX as usize);
        let mut flat = vec![0i32; index.len() * row];
        for (r, indices) in index.iter().enumerate() {
            for (i, &v) in indices.iter().enumerate() {
                flat[r * row + i] = v as i32;
            }
        }
        GatherTable { index: flat, rows: index.len(), row, used, source_len }
    }

    /// Values written per call: rows × row.
    pub fn output_len(&self) -> usize {
        self.rows * self.row
    }
}

/// dst[r·row + i] = bf16(scale · src[index[r][i]]) for i < used, the table's rows (AVX-512
/// gathers). Panics unless [`available`] or if the buffers are too short.
pub fn gather_bf16(table: &GatherTable, src: &[f32], scale: f32, dst: &mut [u16]) {
    assert!(available(), "gather_bf16: AVX512-BF16 is not available on this machine");
    assert!(src.len() >= table.source_len && dst.len() >= table.output_len(), "gather_bf16: buffers too short");
    // SAFETY: available(); every index was checked against source_len ≤ src.len() and every store
    // stays inside rows × row ≤ dst.len().
    unsafe { imp::gather_bf16(table, src, scale, dst) }
}

/// Asks the CPU to bring `data` into its caches ahead of use (a hint; nothing elsewhere).
pub fn prefetch(data: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    for line in data.chunks(16) {
        // SAFETY: a prefetch of an address inside `data`; it never faults.
        unsafe { core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(line.as_ptr() as *const i8) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
mod imp {
    use super::{GatherTable, PackedBf16};
    use core::arch::x86_64::*;
    use std::arch::asm;

    pub fn detect() -> bool {
        // CPUID.(7,0):EDX bit 22 AMX-BF16, bit 24 AMX-TILE.
        let leaf7 = __cpuid_count(7, 0);
        let amx = leaf7.edx & (1 << 22) != 0 && leaf7.edx & (1 << 24) != 0;
        let avx = is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512bw")
            && is_x86_feature_detected!("avx512vl")
            && is_x86_feature_detected!("avx512bf16");
        // ARCH_REQ_XCOMP_PERM (0x1023) for XFEATURE_XTILEDATA (18): the kernel enables the tile
        // state for this process (and its threads), or refuses.
        amx && avx && unsafe { arch_prctl(0x1023, 18) } == 0
    }

    unsafe fn arch_prctl(code: u64, arg: u64) -> i64 {
        let ret: i64;
        // SAFETY: the arch_prctl system call (158) with two integer arguments; it touches no memory.
        unsafe {
            asm!("syscall", inlateout("rax") 158i64 => ret, in("rdi") code, in("rsi") arg,
                 out("rcx") _, out("r11") _, options(nostack));
        }
        ret
    }

    /// Inner-dimension blocks of 32 per pass over the output.
    const KC_BLOCKS: usize = 15;

    /// Palette 1, eight tiles of 16 rows × 64 bytes.
    #[repr(C, align(64))]
    struct TileConfig([u8; 64]);

    #[allow(clippy::too_many_arguments)]
    pub unsafe fn matmul(
        m: usize,
        k: usize,
        a: *const u16,
        lda: usize,
        w: &PackedBf16,
        c: *mut f32,
        ldc: usize,
        accumulate: bool,
    ) {
        let mut config = TileConfig([0; 64]);
        config.0[0] = 1;
        for t in 0..8 {
            config.0[16 + 2 * t] = 64;
            config.0[48 + t] = 16;
        }
        let (kb_packed, kb, n) = (w.k / 32, k / 32, w.n);
        let b = w.data.as_slice().as_ptr();
        let (sa, sc) = (lda * 2, ldc * 4);
        unsafe {
            asm!("ldtilecfg [{}]", in(reg) config.0.as_ptr(), options(nostack, readonly));
            // Blocks of KC of the inner dimension: a 32-row block of a (32 × KC bf16, 30 KB)
            // stays in L1 while the weight panels (KC × 32) stream from L2.
            for k0 in (0..kb).step_by(KC_BLOCKS) {
                let k1 = (k0 + KC_BLOCKS).min(kb);
                let first = k0 == 0 && !accumulate;
                for i in (0..m).step_by(32) {
                    let a0 = a.add(i * lda);
                    let a1 = a0.add(16 * lda);
                    for j in (0..n).step_by(32) {
                        let b0 = b.add((j / 16) * kb_packed * 512);
                        let b1 = b.add((j / 16 + 1) * kb_packed * 512);
                        let c00 = c.add(i * ldc + j);
                        let (c01, c10, c11) = (c00.add(16), c00.add(16 * ldc), c00.add(16 * ldc + 16));
                        if first {
                            asm!(
                                "tilezero tmm0",
                                "tilezero tmm1",
                                "tilezero tmm2",
                                "tilezero tmm3",
                                options(nostack, nomem)
                            );
                        } else {
                            asm!(
                                "tileloadd tmm0, [{c00} + {sc}*1]",
                                "tileloadd tmm1, [{c01} + {sc}*1]",
                                "tileloadd tmm2, [{c10} + {sc}*1]",
                                "tileloadd tmm3, [{c11} + {sc}*1]",
                                c00 = in(reg) c00, c01 = in(reg) c01, c10 = in(reg) c10, c11 = in(reg) c11,
                                sc = in(reg) sc, options(nostack, readonly),
                            );
                        }
                        for kk in k0..k1 {
                            asm!(
                                "tileloadd tmm4, [{a0} + {sa}*1]",
                                "tileloadd tmm6, [{b0} + {sb}*1]",
                                "tdpbf16ps tmm0, tmm4, tmm6",
                                "tileloadd tmm7, [{b1} + {sb}*1]",
                                "tdpbf16ps tmm1, tmm4, tmm7",
                                "tileloadd tmm5, [{a1} + {sa}*1]",
                                "tdpbf16ps tmm2, tmm5, tmm6",
                                "tdpbf16ps tmm3, tmm5, tmm7",
                                a0 = in(reg) a0.add(kk * 32), a1 = in(reg) a1.add(kk * 32), sa = in(reg) sa,
                                b0 = in(reg) b0.add(kk * 512), b1 = in(reg) b1.add(kk * 512), sb = in(reg) 64usize,
                                options(nostack, readonly),
                            );
                        }
                        asm!(
                            "tilestored [{c00} + {sc}*1], tmm0",
                            "tilestored [{c01} + {sc}*1], tmm1",
                            "tilestored [{c10} + {sc}*1], tmm2",
                            "tilestored [{c11} + {sc}*1], tmm3",
                            c00 = in(reg) c00, c01 = in(reg) c01, c10 = in(reg) c10, c11 = in(reg) c11,
                            sc = in(reg) sc, options(nostack),
                        );
                    }
                }
            }
            asm!("tilerelease", options(nostack, nomem));
        }
    }

    /// 16 f32 → 16 bf16 (round to nearest even), masked store of the first `count`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    unsafe fn store_bf16(dst: *mut u16, v: __m512, mask: __mmask16) {
        let h: __m256i = unsafe { std::mem::transmute(_mm512_cvtneps_pbh(v)) };
        unsafe { _mm256_mask_storeu_epi16(dst as *mut i16, mask, h) };
    }

    fn mask(count: usize) -> __mmask16 {
        if count >= 16 { 0xFFFF } else { ((1u32 << count) - 1) as __mmask16 }
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub unsafe fn bias_relu_bf16(
        src: &[f32],
        src_stride: usize,
        bias: &[f32],
        dst: &mut [u16],
        dst_stride: usize,
        rows: usize,
    ) {
        let n = bias.len();
        let zero = _mm512_setzero_ps();
        for r in 0..rows {
            let (s, d) = (src[r * src_stride..].as_ptr(), dst[r * dst_stride..].as_mut_ptr());
            let mut i = 0;
            while i < n {
                let m = mask(n - i);
                unsafe {
                    let v = _mm512_maskz_loadu_ps(m, s.add(i));
                    let b = _mm512_maskz_loadu_ps(m, bias.as_ptr().add(i));
                    store_bf16(d.add(i), _mm512_max_ps(_mm512_add_ps(v, b), zero), m);
                }
                i += 16;
            }
        }
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub unsafe fn gather_bf16(table: &GatherTable, src: &[f32], scale: f32, dst: &mut [u16]) {
        let s = _mm512_set1_ps(scale);
        for r in 0..table.rows {
            let mut i = 0;
            while i < table.used {
                let m = mask(table.used - i);
                let at = r * table.row + i;
                unsafe {
                    let idx = _mm512_maskz_loadu_epi32(m, table.index.as_ptr().add(at));
                    let v = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), m, idx, src.as_ptr());
                    store_bf16(dst.as_mut_ptr().add(at), _mm512_mul_ps(v, s), m);
                }
                i += 16;
            }
        }
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub unsafe fn residual_relu_bf16(
        q: &[f32],
        bias: &[f32],
        h: &mut [f32],
        residual: bool,
        dst: &mut [u16],
        dst_stride: usize,
    ) {
        let n = bias.len();
        let zero = _mm512_setzero_ps();
        for r in 0..h.len() / n {
            let (qs, hs, d) = (q[r * n..].as_ptr(), h[r * n..].as_mut_ptr(), dst[r * dst_stride..].as_mut_ptr());
            let mut i = 0;
            while i < n {
                let m = mask(n - i);
                unsafe {
                    let mut v = _mm512_add_ps(
                        _mm512_maskz_loadu_ps(m, qs.add(i)),
                        _mm512_maskz_loadu_ps(m, bias.as_ptr().add(i)),
                    );
                    if residual {
                        v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(m, hs.add(i)));
                    }
                    let v = _mm512_max_ps(v, zero);
                    _mm512_mask_storeu_ps(hs.add(i), m, v);
                    store_bf16(d.add(i), v, m);
                }
                i += 16;
            }
        }
    }
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
mod imp {
    use super::{GatherTable, PackedBf16};

    pub fn detect() -> bool {
        false
    }

    #[allow(clippy::too_many_arguments)]
    pub unsafe fn matmul(_: usize, _: usize, _: *const u16, _: usize, _: &PackedBf16, _: *mut f32, _: usize, _: bool) {
        unreachable!("AMX is never available here")
    }

    pub unsafe fn bias_relu_bf16(_: &[f32], _: usize, _: &[f32], _: &mut [u16], _: usize, _: usize) {
        unreachable!("AMX is never available here")
    }

    pub unsafe fn residual_relu_bf16(_: &[f32], _: &[f32], _: &mut [f32], _: bool, _: &mut [u16], _: usize) {
        unreachable!("AMX is never available here")
    }

    pub unsafe fn gather_bf16(_: &GatherTable, _: &[f32], _: f32, _: &mut [u16]) {
        unreachable!("AMX is never available here")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;

    #[test]
    fn bf16_rounding_is_to_nearest_even() {
        assert_eq!(to_bf16(1.0), 0x3F80);
        assert_eq!(from_bf16(to_bf16(1.0 + 1.0 / 256.0)), 1.0); // halfway: to even
        assert_eq!(from_bf16(to_bf16(1.0 + 3.0 / 256.0)), 1.0 + 4.0 / 256.0);
        assert_eq!(from_bf16(to_bf16(-2.5)), -2.5);
    }

    /// The AMX product equals the f64 product of the bf16-rounded operands to f32 rounding, with
    /// and without accumulation, on a prefix of the packed rows and with padded strides.
    #[test]
    fn amx_product_matches_the_rounded_operands() {
        if !available() {
            eprintln!("skipped: no AMX-BF16 here");
            return;
        }
        let mut rng = Pcg32::new(21, 0);
        let (m, k, n, k_packed, lda, ldc) = (64, 96, 60, 128, 128, 80);
        let weight: Vec<f32> = (0..k_packed * n).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        let mut w = PackedBf16::zeros(k_packed, n);
        w.set(0, &weight, k_packed, n);
        assert_eq!((w.k(), w.n()), (128, 64));
        let mut a = Aligned::<u16>::zeros(m * lda);
        for v in a.as_mut_slice() {
            *v = to_bf16(rng.range(-1.0, 1.0) as f32);
        }
        let mut c = Aligned::<f32>::zeros(m * ldc);
        c.as_mut_slice().fill(0.5);
        matmul_bf16(m, k, a.as_slice(), lda, &w, c.as_mut_slice(), ldc, true);
        for i in 0..m {
            for j in 0..64 {
                let mut want = 0.5f64;
                if j < n {
                    for kk in 0..k {
                        want += from_bf16(a.as_slice()[i * lda + kk]) as f64
                            * from_bf16(to_bf16(weight[kk * n + j])) as f64;
                    }
                }
                let got = c.as_slice()[i * ldc + j] as f64;
                assert!((got - want).abs() <= 1e-5 * (1.0 + want.abs()), "c[{i},{j}] = {got} vs {want}");
            }
        }
        matmul_bf16(m, 32, a.as_slice(), lda, &w, c.as_mut_slice(), ldc, false);
        let want: f64 =
            (0..32).map(|kk| from_bf16(a.as_slice()[kk]) as f64 * from_bf16(to_bf16(weight[kk * n])) as f64).sum();
        assert!((c.as_slice()[0] as f64 - want).abs() <= 1e-5 * (1.0 + want.abs()));
    }

    #[test]
    fn gather_scales_and_leaves_the_padding() {
        if !available() {
            eprintln!("skipped: no AVX512-BF16/AMX here");
            return;
        }
        let src: Vec<f32> = (0..100).map(|i| i as f32 * 0.5 + 0.25).collect();
        let index: Vec<Vec<usize>> = (0..3).map(|r| (0..20).map(|i| (i * 7 + r * 13) % 100).collect()).collect();
        let table = GatherTable::new(&index, 24, 100);
        let mut dst = vec![0xABCDu16; table.output_len()];
        gather_bf16(&table, &src, 2.0, &mut dst);
        for r in 0..3 {
            for i in 0..24 {
                let want = if i < 20 { to_bf16(src[index[r][i]] * 2.0) } else { 0xABCD };
                assert_eq!(dst[r * 24 + i], want, "[{r},{i}]");
            }
        }
    }

    #[test]
    fn conversions_apply_bias_relu_and_the_residual() {
        if !available() {
            eprintln!("skipped: no AVX512-BF16/AMX here");
            return;
        }
        let bias: Vec<f32> = (0..20).map(|i| i as f32 * 0.25 - 2.0).collect();
        let src: Vec<f32> = (0..3 * 24).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
        let mut dst = vec![0xFFFFu16; 3 * 32];
        bias_relu_bf16(&src, 24, &bias, &mut dst, 32, 3);
        for r in 0..3 {
            for i in 0..32 {
                let got = dst[r * 32 + i];
                if i < 20 {
                    assert_eq!(got, to_bf16((src[r * 24 + i] + bias[i]).max(0.0)), "[{r},{i}]");
                } else {
                    assert_eq!(got, 0xFFFF, "beyond the row: untouched");
                }
            }
        }
        let q: Vec<f32> = (0..40).map(|i| (i as f32 * 0.11).cos()).collect();
        let h0: Vec<f32> = (0..40).map(|i| (i as f32 * 0.23).sin()).collect();
        let mut h = h0.clone();
        let mut d = vec![0u16; 2 * 24];
        residual_relu_bf16(&q, &bias, &mut h, true, &mut d, 24);
        for r in 0..2 {
            for i in 0..20 {
                let want = (q[r * 20 + i] + bias[i] + h0[r * 20 + i]).max(0.0);
                assert_eq!(h[r * 20 + i], want);
                assert_eq!(d[r * 24 + i], to_bf16(want));
            }
        }
    }
}
