//! `train-rpnn`: trains the m34 appearance network on training sets of make-training-set
//! (issue 6 item 4; docs/rpnn.md §6).

use clap::Parser;
use printvol::evaluation::summary::this_machine;
use printvol::log::{Log, run_tool_naming};
use printvol::nn::adam::Adam;
use printvol::rpnn::checkpoint::{
    CHECKPOINT_DIR, CheckpointState, DataIdentity, STATE_FILE, load_checkpoint, save_checkpoint,
};
use printvol::rpnn::dataset::{Dataset, SourceCache, StencilInput, VolumeSamples};
use printvol::rpnn::train::{
    BATCH_SIZE, EVAL_VOXELS, EpochReport, LEARNING_RATE, Loss, MEMORY_BUDGET, Observer, Progress, Resume, SampleOrder,
    Schedule, TrainOptions, train,
};
use printvol::rpnn::{self, M34, ModelConfig};
use printvol::stencil::VALUES_PER_VOXEL;
use printvol::{Error, Result};
use printvol_bins::{QuietArg, SetMaterialsArg};
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Trains the m34 network of Rittig et al. 2021 as the reference did: MSE against the Monte Carlo
/// value of one colour channel, Keras Adam (β1 0.9, β2 0.999, ε 1e-7), batches of 2000, one network
/// for R, G and B (docs/rpnn.md §6); optionally with another loss (--loss srgb|log) and a
/// cosine learning-rate schedule (--cosine-epochs).
///
/// Reads every --data folder of make-training-set. Stencils are never all held (35 KB per voxel):
/// each volume's stencil source (its label-count summed-area tables for box stencils) is built and
/// kept up to --memory-budget-mib, and every batch's stencils are filled from them. One sample is
/// one (voxel, channel). The stencils are box means (Config A, --source box, the default, as the
/// reference trained); for fine-tuning a trained model (--init) on the inputs Configs B and C give
/// it, the Gaussian pyramid (--source gauss) or representation networks (--source repnet
/// --repnet-models DIR, with DIR/<volume id>/{0,1,2} from train-repnet volume). A fraction of the
/// volumes (chosen by a hash of the set's seed and the volume id, independent of --seed) validates.
///
/// Writes MODEL_DIR/config.json + weights.safetensors (the best epoch by validation RMSE;
/// rewritten whenever an epoch improves on it, and marked trained with the settings and the
/// RMSEs), MODEL_DIR/checkpoint/ (the weights after the latest epoch, Adam's state and the run's
/// settings: `--resume MODEL_DIR` continues from it to the same weights one run would give) and
/// MODEL_DIR/log.jsonl (one JSON object per line: start, one per epoch with the training and
/// validation RMSE and ΔE2000, done; appended to on resume). With --heldout, every epoch's
/// weights are also scored on those sets' volumes (`heldout`, `heldout_e_true`,
/// `heldout_de2000` in the epoch's line): the learning curve against a ground truth that no
/// training step saw, with its Monte Carlo noise taken out.
#[derive(Parser)]
#[command(name = "train-rpnn", version, verbatim_doc_comment)]
struct Args {
    /// A training-set folder of make-training-set (repeat for several).
    #[arg(long, value_name = "DIR", required = true)]
    data: Vec<PathBuf>,
    /// Share of the volumes held out for validation, in [0, 1) [default: 0.1].
    #[arg(long, value_name = "F")]
    validation_fraction: Option<f64>,
    /// Train until N epochs are done (passes over the training samples, counting a resumed run's).
    #[arg(long, value_name = "N")]
    epochs: Option<usize>,
    /// Stop at the end of the epoch during which S seconds pass.
    #[arg(long, value_name = "S")]
    time_budget: Option<f64>,
    /// Samples per batch [default: 2000].
    #[arg(long, value_name = "N")]
    batch_size: Option<usize>,
    /// Adam's learning rate (the schedule's start) [default: 0.001].
    #[arg(long, value_name = "X")]
    learning_rate: Option<f64>,
    /// Cosine schedule: the rate falls to --min-learning-rate over N epochs (default: constant).
    #[arg(long, value_name = "N")]
    cosine_epochs: Option<usize>,
    /// The cosine schedule's floor [default: 1e-5].
    #[arg(long, value_name = "X", requires = "cosine_epochs")]
    min_learning_rate: Option<f64>,
    /// Loss per sample: mse (linear values, the reference's), srgb (MSE of sRGB-encoded values),
    /// log (squared difference of ln(value + 0.01)), or relative (squared difference over
    /// (prediction + 0.01), the weight held in each step: the log loss's weighting without its
    /// bias towards dark from noisy Monte Carlo targets) [default: mse].
    #[arg(long, value_parser = ["mse", "srgb", "log", "relative"], value_name = "mse|srgb|log|relative")]
    loss: Option<String>,
    /// Seed of the initial weights and of the shuffles [default: 0].
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// MiB of stencil sources held at once (the training order depends on it when the set does
    /// not fit) [default: 2048].
    #[arg(long, value_name = "MIB")]
    memory_budget_mib: Option<usize>,
    /// Training voxels evaluated exactly after every epoch, at most [default: 16384].
    #[arg(long, value_name = "N")]
    eval_voxels: Option<usize>,
    /// Order of an epoch's samples: samples (every (voxel, channel) shuffled on its own, the
    /// reference's) or voxels (voxels shuffled, a voxel's three channels together: its stencils
    /// are filled once for the three) [default: samples].
    #[arg(long, value_parser = ["samples", "voxels"], value_name = "samples|voxels")]
    order: Option<String>,
    /// Stencils to train on: box (Config A), gauss (Config B) or repnet (Config C).
    #[arg(long, default_value = "box", value_parser = ["box", "gauss", "repnet"], value_name = "box|gauss|repnet")]
    source: String,
    /// For --source repnet: DIR/<volume id>/{0,1,2}, the representation networks of each volume.
    #[arg(long, value_name = "DIR")]
    repnet_models: Option<PathBuf>,
    /// Start from this model folder's weights instead of the reference initialisation.
    #[arg(long, value_name = "MODEL_DIR", conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// Continue the run of this model folder from its latest checkpoint (same data and settings;
    /// give a larger --epochs). Writes into the same folder.
    #[arg(long, value_name = "MODEL_DIR")]
    resume: Option<PathBuf>,
    #[command(flatten)]
    materials: SetMaterialsArg,
    /// Score every epoch's weights on the volumes of these make-training-set folders too (repeat
    /// for several), e.g. `make rpnn-heldout`'s, against their own ground truth. Logged only: it
    /// changes nothing in training, so a resumed run may add, change or drop it.
    #[arg(long, value_name = "DIR")]
    heldout: Vec<PathBuf>,
    /// Model name in config.json (default: the output folder's name).
    #[arg(long)]
    name: Option<String>,
    #[command(flatten)]
    quiet: QuietArg,
    /// Output model folder (created); with --resume, the resumed folder.
    #[arg(short = 'o', long = "output", value_name = "MODEL_DIR", required_unless_present = "resume")]
    output: Option<PathBuf>,
}

