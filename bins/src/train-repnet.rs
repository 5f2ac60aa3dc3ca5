//! `train-repnet`: trains, queries and renders the thesis's representation network (§3.1, §5.1–5.3).

use clap::{Args as ClapArgs, Parser, Subcommand};
use printvol::io::atomic::OutputFolder;
use printvol::io::npy::{read_array_shaped, write_array};
use printvol::log::{Log, run_tool_naming};
use printvol::repnet::config::RepresentationConfig;
use printvol::repnet::data::{Channel, image_data, pyramid_data};
use printvol::repnet::model::Representation;
use printvol::repnet::train::{LevelMetrics, TrainingDone, level_metrics, subsample};
use printvol::repnet::{Domain, GridData, Model, SamplePlan, TrainOptions, train};
use printvol::surface::Positions;
use printvol::{Error, Result};
use printvol_bins::{QuietArg, SeedArg};
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Trains the representation network of the thesis on an image, a set of blurred images or a
/// volume's blur pyramid, and queries it.
///
/// Configs use the thesis's JSON keys (Appendix A.2, Table A.1) plus ours (input_dimensions,
/// epochs, restarts, super_sampling, output_range); data/configs/repnet/table-5.*.json ship the
/// thesis's settings. A model is a folder: config.json (the config, the grid, the levels and the
/// output normalisation) and weights.safetensors (dense_NN/kernel (fan-in, outputs) and
/// dense_NN/bias, float32, loadable with numpy/safetensors).
#[derive(Parser)]
#[command(name = "train-repnet", version, verbatim_doc_comment)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Prints the network's layers (and a grid's levels) and, as the last line, its trainable
    /// parameter count. A `grid` config's size depends on the grid: give --shape.
    Params {
        #[arg(long, value_name = "C.json")]
        config: PathBuf,
        /// The represented grid's shape in cells, z,y,x (or H,W); needed for a `grid` config.
        #[arg(long, value_name = "N,N[,N]", value_delimiter = ',')]
        shape: Option<Vec<usize>>,
    },
    /// Trains on one PNG (8-bit values / 255); with --levels on its Gaussian blurs (SD in pixels).
    /// Writes DIR/config.json, DIR/weights.safetensors, DIR/log.jsonl and DIR/prediction.npy:
    /// float32 (H, W, 3) in [0, 1], or (L, H, W, 3) with --levels.
    Image {
        #[arg(long, value_name = "X.png")]
        image: PathBuf,
        /// Gaussian SDs in pixels of the levels to represent, e.g. 0,1,2,4,8 (thesis Table 5.3).
        #[arg(long, value_name = "SD,SD,...", value_delimiter = ',')]
        levels: Option<Vec<f64>>,
        #[command(flatten)]
        train: TrainArgs,
    },
    /// Trains on one colour channel (0/r, 1/g, 2/b; or `all`: one network with 6 outputs) of a
    /// blur-pyramid output: float32 (3, 9, z, y, x, 2), (σs, σa) in 1/mm, sidecar P.json.
    Volume {
        #[arg(long, value_name = "P.npy")]
        pyramid: PathBuf,
        #[arg(long, value_name = "C")]
        channel: Channel,
        /// Train level l only on the voxels the level-l stencils (9 × 3 × 6 cells of 2^l voxels)
        /// of these surface voxels reach: (N, 3) int32 (z, y, x), e.g. surface-voxels' positions.npy.
        #[arg(long, value_name = "positions.npy")]
        surface: Option<PathBuf>,
        #[command(flatten)]
        train: TrainArgs,
    },
    /// Errors per level of a trained volume model against its pyramid, over the whole volume and,
    /// with --surface, over the region the stencils of those voxels reach. Prints one JSON line
    /// (nrmse = RMSE / max of the channel's training data, per output, averaged over outputs in
    /// the square) and a table.
    Eval {
        #[arg(long, value_name = "DIR")]
        model: PathBuf,
        #[arg(long, value_name = "P.npy")]
        pyramid: PathBuf,
        #[arg(long, value_name = "C")]
        channel: Channel,
        #[arg(long, value_name = "positions.npy")]
        surface: Option<PathBuf>,
        /// Evaluate at most N random cells per level and set (default: all cells).
        #[arg(long, value_name = "N")]
        max_cells: Option<usize>,
        #[command(flatten)]
        seed: SeedArg,
    },
    /// (N, O) float32 de-normalised values (σs, σa in 1/mm) at the centres of the voxels (or
    /// pixels) of P.npy, (N, d) int32 (z, y, x), at blur level L.
    Query {
        #[arg(long, value_name = "DIR")]
        model: PathBuf,
        #[arg(long, value_name = "P.npy")]
        positions: PathBuf,
        #[arg(long, value_name = "L")]
        level: usize,
        #[arg(short, long, value_name = "OUT.npy")]
        output: PathBuf,
    },
    /// The represented grid at level L as a dense float32 (z, y, x, O) (or (H, W, O)) array.
    Render {
        #[arg(long, value_name = "DIR")]
        model: PathBuf,
        #[arg(long, value_name = "L")]
        level: usize,
        #[arg(short, long, value_name = "OUT.npy")]
        output: PathBuf,
    },
}

