//! `query-stencils`: the appearance network's 9-level stencils of every surface voxel.

use clap::{Parser, ValueEnum};
use printvol::log::{Log, run_tool};
use printvol::materials::Materials;
use printvol::repnet::RepnetStencils;
use printvol::stencil::{
    self, BoxStencils, COMPACT_DEFAULT_QUALITY, COMPACT_MAX_QUALITY, CompactGaussStencils, GaussStencils, StencilFiles,
    StencilOutput, StencilSource,
};
use printvol::volume::Volume;
use printvol::{Error, Result};
use printvol_bins::{MaterialsArg, QuietArg, ShardArg, refuse_output_over_input};
use serde_json::json;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Source {
    /// Config A: exact box means from label-count summed-area tables (zero outside the volume).
    Box,
    /// Config B: the Gaussian pyramid of blur-pyramid at the cell centres (trilinear, clamped).
    Gauss,
    /// Config B without a pyramid file: the same cells from a compact pyramid built here from the
    /// volume (levels at the resolution their blur allows, only where the stencils look).
    GaussCompact,
    /// Config C: the representation networks of train-repnet volume (needs --model).
    Repnet,
}

/// Builds, for each surface voxel and colour channel, the 9-level stencil of 9 × 3 × 6 cells
/// (z, y, x) × (σs, σa) of the appearance network (Rittig et al. 2021; docs/rpnn.md §2.2):
/// level l has cells of k = 2^l voxels, starting at c − floor(P·k/2) on an axis of P cells.
/// The positions are material surface voxels (surface-voxels), used as the centres directly
/// (the reference's search for the first material voxel inside the surface is not needed).
///
/// box: each cell is the exact mean of (σs, σa) over its k³ voxels, zero outside the volume,
/// divided by the full k³ (exact integer label counts, f64 sums).
/// gauss: stencil level l samples pyramid level l (Gaussian SD k/2 = 2^(l−1) voxels, 0 at l = 0)
/// at the cell's centre by trilinear interpolation (for even k the centre is a voxel corner: the
/// mean of the 2×2×2 voxels around it); centres outside the volume are clamped to the nearest
/// edge voxel (thesis §3.2).
/// gauss-compact: the same cells without a pyramid file. Builds in memory, from the volume, each
/// level l ≥ 1 on nodes 2^(l−1−Q) voxels apart (half that from level 5 on, at least 1;
/// --quality Q, default 2) and only in the blocks
/// of 8³ nodes these positions' stencils read. Levels at one voxel are exact (up to f32 sums),
/// the coarser ones interpolated by Catmull–Rom cubics; level 0 comes from the labels.
///
/// Writes PREFIX_stencils.npy float32 (N, 3, 9, 9, 3, 6, 2), PREFIX_positions.npy int32 (N, 3)
/// (z, y, x) and last PREFIX_out_shape.npy int64 (3,), the volume's shape (z, y, x).
///
/// -o - writes the stencils' .npy alone to standard output, block by block, for a pipe into
/// `rpnn-predict --stencils -` (no positions or out-shape file: the rows are in the order of
/// --positions). The pipe never holds more than a few blocks, whatever N.
///
/// --shard i/n does only the rows Shard::range(N) of --positions: the three files hold that
/// slice, with the same values as those rows of the unsharded run. rpnn-predict runs on them as
/// they are, and merge-shards --kind plain joins the n predictions.
#[derive(Parser)]
#[command(name = "query-stencils", version, verbatim_doc_comment)]
struct Args {
    /// box (Config A), gauss (Config B, needs --pyramid), gauss-compact (Config B from the volume
    /// alone) or repnet (Config C, needs --model).
    #[arg(long, value_enum, value_name = "box|gauss|gauss-compact|repnet")]
    source: Source,

    /// Input volume: *_discrete_volume.gz, .npy (uint8, z y x) with its .json sidecar, or .vdb.
    #[arg(long, value_name = "V")]
    volume: PathBuf,

    #[command(flatten)]
    materials: MaterialsArg,

    /// Surface voxels: (N, 3) int32 (z, y, x), e.g. surface-voxels' positions.npy.
    #[arg(long, value_name = "P.npy")]
    positions: PathBuf,

    /// Gaussian pyramid of blur-pyramid, float32 (3, 9, z, y, x, 2); for --source gauss.
    #[arg(long, value_name = "P.npy")]
    pyramid: Option<PathBuf>,

    /// For --source gauss-compact: level l ≥ 1 (SD 2^(l−1) voxels) is stored on nodes
    /// SD/2^Q apart (SD/2^(Q+1) from level 5 on; at least one voxel) and interpolated; higher is
    /// closer to the full pyramid and larger (README "At print size").
    #[arg(long, value_name = "Q", value_parser = clap::value_parser!(u32).range(0..=COMPACT_MAX_QUALITY as i64))]
    quality: Option<u32>,

    /// Representation networks for --source repnet: DIR/0, DIR/1, DIR/2 (train-repnet volume
    /// --channel 0, 1, 2) or one model at DIR trained with --channel all.
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,

    #[command(flatten)]
    shard: ShardArg,

    #[command(flatten)]
    quiet: QuietArg,

    /// Output prefix: writes PREFIX_stencils.npy, PREFIX_positions.npy, PREFIX_out_shape.npy;
    /// `-` writes the stencils to standard output.
    #[arg(short = 'o', long = "output", value_name = "PREFIX")]
    output: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    run_tool(|| run(&args))
}

