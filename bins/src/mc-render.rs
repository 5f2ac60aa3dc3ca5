//! mc-render: Monte Carlo ground truth of the surface appearance (Config D).

use clap::Parser;
use printvol::io::npy::read_array_shaped;
use printvol::log::{Log, run_tool_naming};
use printvol::materials::Materials;
use printvol::surface::{FaceSet, Positions, exposed_by_flood};
use printvol::transport::{RenderSettings, RenderSidecar, ShardOf, render, write_appearance};
use printvol::volume::Volume;
use printvol::{Error, Result};
use printvol_bins::{MaterialsArg, QuietArg, SeedArg, ShardArg};
use serde_json::json;
use std::path::PathBuf;

/// For each surface voxel and colour channel: the diffuse body reflectance of its exposed faces
/// under uniform white light through a smooth n = 1.5 surface, divided by the light that entered
/// (docs/pipeline.md §8). Writes OUT.npy (N, 3) float32 linear RGB in the order of --positions,
/// OUT.stderr.npy (N, 3) its standard error, OUT.samples.npy (N, 3) int32 the samples taken, and
/// OUT.json with the settings and the path statistics, all four or none. OUT.stderr.npy is inf
/// where a channel has fewer than 2 samples. Refuses a material whose optical depth per voxel is
/// over 1e4, and a --time-budget that is not positive; the budget is checked inside long paths.
/// With --shard i/n it renders only that slice of the rows of --positions (and --faces), writes
/// the same four files for it, and its OUT.json records the shard; merge-shards joins them.
#[derive(Parser)]
#[command(version, about = "Monte Carlo volumetric path tracing of a printed volume's surface appearance")]
struct Args {
    /// Volume: *_discrete_volume.gz or .npy with its .json sidecar.
    #[arg(long)]
    volume: PathBuf,
    #[command(flatten)]
    materials: MaterialsArg,
    /// Surface voxels (N, 3) int32 (z, y, x), from surface-voxels.
    #[arg(long)]
    positions: PathBuf,
    /// Exposed faces (N,) uint8 bit masks, from surface-voxels; default: every face on exterior air.
    #[arg(long)]
    faces: Option<PathBuf>,
    /// Samples per voxel and channel.
    #[arg(long, default_value_t = 512)]
    spp: u32,
    #[command(flatten)]
    seed: SeedArg,
    /// Refractive index of the print; 1 gives the index-matched variant.
    #[arg(long, default_value_t = 1.5)]
    ior: f64,
    /// Stop a voxel's channel once its standard error reaches this (after --min-spp samples).
    #[arg(long)]
    target_stderr: Option<f64>,
    #[arg(long, default_value_t = 64)]
    min_spp: u32,
    /// Stop after this many seconds (> 0); voxels then carry fewer samples, as OUT.samples.npy
    /// says. Fails if it runs out before every voxel has a sample.
    #[arg(long)]
    time_budget: Option<f64>,
    /// Edge of the majorant super-voxels in mm.
    #[arg(long, default_value_t = 0.3)]
    supervoxel_mm: f64,
    #[command(flatten)]
    shard: ShardArg,
    #[command(flatten)]
    quiet: QuietArg,
    #[arg(short, long)]
    output: PathBuf,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool_naming(&[("time budget", "--time-budget"), ("materials", "--materials")], || {
        let log = Log::new("mc-render", args.quiet.quiet);
        let materials = Materials::load_or_default(args.materials.materials.as_deref())?;
        let volume = Volume::load_checked(&args.volume, &materials)?;
        let mut positions = Positions::read(&args.positions, Some(volume.shape))?.rows;
        let total = positions.len();
        let mut faces: Vec<u8> = match &args.faces {
            Some(path) => read_array_shaped::<u8>(path, &[Some(positions.len())])?.data,
            None => {
                let exposed = exposed_by_flood(&volume, FaceSet::ALL);
                positions.iter().map(|p| exposed[volume.index(p[0] as usize, p[1] as usize, p[2] as usize)]).collect()
            }
        };
        if let Some(bad) = faces.iter().position(|&f| f & 0b11_1111 == 0) {
            let source = args.faces.as_deref().unwrap_or(&args.positions);
            return Err(Error::format(source, format!("voxel {bad} {:?} has no exposed face", positions[bad])));
        }
        // A shard renders its slice of the rows; each voxel's random streams are keyed by its
        // position (transport::render), so its result is the one of the unsharded run.
        let shard = args.shard.shard.map(|shard| ShardOf { shard, total });
        if let Some(of) = shard {
            let rows = of.shard.range(total);
            positions = positions[rows.clone()].to_vec();
            faces = faces[rows].to_vec();
        }
        let settings = RenderSettings {
            spp: args.spp,
            seed: args.seed.seed,
            ior: args.ior,
            supervoxel_mm: args.supervoxel_mm,
            target_stderr: args.target_stderr,
            min_spp: args.min_spp,
            time_budget_s: args.time_budget,
            ..Default::default()
        };
        log.event(
            "start",
            json!({"volume": args.volume, "voxels": positions.len(), "shard": shard, "settings": settings}),
        );
        let bar = log.progress(positions.len() as u64 * 3 * args.spp as u64, "samples");
        let appearance = render(&volume, &materials, &positions, &faces, &settings, &|done, err| {
            bar.set_position(done);
            bar.set_message(format!("mean stderr {err:.4}"));
        })?;
        bar.finish_and_clear();
        write_outputs(&args, &appearance, &settings, shard)?;
        let r = &appearance.report;
        let collisions = r.real_collisions + r.null_collisions;
        log.event("done", json!({
            "output": args.output, "seconds": r.seconds, "paths": r.paths,
            "collisions_per_s": collisions as f64 / r.seconds, "null_fraction": r.null_collisions as f64 / collisions.max(1) as f64,
            "mean_stderr": appearance.stderr.iter().flatten().map(|&e| e as f64).sum::<f64>() / (3 * positions.len()) as f64,
            "stopped_by_time_budget": r.stopped_by_time_budget,
        }));
        Ok(())
    })
}

fn write_outputs(
    args: &Args,
    a: &printvol::transport::Appearance,
    settings: &RenderSettings,
    shard: Option<ShardOf>,
) -> Result<()> {
    let sidecar = RenderSidecar {
        tool: "mc-render".into(),
        volume: args.volume.clone(),
        positions: args.positions.clone(),
        faces: args.faces.clone(),
        materials: Materials::source_description(args.materials.materials.as_deref()),
        settings: settings.clone(),
        report: a.report.clone(),
        quantity: RenderSidecar::QUANTITY.into(),
        shard,
    };
    write_appearance(&args.output, a, &sidecar)
}
