//! `eval-rpnn`: the error of an appearance model on training-set folders against their Monte
//! Carlo ground truth (issue 6 item 5: held-out volumes).

use clap::Parser;
use printvol::io::json::write_json;
use printvol::io::npy::read_array_shaped;
use printvol::log::{Log, run_tool};
use printvol::materials::CHANNELS;
use printvol::metrics::color::{delta_e2000_linear_rgb, linear_to_srgb};
use printvol::rpnn::train::{Dataset, StencilInput, read_set};
use printvol::rpnn::{self, INPUTS};
use printvol::stencil::VALUES_PER_VOXEL;
use printvol::{Error, Result};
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
    /// Materials file for every set (default: the one each manifest names, or thesis Table 3.1).
    #[arg(long, value_name = "M.json")]
    materials: Option<PathBuf>,
    /// Write the JSON report here (atomically).
    #[arg(long, value_name = "OUT.json")]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Sums of one group's errors.
#[derive(Default)]
struct Sums {
    values: u64,
    squared: f64,
    squared_srgb: f64,
    colours: u64,
    de2000: f64,
    /// Σ stderr² and its count (values with a standard error).
    noise: f64,
    noise_values: u64,
}

impl Sums {
    fn add(&mut self, truth: &[f32], prediction: &[f32], stderr: Option<&[f32]>) {
        for (t, p) in truth.iter().zip(prediction) {
            let (t, p) = (*t as f64, *p as f64);
            self.squared += (p - t) * (p - t);
            let (ts, ps) = (linear_to_srgb(t.clamp(0.0, 1.0)), linear_to_srgb(p.clamp(0.0, 1.0)));
            self.squared_srgb += (ps - ts) * (ps - ts);
        }
        self.values += truth.len() as u64;
        for (t, p) in truth.chunks_exact(CHANNELS).zip(prediction.chunks_exact(CHANNELS)) {
            let rgb = |v: &[f32]| [v[0] as f64, v[1] as f64, v[2] as f64];
            self.de2000 += delta_e2000_linear_rgb(rgb(t), rgb(p));
            self.colours += 1;
        }
        if let Some(e) = stderr {
            self.noise += e.iter().map(|&e| e as f64 * e as f64).sum::<f64>();
            self.noise_values += e.len() as u64;
        }
    }

    fn to_json(&self) -> Value {
        let rmse = (self.squared / self.values.max(1) as f64).sqrt();
        let noise = (self.noise_values > 0).then(|| (self.noise / self.noise_values as f64).sqrt());
        json!({
            "values": self.values,
            "rmse": rmse,
            "rmse_srgb": (self.squared_srgb / self.values.max(1) as f64).sqrt(),
            "de2000_mean": self.de2000 / self.colours.max(1) as f64,
            "ground_truth_noise_rmse": noise,
            "e_true": noise.map(|n| (rmse * rmse - n * n).max(0.0).sqrt()),
        })
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| run(&args))
}

fn run(args: &Args) -> Result<()> {
    let log = Log::new("eval-rpnn", args.quiet);
    let input = StencilInput::from_args(&args.source, args.repnet_models.as_deref())?;
    let (model, config) = rpnn::load_model(&args.model)?;
    let bar = log.progress(0, "stencils");
    let data = Dataset::load(&args.data, args.materials.as_deref(), &input, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    // Each volume's standard errors, where its set lists them.
    let mut stderr_files = std::collections::HashMap::new();
    for dir in &args.data {
        for item in read_set(dir)?.items {
            stderr_files.insert((dir.clone(), item.id.clone()), item.stderr);
        }
    }
    let start = std::time::Instant::now();
    let (mut pooled, mut volumes) = (Sums::default(), Vec::new());
    for v in &data.volumes {
        let k = v.voxels.len();
        let x = &data.stencils[v.voxels.start * VALUES_PER_VOXEL..v.voxels.end * VALUES_PER_VOXEL];
        debug_assert_eq!(x.len(), k * CHANNELS * INPUTS);
        // Sample 3·voxel + channel is row 3·voxel + channel of the (3N × INPUTS) stencil matrix.
        let prediction: Vec<f32> = model.predict(x).into_iter().map(|y| y.max(0.0)).collect();
        let truth = &data.targets[v.voxels.start * CHANNELS..v.voxels.end * CHANNELS];
        let stderr = match stderr_files.get(&(v.set.clone(), v.id.clone())).cloned().flatten() {
            Some(path) => Some(read_array_shaped::<f32>(&path, &[Some(k), Some(CHANNELS)])?.data),
            None => None,
        };
        let mut sums = Sums::default();
        sums.add(truth, &prediction, stderr.as_deref());
        pooled.add(truth, &prediction, stderr.as_deref());
        let mut row = sums.to_json();
        row["set"] = json!(v.set);
        row["id"] = json!(v.id);
        row["voxels"] = json!(k);
        volumes.push(row);
    }
    if volumes.is_empty() {
        return Err(Error::invalid("the training sets hold no volumes"));
    }
    let report = json!({
        "tool": "eval-rpnn", "model": args.model, "model_name": config.name, "sets": args.data,
        "stencil_source": input.describe(), "pooled": pooled.to_json(), "volumes": volumes,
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
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    log.event("done", json!({"pooled": report["pooled"], "volumes": data.volumes.len()}));
    Ok(())
}