fn run(args: &Args) -> Result<()> {
    let log = Log::new("query-stencils", args.quiet.quiet);
    if args.source != Source::Repnet && args.model.is_some() {
        return Err(Error::invalid("--model is only used by --source repnet"));
    }
    if matches!(args.source, Source::Box | Source::GaussCompact) && args.pyramid.is_some() {
        return Err(Error::invalid("--pyramid is only used by --source gauss"));
    }
    if args.source != Source::GaussCompact && args.quality.is_some() {
        return Err(Error::invalid("--quality is only used by --source gauss-compact"));
    }
    let to_stdout = args.output.as_os_str() == "-";
    if to_stdout && std::io::stdout().is_terminal() {
        return Err(Error::invalid(
            "-o - writes binary stencils to standard output, which is a terminal: pipe it into rpnn-predict --stencils -",
        ));
    }
    let files = StencilFiles::new(&args.output);
    let mut inputs = vec![args.volume.as_path(), args.positions.as_path()];
    inputs.extend(args.pyramid.as_deref());
    inputs.extend(args.materials.materials.as_deref());
    if !to_stdout {
        refuse_output_over_input(&[&files.stencils, &files.positions, &files.out_shape], &inputs)?;
    }
    let materials = Materials::load_or_default(args.materials.materials.as_deref())?;
    let volume = Volume::load_checked(&args.volume, &materials)?;
    let mut positions = stencil::read_positions(&args.positions, volume.shape)?;
    let total = positions.len();
    if let Some(shard) = args.shard.shard {
        positions = positions[shard.nonempty_range(total, "rows", "positions")?].to_vec();
    }
    let start = Instant::now();
    let source: Box<dyn StencilSource> = match args.source {
        Source::Box => Box::new(BoxStencils::new(&volume, &materials)?),
        Source::Gauss => {
            let path = args.pyramid.as_ref().ok_or_else(|| {
                Error::invalid("--source gauss needs --pyramid P.npy (from blur-pyramid --kernel gauss)")
            })?;
            Box::new(GaussStencils::load(path, volume.shape)?)
        }
        Source::GaussCompact => {
            let quality = args.quality.unwrap_or(COMPACT_DEFAULT_QUALITY);
            let source = CompactGaussStencils::new(&volume, &materials, &positions, quality)?;
            let bytes = source.table_bytes().unwrap_or(0);
            log.event(
                "pyramid",
                json!({"quality": quality, "bytes": bytes,
                "bytes_per_voxel": bytes as f64 / volume.len() as f64, "levels": source.summary(),
                "peak_rss_mib": printvol::log::peak_rss_mib(),
                "seconds": start.elapsed().as_secs_f64()}),
            );
            Box::new(source)
        }
        Source::Repnet => {
            let dir = args.model.as_ref().ok_or_else(|| {
                Error::invalid("--source repnet needs --model DIR (the networks of train-repnet volume)")
            })?;
            let mut source = RepnetStencils::load(dir, volume.shape)?;
            // Every distinct cell centre once, before the stencils are assembled.
            let bar = log.progress(0, "network queries");
            let evaluations = source.prepare(&positions, &bar);
            bar.finish_and_clear();
            log.event("queried", json!({"distinct_centres_x_models": evaluations,
                "cells_x_models": positions.len() as u64 * (stencil::VALUES_PER_VOXEL / stencil::VALUES_PER_CELL) as u64,
                "seconds": start.elapsed().as_secs_f64()}));
            Box::new(source)
        }
    };
    let prepare_s = start.elapsed().as_secs_f64();
    if let Some(dir) = files.stencils.parent().filter(|d| !d.as_os_str().is_empty())
        && !to_stdout
        && !dir.is_dir()
    {
        return Err(Error::format(dir, "the output prefix's folder does not exist"));
    }
    let bar = log.progress(positions.len() as u64, "stencils");
    let query = Instant::now();
    if to_stdout {
        let mut stdout = std::io::BufWriter::with_capacity(1 << 20, std::io::stdout());
        let output = StencilOutput::Stream { name: "standard output", writer: &mut stdout };
        stencil::write_stencils(output, volume.shape, &positions, source.as_ref(), &bar)?;
    } else {
        stencil::write_stencils(StencilOutput::Files(&args.output), volume.shape, &positions, source.as_ref(), &bar)?;
    }
    bar.finish_and_clear();
    let query_s = query.elapsed().as_secs_f64();
    let source_name = match args.source {
        Source::Box => "box",
        Source::Gauss => "gauss",
        Source::GaussCompact => "gauss-compact",
        Source::Repnet => "repnet",
    };
    log.event(
        "stencils",
        json!({"source": source_name, "volume": args.volume, "n": positions.len(),
               "shard": args.shard.shard.map(|s| s.to_string()), "total": total, "out_shape": volume.shape,
               "prepare_s": prepare_s, "query_and_write_s": query_s, "table_bytes": source.table_bytes(),
               "table_bytes_per_voxel": source.table_bytes().map(|b| b as f64 / volume.len() as f64),
               "peak_rss_mib": printvol::log::peak_rss_mib(),
               "voxels_per_s": positions.len() as f64 / query_s.max(1e-9),
               "output": if to_stdout { PathBuf::from("-") } else { files.stencils }}),
    );
    Ok(())
}
