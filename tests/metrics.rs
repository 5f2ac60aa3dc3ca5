//! `metrics`: RMSE, nRMSE, PSNR and MAPE against numpy, ΔE2000 against the published test data
//! of Sharma, Wu & Dalal (2005), FLIP against NVIDIA's flip-evaluator, and bad input.

mod common;

use common::{assert_fails_cleanly, golden_dir, repo_root, run_ok, run_tool, update_golden};
use printvol::io::npy::write_array;
use printvol::io::png::{Rgb8, read_png, write_png};
use printvol::metrics::color::{delta_e2000, linear_rgb_to_lab};
use printvol::metrics::flip::flip_ldr;
use serde_json::Value;
use std::path::{Path, PathBuf};

const EXE: &str = env!("CARGO_BIN_EXE_metrics");

fn path_str(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs the tool with --json and returns the parsed report.
fn report(reference: &Path, prediction: &Path, extra: &[&str]) -> Value {
    let json = reference.with_file_name(format!(
        "{}-{}.json",
        reference.file_stem().unwrap().to_string_lossy(),
        extra.join("").replace('-', "")
    ));
    let mut args =
        vec!["--reference", path_str(reference), "--prediction", path_str(prediction), "--json", path_str(&json)];
    args.extend_from_slice(extra);
    let out = run_ok(EXE, &args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("| part |"), "no markdown table on stdout:\n{stdout}");
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

// ---------------------------------------------------------------------------------------------
// Inputs shared with check_metrics.py
// ---------------------------------------------------------------------------------------------

/// Appearance (500, 3) in [0, 1.2) (so that sRGB clamps), with 20 rows zero in both inputs and 30
/// more elements zero in the reference only.
fn appearance_case(rng: &mut common::SplitMix) -> (Vec<f32>, Vec<f32>) {
    let n = 500;
    let mut r: Vec<f32> = (0..3 * n).map(|_| (1.2 * rng.uniform()) as f32).collect();
    let mut p: Vec<f32> = r.iter().map(|&v| (v as f64 + 0.2 * (rng.uniform() - 0.5)) as f32).collect();
    for row in 0..20 {
        let i = 25 * row;
        r[3 * i..3 * i + 3].fill(0.0);
        p[3 * i..3 * i + 3].fill(0.0);
    }
    for k in 0..30 {
        r[3 * (16 * k + 7) + k % 3] = 0.0;
    }
    (r, p)
}

/// σ-like coefficients with air: sites (one level, one voxel or cell) where the reference is 0 on
/// every channel and coefficient, about a quarter of them; the prediction there is small noise.
fn coefficient_case(
    rng: &mut common::SplitMix,
    channels: usize,
    outer: usize,
    levels: usize,
    inner: usize,
) -> (Vec<f32>, Vec<f32>) {
    let len = outer * channels * levels * inner * 2;
    let mut r = vec![0f32; len];
    let mut p = vec![0f32; len];
    let air: Vec<bool> = (0..outer * levels * inner).map(|_| rng.uniform() < 0.25).collect();
    for o in 0..outer {
        for c in 0..channels {
            for m in 0..levels * inner {
                for k in 0..2 {
                    let i = (((o * channels + c) * levels * inner) + m) * 2 + k;
                    let site = o * levels * inner + m;
                    let value = if air[site] { 0.0 } else { 30.0 * rng.uniform() };
                    r[i] = value as f32;
                    p[i] = (value + 2.0 * (rng.uniform() - 0.5)) as f32;
                }
            }
        }
    }
    (r, p)
}

const PYRAMID_SHAPE: [usize; 6] = [3, 9, 4, 5, 6, 2];
const STENCIL_SHAPE: [usize; 7] = [4, 3, 9, 9, 3, 6, 2];

/// astronaut128.png and a blurred, noisy copy.
fn flip_images() -> (Rgb8, Rgb8) {
    let reference = read_png(&repo_root().join("data/images/astronaut128.png")).expect("data/images/astronaut128.png");
    let mut rng = common::SplitMix(7);
    let mut test = reference.clone();
    for y in 0..reference.height {
        for x in 0..reference.width {
            for c in 0..3 {
                let mut sum = 0u32;
                let mut n = 0u32;
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                        if xx >= 0 && yy >= 0 && (xx as usize) < reference.width && (yy as usize) < reference.height {
                            sum += reference.get(xx as usize, yy as usize)[c] as u32;
                            n += 1;
                        }
                    }
                }
                let noisy = sum as f64 / n as f64 + 24.0 * (rng.uniform() - 0.5);
                test.data[3 * (y * reference.width + x) + c] = noisy.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    (reference, test)
}

fn write_cases(dir: &Path) {
    let mut rng = common::SplitMix(2024);
    let (r, p) = appearance_case(&mut rng);
    write_array(&dir.join("appearance_ref.npy"), &[500, 3], &r).unwrap();
    write_array(&dir.join("appearance_pred.npy"), &[500, 3], &p).unwrap();
    let [c, l, z, y, x, _] = PYRAMID_SHAPE;
    let (r, p) = coefficient_case(&mut rng, c, 1, l, z * y * x);
    write_array(&dir.join("pyramid_ref.npy"), &PYRAMID_SHAPE, &r).unwrap();
    write_array(&dir.join("pyramid_pred.npy"), &PYRAMID_SHAPE, &p).unwrap();
    let (r, p) = coefficient_case(&mut rng, STENCIL_SHAPE[1], STENCIL_SHAPE[0], STENCIL_SHAPE[2], 9 * 3 * 6);
    write_array(&dir.join("stencils_ref.npy"), &STENCIL_SHAPE, &r).unwrap();
    write_array(&dir.join("stencils_pred.npy"), &STENCIL_SHAPE, &p).unwrap();
    let (a, b) = flip_images();
    write_png(&dir.join("flip_ref.png"), &a).unwrap();
    write_png(&dir.join("flip_test.png"), &b).unwrap();
}

/// Runs check_metrics.py on `dir`; `None` (after a skip message) when PRINTVOL_PYTHON is unset
/// outside CI.
fn python_values(dir: &Path) -> Option<Value> {
    let python = match std::env::var_os("PRINTVOL_PYTHON").filter(|p| !p.is_empty()) {
        Some(p) => p,
        None if std::env::var("CI").is_ok_and(|v| v == "true") => {
            panic!("CI=true but PRINTVOL_PYTHON is not set: the numpy and flip-evaluator checks must run in CI")
        }
        None => {
            println!("skipped: PRINTVOL_PYTHON not set (numpy / flip-evaluator checks)");
            return None;
        }
    };
    let script = repo_root().join("tests/python/check_metrics.py");
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg(dir)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {} {}: {e}", python.to_string_lossy(), script.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "check_metrics.py failed ({}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("check_metrics.py printed no JSON ({e}):\n{stdout}")))
}

/// Compares one group of our report with numpy's: counts exactly, values to 1e-6 relative.
fn assert_group(what: &str, ours: &Value, numpy: &Value) {
    for key in ["elements", "mape_zero_reference"] {
        assert_eq!(ours[key], numpy[key], "{what}: {key}");
    }
    for key in ["rmse", "rmse_srgb", "nrmse", "psnr", "mape"] {
        let Some(want) = numpy.get(key).and_then(Value::as_f64) else {
            assert!(ours.get(key).is_none(), "{what}: {key} should be absent");
            continue;
        };
        let got = ours[key].as_f64().unwrap_or_else(|| panic!("{what}: {key} missing in {ours}"));
        assert!((got - want).abs() <= 1e-6 * want.abs(), "{what}: {key} = {got}, numpy {want}");
    }
}

#[test]
fn rmse_psnr_mape_nrmse_match_numpy() {
    let dir = tempfile::tempdir().unwrap();
    write_cases(dir.path());
    let Some(numpy) = python_values(dir.path()) else {
        return;
    };
    for case in ["appearance", "pyramid", "stencils"] {
        let r = dir.path().join(format!("{case}_ref.npy"));
        let p = dir.path().join(format!("{case}_pred.npy"));
        let ours = report(&r, &p, &[]);
        let want = &numpy[case];
        assert_eq!(ours["kind"], case, "{case}: recognised kind");
        assert_group(&format!("{case} all"), &ours, &want["all"]);
        for (c, name) in ["R", "G", "B"].iter().enumerate() {
            assert_group(&format!("{case} channel {name}"), &ours["per_channel"][name], &want["per_channel"][c]);
        }
        if case != "appearance" {
            for l in 0..9 {
                assert_group(&format!("{case} level {l}"), &ours["per_level"][l.to_string()], &want["per_level"][l]);
            }
            for (k, name) in ["sigma_s", "sigma_a"].iter().enumerate() {
                assert_group(&format!("{case} {name}"), &ours["per_coefficient"][name], &want["per_coefficient"][k]);
            }
        }
        let excluded = report(&r, &p, &["--exclude-empty"]);
        assert_group(&format!("{case} --exclude-empty"), &excluded, &want["all_excluded"]);
        assert_eq!(excluded["excluded_empty"]["sites"], want["excluded_sites"], "{case}: sites excluded");
        assert!(want["excluded_sites"].as_u64().unwrap() > 0, "{case}: the case has empty sites");
        println!("{case}: rmse {} psnr {} mape {} agree with numpy", ours["rmse"], ours["psnr"], ours["mape"]);
    }
}

// ---------------------------------------------------------------------------------------------
// FLIP
// ---------------------------------------------------------------------------------------------

const FLIP_GOLDEN: &str = "flip_astronaut.json";

#[test]
fn flip_matches_flip_evaluator() {
    let dir = tempfile::tempdir().unwrap();
    write_cases(dir.path());
    let (a, b) = (dir.path().join("flip_ref.png"), dir.path().join("flip_test.png"));
    let ours = report(&a, &b, &[]);
    let mean = ours["flip"]["mean"].as_f64().unwrap();
    assert!(mean > 0.01 && mean < 0.5, "a blurred, noisy copy has a visible FLIP error: {mean}");
    assert_eq!(ours["kind"], "image");
    assert!(ours["de2000"]["mean"].as_f64().unwrap() > 0.0);

    // flip-evaluator's mean for these two images, kept so that machines without it still check.
    let golden = golden_dir("metrics").join(FLIP_GOLDEN);
    let numpy = python_values(dir.path());
    if let Some(values) = &numpy {
        let want = values["flip"]["mean"].as_f64().unwrap();
        println!("FLIP mean: ours {mean:.7}, flip-evaluator {want:.7}, difference {:.2e}", (mean - want).abs());
        assert!((mean - want).abs() <= 1e-3, "FLIP mean {mean} vs flip-evaluator {want}");
        // Per pixel, through the library.
        let map = printvol::io::npy::read_array::<f32>(&dir.path().join("flip_map.npy")).unwrap();
        let ours_map = flip_ldr(&read_png(&a).unwrap(), &read_png(&b).unwrap()).map;
        assert_eq!(map.data.len(), ours_map.len());
        let worst = map.data.iter().zip(&ours_map).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        println!("FLIP map: largest per-pixel difference {worst:.2e}");
        // nv-flip bundles FLIP 1.2's C++, flip-evaluator is 1.7: their maps agree to a few 1e-4.
        assert!(worst <= 2e-3, "FLIP maps differ by up to {worst}");
        if update_golden() {
            std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
            let doc = serde_json::json!({"source": "flip-evaluator (LDR, 67 ppd) on astronaut128.png and a blurred, noisy copy (tests/metrics.rs)", "mean": want});
            std::fs::write(&golden, format!("{doc:#}\n")).unwrap();
        }
    }
    let stored: Value = serde_json::from_str(&std::fs::read_to_string(&golden).expect("golden FLIP value")).unwrap();
    let want = stored["mean"].as_f64().unwrap();
    assert!((mean - want).abs() <= 1e-3, "FLIP mean {mean} vs the stored flip-evaluator value {want}");
}

#[test]
fn identical_images_have_no_error() {
    let dir = tempfile::tempdir().unwrap();
    let (a, _) = flip_images();
    let p = dir.path().join("a.png");
    write_png(&p, &a).unwrap();
    let r = report(&p, &p, &[]);
    assert_eq!(r["flip"]["mean"].as_f64(), Some(0.0));
    assert_eq!(r["rmse"].as_f64(), Some(0.0));
    assert_eq!(r["de2000"]["max"].as_f64(), Some(0.0));
    // Infinite PSNR is null in JSON, never a non-number.
    assert!(r["psnr"].is_null());
    assert_eq!(r["psnr_range"].as_f64(), Some(1.0));
}

// ---------------------------------------------------------------------------------------------
// ΔE2000
// ---------------------------------------------------------------------------------------------

/// Sharma, Wu & Dalal (2005), Table 1: all 34 pairs (L1, a1, b1, L2, a2, b2, ΔE00).
#[rustfmt::skip]
const SHARMA: [[f64; 7]; 34] = [
    [50.0000, 2.6772, -79.7751, 50.0000, 0.0000, -82.7485, 2.0425],
    [50.0000, 3.1571, -77.2803, 50.0000, 0.0000, -82.7485, 2.8615],
    [50.0000, 2.8361, -74.0200, 50.0000, 0.0000, -82.7485, 3.4412],
    [50.0000, -1.3802, -84.2814, 50.0000, 0.0000, -82.7485, 1.0000],
    [50.0000, -1.1848, -84.8006, 50.0000, 0.0000, -82.7485, 1.0000],
    [50.0000, -0.9009, -85.5211, 50.0000, 0.0000, -82.7485, 1.0000],
    [50.0000, 0.0000, 0.0000, 50.0000, -1.0000, 2.0000, 2.3669],
    [50.0000, -1.0000, 2.0000, 50.0000, 0.0000, 0.0000, 2.3669],
    [50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0009, 7.1792],
    [50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0010, 7.1792],
    [50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0011, 7.2195],
    [50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0012, 7.2195],
    [50.0000, -0.0010, 2.4900, 50.0000, 0.0009, -2.4900, 4.8045],
    [50.0000, -0.0010, 2.4900, 50.0000, 0.0010, -2.4900, 4.8045],
    [50.0000, -0.0010, 2.4900, 50.0000, 0.0011, -2.4900, 4.7461],
    [50.0000, 2.5000, 0.0000, 50.0000, 0.0000, -2.5000, 4.3065],
    [50.0000, 2.5000, 0.0000, 73.0000, 25.0000, -18.0000, 27.1492],
    [50.0000, 2.5000, 0.0000, 61.0000, -5.0000, 29.0000, 22.8977],
    [50.0000, 2.5000, 0.0000, 56.0000, -27.0000, -3.0000, 31.9030],
    [50.0000, 2.5000, 0.0000, 58.0000, 24.0000, 15.0000, 19.4535],
    [50.0000, 2.5000, 0.0000, 50.0000, 3.1736, 0.5854, 1.0000],
    [50.0000, 2.5000, 0.0000, 50.0000, 3.2972, 0.0000, 1.0000],
    [50.0000, 2.5000, 0.0000, 50.0000, 1.8634, 0.5757, 1.0000],
    [50.0000, 2.5000, 0.0000, 50.0000, 3.2592, 0.3350, 1.0000],
    [60.2574, -34.0099, 36.2677, 60.4626, -34.1751, 39.4387, 1.2644],
    [63.0109, -31.0961, -5.8663, 62.8187, -29.7946, -4.0864, 1.2630],
    [61.2901, 3.7196, -5.3901, 61.4292, 2.2480, -4.9620, 1.8731],
    [35.0831, -44.1164, 3.7933, 35.0232, -40.0716, 1.5901, 1.8645],
    [22.7233, 20.0904, -46.6940, 23.0331, 14.9730, -42.5619, 2.0373],
    [36.4612, 47.8580, 18.3852, 36.2715, 50.5065, 21.2231, 1.4146],
    [90.8027, -2.0831, 1.4410, 91.1528, -1.6435, 0.0447, 1.4441],
    [90.9257, -0.5406, -0.9208, 88.6381, -0.8985, -0.7239, 1.5381],
    [6.7747, -0.2908, -2.4247, 5.8714, -0.0985, -2.2286, 0.6377],
    [2.0776, 0.0795, -1.1350, 0.9033, -0.0636, -0.5514, 0.9082],
];

#[test]
fn de2000_matches_sharma_wu_dalal() {
    for (i, row) in SHARMA.iter().enumerate() {
        let (a, b) = ([row[0], row[1], row[2]], [row[3], row[4], row[5]]);
        let got = delta_e2000(a, b);
        // The paper prints four decimals.
        assert!((got - row[6]).abs() <= 1e-4, "pair {}: ΔE00 = {got:.6}, published {}", i + 1, row[6]);
        assert!((delta_e2000(b, a) - got).abs() < 1e-12, "pair {}: ΔE00 is symmetric", i + 1);
    }
}

#[test]
fn linear_rgb_to_lab_round_trip() {
    let white = linear_rgb_to_lab([1.0; 3]);
    assert!((white[0] - 100.0).abs() < 1e-6 && white[1].abs() < 1e-6 && white[2].abs() < 1e-6, "white: {white:?}");
    let black = linear_rgb_to_lab([0.0; 3]);
    assert!(black.iter().all(|v| v.abs() < 1e-12), "black: {black:?}");
    // Linear 0.18 grey is L* ≈ 49.5 (the middle grey of photography); fed the pitfall's way
    // (as if sRGB-encoded) it would be L* ≈ 18.7.
    let grey = linear_rgb_to_lab([0.18; 3]);
    assert!((grey[0] - 49.496).abs() < 1e-3 && grey[1].abs() < 1e-6 && grey[2].abs() < 1e-6, "grey: {grey:?}");
    // sRGB red (linear 1, 0, 0) is L* 53.24, a* 80.09, b* 67.20 (Lindbloom).
    let red = linear_rgb_to_lab([1.0, 0.0, 0.0]);
    for (got, want) in red.iter().zip([53.2408, 80.0925, 67.2032]) {
        assert!((got - want).abs() < 2e-3, "red: {red:?}");
    }
}

#[test]
fn appearance_de2000_is_per_row_mean_and_max() {
    let dir = tempfile::tempdir().unwrap();
    let r = [0.2f32, 0.3, 0.4, 0.9, 0.9, 0.9];
    let p = [0.25f32, 0.3, 0.35, 0.8, 0.9, 1.0];
    let (rp, pp) = (dir.path().join("r.npy"), dir.path().join("p.npy"));
    write_array(&rp, &[2, 3], &r).unwrap();
    write_array(&pp, &[2, 3], &p).unwrap();
    let lab = |v: &[f32]| linear_rgb_to_lab([v[0] as f64, v[1] as f64, v[2] as f64]);
    let d: Vec<f64> = (0..2).map(|i| delta_e2000(lab(&r[3 * i..3 * i + 3]), lab(&p[3 * i..3 * i + 3]))).collect();
    let rep = report(&rp, &pp, &[]);
    assert!((rep["de2000"]["mean"].as_f64().unwrap() - (d[0] + d[1]) / 2.0).abs() < 1e-12);
    assert!((rep["de2000"]["max"].as_f64().unwrap() - d[0].max(d[1])).abs() < 1e-12);
    assert_eq!(rep["psnr_range"].as_f64(), Some(1.0), "appearance PSNR is over the range 1");
}

// ---------------------------------------------------------------------------------------------
// MAPE with zero references, --exclude-empty, --range
// ---------------------------------------------------------------------------------------------

#[test]
fn zero_reference_elements_are_left_out_of_mape_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let (rp, pp) = (dir.path().join("r.npy"), dir.path().join("p.npy"));
    // A plain array: |1 − 1.5|/1 = 50 %, |2 − 1|/2 = 50 %, and two zero references.
    write_array(&rp, &[4], &[1.0f32, 0.0, 2.0, 0.0]).unwrap();
    write_array(&pp, &[4], &[1.5f32, 3.0, 1.0, 0.0]).unwrap();
    let rep = report(&rp, &pp, &[]);
    assert_eq!(rep["kind"], "array");
    assert!((rep["mape"].as_f64().unwrap() - 50.0).abs() < 1e-12, "{rep}");
    assert_eq!(rep["mape_zero_reference"], 2);
    assert!((rep["nrmse"].as_f64().unwrap() - rep["rmse"].as_f64().unwrap() / 2.0).abs() < 1e-15);
    assert_eq!(rep["psnr_range"].as_f64(), Some(2.0), "the reference maximum");
    // --exclude-empty drops the element zero in both.
    let ex = report(&rp, &pp, &["--exclude-empty"]);
    assert_eq!((ex["elements"].as_u64(), ex["excluded_empty"]["elements"].as_u64()), (Some(3), Some(1)));
    assert_eq!(ex["mape_zero_reference"], 1);
    // --range replaces the default.
    let ranged = report(&rp, &pp, &["--range", "10"]);
    let mse = (0.25 + 9.0 + 1.0) / 4.0;
    assert!((ranged["psnr"].as_f64().unwrap() + 10.0 * (mse / 100.0f64).log10()).abs() < 1e-9);

    // An all-zero reference: no MAPE, no nRMSE, no PSNR without --range, and never infinity.
    write_array(&rp, &[3], &[0.0f32; 3]).unwrap();
    write_array(&pp, &[3], &[0.5f32, 0.0, 1.0]).unwrap();
    let out = run_ok(EXE, &["--reference", path_str(&rp), "--prediction", path_str(&pp)]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!stdout.to_lowercase().contains("inf") && !stdout.contains("NaN"), "{stdout}");
    let json = stdout.split("```json").nth(1).unwrap().split("```").next().unwrap();
    let rep: Value = serde_json::from_str(json).unwrap();
    assert!(rep.get("mape").is_none() && rep.get("nrmse").is_none() && rep.get("psnr").is_none(), "{rep}");
    assert_eq!(rep["mape_zero_reference"], 3);
}

#[test]
fn exclude_empty_drops_air_voxels_of_the_reference() {
    let dir = tempfile::tempdir().unwrap();
    // (3, 9, 1, 1, 2, 2): voxel 0 is air in the reference at every level, voxel 1 is material.
    let shape = [3, 9, 1, 1, 2, 2];
    let mut r = vec![0f32; 108];
    let mut p = vec![0.5f32; 108];
    for c in 0..3 {
        for l in 0..9 {
            let base = ((c * 9 + l) * 2) * 2;
            r[base + 2] = 4.0;
            r[base + 3] = 1.0;
            p[base + 2] = 4.0;
            p[base + 3] = 1.0;
        }
    }
    let (rp, pp) = (dir.path().join("r.npy"), dir.path().join("p.npy"));
    write_array(&rp, &shape, &r).unwrap();
    write_array(&pp, &shape, &p).unwrap();
    let all = report(&rp, &pp, &[]);
    assert!(all["rmse"].as_f64().unwrap() > 0.0);
    let ex = report(&rp, &pp, &["--exclude-empty"]);
    assert_eq!(ex["excluded_empty"]["sites"], 9, "one voxel at each of the 9 levels");
    assert_eq!(ex["excluded_empty"]["elements"], 9 * 3 * 2);
    assert_eq!(ex["rmse"].as_f64(), Some(0.0), "the prediction is exact where the reference has material");
    assert_eq!(ex["per_level"]["4"]["elements"], 6);
}

// ---------------------------------------------------------------------------------------------
// Bad input
// ---------------------------------------------------------------------------------------------

#[test]
fn bad_input_fails_cleanly_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out.json");
    let o = path_str(&out);
    let good = d.join("good.npy");
    write_array(&good, &[4, 3], &[0.5f32; 12]).unwrap();
    let g = path_str(&good);
    let case = |name: &str, build: &dyn Fn(&Path)| -> PathBuf {
        let p = d.join(name);
        build(&p);
        p
    };
    let shape = case("shape.npy", &|p| write_array(p, &[3, 4], &[0.5f32; 12]).unwrap());
    let mut with_nan = vec![0.5f32; 12];
    with_nan[7] = f32::NAN;
    let nan = case("nan.npy", &|p| common::write_f32_npy_unchecked(p, &[4, 3], &with_nan));
    let f64s = case("f64.npy", &|p| write_array(p, &[4, 3], &[0.5f64; 12]).unwrap());
    let missing = d.join("missing.npy");
    let text = case("text.npy", &|p| std::fs::write(p, "not an array").unwrap());
    let png = case("img.png", &|p| write_png(p, &Rgb8::new(4, 3, [9; 3])).unwrap());
    let png2 = case("img2.png", &|p| write_png(p, &Rgb8::new(3, 4, [9; 3])).unwrap());

    let cases: [(&[&str], &str); 9] = [
        (&["--reference", g, "--prediction", path_str(&shape)], "shape.npy"),
        (&["--reference", g, "--prediction", path_str(&nan)], "nan.npy"),
        (&["--reference", path_str(&nan), "--prediction", g], "non-finite"),
        (&["--reference", g, "--prediction", path_str(&f64s)], "float64"),
        (&["--reference", path_str(&missing), "--prediction", g], "missing.npy"),
        (&["--reference", g, "--prediction", path_str(&text)], "text.npy"),
        (&["--reference", g, "--prediction", path_str(&png)], "img.png"),
        (&["--reference", path_str(&png), "--prediction", path_str(&png2)], "size"),
        (&["--reference", g, "--prediction", g, "--range=-1"], "--range"),
    ];
    for (args, needle) in cases {
        let mut args = args.to_vec();
        args.extend(["--json", o]);
        assert_fails_cleanly(EXE, &args, needle, Some(&out));
    }
    // The NaN message says where.
    let err = String::from_utf8_lossy(&run_tool(EXE, &["--reference", g, "--prediction", path_str(&nan)]).stderr)
        .into_owned();
    assert!(err.contains("[2, 1]"), "index of the NaN: {err}");
}

#[test]
fn help_is_answered() {
    let out = run_ok(EXE, &["--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("--exclude-empty") && text.contains("--range") && text.contains("--json"), "{text}");
}
