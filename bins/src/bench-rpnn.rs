//! `bench-rpnn`: throughput of the appearance network m34 (inference as rpnn-predict runs it,
//! training steps as train-rpnn runs them, and the bf16 inference pass on AMX where the CPU has
//! it) against the machine's own matrix-product ceiling.

use clap::Parser;
use printvol::Error;
use printvol::log::{Log, run_tool};
use printvol::materials::{AIR, Materials};
use printvol::nn::Dense;
use printvol::nn::adam::Adam;
use printvol::rng::Pcg32;
use printvol::rpnn::{self, INPUTS, LEVEL_VALUES, LEVELS, M34, M34Bf16, STATE};
use printvol_bins::SeedArg;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Measures, on all threads of rayon's pool (RAYON_NUM_THREADS to change it):
///
///   gemm      the rate (GFLOP/s) of the matrix product the network's dense layers use (the
///             `gemm` crate through printvol::nn) on a 2000 × 480 × 480 f32 product: the ceiling
///   predict   evaluations/s of M34::predict (what rpnn-predict runs) on --predict-n stencils
///   train     samples/s of one training step, M34::mse_gradient on --train-batch stencils plus
///             the Adam step (as train-rpnn runs it)
///   bf16      where the CPU has AMX-BF16: the bf16 product's rate (2048 × 480 × 480 in blocks
///             of 256 rows) and evaluations/s of M34Bf16::predict_into, the inference pass with
///             bf16 products, with its largest and RMS difference from the f32 outputs
///
/// and each pass's fraction of the ceiling: rate × FLOPs per evaluation (from the layer shapes;
/// forward + backward for training) / gemm FLOP/s. Each figure is the fastest of --repeats runs
/// after one warm-up run (other jobs on the cores only slow runs down). Stencils are random
/// mixtures of the printer's materials (thesis Table 3.1, σs and σa of a random channel, a fifth of
/// the cells air), so the activations have the magnitudes of real stencils. A markdown table goes
/// to standard output, one JSON line per measurement to standard error.
#[derive(Parser)]
#[command(name = "bench-rpnn", version, verbatim_doc_comment)]
struct Cli {
    /// Model folder (default: data/models/m34 of the repository if present, else the untrained
    /// reference initialisation with --seed).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Stencils per predict call.
    #[arg(long, default_value_t = 20_000, value_name = "N")]
    predict_n: usize,
    /// Stencils per training step (train-rpnn's batch size).
    #[arg(long, default_value_t = rpnn::train::BATCH_SIZE, value_name = "N")]
    train_batch: usize,
    /// Rows of the reference product (M of M × 480 × 480).
    #[arg(long, default_value_t = 2000, value_name = "M")]
    gemm_rows: usize,
    /// Timed runs per measurement (the fastest is reported).
    #[arg(long, default_value_t = 5, value_name = "R")]
    repeats: usize,
    /// Measure only the ceiling and this pass (for profiling one of them).
    #[arg(long, value_enum, value_name = "PASS")]
    only: Option<Pass>,
    #[command(flatten)]
    seed: SeedArg,
    /// Also write the measurements as JSON lines here.
    #[arg(long, value_name = "OUT.jsonl")]
    json: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Pass {
    Predict,
    /// The bf16 predict alone (the f32 outputs it is compared with run once, untimed).
    PredictBf16,
    Train,
}

/// The CPU's model name and the flags that matter for f32 and bf16 products.
fn machine() -> Value {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let flags = field("flags").unwrap_or_default();
    let wanted = ["avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16"];
    let present: Vec<&str> = wanted.iter().copied().filter(|f| flags.split_whitespace().any(|x| x == *f)).collect();
    let this = printvol::evaluation::summary::this_machine();
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    json!({
        "cpu": this.cpu,
        "logical_cpus": this.cores,
        "threads": rayon::current_num_threads(),
        "flags": present,
        "loadavg_at_start": load.split_whitespace().take(3).collect::<Vec<_>>().join(" "),
    })
}

/// Runs `f` once to warm up, then `repeats` times; the fastest run's seconds (0 repeats: the
/// warm-up's).
fn fastest(repeats: usize, mut f: impl FnMut()) -> f64 {
    let t = Instant::now();
    f();
    if repeats == 0 {
        return t.elapsed().as_secs_f64();
    }
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Rows of the bf16 reference product.
const AMX_ROWS: usize = 2048;

/// The rate (FLOP/s) of the AMX bf16 product as [`M34Bf16`] runs it: blocks of 256 × 480 × 480,
/// one per rayon task.
fn amx_ceiling(repeats: usize) -> f64 {
    use printvol::nn::amx::{Aligned, PackedBf16, matmul_bf16, to_bf16};
    use rayon::prelude::*;
    const BLOCK: usize = 256;
    let mut rng = Pcg32::new(7, 3);
    let weight: Vec<f32> = (0..STATE * STATE).map(|_| rng.range(-0.05, 0.05) as f32).collect();
    let mut w = PackedBf16::zeros(STATE, STATE);
    w.set(0, &weight, STATE, STATE);
    let blocks: Vec<(Aligned<u16>, std::sync::Mutex<Aligned<f32>>)> = (0..AMX_ROWS / BLOCK)
        .map(|_| {
            let mut a = Aligned::<u16>::zeros(BLOCK * STATE);
            a.as_mut_slice().iter_mut().for_each(|v| *v = to_bf16(rng.range(0.0, 1.0) as f32));
            (a, std::sync::Mutex::new(Aligned::<f32>::zeros(BLOCK * STATE)))
        })
        .collect();
    let s = fastest(repeats.max(50), || {
        blocks.par_iter().for_each(|(a, c)| {
            let mut c = c.lock().unwrap();
            matmul_bf16(BLOCK, STATE, a.as_slice(), STATE, &w, c.as_mut_slice(), STATE, false);
        })
    });
    2.0 * (AMX_ROWS * STATE * STATE) as f64 / s
}

/// `n` stencils: per cell a mixture of two random materials, or air, in one random channel.
fn stencils(n: usize, seed: u64) -> Vec<f32> {
    let materials = Materials::thesis_table();
    let list: Vec<_> = materials.list().filter(|m| m.label != AIR).collect();
    let mut rng = Pcg32::keyed(seed, [0x42524E4E, 0, 0]);
    let mut x = vec![0f32; n * INPUTS];
    for stencil in x.chunks_exact_mut(INPUTS) {
        let channel = (rng.next_u32() % 3) as usize;
        for cell in stencil.chunks_exact_mut(2) {
            if rng.uniform() < 0.2 {
                continue;
            }
            let a = list[rng.next_u32() as usize % list.len()].coefficients(channel);
            let b = list[rng.next_u32() as usize % list.len()].coefficients(channel);
            let w = rng.uniform();
            cell[0] = (w * a.0 + (1.0 - w) * b.0) as f32;
            cell[1] = (w * a.1 + (1.0 - w) * b.1) as f32;
        }
    }
    debug_assert_eq!(INPUTS, LEVELS * LEVEL_VALUES);
    x
}

fn main() -> ExitCode {
    run_tool(|| {
        let cli = Cli::parse();
        if cli.predict_n == 0 || cli.train_batch == 0 || cli.gemm_rows == 0 {
            return Err(Error::invalid("--predict-n, --train-batch and --gemm-rows must be positive"));
        }
        let log = Log::new("bench-rpnn", true);
        let mut records = Vec::new();
        let mut record = |event: &str, fields: Value| {
            log.event(event, fields.clone());
            let mut line = json!({"event": event});
            line.as_object_mut().unwrap().extend(fields.as_object().unwrap().clone());
            records.push(line);
        };
        let machine = machine();
        record("machine", machine.clone());

        let default_model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/models/m34");
        let (model, model_name) = match &cli.model {
            Some(dir) => (rpnn::load_model(dir)?.0, dir.display().to_string()),
            None if default_model.join(rpnn::WEIGHTS_FILE).exists() => {
                (rpnn::load_model(&default_model)?.0, "data/models/m34".to_string())
            }
            None => (M34::init(cli.seed.seed), format!("untrained (init seed {})", cli.seed.seed)),
        };
        let flops = model.flops();
        record(
            "flops",
            json!({"architecture_forward": flops.architecture, "forward": flops.forward, "backward": flops.backward,
                   "training": flops.forward + flops.backward, "parameters": model.parameter_count()}),
        );

        // The ceiling: one M × 480 × 480 product through the dense layer (nn::matmul, gemm with
        // rayon when called from outside the pool), as the network's 480 × 480 layers call it.
        let mut rng = Pcg32::new(cli.seed.seed, 1);
        let mut layer = Dense::new(STATE, STATE, false);
        layer.weight.iter_mut().for_each(|w| *w = rng.range(-0.05, 0.05) as f32);
        let gx: Vec<f32> = (0..cli.gemm_rows * STATE).map(|_| rng.range(0.0, 1.0) as f32).collect();
        let mut gy = vec![0f32; cli.gemm_rows * STATE];
        let gemm_flops = 2.0 * (cli.gemm_rows * STATE * STATE) as f64;
        let gemm_s = fastest(cli.repeats.max(50), || layer.forward(&gx, cli.gemm_rows, &mut gy));
        let gemm_rate = gemm_flops / gemm_s;
        record(
            "gemm",
            json!({"m": cli.gemm_rows, "n": STATE, "k": STATE, "seconds": gemm_s, "gflop_per_s": gemm_rate / 1e9}),
        );

        let threads = rayon::current_num_threads();
        println!(
            "# m34 throughput on {} ({threads} threads, load average at start {}), model {model_name}",
            machine["cpu"].as_str().unwrap_or("?"),
            machine["loadavg_at_start"].as_str().unwrap_or("?")
        );
        println!(
            "# FLOPs per evaluation: forward {} ({} as defined; P·h at level 0 is zero and skipped), backward {}, training {}",
            flops.forward,
            flops.architecture,
            flops.backward,
            flops.forward + flops.backward
        );
        println!("| measurement | rate | GFLOP/s | fraction of gemm |");
        println!("|---|---|---|---|");
        println!(
            "| gemm {} × {STATE} × {STATE} f32, all threads | {:.2} ms per product | {:.1} | 1 |",
            cli.gemm_rows,
            gemm_s * 1e3,
            gemm_rate / 1e9
        );

        if cli.only != Some(Pass::Train) {
            let x = stencils(cli.predict_n, cli.seed.seed);
            let mut y = vec![0f32; cli.predict_n];
            let repeats = if cli.only == Some(Pass::PredictBf16) { 0 } else { cli.repeats };
            let predict_s = fastest(repeats, || model.predict_into(&x, &mut y));
            if repeats > 0 {
                let evals = cli.predict_n as f64 / predict_s;
                let rate = evals * flops.forward as f64;
                let mean = y.iter().map(|&v| v as f64).sum::<f64>() / y.len() as f64;
                record(
                    "predict",
                    json!({"n": cli.predict_n, "seconds": predict_s, "evals_per_s": evals, "gflop_per_s": rate / 1e9,
                           "fraction_of_gemm": rate / gemm_rate, "mean_output": mean}),
                );
                println!(
                    "| predict, {} stencils | {evals:.0} evaluations/s | {:.1} | {:.3} |",
                    cli.predict_n,
                    rate / 1e9,
                    rate / gemm_rate
                );
            }
            // The bf16 pass on AMX where the machine has it, against the f32 outputs.
            match M34Bf16::new(&model) {
                Some(fast) => {
                    let amx_rate = amx_ceiling(cli.repeats);
                    record("gemm_bf16", json!({"m": AMX_ROWS, "n": STATE, "k": STATE, "gflop_per_s": amx_rate / 1e9}));
                    println!(
                        "| bf16 product on AMX, {AMX_ROWS} × {STATE} × {STATE} in blocks of 256 rows, all threads | | {:.1} | {:.3} |",
                        amx_rate / 1e9,
                        amx_rate / gemm_rate
                    );
                    let mut y16 = vec![0f32; cli.predict_n];
                    let s = fastest(cli.repeats, || fast.predict_into(&x, &mut y16));
                    let evals = cli.predict_n as f64 / s;
                    let rate = evals * flops.forward as f64;
                    let scale = y.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
                    let diff: Vec<f64> = y.iter().zip(&y16).map(|(a, b)| (*a as f64 - *b as f64).abs()).collect();
                    let max_diff = diff.iter().fold(0f64, |m, &d| m.max(d));
                    let rms_diff = (diff.iter().map(|d| d * d).sum::<f64>() / diff.len() as f64).sqrt();
                    record(
                        "predict_bf16",
                        json!({"n": cli.predict_n, "seconds": s, "evals_per_s": evals, "gflop_per_s": rate / 1e9,
                               "fraction_of_gemm": rate / gemm_rate, "fraction_of_gemm_bf16": rate / amx_rate,
                               "max_abs_diff_vs_f32": max_diff,
                               "rms_diff_vs_f32": rms_diff, "max_f32_output": scale}),
                    );
                    println!(
                        "| predict in bf16 on AMX (M34Bf16), {} stencils; differs from f32 by {max_diff:.1e} at most, {rms_diff:.1e} RMS (outputs up to {scale:.2}) | {evals:.0} evaluations/s | {:.1} | {:.3} ({:.3} of the bf16 product) |",
                        cli.predict_n,
                        rate / 1e9,
                        rate / gemm_rate,
                        rate / amx_rate
                    );
                }
                None => {
                    record("predict_bf16", json!({"available": false}));
                    println!("| predict in bf16 on AMX | not available on this machine | | |");
                }
            }
        }

        if cli.only.is_none() || cli.only == Some(Pass::Train) {
            // One training step as train-rpnn takes it: the gradient, then Adam over the tensors.
            let b = cli.train_batch;
            let tx = stencils(b, cli.seed.seed + 1);
            let mut trng = Pcg32::new(cli.seed.seed, 2);
            let targets: Vec<f32> = (0..b).map(|_| trng.range(0.0, 0.6) as f32).collect();
            let mut trained = model.clone();
            let mut adam = Adam::new(trained.parameter_count(), rpnn::train::LEARNING_RATE);
            let mut grads = M34::zeros();
            let (mut grad_s, mut adam_s) = (f64::INFINITY, f64::INFINITY);
            let mut loss = 0.0;
            let step_s = fastest(cli.repeats, || {
                let t = Instant::now();
                loss = trained.mse_gradient(&tx, &targets, &mut grads);
                let g = t.elapsed().as_secs_f64();
                let t = Instant::now();
                trained.adam_step(&mut adam, &grads);
                grad_s = grad_s.min(g);
                adam_s = adam_s.min(t.elapsed().as_secs_f64());
            });
            let samples = b as f64 / step_s;
            let per_sample = (flops.forward + flops.backward) as f64;
            let rate = samples * per_sample;
            record(
                "train",
                json!({"batch": b, "seconds_per_step": step_s, "gradient_seconds": grad_s, "adam_seconds": adam_s,
                       "samples_per_s": samples, "gflop_per_s": rate / 1e9, "fraction_of_gemm": rate / gemm_rate,
                       "gradient_fraction_of_gemm": b as f64 / grad_s * per_sample / gemm_rate, "loss": loss}),
            );
            println!(
                "| training step, batch {b} (gradient {:.0} ms + Adam {:.1} ms) | {samples:.0} samples/s | {:.1} | {:.3} |",
                grad_s * 1e3,
                adam_s * 1e3,
                rate / 1e9,
                rate / gemm_rate
            );
        }
        if let Some(path) = &cli.json {
            let text: String = records.iter().map(|r| format!("{r}\n")).collect();
            std::fs::write(path, text).map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}
