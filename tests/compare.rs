//! `compare` and `report`: synthetic output folders whose errors are known by construction
//! (D = truth + Gaussian noise of a known standard error, A = truth + a known offset, …), checked
//! against numbers worked out here from the arrays as written; the optional fine-tuned variants
//! (B tuned, C tuned) where they ran and their absence from the markdown where they did not;
//! missing configs, no config and mismatched positions; the combined report over two volumes, one
//! of them not run.

mod common;

use common::{assert_fails_cleanly, run_ok, run_tool, s};
use printvol::filters::pyramid::{Kernel, PyramidSettings, PyramidSidecar, PyramidSummary};
use printvol::io::json::write_json;
use printvol::io::npy::write_array;
use printvol::io::png::{Rgb8, write_png};
use printvol::materials::Materials;
use printvol::metrics::color::{delta_e2000_linear_rgb, linear_to_srgb};
use printvol::metrics::report::MetricsRecord;
use printvol::metrics::stats::GroupMetrics;
use printvol::repnet::train::TrainingDone;
use printvol::transport::{RenderReport, RenderSettings, RenderSidecar};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

const COMPARE: &str = env!("CARGO_BIN_EXE_compare");
const REPORT: &str = env!("CARGO_BIN_EXE_report");
const N: usize = 200;

fn positions(seed: i32) -> Vec<i32> {
    (0..N as i32).flat_map(|i| [i / 20, seed + i % 20, 3]).collect()
}

/// One config's folder: appearance, positions, log.json with `stages` (name, seconds).
fn write_config(dir: &Path, c: &str, appearance: &[f32], pos: &[i32], quality: &str, stages: &[(&str, f64)]) {
    let d = dir.join(format!("config-{c}"));
    std::fs::create_dir_all(&d).unwrap();
    write_array(&d.join("appearance.npy"), &[appearance.len() / 3, 3], appearance).unwrap();
    write_array(&d.join("positions.npy"), &[pos.len() / 3, 3], pos).unwrap();
    let stages: Vec<Value> = stages
        .iter()
        .map(|(name, secs)| {
            // A peak memory that grows with the stage's time, so that the largest counted one is known.
            json!({"stage": name, "seconds": secs, "peak_mib": secs * 10.0, "command": format!("target/release/{name} --fake {c}")})
        })
        .collect();
    let log = json!({"volume": "data/volumes/fake.npy", "quality": quality, "stages": stages});
    std::fs::write(d.join("log.json"), log.to_string()).unwrap();
}

/// The truth, D (truth + noise) with its standard errors, per value.
struct Synthetic {
    truth: Vec<f64>,
    d: Vec<f32>,
    stderr: Vec<f32>,
}

fn synthetic(seed: u64) -> Synthetic {
    let mut rng = common::SplitMix(seed);
    let truth: Vec<f64> = (0..3 * N).map(|_| 0.05 + 0.85 * rng.uniform()).collect();
    let stderr: Vec<f32> = (0..3 * N).map(|_| (0.01 + 0.02 * rng.uniform()) as f32).collect();
    let d: Vec<f32> = truth.iter().zip(&stderr).map(|(&t, &e)| (t + e as f64 * rng.normal()) as f32).collect();
    Synthetic { truth, d, stderr }
}

fn write_d(dir: &Path, syn: &Synthetic, pos: &[i32], spp: u32, seconds: f64) {
    write_config(dir, "d", &syn.d, pos, "full", &[("mc-render", seconds), ("eval-d", 1000.0)]);
    let d = dir.join("config-d");
    write_array(&d.join("appearance.stderr.npy"), &[N, 3], &syn.stderr).unwrap();
    write_array(&d.join("appearance.samples.npy"), &[N, 3], &vec![spp as i32; 3 * N]).unwrap();
    // mc-render's sidecar, through the one type its writer and compare share.
    let sidecar = RenderSidecar {
        tool: "mc-render".into(),
        volume: "data/volumes/fake.npy".into(),
        positions: "positions.npy".into(),
        faces: None,
        materials: Materials::source_description(None),
        settings: RenderSettings { spp, ..RenderSettings::default() },
        report: RenderReport { seconds: seconds - 0.5, ..RenderReport::default() },
        quantity: RenderSidecar::QUANTITY.into(),
        shard: None,
    };
    write_json(&d.join("appearance.json"), &sidecar).unwrap();
}

