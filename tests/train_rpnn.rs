mod common;

// `train-rpnn` (issue 6 item 4): on a tiny synthetic training set made here with
// make-training-set, training lowers the loss, the written model loads and rpnn-predict runs on
// it, --seed reproduces the weights exactly, and bad input fails cleanly with no output.

use common::{assert_fails_cleanly, run_ok, s};
use printvol::rpnn;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const EXE: &str = env!("CARGO_BIN_EXE_train-rpnn");
const MAKE_SET: &str = env!("CARGO_BIN_EXE_make-training-set");
const QUERY: &str = env!("CARGO_BIN_EXE_query-stencils");
const PREDICT: &str = env!("CARGO_BIN_EXE_rpnn-predict");

/// Two volumes × 16 surface voxels at 8 spp, made once for this file.
fn set() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().to_str().unwrap();
        run_ok(MAKE_SET, &["--count", "2", "--samples-per-volume", "16", "--spp", "8", "--quiet", "-o", out]);
        dir
    })
    .path()
}

/// Trains on the tiny set with small batches; returns the model folder.
fn train(out: &Path, seed: &str, epochs: &str) -> PathBuf {
    run_ok(
        EXE,
        &["--data", s(set()), "--epochs", epochs, "--batch-size", "8", "--seed", seed, "--quiet", "-o", s(out)],
    );
    out.to_path_buf()
}

fn log_lines(model: &Path) -> Vec<Value> {
    std::fs::read_to_string(model.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn training_lowers_the_loss_and_writes_a_usable_model() {
    let tmp = tempfile::tempdir().unwrap();
    let model = train(&tmp.path().join("m"), "1", "4");
    let lines = log_lines(&model);
    assert_eq!(lines.first().unwrap()["event"], "start");
    assert_eq!(lines.last().unwrap()["event"], "done");
    let epochs: Vec<&Value> = lines.iter().filter(|l| l["event"] == "epoch").collect();
    assert_eq!(epochs.len(), 4);
    let rmse: Vec<f64> = epochs.iter().map(|e| e["train_rmse"].as_f64().unwrap()).collect();
    assert!(rmse[3] < rmse[0], "training RMSE did not fall: {rmse:?}");
    for e in &epochs {
        assert!(e["samples_per_s"].as_f64().unwrap() > 0.0);
        assert!(e["validation_rmse"].as_f64().is_some(), "one of the two volumes validates");
    }
    // The split: one volume each, 16 voxels × 3 channels.
    let data = &lines[0]["data"];
    assert_eq!(data["train_samples"], 48);
    assert_eq!(data["validation_samples"], 48);

    let (net, config) = rpnn::load_model(&model).unwrap();
    assert!(config.trained);
    assert_eq!(net.parameter_count(), rpnn::PARAMETERS);
    assert!(config.extra["validation_rmse"].as_f64().is_some());
    assert_eq!(config.extra["training"]["options"]["batch_size"], 8);
    assert!(model.join("checkpoint").join(rpnn::CONFIG_FILE).is_file());

    // rpnn-predict on the box stencils of one training volume.
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(set().join("manifest.json")).unwrap()).unwrap();
    let item = &manifest["items"][0];
    let volume = set().join(item["volume"].as_str().unwrap());
    let positions = set().join(item["positions"].as_str().unwrap());
    let prefix = tmp.path().join("st");
    run_ok(
        QUERY,
        &["--source", "box", "--volume", s(&volume), "--positions", s(&positions), "--quiet", "-o", s(&prefix)],
    );
    let out = tmp.path().join("pred.npy");
    run_ok(PREDICT, &["--model", s(&model), "--stencils", s(&prefix), "--quiet", "-o", s(&out)]);
    let pred = printvol::io::npy::read_array::<f32>(&out).unwrap();
    assert_eq!(pred.shape, vec![16, 3]);
    assert!(pred.data.iter().all(|v| v.is_finite() && *v >= 0.0));
}

#[test]
fn the_seed_reproduces_the_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let a = train(&tmp.path().join("a"), "5", "2");
    let b = train(&tmp.path().join("b"), "5", "2");
    let c = train(&tmp.path().join("c"), "6", "2");
    let weights = |m: &Path| std::fs::read(m.join(rpnn::WEIGHTS_FILE)).unwrap();
    assert_eq!(weights(&a), weights(&b), "the same seed gave different weights");
    assert_ne!(weights(&a), weights(&c), "different seeds gave the same weights");
    let rmse = |m: &Path| log_lines(m).iter().map(|l| l["validation_rmse"].clone()).collect::<Vec<_>>();
    assert_eq!(rmse(&a), rmse(&b));
}

