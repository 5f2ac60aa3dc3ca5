//! optimize-print: the materials under one face of a print chosen so that the face shows a
//! target image (docs/optimize.md), and the judgement of the result by Monte Carlo.

use clap::{Parser, Subcommand};
use printvol::io::atomic::OutputFolder;
use printvol::io::npy;
use printvol::io::png::{Rgb8, read_rgb_png, write_png};
use printvol::log::{Log, peak_rss_mib, run_tool_naming};
use printvol::materials::{BLACK, Materials, WHITE};
use printvol::optimize::report::{self as files, Iteration, Judged, Report, RoundSwaps, Summary, corrected_target};
use printvol::optimize::{
    Interpolation, Layout, MixtureTable, Problem, RefineSettings, Settings, discretize, face_pixel_mm, face_pixels,
    media_relative, naive_fractions, optimize, refine, target_appearance,
};
use printvol::picture::figures::{de_colour, upscale};
use printvol::picture::view::{srgb_of, to_square_pixels};
use printvol::surface::{Face, FaceSet, Positions};
use printvol::volume::Volume;
use printvol::{Error, Result};
use printvol_bins::{MaterialsArg, QuietArg, refuse_output_over_input};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Optimises the materials within --depth-mm below one face of a print so that, as m34 predicts
/// it on box stencils (Config A), the face shows --target: Adam on a softmax relaxation of the
/// five printing materials per voxel, with the exact gradient (m34's input gradient, the adjoint
/// of the box filter), then error-diffused back to one material per voxel. The naive baseline
/// gives each column the mixture of the table (--mixtures, from measure-mixtures) nearest its
/// target, on the table's own grid or, with --naive-steps, on a finer grid interpolated from it.
///
///   optimize-print --volume V --target T.png --model DIR --mixtures M.json -o DIR
///       writes DIR/ optimized_discrete_volume.gz naive_discrete_volume.gz positions.npy
///       target.npy aim.npy predicted_{relaxed,optimized,naive}.npy optimize.json (all or none)
///   optimize-print report --dir DIR
///       reads DIR's optimized_mc.npy and naive_mc.npy (mc-render at DIR/positions.npy) and
///       writes DIR/report.json and DIR/optimize.png
///
/// The image is stretched over the face's extent as seen from outside (from +z: x right, y up),
/// sampled bilinearly in linear RGB at each surface voxel, then mapped media-relative: its black
/// and white become solid black's and solid white's measured appearance.
#[derive(Parser)]
#[command(name = "optimize-print", version, verbatim_doc_comment, args_conflicts_with_subcommands = true)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// The print: *_discrete_volume.gz, .npy with its sidecar, or .vdb.
    #[arg(long)]
    volume: Option<PathBuf>,
    /// The target texture: an 8-bit RGB PNG.
    #[arg(long, value_name = "T.png")]
    target: Option<PathBuf>,
    /// The face that carries the target (one of +z, -z, +y, -y, +x, -x).
    #[arg(long, default_value = "+z")]
    faces: String,
    /// Depth below the face whose voxels may change, mm (a voxel counts if its centre is within).
    #[arg(long, default_value_t = 1.0)]
    depth_mm: f64,
    /// Adam steps.
    #[arg(long, default_value_t = 40)]
    iterations: usize,
    /// Adam's rate on the softmax logits.
    #[arg(long, default_value_t = 0.8)]
    learning_rate: f64,
    /// How many of the last iterations evaluate the loss straight-through (at the print the
    /// fractions discretise to, the gradient passed on to the fractions); the ones before
    /// evaluate it at the mixtures themselves (continuous, faster, but m34 never saw mixed voxels
    /// in training). The result is the best print of those last iterations.
    #[arg(long, default_value_t = 0, value_name = "N")]
    straight_through: usize,
    /// Rounds of discrete refinement after the descent's optimum is made discrete: each column
    /// proposes the single-voxel swap m34's gradient at the print says helps most, the most
    /// promising share of them is predicted, and the swaps that lowered the loss around their
    /// column are kept (docs/optimize.md §3). Each round is one forward pass and one forward and
    /// backward pass of the print.
    #[arg(long, default_value_t = 0, value_name = "N")]
    refine: usize,
    /// Monte Carlo judges the centre voxel of every S × S block of the face's voxels
    /// (judged_positions.npy): a stratified sample, so that it can afford enough samples per
    /// voxel for its noise not to dominate the ΔE2000.
    #[arg(long, default_value_t = 1, value_name = "S")]
    judge_stride: usize,
    /// An earlier run of the same print, face and depth, judged by Monte Carlo at every voxel:
    /// aim the prediction at the target less the network's error on that run's optimised print
    /// (its Monte Carlo less its prediction), so that the new print's real appearance lands on
    /// the target. The naive print and target.npy stay the target's own.
    #[arg(long, value_name = "DIR")]
    correct_by: Option<PathBuf>,
    /// The appearance model folder (m34, trained on box stencils).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// The mixture table of measure-mixtures.
    #[arg(long, value_name = "M.json")]
    mixtures: Option<PathBuf>,
    /// The naive baseline picks from the table interpolated on a grid of step 1/N (a multiple of
    /// the table's steps, at most 32): piecewise linear between the measured mixtures, so a
    /// column's mixture is not held to the measured steps. Default: the table's own grid.
    #[arg(long, value_name = "N")]
    naive_steps: Option<u32>,
    /// What --naive-steps interpolates linearly in the fractions: `ks`, Kubelka–Munk's K/S of
    /// each channel (linear in an ideal mixture's concentrations), or `appearance` itself.
    #[arg(long, default_value = "ks", value_name = "SPACE")]
    naive_interpolation: String,
    #[command(flatten)]
    materials: MaterialsArg,
    #[command(flatten)]
    quiet: QuietArg,
    /// Output folder.
    #[arg(short, long, value_name = "DIR")]
    output: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Judges DIR's two prints by their Monte Carlo appearance: DIR/report.json, DIR/optimize.png.
    Report {
        #[arg(long, value_name = "DIR")]
        dir: PathBuf,
    },
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool_naming(
        &[
            ("depth", "--depth-mm"),
            ("materials", "--materials"),
            ("faces", "--faces"),
            ("naive steps", "--naive-steps"),
            ("naive interpolation", "--naive-interpolation"),
        ],
        || match &args.command {
            Some(Command::Report { dir }) => report(dir, args.quiet.quiet),
            None => run(&args),
        },
    )
}

