//! blur-pyramid: golden files, brute-force checks, the 512³ precision case, scipy on the
//! generated volumes, and bad input.

mod common;

use common::*;
use printvol::filters::box_sum::LabelBoxSums;
use printvol::filters::pyramid::{LEVELS, gaussian_sd};
use printvol::filters::separable::gaussian_kernel;
use printvol::io::npy::{read_array, write_array};
use printvol::materials::{AIR, Materials};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use std::path::Path;

const EXE: &str = env!("CARGO_BIN_EXE_blur-pyramid");

/// A small volume with all five materials, air and an air border, the same every time.
fn small_volume() -> Volume {
    let shape = [9, 8, 10];
    let mut labels = vec![AIR; 9 * 8 * 10];
    for z in 1..8 {
        for y in 1..7 {
            for x in 1..9 {
                labels[(z * 8 + y) * 10 + x] = ((x * 3 + y * 5 + z * 7) % 6) as u8;
            }
        }
    }
    Volume::new(shape, labels, PRINTER_VOXEL_MM_XYZ)
}

/// (σs, σa) per voxel of one channel, f64.
fn coefficient_fields(volume: &Volume, channel: usize) -> [Vec<f64>; 2] {
    let m = Materials::thesis_table();
    let table = m.coefficient_table(channel);
    [
        volume.labels.iter().map(|&l| table[l as usize].0).collect(),
        volume.labels.iter().map(|&l| table[l as usize].1).collect(),
    ]
}

/// Gaussian level by direct summation with clamped indices, one axis after the other (plain loops,
/// no matrices), then the border reset.
fn brute_gauss(volume: &Volume, field: &[f64], sd: f64) -> Vec<f64> {
    let shape = volume.shape;
    let k = gaussian_kernel(sd, 4.0).unwrap();
    let r = (k.len() / 2) as i64;
    let strides = [shape[1] * shape[2], shape[2], 1];
    let mut current = field.to_vec();
    for axis in 0..3 {
        let n = shape[axis] as i64;
        let mut next = vec![0.0; current.len()];
        for (i, out) in next.iter_mut().enumerate() {
            let pos = (i / strides[axis]) as i64 % n;
            let line_start = i - pos as usize * strides[axis];
            *out = k
                .iter()
                .enumerate()
                .map(|(j, w)| w * current[line_start + (pos + j as i64 - r).clamp(0, n - 1) as usize * strides[axis]])
                .sum();
        }
        current = next;
    }
    let [nz, ny, nx] = shape;
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                if z == 0 || y == 0 || x == 0 || z == nz - 1 || y == ny - 1 || x == nx - 1 {
                    current[(z * ny + y) * nx + x] = 0.0;
                }
            }
        }
    }
    current
}

/// Box level by direct summation over the k³ box, zero outside, divided by k³.
fn brute_box(volume: &Volume, field: &[f64], k: usize) -> Vec<f64> {
    let [nz, ny, nx] = volume.shape;
    let h = (k / 2) as i64;
    let mut out = vec![0.0; field.len()];
    for z in 0..nz as i64 {
        for y in 0..ny as i64 {
            for x in 0..nx as i64 {
                let mut sum = 0.0;
                for zz in (z - h).max(0)..(z - h + k as i64).min(nz as i64) {
                    for yy in (y - h).max(0)..(y - h + k as i64).min(ny as i64) {
                        for xx in (x - h).max(0)..(x - h + k as i64).min(nx as i64) {
                            sum += field[((zz * ny as i64 + yy) * nx as i64 + xx) as usize];
                        }
                    }
                }
                out[((z * ny as i64 + y) * nx as i64 + x) as usize] = sum / (k * k * k) as f64;
            }
        }
    }
    out
}