#[derive(ClapArgs)]
struct TrainArgs {
    #[arg(long, value_name = "C.json")]
    config: PathBuf,
    /// Epochs (default: the config's `epochs`); with --samples or --time-budget an upper limit.
    #[arg(long, value_name = "N")]
    epochs: Option<usize>,
    /// Train on exactly N samples with the learning-rate schedule scaled to them: the
    /// reproducible budget (the same seed and N give the same weights on any machine, at any
    /// load and thread count). Accepts 1e6-style numbers.
    #[arg(long, value_name = "N", value_parser = parse_samples)]
    samples: Option<u64>,
    /// Train for S seconds with the learning-rate schedule scaled to the budget (the weights
    /// depend on the machine's speed and load; the `done` record logs the samples reached).
    /// With --samples as well, training ends at whichever comes first.
    #[arg(long, value_name = "S")]
    time_budget: Option<f64>,
    #[command(flatten)]
    seed: SeedArg,
    /// Override the config's batch_size.
    #[arg(long, value_name = "N")]
    batch_size: Option<usize>,
    /// Override the config's learning_rate.
    #[arg(long, value_name = "X")]
    learning_rate: Option<f64>,
    /// Start from the weights of this model folder (same architecture), e.g. another channel's.
    #[arg(long, value_name = "DIR")]
    init: Option<PathBuf>,
    /// Write DIR/checkpoint/ this often (seconds) during training.
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    checkpoint_every: f64,
    /// Evaluate PSNR per level about this often (seconds), on at most --eval-cells cells.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    eval_every: f64,
    #[arg(long, default_value_t = 65536, value_name = "N")]
    eval_cells: usize,
    /// Bandwidth-matched sample counts: level l is sampled once per stride^d cells per epoch on
    /// average, stride = max(1, F·SD_l) (F = 0.5: a grid of stride SD/2), drawn afresh each epoch.
    #[arg(long, value_name = "F", num_args = 0..=1, default_missing_value = "0.5")]
    bandwidth_sampling: Option<f64>,
    /// The least samples per level and epoch with --bandwidth-sampling.
    #[arg(long, default_value_t = 65536, value_name = "N")]
    min_level_samples: usize,
    #[command(flatten)]
    quiet: QuietArg,
    #[arg(short, long, value_name = "DIR")]
    output: PathBuf,
}

/// A positive sample count, as an integer or in 1e6 / 2.5e7 notation.
fn parse_samples(s: &str) -> std::result::Result<u64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("{s:?} is not a number of samples"))?;
    if !(v.is_finite() && v >= 1.0 && v.fract() == 0.0 && v <= u64::MAX as f64) {
        return Err(format!("{s:?}: the sample budget must be a positive whole number"));
    }
    Ok(v as u64)
}

fn read_config(args: &TrainArgs) -> Result<RepresentationConfig> {
    let mut config = RepresentationConfig::read(&args.config)?;
    config.set_optimiser(args.batch_size, args.learning_rate);
    config.validate().map_err(|e| Error::invalid(format!("{}: {e}", args.config.display())))?;
    if let Some(s) = args.time_budget
        && !(s.is_finite() && s > 0.0)
    {
        return Err(Error::invalid("--time-budget must be a positive number of seconds"));
    }
    if args.epochs == Some(0) {
        return Err(Error::invalid("--epochs must be at least 1"));
    }
    Ok(config)
}

