//! `compare`: Configs A–D of one volume (and the fine-tuned B tuned, C tuned where they ran) against
//! each other and against the thesis.

use clap::Parser;
use printvol::evaluation::compare_volume;
use printvol::io::atomic::write_atomically;
use printvol::io::json::write_json;
use printvol::log::{Log, run_tool};
use printvol::{Error, Result};
use printvol_bins::QuietArg;
use serde_json::json;
use std::path::{Path, PathBuf};

/// Compares the configs of one volume's output folder and writes PREFIX.json and PREFIX.md.
///
/// Reads DIR/config-{a,b,c,d}/ (appearance.npy, positions.npy, log.json; D's appearance.stderr.npy
/// and appearance.json; C's representation.json and repnet/<c>/log.jsonl), the optional fine-tuned
/// variants DIR/config-{b-tuned,c-tuned}/ (appearance.npy, positions.npy, log.json: B's Gaussian and
/// C's representation-network stencils through the RPNN fine-tuned on such stencils, thesis §6) and
/// DIR/pyramid-gauss.json. Configs A-D that did not run are reported as not run; a tuned variant that
/// did not run is left out of the markdown (its JSON entries are null). It fails when none ran, or
/// when the configs' positions.npy differ (their rows would not be the same voxels).
///
/// Writes: Table 5.9 (the representation network's stencil nRMSE, pooled, per channel, per level,
/// beside the thesis's), Table 5.10 (RMSE of the appearance: the thesis's pair, C vs A for the slabs
/// and C vs D for sphere5mm9, and every pair A/B/B tuned/C/C tuned vs D, B vs A, C vs A, C vs B,
/// B tuned vs B, C tuned vs C with RMSE, sRGB RMSE, PSNR, CIEDE2000 mean and max), speed against error (each config's wall time, RMSE vs D,
/// the error against the noise-free truth e_true = sqrt(max(0, RMSE_vs_D^2 - mean(stderr^2))), and
/// the time Monte Carlo needs for that error), and each config's settings and commands.
/// A config's time is the sum of its stages in log.json without `eval…` stages (C tuned's log lists
/// C's stages that it reuses); C and C tuned add the Gaussian pyramid's `seconds` (B builds its
/// compact pyramid inside its own stage).
#[derive(Parser)]
#[command(name = "compare", version, verbatim_doc_comment)]
struct Args {
    /// The volume's output folder (out/<v>).
    #[arg(long, value_name = "DIR")]
    dir: PathBuf,
    /// The volume's name, which picks the thesis's values (default: the folder's name).
    #[arg(long)]
    name: Option<String>,
    /// Output prefix: writes PREFIX.json and PREFIX.md (atomically; the JSON last).
    #[arg(short, long, value_name = "PREFIX")]
    output: PathBuf,
    #[command(flatten)]
    quiet: QuietArg,
}

/// `PREFIX` + `.ext`, keeping any dots in the prefix.
fn with_suffix(prefix: &Path, ext: &str) -> PathBuf {
    let mut s = prefix.as_os_str().to_owned();
    s.push(ext);
    PathBuf::from(s)
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| run(&args))
}

fn run(args: &Args) -> Result<()> {
    let log = Log::new("compare", args.quiet.quiet);
    let name = match &args.name {
        Some(n) => n.clone(),
        None => args
            .dir
            .file_name()
            .map(PathBuf::from)
            .or_else(|| args.dir.canonicalize().ok().and_then(|d| d.file_name().map(PathBuf::from)))
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or_else(|| {
                Error::invalid(format!("{}: cannot tell the volume's name; give --name", args.dir.display()))
            })?,
    };
    log.event("start", json!({"dir": args.dir, "volume": name}));
    let comparison = compare_volume(&args.dir, &name)?;
    let json_path = with_suffix(&args.output, ".json");
    let md_path = with_suffix(&args.output, ".md");
    let markdown = comparison.to_markdown();
    write_atomically(&md_path, |w| std::io::Write::write_all(w, markdown.as_bytes()))?;
    write_json(&json_path, &comparison)?;
    let rmse_vs_d: serde_json::Map<String, serde_json::Value> =
        comparison.speed.iter().filter_map(|r| Some((r.config.key().to_string(), json!(r.rmse_vs_d?)))).collect();
    log.event(
        "done",
        json!({"volume": name, "ran": comparison.ran, "not_run": comparison.not_run, "rmse_vs_d": rmse_vs_d,
               "notes": comparison.notes.len(), "json": json_path, "markdown": md_path}),
    );
    Ok(())
}