fn run_pyramid(volume_path: &Path, kernel: &str, out: &Path) -> Vec<f32> {
    run_ok(
        EXE,
        &["--volume", volume_path.to_str().unwrap(), "--kernel", kernel, "--quiet", "-o", out.to_str().unwrap()],
    );
    let array = read_array::<f32>(out).unwrap();
    let v = small_volume();
    assert_eq!(array.shape, vec![3, LEVELS, v.shape[0], v.shape[1], v.shape[2], 2]);
    array.data
}

/// Golden pyramids of the small volume, confirmed against brute force (tolerance 1e-5 relative to
/// the level's maximum) and compared with the checked-in files (1e-6 absolute + 1e-6 relative).
#[test]
fn golden_pyramids_match_brute_force() {
    let dir = tempfile::tempdir().unwrap();
    let volume = small_volume();
    let volume_path = dir.path().join("small.npy");
    volume.save(&volume_path, None).unwrap();
    let n = volume.len();
    for kernel in ["gauss", "box"] {
        let got = run_pyramid(&volume_path, kernel, &dir.path().join(format!("{kernel}.npy")));
        for channel in 0..3 {
            let fields = coefficient_fields(&volume, channel);
            for level in 0..LEVELS {
                for (coefficient, field) in fields.iter().enumerate() {
                    let want = match kernel {
                        "gauss" => brute_gauss(&volume, field, gaussian_sd(level)),
                        _ => brute_box(&volume, field, 1 << level),
                    };
                    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-30);
                    let base = (channel * LEVELS + level) * n * 2;
                    for i in 0..n {
                        let g = got[base + 2 * i + coefficient] as f64;
                        assert!(
                            (g - want[i]).abs() <= 1e-5 * scale,
                            "{kernel} channel {channel} level {level} coefficient {coefficient} voxel {i}: {g} vs {}",
                            want[i]
                        );
                    }
                }
            }
        }
        let golden = golden_dir("pyramid").join(format!("small-{kernel}.npy"));
        if update_golden() {
            std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
            write_array(&golden, &[3, LEVELS, 9, 8, 10, 2], &got).unwrap();
        }
        let expected = read_array::<f32>(&golden).expect("golden file missing: run `make update-golden`");
        assert_close(&format!("{kernel} golden"), &got, &expected.data, 1e-6, 1e-6);
    }
}

/// The hard case of a kernel far wider than the volume: a volume filled with one material stays
/// exactly that material at every Gaussian level (nearest-edge weights sum to 1), except the reset border.
#[test]
fn wide_kernels_keep_a_uniform_volume_uniform() {
    let dir = tempfile::tempdir().unwrap();
    let volume = Volume::filled([5, 59, 7], printvol::materials::WHITE, PRINTER_VOXEL_MM_XYZ);
    let path = dir.path().join("white.npy");
    volume.save(&path, None).unwrap();
    let out = dir.path().join("p.npy");
    run_ok(EXE, &["--volume", path.to_str().unwrap(), "--quiet", "-o", out.to_str().unwrap()]);
    let p = read_array::<f32>(&out).unwrap().data;
    let (s, _) = Materials::thesis_table().coefficients(printvol::materials::WHITE, 2);
    let n = volume.len();
    for level in 0..LEVELS {
        let base = (2 * LEVELS + level) * n * 2;
        let centre = volume.index(2, 29, 3);
        let g = p[base + 2 * centre] as f64;
        assert!((g - s).abs() <= 1e-6 * s, "level {level}: {g} vs {s}");
        assert_eq!(p[base + 2 * volume.index(0, 29, 3)], 0.0, "border voxel not reset at level {level}");
    }
}