#[test]
fn bad_input_fails_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("model");
    let missing = tmp.path().join("nowhere");
    assert_fails_cleanly(EXE, &["--data", s(&missing), "--epochs", "1", "-o", s(&out)], "nowhere", Some(&out));

    // A manifest whose appearance file is missing.
    let broken = tmp.path().join("broken");
    std::fs::create_dir_all(broken.join("volumes")).unwrap();
    for entry in walk(set()) {
        let rel = entry.strip_prefix(set()).unwrap();
        std::fs::copy(&entry, broken.join(rel)).unwrap();
    }
    let manifest: Value =
        serde_json::from_str(&std::fs::read_to_string(broken.join("manifest.json")).unwrap()).unwrap();
    let gone = manifest["items"][1]["appearance"].as_str().unwrap().to_string();
    std::fs::remove_file(broken.join(&gone)).unwrap();
    assert_fails_cleanly(EXE, &["--data", s(&broken), "--epochs", "1", "-o", s(&out)], &gone, Some(&out));

    // A manifest that is not JSON.
    std::fs::write(broken.join("manifest.json"), "{not json").unwrap();
    assert_fails_cleanly(EXE, &["--data", s(&broken), "--epochs", "1", "-o", s(&out)], "manifest.json", Some(&out));

    // Bad settings.
    assert_fails_cleanly(
        EXE,
        &["--data", s(set()), "--validation-fraction", "1", "-o", s(&out)],
        "--validation-fraction",
        Some(&out),
    );
    assert_fails_cleanly(EXE, &["--data", s(set()), "--epochs", "0", "-o", s(&out)], "--epochs", Some(&out));

    // A volume whose labels the materials file does not have: the error names the volume.
    let relabelled = tmp.path().join("relabelled");
    std::fs::create_dir_all(relabelled.join("volumes")).unwrap();
    for entry in walk(set()) {
        std::fs::copy(&entry, relabelled.join(entry.strip_prefix(set()).unwrap())).unwrap();
    }
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(set().join("manifest.json")).unwrap()).unwrap();
    let volume = relabelled.join(manifest["items"][0]["volume"].as_str().unwrap());
    let mut v = printvol::volume::Volume::load(&volume).unwrap();
    let at = v.labels.iter().position(|&l| l != 0).unwrap();
    v.labels[at] = 9;
    v.save(&volume, None).unwrap();
    assert_fails_cleanly(
        EXE,
        &["--data", s(&relabelled), "--epochs", "1", "-o", s(&out)],
        "train-00000.npy",
        Some(&out),
    );
}

/// A memory budget smaller than the set's stencil sources: each epoch goes through windows of
/// volumes that fit (here one volume each), rebuilding the sources it drops, and the run is still
/// reproducible; the log reports the windows, the sources built and the peak memory.
#[test]
fn a_small_memory_budget_trains_window_by_window() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |out: &Path| {
        run_ok(
            EXE,
            &[
                "--data",
                s(set()),
                "--validation-fraction",
                "0",
                "--epochs",
                "2",
                "--batch-size",
                "8",
                "--memory-budget-mib",
                "1",
                "--quiet",
                "-o",
                s(out),
            ],
        );
    };
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    run(&a);
    run(&b);
    let lines = log_lines(&a);
    let sources_mb = lines[0]["data"]["stencil_sources_mb"].as_f64().unwrap();
    assert!(sources_mb > 1.0, "the tiny set's sources ({sources_mb} MB) should exceed the 1 MiB budget");
    for e in lines.iter().filter(|l| l["event"] == "epoch") {
        assert_eq!(e["windows"], 2, "one window per volume: {e}");
        assert!(e["sources_built"].as_u64().unwrap() >= 1, "{e}");
        assert!(e["peak_rss_mib"].as_f64().unwrap() > 0.0);
    }
    let weights = |m: &Path| std::fs::read(m.join(rpnn::WEIGHTS_FILE)).unwrap();
    assert!(weights(&a) == weights(&b), "windowed training is not reproducible");
}