/// Epochs when neither --epochs nor --time-budget is given.
const DEFAULT_EPOCHS: usize = 10;
const DEFAULT_VALIDATION_FRACTION: f64 = 0.1;
const DEFAULT_MIN_LEARNING_RATE: f64 = 1e-5;
/// Bytes of the held-out sets' stencil sources held between epochs (the generator's volumes hold
/// about 5 MB each: the 24 of `make rpnn-heldout` fit); a larger set is scored window by window.
const HELDOUT_BUDGET: usize = 512 << 20;

/// The library settings this tool's flags set, for its error messages.
const FLAGS: &[(&str, &str)] = &[
    ("loss", "--loss"),
    ("epochs", "--epochs"),
    ("batch size", "--batch-size"),
    ("learning rate", "--learning-rate"),
    ("cosine schedule", "--cosine-epochs/--min-learning-rate"),
    ("time budget", "--time-budget"),
    ("memory budget", "--memory-budget-mib"),
    ("evaluation voxels", "--eval-voxels"),
    ("sample order", "--order"),
    ("stencil source", "--source"),
    ("representation networks", "--repnet-models"),
    ("training sets", "--data"),
    ("validation fraction", "--validation-fraction"),
    ("held-out sets", "--heldout"),
];

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool_naming(FLAGS, || run(&args))
}