/// A float32 summed-area table over a 512³ volume loses the small boxes far from the origin;
/// exact integer label counts do not. Both are compared with brute-force sums.
#[test]
fn label_counts_are_exact_on_512_cubed_where_float32_fails() {
    let n = 512usize;
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let labels: Vec<u8> = (0..n * n * n)
        .map(|_| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            if (state >> 33).is_multiple_of(3) { printvol::materials::WHITE } else { AIR }
        })
        .collect();
    let volume = Volume::new([n, n, n], labels, [1.0; 3]);
    let sums = LabelBoxSums::new(&volume, &[printvol::materials::WHITE]).unwrap();
    let brute = |lo: [usize; 3], k: usize| -> u64 {
        let mut c = 0u64;
        for z in lo[0]..lo[0] + k {
            for y in lo[1]..lo[1] + k {
                let row = (z * n + y) * n;
                c += volume.labels[row + lo[2]..row + lo[2] + k]
                    .iter()
                    .filter(|&&l| l == printvol::materials::WHITE)
                    .count() as u64;
            }
        }
        c
    };
    // A float32 SAT of σs (white, blue channel: 23.98 mm⁻¹), as a naive implementation builds it,
    // evaluated at boxes near the far corner where the prefix sums are largest.
    let sigma = 23.98f32;
    let table = float32_sat(&volume, sigma);
    let mut worst_f32 = 0.0f64;
    for (i, &k) in [2usize, 4, 16, 64, 256].iter().enumerate() {
        let lo = [n - k - i, n - k - 3 * i, n - k - 7 * i];
        let hi = [lo[0] + k, lo[1] + k, lo[2] + k];
        let exact = brute(lo, k);
        let ours =
            sums.count(0, [lo[0] as i64, lo[1] as i64, lo[2] as i64], [hi[0] as i64, hi[1] as i64, hi[2] as i64]);
        assert_eq!(ours as u64, exact, "box of {k}³ at {lo:?}");
        let f32_sum = float32_sat_box(&table, volume.shape, lo, hi);
        let truth = exact as f64 * sigma as f64;
        worst_f32 = worst_f32.max((f32_sum - truth).abs() / truth);
    }
    eprintln!("float32 SAT worst relative error on 512³: {worst_f32:.3e}; integer counts: exact");
    assert!(worst_f32 > 1e-3, "a float32 SAT was expected to lose precision here (got {worst_f32:e})");
}

/// A float32 summed-area table of `sigma`·indicator, built the naive way (prefix sums along x,
/// then y, then z, in float32), of shape (n+1)³ with an empty first prefix per axis.
fn float32_sat(volume: &Volume, sigma: f32) -> Vec<f32> {
    let [nz, ny, nx] = volume.shape;
    let (sy, sz) = (nx + 1, (ny + 1) * (nx + 1));
    let mut t = vec![0.0f32; (nz + 1) * sz];
    for z in 0..nz {
        for y in 0..ny {
            let row = (z * ny + y) * nx;
            for x in 0..nx {
                let v = if volume.labels[row + x] == printvol::materials::WHITE { sigma } else { 0.0 };
                t[(z + 1) * sz + (y + 1) * sy + x + 1] = t[(z + 1) * sz + (y + 1) * sy + x] + v;
            }
        }
    }
    for z in 1..=nz {
        for y in 1..=ny {
            for x in 1..=nx {
                t[z * sz + y * sy + x] += t[z * sz + (y - 1) * sy + x];
            }
        }
    }
    for z in 1..=nz {
        for i in 0..sz {
            t[z * sz + i] += t[(z - 1) * sz + i];
        }
    }
    t
}

/// Box sum from the float32 table, evaluated in float32 as such an implementation would.
fn float32_sat_box(t: &[f32], shape: [usize; 3], lo: [usize; 3], hi: [usize; 3]) -> f64 {
    let (sy, sz) = (shape[2] + 1, (shape[1] + 1) * (shape[2] + 1));
    let at = |z: usize, y: usize, x: usize| t[z * sz + y * sy + x];
    let ([z0, y0, x0], [z1, y1, x1]) = (lo, hi);
    (at(z1, y1, x1) - at(z0, y1, x1) - at(z1, y0, x1) - at(z1, y1, x0)
        + at(z0, y0, x1)
        + at(z0, y1, x0)
        + at(z1, y0, x0)
        - at(z0, y0, x0)) as f64
}

