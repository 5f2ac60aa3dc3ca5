//! Colour science for the metrics and the pictures: the sRGB transfer, linear sRGB → CIE XYZ (D65)
//! → CIELAB, and the CIEDE2000 colour difference (Sharma, Wu & Dalal 2005).
//!
//! ΔE is computed from *linear* RGB. The reference implementation passed linear values to
//! skimage's `rgb2lab`, which expects sRGB-encoded input and linearises a second time; here the
//! only transfer applied is the one that belongs to the data.

use std::sync::LazyLock;

/// The standard sRGB encoding (IEC 61966-2-1) of a linear value, clamped to [0, 1] first.
pub fn linear_to_srgb(linear: f64) -> f64 {
    let c = linear.clamp(0.0, 1.0);
    if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 }
}

/// The inverse: an sRGB-encoded value in [0, 1] to linear.
pub fn srgb_to_linear(encoded: f64) -> f64 {
    if encoded <= 0.040_45 { encoded / 12.92 } else { ((encoded + 0.055) / 1.055).powf(2.4) }
}

/// Linear value → 8-bit sRGB code, rounded to nearest.
pub fn linear_to_srgb8(linear: f64) -> u8 {
    (linear_to_srgb(linear) * 255.0).round() as u8
}

/// The D65 white (CIE 1931 2°) in XYZ with Y = 1, as skimage and Lindbloom use it.
pub const D65_WHITE: [f64; 3] = [0.95047, 1.0, 1.08883];

/// Linear sRGB → XYZ, derived from the sRGB primaries and [`D65_WHITE`] rather than taken as a
/// rounded published matrix, so that RGB (1, 1, 1) maps onto the white exactly and white comes
/// out as L* = 100, a* = b* = 0 (Lindbloom's matrix to all its 7 decimals).
static RGB_TO_XYZ: LazyLock<[[f64; 3]; 3]> = LazyLock::new(|| {
    let primaries = [(0.64, 0.33), (0.30, 0.60), (0.15, 0.06)];
    let xyz = |(x, y): (f64, f64)| [x / y, 1.0, (1.0 - x - y) / y];
    let p: [[f64; 3]; 3] = primaries.map(xyz);
    // Columns are the primaries' XYZ scaled by S so that their sum is the white point: P·S = W.
    let m = [[p[0][0], p[1][0], p[2][0]], [p[0][1], p[1][1], p[2][1]], [p[0][2], p[1][2], p[2][2]]];
    let s = solve3(m, D65_WHITE);
    std::array::from_fn(|r| std::array::from_fn(|c| m[r][c] * s[c]))
});

/// Cramer's rule for the 3 × 3 system m·x = b.
fn solve3(m: [[f64; 3]; 3], b: [f64; 3]) -> [f64; 3] {
    let det = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    std::array::from_fn(|c| {
        let mut mc = m;
        for r in 0..3 {
            mc[r][c] = b[r];
        }
        det(mc) / d
    })
}

pub fn linear_rgb_to_xyz(rgb: [f64; 3]) -> [f64; 3] {
    let m = &*RGB_TO_XYZ;
    std::array::from_fn(|r| m[r][0] * rgb[0] + m[r][1] * rgb[1] + m[r][2] * rgb[2])
}

/// CIELAB's δ = 6/29: below δ³ its cube root becomes a line.
const LAB_DELTA: f64 = 6.0 / 29.0;

/// CIELAB's f(t) and its derivative.
fn lab_f(t: f64) -> (f64, f64) {
    if t > LAB_DELTA.powi(3) {
        let r = t.cbrt();
        (r, 1.0 / (3.0 * r * r))
    } else {
        let slope = 1.0 / (3.0 * LAB_DELTA * LAB_DELTA);
        (t * slope + 4.0 / 29.0, slope)
    }
}

/// CIE XYZ → CIELAB relative to `white`.
pub fn xyz_to_lab(xyz: [f64; 3], white: [f64; 3]) -> [f64; 3] {
    let [fx, fy, fz] = std::array::from_fn(|i| lab_f(xyz[i] / white[i]).0);
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// Linear sRGB → CIELAB (D65) as [`linear_rgb_to_lab`], with its Jacobian `j[lab][rgb]` =
/// ∂Lab/∂rgb, for losses measured in CIELAB.
pub fn linear_rgb_to_lab_jacobian(rgb: [f64; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let m = &*RGB_TO_XYZ;
    let xyz = linear_rgb_to_xyz(rgb);
    let f: [(f64, f64); 3] = std::array::from_fn(|i| lab_f(xyz[i] / D65_WHITE[i]));
    let lab = [116.0 * f[1].0 - 16.0, 500.0 * (f[0].0 - f[1].0), 200.0 * (f[1].0 - f[2].0)];
    // ∂f_i/∂rgb_c = f'(X_i/W_i) · M[i][c] / W_i.
    let df: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|c| f[i].1 * m[i][c] / D65_WHITE[i]));
    let j = [
        df[1].map(|d| 116.0 * d),
        std::array::from_fn(|c| 500.0 * (df[0][c] - df[1][c])),
        std::array::from_fn(|c| 200.0 * (df[1][c] - df[2][c])),
    ];
    (lab, j)
}

/// Linear sRGB → CIELAB (D65). Values outside [0, 1] are converted as they are, not clamped:
/// an over-bright prediction is a colour error, not a clipping artefact.
pub fn linear_rgb_to_lab(rgb: [f64; 3]) -> [f64; 3] {
    xyz_to_lab(linear_rgb_to_xyz(rgb), D65_WHITE)
}

