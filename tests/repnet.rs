//! `train-repnet`: parameter counts, training from the command line on tiny data, the saved model,
//! query and render, reproducibility, and clean failures on bad input.

mod common;

use common::{assert_fails_cleanly, golden_dir, repo_root, run_ok, run_tool, s, update_golden};
use printvol::io::npy::{read_array, write_array};
use printvol::io::png::{Rgb8, write_png};
use serde_json::Value;
use std::path::{Path, PathBuf};

const EXE: &str = env!("CARGO_BIN_EXE_train-repnet");

fn config_path(name: &str) -> PathBuf {
    repo_root().join("data/configs/repnet").join(name)
}

/// A small network that learns a 16 × 16 image in a second.
fn tiny_config(dir: &Path, dims: usize, outputs: usize, super_sampling: bool) -> PathBuf {
    let path = dir.join(format!("tiny-{dims}-{outputs}.json"));
    let text = format!(
        r#"{{"posenc_size": 5, "posenc_scale": 2.0, "layer_depth": 3, "layer_width": 32, "skip_connection": 2,
            "layer_depth_2": 1, "layer_width_2": 16, "output_dimensions": {outputs}, "batch_size": 32,
            "learning_rate": 0.01, "final_activation": "sigmoid", "log": "No log",
            "input_dimensions": {dims}, "epochs": 3, "super_sampling": {super_sampling}}}"#
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// A smooth 16 × 16 colour image.
fn tiny_image(dir: &Path) -> (PathBuf, Vec<f32>) {
    let mut img = Rgb8::new(16, 16, [0, 0, 0]);
    let mut values = Vec::new();
    for y in 0..16 {
        for x in 0..16 {
            let blue = 128.0 + 100.0 * (x as f64 / 3.0).sin() * (y as f64 / 5.0).cos();
            let rgb = [(x * 16) as u8, (y * 16) as u8, blue as u8];
            img.set(x, y, rgb);
            values.extend(rgb.iter().map(|&v| v as f32 / 255.0));
        }
    }
    let path = dir.join("tiny.png");
    write_png(&path, &img).unwrap();
    (path, values)
}