/// `--order voxels`: a batch's samples are gathered with one stencil fill per voxel, and every row
/// is still the stencil query-stencils' box source gives for its (voxel, channel), whatever the
/// order; the run with that order is reproducible and records it, and a resume cannot change it.
#[test]
fn voxel_order_gathers_the_same_stencils_and_is_kept_on_resume() {
    use printvol::rpnn::INPUTS;
    use printvol::rpnn::dataset::{Dataset, SourceCache, StencilInput};
    let data = Dataset::load(&[set().to_path_buf()], None, &StencilInput::Box, &mut |_, _| {}).unwrap();
    let full: Vec<f32> = (0..data.volumes.len()).flat_map(|v| data.volume_stencils(v).unwrap()).collect();
    let mut cache = SourceCache::new(&data, usize::MAX);
    cache.hold(&(0..data.volumes.len()).collect::<Vec<_>>()).unwrap();
    let n = data.voxels() as u32;
    // Runs of one voxel (its channels in any order, some repeated), then single samples.
    let mut samples: Vec<u32> = Vec::new();
    for v in (0..n).rev() {
        samples.extend([3 * v + 2, 3 * v, 3 * v + 2]);
    }
    samples.extend((0..3 * n).step_by(4));
    let mut x = vec![f32::NAN; samples.len() * INPUTS];
    cache.gather(&samples, &mut x);
    for (row, &sample) in x.chunks_exact(INPUTS).zip(&samples) {
        let at = sample as usize * INPUTS;
        assert!(row == &full[at..at + INPUTS], "sample {sample}: gathered row differs from the voxel's stencil");
    }

    let tmp = tempfile::tempdir().unwrap();
    let run = |out: &Path, epochs: &str| {
        let args = ["--data", s(set()), "--order", "voxels", "--epochs", epochs, "--batch-size", "8", "--seed", "4"];
        run_ok(EXE, &[&args[..], &["--quiet", "-o", s(out)]].concat());
    };
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    run(&a, "2");
    run(&b, "2");
    let weights = |m: &Path| std::fs::read(m.join(rpnn::WEIGHTS_FILE)).unwrap();
    assert!(weights(&a) == weights(&b), "training in voxel order is not reproducible");
    let samples_order = tmp.path().join("samples");
    run_ok(
        EXE,
        &["--data", s(set()), "--epochs", "2", "--batch-size", "8", "--seed", "4", "--quiet", "-o", s(&samples_order)],
    );
    assert!(weights(&a) != weights(&samples_order), "the order should change the weights");
    assert_eq!(log_lines(&a)[0]["options"]["order"], "voxels", "{}", log_lines(&a)[0]);
    assert_fails_cleanly(
        EXE,
        &["--data", s(set()), "--resume", s(&a), "--epochs", "3", "--order", "samples"],
        "options.order",
        None,
    );
}

