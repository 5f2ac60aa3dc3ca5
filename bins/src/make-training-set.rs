//! `make-training-set`: random training volumes for the appearance network (RPNN) and their Monte
//! Carlo ground truth at sampled surface voxels (issue 6 item 3; rpnn-reference.md §5–8).

use clap::Parser;
use printvol::generate::training::{self, TrainingOptions};
use printvol::io::json::write_json;
use printvol::io::npy::write_array;
use printvol::log::{Log, run_tool};
use printvol::materials::Materials;
use printvol::rng::{Pcg32, splitmix64};
use printvol::surface;
use printvol::transport::{RenderSettings, render};
use printvol::{Error, Result};
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Draws --count random training volumes and renders the ground truth (mc-render's quantity,
/// pipeline.md §5) at a random subset of each one's surface voxels. Four kinds (default shares):
/// shells (35 %: spheres, boxes, cylinders, thin slabs, tori of 1–5 mm with a white core and a
/// halftoned C/M/Y/K/W shell 0.1–1 mm thick, coloured by a smooth light field or, in half of them,
/// a random colour image projected onto the surface); textured slabs (30 %: 0.3–3 mm thin across
/// any axis, a 2D design on the face — sharp edges, checkers and stripes of 0.1–2 mm period at any
/// orientation, patches, gradients, text-like strokes, colour images, tints — in materials or
/// halftoned, through a top layer 0.05 mm deep to the full thickness over a backing); thin walls
/// (15 %: 0.2–2 mm, coloured through, on a touching block of black, white or a full ink, or
/// free-standing); full-depth stripe, checker and blob patterns of the five materials (20 %).
/// The manifest's `colour` names each one's kind and design (e.g. `face:strokes`).
///
/// Writes, for each volume <id> = train-<index>: DIR/volumes/<id>.npy with its .json sidecar (whose
/// `generator` field holds the options and what was drawn), DIR/<id>_positions.npy (K, 3) int32
/// (z, y, x), DIR/<id>_faces.npy (K,) uint8 exposed-face masks, DIR/<id>_stderr.npy (K, 3) float32
/// and DIR/<id>_appearance.npy (K, 3) float32 linear RGB; then DIR/manifest.json listing every item.
/// The five test volumes of make-volumes never occur (a draw with one of their shapes is redrawn).
/// Stencils are not computed here: run `query-stencils --source box` on positions and volume.
#[derive(Parser)]
#[command(version, about = "Random training volumes and their Monte Carlo ground truth for the RPNN")]
struct Args {
    /// Number of volumes.
    #[arg(long)]
    count: u64,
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
    /// Materials file (reference JSON shape); default: thesis Table 3.1.
    #[arg(long)]
    materials: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Output folder (created if missing).
    #[arg(short, long)]
    output: PathBuf,
}

/// Key of the sampled-voxel streams.
const SAMPLE_STREAM: u64 = 0x5341_4d50_4c45;
/// Key of the renderings' seeds.
const RENDER_STREAM: u64 = 0x5245_4e44_4552;

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| {
        let log = Log::new("make-training-set", args.quiet);
        let mut options: TrainingOptions = match &args.options {
            Some(text) => serde_json::from_str(text)
                .map_err(|e| Error::invalid(format!("--options is not valid generator options: {e}")))?,
            None => TrainingOptions::default(),
        };
        options.seed = args.seed;
        options.check()?;
        if args.count == 0 || args.samples_per_volume == 0 || args.spp == 0 {
            return Err(Error::invalid("--count, --samples-per-volume and --spp must be at least 1"));
        }
        let materials = Materials::load_or_default(args.materials.as_deref())?;
        let volumes_dir = args.output.join("volumes");
        std::fs::create_dir_all(&volumes_dir).map_err(|e| Error::io(&volumes_dir, e))?;
        log.event(
            "start",
            json!({"output": args.output, "count": args.count, "first": args.first, "seed": args.seed,
                   "samples_per_volume": args.samples_per_volume, "spp": args.spp, "options": options}),
        );
        let bar = log.progress(args.count, "volumes");
        let mut items = Vec::new();
        let (mut total_samples, mut render_seconds) = (0usize, 0.0);
        for index in args.first..args.first + args.count {
            let item = make_item(&args, &options, &materials, index)?;
            total_samples += item["samples"].as_u64().unwrap_or(0) as usize;
            render_seconds += item["seconds_render"].as_f64().unwrap_or(0.0);
            bar.suspend(|| {
                log.event(
                    "volume",
                    json!({"id": item["id"], "form": item["form"], "colour": item["colour"],
                           "shape_zyx": item["shape_zyx"], "surface_voxels": item["surface_voxels"],
                           "samples": item["samples"], "mean_stderr": item["mean_stderr"],
                           "seconds": item["seconds"]}),
                )
            });
            items.push(item);
            bar.inc(1);
        }
        bar.finish_and_clear();
        let seconds = log.elapsed_s();
        let manifest = json!({
            "tool": "make-training-set",
            "version": env!("CARGO_PKG_VERSION"),
            "seed": args.seed,
            "first": args.first,
            "count": args.count,
            "samples_per_volume": args.samples_per_volume,
            "spp": args.spp,
            "materials": args.materials.as_ref().map_or("thesis Table 3.1 (built in)".into(), |p| p.display().to_string()),
            "generator": {"name": "training", "options": options},
            "quantity": "diffuse body reflectance / (1 - F_d,ext), linear RGB, per surface voxel (mc-render)",
            "excluded_test_shapes_zyx": training::test_shapes(),
            "total_samples": total_samples,
            "seconds": round3(seconds),
            "render_seconds": round3(render_seconds),
            "items": items,
        });
        write_json(&args.output.join("manifest.json"), &manifest)?;
        log.event(
            "done",
            json!({"output": args.output, "volumes": args.count, "samples": total_samples,
                   "seconds": round3(seconds), "render_seconds": round3(render_seconds)}),
        );
        Ok(())
    })
}

fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// Generates, samples and renders volume `index`; returns its manifest entry.
fn make_item(args: &Args, options: &TrainingOptions, materials: &Materials, index: u64) -> Result<serde_json::Value> {
    let start = Instant::now();
    let tv = training::build(options, index)?;
    let volume_rel = format!("volumes/{}.npy", tv.id);
    tv.volume.save(&args.output.join(&volume_rel), Some(tv.generator_json(options)))?;
    let seconds_generate = start.elapsed().as_secs_f64();

    let found = surface::find(&tv.volume, &surface::Options::default())?;
    let chosen = choose(found.len(), args.samples_per_volume, Pcg32::keyed(args.seed, [SAMPLE_STREAM, index, 0]));
    let positions: Vec<[i32; 3]> = chosen.iter().map(|&i| found.positions[i]).collect();
    let faces: Vec<u8> = chosen.iter().map(|&i| found.faces[i]).collect();
    let settings = RenderSettings {
        spp: args.spp,
        seed: splitmix64(args.seed ^ splitmix64(RENDER_STREAM ^ splitmix64(index))),
        ..Default::default()
    };
    let render_start = Instant::now();
    let appearance = render(&tv.volume, materials, &positions, &faces, &settings, &|_, _| {})?;
    let seconds_render = render_start.elapsed().as_secs_f64();

    let k = positions.len();
    let file = |suffix: &str| format!("{}_{suffix}.npy", tv.id);
    let flat = |rows: &[[f32; 3]]| rows.iter().flatten().copied().collect::<Vec<f32>>();
    let path = |name: &str| args.output.join(name);
    let flat_positions: Vec<i32> = positions.iter().flatten().copied().collect();
    // The appearance last, so that its presence means the item is complete.
    write_array(&path(&file("positions")), &[k, 3], &flat_positions)?;
    write_array(&path(&file("faces")), &[k], &faces)?;
    write_array(&path(&file("stderr")), &[k, 3], &flat(&appearance.stderr))?;
    write_array(&path(&file("appearance")), &[k, 3], &flat(&appearance.mean))?;
    let mean_stderr = appearance.stderr.iter().flatten().map(|&e| e as f64).sum::<f64>() / (3 * k.max(1)) as f64;
    let mean_rgb: [f64; 3] =
        std::array::from_fn(|c| appearance.mean.iter().map(|m| m[c] as f64).sum::<f64>() / k.max(1) as f64);
    Ok(json!({
        "id": tv.id,
        "index": index,
        "volume": volume_rel,
        "sidecar": format!("volumes/{}.json", tv.id),
        "positions": file("positions"),
        "faces": file("faces"),
        "appearance": file("appearance"),
        "stderr": file("stderr"),
        "shape_zyx": tv.volume.shape,
        "form": tv.item.form.name(),
        "colour": tv.item.colour.label(),
        "counts": printvol::generate::label_counts(&tv.volume),
        "surface_voxels": found.len(),
        "samples": k,
        "spp": args.spp,
        "render_seed": settings.seed,
        "mean_rgb": mean_rgb.map(|m| (m * 1e6).round() / 1e6),
        "mean_stderr": (mean_stderr * 1e6).round() / 1e6,
        "seconds_generate": round3(seconds_generate),
        "seconds_render": round3(seconds_render),
        "seconds": round3(start.elapsed().as_secs_f64()),
    }))
}

/// `k` of `0..n` (all when n ≤ k), drawn without replacement by a partial Fisher–Yates shuffle,
/// returned in increasing order (the surface's raster order).
fn choose(n: usize, k: usize, mut rng: Pcg32) -> Vec<usize> {
    let mut all: Vec<usize> = (0..n).collect();
    if n > k {
        for i in 0..k {
            let j = i + ((rng.next_u32() as u64 * (n - i) as u64) >> 32) as usize;
            all.swap(i, j);
        }
        all.truncate(k);
        all.sort_unstable();
    }
    all
}