fn required<'a>(value: &'a Option<PathBuf>, flag: &str) -> Result<&'a PathBuf> {
    value.as_ref().ok_or_else(|| Error::invalid(format!("{flag} is required (or use the report subcommand)")))
}

fn parse_face(text: &str) -> Result<Face> {
    let set: FaceSet = text.parse().map_err(|e: String| Error::setting("faces", e))?;
    let faces: Vec<Face> = set.faces().collect();
    match faces[..] {
        [face] => Ok(face),
        _ => Err(Error::setting(
            "faces",
            format!("{text:?}: give exactly one face; a print is optimised one face at a time"),
        )),
    }
}

fn run(args: &Args) -> Result<()> {
    let started = Instant::now();
    let (volume_path, target_path) = (required(&args.volume, "--volume")?, required(&args.target, "--target")?);
    let (model_dir, mixtures_path) = (required(&args.model, "--model")?, required(&args.mixtures, "--mixtures")?);
    let output = required(&args.output, "-o")?;
    let log = Log::new("optimize-print", args.quiet.quiet);
    if args.iterations == 0 || !(args.learning_rate.is_finite() && args.learning_rate > 0.0) || args.judge_stride == 0 {
        return Err(Error::invalid("--iterations and --judge-stride must be at least 1 and --learning-rate positive"));
    }
    let face = parse_face(&args.faces)?;
    // A rerun on a print of an earlier run must not replace the volume it reads.
    // Nor the earlier run that corrects it.
    let outputs: Vec<PathBuf> = [files::OPTIMIZED_VOLUME, files::NAIVE_VOLUME, files::PREDICTED_OPTIMIZED]
        .iter()
        .map(|f| output.join(f))
        .collect();
    let correction = args.correct_by.as_ref().map(|dir| dir.join(files::PREDICTED_OPTIMIZED));
    let mut inputs = vec![volume_path.as_path(), target_path.as_path(), mixtures_path.as_path()];
    inputs.extend(correction.as_deref());
    refuse_output_over_input(&outputs.iter().map(PathBuf::as_path).collect::<Vec<_>>(), &inputs)?;
    let materials = Materials::load_or_default(args.materials.materials.as_deref())?;
    let volume = Volume::load_checked(volume_path, &materials)?;
    let image = read_rgb_png(target_path)?;
    let layout = Layout::new(&volume, volume_path, face, args.depth_mm)?;
    // The descent's fields take 192 bytes per voxel, 192 times the labels: checked before they exist.
    printvol::limits::check_bytes(
        &format!("optimising {} ({:?} voxels)", volume_path.display(), volume.shape),
        Problem::bytes_needed(volume.shape),
    )?;
    let table = MixtureTable::load(mixtures_path)?;
    // MixtureTable::load refuses a table without either.
    let solid = |ink| table.solid(ink).expect("a loaded table has solid black and white").appearance;
    let (black, white) = (solid(BLACK), solid(WHITE));
    let target = media_relative(&target_appearance(&image, &layout), black, white);
    let aim = match &args.correct_by {
        Some(dir) => corrected_target(dir, &layout.positions, volume.shape, &target)?,
        None => target.clone(),
    };
    let (model, config) = printvol::rpnn::load_model(model_dir)?;
    if !config.trained {
        return Err(Error::format(model_dir, "the model is untrained: its gradient would mean nothing"));
    }
    log.event(
        "start",
        json!({"volume": volume_path, "face": face.name(), "positions": layout.positions.len(), "variables": layout.variables.len(), "depth_mm": args.depth_mm}),
    );
    let problem = Problem::new(&volume, &materials, &model, &layout, aim);
    let naive_steps = args.naive_steps.unwrap_or(table.steps);
    let interpolation = Interpolation::parse(&args.naive_interpolation)?;
    let naive_table = table.refined(naive_steps, interpolation, mixtures_path)?;
    let naive = naive_fractions(&layout, &target, &naive_table);
    let naive_volume = discretize(&volume, &layout, &naive);

    let refine_steps = if args.refine > 0 { args.refine + 1 } else { 0 };
    let progress = log.progress((args.iterations + 1 + refine_steps) as u64, "optimising");
    let mut history = Vec::new();
    let settings = Settings {
        iterations: args.iterations,
        learning_rate: args.learning_rate,
        straight_through: args.straight_through,
    };
    let (best, relaxed) = optimize(&problem, &naive, settings, |i, relaxation, e| {
        let step = Iteration {
            iteration: i,
            relaxation: relaxation.name().into(),
            loss: e.loss,
            de2000: e.de2000,
            seconds: started.elapsed().as_secs_f64(),
            swaps: None,
        };
        log.event("iteration", json!(step));
        history.push(step);
        progress.inc(1);
    });
    let discretized = discretize(&volume, &layout, &best);
    let (optimized_volume, predicted_optimized, predicted_discretized) = if args.refine == 0 {
        let predicted = problem.predict_volume(&discretized);
        (discretized, predicted, None)
    } else {
        let refinement = RefineSettings { rounds: args.refine, ..RefineSettings::default() };
        let mut before = None;
        let (print, predicted) = refine(&problem, discretized, refinement, |round| {
            if round.round == 0 {
                before = Some(round.de2000);
            }
            let step = Iteration {
                iteration: args.iterations + round.round,
                relaxation: "discrete".into(),
                loss: round.loss,
                de2000: round.de2000,
                seconds: started.elapsed().as_secs_f64(),
                swaps: Some(RoundSwaps { proposed: round.proposed, kept: round.kept, accepted: round.accepted }),
            };
            log.event("iteration", json!(step));
            history.push(step);
            progress.inc(1);
        });
        (print, predicted, before)
    };
    progress.finish_and_clear();
    let predicted_naive = problem.predict_volume(&naive_volume);

    let folder = OutputFolder::create(output)?;
    let at = |name: &str| folder.path().join(name);
    optimized_volume.save(&at(files::OPTIMIZED_VOLUME), None)?;
    naive_volume.save(&at(files::NAIVE_VOLUME), None)?;
    let rows: Vec<[i32; 3]> = layout.positions.iter().map(|p| p.map(|v| v as i32)).collect();
    Positions::write(&at(files::POSITIONS), &rows)?;
    let judged = layout.judged(args.judge_stride);
    let judged_rows: Vec<[i32; 3]> = judged.iter().map(|&i| rows[i]).collect();
    Positions::write(&at(files::JUDGED_POSITIONS), &judged_rows)?;
    let judged_index: Vec<i32> = judged.iter().map(|&i| i as i32).collect();
    npy::write_array(&at(files::JUDGED), &[judged.len()], &judged_index)?;
    let n = layout.positions.len();
    for (name, rgb) in [(files::TARGET, &target[..]), (files::AIM, problem.target())] {
        let values: Vec<f32> = rgb.iter().flatten().map(|&v| v as f32).collect();
        npy::write_array(&at(name), &[n, 3], &values)?;
    }
    for (name, e) in [
        (files::PREDICTED_RELAXED, &relaxed),
        (files::PREDICTED_OPTIMIZED, &predicted_optimized),
        (files::PREDICTED_NAIVE, &predicted_naive),
    ] {
        let values: Vec<f32> = e.appearance.iter().flatten().copied().collect();
        npy::write_array(&at(name), &[n, 3], &values)?;
    }
    let summary = Summary {
        tool: "optimize-print".into(),
        volume: volume_path.clone(),
        target_image: target_path.clone(),
        model: model_dir.clone(),
        mixtures: mixtures_path.clone(),
        naive_steps,
        naive_interpolation: (naive_steps != table.steps).then(|| interpolation.name().to_string()),
        materials: Materials::source_description(args.materials.materials.as_deref()),
        face: face.name().into(),
        depth_mm: args.depth_mm,
        iterations: args.iterations,
        learning_rate: args.learning_rate,
        straight_through: settings.straight_through,
        refine_rounds: args.refine,
        positions: n,
        variables: layout.variables.len(),
        judge_stride: args.judge_stride.max(1),
        judged: judged.len(),
        black,
        white,
        predicted_de2000_naive: predicted_naive.de2000,
        predicted_de2000_relaxed: relaxed.de2000,
        predicted_de2000_optimized: predicted_optimized.de2000,
        predicted_de2000_discretized: predicted_discretized,
        history,
        seconds: started.elapsed().as_secs_f64(),
        peak_rss_mib: peak_rss_mib(),
        corrected_by: args.correct_by.clone(),
    };
    printvol::io::json::write_json(&at(files::SUMMARY), &summary)?;
    folder.commit()?;
    log.event(
        "done",
        json!({"output": output, "predicted_de2000_naive": summary.predicted_de2000_naive, "predicted_de2000_relaxed": summary.predicted_de2000_relaxed, "predicted_de2000_optimized": summary.predicted_de2000_optimized, "seconds": summary.seconds, "peak_rss_mib": summary.peak_rss_mib}),
    );
    Ok(())
}