/// The settings the command line asks for, defaults filled in.
fn requested_options(args: &Args) -> Result<TrainOptions> {
    let learning_rate = args.learning_rate.unwrap_or(LEARNING_RATE);
    Ok(TrainOptions {
        epochs: match (args.epochs, args.time_budget) {
            (Some(n), _) => n,
            (None, Some(_)) => usize::MAX / 2,
            (None, None) => DEFAULT_EPOCHS,
        },
        time_budget_s: args.time_budget,
        batch_size: args.batch_size.unwrap_or(BATCH_SIZE),
        learning_rate,
        schedule: match args.cosine_epochs {
            Some(epochs) => {
                Schedule::Cosine { epochs, floor: args.min_learning_rate.unwrap_or(DEFAULT_MIN_LEARNING_RATE) }
            }
            None => Schedule::Constant,
        },
        loss: Loss::parse(args.loss.as_deref().unwrap_or("mse"))?,
        seed: args.seed.unwrap_or(0),
        memory_budget: args.memory_budget_mib.map_or(MEMORY_BUDGET, |m| m.saturating_mul(1 << 20)),
        eval_voxels: args.eval_voxels.unwrap_or(EVAL_VOXELS),
        order: SampleOrder::parse(args.order.as_deref().unwrap_or("samples"))?,
    })
}

/// Which settings the command line gave explicitly (those a resumed run must not change).
fn given_settings(args: &Args) -> Vec<&'static str> {
    let mut given = Vec::new();
    let mut add = |is: bool, name: &'static str| {
        if is {
            given.push(name);
        }
    };
    add(args.batch_size.is_some(), "batch_size");
    add(args.learning_rate.is_some(), "learning_rate");
    add(args.cosine_epochs.is_some() || args.min_learning_rate.is_some(), "schedule");
    add(args.loss.is_some(), "loss");
    add(args.seed.is_some(), "seed");
    add(args.memory_budget_mib.is_some(), "memory_budget");
    add(args.eval_voxels.is_some(), "eval_voxels");
    add(args.order.is_some(), "order");
    given
}

/// Runs; a model folder this run created and that failed before its first checkpoint is removed
/// (nothing left behind). Once a checkpoint exists the folder stays: it can be resumed.
fn run(args: &Args) -> Result<()> {
    let mut created = None;
    let result = run_into(args, &mut created);
    if let (Err(_), Some(out)) = (&result, created)
        && !out.join(CHECKPOINT_DIR).exists()
    {
        let _ = std::fs::remove_dir_all(&out);
    }
    result
}

