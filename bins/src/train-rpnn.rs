//! `train-rpnn`: trains the m34 appearance network on training sets of make-training-set
//! (issue 6 item 4; rpnn-reference.md §8).

use clap::Parser;
use printvol::log::{Log, run_tool};
use printvol::rpnn::train::{
    BATCH_SIZE, Dataset, EpochReport, LEARNING_RATE, Observer, StencilInput, TrainOptions, train,
};
use printvol::rpnn::{self, M34, ModelConfig};
use printvol::stencil::VALUES_PER_VOXEL;
use printvol::{Error, Result};
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Trains the m34 network of Rittig et al. 2021 as the reference did: MSE against the Monte Carlo
/// value of one colour channel, Keras Adam (β1 0.9, β2 0.999, ε 1e-7, no schedule), batches of 2000,
/// one network for R, G and B (rpnn-reference.md §8).
///
/// Reads every --data folder of make-training-set, computes each volume's stencils at its sampled
/// surface voxels and holds them in memory (35 KB per voxel); one sample is one (voxel, channel).
/// The stencils are box means (Config A, --source box, the default, as the reference trained); for
/// fine-tuning a trained model (--init) on the inputs Configs B and C give it, the Gaussian pyramid
/// (--source gauss) or representation networks (--source repnet --repnet-models DIR, with
/// DIR/<volume id>/{0,1,2} from train-repnet volume). A fraction of the volumes (chosen by a hash of the set's seed and the volume
/// id, independent of --seed) validates.
///
/// Writes MODEL_DIR/config.json + weights.safetensors (the best epoch by validation RMSE;
/// rewritten whenever an epoch improves on it, and marked trained with the settings and the
/// RMSEs), MODEL_DIR/checkpoint/ (the weights after the latest epoch, e.g. for --init) and
/// MODEL_DIR/log.jsonl (one JSON object per line: start, one per epoch, done).
#[derive(Parser)]
#[command(name = "train-rpnn", version, verbatim_doc_comment)]
struct Args {
    /// A training-set folder of make-training-set (repeat for several).
    #[arg(long, value_name = "DIR", required = true)]
    data: Vec<PathBuf>,
    /// Share of the volumes held out for validation, in [0, 1).
    #[arg(long, default_value_t = 0.1, value_name = "F")]
    validation_fraction: f64,
    /// Epochs (passes over the training samples); with --time-budget an upper limit.
    #[arg(long, value_name = "N")]
    epochs: Option<usize>,
    /// Train for about S seconds (the last epoch may end early).
    #[arg(long, value_name = "S")]
    time_budget: Option<f64>,
    #[arg(long, default_value_t = BATCH_SIZE, value_name = "N")]
    batch_size: usize,
    #[arg(long, default_value_t = LEARNING_RATE, value_name = "X")]
    learning_rate: f64,
    /// Seed of the initial weights and of the shuffles.
    #[arg(long, default_value_t = 0, value_name = "N")]
    seed: u64,
    /// Stencils to train on: box (Config A), gauss (Config B) or repnet (Config C).
    #[arg(long, default_value = "box", value_parser = ["box", "gauss", "repnet"], value_name = "box|gauss|repnet")]
    source: String,
    /// For --source repnet: DIR/<volume id>/{0,1,2}, the representation networks of each volume.
    #[arg(long, value_name = "DIR")]
    repnet_models: Option<PathBuf>,
    /// Start from this model folder's weights instead of the reference initialisation.
    #[arg(long, value_name = "MODEL_DIR")]
    init: Option<PathBuf>,
    /// Materials file for every set (default: the one each manifest names, or thesis Table 3.1).
    #[arg(long, value_name = "M.json")]
    materials: Option<PathBuf>,
    /// Model name in config.json (default: the output folder's name).
    #[arg(long)]
    name: Option<String>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Output model folder (created).
    #[arg(short = 'o', long = "output", value_name = "MODEL_DIR")]
    output: PathBuf,
}

/// Epochs when neither --epochs nor --time-budget is given.
const DEFAULT_EPOCHS: usize = 10;

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| run(&args))
}

