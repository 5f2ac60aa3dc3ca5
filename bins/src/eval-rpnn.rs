//! `eval-rpnn`: the error of an appearance model on training-set folders against their Monte
//! Carlo ground truth (issue 6 item 5: held-out volumes).

use clap::Parser;
use printvol::Result;
use printvol::io::atomic::Transaction;
use printvol::io::json::write_json_in;
use printvol::io::npy::{Finite, write_array_in};
use printvol::log::{Log, run_tool_naming};
use printvol::materials::CHANNELS;
use printvol::rpnn::dataset::{Dataset, SourceCache, StencilInput};
use printvol::rpnn::train::MEMORY_BUDGET;
use printvol::rpnn::{self, Precision};
use printvol_bins::{QuietArg, SetMaterialsArg};
use serde_json::{Value, json};
use std::path::PathBuf;

/// Evaluates an appearance model (rpnn-predict's model folder) on every volume of the given
/// make-training-set folders, e.g. a set made with another seed, whose volumes no model saw:
/// per volume and pooled, RMSE of linear RGB and of sRGB, ΔE2000 mean (CIELAB via XYZ D65), all
/// against the set's Monte Carlo ground truth, and that ground truth's own noise, sqrt(mean(stderr²)),
/// with the prediction's estimated error against the noise-free truth,
/// e_true = sqrt(max(0, RMSE² − noise²)) (a prediction's error and the Monte Carlo noise are
/// independent, so their mean squares add).
///
/// The stencils come from --source: box (Config A, how the model was trained), gauss (Config B:
/// each volume's Gaussian pyramid) or repnet (Config C: --repnet-models DIR/<volume id>/{0,1,2}).
#[derive(Parser)]
#[command(name = "eval-rpnn", version, verbatim_doc_comment)]
struct Args {
    /// A training-set folder of make-training-set (repeat for several).
    #[arg(long, value_name = "DIR", required = true)]
    data: Vec<PathBuf>,
    /// The appearance model folder (config.json, weights.safetensors).
    #[arg(long, value_name = "MODEL_DIR")]
    model: PathBuf,
    /// Stencils: box (Config A), gauss (Config B) or repnet (Config C).
    #[arg(long, default_value = "box", value_parser = ["box", "gauss", "repnet"], value_name = "box|gauss|repnet")]
    source: String,
    /// For --source repnet: DIR/<volume id>/{0,1,2}, the representation networks of each volume.
    #[arg(long, value_name = "DIR")]
    repnet_models: Option<PathBuf>,
    #[command(flatten)]
    materials: SetMaterialsArg,
    /// Arithmetic of the network, as rpnn-predict's --precision: f32 or bf16 (Intel AMX).
    #[arg(long, default_value = "f32", value_parser = ["f32", "bf16"])]
    precision: String,
    /// Write the JSON report here (atomically).
    #[arg(long, value_name = "OUT.json")]
    json: Option<PathBuf>,
    /// Write the predictions here (atomically), (voxels, 3) float32 linear RGB: the volumes in the
    /// report's order, each in the order of its positions (its `<id>_appearance.npy` rows).
    #[arg(long, value_name = "OUT.npy")]
    predictions: Option<PathBuf>,
    #[command(flatten)]
    quiet: QuietArg,
}

/// The library settings this tool's flags set, for its error messages.
const FLAGS: &[(&str, &str)] = &[
    ("stencil source", "--source"),
    ("representation networks", "--repnet-models"),
    ("training sets", "--data"),
    ("precision", "--precision"),
];

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool_naming(FLAGS, || run(&args))
}

fn run(args: &Args) -> Result<()> {
    let log = Log::new("eval-rpnn", args.quiet.quiet);
    let input = StencilInput::from_args(&args.source, args.repnet_models.as_deref())?;
    let (model, config) = rpnn::load_model(&args.model)?;
    let precision = Precision::parse(&args.precision)?;
    let pass = precision.pass(&model)?;
    let bar = log.progress(0, "volumes");
    let data = Dataset::load(&args.data, args.materials.materials.as_deref(), &input, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let start = std::time::Instant::now();
    let scores = SourceCache::new(&data, MEMORY_BUDGET).score(pass.as_ref())?;
    let volumes: Vec<Value> = data
        .volumes
        .iter()
        .zip(&scores.volumes)
        .map(|(v, score)| {
            let mut row = serde_json::to_value(score).expect("serialisable");
            row["set"] = json!(v.set);
            row["id"] = json!(v.id);
            row["voxels"] = json!(v.voxels.len());
            row
        })
        .collect();
    let report = json!({
        "tool": "eval-rpnn", "model": args.model, "model_name": config.name, "precision": precision.name(), "sets": args.data,
        "stencil_source": input.describe(),
        "pooled": scores.pooled,
        "volumes": volumes,
        "predict_seconds": start.elapsed().as_secs_f64(),
    });
    println!("| volume | voxels | RMSE | RMSE sRGB | ΔE2000 mean | ground-truth noise | e_true |");
    println!("|---|---|---|---|---|---|---|");
    let cell = |v: &Value| v.as_f64().map_or("–".to_string(), |x| format!("{x:.4}"));
    for row in report["volumes"].as_array().unwrap().iter().chain([&report["pooled"]]) {
        println!(
            "| {} | {} | {} | {} | {} | {} | {} |",
            row["id"].as_str().unwrap_or("pooled"),
            row["values"].as_u64().unwrap_or(0) / CHANNELS as u64,
            cell(&row["rmse"]),
            cell(&row["rmse_srgb"]),
            cell(&row["de2000_mean"]),
            cell(&row["ground_truth_noise_rmse"]),
            cell(&row["e_true"])
        );
    }
    // Both files or neither.
    let mut tx = Transaction::new();
    if let Some(path) = &args.json {
        write_json_in(&mut tx, path, &report)?;
    }
    if let Some(path) = &args.predictions {
        write_array_in(
            &mut tx,
            path,
            &[scores.prediction.len() / CHANNELS, CHANNELS],
            &scores.prediction,
            Finite::Required,
        )?;
    }
    tx.commit()?;
    log.event("done", json!({"pooled": report["pooled"], "volumes": data.volumes.len()}));
    Ok(())
}
