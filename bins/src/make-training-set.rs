//! `make-training-set`: random training volumes for the appearance network (RPNN) and their Monte
//! Carlo ground truth at sampled surface voxels (issue 6 item 3; docs/rpnn.md §5–6).

use clap::Parser;
use printvol::Error;
use printvol::generate::training::TrainingOptions;
use printvol::generate::training_set::{TrainingSetSettings, load_given};
use printvol::log::{Log, run_tool};
use printvol::materials::Materials;
use printvol::surface::FaceSet;
use printvol_bins::{MaterialsArg, QuietArg, ShardArg};
use serde_json::json;
use std::path::PathBuf;

/// Draws --count random training volumes and renders the ground truth (mc-render's quantity,
/// docs/pipeline.md §8) at a random subset of each one's surface voxels. Four kinds (default shares):
/// shells (35 %: spheres, boxes, cylinders, thin slabs, tori of 1–5 mm with a white core and a
/// halftoned C/M/Y/K/W shell 0.1–1 mm thick, coloured by a smooth light field or, in half of them,
/// a random colour image projected onto the surface); textured slabs (30 %: 0.3–3 mm thin across
/// any axis, a 2D design on the face — sharp edges, checkers and stripes of 0.1–2 mm period at any
/// orientation, patches, gradients, text-like strokes, colour images, tints — in materials or
/// halftoned, through a top layer 0.05 mm deep to the full thickness over a backing); thin walls
/// (15 %: 0.2–2 mm, coloured through, on a touching block of black, white or a full ink, or
/// free-standing); full-depth stripe, checker and blob patterns of the five materials (20 %).
/// A fifth kind, prints, is off by default (`print_share`, `make rpnn-print-set` sets it to 1): a
/// white slab of 4–10 mm, 1.5–3.5 mm thick, whose face carries a halftoned colour layer 0.1–1.5 mm
/// deep that may change with depth, as optimize-print's prints do. The manifest's `colour` names
/// each one's kind and design (e.g. `face:strokes`, `print:mosaic>gradient`).
///
/// Writes, for each volume <id> = train-<index>: DIR/volumes/<id>.npy with its .json sidecar (whose
/// `generator` field holds the options and what was drawn), DIR/<id>_positions.npy (K, 3) int32
/// (z, y, x), DIR/<id>_faces.npy (K,) uint8 exposed-face masks, DIR/<id>_stderr.npy (K, 3) float32
/// and DIR/<id>_appearance.npy (K, 3) float32 linear RGB; then DIR/manifest.json listing every item.
/// The five test volumes of make-volumes never occur (a draw with one of their shapes is redrawn).
/// Stencils are not computed here: run `query-stencils --source box` on positions and volume.
///
/// --volumes FILE... takes the volumes from files instead (optimize-print's prints, for training on
/// what the optimiser makes: docs/optimize.md §8): item given-<index> is a copy of the file, its
/// voxels drawn among those showing --faces and rendered as above. Every file is read and checked
/// (labels in the materials file, not a test volume's shape) before anything is written, and a
/// failed run removes the output folder it created.
///
/// --shard i/n makes only the volumes of slice i of first..first+count (the same files as the
/// whole run's) and writes DIR/manifest.shard-<i>-of-<n>.json instead of DIR/manifest.json; the n
/// shards may write into one folder, and `merge-shards --kind training-set -o DIR/manifest.json
/// DIR/manifest.shard-*-of-<n>.json` (in shard order) joins their manifests.
#[derive(Parser)]
#[command(version, about = "Random training volumes and their Monte Carlo ground truth for the RPNN")]
struct Args {
    /// Number of volumes (with --volumes: their number).
    #[arg(long, required_unless_present = "volumes")]
    count: Option<u64>,
    /// Instead of drawn volumes: these volume files (e.g. optimize-print's prints), items
    /// given-<first> … in this order, each copied into DIR/volumes/. None may have a test volume's
    /// shape. The seed still draws the sampled voxels and the renderings.
    #[arg(long, num_args = 1.., value_name = "FILE", conflicts_with_all = ["count", "options"])]
    volumes: Vec<PathBuf>,
    /// Draw only surface voxels that show one of these faces (e.g. +z for optimize-print's
    /// prints); each keeps every exposed face in its mask and its ground truth.
    #[arg(long, default_value = "all")]
    faces: FaceSet,
    /// Seed of the volumes, the sampled voxels and the renderings.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Index of the first volume (to make a set in parts: the same seed and disjoint ranges).
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// Surface voxels rendered per volume (all of them when a volume has fewer).
    #[arg(long, default_value_t = 500)]
    samples_per_volume: usize,
    /// Monte Carlo samples per voxel and channel.
    #[arg(long, default_value_t = 256)]
    spp: u32,
    /// Generator options as JSON (keys of TrainingOptions; the seed comes from --seed), e.g.
    /// '{"size_mm": [1, 3], "pattern_share": 0.5, "wall_share": 0}' (the shares of patterns,
    /// textured slabs and walls add up to at most 1; shells take the rest).
    #[arg(long, value_name = "JSON")]
    options: Option<String>,
    #[command(flatten)]
    materials: MaterialsArg,
    #[command(flatten)]
    shard: ShardArg,
    #[command(flatten)]
    quiet: QuietArg,
    /// Output folder (created if missing).
    #[arg(short, long)]
    output: PathBuf,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| {
        let log = Log::new("make-training-set", args.quiet.quiet);
        let mut options: TrainingOptions = match &args.options {
            Some(text) => serde_json::from_str(text)
                .map_err(|e| Error::invalid(format!("--options is not valid generator options: {e}")))?,
            None => TrainingOptions::default(),
        };
        options.seed = args.seed;
        options.check()?;
        let count = args.count.unwrap_or(args.volumes.len() as u64);
        if count == 0 || args.samples_per_volume == 0 || args.spp == 0 {
            return Err(Error::invalid("--count, --samples-per-volume and --spp must be at least 1"));
        }
        let settings = TrainingSetSettings {
            options,
            samples_per_volume: args.samples_per_volume,
            spp: args.spp,
            faces: args.faces,
        };
        settings.check()?;
        let materials = Materials::load_or_default(args.materials.materials.as_deref())?;
        let indices = match args.shard.shard {
            None => args.first..args.first + count,
            Some(shard) => {
                let range = shard.nonempty_range(count as usize, "volumes", "volumes")?;
                args.first + range.start as u64..args.first + range.end as u64
            }
        };
        // Every given volume is read and checked before anything is written.
        for file in &args.volumes {
            load_given(file, &materials)?;
        }
        let fresh = !args.output.exists();
        let made = make_set(&args, &log, &settings, &materials, count, indices);
        if made.is_err() && fresh {
            // A folder this run created holds nothing complete: leave nothing behind.
            let _ = std::fs::remove_dir_all(&args.output);
        }
        made
    })
}