/// blur-pyramid's sidecar with the given time, through the one type its writer and compare share.
fn write_pyramid_sidecar(dir: &Path, seconds: f64) {
    let settings = PyramidSettings::new(Kernel::Gauss);
    let sidecar = PyramidSidecar {
        tool: "blur-pyramid".into(),
        volume: "data/volumes/fake.npy".into(),
        materials: Materials::source_description(None),
        volume_shape_zyx: [10, 40, 4],
        voxel_size_mm_xyz: [0.042, 0.085, 0.027],
        output: dir.join("pyramid-gauss.npy"),
        output_shape: [3, 9, 10, 40, 4, 2],
        axes: PyramidSidecar::AXES.map(String::from).to_vec(),
        pyramid: PyramidSummary {
            settings,
            levels: 9,
            level_sizes_voxels: vec![],
            labels_modelled: vec![],
            fields_filtered: 0,
        },
        seconds,
    };
    write_json(&dir.join("pyramid-gauss.json"), &sidecar).unwrap();
}

/// RMSE, sRGB RMSE and mean ΔE2000 of `p` against `r`, worked out here.
fn by_hand(r: &[f32], p: &[f32]) -> (f64, f64, f64) {
    let n = r.len() as f64;
    let mse = r.iter().zip(p).map(|(&a, &b)| (a as f64 - b as f64).powi(2)).sum::<f64>() / n;
    let mse_srgb = r
        .iter()
        .zip(p)
        .map(|(&a, &b)| (linear_to_srgb(a as f64) as f32 as f64 - linear_to_srgb(b as f64) as f32 as f64).powi(2))
        .sum::<f64>()
        / n;
    let rgb = |v: &[f32], i: usize| [v[3 * i] as f64, v[3 * i + 1] as f64, v[3 * i + 2] as f64];
    let de = (0..r.len() / 3).map(|i| delta_e2000_linear_rgb(rgb(r, i), rgb(p, i))).sum::<f64>() / (r.len() / 3) as f64;
    (mse.sqrt(), mse_srgb.sqrt(), de)
}

fn mean_sq(v: &[f32]) -> f64 {
    v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / v.len() as f64
}

fn close(what: &str, got: &Value, want: f64, tol: f64) {
    let g = got.as_f64().unwrap_or_else(|| panic!("{what}: not a number: {got}"));
    assert!((g - want).abs() <= tol, "{what}: got {g}, want {want} (± {tol})");
}