fn log_records(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("log.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn psnr(a: &[f32], b: &[f32]) -> f64 {
    let mse = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>() / a.len() as f64;
    -10.0 * mse.log10()
}

#[test]
fn parameter_counts_of_the_thesis_tables() {
    for (name, count) in [
        ("table-5.1.json", 23_683),
        ("table-5.2.json", 61_763),
        ("table-5.5.json", 61_763),
        ("table-5.6.json", 161_730),
        ("table-5.8.json", 2_367_234),
    ] {
        let out = run_ok(EXE, &["params", "--config", s(&config_path(name))]);
        let text = String::from_utf8(out.stdout).unwrap();
        let last = text.lines().last().unwrap();
        assert_eq!(last, count.to_string(), "{name}");
        // The per-layer lines add up to the total.
        let sum: usize = text
            .lines()
            .filter_map(|l| l.split('(').next_back()?.strip_suffix(" parameters)")?.parse::<usize>().ok())
            .sum();
        assert_eq!(sum, count, "{name}: layer lines");
    }
    // Golden: the layer listing of Table 5.1.
    let out =
        String::from_utf8(run_ok(EXE, &["params", "--config", s(&config_path("table-5.1.json"))]).stdout).unwrap();
    let golden = golden_dir("repnet").join("params-table-5.1.txt");
    if update_golden() {
        std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
        std::fs::write(&golden, &out).unwrap();
    }
    assert_eq!(out, std::fs::read_to_string(&golden).unwrap(), "params listing differs from {}", golden.display());
}

#[test]
fn image_training_learns_and_writes_the_model() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tiny_config(tmp.path(), 2, 3, false);
    let (png, truth) = tiny_image(tmp.path());
    let out = tmp.path().join("model");
    run_ok(EXE, &["image", "--image", s(&png), "--config", s(&config), "--epochs", "60", "--quiet", "-o", s(&out)]);
    for f in ["config.json", "weights.safetensors", "log.jsonl", "prediction.npy"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(!out.join("checkpoint").exists(), "the checkpoint folder should be removed at the end");
    let pred = read_array::<f32>(&out.join("prediction.npy")).unwrap();
    assert_eq!(pred.shape, vec![16, 16, 3]);
    assert!(pred.data.iter().all(|v| (0.0..=1.0).contains(v)));
    // Far better than the best constant (the mean colour).
    let mean: Vec<f32> = (0..3).map(|c| truth.iter().skip(c).step_by(3).sum::<f32>() / 256.0).collect();
    let constant: Vec<f32> = (0..truth.len()).map(|i| mean[i % 3]).collect();
    let (trained, baseline) = (psnr(&pred.data, &truth), psnr(&constant, &truth));
    assert!(trained > baseline + 10.0 && trained > 25.0, "PSNR {trained:.1} dB vs constant {baseline:.1} dB");
    // The log: start, progress…, trained, done; its PSNR agrees with the prediction's.
    let records = log_records(&out);
    assert_eq!(records.first().unwrap()["event"], "start");
    let done = records.last().unwrap();
    assert_eq!(done["event"], "done");
    let logged = done["psnr"][0].as_f64().unwrap();
    assert!((logged - trained).abs() < 0.05, "logged {logged} vs {trained}");
    let trained_rec = records.iter().find(|r| r["event"] == "trained").unwrap();
    for key in ["loss", "mape", "lr", "samples_per_s", "elapsed_s", "nrmse"] {
        assert!(!trained_rec[key].is_null(), "log lacks {key}");
    }
    assert!((trained_rec["epoch"].as_f64().unwrap() - 60.0).abs() < 1e-9);
    // The weights: a safetensors file numpy can read (8-byte header length, JSON header).
    let blob = std::fs::read(out.join("weights.safetensors")).unwrap();
    let n = u64::from_le_bytes(blob[..8].try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(&blob[8..8 + n]).unwrap();
    assert_eq!(header["dense_00/kernel"]["shape"], serde_json::json!([22, 32]));
    assert_eq!(header["dense_00/kernel"]["dtype"], "F32");
    // Render reproduces the prediction.
    let rendered = tmp.path().join("render.npy");
    run_ok(EXE, &["render", "--model", s(&out), "--level", "0", "-o", s(&rendered)]);
    let r = read_array::<f32>(&rendered).unwrap();
    assert_eq!(r.shape, vec![16, 16, 3]);
    for (a, b) in r.data.iter().zip(&pred.data) {
        assert!((a.clamp(0.0, 1.0) - b).abs() < 1e-6);
    }
    // The per-sample PSNR (a Keras per-sample metric's mean, docs/repnet.md) from the unclamped
    // render: each pixel's own PSNR on the [0.05, 0.95]-mapped values, averaged over the pixels.
    let model_json: Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    let max: Vec<f64> = (0..3).map(|c| model_json["domain"]["output_max"][c].as_f64().unwrap()).collect();
    let map = |v: f32, c: usize| 0.05 + 0.9 * v as f64 / max[c];
    let per_sample = (0..256)
        .map(|p| {
            let se: f64 = (0..3).map(|c| (map(r.data[p * 3 + c], c) - map(truth[p * 3 + c], c)).powi(2)).sum();
            -10.0 * (se / 3.0).max(1e-10).log10()
        })
        .sum::<f64>()
        / 256.0;
    let logged = trained_rec["psnr_per_sample"][0].as_f64().unwrap();
    assert!((logged - per_sample).abs() < 0.01, "logged per-sample PSNR {logged} vs {per_sample}");
    assert!(logged > trained + 1.0, "the mean of per-pixel PSNRs ({logged}) should exceed the PSNR ({trained})");
}

#[test]
fn blurred_levels_and_reproducible_seeds() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tiny_config(tmp.path(), 2, 3, false);
    let (png, _) = tiny_image(tmp.path());
    let run = |name: &str, seed: &str| {
        let out = tmp.path().join(name);
        run_ok(
            EXE,
            &[
                "image",
                "--image",
                s(&png),
                "--config",
                s(&config),
                "--levels",
                "0,2",
                "--epochs",
                "2",
                "--seed",
                seed,
                "--quiet",
                "-o",
                s(&out),
            ],
        );
        out
    };
    let (a, b, c) = (run("a", "7"), run("b", "7"), run("c", "8"));
    let pred = read_array::<f32>(&a.join("prediction.npy")).unwrap();
    assert_eq!(pred.shape, vec![2, 16, 16, 3]);
    let wa = std::fs::read(a.join("weights.safetensors")).unwrap();
    assert_eq!(wa, std::fs::read(b.join("weights.safetensors")).unwrap(), "same seed, different weights");
    assert_ne!(wa, std::fs::read(c.join("weights.safetensors")).unwrap(), "different seeds, same weights");
    let cfg: Value = serde_json::from_str(&std::fs::read_to_string(a.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["domain"]["level_sd"], serde_json::json!([0.0, 2.0]));
    // The blurred level is smoother: its neighbouring pixels differ less.
    let tv = |l: usize| -> f32 {
        (0..16 * 15 * 3).map(|i| (pred.data[l * 768 + i + 3] - pred.data[l * 768 + i]).abs()).sum()
    };
    assert!(tv(1) < tv(0), "level 1 is not smoother than level 0");
}

/// A (3, levels, z, y, x, 2) pyramid in C order whose (σs, σa) at (channel, level, z, y, x) is `at`.
fn pyramid_values(levels: usize, [nz, ny, nx]: [usize; 3], at: impl Fn([usize; 5]) -> [f32; 2]) -> Vec<f32> {
    let mut data = Vec::with_capacity(3 * levels * nz * ny * nx * 2);
    for c in 0..3 {
        for l in 0..levels {
            for z in 0..nz {
                for y in 0..ny {
                    for x in 0..nx {
                        data.extend(at([c, l, z, y, x]));
                    }
                }
            }
        }
    }
    data
}

/// A (3, 3, 4, 5, 6, 2) pyramid: level 0 a pattern, coarser levels smoother; σa of green all 0.
fn tiny_pyramid(dir: &Path) -> (PathBuf, Vec<f32>) {
    let (levels, nz, ny, nx) = (3, 4, 5, 6);
    let data = pyramid_values(levels, [nz, ny, nx], |[c, l, z, y, x]| {
        let v = if (x / 3 + y / 2 + z) % 2 == 0 { 9.0 } else { 2.0 };
        let v = (v + l as f32 * 5.5) / (1.0 + l as f32);
        [v * (c + 1) as f32, if c == 1 { 0.0 } else { 0.5 * v + x as f32 * 0.1 }]
    });
    let path = dir.join("pyr.npy");
    write_array(&path, &[3, levels, nz, ny, nx, 2], &data).unwrap();
    (path, data)
}

/// Every voxel of [`tiny_pyramid`]'s 4 × 5 × 6 grid, (z, y, x) in C order.
fn tiny_pyramid_voxels() -> Vec<i32> {
    (0..4).flat_map(|z| (0..5).flat_map(move |y| (0..6).flat_map(move |x| [z, y, x]))).collect()
}

#[test]
fn volume_training_query_and_render() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tiny_config(tmp.path(), 3, 2, true);
    let (pyr, data) = tiny_pyramid(tmp.path());
    let out = tmp.path().join("vol");
    run_ok(
        EXE,
        &[
            "volume",
            "--pyramid",
            s(&pyr),
            "--channel",
            "g",
            "--config",
            s(&config),
            "--epochs",
            "150",
            "--quiet",
            "-o",
            s(&out),
        ],
    );
    let cfg: Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["domain"]["shape"], serde_json::json!([4, 5, 6]));
    assert_eq!(cfg["domain"]["output_max"][1], 0.0);
    // Query every voxel of level 1 and compare with the pyramid and with render.
    let p = tmp.path().join("p.npy");
    write_array(&p, &[120, 3], &tiny_pyramid_voxels()).unwrap();
    let q = tmp.path().join("q.npy");
    run_ok(EXE, &["query", "--model", s(&out), "--positions", s(&p), "--level", "1", "-o", s(&q)]);
    let got = read_array::<f32>(&q).unwrap();
    assert_eq!(got.shape, vec![120, 2]);
    // σa of green is 0 everywhere: no division by zero, exactly 0 back.
    assert!(got.data.iter().skip(1).step_by(2).all(|&v| v == 0.0));
    let green_l1 = &data[(3 + 1) * 240..(3 + 2) * 240];
    let (mut se, mut max) = (0.0f64, 0.0f32);
    for i in 0..120 {
        se += ((got.data[2 * i] - green_l1[2 * i]) as f64).powi(2);
        max = max.max(green_l1[2 * i]);
    }
    let nrmse = (se / 120.0).sqrt() / max as f64;
    assert!(nrmse < 0.1, "normalised RMSE {nrmse}");
    let r = tmp.path().join("r.npy");
    run_ok(EXE, &["render", "--model", s(&out), "--level", "1", "-o", s(&r)]);
    let dense = read_array::<f32>(&r).unwrap();
    assert_eq!(dense.shape, vec![4, 5, 6, 2]);
    for (a, b) in dense.data.iter().zip(&got.data) {
        assert!((a - b).abs() <= 1e-5 * (1.0 + b.abs()), "render {a} vs query {b}");
    }
    // Warm start from this model and 6 outputs for all channels.
    let all_cfg = tiny_config(tmp.path(), 3, 6, false);
    let out6 = tmp.path().join("vol6");
    run_ok(
        EXE,
        &[
            "volume",
            "--pyramid",
            s(&pyr),
            "--channel",
            "all",
            "--config",
            s(&all_cfg),
            "--epochs",
            "1",
            "--quiet",
            "-o",
            s(&out6),
        ],
    );
    let q6 = tmp.path().join("q6.npy");
    run_ok(EXE, &["query", "--model", s(&out6), "--positions", s(&p), "--level", "0", "-o", s(&q6)]);
    assert_eq!(read_array::<f32>(&q6).unwrap().shape, vec![120, 6]);
    let warm = tmp.path().join("warm");
    run_ok(
        EXE,
        &[
            "volume",
            "--pyramid",
            s(&pyr),
            "--channel",
            "r",
            "--config",
            s(&config),
            "--epochs",
            "1",
            "--init",
            s(&out),
            "--quiet",
            "-o",
            s(&warm),
        ],
    );
    assert_fails_cleanly(
        EXE,
        &[
            "volume",
            "--pyramid",
            s(&pyr),
            "--channel",
            "r",
            "--config",
            s(&config),
            "--init",
            s(&out6),
            "-o",
            s(&tmp.path().join("x")),
        ],
        "architecture",
        None,
    );
}