fn run_into(args: &Args, created: &mut Option<PathBuf>) -> Result<()> {
    let log = Log::new("train-rpnn", args.quiet.quiet);
    let requested = requested_options(args)?;
    requested.check()?;
    let out = match (&args.resume, &args.output) {
        (Some(r), Some(o)) if r != o => {
            return Err(Error::invalid(format!(
                "--resume {} writes into that folder; -o {} differs (leave -o out)",
                r.display(),
                o.display()
            )));
        }
        (Some(r), _) => r.clone(),
        (None, Some(o)) => o.clone(),
        (None, None) => return Err(Error::invalid("give -o MODEL_DIR (or --resume MODEL_DIR)")),
    };
    if out.is_file() {
        return Err(Error::format(&out, "the output model folder is a file"));
    }
    // A resumed run takes the checkpoint's settings; the command line may only lengthen it.
    let resumed = match &args.resume {
        Some(dir) => {
            let (model, adam, state) = load_checkpoint(dir, requested.learning_rate)?;
            let state_path = dir.join(CHECKPOINT_DIR).join(STATE_FILE);
            if requested.epochs <= state.progress.epochs_done {
                return Err(Error::format(
                    &state_path,
                    format!(
                        "nothing to do: the run already has {} epochs (give a larger --epochs)",
                        state.progress.epochs_done
                    ),
                ));
            }
            let mut stored = state.options.clone();
            stored.epochs = requested.epochs;
            stored.time_budget_s = requested.time_budget_s;
            let given = given_settings(args);
            if let Some(field) = requested.differences(&stored).into_iter().find(|f| given.contains(f)) {
                return Err(Error::format(
                    &state_path,
                    format!(
                        "field `options.{field}` differs from the command line's: a resumed run keeps its settings"
                    ),
                ));
            }
            if args.validation_fraction.is_some_and(|f| f != state.data.validation_fraction) {
                return Err(Error::format(
                    &state_path,
                    "field `data.validation_fraction` differs from --validation-fraction",
                ));
            }
            let best_model = match state.progress.best {
                Some(b) if b.epoch < state.progress.epochs_done => {
                    let (best, config) = rpnn::load_model(dir)?;
                    if config.extra.get("epoch").and_then(Value::as_u64) != Some(b.epoch as u64) {
                        return Err(Error::format(
                            dir.join(rpnn::CONFIG_FILE),
                            format!("field `epoch` is not the checkpoint's best epoch {}", b.epoch),
                        ));
                    }
                    best
                }
                _ => model.clone(),
            };
            Some((model, adam, state, stored, best_model))
        }
        None => None,
    };
    let options = resumed.as_ref().map_or(requested.clone(), |r| r.3.clone());
    let validation_fraction = match &resumed {
        Some(r) => r.2.data.validation_fraction,
        None => args.validation_fraction.unwrap_or(DEFAULT_VALIDATION_FRACTION),
    };
    if !(0.0..1.0).contains(&validation_fraction) {
        return Err(Error::invalid("--validation-fraction must be in [0, 1)"));
    }

    // Data: every file checked before anything is written.
    let load_start = std::time::Instant::now();
    let bar = log.progress(0, "volumes");
    let input = StencilInput::from_args(&args.source, args.repnet_models.as_deref())?;
    let mut data = Dataset::load(&args.data, args.materials.materials.as_deref(), &input, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    data.split(validation_fraction)?;
    let heldout = load_heldout(args, &input)?;
    let identity = DataIdentity {
        sets: args.data.clone(),
        stencil_source: input.describe(),
        validation_fraction,
        volumes: data.volumes.len(),
        voxels: data.voxels(),
        fingerprint: data.fingerprint(),
    };
    let (mut model, resume) = match resumed {
        Some((model, adam, state, _, best_model)) => {
            if state.data != identity {
                let field = if state.data.sets != identity.sets { "data.sets" } else { "data.fingerprint" };
                return Err(Error::format(
                    args.resume.as_ref().unwrap().join(CHECKPOINT_DIR).join(STATE_FILE),
                    format!(
                        "field `{field}`: the run was trained on other data ({} volumes, {} voxels of {:?} by {}); \
                         these are {} volumes, {} voxels of {:?} by {}",
                        state.data.volumes,
                        state.data.voxels,
                        state.data.sets,
                        state.data.stencil_source,
                        identity.volumes,
                        identity.voxels,
                        identity.sets,
                        identity.stencil_source
                    ),
                ));
            }
            (model, Some(Resume { adam, progress: state.progress, best_model }))
        }
        None => (
            match &args.init {
                Some(dir) => rpnn::load_model(dir)?.0,
                None => M34::init(options.seed),
            },
            None,
        ),
    };
    let load_s = load_start.elapsed().as_secs_f64();
    let (train_volumes, validation_volumes): (Vec<_>, Vec<_>) = data.volumes.iter().partition(|v| !v.validation);
    let ids = |v: &[&VolumeSamples]| v.iter().map(|v| format!("{}/{}", v.set.display(), v.id)).collect::<Vec<_>>();
    let source_mb: f64 = data.volumes.iter().map(|v| v.source_bytes as f64).sum::<f64>() / 1e6;
    let data_json = json!({
        "sets": args.data, "volumes": data.volumes.len(), "voxels": data.voxels(),
        "train_volumes": ids(&train_volumes), "validation_volumes": ids(&validation_volumes),
        "train_samples": data.samples(false).len(), "validation_samples": data.samples(true).len(),
        "stencil_source": input.describe(), "memory_mb": round3(data.bytes() as f64 / 1e6),
        "stencil_sources_mb": round3(source_mb), "floats_per_voxel": VALUES_PER_VOXEL,
        "load_seconds": round3(load_s), "fingerprint": identity.fingerprint,
    });

    if !out.exists() {
        *created = Some(out.clone());
    }
    std::fs::create_dir_all(&out).map_err(|e| Error::io(&out, e))?;
    let log_path = out.join("log.jsonl");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(resume.is_some())
        .truncate(resume.is_none())
        .open(&log_path)
        .map_err(|e| Error::io(&log_path, e))?;
    let init = args.init.clone();
    let heldout_json =
        heldout.as_ref().map(|h| json!({"sets": args.heldout, "volumes": h.volumes.len(), "voxels": h.voxels()}));
    let mut observer = Epochs {
        heldout: heldout.as_ref().map(|h| SourceCache::new(h, HELDOUT_BUDGET)),
        log: &log,
        log_file: std::io::BufWriter::new(file),
        log_path: log_path.clone(),
        bar: Box::new(|_| {}),
        epoch: 0,
        output: out.clone(),
        config: base_config(args, &out, &options, &input),
        state: CheckpointState {
            progress: Progress { epochs_done: 0, steps: 0, samples: 0, train_seconds: 0.0, best: None },
            adam_steps: 0,
            options: options.clone(),
            data: identity,
        },
    };
    let start = json!({"event": "start", "options": options, "validation_fraction": validation_fraction,
                       "init": init, "resumed_from_epoch": resume.as_ref().map(|r| r.progress.epochs_done),
                       "parameters": model.parameter_count(), "data": data_json, "heldout": heldout_json,
                       "threads": rayon::current_num_threads(), "machine": this_machine()});
    observer.write(&start)?;
    log.event("start", start);

    let summary = train(&mut model, &data, &options, resume, &mut observer)?;
    (observer.bar)(None);

    let mut config = observer.config.clone();
    config.extra.insert(
        "training".into(),
        json!({"options": options, "validation_fraction": validation_fraction,
        "init": init, "data": data_json, "summary": summary, "machine": this_machine(),
        "log": "log.jsonl (every run of this folder, resumed ones appended)"}),
    );
    config.extra.insert("validation_rmse".into(), json!(summary.validation_rmse));
    config.extra.insert("train_rmse".into(), json!(summary.train_rmse));
    config.extra.insert("epoch".into(), json!(summary.best_epoch));
    rpnn::save_model(&out, &model, &config)?;
    let done = json!({"event": "done", "summary": summary, "model": out});
    observer.write(&done)?;
    log.event("done", done);
    Ok(())
}

/// The --heldout sets, read like the training sets (same stencils and materials). A folder that is
/// also a --data folder is refused: its volumes would not be held out.
fn load_heldout(args: &Args, input: &StencilInput) -> Result<Option<Dataset>> {
    if args.heldout.is_empty() {
        return Ok(None);
    }
    let canonical = |d: &Path| std::fs::canonicalize(d).unwrap_or_else(|_| d.to_path_buf());
    for h in &args.heldout {
        if args.data.iter().any(|d| canonical(d) == canonical(h)) {
            return Err(Error::format(h, "is a --data folder too: a held-out set must not be trained on"));
        }
    }
    Ok(Some(Dataset::load(&args.heldout, args.materials.materials.as_deref(), input, &mut |_, _| {})?))
}

/// The config of the trained model, before the run's results are added.
fn base_config(args: &Args, out: &Path, options: &TrainOptions, input: &StencilInput) -> ModelConfig {
    let mut config = ModelConfig::untrained(options.seed);
    if let Some(init) = &args.init {
        config.extra.insert("initialisation".into(), json!({"from_model": init}));
    }
    config.name =
        args.name.clone().unwrap_or_else(|| out.file_name().map_or("m34".into(), |n| n.to_string_lossy().into_owned()));
    config.trained = true;
    config.description = format!(
        "m34 trained by train-rpnn on {} stencils of {} against Monte Carlo ground truth: loss {:?}, \
         Adam lr {} ({:?}), batch {}, seed {}",
        input.describe(),
        args.data.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", "),
        options.loss,
        options.learning_rate,
        options.schedule,
        options.batch_size,
        options.seed
    );
    config
}