fn run_compare(dir: &Path, name: &str) -> (Value, String) {
    let prefix = dir.join("compare");
    let out = run_ok(COMPARE, &["--dir", s(dir), "--name", name, "-o", s(&prefix)]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let done = stderr.lines().filter_map(|l| serde_json::from_str::<Value>(l).ok()).find(|v| v["event"] == "done");
    assert!(done.is_some_and(|d| d["tool"] == "compare"), "no JSON done event on stderr:\n{stderr}");
    let json = serde_json::from_str(&std::fs::read_to_string(dir.join("compare.json")).unwrap()).unwrap();
    (json, std::fs::read_to_string(dir.join("compare.md")).unwrap())
}

/// All four configs and B tuned on a volume named `edge`, so the thesis's slab values apply.
struct Full {
    dir: PathBuf,
    syn: Synthetic,
    a: Vec<f32>,
    b: Vec<f32>,
    b_tuned: Vec<f32>,
    c: Vec<f32>,
}

const SPP: u32 = 64;
const T_D: f64 = 120.0;
const PYRAMID_S: f64 = 2.5;

fn build_full(root: &Path) -> Full {
    let dir = root.join("edge");
    let syn = synthetic(7);
    let pos = positions(0);
    // A: the truth + 0.05 on every value; B: ± 0.03; C: 0.9 × the truth.
    let a: Vec<f32> = syn.truth.iter().map(|&t| (t + 0.05) as f32).collect();
    let b: Vec<f32> =
        syn.truth.iter().enumerate().map(|(i, &t)| (t + if i % 2 == 0 { 0.03 } else { -0.03 }) as f32).collect();
    let c: Vec<f32> = syn.truth.iter().map(|&t| (0.9 * t) as f32).collect();
    // B tuned: the truth + 0.02 on every value (closer than B's ± 0.03).
    let b_tuned: Vec<f32> = syn.truth.iter().map(|&t| (t + 0.02) as f32).collect();
    write_config(&dir, "a", &a, &pos, "full", &[("stencils", 1.5), ("rpnn", 2.5), ("eval-a", 50.0)]);
    write_config(&dir, "b", &b, &pos, "full", &[("stencils", 1.0), ("rpnn", 2.0)]);
    write_config(&dir, "b-tuned", &b_tuned, &pos, "full", &[("stencils", 1.0), ("rpnn", 2.25), ("eval-b", 7.0)]);
    write_config(
        &dir,
        "c",
        &c,
        &pos,
        "draft",
        &[
            ("repnet-0", 10.0),
            ("repnet-1", 11.0),
            ("repnet-2", 12.0),
            ("stencils", 1.0),
            ("rpnn", 2.0),
            ("eval-repnet", 9.0),
        ],
    );
    write_d(&dir, &syn, &pos, SPP, T_D);
    write_pyramid_sidecar(&dir, PYRAMID_S);
    let cdir = dir.join("config-c");
    // train-repnet's last line, through the one type its writer and compare share.
    let done = |epochs: f64, seconds: f64| {
        serde_json::to_string(&TrainingDone {
            event: TrainingDone::EVENT.into(),
            steps: 1,
            samples: 1,
            epochs,
            seconds,
            samples_per_s: 1.0,
            loss: 0.1,
            psnr: vec![Some(30.0); 9],
            psnr_per_sample: vec![40.0; 9],
            nrmse: vec![0.01; 9],
            region_nrmse: None,
        })
        .unwrap()
    };
    for ch in 0..3 {
        let rdir = cdir.join("repnet").join(ch.to_string());
        std::fs::create_dir_all(&rdir).unwrap();
        // An earlier run's done, the last run's progress and done, then a line cut short.
        let log = format!(
            "{}\n{}\n{}\n{}\n{{\"event\":\"pro",
            done(1.0, 1.0),
            json!({"event": "start", "epochs": 100}),
            json!({"event": "progress", "epoch": 3.0}),
            done(12.5 + ch as f64, 10.0 + ch as f64),
        );
        std::fs::write(rdir.join("log.jsonl"), log).unwrap();
    }
    // The metrics tool's record, through the one type its writer and compare share.
    let group = |rmse: f64, nrmse: f64| GroupMetrics {
        elements: 100,
        rmse,
        rmse_srgb: None,
        nrmse: Some(nrmse),
        psnr: None,
        psnr_srgb: None,
        mape: None,
        zero_reference: 0,
        mean_error: None,
    };
    let representation = MetricsRecord {
        reference: "gauss_stencils.npy".into(),
        prediction: "repnet-stencils_stencils.npy".into(),
        kind: "stencils".into(),
        shape: vec![N, 3, 9, 9, 3, 6, 2],
        axes: vec![],
        excluded_empty: None,
        reference_max: Some(10.0),
        psnr_range: None,
        psnr_range_source: "the reference maximum".into(),
        overall: group(0.5, 0.123),
        de2000: None,
        flip: None,
        per_channel: [("R", 0.11), ("G", 0.12), ("B", 0.14)].map(|(c, n)| (c.to_string(), group(0.1, n))).into(),
        per_level: (0..9).map(|l| (l.to_string(), group(0.1, 0.01 * (l + 1) as f64))).collect(),
        per_coefficient: Default::default(),
    };
    write_json(&cdir.join("representation.json"), &representation).unwrap();
    Full { dir, syn, a, b, b_tuned, c }
}

#[test]
fn all_four_configs_against_numbers_worked_out_here() {
    let tmp = tempfile::tempdir().unwrap();
    let f = build_full(tmp.path());
    let (j, md) = run_compare(&f.dir, "edge");
    let syn = &f.syn;

    // B tuned ran and is listed in order; C tuned did not and, being optional, is not "not run".
    assert_eq!(j["ran"], json!(["a", "b", "b-tuned", "c", "d"]));
    assert_eq!(j["not_run"], json!([]));
    assert_eq!(j["surface_voxels"], json!(N));
    assert_eq!(j["configs"]["c-tuned"], Value::Null);
    for key in ["c-tuned_vs_d", "c-tuned_vs_c"] {
        assert_eq!(j["pairs"][key], Value::Null, "{key}");
    }

    // Every pair, against the hand computation (same f32 inputs, f64 sums: only rounding differs).
    let arrays = [("a", &f.a), ("b", &f.b), ("b-tuned", &f.b_tuned), ("c", &f.c), ("d", &syn.d)];
    let get = |k: &str| arrays.iter().find(|(n, _)| *n == k).unwrap().1;
    for key in ["a_vs_d", "b_vs_d", "b-tuned_vs_d", "c_vs_d", "b_vs_a", "c_vs_a", "c_vs_b", "b-tuned_vs_b"] {
        let (p, r) = key.split_once("_vs_").unwrap();
        let (rmse, rmse_srgb, de) = by_hand(get(r), get(p));
        let m = &j["pairs"][key];
        close(&format!("{key} rmse"), &m["rmse"], rmse, 1e-9);
        close(&format!("{key} rmse_srgb"), &m["rmse_srgb"], rmse_srgb, 1e-6);
        close(&format!("{key} psnr"), &m["psnr"], -20.0 * rmse.log10(), 1e-6);
        close(&format!("{key} de2000_mean"), &m["de2000_mean"], de, 1e-6);
        assert!(m["de2000_max"].as_f64().unwrap() >= de);
        for c in 0..3 {
            let (pv, rv) = (get(p), get(r));
            let bias =
                (c..pv.len()).step_by(3).map(|i| pv[i] as f64 - rv[i] as f64).sum::<f64>() * 3.0 / pv.len() as f64;
            close(&format!("{key} mean_error {c}"), &m["mean_error"][c], bias, 1e-9);
        }
    }
    // C − A = −0.1·t − 0.05 < 0 everywhere: C is darker.
    assert!(j["pairs"]["c_vs_a"]["mean_error"].as_array().unwrap().iter().all(|e| e.as_f64().unwrap() < -0.05));
    // B vs A and C vs A by construction: |B − A| is 0.02 or 0.08 alternately, C − A = −0.1·t − 0.05.
    let b_vs_a = ((0.02f64.powi(2) + 0.08f64.powi(2)) / 2.0).sqrt();
    close("b_vs_a by construction", &j["pairs"]["b_vs_a"]["rmse"], b_vs_a, 1e-6);
    let c_vs_a = (syn.truth.iter().map(|t| (0.1 * t + 0.05).powi(2)).sum::<f64>() / (3 * N) as f64).sqrt();
    close("c_vs_a by construction", &j["pairs"]["c_vs_a"]["rmse"], c_vs_a, 1e-6);
    // B tuned − B is −0.01 or +0.05 alternately.
    let bt_vs_b = ((0.01f64.powi(2) + 0.05f64.powi(2)) / 2.0).sqrt();
    close("b-tuned_vs_b by construction", &j["pairs"]["b-tuned_vs_b"]["rmse"], bt_vs_b, 1e-6);
    assert_eq!(j["pairs"]["b-tuned_vs_b"]["prediction"], "b-tuned");

    // Table 5.10's pair for a slab is C vs A, next to the thesis's 0.190.
    let t10 = &j["table_5_10"];
    assert_eq!((t10["pair"].as_str(), t10["thesis_volume"].as_str()), (Some("c_vs_a"), Some("edge")));
    close("table 5.10 ours", &t10["rmse"], c_vs_a, 1e-6);
    close("table 5.10 thesis", &t10["thesis_rmse"], 0.190, 1e-12);

    // Table 5.9 from representation.json, with the last finished training of each channel.
    let t9 = &j["table_5_9"];
    close("nrmse", &t9["nrmse"], 0.123, 1e-12);
    close("nrmse G", &t9["per_channel"]["G"], 0.12, 1e-12);
    close("nrmse level 8", &t9["per_level"]["8"], 0.09, 1e-12);
    close("thesis nrmse", &t9["thesis_nrmse"], 0.141, 1e-12);
    assert_eq!(t9["thesis_epochs"], json!(15));
    let repnet = j["configs"]["c"]["repnet"].as_array().unwrap();
    for (ch, r) in repnet.iter().enumerate() {
        close("repnet epochs", &r["epochs"], 12.5 + ch as f64, 1e-12);
        close("repnet seconds", &r["seconds"], 10.0 + ch as f64, 1e-12);
    }

    // Times: stages without eval…, the pyramid added to C (B builds its compact one in its stage).
    let speed = j["speed"].as_array().unwrap();
    let row = |c: &str| speed.iter().find(|r| r["config"] == c).unwrap();
    let times = [("a", 4.0), ("b", 3.0), ("b-tuned", 3.25), ("c", 36.0 + PYRAMID_S), ("d", T_D)];
    for (c, t) in times {
        close(&format!("{c} seconds"), &row(c)["seconds"], t, 1e-9);
    }
    close("c pyramid", &j["configs"]["c"]["pyramid_seconds"], PYRAMID_S, 1e-12);
    assert_eq!(j["configs"]["b"]["pyramid_seconds"], Value::Null);
    assert_eq!(j["configs"]["b-tuned"]["pyramid_seconds"], Value::Null);
    close("b-tuned stage seconds", &j["configs"]["b-tuned"]["stage_seconds"], 3.25, 1e-12);
    assert_eq!(j["configs"]["b-tuned"]["repnet"], Value::Null);
    // Every config has a speed row, the tuned variant that did not run with ran: false.
    assert_eq!(speed.len(), 6);
    assert_eq!(row("c-tuned")["ran"], false);
    assert_eq!(row("c-tuned")["seconds"], Value::Null);
    assert_eq!(j["configs"]["a"]["pyramid_seconds"], Value::Null);
    assert_eq!(j["configs"]["c"]["quality"], "draft");
    assert_eq!(j["configs"]["a"]["stages"][2]["counted"], false);
    // Peak memory: the largest of the counted stages (D's eval stage, 1000 s, is left out).
    let d_render_s = j["configs"]["d"]["stages"][0]["seconds"].as_f64().unwrap();
    close("d peak memory", &row("d")["peak_mib"], 10.0 * d_render_s, 1e-9);
    assert!(md.contains("peak memory (MiB)"), "compare.md has no peak memory column");
    close("d spp", &j["configs"]["d"]["spp"], SPP as f64, 0.0);

    // Speed against error from the formulas: e_true, n_eq, D's time at equal error, speed-up.
    let noise_sq = mean_sq(&syn.stderr);
    close("noise rmse", &row("d")["noise_rmse"], noise_sq.sqrt(), 1e-9);
    for (c, arr, t) in
        [("a", &f.a, 4.0), ("b", &f.b, 3.0), ("b-tuned", &f.b_tuned, 3.25), ("c", &f.c, 36.0 + PYRAMID_S)]
    {
        let (rmse, _, de) = by_hand(&syn.d, arr);
        let e_true = (rmse * rmse - noise_sq).max(0.0).sqrt();
        let n_eq = SPP as f64 * noise_sq / (e_true * e_true);
        let r = row(c);
        close(&format!("{c} rmse_vs_d"), &r["rmse_vs_d"], rmse, 1e-9);
        close(&format!("{c} de2000 vs d"), &r["de2000_mean_vs_d"], de, 1e-6);
        close(&format!("{c} e_true"), &r["e_true"], e_true, 1e-8);
        close(&format!("{c} n_eq"), &r["equal_error"]["spp"], n_eq, 1e-6 * n_eq);
        close(&format!("{c} mc time"), &r["equal_error"]["seconds"], T_D * n_eq / SPP as f64, 1e-6 * n_eq);
        close(&format!("{c} speed-up"), &r["equal_error"]["speedup"], T_D * n_eq / SPP as f64 / t, 1e-6 * n_eq);
        assert_eq!(r["equal_error"]["status"], if n_eq < 1.0 { "below_one_spp" } else { "ok" });
    }
    // The estimator recovers the noise-free error: A is 0.05 off the truth on every value and B
    // 0.03, C 10 % of it; against D (noise RMSE ~0.02) their raw RMSEs are 0.054, 0.036 and 0.056.
    // Over 600 values the estimate scatters by about 0.001 (A) and 0.0017 (B) from sampling.
    let a_true = row("a")["e_true"].as_f64().unwrap();
    assert!((a_true - 0.05).abs() < 0.002, "e_true of A is {a_true}, the truth is 0.05 off");
    let b_true = row("b")["e_true"].as_f64().unwrap();
    assert!((b_true - 0.03).abs() < 0.004, "e_true of B is {b_true}, the truth is 0.03 off");
    let c_true = (syn.truth.iter().map(|t| (0.1 * t).powi(2)).sum::<f64>() / (3 * N) as f64).sqrt();
    close("e_true of C against its error by construction", &row("c")["e_true"], c_true, 0.003);
    let bt_true = row("b-tuned")["e_true"].as_f64().unwrap();
    assert!((bt_true - 0.02).abs() < 0.004, "e_true of B tuned is {bt_true}, the truth is 0.02 off");
    // The raw RMSE against D is inflated by D's noise.
    assert!(row("b")["rmse_vs_d"].as_f64().unwrap() > b_true + 0.003);

    // The markdown has the tables and the thesis's numbers.
    for needle in [
        "Table 5.9",
        "Table 5.10",
        "Speed against error",
        "0.1410 (15 epochs)",
        "0.1900",
        "| C vs A |",
        "eval-a",
        "a measurement, not counted",
        "draft",
        "64 spp",
        "Gaussian pyramid's 2.5 s",
        "C includes the Gaussian pyramid's 2.5 s",
        "independent",
        "- B tuned: Gaussian-blurred grid → stencils → RPNN fine-tuned on Gaussian stencils",
        "- **B tuned**: quality `full`",
    ] {
        assert!(md.contains(needle), "compare.md lacks {needle:?}:\n{md}");
    }
    // B tuned's rows hold its numbers; C tuned, which did not run, has no rows at all.
    let bt_d = &j["pairs"]["b-tuned_vs_d"];
    let pair_row = format!("| B tuned vs D | {} |", printvol::evaluation::comparison::num(bt_d["rmse"].as_f64()));
    assert!(md.contains(&pair_row), "compare.md lacks {pair_row:?}:\n{md}");
    assert!(md.contains("| B tuned vs B | "), "{md}");
    let speed_row = format!(
        "| B tuned | {:.1} | {} | {} |",
        3.25,
        printvol::evaluation::comparison::mib(row("b-tuned")["peak_mib"].as_f64()),
        num_of(&row("b-tuned")["rmse_vs_d"])
    );
    assert!(md.contains(&speed_row), "compare.md lacks {speed_row:?}:\n{md}");
    assert!(!md.contains("C tuned"), "C tuned did not run, yet compare.md has it:\n{md}");
    assert!(!md.contains("Not run"), "{md}");
}

fn num_of(v: &Value) -> String {
    printvol::evaluation::comparison::num(v.as_f64())
}

#[test]
fn c_tuned_reuses_c_and_counts_its_stages() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("checker");
    let syn = synthetic(5);
    let pos = positions(2);
    // C: 0.9 × the truth; C tuned: 0.95 × the truth; its log lists C's repnet and stencil stages.
    let c: Vec<f32> = syn.truth.iter().map(|&t| (0.9 * t) as f32).collect();
    let ct: Vec<f32> = syn.truth.iter().map(|&t| (0.95 * t) as f32).collect();
    let c_stages = [("repnet-0", 4.0), ("repnet-1", 5.0), ("repnet-2", 6.0), ("stencils", 1.0)];
    let mut c_log = c_stages.to_vec();
    c_log.extend([("rpnn", 2.0), ("eval-repnet", 3.0)]);
    let mut ct_log = c_stages.to_vec();
    ct_log.extend([("rpnn", 2.5), ("eval-c-tuned", 30.0)]);
    write_config(&dir, "c", &c, &pos, "draft", &c_log);
    write_config(&dir, "c-tuned", &ct, &pos, "draft", &ct_log);
    write_d(&dir, &syn, &pos, 16, 20.0);
    write_pyramid_sidecar(&dir, 1.5);
    let (j, md) = run_compare(&dir, "checker");

    assert_eq!(j["ran"], json!(["c", "c-tuned", "d"]));
    assert_eq!(j["not_run"], json!(["a", "b"]));
    let speed = j["speed"].as_array().unwrap();
    let row = |c: &str| speed.iter().find(|r| r["config"] == c).unwrap();
    close("c seconds", &row("c")["seconds"], 18.0 + 1.5, 1e-9);
    close("c-tuned seconds", &row("c-tuned")["seconds"], 18.5 + 1.5, 1e-9);
    assert_eq!(row("b-tuned")["ran"], false);
    for (key, p, r) in [("c-tuned_vs_d", &ct, &syn.d), ("c-tuned_vs_c", &ct, &c)] {
        let (rmse, _, de) = by_hand(r, p);
        close(&format!("{key} rmse"), &j["pairs"][key]["rmse"], rmse, 1e-9);
        close(&format!("{key} de2000_mean"), &j["pairs"][key]["de2000_mean"], de, 1e-6);
    }
    let c_vs_ct = (syn.truth.iter().map(|t| (0.05 * t).powi(2)).sum::<f64>() / (3 * N) as f64).sqrt();
    close("c-tuned_vs_c by construction", &j["pairs"]["c-tuned_vs_c"]["rmse"], c_vs_ct, 1e-6);
    // Table 5.9 stays C's: no representation.json in config-c, and none wanted of C tuned.
    assert_eq!(j["table_5_9"], Value::Null);
    let notes: Vec<&str> = j["notes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert!(notes.iter().any(|n| n.contains("config-c/representation.json")), "{notes:?}");
    assert!(!notes.iter().any(|n| n.contains("config-c-tuned/repnet")), "{notes:?}");
    assert_eq!(j["configs"]["c-tuned"]["repnet"], Value::Null);
    assert!(md.contains("| C tuned vs C | "), "{md}");
    assert!(md.contains("Not run: A, B."), "{md}");
    assert!(!md.contains("B tuned"), "{md}");
}

#[test]
fn missing_config_is_not_run_and_the_guards_hold() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sphere5mm9");
    let syn = synthetic(11);
    let pos = positions(5);
    // A equal to D: its error is all D's noise. B far off with D at 4 spp: D needs < 1 spp.
    let b: Vec<f32> = syn.truth.iter().map(|&t| (t + 0.5) as f32).collect();
    write_config(&dir, "a", &syn.d, &pos, "full", &[("stencils", 1.0), ("rpnn", 1.0)]);
    write_config(&dir, "b", &b, &pos, "full", &[("stencils", 1.0), ("rpnn", 1.0)]);
    write_d(&dir, &syn, &pos, 4, 8.0);
    let (j, md) = run_compare(&dir, "sphere5mm9");

    assert_eq!(j["ran"], json!(["a", "b", "d"]));
    assert_eq!(j["not_run"], json!(["c"]));
    assert_eq!(j["configs"]["c"], Value::Null);
    for key in ["c_vs_d", "c_vs_a", "c_vs_b"] {
        assert_eq!(j["pairs"][key], Value::Null, "{key}");
    }
    assert_eq!(j["table_5_9"], Value::Null);
    // The complex volume's Table 5.10 pair is C vs D: ours not run, the thesis's 0.356 kept.
    assert_eq!(j["table_5_10"]["pair"], "c_vs_d");
    assert_eq!(j["table_5_10"]["rmse"], Value::Null);
    close("thesis 5.10", &j["table_5_10"]["thesis_rmse"], 0.356, 1e-12);
    let speed = j["speed"].as_array().unwrap();
    let row = |c: &str| speed.iter().find(|r| r["config"] == c).unwrap();
    assert_eq!(row("c")["ran"], false);
    assert_eq!(row("c")["seconds"], Value::Null);

    // A = D: RMSE 0, e_true 0, no cost.
    close("a rmse", &row("a")["rmse_vs_d"], 0.0, 0.0);
    close("a e_true", &row("a")["e_true"], 0.0, 0.0);
    assert_eq!(row("a")["equal_error"]["status"], "below_noise");
    assert_eq!(row("a")["equal_error"]["spp"], Value::Null);
    assert_eq!(row("a")["equal_error"]["speedup"], Value::Null);
    // B: n_eq = 4·mean(stderr²)/e_true² ≈ 0.0064 samples.
    let noise_sq = mean_sq(&syn.stderr);
    let (rmse, _, _) = by_hand(&syn.d, &b);
    let n_eq = 4.0 * noise_sq / (rmse * rmse - noise_sq);
    assert!(n_eq < 0.05);
    assert_eq!(row("b")["equal_error"]["status"], "below_one_spp");
    close("b n_eq", &row("b")["equal_error"]["spp"], n_eq, 1e-6 * n_eq);
    // The sidecar's spp; D's time from its stage (the eval stage left out).
    close("d spp", &row("d")["spp"], 4.0, 0.0);
    close("d seconds", &row("d")["seconds"], 8.0, 1e-12);

    assert!(md.contains("Not run: C"), "{md}");
    assert!(md.contains("| C vs D | not run"), "{md}");
    assert!(md.contains("below D's noise, not resolvable"), "{md}");
    assert!(md.contains("< 1 spp"), "{md}");
    assert!(md.contains("Complex volume") && md.contains("0.3560"), "{md}");
    // No tuned variant ran: compare.md has no rows, descriptions or settings of them.
    assert!(!md.to_lowercase().contains("tuned"), "compare.md mentions a tuned variant that did not run:\n{md}");
    assert_eq!(j["configs"]["b-tuned"], Value::Null);
    assert_eq!(j["pairs"]["b-tuned_vs_d"], Value::Null);
    // B ran without pyramid-gauss.json, which it does not need (C, which does, did not run).
    assert!(!j["notes"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().contains("pyramid-gauss.json")));
}