#[test]
fn bad_input_fails_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tiny_config(tmp.path(), 2, 3, false);
    let (png, _) = tiny_image(tmp.path());
    let out = tmp.path().join("out");
    let missing = tmp.path().join("missing.png");
    assert_fails_cleanly(
        EXE,
        &["image", "--image", s(&missing), "--config", s(&config), "-o", s(&out)],
        "missing.png",
        Some(&out),
    );
    // A bad key value names the key and the file.
    let bad = tmp.path().join("bad.json");
    std::fs::write(&bad, std::fs::read_to_string(&config).unwrap().replace("\"batch_size\": 32", "\"batch_size\": 0"))
        .unwrap();
    assert_fails_cleanly(
        EXE,
        &["image", "--image", s(&png), "--config", s(&bad), "-o", s(&out)],
        "batch_size",
        Some(&out),
    );
    assert_fails_cleanly(EXE, &["params", "--config", s(&bad)], "bad.json", None);
    let typo = tmp.path().join("typo.json");
    std::fs::write(&typo, std::fs::read_to_string(&config).unwrap().replace("layer_width_2", "layer_widht_2")).unwrap();
    assert_fails_cleanly(EXE, &["params", "--config", s(&typo)], "layer_widht_2", None);
    // A 3-output config for a volume's 2 channels; a 2D config for a volume.
    let (pyr, _) = tiny_pyramid(tmp.path());
    let cfg33 = tiny_config(tmp.path(), 3, 3, false);
    assert_fails_cleanly(
        EXE,
        &["volume", "--pyramid", s(&pyr), "--channel", "0", "--config", s(&cfg33), "-o", s(&out)],
        "output_dimensions",
        Some(&out),
    );
    assert_fails_cleanly(
        EXE,
        &["volume", "--pyramid", s(&pyr), "--channel", "0", "--config", s(&config), "-o", s(&out)],
        "input_dimensions",
        Some(&out),
    );
    // Wrong dtype and wrong shape of the pyramid.
    let f64_pyr = tmp.path().join("f64.npy");
    write_array(&f64_pyr, &[3, 1, 2, 2, 2, 2], &vec![0.0f64; 48]).unwrap();
    let cfg3 = tiny_config(tmp.path(), 3, 2, false);
    assert_fails_cleanly(
        EXE,
        &["volume", "--pyramid", s(&f64_pyr), "--channel", "0", "--config", s(&cfg3), "-o", s(&out)],
        "f64.npy",
        Some(&out),
    );
    let flat = tmp.path().join("flat.npy");
    write_array(&flat, &[3, 2, 2, 2], &[0.0f32; 24]).unwrap();
    assert_fails_cleanly(
        EXE,
        &["volume", "--pyramid", s(&flat), "--channel", "0", "--config", s(&cfg3), "-o", s(&out)],
        "wrong shape",
        Some(&out),
    );
    let o = run_tool(EXE, &["volume", "--pyramid", s(&pyr), "--channel", "7", "--config", s(&cfg3), "-o", s(&out)]);
    assert!(!o.status.success() && !out.exists());
    // Query: a missing model, a level out of range, positions outside the grid.
    let q = tmp.path().join("q.npy");
    let pos = tmp.path().join("pos.npy");
    write_array(&pos, &[1, 3], &[0i32, 0, 9]).unwrap();
    assert_fails_cleanly(
        EXE,
        &["query", "--model", s(&tmp.path().join("nomodel")), "--positions", s(&pos), "--level", "0", "-o", s(&q)],
        "config.json",
        Some(&q),
    );
    let model = tmp.path().join("m");
    run_ok(
        EXE,
        &[
            "volume",
            "--pyramid",
            s(&pyr),
            "--channel",
            "0",
            "--config",
            s(&cfg3),
            "--epochs",
            "1",
            "--quiet",
            "-o",
            s(&model),
        ],
    );
    assert_fails_cleanly(
        EXE,
        &["query", "--model", s(&model), "--positions", s(&pos), "--level", "5", "-o", s(&q)],
        "--level",
        Some(&q),
    );
    assert_fails_cleanly(
        EXE,
        &["query", "--model", s(&model), "--positions", s(&pos), "--level", "0", "-o", s(&q)],
        "out of range",
        Some(&q),
    );
    std::fs::write(model.join("weights.safetensors"), b"garbage").unwrap();
    assert_fails_cleanly(
        EXE,
        &["render", "--model", s(&model), "--level", "0", "-o", s(&q)],
        "weights.safetensors",
        Some(&q),
    );
}

