//! measure-mixtures: the appearance of homogeneous mixtures of the printing materials, by Monte
//! Carlo on slabs (optimize-print's naive baseline and the printer's black and white).

use clap::Parser;
use printvol::log::{Log, run_tool_naming};
use printvol::materials::Materials;
use printvol::optimize::MixtureTable;
use printvol::optimize::mixtures::{measure_patch, mixture_slab, simplex_grid};
use printvol::transport::{RenderSettings, RenderSidecar};
use printvol::volume::PRINTER_VOXEL_MM_XYZ;
use printvol::{Error, Result};
use printvol_bins::{MaterialsArg, QuietArg, SeedArg};
use serde_json::json;
use std::path::PathBuf;

/// For every mixture of the five printing materials (C, M, Y, K, W) in steps of 1/--steps
/// (C(steps + 4, 4) of them), halftones a slab of --slab-mm with it (vector error diffusion, at
/// the printer's voxel size), renders the top-face voxels of its central --patch-mm square with
/// mc-render's estimator, and writes their mean appearance (linear RGB) and its standard error
/// to OUT.json (docs/optimize.md §3). Budgets are in samples: the same settings give the same
/// file on any machine.
#[derive(Parser)]
#[command(version, verbatim_doc_comment)]
struct Args {
    /// Denominator of the mixtures' fractions.
    #[arg(long, default_value_t = 4)]
    steps: u32,
    /// Slab size, X x Y x Z in mm.
    #[arg(long, default_value = "10x10x3")]
    slab_mm: String,
    /// Side of the central square whose top voxels are measured, mm.
    #[arg(long, default_value_t = 1.0)]
    patch_mm: f64,
    /// Samples per voxel and channel.
    #[arg(long, default_value_t = 256)]
    spp: u32,
    #[command(flatten)]
    seed: SeedArg,
    #[command(flatten)]
    materials: MaterialsArg,
    #[command(flatten)]
    quiet: QuietArg,
    /// The table (JSON).
    #[arg(short, long, value_name = "OUT.json")]
    output: PathBuf,
}

fn parse_slab(spec: &str) -> Result<[f64; 3]> {
    let bad = || Error::setting("slab size", format!("{spec:?}: expected X x Y x Z in mm, e.g. 10x10x3"));
    let parts: Vec<f64> = spec.split('x').map(|p| p.trim().parse::<f64>().map_err(|_| bad())).collect::<Result<_>>()?;
    match parts[..] {
        [x, y, z] if [x, y, z].iter().all(|v| v.is_finite() && (0.1..=100.0).contains(v)) => Ok([x, y, z]),
        _ => Err(bad()),
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool_naming(&[("slab size", "--slab-mm"), ("patch", "--patch-mm"), ("materials", "--materials")], || {
        let log = Log::new("measure-mixtures", args.quiet.quiet);
        let slab_mm = parse_slab(&args.slab_mm)?;
        if !(1..=12).contains(&args.steps) {
            return Err(Error::setting("steps", format!("{} must be between 1 and 12", args.steps)));
        }
        if !(args.patch_mm > 0.0 && args.patch_mm <= slab_mm[0].min(slab_mm[1])) {
            return Err(Error::setting("patch", format!("{} mm must be positive and fit the slab", args.patch_mm)));
        }
        let materials = Materials::load_or_default(args.materials.materials.as_deref())?;
        let settings = RenderSettings { spp: args.spp, seed: args.seed.seed, ..RenderSettings::default() };
        let grid = simplex_grid(args.steps);
        log.event(
            "start",
            json!({"mixtures": grid.len(), "slab_mm": slab_mm, "patch_mm": args.patch_mm, "spp": args.spp}),
        );
        let progress = log.progress(grid.len() as u64, "mixtures");
        let mut mixtures = Vec::with_capacity(grid.len());
        for fractions in grid {
            let started = std::time::Instant::now();
            let slab = mixture_slab(&fractions, slab_mm, PRINTER_VOXEL_MM_XYZ);
            let (appearance, stderr) = measure_patch(&slab, &materials, args.patch_mm, &settings)?;
            log.event(
                "mixture",
                json!({"fractions": fractions, "appearance": appearance, "stderr": stderr, "seconds": started.elapsed().as_secs_f64()}),
            );
            mixtures.push(printvol::optimize::Mixture { fractions, appearance, stderr });
            progress.inc(1);
        }
        progress.finish_and_clear();
        let table = MixtureTable {
            tool: "measure-mixtures".into(),
            materials: Materials::source_description(args.materials.materials.as_deref()),
            slab_mm,
            patch_mm: args.patch_mm,
            voxel_mm: PRINTER_VOXEL_MM_XYZ,
            steps: args.steps,
            settings,
            quantity: RenderSidecar::QUANTITY.into(),
            mixtures,
        };
        printvol::io::json::write_json(&args.output, &table)?;
        log.event("done", json!({"output": args.output, "mixtures": table.mixtures.len()}));
        Ok(())
    })
}