fn run_training(
    kind: &str,
    source: &Path,
    data: GridData,
    names: Vec<String>,
    args: &TrainArgs,
    config: RepresentationConfig,
    region: Option<Vec<Vec<u32>>>,
) -> Result<(Model, OutputFolder)> {
    let log = Log::new("train-repnet", args.quiet.quiet);
    let domain = Domain {
        kind: kind.into(),
        shape: data.shape.clone(),
        level_sd: data.level_sd.clone(),
        output_max: data.output_max(),
        output_names: names,
        source: source.display().to_string(),
        zero_faces: data.zero_faces,
    };
    let mut model = Model::new(&config, domain, args.seed.seed)
        .map_err(|e| Error::invalid(format!("{}: {e}", args.config.display())))?;
    if let Some(init) = &args.init {
        let other = Model::load(init)?;
        let same = match (&other.representation, &model.representation) {
            (Representation::Mlp(a), Representation::Mlp(b)) => {
                a.config.layer_shapes(a.dims) == b.config.layer_shapes(b.dims) && a.params.len() == b.params.len()
            }
            (Representation::Grid(a), Representation::Grid(b)) => {
                a.levels == b.levels && a.params.len() == b.params.len()
            }
            _ => false,
        };
        if !same {
            return Err(Error::format(
                init.join("config.json"),
                format!(
                    "--init: the model's architecture ({}, {} parameters) differs from the config's ({}, {})",
                    other.representation.kind(),
                    other.representation.parameter_count(),
                    model.representation.kind(),
                    model.representation.parameter_count()
                ),
            ));
        }
        *model.representation.params_mut() = other.representation.params().to_vec();
    }
    let epochs = match (args.epochs, args.time_budget.is_some() || args.samples.is_some()) {
        (Some(n), _) => n,
        (None, true) => usize::MAX / 2,
        (None, false) => config.training().epochs,
    };
    // Built under a temporary name beside --output and moved there by the caller's commit; on an
    // error or an interrupt nothing is left.
    let folder = OutputFolder::create(&args.output)?;
    let out = folder.path();
    let log_path = out.join("log.jsonl");
    let mut log_file = std::io::BufWriter::new(std::fs::File::create(&log_path).map_err(|e| Error::io(&log_path, e))?);
    let options = TrainOptions {
        epochs,
        time_budget_s: args.time_budget,
        sample_budget: args.samples,
        seed: args.seed.seed,
        checkpoint_dir: Some(out.join("checkpoint")),
        checkpoint_every_s: args.checkpoint_every,
        eval_every_s: args.eval_every,
        eval_cells: args.eval_cells,
        quiet: args.quiet.quiet,
        plan: SamplePlan {
            region,
            bandwidth_stride: args.bandwidth_sampling,
            min_level_samples: args.min_level_samples,
        },
        eval_region: None,
    };
    log.event("start", json!({"kind": kind, "source": source, "shape": data.shape, "levels": data.level_sd, "representation": config.kind(), "parameters": model.representation.parameter_count(), "bytes": 4 * model.representation.parameter_count(), "config": config.to_value()}));
    let mut sink = |v: &Value| -> Result<()> {
        writeln!(log_file, "{v}").and_then(|_| log_file.flush()).map_err(|e| Error::io(&log_path, e))
    };
    let summary = train(&mut model, &data, &options, &log, &mut sink)?;
    model.save(out)?;
    let record = serde_json::to_value(TrainingDone::of(&summary)).map_err(|e| Error::invalid(e.to_string()))?;
    sink(&record)?;
    log.event("done", record);
    let _ = std::fs::remove_dir_all(out.join("checkpoint"));
    Ok((model, folder))
}

/// The surface voxels in `path` ((N, 3) int32 (z, y, x)), inside the volume of `data`.
fn read_surface(path: &Path, data: &GridData) -> Result<Vec<[usize; 3]>> {
    let &[nz, ny, nx] = data.shape.as_slice() else {
        return Err(Error::invalid("--surface needs a volume"));
    };
    let centres = Positions::read(path, Some([nz, ny, nx]))?.indices();
    if centres.is_empty() {
        return Err(Error::format(path, "no surface voxels"));
    }
    Ok(centres)
}

