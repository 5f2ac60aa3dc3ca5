//! merge-shards: joins the outputs of a run done in shards (`--shard 0/n` … `(n-1)/n`) into what
//! one unsharded run writes, byte for byte.

use clap::{Parser, ValueEnum};
use printvol::generate::training_set::TrainingManifest;
use printvol::log::{Log, run_tool};
use printvol::transport::merge_appearance_shards;
use printvol::transport::output::side_path;
use printvol_bins::{QuietArg, refuse_output_over_input};
use serde_json::json;
use std::path::PathBuf;

/// What the shards are.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum Kind {
    /// mc-render's OUT.npy (N, 3) with OUT.stderr.npy, OUT.samples.npy and OUT.json: the rows are
    /// concatenated in shard order and the report's counters and seconds summed into one OUT.json.
    Appearance,
    /// (N_i, C) float32 .npy files without a sidecar, e.g. rpnn-predict's OUT.npy of each shard's
    /// stencils (query-stencils --shard i/n): concatenated in the order given, with the column
    /// counts and dtype checked, and each file's row count checked against its shard's slice of
    /// --positions (so a missing or extra shard is refused). Shards of equal length cannot be told
    /// apart, so their order is the caller's.
    Plain,
    /// The manifests DIR/manifest.shard-<i>-of-<n>.json of make-training-set --shard i/n (the
    /// volumes' files are already in place): checked to be the shards of one set, in order, and
    /// joined into -o DIR/manifest.json, what the unsharded run writes but for its seconds.
    TrainingSet,
}

/// Checks from their sidecars that SHARD... are the shards 0/n … (n-1)/n, in that order, of one
/// run (same volume, positions, faces, materials and settings), then writes OUT and its side files
/// as the unsharded run would, all or none. Refuses, naming the file, anything else.
#[derive(Parser)]
#[command(version, about = "Join the shards of a run into the output of one run")]
struct Args {
    #[arg(long, value_enum)]
    kind: Kind,
    #[command(flatten)]
    quiet: QuietArg,
    #[arg(short, long)]
    output: PathBuf,
    /// For --kind plain: the unsharded run's positions (N, 3), whose N the shards must cover.
    #[arg(long, value_name = "P.npy")]
    positions: Option<PathBuf>,
    /// The shards' main outputs (e.g. appearance.npy of each), shard 0 first.
    #[arg(required = true, value_name = "SHARD")]
    shards: Vec<PathBuf>,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| {
        let log = Log::new("merge-shards", args.quiet.quiet);
        match args.kind {
            Kind::Appearance => {
                let mut inputs = Vec::new();
                for s in &args.shards {
                    inputs.extend([
                        s.clone(),
                        side_path(s, "stderr.npy"),
                        side_path(s, "samples.npy"),
                        s.with_extension("json"),
                    ]);
                }
                let outputs = [
                    args.output.clone(),
                    side_path(&args.output, "stderr.npy"),
                    side_path(&args.output, "samples.npy"),
                    args.output.with_extension("json"),
                ];
                let o: Vec<&std::path::Path> = outputs.iter().map(|p| p.as_path()).collect();
                let i: Vec<&std::path::Path> = inputs.iter().map(|p| p.as_path()).collect();
                refuse_output_over_input(&o, &i)?;
                let sidecar = merge_appearance_shards(&args.shards, &args.output)?;
                log.event(
                    "done",
                    json!({
                        "output": args.output, "kind": "appearance", "shards": args.shards.len(),
                        "paths": sidecar.report.paths, "seconds": sidecar.report.seconds,
                    }),
                );
            }
            Kind::Plain => {
                let positions = args.positions.as_ref().ok_or_else(|| {
                    printvol::Error::invalid("--kind plain needs --positions P.npy, the unsharded run's positions")
                })?;
                let o = [args.output.as_path()];
                let mut i: Vec<&std::path::Path> = args.shards.iter().map(|p| p.as_path()).collect();
                i.push(positions);
                refuse_output_over_input(&o, &i)?;
                let total = printvol::surface::Positions::read(positions, None)?.len();
                let (rows, columns) = printvol::io::shard::merge_plain_shards(&args.shards, total, &args.output)?;
                log.event(
                    "done",
                    json!({"output": args.output, "kind": "plain", "shards": args.shards.len(),
                           "rows": rows, "columns": columns}),
                );
            }
            Kind::TrainingSet => {
                let o = [args.output.as_path()];
                let i: Vec<&std::path::Path> = args.shards.iter().map(|p| p.as_path()).collect();
                refuse_output_over_input(&o, &i)?;
                let parts = args
                    .shards
                    .iter()
                    .map(|p| Ok((p.clone(), TrainingManifest::read_file(p)?)))
                    .collect::<printvol::Result<Vec<_>>>()?;
                let merged = TrainingManifest::merge_shards(&parts)?;
                merged.write_to(&args.output)?;
                log.event(
                    "done",
                    json!({"output": args.output, "kind": "training-set", "shards": args.shards.len(),
                           "volumes": merged.items.len(), "samples": merged.total_samples}),
                );
            }
        }
        Ok(())
    })
}