/// The acceptance check of the issue: on every generated volume, both kernels agree with
/// scipy.ndimage (gaussian_filter mode='nearest', uniform_filter mode='constant') to ≤ 1e-5 relative
/// to each level's maximum (tests/python/check_pyramid.py). Needs PRINTVOL_PYTHON (numpy, scipy);
/// in CI its absence is a failure.
#[test]
fn scipy_agrees_on_the_generated_volumes() {
    let Some(python) = std::env::var_os("PRINTVOL_PYTHON") else {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "PRINTVOL_PYTHON must be set in CI");
        eprintln!("skipped: PRINTVOL_PYTHON not set");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    run_ok(env!("CARGO_BIN_EXE_make-volumes"), &["--out-dir", d, "--quiet"]);
    let script = repo_root().join("tests/python/check_pyramid.py");
    let materials = repo_root().join("data/materials/thesis-table-3.1.json");
    for volume in ["edge", "checker", "stripes", "colorchecker", "sphere5mm9"] {
        for kernel in ["gauss", "box"] {
            let input = dir.path().join(format!("{volume}.npy"));
            let output = dir.path().join(format!("{volume}-{kernel}.npy"));
            run_ok(
                EXE,
                &["--volume", input.to_str().unwrap(), "--kernel", kernel, "--quiet", "-o", output.to_str().unwrap()],
            );
            let check = std::process::Command::new(&python)
                .arg(&script)
                .args(["--volume", input.to_str().unwrap(), "--pyramid", output.to_str().unwrap(), "--kernel", kernel])
                .args(["--materials", materials.to_str().unwrap()])
                .output()
                .expect("cannot run python");
            let report = String::from_utf8_lossy(&check.stdout);
            eprintln!("{}", report.trim());
            assert!(check.status.success(), "{volume} {kernel}: {report}{}", String::from_utf8_lossy(&check.stderr));
            std::fs::remove_file(&output).unwrap();
        }
    }
}

#[test]
fn bad_input_fails_cleanly_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.npy");
    let o = out.to_str().unwrap();
    let missing = dir.path().join("missing.npy");
    assert_fails_cleanly(EXE, &["--volume", missing.to_str().unwrap(), "-o", o], "missing.npy", Some(&out));

    let float_volume = dir.path().join("floats.npy");
    write_array(&float_volume, &[2, 2, 2], &[0.0f32; 8]).unwrap();
    assert_fails_cleanly(EXE, &["--volume", float_volume.to_str().unwrap(), "-o", o], "wrong dtype", Some(&out));

    let mut bad_labels = small_volume();
    bad_labels.labels[100] = 9;
    let bad = dir.path().join("bad-labels.npy");
    bad_labels.save(&bad, None).unwrap();
    assert_fails_cleanly(EXE, &["--volume", bad.to_str().unwrap(), "-o", o], "[9]", Some(&out));

    let gz = dir.path().join("cut_discrete_volume.gz");
    small_volume().save(&gz, None).unwrap();
    let bytes = std::fs::read(&gz).unwrap();
    std::fs::write(&gz, &bytes[..bytes.len() / 2]).unwrap();
    assert_fails_cleanly(EXE, &["--volume", gz.to_str().unwrap(), "-o", o], "truncated", Some(&out));

    let good = dir.path().join("good.npy");
    small_volume().save(&good, None).unwrap();
    let nowhere = dir.path().join("no/such/dir/p.npy");
    assert_fails_cleanly(
        EXE,
        &["--volume", good.to_str().unwrap(), "-o", nowhere.to_str().unwrap()],
        "no/such/dir",
        None,
    );
    assert_fails_cleanly(
        EXE,
        &["--volume", good.to_str().unwrap(), "--truncate", "0", "-o", o],
        "truncate",
        Some(&out),
    );
}