/// Scale of the ΔE maps: 0 (dark) to this (bright).
const DE_MAP_MAX: f64 = 10.0;

fn report(dir: &Path, quiet: bool) -> Result<()> {
    let log = Log::new("optimize-print", quiet);
    let summary: Summary = printvol::io::json::read_json(&dir.join(files::SUMMARY))?;
    let face = parse_face(&summary.face).map_err(|e| Error::format(dir.join(files::SUMMARY), e.to_string()))?;
    let volume = Volume::load(&dir.join(files::OPTIMIZED_VOLUME))?;
    let positions = Positions::read(&dir.join(files::POSITIONS), Some(volume.shape))?.indices();
    let n = positions.len();
    let judged_path = dir.join(files::JUDGED);
    let judged: Vec<usize> = npy::read_array_shaped::<i32>(&judged_path, &[None])?
        .data
        .iter()
        .map(|&i| {
            usize::try_from(i)
                .ok()
                .filter(|&i| i < n)
                .ok_or_else(|| Error::format(&judged_path, format!("row {i} is not one of the {n} positions")))
        })
        .collect::<Result<_>>()?;
    let rgb = |name: &str, rows: usize| files::read_rgb(&dir.join(name), rows);
    let at_judged =
        |all: Vec<f32>| -> Vec<f32> { judged.iter().flat_map(|&i| all[3 * i..3 * i + 3].to_vec()).collect() };
    let target = at_judged(rgb(files::TARGET, n)?);
    let predicted = at_judged(rgb(files::PREDICTED_OPTIMIZED, n)?);
    let predicted_naive = at_judged(rgb(files::PREDICTED_NAIVE, n)?);
    let (mc_optimized, mc_naive) = (rgb(files::MC_OPTIMIZED, judged.len())?, rgb(files::MC_NAIVE, judged.len())?);
    // The table the run's baseline was picked from: each judged voxel's mixture, as measured or
    // as interpolated on the run's finer grid.
    let measured = MixtureTable::load(&summary.mixtures)?;
    let interpolation = Interpolation::parse(summary.naive_interpolation.as_deref().unwrap_or("appearance"))
        .map_err(|e| Error::format(dir.join(files::SUMMARY), e.to_string()))?;
    let table = match summary.naive_steps {
        0 => measured,
        steps => measured.refined(steps, interpolation, &summary.mixtures)?,
    };
    let judged_targets: Vec<[f64; 3]> = target.chunks_exact(3).map(|t| [t[0], t[1], t[2]].map(f64::from)).collect();
    let naive_table: Vec<f32> =
        table.nearest(&judged_targets).iter().flat_map(|&i| table.mixtures[i].appearance.map(|v| v as f32)).collect();
    let pixels = face_pixels(volume.shape, face, &positions);
    let voxel = face_pixel_mm(face, volume.voxel_size_zyx());
    let block_voxels = [voxel.0, voxel.1].map(|mm| ((files::BLOCK_MM / mm).round() as usize).max(1));
    let judged_pixels: Vec<(usize, usize)> = judged.iter().map(|&i| pixels[i]).collect();
    let (block, blocks) = files::blocks_of(&judged_pixels, block_voxels);
    let arrays = Judged {
        target: &target,
        predicted_optimized: &predicted,
        predicted_naive: &predicted_naive,
        mc_optimized: &mc_optimized,
        mc_naive: &mc_naive,
        naive_table: &naive_table,
    };
    let report = Report::new(&arrays, &block, blocks, block_voxels);

    // The pictures at the judged grid: one pixel per judged voxel, then square pixels.
    let stride = summary.judge_stride.max(1);
    let cells: Vec<(usize, usize)> = judged_pixels.iter().map(|&(c, r)| (c / stride, r / stride)).collect();
    let (width, height) =
        (cells.iter().map(|c| c.0).max().unwrap_or(0) + 1, cells.iter().map(|c| c.1).max().unwrap_or(0) + 1);
    let cell_mm = (voxel.0 * stride as f64, voxel.1 * stride as f64);
    let paint = |colour: &dyn Fn(usize) -> [u8; 3]| {
        let mut native = Rgb8::new(width, height, [128, 128, 128]);
        for (k, &(c, r)) in cells.iter().enumerate() {
            native.set(c, r, colour(k));
        }
        to_square_pixels(&native, cell_mm, cell_mm.0.min(cell_mm.1))
    };
    let de_naive = files::delta_e(&mc_naive, &target);
    let de_optimized = files::delta_e(&mc_optimized, &target);
    let items = vec![
        ("target".to_string(), paint(&|k| srgb_of(&target, k))),
        (format!("naive MC {:.2}", report.de2000_mc_naive), paint(&|k| srgb_of(&mc_naive, k))),
        ("optimised pred".to_string(), paint(&|k| srgb_of(&predicted, k))),
        (format!("optimised MC {:.2}", report.de2000_mc_optimized), paint(&|k| srgb_of(&mc_optimized, k))),
        (format!("dE naive 0-{DE_MAP_MAX}"), paint(&|k| de_colour(de_naive[k], DE_MAP_MAX))),
        (format!("dE optimised 0-{DE_MAP_MAX}"), paint(&|k| de_colour(de_optimized[k], DE_MAP_MAX))),
    ];
    let largest = items.iter().map(|(_, i)| i.width.max(i.height)).max().unwrap_or(1);
    let factor = (240 / largest.max(1)).max(1);
    let items: Vec<(String, Rgb8)> = items.into_iter().map(|(l, i)| (l, upscale(&i, factor))).collect();
    printvol::io::json::write_json(&dir.join(files::REPORT), &report)?;
    write_png(&dir.join(files::PICTURE), &printvol::picture::charts::panel(&items))?;
    log.event("done", json!(report));
    Ok(())
}