/// A (3, 5, 8, 10, 12, 2) pyramid (levels SD 0, 1, 2, 4, 8 by default): smooth in every level.
fn small_pyramid(dir: &Path) -> (PathBuf, Vec<f32>, [usize; 4]) {
    let dims = [5usize, 8, 10, 12];
    let data = pyramid_values(dims[0], [dims[1], dims[2], dims[3]], |[c, l, z, y, x]| {
        let v = 4.0 + (x as f32 * 0.5).sin() * (y as f32 * 0.3).cos() / (1.0 + l as f32) + z as f32 * 0.1;
        [v * (c + 1) as f32, 0.5 * v]
    });
    let path = dir.join("small.npy");
    write_array(&path, &[3, dims[0], dims[1], dims[2], dims[3], 2], &data).unwrap();
    (path, data, dims)
}

/// nRMSE of channel 0's (σs, σa) at `level` over `cells` (z, y, x), from a rendered grid.
fn nrmse_of(rendered: &[f32], data: &[f32], dims: [usize; 4], level: usize, cells: &[[usize; 3]]) -> f64 {
    let n = dims[1] * dims[2] * dims[3];
    let block = &data[level * n * 2..(level + 1) * n * 2];
    let mut peak = [0.0f32; 2];
    for l in 0..dims[0] {
        for i in 0..n {
            for o in 0..2 {
                peak[o] = peak[o].max(data[(l * n + i) * 2 + o]);
            }
        }
    }
    let mut se = 0.0f64;
    for c in cells {
        let i = (c[0] * dims[2] + c[1]) * dims[3] + c[2];
        for o in 0..2 {
            se += (((rendered[2 * i + o] - block[2 * i + o]) / peak[o]) as f64).powi(2);
        }
    }
    (se / (2 * cells.len()) as f64).sqrt()
}