/// `--resume` (issue 11 item 2): 2 epochs then 2 more give bit for bit the weights, optimiser
/// state and best model of 4 epochs in one run, with the cosine schedule and the sRGB loss; a
/// resume on other data, with other settings or of a folder that is no training run is refused.
#[test]
fn two_plus_two_epochs_equal_four() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let common = ["--batch-size", "8", "--seed", "3", "--cosine-epochs", "4", "--loss", "srgb", "--quiet"];
    let run = |extra: &[&str]| {
        let mut args = vec!["--data", s(set())];
        args.extend_from_slice(&common);
        args.extend_from_slice(extra);
        run_ok(EXE, &args);
    };
    let one = t.join("one");
    run(&["--epochs", "4", "-o", s(&one)]);
    let split = t.join("split");
    run(&["--epochs", "2", "-o", s(&split)]);
    run_ok(EXE, &["--data", s(set()), "--resume", s(&split), "--epochs", "4", "--quiet"]);
    let bytes = |p: PathBuf| std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    for file in ["checkpoint/weights.safetensors", "checkpoint/optimiser.safetensors", "weights.safetensors"] {
        assert!(bytes(one.join(file)) == bytes(split.join(file)), "{file} differs between 4 and 2 + 2 epochs");
    }
    let epochs = |m: &Path| log_lines(m).into_iter().filter(|l| l["event"] == "epoch").collect::<Vec<_>>();
    let (a, b) = (epochs(&one), epochs(&split));
    assert_eq!(b.len(), 4, "the resumed log appends");
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x["epoch"], y["epoch"]);
        assert_eq!(x["validation_rmse"], y["validation_rmse"]);
        assert_eq!(x["learning_rate"], y["learning_rate"]);
    }
    let rates: Vec<f64> = a.iter().map(|e| e["learning_rate"][0].as_f64().unwrap()).collect();
    assert!(rates.windows(2).all(|w| w[1] < w[0]), "the cosine schedule falls: {rates:?}");
    for e in &a {
        assert!(e["validation"]["de2000_mean"].as_f64().unwrap() > 0.0, "{e}");
        assert!(e["train"]["rmse_srgb"].as_f64().unwrap() > 0.0, "{e}");
    }

    // Nothing more to do, other settings, other data, and no training run at all are refused.
    fn resume<'a>(extra: &[&'a str], data: &'a Path, split: &'a Path) -> Vec<&'a str> {
        let mut args = vec!["--data", s(data), "--resume", s(split)];
        args.extend_from_slice(extra);
        args
    }
    let before = bytes(split.join("weights.safetensors"));
    assert_fails_cleanly(EXE, &resume(&["--epochs", "4"], set(), &split), "already has 4 epochs", None);
    assert_fails_cleanly(
        EXE,
        &resume(&["--epochs", "6", "--batch-size", "16"], set(), &split),
        "options.batch_size",
        None,
    );
    assert_fails_cleanly(EXE, &resume(&["--epochs", "6", "--loss", "mse"], set(), &split), "options.loss", None);
    let other = t.join("other-set");
    run_ok(
        MAKE_SET,
        &["--count", "2", "--seed", "9", "--samples-per-volume", "8", "--spp", "4", "--quiet", "-o", s(&other)],
    );
    assert_fails_cleanly(EXE, &resume(&["--epochs", "6"], &other, &split), "data.sets", None);
    assert!(bytes(split.join("weights.safetensors")) == before, "a refused resume changed the model");
    // A folder of another architecture: a repnet model folder is not m34.
    let foreign = t.join("foreign");
    std::fs::create_dir_all(foreign.join("checkpoint")).unwrap();
    let mut config: Value = serde_json::from_str(&std::fs::read_to_string(one.join("config.json")).unwrap()).unwrap();
    config["architecture"] = "repnet".into();
    std::fs::write(foreign.join("checkpoint/config.json"), config.to_string()).unwrap();
    assert_fails_cleanly(EXE, &["--data", s(set()), "--resume", s(&foreign), "--epochs", "6"], "architecture", None);
    assert_fails_cleanly(
        EXE,
        &["--data", s(set()), "--resume", s(&t.join("none")), "--epochs", "6"],
        "no checkpoint",
        None,
    );
}

/// Every file under `dir` (two levels: the set and its volumes/ folder).
fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            files.extend(walk(&p));
        } else {
            files.push(p);
        }
    }
    files
}