#[test]
fn no_config_fails_naming_the_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("empty-volume");
    std::fs::create_dir_all(dir.join("config-c")).unwrap();
    let prefix = dir.join("compare");
    assert_fails_cleanly(COMPARE, &["--dir", s(&dir), "-o", s(&prefix)], s(&dir), Some(&dir.join("compare.json")));
    assert!(!dir.join("compare.md").exists());
    let missing = tmp.path().join("nowhere");
    assert_fails_cleanly(COMPARE, &["--dir", s(&missing), "-o", s(&prefix)], s(&missing), None);
}

#[test]
fn mismatched_positions_fail_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("v");
    let syn = synthetic(3);
    write_config(&dir, "a", &syn.d, &positions(0), "full", &[("rpnn", 1.0)]);
    write_d(&dir, &syn, &positions(1), 16, 5.0);
    let prefix = dir.join("compare");
    let d_positions = dir.join("config-d/positions.npy");
    assert_fails_cleanly(
        COMPARE,
        &["--dir", s(&dir), "-o", s(&prefix)],
        s(&d_positions),
        Some(&dir.join("compare.json")),
    );
    let out = run_tool(COMPARE, &["--dir", s(&dir), "-o", s(&prefix)]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("row 0"));
    assert!(!dir.join("compare.md").exists());

    // Different numbers of rows.
    write_d(&dir, &syn, &positions(0), 16, 5.0);
    let short = &positions(0)[..3 * (N - 1)];
    write_config(&dir, "b", &syn.d[..3 * (N - 1)], short, "full", &[("rpnn", 1.0)]);
    assert_fails_cleanly(
        COMPARE,
        &["--dir", s(&dir), "-o", s(&prefix)],
        "config-b/positions.npy",
        Some(&dir.join("compare.json")),
    );
}

