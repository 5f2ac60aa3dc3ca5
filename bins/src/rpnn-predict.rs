//! `rpnn-predict`: the m34 appearance network (Rittig et al. 2021) on stencils of query-stencils.

use clap::{Parser, Subcommand};
use printvol::log::{Log, run_tool_naming};
use printvol::materials::CHANNELS;
use printvol::rpnn::{self, M34, ModelConfig, Precision};
use printvol::stencil::{StencilReader, VALUES_PER_VOXEL};
use printvol::{Error, Result, io::npy};
use printvol_bins::{QuietArg, SeedArg, ShardArg};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Predicts the appearance (linear RGB) of surface voxels with the m34 network of Rittig et al.
/// 2021 (docs/rpnn.md §3): one network, evaluated once per colour channel on that channel's
/// stencil.
///
///   rpnn-predict --model DIR --stencils PREFIX -o OUT.npy   writes (N, 3) float32
///   rpnn-predict params                                      prints the parameter count last
///   rpnn-predict init --seed N -o DIR                         writes an UNTRAINED model
///
/// A model is a folder with config.json and weights.safetensors (tensors W1 b1 W2 b2 A P p Q q D1
/// d1 D2 d2 D3 d3, float32, kernels (in, out)).
#[derive(Parser)]
#[command(name = "rpnn-predict", version, verbatim_doc_comment, args_conflicts_with_subcommands = true)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,

    /// Model folder (config.json + weights.safetensors).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,

    /// Stencil prefix of query-stencils: reads PREFIX_stencils.npy (and checks PREFIX_positions.npy);
    /// `-` reads the stencils' .npy from standard input (query-stencils -o - | rpnn-predict
    /// --stencils - ...), block by block.
    #[arg(long, value_name = "PREFIX")]
    stencils: Option<PathBuf>,

    /// Arithmetic of the network: f32 (the reference, the same on every machine) or bf16 (the
    /// encoder's and level block's products in bf16 on Intel AMX, about 5× faster; fails where the
    /// CPU has no AMX).
    #[arg(long, default_value = "f32", value_parser = ["f32", "bf16"])]
    precision: String,

    /// Only the rows Shard::range(N) of the stencils (a file's or a stream's): the output holds
    /// those rows; merge-shards --kind plain joins the n outputs.
    #[command(flatten)]
    shard: ShardArg,

    #[command(flatten)]
    quiet: QuietArg,

    /// Output appearance: (N, 3) float32 linear RGB, in the stencils' order.
    #[arg(short = 'o', long = "output", value_name = "OUT.npy")]
    output: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Prints the layers and the parameter count of m34 (706,861), the count last.
    Params,
    /// Writes a model with the reference initialisation (TruncatedNormal(0, 0.006) at ±2σ, zero
    /// biases), marked untrained in its config.json: for running the pipeline before training.
    Init {
        #[command(flatten)]
        seed: SeedArg,
        /// Output model folder (created).
        #[arg(short = 'o', long = "output", value_name = "DIR")]
        output: PathBuf,
    },
}

/// Voxels read and evaluated per block (36 MB of stencils).
const BLOCK: usize = 1024;

fn main() -> ExitCode {
    let args = Args::parse();
    run_tool_naming(&[("precision", "--precision")], || match &args.command {
        Some(Command::Params) => {
            let model = M34::zeros();
            for (name, shape, _) in model.tensors() {
                println!("{name}\t{shape:?}");
            }
            println!("{}", model.parameter_count());
            Ok(())
        }
        Some(Command::Init { seed: SeedArg { seed }, output }) => {
            let log = Log::new("rpnn-predict", args.quiet.quiet);
            let model = M34::init(*seed);
            let config = ModelConfig::untrained(*seed);
            // Built under a temporary name beside DIR and renamed at the end: a failure leaves nothing.
            let folder = printvol::io::atomic::OutputFolder::create(output)?;
            rpnn::save_model(folder.path(), &model, &config)?;
            folder.commit()?;
            log.event(
                "init",
                json!({"model": output, "name": config.name, "trained": false, "parameters": model.parameter_count()}),
            );
            Ok(())
        }
        None => predict(&args),
    })
}

fn predict(args: &Args) -> Result<()> {
    let need = |v: &Option<PathBuf>, flag: &str| {
        v.clone().ok_or_else(|| Error::invalid(format!("{flag} is required (or use the params or init subcommand)")))
    };
    let (model_dir, prefix, output) =
        (need(&args.model, "--model")?, need(&args.stencils, "--stencils")?, need(&args.output, "-o")?);
    let log = Log::new("rpnn-predict", args.quiet.quiet);
    let (model, config) = rpnn::load_model(&model_dir)?;
    let precision = Precision::parse(&args.precision)?;
    let pass = precision.pass(&model)?;
    if !config.trained {
        log.event(
            "warning",
            json!({"message": format!("model {} is UNTRAINED: its predictions are meaningless", config.name)}),
        );
    }
    let mut reader = if prefix.as_os_str() == "-" { StencilReader::stdin()? } else { StencilReader::open(&prefix)? };
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.is_dir()
    {
        return Err(Error::format(dir, "the output folder does not exist"));
    }
    if let Some(shard) = args.shard.shard {
        let range = shard.nonempty_range(reader.len(), "rows", "stencils")?;
        reader.restrict(range)?;
    }
    let n = reader.len();
    printvol::limits::check_allocation(
        &format!("the appearance of {n} voxels"),
        reader.path(),
        n as u128 * (CHANNELS * std::mem::size_of::<f32>()) as u128,
    )?;
    let mut appearance = vec![0f32; n * CHANNELS];
    let bar = log.progress(n as u64, "appearance");
    let start = Instant::now();
    let (mut block, mut done) = (Vec::with_capacity(BLOCK * VALUES_PER_VOXEL), 0);
    let mut network_s = 0.0;
    loop {
        let count = reader.read_block(BLOCK, &mut block)?;
        if count == 0 {
            break;
        }
        let t = Instant::now();
        // (voxel, channel) rows of 2,916 floats map to (N, 3) outputs in the same order.
        pass.predict_into(&block, &mut appearance[done * CHANNELS..(done + count) * CHANNELS]);
        network_s += t.elapsed().as_secs_f64();
        done += count;
        bar.inc(count as u64);
    }
    bar.finish_and_clear();
    npy::write_array(&output, &[n, CHANNELS], &appearance)?;
    let seconds = start.elapsed().as_secs_f64();
    log.event(
        "predict",
        json!({"model": model_dir, "name": config.name, "trained": config.trained, "stencils": reader.path(), "n": n,
               "evaluations": n * CHANNELS, "precision": precision.name(), "shard": args.shard.shard.map(|s| s.to_string()), "seconds": seconds, "network_s": network_s,
               "evaluations_per_s": (n * CHANNELS) as f64 / network_s.max(1e-9), "threads": rayon::current_num_threads(),
               "output": output}),
    );
    Ok(())
}
