//! Optics of one event: Fresnel at a smooth dielectric face, refraction, Henyey–Greenstein.

use crate::rng::Pcg32;

/// Unpolarised Fresnel reflectance for light meeting the boundary at `cos_i` (> 0) from a medium
/// of index `n_i` into one of `n_t`. Returns (F, cos_t); total internal reflection gives (1, 0).
#[inline]
pub fn fresnel(cos_i: f64, n_i: f64, n_t: f64) -> (f64, f64) {
    if n_i == n_t {
        return (0.0, cos_i);
    }
    let eta = n_i / n_t;
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i).max(0.0);
    if sin2_t >= 1.0 {
        return (1.0, 0.0);
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    (0.5 * (rs * rs + rp * rp), cos_t)
}

/// The cosine-weighted hemispherical average of the Fresnel reflectance for light arriving from
/// air (index 1) at a medium of index `n`: F_d,ext = ∫₀¹ F(μ) 2μ dμ (0.09178 for n = 1.5).
/// Composite Simpson's rule on 20 000 intervals; F is smooth for external incidence.
pub fn diffuse_fresnel_external(n: f64) -> f64 {
    let intervals = 20_000;
    let h = 1.0 / intervals as f64;
    let f = |mu: f64| fresnel(mu, 1.0, n).0 * 2.0 * mu;
    let mut sum = f(0.0) + f(1.0);
    for i in 1..intervals {
        sum += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * h / 3.0
}

/// Cosine of the Henyey–Greenstein scattering angle for anisotropy `g` and a uniform `xi`
/// (positive g scatters forward).
#[inline]
pub fn sample_hg_cos(g: f64, xi: f64) -> f64 {
    if g.abs() < 1e-3 {
        return 1.0 - 2.0 * xi;
    }
    let s = (1.0 - g * g) / (1.0 - g + 2.0 * g * xi);
    ((1.0 + g * g - s * s) / (2.0 * g)).clamp(-1.0, 1.0)
}

/// (cos φ, sin φ) of a uniformly distributed azimuth, without trigonometry: a point (u, v)
/// uniform in the unit disc has a uniform angle ψ, and ((u² − v²), 2uv)/(u² + v²) = (cos 2ψ, sin 2ψ).
/// Exact (rejection, π/4 acceptance) and several times cheaper than `sin_cos`.
#[inline]
pub fn sample_azimuth(rng: &mut Pcg32) -> (f64, f64) {
    loop {
        let u = 2.0 * rng.uniform() - 1.0;
        let v = 2.0 * rng.uniform() - 1.0;
        let s = u * u + v * v;
        if s > 1e-12 && s <= 1.0 {
            return ((u * u - v * v) / s, 2.0 * u * v / s);
        }
    }
}

/// The direction `d` refracted through a face normal to `axis`: the tangential components scale by
/// η = n_i/n_t and the normal one becomes `cos_t` (from [`fresnel`]) with the sign of
/// `normal_sign`, then the result is renormalised against rounding.
pub fn refract_at_axis_face(mut d: [f64; 3], axis: usize, eta: f64, cos_t: f64, normal_sign: f64) -> [f64; 3] {
    for (a, v) in d.iter_mut().enumerate() {
        if a != axis {
            *v *= eta;
        }
    }
    d[axis] = cos_t.copysign(normal_sign);
    let norm = d.iter().map(|c| c * c).sum::<f64>().sqrt();
    d.map(|c| c / norm)
}

/// A direction at angle acos(`cos_theta`) from unit `axis`, at the azimuth whose cosine and sine
/// are `cos_phi`, `sin_phi` (orthonormal basis of Duff et al. 2017, branch-free).
#[inline]
pub fn rotate_about(axis: [f64; 3], cos_theta: f64, (cos_phi, sin_phi): (f64, f64)) -> [f64; 3] {
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    let [nz, ny, nx] = axis;
    // Basis (t, b, n) built around n = (x, y, z) = (nx, ny, nz).
    let sign = 1.0f64.copysign(nz);
    let a = -1.0 / (sign + nz);
    let b = nx * ny * a;
    let t = [1.0 + sign * nx * nx * a, sign * b, -sign * nx]; // (x, y, z)
    let bb = [b, sign + ny * ny * a, -ny]; // (x, y, z)
    let (u, v, w) = (sin_theta * cos_phi, sin_theta * sin_phi, cos_theta);
    let x = u * t[0] + v * bb[0] + w * nx;
    let y = u * t[1] + v * bb[1] + w * ny;
    let z = u * t[2] + v * bb[2] + w * nz;
    // The basis is orthonormal, so a unit axis gives a unit result; no renormalisation needed.
    [z, y, x]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresnel_at_normal_incidence_and_tir() {
        let (f, c) = fresnel(1.0, 1.0, 1.5);
        assert!((f - 0.04).abs() < 1e-12 && (c - 1.0).abs() < 1e-12);
        // Inside n = 1.5 the critical angle is asin(1/1.5) = 41.8°.
        assert_eq!(fresnel(0.5f64.sqrt(), 1.5, 1.0).0, 1.0);
        assert!(fresnel(0.9, 1.5, 1.0).0 < 0.1);
    }

    #[test]
    fn diffuse_fresnel_of_acrylic() {
        // docs/pipeline.md §8.1: F_d,ext(1.5) = 0.09178.
        assert!((diffuse_fresnel_external(1.5) - 0.09178).abs() < 5e-5, "{}", diffuse_fresnel_external(1.5));
    }

    #[test]
    fn hg_mean_cosine_is_g() {
        let n = 200_000;
        let mean: f64 = (0..n).map(|i| sample_hg_cos(0.4, (i as f64 + 0.5) / n as f64)).sum::<f64>() / n as f64;
        assert!((mean - 0.4).abs() < 1e-4, "{mean}");
    }

    #[test]
    fn azimuths_are_uniform_unit_vectors() {
        let mut rng = Pcg32::new(3, 4);
        let n = 100_000;
        let mut bins = [0usize; 8];
        for _ in 0..n {
            let (c, s) = sample_azimuth(&mut rng);
            assert!((c * c + s * s - 1.0).abs() < 1e-12);
            let phi = s.atan2(c).rem_euclid(std::f64::consts::TAU);
            bins[(phi / std::f64::consts::TAU * 8.0) as usize % 8] += 1;
        }
        // Each octant holds 1/8 of the samples within 5 standard deviations.
        let expected = n as f64 / 8.0;
        for b in bins {
            assert!((b as f64 - expected).abs() < 5.0 * (expected * 7.0 / 8.0).sqrt(), "{bins:?}");
        }
    }

    #[test]
    fn rotation_keeps_the_angle() {
        for axis in [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.6, 0.0, 0.8], [-0.48, 0.6, 0.64]] {
            for (c, xi) in [(0.3, 0.1), (-0.9, 0.7), (1.0, 0.5)] {
                let (sin_phi, cos_phi) = (std::f64::consts::TAU * xi).sin_cos();
                let d = rotate_about(axis, c, (cos_phi, sin_phi));
                let dot: f64 = d.iter().zip(&axis).map(|(a, b)| a * b).sum();
                let len: f64 = d.iter().map(|a| a * a).sum();
                assert!((dot - c).abs() < 1e-12 && (len - 1.0).abs() < 1e-12, "{axis:?} {c} {xi}: {dot}");
            }
        }
    }
}