/// CIEDE2000 ΔE between two CIELAB colours, with k_L = k_C = k_H = 1 (Sharma et al. 2005,
/// Eqs. 1–22, including their conventions for zero chroma and the hue-mean wrap).
pub fn delta_e2000(lab1: [f64; 3], lab2: [f64; 3]) -> f64 {
    use std::f64::consts::PI;
    let [l1, a1, b1] = lab1;
    let [l2, a2, b2] = lab2;
    let c_mean = ((a1 * a1 + b1 * b1).sqrt() + (a2 * a2 + b2 * b2).sqrt()) / 2.0;
    let c7 = c_mean.powi(7);
    let g = 0.5 * (1.0 - (c7 / (c7 + 25f64.powi(7))).sqrt());
    let (a1p, a2p) = ((1.0 + g) * a1, (1.0 + g) * a2);
    let (c1p, c2p) = ((a1p * a1p + b1 * b1).sqrt(), (a2p * a2p + b2 * b2).sqrt());
    let hue = |b: f64, a: f64| {
        if a == 0.0 && b == 0.0 { 0.0 } else { b.atan2(a).rem_euclid(2.0 * PI) }
    };
    let (h1p, h2p) = (hue(b1, a1p), hue(b2, a2p));

    let dl = l2 - l1;
    let dc = c2p - c1p;
    let dh = if c1p * c2p == 0.0 {
        0.0
    } else {
        let d = h2p - h1p;
        if d > PI {
            d - 2.0 * PI
        } else if d < -PI {
            d + 2.0 * PI
        } else {
            d
        }
    };
    let dh_big = 2.0 * (c1p * c2p).sqrt() * (dh / 2.0).sin();

    let l_mean = (l1 + l2) / 2.0;
    let cp_mean = (c1p + c2p) / 2.0;
    let hp_mean = if c1p * c2p == 0.0 {
        h1p + h2p
    } else if (h1p - h2p).abs() <= PI {
        (h1p + h2p) / 2.0
    } else if h1p + h2p < 2.0 * PI {
        (h1p + h2p + 2.0 * PI) / 2.0
    } else {
        (h1p + h2p - 2.0 * PI) / 2.0
    };
    let deg = PI / 180.0;
    let t = 1.0 - 0.17 * (hp_mean - 30.0 * deg).cos()
        + 0.24 * (2.0 * hp_mean).cos()
        + 0.32 * (3.0 * hp_mean + 6.0 * deg).cos()
        - 0.20 * (4.0 * hp_mean - 63.0 * deg).cos();
    let d_theta = 30.0 * deg * (-((hp_mean / deg - 275.0) / 25.0).powi(2)).exp();
    let cp7 = cp_mean.powi(7);
    let r_c = 2.0 * (cp7 / (cp7 + 25f64.powi(7))).sqrt();
    let l50 = (l_mean - 50.0).powi(2);
    let s_l = 1.0 + 0.015 * l50 / (20.0 + l50).sqrt();
    let s_c = 1.0 + 0.045 * cp_mean;
    let s_h = 1.0 + 0.015 * cp_mean * t;
    let r_t = -(2.0 * d_theta).sin() * r_c;
    let (tl, tc, th) = (dl / s_l, dc / s_c, dh_big / s_h);
    (tl * tl + tc * tc + th * th + r_t * tc * th).sqrt()
}

/// ΔE2000 between two linear sRGB colours.
pub fn delta_e2000_linear_rgb(rgb1: [f64; 3], rgb2: [f64; 3]) -> f64 {
    delta_e2000(linear_rgb_to_lab(rgb1), linear_rgb_to_lab(rgb2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_transfer_round_trips_and_clamps() {
        for i in 0..=255 {
            let s = i as f64 / 255.0;
            assert!((linear_to_srgb(srgb_to_linear(s)) - s).abs() < 1e-12);
        }
        assert_eq!(linear_to_srgb(-0.5), 0.0);
        assert!((linear_to_srgb(7.0) - 1.0).abs() < 1e-15);
        assert_eq!(linear_to_srgb8(0.5), 188);
    }

    #[test]
    fn lab_jacobian_matches_finite_differences() {
        // Both branches of f: bright colours and one channel near black (X/W below δ³).
        for rgb in [[0.5, 0.2, 0.7], [0.9, 0.85, 0.8], [0.002, 0.001, 0.3], [0.04, 0.6, 0.0005]] {
            let (lab, j) = linear_rgb_to_lab_jacobian(rgb);
            assert_eq!(lab, linear_rgb_to_lab(rgb));
            for c in 0..3 {
                let h = 1e-7;
                let (mut plus, mut minus) = (rgb, rgb);
                plus[c] += h;
                minus[c] -= h;
                let (lp, lm) = (linear_rgb_to_lab(plus), linear_rgb_to_lab(minus));
                for l in 0..3 {
                    let numeric = (lp[l] - lm[l]) / (2.0 * h);
                    assert!(
                        (j[l][c] - numeric).abs() <= 1e-5 * numeric.abs().max(1.0),
                        "{rgb:?} ∂{l}/∂{c}: {} vs {numeric}",
                        j[l][c]
                    );
                }
            }
        }
    }

    #[test]
    fn matrix_matches_the_published_srgb_matrix() {
        // Lindbloom's matrix, derived the same way and rounded to 7 decimals.
        let want =
            [[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750], [0.0193339, 0.1191920, 0.9503041]];
        let m = &*RGB_TO_XYZ;
        for r in 0..3 {
            for c in 0..3 {
                assert!((m[r][c] - want[r][c]).abs() < 5e-7, "{r},{c}: {}", m[r][c]);
            }
        }
    }
}