/// Prints dense layers: (inputs, whether the encoded input (E values) is appended, outputs).
fn print_layers(shapes: &[(usize, bool, usize)], e: usize) {
    for (i, (inputs, skip, outputs)) in shapes.iter().enumerate() {
        let fan_in = inputs + if *skip { e } else { 0 };
        println!(
            "dense_{i:02}: {fan_in} -> {outputs}{} ({} parameters)",
            if *skip { " (skip: + encoded input)" } else { "" },
            fan_in * outputs + outputs
        );
    }
}

/// The library settings this tool's flags set, for its error messages.
const FLAGS: &[(&str, &str)] = &[("levels", "--levels")];

fn main() -> ExitCode {
    run_tool_naming(FLAGS, || match Cli::parse().command {
        Command::Params { config, shape } => match RepresentationConfig::read(&config)? {
            RepresentationConfig::Mlp(c) => {
                let dims = c.dims_or(if c.output_dimensions == 3 { 2 } else { 3 });
                let e = c.encoded_size(dims);
                println!("input dimensions {dims}, encoded inputs {e}");
                print_layers(&c.layer_shapes(dims), e);
                println!("{}", c.parameter_count(dims));
                Ok(())
            }
            RepresentationConfig::Grid(g) => {
                let Some(shape) = shape.filter(|s| (s.len() == 2 || s.len() == 3) && !s.contains(&0)) else {
                    return Err(Error::invalid(format!(
                        "{}: a grid's size depends on the grid: give --shape z,y,x (or H,W), not empty",
                        config.display()
                    )));
                };
                let total = g.parameter_count(&shape)?;
                let f = g.encoding.features_per_level;
                for (k, l) in g.levels_for(&shape)?.iter().enumerate() {
                    println!(
                        "grid_{k:02}: spacing {} cells, nodes {:?}, {} {} entries × {f} features ({} parameters)",
                        l.spacing,
                        l.nodes,
                        if l.hashed { "hashed into" } else { "dense," },
                        l.entries,
                        l.entries * f
                    );
                }
                let inputs = g.decoder_inputs();
                println!("decoder inputs {inputs} (G·F prefiltered features + G prefilter factors)");
                let mut shapes = vec![(inputs, false, g.network.width)];
                shapes.extend((1..g.network.hidden_layers).map(|_| (g.network.width, false, g.network.width)));
                shapes.push((g.network.width, false, g.network.output_dimensions));
                print_layers(&shapes, 0);
                println!("size {} bytes (float32)", 4 * total);
                println!("{total}");
                Ok(())
            }
        },
        Command::Image { image, levels, train } => {
            let config = read_config(&train)?;
            let with_levels = levels.is_some();
            let levels = levels.unwrap_or_else(|| vec![0.0]);
            let data = image_data(&image, &levels)?;
            let names = vec!["R".into(), "G".into(), "B".into()];
            let (model, folder) = run_training("image", &image, data, names, &train, config, None)?;
            let (h, w) = (model.domain.shape[0], model.domain.shape[1]);
            let mut all = Vec::with_capacity(levels.len() * h * w * 3);
            for l in 0..levels.len() {
                all.extend(model.render(l).into_iter().map(|v| v.clamp(0.0, 1.0)));
            }
            let path = folder.path().join("prediction.npy");
            if with_levels {
                write_array(&path, &[levels.len(), h, w, 3], &all)?;
            } else {
                write_array(&path, &[h, w, 3], &all)?;
            }
            folder.commit()
        }
        Command::Volume { pyramid, channel, surface, train } => {
            let config = read_config(&train)?;
            let data = pyramid_data(&pyramid, channel)?;
            let centres = surface.as_deref().map(|path| read_surface(path, &data)).transpose()?;
            let region = data.training_region(centres.as_deref())?;
            run_training("volume", &pyramid, data, channel.output_names(), &train, config, region)?.1.commit()
        }
        Command::Eval { model, pyramid, channel, surface, max_cells, seed: SeedArg { seed } } => {
            let m = Model::load(&model)?;
            let data = pyramid_data(&pyramid, channel)?;
            if data.shape != m.domain.shape || data.outputs != m.outputs() || data.level_sd != m.domain.level_sd {
                return Err(Error::invalid(format!(
                    "{}: the pyramid ({:?}, {} outputs) is not what the model represents ({:?}, {} outputs)",
                    pyramid.display(),
                    data.shape,
                    data.outputs,
                    m.domain.shape,
                    m.outputs()
                )));
            }
            let max = max_cells.unwrap_or(usize::MAX);
            // A pyramid's zero faces are no part of what the model represents.
            let all = data.represented_cells();
            let t0 = std::time::Instant::now();
            let whole: Vec<LevelMetrics> = (0..data.levels())
                .map(|l| level_metrics(&m, &data, l, &subsample(&all, max, seed, 100 + l as u64)))
                .collect();
            let region = match &surface {
                Some(path) => {
                    let r = data.stencil_region(&read_surface(path, &data)?)?;
                    let sizes: Vec<usize> = r.iter().map(Vec::len).collect();
                    let metrics: Vec<LevelMetrics> = r
                        .iter()
                        .enumerate()
                        .map(|(l, cells)| {
                            let pool: Vec<usize> = cells.iter().map(|&c| c as usize).collect();
                            level_metrics(&m, &data, l, &subsample(&pool, max, seed, 200 + l as u64))
                        })
                        .collect();
                    Some((metrics, sizes))
                }
                None => None,
            };
            let nrmse = |v: &[LevelMetrics]| v.iter().map(|x| (x.nrmse * 1e6).round() / 1e6).collect::<Vec<f64>>();
            let pooled = |v: &[LevelMetrics]| (v.iter().map(|x| x.mse).sum::<f64>() / v.len() as f64).sqrt();
            let record = json!({
                "event": "eval", "model": model, "pyramid": pyramid, "cells": data.cells(),
                "nrmse": nrmse(&whole), "nrmse_all_levels": pooled(&whole),
                "region_nrmse": region.as_ref().map(|(r, _)| nrmse(r)),
                "region_nrmse_all_levels": region.as_ref().map(|(r, _)| pooled(r)),
                "region_cells": region.as_ref().map(|(_, s)| s.clone()),
                "seconds": t0.elapsed().as_secs_f64(),
            });
            println!("{record}");
            println!("level  SD   nRMSE(volume)  nRMSE(region)  region cells");
            for (l, w) in whole.iter().enumerate() {
                let (r, c) = match &region {
                    Some((r, s)) => (format!("{:.4}", r[l].nrmse), s[l].to_string()),
                    None => ("-".into(), "-".into()),
                };
                println!("{l:>5}  {:<4} {:>13.4}  {r:>13}  {c:>12}", data.level_sd[l], w.nrmse);
            }
            Ok(())
        }
        Command::Query { model, positions, level, output } => {
            let m = Model::load(&model)?;
            if level >= m.levels() {
                return Err(Error::invalid(format!("--level {level}: the model has levels 0…{}", m.levels() - 1)));
            }
            let d = m.dims();
            let cells: Vec<i32> = if let [z, y, x] = m.domain.shape[..] {
                // Voxels of a volume: surface positions.
                Positions::read(&positions, Some([z, y, x]))?.rows.concat()
            } else {
                // Pixels of an image, (N, 2).
                let p = read_array_shaped::<i32>(&positions, &[None, Some(d)])?;
                for (k, &i) in p.data.iter().enumerate() {
                    if i < 0 || i as usize >= m.domain.shape[k % d] {
                        return Err(Error::format(
                            &positions,
                            format!(
                                "row {}: position {:?} is out of range: outside the grid {:?}",
                                k / d,
                                &p.data[k / d * d..k / d * d + d],
                                m.domain.shape
                            ),
                        ));
                    }
                }
                p.data
            };
            let cells: Vec<i64> = cells.iter().map(|&i| i as i64).collect();
            let values = m.query_cells(&cells, level);
            write_array(&output, &[cells.len() / d, m.outputs()], &values)
        }
        Command::Render { model, level, output } => {
            let m = Model::load(&model)?;
            if level >= m.levels() {
                return Err(Error::invalid(format!("--level {level}: the model has levels 0…{}", m.levels() - 1)));
            }
            let mut shape = m.domain.shape.clone();
            shape.push(m.outputs());
            write_array(&output, &shape, &m.render(level))
        }
    })
}
