//! `bench-scale`: what each stage of a large volume's pipeline costs against a small one's.

use clap::Parser;
use printvol::evaluation::scale::{markdown, volume_cost};
use printvol::io::json::write_json;
use printvol::log::{Log, run_tool};
use printvol::volume::Volume;
use printvol_bins::QuietArg;
use serde_json::json;
use std::path::PathBuf;

/// Reads the stage logs that `make surface pyramid config-x` left in OUT/<volume> and
/// OUT/<reference> (time and peak memory of every stage, from the stage tool) and prints, per
/// stage and per config end to end: seconds, peak MiB, peak bytes per voxel and per surface voxel,
/// µs per surface voxel and its ratio to the reference's, and the bytes of intermediates on disk.
/// `make bench-tile` runs it on the 25 × 25 × 5 mm tile against sphere5mm9.
#[derive(Parser)]
#[command(name = "bench-scale", version, verbatim_doc_comment)]
struct Args {
    /// The folder of the volumes' outputs.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// The large volume: its file (for the voxel count) and its name under --out.
    #[arg(long, value_name = "V")]
    volume: PathBuf,
    /// The reference volume's file (e.g. data/volumes/sphere5mm9.npy).
    #[arg(long, value_name = "V")]
    reference: PathBuf,
    /// Configs to count.
    #[arg(long, value_delimiter = ',', default_value = "a,b,d")]
    configs: Vec<String>,
    /// Also write both volumes' costs as JSON.
    #[arg(long, value_name = "OUT.json")]
    json: Option<PathBuf>,
    #[command(flatten)]
    quiet: QuietArg,
}

/// `data/volumes/sphere5mm9.npy` → `sphere5mm9`; `x_discrete_volume.gz` → `x`.
fn volume_name(path: &std::path::Path) -> String {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    name.trim_end_matches("_discrete_volume.gz").trim_end_matches(".npy").trim_end_matches(".vdb").to_string()
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| {
        let log = Log::new("bench-scale", args.quiet.quiet);
        let configs: Vec<&str> = args.configs.iter().map(String::as_str).collect();
        let cost = |path: &std::path::Path| -> printvol::Result<_> {
            let volume = Volume::load(path)?;
            volume_cost(&args.out, &volume_name(path), volume.len() as u64, &configs)
        };
        let (large, reference) = (cost(&args.volume)?, cost(&args.reference)?);
        print!("{}", markdown(&large, &reference));
        if let Some(path) = &args.json {
            let value = json!({"volume": large, "reference": reference});
            write_json(path, &value)?;
        }
        log.event("done", json!({"volume": large.volume, "reference": reference.volume, "json": args.json}));
        Ok(())
    })
}