fn make_set(
    args: &Args,
    log: &Log,
    settings: &TrainingSetSettings,
    materials: &Materials,
    count: u64,
    indices: std::ops::Range<u64>,
) -> printvol::Result<()> {
    let volumes_dir = args.output.join("volumes");
    std::fs::create_dir_all(&volumes_dir).map_err(|e| Error::io(&volumes_dir, e))?;
    log.event(
        "start",
        json!({"output": args.output, "count": count, "volumes": args.volumes, "faces": args.faces.to_string(),
               "first": args.first, "seed": args.seed, "shard": args.shard.shard.map(|s| s.to_string()),
               "samples_per_volume": args.samples_per_volume, "spp": args.spp, "options": settings.options}),
    );
    let bar = log.progress(indices.end - indices.start, "volumes");
    let mut items = Vec::new();
    for index in indices {
        let item = match args.volumes.get((index - args.first) as usize) {
            Some(file) => settings.make_given_item(&args.output, materials, index, file)?,
            None => settings.make_item(&args.output, materials, index)?,
        };
        bar.suspend(|| {
            log.event(
                "volume",
                json!({"id": item.id, "form": item.form, "colour": item.colour,
                       "shape_zyx": item.shape_zyx, "surface_voxels": item.surface_voxels,
                       "samples": item.samples, "mean_stderr": item.mean_stderr,
                       "seconds": item.seconds}),
            )
        });
        items.push(item);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mut manifest = settings.manifest(
        args.first,
        count,
        args.materials.materials.as_deref(),
        &args.volumes,
        items,
        log.elapsed_s(),
    );
    manifest.shard = args.shard.shard;
    manifest.write(&args.output)?;
    log.event(
        "done",
        json!({"output": args.output, "volumes": count, "samples": manifest.total_samples,
               "seconds": manifest.seconds, "render_seconds": manifest.render_seconds}),
    );
    Ok(())
}