fn run(args: &Args) -> Result<()> {
    let log = Log::new("train-rpnn", args.quiet);
    let options = TrainOptions {
        epochs: match (args.epochs, args.time_budget) {
            (Some(n), _) => n,
            (None, Some(_)) => usize::MAX / 2,
            (None, None) => DEFAULT_EPOCHS,
        },
        time_budget_s: args.time_budget,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        seed: args.seed,
    };
    options.check()?;
    if !(0.0..1.0).contains(&args.validation_fraction) {
        return Err(Error::invalid("--validation-fraction must be in [0, 1)"));
    }
    if args.output.is_file() {
        return Err(Error::format(&args.output, "the output model folder is a file"));
    }
    let mut model = match &args.init {
        Some(dir) => rpnn::load_model(dir)?.0,
        None => M34::init(args.seed),
    };

    // Data: every file checked before any stencil is computed, nothing written before it loads.
    let load_start = std::time::Instant::now();
    let bar = log.progress(0, "stencils");
    let input = StencilInput::from_args(&args.source, args.repnet_models.as_deref())?;
    let mut data = Dataset::load(&args.data, args.materials.as_deref(), &input, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    data.split(args.validation_fraction)?;
    let load_s = load_start.elapsed().as_secs_f64();
    let (train_volumes, validation_volumes): (Vec<_>, Vec<_>) = data.volumes.iter().partition(|v| !v.validation);
    let ids = |v: &[&printvol::rpnn::train::VolumeSamples]| {
        v.iter().map(|v| format!("{}/{}", v.set.display(), v.id)).collect::<Vec<_>>()
    };
    let data_json = json!({
        "sets": args.data, "volumes": data.volumes.len(), "voxels": data.voxels(),
        "train_volumes": ids(&train_volumes), "validation_volumes": ids(&validation_volumes),
        "train_samples": data.samples(false).len(), "validation_samples": data.samples(true).len(),
        "stencil_source": input.describe(), "memory_mb": round3(data.bytes() as f64 / 1e6),
        "floats_per_voxel": VALUES_PER_VOXEL, "load_seconds": round3(load_s),
    });

    let out = &args.output;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let log_path = out.join("log.jsonl");
    let file = std::fs::File::create(&log_path).map_err(|e| Error::io(&log_path, e))?;
    let mut observer = Epochs {
        log: &log,
        log_file: std::io::BufWriter::new(file),
        log_path: log_path.clone(),
        bar: Box::new(|_| {}),
        epoch: 0,
        output: out.clone(),
        config: base_config(args, &options, &input),
    };
    let start = json!({"event": "start", "options": options, "validation_fraction": args.validation_fraction,
                       "init": args.init, "parameters": model.parameter_count(), "data": data_json,
                       "threads": rayon::current_num_threads()});
    observer.write(&start)?;
    log.event("start", start);

    let summary = train(&mut model, &data, &options, &mut observer)?;
    (observer.bar)(None);

    let mut config = observer.config.clone();
    config.extra.insert(
        "training".into(),
        json!({"options": options, "validation_fraction": args.validation_fraction,
        "init": args.init, "data": data_json, "summary": summary}),
    );
    config.extra.insert("validation_rmse".into(), json!(summary.validation_rmse));
    config.extra.insert("train_rmse".into(), json!(summary.train_rmse));
    config.extra.insert("epoch".into(), json!(summary.best_epoch));
    rpnn::save_model(out, &model, &config)?;
    let done = json!({"event": "done", "summary": summary, "model": out});
    observer.write(&done)?;
    log.event("done", done);
    Ok(())
}

/// The config of the trained model, before the run's results are added.
fn base_config(args: &Args, options: &TrainOptions, input: &StencilInput) -> ModelConfig {
    let mut config = ModelConfig::untrained(args.seed);
    if let Some(init) = &args.init {
        config.extra.insert("initialisation".into(), json!({"from_model": init}));
    }
    config.name = args
        .name
        .clone()
        .unwrap_or_else(|| args.output.file_name().map_or("m34".into(), |n| n.to_string_lossy().into_owned()));
    config.trained = true;
    config.description = format!(
        "m34 trained by train-rpnn on {} stencils of {} against Monte Carlo ground truth: MSE, Adam \
         lr {}, batch {}, seed {}",
        input.describe(),
        args.data.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", "),
        options.learning_rate,
        options.batch_size,
        options.seed
    );
    config
}

struct Epochs<'a> {
    log: &'a Log,
    log_file: std::io::BufWriter<std::fs::File>,
    log_path: PathBuf,
    /// The epoch's progress bar: Some((position, message)) updates it, None clears it.
    bar: Box<dyn Fn(Option<(u64, String)>)>,
    epoch: usize,
    output: PathBuf,
    config: ModelConfig,
}

impl Epochs<'_> {
    fn write(&mut self, v: &Value) -> Result<()> {
        writeln!(self.log_file, "{v}").and_then(|_| self.log_file.flush()).map_err(|e| Error::io(&self.log_path, e))
    }

    fn save(&self, dir: &Path, model: &M34, report: &EpochReport, checkpoint: bool) -> Result<()> {
        let mut config = self.config.clone();
        config.extra.insert("epoch".into(), json!(report.epoch));
        config.extra.insert("validation_rmse".into(), json!(report.validation_rmse));
        config.extra.insert("train_rmse".into(), json!(report.train_rmse));
        if checkpoint {
            config.extra.insert("checkpoint".into(), json!("weights after the latest epoch"));
        }
        rpnn::save_model(dir, model, &config)
    }
}

impl Observer for Epochs<'_> {
    fn epoch_start(&mut self, epoch: usize, samples: usize) {
        self.epoch = epoch;
        let bar = self.log.progress(samples as u64, &format!("epoch {epoch}"));
        self.bar = Box::new(move |update| match update {
            Some((position, message)) => {
                bar.set_position(position);
                bar.set_message(message);
            }
            None => bar.finish_and_clear(),
        });
    }

    fn step(&mut self, samples_done: usize, batch_mse: f64) {
        (self.bar)(Some((samples_done as u64, format!("epoch {} rmse {:.4}", self.epoch, batch_mse.sqrt()))));
    }

    fn epoch_end(&mut self, report: &EpochReport, model: &M34) -> Result<()> {
        (self.bar)(None);
        self.save(&self.output.join("checkpoint"), model, report, true)?;
        if report.best {
            self.save(&self.output, model, report, false)?;
        }
        let mut line = serde_json::to_value(report).expect("serialisable");
        line["event"] = json!("epoch");
        self.write(&line)?;
        self.log.event("epoch", line);
        Ok(())
    }
}

fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}
