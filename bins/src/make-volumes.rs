//! `make-volumes`: writes the deterministic test volumes as `<v>.npy` + `<v>.json` and
//! `<v>_discrete_volume.gz` (docs/pipeline.md §3, §10 `make volumes`).

use clap::Parser;
use printvol::Error;
use printvol::generate::{self, Generator, NAMES};
use printvol::log::{Log, run_tool};
use printvol_bins::QuietArg;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Writes the deterministic test volumes of the pipeline: for each, <v>.npy (uint8, z y x) with its
/// <v>.json sidecar (voxel size and the generator's options) and <v>_discrete_volume.gz.
#[derive(Parser)]
#[command(after_help = generate::catalogue())]
struct Args {
    /// Write only this volume (repeatable); all five when absent.
    #[arg(long, value_name = "NAME", value_parser = clap::builder::PossibleValuesParser::new(NAMES))]
    only: Vec<String>,
    /// Folder to write into (created if missing).
    #[arg(long, default_value = "data/volumes")]
    out_dir: PathBuf,
    #[command(flatten)]
    quiet: QuietArg,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| {
        let log = Log::new("make-volumes", args.quiet.quiet);
        let names: Vec<&str> =
            if args.only.is_empty() { NAMES.to_vec() } else { args.only.iter().map(String::as_str).collect() };
        std::fs::create_dir_all(&args.out_dir).map_err(|e| Error::io(&args.out_dir, e))?;
        let bar = log.progress(names.len() as u64, "volumes");
        for name in names {
            let start = Instant::now();
            let generator = Generator::by_name(name)?;
            let volume = generator.build()?;
            volume.save(&args.out_dir.join(format!("{name}.npy")), Some(generator.to_json()))?;
            volume.save(&args.out_dir.join(format!("{name}_discrete_volume.gz")), None)?;
            let fields = json!({
                "name": name,
                "shape_zyx": volume.shape,
                "counts": generate::label_counts(&volume),
                "material_voxels": volume.material_voxels(),
                "seconds": (start.elapsed().as_secs_f64() * 1e3).round() / 1e3,
            });
            bar.suspend(|| log.event("volume", fields));
            bar.inc(1);
        }
        bar.finish_and_clear();
        log.event("done", json!({ "out_dir": args.out_dir }));
        Ok(())
    })
}