/// Fine-tuning inputs (issue 6 item 6): the dataset's stencils from `--source gauss` and `--source
/// repnet` are those the pipeline's own tools give for the same voxels (blur-pyramid + query-stencils
/// gauss; train-repnet volume + query-stencils repnet), and train-rpnn fine-tunes from --init on them.
#[test]
fn fine_tuning_sources_match_the_pipeline_stencils() {
    use printvol::rpnn::dataset::{Dataset, StencilInput};
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(set().join("manifest.json")).unwrap()).unwrap();
    let item = &manifest["items"][0];
    let id = item["id"].as_str().unwrap();
    let volume = set().join(item["volume"].as_str().unwrap());
    let positions = set().join(item["positions"].as_str().unwrap());

    // The pipeline's stencils of the first volume: Gaussian, and from tiny representation networks.
    let pyramid = t.join("pyr.npy");
    run_ok(env!("CARGO_BIN_EXE_blur-pyramid"), &["--volume", s(&volume), "--quiet", "-o", s(&pyramid)]);
    let config = t.join("tiny.json");
    common::write_tiny_repnet_config(&config);
    let models = t.join("repnets");
    for item in manifest["items"].as_array().unwrap() {
        let vid = item["id"].as_str().unwrap();
        let vpath = set().join(item["volume"].as_str().unwrap());
        let vpyr = t.join(format!("{vid}-pyr.npy"));
        run_ok(env!("CARGO_BIN_EXE_blur-pyramid"), &["--volume", s(&vpath), "--quiet", "-o", s(&vpyr)]);
        for c in ["0", "1", "2"] {
            let out = models.join(vid).join(c);
            run_ok(
                env!("CARGO_BIN_EXE_train-repnet"),
                &[
                    "volume",
                    "--pyramid",
                    s(&vpyr),
                    "--channel",
                    c,
                    "--config",
                    s(&config),
                    "--time-budget",
                    "0.5",
                    "--quiet",
                    "-o",
                    s(&out),
                ],
            );
        }
    }
    let stencils_of = |source: &str, extra: &[&str]| {
        let prefix = t.join(source);
        let mut args = vec!["--source", source, "--volume", s(&volume), "--positions", s(&positions), "--quiet"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["-o", s(&prefix)]);
        run_ok(QUERY, &args);
        printvol::io::npy::read_array::<f32>(&printvol::stencil::StencilFiles::new(&prefix).stencils).unwrap().data
    };
    let gauss = stencils_of("gauss", &["--pyramid", s(&pyramid)]);
    let repnet = stencils_of("repnet", &["--model", s(&models.join(id))]);

    let data = |input: StencilInput| {
        let d = Dataset::load(&[set().to_path_buf()], None, &input, &mut |_, _| {}).unwrap();
        d.volume_stencils(d.volumes.iter().position(|v| v.id == id).unwrap()).unwrap()
    };
    common::assert_close("gauss dataset vs query-stencils", &data(StencilInput::Gauss), &gauss, 1e-7, 1e-6);
    common::assert_close(
        "repnet dataset vs query-stencils",
        &data(StencilInput::Repnet(models.clone())),
        &repnet,
        1e-7,
        1e-6,
    );
    let boxes = data(StencilInput::Box);
    assert!(boxes.iter().zip(&gauss).any(|(b, g)| (b - g).abs() > 1e-3), "box and gauss stencils should differ");

    // Fine-tuning from a trained model on each source runs and records its source.
    let base = train(&t.join("base"), "1", "1");
    for (source, extra) in [("gauss", vec![]), ("repnet", vec!["--repnet-models", s(&models)])] {
        let out = t.join(format!("tuned-{source}"));
        let mut args = vec!["--data", s(set()), "--source", source, "--init", s(&base), "--epochs", "2"];
        args.extend(extra);
        args.extend(["--batch-size", "8", "--quiet", "-o", s(&out)]);
        run_ok(EXE, &args);
        let start = &log_lines(&out)[0];
        assert!(start["data"]["stencil_source"].as_str().unwrap().starts_with(source), "{start}");
        assert_eq!(start["init"].as_str().unwrap(), s(&base));
    }
    // --repnet-models without --source repnet, and repnet without models, are refused.
    assert_fails_cleanly(
        EXE,
        &["--data", s(set()), "--source", "repnet", "-o", s(&t.join("x"))],
        "--repnet-models",
        Some(&t.join("x")),
    );
    assert_fails_cleanly(
        EXE,
        &["--data", s(set()), "--repnet-models", s(&models), "-o", s(&t.join("y"))],
        "--repnet-models (representation networks): only representation-network stencils use them",
        Some(&t.join("y")),
    );
}