#[test]
fn region_and_bandwidth_sampling_and_eval() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tiny_config(tmp.path(), 3, 2, false);
    let (pyr, data, dims) = small_pyramid(tmp.path());
    let surface = tmp.path().join("surface.npy");
    write_array(&surface, &[1, 3], &[4i32, 5, 6]).unwrap();
    let train = |name: &str, extra: &[&str]| -> (PathBuf, Vec<Value>) {
        let out = tmp.path().join(name);
        let mut args = vec!["volume", "--pyramid", s(&pyr), "--channel", "0", "--config", s(&config)];
        args.extend(["--epochs", "40", "--quiet", "--min-level-samples", "10", "-o", s(&out)]);
        args.extend(extra);
        run_ok(EXE, &args);
        let records = log_records(&out);
        (out, records)
    };
    let per_epoch =
        |r: &[Value]| r.iter().find(|v| v["event"] == "start").unwrap()["samples_per_epoch"].as_u64().unwrap();
    let (plain, r_plain) = train("plain", &[]);
    assert_eq!(per_epoch(&r_plain), 5 * 960);
    // SD 4 and 8 with stride SD/2: 960/8 and 960/64 (ceil) per epoch; finer levels whole.
    let (_, r_bw) = train("bw", &["--bandwidth-sampling"]);
    assert_eq!(per_epoch(&r_bw), 3 * 960 + 120 + 15);
    let (_, r_bw1) = train("bw1", &["--bandwidth-sampling", "1.0"]);
    assert_eq!(per_epoch(&r_bw1), 2 * 960 + 960 / 8 + 960 / 64 + 10); // stride 1, 2, 4, 8 (floor 10)
    // The stencil boxes of (4, 5, 6): level 0 z [0, 9)∩[0, 8) × y [4, 7) × x [3, 9); level 1
    // z [−5, 13) × y [2, 8) × x [0, 12), clipped; coarser levels the whole grid.
    let (region, r_region) = train("region", &["--surface", s(&surface)]);
    assert_eq!(per_epoch(&r_region), 8 * 3 * 6 + 8 * 6 * 12 + 3 * 960);
    let done = r_region.iter().find(|v| v["event"] == "done").unwrap();
    assert_eq!(done["region_nrmse"].as_array().unwrap().len(), 5);
    assert!(r_plain.iter().find(|v| v["event"] == "done").unwrap()["region_nrmse"].is_null());
    let (_, r_both) = train("both", &["--surface", s(&surface), "--bandwidth-sampling"]);
    assert_eq!(per_epoch(&r_both), 144 + 576 + 960 + 120 + 15);

    // `eval` against an independent computation from `render`, whole grid and region.
    let all: Vec<[usize; 3]> =
        (0..8).flat_map(|z| (0..10).flat_map(move |y| (0..12).map(move |x| [z, y, x]))).collect();
    let box0: Vec<[usize; 3]> =
        all.iter().copied().filter(|c| c[1] >= 4 && c[1] < 7 && c[2] >= 3 && c[2] < 9).collect();
    assert_eq!(box0.len(), 144);
    for model in [&plain, &region] {
        let out = run_ok(
            EXE,
            &["eval", "--model", s(model), "--pyramid", s(&pyr), "--channel", "0", "--surface", s(&surface)],
        );
        let text = String::from_utf8(out.stdout).unwrap();
        let rec: Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        assert_eq!(rec["region_cells"], serde_json::json!([144, 576, 960, 960, 960]));
        for level in [0usize, 4] {
            let r = tmp.path().join(format!("render{level}.npy"));
            run_ok(EXE, &["render", "--model", s(model), "--level", &level.to_string(), "-o", s(&r)]);
            let dense = read_array::<f32>(&r).unwrap().data;
            let whole = nrmse_of(&dense, &data, dims, level, &all);
            let got = rec["nrmse"][level].as_f64().unwrap();
            assert!((got - whole).abs() <= 1e-4 * (1.0 + whole) + 2e-6, "level {level}: eval {got} vs render {whole}");
            if level == 0 {
                let want = nrmse_of(&dense, &data, dims, 0, &box0);
                let got = rec["region_nrmse"][0].as_f64().unwrap();
                assert!((got - want).abs() <= 1e-4 * (1.0 + want) + 2e-6, "region: eval {got} vs render {want}");
                assert!(whole < 0.2, "the plain model did not learn: nRMSE {whole}");
            }
        }
    }
    assert_fails_cleanly(
        EXE,
        &["eval", "--model", s(&plain), "--pyramid", s(&tmp.path().join("missing.npy")), "--channel", "0"],
        "missing.npy",
        None,
    );
}

