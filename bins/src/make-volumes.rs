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
    /// Instead of the five: the benchmark block of X × Y × Z mm (e.g. 25x25x5), written as
    /// tile<X>x<Y>x<Z> (white, the colour checker's pattern in its top 0.5 mm).
    #[arg(long, value_name = "XxYxZ", conflicts_with = "only")]
    tile: Option<String>,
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
        let generators: Vec<(String, Generator)> = match &args.tile {
            Some(spec) => vec![tile_generator(spec)?],
            None if args.only.is_empty() => {
                NAMES.iter().map(|n| Ok((n.to_string(), Generator::by_name(n)?))).collect::<printvol::Result<_>>()?
            }
            None => {
                args.only.iter().map(|n| Ok((n.clone(), Generator::by_name(n)?))).collect::<printvol::Result<_>>()?
            }
        };
        std::fs::create_dir_all(&args.out_dir).map_err(|e| Error::io(&args.out_dir, e))?;
        let bar = log.progress(generators.len() as u64, "volumes");
        for (name, generator) in generators {
            let start = Instant::now();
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

/// `--tile XxYxZ`: the tile's name (`tile25x25x5`) and generator.
fn tile_generator(spec: &str) -> printvol::Result<(String, Generator)> {
    let bad = || Error::setting("tile", format!("{spec:?}: expected X x Y x Z in mm, e.g. 25x25x5"));
    let parts: Vec<f64> =
        spec.split('x').map(|p| p.trim().parse::<f64>().map_err(|_| bad())).collect::<printvol::Result<_>>()?;
    let [x, y, z] = parts[..] else { return Err(bad()) };
    let options = printvol::generate::TileOptions { size_mm: [x, y, z], ..Default::default() };
    let generator = Generator::Tile(options);
    let name = format!("tile{}", spec.trim().replace(' ', ""));
    if !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '.') {
        return Err(bad());
    }
    Ok((name, generator))
}