#[test]
fn report_over_two_volumes_one_not_run() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let f = build_full(&out);
    run_compare(&f.dir, "edge");
    let png = Rgb8::new(4, 3, [200, 10, 30]);
    write_png(&f.dir.join("compare.png"), &png).unwrap();
    let images = tmp.path().join("docs/report");
    let report = tmp.path().join("REPORT.md");
    let res =
        run_ok(REPORT, &["--out", s(&out), "--volumes", "edge,checker", "--images-dir", s(&images), "-o", s(&report)]);
    assert!(String::from_utf8_lossy(&res.stderr).contains("\"event\":\"done\""));
    let md = std::fs::read_to_string(&report).unwrap();
    let copied = images.join("edge-compare.png");
    assert_eq!(std::fs::read(&copied).unwrap(), std::fs::read(f.dir.join("compare.png")).unwrap());
    assert!(md.contains("](docs/report/edge-compare.png)"), "no relative image link:\n{md}");

    let j: Value = serde_json::from_str(&std::fs::read_to_string(f.dir.join("compare.json")).unwrap()).unwrap();
    let ours_5_10 = printvol::evaluation::comparison::num(j["table_5_10"]["rmse"].as_f64());
    let cpu = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|c| {
        c.lines().find(|l| l.starts_with("model name")).map(|l| l.split_once(':').unwrap().1.trim().to_string())
    });
    let mut needles = vec![
        "`edge`".to_string(),
        "`checker`".into(),
        "not run: `checker`".into(),
        "| `checker` | not run |".into(),
        "Table 5.9".into(),
        "0.1230".into(),
        "0.1410".into(),
        "0.1900".into(),
        format!("| `edge` | C vs A | {ours_5_10} |"),
        "12.50, 13.50, 14.50".into(),
        "Speed against error".into(),
        "| `edge` | D (64 spp) |".into(),
        "| `edge` | B tuned |".into(),
        "B tuned vs D".into(),
        "- **B tuned**: Gaussian-blurred grid → stencils → RPNN fine-tuned on Gaussian stencils".into(),
        "## Fine-tuning (thesis §6)".into(),
    ];
    // The fine-tuning table: B beside B tuned, against D, from compare.json's pairs.
    let pair = |k: &str, m: &str| printvol::evaluation::comparison::num(j["pairs"][k][m].as_f64());
    needles.push(format!(
        "| `edge` | B → B tuned | {} | {} | {} | {} | {} |",
        pair("b_vs_d", "rmse"),
        pair("b-tuned_vs_d", "rmse"),
        pair("b_vs_d", "de2000_mean"),
        pair("b-tuned_vs_d", "de2000_mean"),
        pair("b-tuned_vs_b", "rmse")
    ));
    needles.extend(cpu);
    for needle in &needles {
        assert!(md.contains(needle.as_str()), "REPORT.md lacks {needle:?}:\n{md}");
    }
    // C tuned ran nowhere: no rows, columns or descriptions of it; checker has no fine-tuning row.
    for absent in ["C tuned vs", "| `edge` | C tuned", "**C tuned**", "C → C tuned", "| `checker` | B → B tuned"] {
        assert!(!md.contains(absent), "REPORT.md has {absent:?}:\n{md}");
    }

    // Without any tuned variant, REPORT.md has none of their rows and says so in one line.
    std::fs::remove_dir_all(f.dir.join("config-b-tuned")).unwrap();
    run_compare(&f.dir, "edge");
    run_ok(REPORT, &["--out", s(&out), "--volumes", "edge,checker", "--images-dir", s(&images), "-o", s(&report)]);
    let md = std::fs::read_to_string(&report).unwrap();
    assert!(md.contains("## Fine-tuning (thesis §6)\n\nNo volume has run a fine-tuned variant"), "{md}");
    assert!(!md.contains("B tuned") && !md.contains("C tuned") && !md.contains("tuned variants include"), "{md}");
}

#[test]
fn report_with_no_comparison_fails_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    std::fs::create_dir_all(out.join("edge")).unwrap();
    let report = tmp.path().join("REPORT.md");
    let images = tmp.path().join("img");
    assert_fails_cleanly(
        REPORT,
        &["--out", s(&out), "--volumes", "edge,checker", "--images-dir", s(&images), "-o", s(&report)],
        "compare.json",
        Some(&report),
    );
}

#[test]
fn help() {
    for exe in [COMPARE, REPORT] {
        let out = run_ok(exe, &["--help"]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("Usage") && text.contains("--output"), "{text}");
    }
}