// Issue 14 item 2: a budget in samples gives the same weights whatever the thread count, the
// load and the evaluation and checkpoint timing; a time budget still works and logs its samples.
#[test]
fn sample_budget_is_reproducible_and_time_budget_logs_samples() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tiny_config(tmp.path(), 2, 3, false);
    let png = repo_root().join("data/images/astronaut128.png");
    let run = |name: &str, threads: &str, budget: &[&str], eval_every: &str| {
        let out = tmp.path().join(name);
        let mut args = vec!["image", "--image", s(&png), "--config", s(&config), "--batch-size", "128"];
        args.extend_from_slice(budget);
        args.extend_from_slice(&["--eval-every", eval_every, "--checkpoint-every", eval_every, "--eval-cells", "512"]);
        args.extend_from_slice(&["--seed", "3", "--quiet", "-o", s(&out)]);
        let o = std::process::Command::new(EXE).args(&args).env("RAYON_NUM_THREADS", threads).output().unwrap();
        assert!(o.status.success(), "{args:?} failed:\n{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    // 20,001 samples: 156 full batches and one of 33; more than one epoch (16,384 pixels).
    let samples = ["--samples", "20001"];
    // Two threads evaluating and checkpointing every 16 steps against one that never does.
    let a = run("a", "2", &samples, "0");
    let b = run("b", "1", &samples, "1e9");
    let wa = std::fs::read(a.join("weights.safetensors")).unwrap();
    let wb = std::fs::read(b.join("weights.safetensors")).unwrap();
    assert!(wa == wb, "same seed and sample budget, different weights (2 threads vs 1)");
    for dir in [&a, &b] {
        let records = log_records(dir);
        let done = records.last().unwrap();
        assert_eq!(done["event"], "done");
        assert_eq!(done["samples"], 20001, "{done}");
        assert_eq!(done["steps"], 157, "{done}");
        assert_eq!(records[0]["sample_budget"], 20001);
    }
    assert!(log_records(&a).iter().filter(|r| r["event"] == "progress").count() > 1, "run a did not evaluate");
    // 1e4 notation; a different budget gives different weights (the schedule is scaled to it).
    let c = run("c", "2", &["--samples", "1e4"], "1e9");
    assert_eq!(log_records(&c).last().unwrap()["samples"], 10000);
    assert!(std::fs::read(c.join("weights.safetensors")).unwrap() != wa, "the budget changed nothing");
    // A time budget: training ends on time and logs the samples it reached.
    let t = run("t", "2", &["--time-budget", "0.5"], "1e9");
    let records = log_records(&t);
    let done = records.last().unwrap();
    assert_eq!(done["event"], "done");
    let n = done["samples"].as_u64().unwrap();
    assert!(n > 0 && done["seconds"].as_f64().unwrap() < 5.0, "{done}");
    assert_eq!(records[0]["time_budget_s"], 0.5);
    // Bad budgets fail cleanly.
    for bad in ["0", "-5", "1.5", "many"] {
        let out = tmp.path().join("bad");
        let o = run_tool(EXE, &["image", "--image", s(&png), "--config", s(&config), "--samples", bad, "-o", s(&out)]);
        assert!(!o.status.success() && !out.exists(), "--samples {bad} was accepted");
    }
}

/// A small `grid` config: 3 levels of 4 features, a 2 × 16 decoder.
fn tiny_grid_config(dir: &Path, outputs: usize, extra_encoding: &str) -> PathBuf {
    let path = dir.join(format!("grid-{outputs}.json"));
    let text = format!(
        r#"{{"representation": "grid",
            "encoding": {{"levels": 3, "features_per_level": 4{extra_encoding}}},
            "network": {{"hidden_layers": 2, "width": 16, "output_dimensions": {outputs}}},
            "optimiser": {{"learning_rate": 0.02, "batch_size": 64}}}}"#
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// The grid representation learns every level of a pyramid, saves and loads, answers queries as
/// render does, trains the same weights from the same seed and sample budget on any thread count,
/// and reports its size.
#[test]
fn grid_representation_trains_queries_and_is_reproducible() {
    let tmp = tempfile::tempdir().unwrap();
    let (pyr, data) = tiny_pyramid(tmp.path());
    let config = tiny_grid_config(tmp.path(), 6, "");
    let train = |name: &str, threads: &str| {
        let out = tmp.path().join(name);
        let args = [
            "volume",
            "--pyramid",
            s(&pyr),
            "--channel",
            "all",
            "--config",
            s(&config),
            "--samples",
            "120000",
            "--eval-every",
            "0",
            "--seed",
            "4",
            "--quiet",
            "-o",
            s(&out),
        ];
        let o = std::process::Command::new(EXE).args(args).env("RAYON_NUM_THREADS", threads).output().unwrap();
        assert!(o.status.success(), "{args:?} failed:\n{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    let out = train("grid", "2");
    let again = train("grid-1-thread", "1");
    assert!(
        std::fs::read(out.join("weights.safetensors")).unwrap()
            == std::fs::read(again.join("weights.safetensors")).unwrap(),
        "same seed and sample budget, different weights (2 threads vs 1)"
    );
    let cfg: Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["representation"], "grid");
    assert_eq!(cfg["config"]["encoding"]["levels"], 3);
    // Every level of every channel within 5 % of the channel's maximum (normalised RMSE).
    let (levels, cells) = (3, 120);
    let p = tmp.path().join("p.npy");
    write_array(&p, &[cells, 3], &tiny_pyramid_voxels()).unwrap();
    for level in 0..levels {
        let q = tmp.path().join(format!("q{level}.npy"));
        run_ok(EXE, &["query", "--model", s(&out), "--positions", s(&p), "--level", &level.to_string(), "-o", s(&q)]);
        let got = read_array::<f32>(&q).unwrap();
        assert_eq!(got.shape, vec![cells, 6]);
        for channel in 0..3 {
            for output in 0..2 {
                let truth: Vec<f32> =
                    (0..cells).map(|i| data[((channel * levels + level) * cells + i) * 2 + output]).collect();
                let max = truth.iter().fold(0.0f32, |m, &v| m.max(v));
                if max == 0.0 {
                    continue;
                }
                let se: f64 =
                    (0..cells).map(|i| ((got.data[i * 6 + 2 * channel + output] - truth[i]) as f64).powi(2)).sum();
                let nrmse = (se / cells as f64).sqrt() / max as f64;
                assert!(nrmse < 0.05, "level {level}, channel {channel}, output {output}: nRMSE {nrmse}");
            }
        }
        let r = tmp.path().join(format!("r{level}.npy"));
        run_ok(EXE, &["render", "--model", s(&out), "--level", &level.to_string(), "-o", s(&r)]);
        let dense = read_array::<f32>(&r).unwrap();
        assert_eq!(dense.shape, vec![4, 5, 6, 6]);
        assert_eq!(dense.data, got.data, "render and query disagree at level {level}");
    }
    // `params` needs the grid's shape and gives its size.
    let o = run_tool(EXE, &["params", "--config", s(&config), "--shape", "4,5,6"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    let count: usize = text.lines().last().unwrap().parse().unwrap();
    // Levels of spacing 1, 2, 4: 5·6·7 + 3·4·4 + 2·3·3 nodes of 4 features, decoder 15 → 16 → 16 → 6.
    assert_eq!(count, (210 + 48 + 18) * 4 + (15 * 16 + 16) + (16 * 16 + 16) + (16 * 6 + 6));
    assert!(text.contains(&format!("size {} bytes", 4 * count)), "{text}");
    assert_fails_cleanly(EXE, &["params", "--config", s(&config)], "--shape", None);
}

/// Bad grid configs name the key (and, for sizes, the memory they would need); a model folder of
/// another kind is named as what it is.
#[test]
fn grid_config_and_model_kind_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let (pyr, _) = tiny_pyramid(tmp.path());
    let out = tmp.path().join("out");
    let volume = |config: &Path| {
        vec![
            "volume".to_string(),
            "--pyramid".into(),
            s(&pyr).into(),
            "--channel".into(),
            "all".into(),
            "--config".into(),
            s(config).into(),
            "--samples".into(),
            "100".into(),
            "-o".into(),
            s(&out).into(),
        ]
    };
    let check = |config: &Path, needle: &str| {
        let args = volume(config);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_fails_cleanly(EXE, &args, needle, Some(&out));
    };
    check(&tiny_grid_config(tmp.path(), 6, r#", "resolution": 4"#), "resolution");
    check(&tiny_grid_config(tmp.path(), 6, r#", "levels": 0"#), "encoding.levels");
    check(&tiny_grid_config(tmp.path(), 6, r#", "log2_hashmap_size": 40"#), "encoding.log2_hashmap_size");
    check(&tiny_grid_config(tmp.path(), 2, ""), "network.output_dimensions");
    let huge = tmp.path().join("huge.json");
    std::fs::write(
        &huge,
        r#"{"representation": "grid", "encoding": {"levels": 1, "features_per_level": 64, "base_spacing": 0.25},
            "network": {"hidden_layers": 1, "width": 8, "output_dimensions": 6},
            "optimiser": {"learning_rate": 0.01, "batch_size": 64}}"#,
    )
    .unwrap();
    let o = run_tool(EXE, &["params", "--config", s(&huge), "--shape", "4000,4000,4000"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("GiB") && e.contains("features_per_level"), "{e}");
    let unknown = tmp.path().join("unknown.json");
    std::fs::write(&unknown, r#"{"representation": "octree", "levels": 3}"#).unwrap();
    check(&unknown, "octree");
    // An appearance network's folder where a representation model belongs.
    let positions = tmp.path().join("p.npy");
    write_array(&positions, &[1, 3], &[0i32, 0, 0]).unwrap();
    let q = tmp.path().join("q.npy");
    let rpnn = repo_root().join("data/models/m34");
    assert_fails_cleanly(
        EXE,
        &["query", "--model", s(&rpnn), "--positions", s(&positions), "--level", "0", "-o", s(&q)],
        "appearance network (RPNN) model",
        Some(&q),
    );
}

/// A pyramid whose faces are 0 at every level (as `blur-pyramid`'s border reset makes them) is
/// represented inside them only: the model says so, `eval` and training's log measure the interior
/// (here a constant the tiny network fits, so the error is small), and a field on the faces, which
/// it never saw, does not count against it. A pyramid with one non-zero face value is not one.
#[test]
fn zero_faces_are_known_and_not_trained() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tiny_config(tmp.path(), 3, 2, false);
    let (levels, nz, ny, nx) = (2, 5, 6, 7);
    let mut data = pyramid_values(levels, [nz, ny, nx], |[_, _, z, y, x]| {
        let face = z == 0 || z == nz - 1 || y == 0 || y == ny - 1 || x == 0 || x == nx - 1;
        if face { [0.0, 0.0] } else { [4.0, 1.0] }
    });
    let pyr = tmp.path().join("faces.npy");
    write_array(&pyr, &[3, levels, nz, ny, nx, 2], &data).unwrap();
    let out = tmp.path().join("m");
    let train = |pyr: &Path, out: &Path| {
        run_ok(
            EXE,
            &[
                "volume",
                "--pyramid",
                s(pyr),
                "--channel",
                "0",
                "--config",
                s(&config),
                "--epochs",
                "40",
                "--quiet",
                "-o",
                s(out),
            ],
        );
        let cfg: Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
        cfg["domain"]["zero_faces"].as_bool().unwrap()
    };
    assert!(train(&pyr, &out));
    let done = log_records(&out).into_iter().find(|r| r["event"] == "done").unwrap();
    // Every level's training samples are the 3 × 4 × 5 interior cells: 60 per level and epoch.
    let start = log_records(&out).into_iter().find(|r| r["event"] == "start").unwrap();
    assert_eq!(start["samples_per_epoch"], 2 * 60);
    let eval = run_ok(EXE, &["eval", "--model", s(&out), "--pyramid", s(&pyr), "--channel", "0"]);
    let rec: Value = serde_json::from_str(String::from_utf8(eval.stdout).unwrap().lines().next().unwrap()).unwrap();
    assert_eq!(rec["cells"], 210);
    for level in 0..levels {
        let (logged, evaluated) = (done["nrmse"][level].as_f64().unwrap(), rec["nrmse"][level].as_f64().unwrap());
        // 0 on the faces against a fitted interior constant would be an nRMSE near 0.8.
        assert!(logged < 0.1 && evaluated < 0.1, "level {level}: nRMSE logged {logged}, eval {evaluated}");
    }
    // One face value that is not 0: an ordinary pyramid, trained and measured everywhere.
    data[1] = 0.5;
    let pyr2 = tmp.path().join("not-faces.npy");
    write_array(&pyr2, &[3, levels, nz, ny, nx, 2], &data).unwrap();
    assert!(!train(&pyr2, &tmp.path().join("m2")));
}