/// eval-rpnn's per-volume errors equal those of the pipeline's own path (query-stencils box +
/// rpnn-predict) against the set's ground truth, its noise term is sqrt(mean(stderr²)), and its
/// --predictions are the pipeline's, volume after volume in the report's order.
#[test]
fn eval_rpnn_matches_the_pipeline_path() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let model = train(&t.join("m"), "3", "1");
    let report_path = t.join("eval.json");
    run_ok(
        env!("CARGO_BIN_EXE_eval-rpnn"),
        &[
            "--data",
            s(set()),
            "--model",
            s(&model),
            "--json",
            s(&report_path),
            "--predictions",
            s(&t.join("predictions.npy")),
            "--quiet",
        ],
    );
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(set().join("manifest.json")).unwrap()).unwrap();
    let (mut pooled_sq, mut pooled_n) = (0.0f64, 0usize);
    let mut pipeline_predictions = Vec::new();
    for item in manifest["items"].as_array().unwrap() {
        let id = item["id"].as_str().unwrap();
        let file = |key: &str| set().join(item[key].as_str().unwrap());
        let prefix = t.join(id);
        run_ok(
            QUERY,
            &[
                "--source",
                "box",
                "--volume",
                s(&file("volume")),
                "--positions",
                s(&file("positions")),
                "--quiet",
                "-o",
                s(&prefix),
            ],
        );
        let out = t.join(format!("{id}-appearance.npy"));
        run_ok(PREDICT, &["--model", s(&model), "--stencils", s(&prefix), "--quiet", "-o", s(&out)]);
        let predicted = printvol::io::npy::read_array::<f32>(&out).unwrap().data;
        let truth = printvol::io::npy::read_array::<f32>(&file("appearance")).unwrap().data;
        let stderr = printvol::io::npy::read_array::<f32>(&file("stderr")).unwrap().data;
        let sq: f64 = predicted.iter().zip(&truth).map(|(p, t)| (*p as f64 - *t as f64).powi(2)).sum();
        let signed: Vec<f64> = (0..3)
            .map(|c| {
                (c..truth.len()).step_by(3).map(|i| predicted[i] as f64 - truth[i] as f64).sum::<f64>() * 3.0
                    / truth.len() as f64
            })
            .collect();
        let noise = (stderr.iter().map(|e| (*e as f64).powi(2)).sum::<f64>() / stderr.len() as f64).sqrt();
        let row = report["volumes"].as_array().unwrap().iter().find(|r| r["id"] == id).unwrap();
        let rmse = (sq / truth.len() as f64).sqrt();
        assert!((row["rmse"].as_f64().unwrap() - rmse).abs() <= 1e-5 * rmse.max(1e-3), "{id}: {row} vs rmse {rmse}");
        assert!((row["ground_truth_noise_rmse"].as_f64().unwrap() - noise).abs() <= 1e-9 + 1e-6 * noise, "{id}: noise");
        let e_true = (rmse * rmse - noise * noise).max(0.0).sqrt();
        assert!((row["e_true"].as_f64().unwrap() - e_true).abs() <= 1e-4, "{id}: e_true");
        for (c, m) in signed.iter().enumerate() {
            assert!((row["mean_error"][c].as_f64().unwrap() - m).abs() <= 1e-5, "{id}: mean error {c}");
        }
        pooled_sq += sq;
        pooled_n += truth.len();
        pipeline_predictions.extend(predicted);
    }
    let pooled = (pooled_sq / pooled_n as f64).sqrt();
    assert!((report["pooled"]["rmse"].as_f64().unwrap() - pooled).abs() <= 1e-5 * pooled.max(1e-3), "pooled");
    let order: Vec<&Value> = report["volumes"].as_array().unwrap().iter().map(|r| &r["id"]).collect();
    let manifest_order: Vec<&Value> = manifest["items"].as_array().unwrap().iter().map(|i| &i["id"]).collect();
    assert_eq!(order, manifest_order);
    let written = printvol::io::npy::read_array::<f32>(&t.join("predictions.npy")).unwrap();
    assert_eq!(written.shape, [pipeline_predictions.len() / 3, 3]);
    for (i, (a, b)) in written.data.iter().zip(&pipeline_predictions).enumerate() {
        assert!((a - b).abs() <= 1e-6 + 1e-5 * b.abs(), "prediction {i}: {a} vs {b}");
    }
}

/// --heldout scores every epoch's weights on another set: the last epoch's score is eval-rpnn's
/// on the checkpoint (the weights after that epoch), the weights are those of a run without it,
/// and a held-out folder that is also trained on is refused.
#[test]
fn heldout_sets_are_scored_every_epoch_and_change_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let heldout = t.join("heldout");
    run_ok(
        MAKE_SET,
        &["--count", "2", "--seed", "7", "--samples-per-volume", "8", "--spp", "8", "--quiet", "-o", s(&heldout)],
    );
    let common = ["--data", s(set()), "--epochs", "2", "--batch-size", "8", "--seed", "5", "--quiet"];
    let with = t.join("with");
    run_ok(EXE, &[&common[..], &["--heldout", s(&heldout), "-o", s(&with)]].concat());
    let without = train(&t.join("without"), "5", "2");
    let weights = |m: &Path| std::fs::read(m.join("checkpoint/weights.safetensors")).unwrap();
    assert!(weights(&with) == weights(&without), "--heldout changed the weights");
    let lines = log_lines(&with);
    let epochs: Vec<&Value> = lines.iter().filter(|l| l["event"] == "epoch").collect();
    assert_eq!(epochs.len(), 2);
    for e in &epochs {
        assert!(e["heldout_e_true"].as_f64().is_some_and(f64::is_finite), "{e}");
        assert_eq!(e["heldout"]["values"], 2 * 8 * 3);
    }
    let report_path = t.join("eval.json");
    run_ok(
        env!("CARGO_BIN_EXE_eval-rpnn"),
        &["--data", s(&heldout), "--model", s(&with.join("checkpoint")), "--json", s(&report_path), "--quiet"],
    );
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    assert_eq!(epochs[1]["heldout"], report["pooled"], "the last epoch's held-out score is eval-rpnn's");
    let out = t.join("refused");
    assert_fails_cleanly(
        EXE,
        &["--data", s(set()), "--heldout", s(set()), "--epochs", "1", "-o", s(&out)],
        "a held-out set must not be trained on",
        Some(&out),
    );
}