/// Updates the epoch's progress bar: Some((position, message)), or None to clear it.
type EpochBar = Box<dyn Fn(Option<(u64, String)>)>;

struct Epochs<'a> {
    log: &'a Log,
    log_file: std::io::BufWriter<std::fs::File>,
    log_path: PathBuf,
    /// The epoch's progress bar: Some((position, message)) updates it, None clears it.
    bar: EpochBar,
    epoch: usize,
    output: PathBuf,
    config: ModelConfig,
    /// The checkpoint's state, its progress updated after every epoch.
    state: CheckpointState,
    /// The --heldout sets' stencil sources, kept between epochs.
    heldout: Option<SourceCache<'a>>,
}

impl Epochs<'_> {
    fn write(&mut self, v: &Value) -> Result<()> {
        writeln!(self.log_file, "{v}").and_then(|_| self.log_file.flush()).map_err(|e| Error::io(&self.log_path, e))
    }

    fn config_of(&self, report: &EpochReport, checkpoint: bool) -> ModelConfig {
        let mut config = self.config.clone();
        config.extra.insert("epoch".into(), json!(report.epoch));
        config.extra.insert("validation_rmse".into(), json!(report.validation_rmse));
        config.extra.insert("train_rmse".into(), json!(report.train_rmse));
        if checkpoint {
            config.extra.insert("checkpoint".into(), json!("weights after the latest epoch"));
        }
        config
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

    fn step(&mut self, samples_done: usize, batch_loss: f64) {
        (self.bar)(Some((samples_done as u64, format!("epoch {} loss {:.5}", self.epoch, batch_loss))));
    }

    fn epoch_end(&mut self, report: &EpochReport, model: &M34, adam: &Adam, progress: &Progress) -> Result<()> {
        (self.bar)(None);
        // The best model first: a checkpoint never names a best epoch whose weights are missing.
        if report.best {
            rpnn::save_model(&self.output, model, &self.config_of(report, false))?;
        }
        self.state.progress = progress.clone();
        self.state.adam_steps = adam.t;
        save_checkpoint(&self.output, model, &self.config_of(report, true), adam, &self.state)?;
        let mut line = serde_json::to_value(report).expect("serialisable");
        line["event"] = json!("epoch");
        if let Some(cache) = &mut self.heldout {
            let start = std::time::Instant::now();
            let score = cache.score(model)?.pooled;
            line["heldout"] = json!(score);
            line["heldout_e_true"] = json!(score.e_true);
            line["heldout_de2000"] = json!(score.de2000_mean);
            line["heldout_seconds"] = json!(start.elapsed().as_secs_f64());
        }
        self.write(&line)?;
        self.log.event("epoch", line);
        Ok(())
    }
}

fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}
