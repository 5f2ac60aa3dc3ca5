//! `bench-repnet`: error against training time of the representation network, for the 2D image
//! (thesis Table 5.1 network, thesis settings and ours) and one slab (Table 5.6 network, the
//! thesis's plain sampling and ours: the stencil region of the top surface with bandwidth-matched
//! counts; and the `grid` representation, issue 14, with the same sampling), with samples/s,
//! queries/s and peak memory. Short by design (about 3 minutes with the defaults); docs/repnet.md
//! holds the longer measurements.

use clap::Parser;
use printvol::log::{Log, run_tool};
use printvol::repnet::config::RepresentationConfig;
use printvol::repnet::data::{Channel, image_data, pyramid_data};
use printvol::repnet::{Config, Domain, GridData, Model, SamplePlan, TrainOptions, train};
use printvol::surface::Positions;
use printvol::{Error, Result};
use printvol_bins::SeedArg;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

/// Trains the representation network for a few fixed time budgets and prints a table of error
/// (PSNR for the image; for the slab nRMSE = RMSE / max pooled over the 9 levels, over the region
/// the stencils of the slab's top-surface voxels reach) against training time,
/// with training samples/s, queries/s of the trained model (QUERIES random positions at level 2,
/// batched and in parallel as query-stencils asks them) and the peak resident memory of each case
/// (Linux VmHWM, reset between cases through /proc/self/clear_refs where the kernel allows it).
#[derive(Parser)]
#[command(name = "bench-repnet", version, verbatim_doc_comment)]
struct Cli {
    /// The 2D image (default: data/images/astronaut128.png in the repository).
    #[arg(long, value_name = "X.png")]
    image: Option<PathBuf>,
    /// A blur-pyramid output for the slab, with --surface (default: `edge` made with
    /// make-volumes, blur-pyramid and surface-voxels --faces +z next to this executable, in a
    /// temporary folder).
    #[arg(long, value_name = "P.npy", requires = "surface")]
    pyramid: Option<PathBuf>,
    /// The slab's surface voxels, (N, 3) int32 (z, y, x), e.g. surface-voxels' positions.npy.
    #[arg(long, value_name = "positions.npy", requires = "pyramid")]
    surface: Option<PathBuf>,
    /// Seconds per image case.
    #[arg(long, default_value_t = 30.0, value_name = "S")]
    image_seconds: f64,
    /// Seconds per slab case.
    #[arg(long, default_value_t = 40.0, value_name = "S")]
    slab_seconds: f64,
    /// Evaluate about this often (seconds) for the curves.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    eval_every: f64,
    #[command(flatten)]
    seed: SeedArg,
    /// Also write every case's curve as JSON lines here.
    #[arg(long, value_name = "OUT.jsonl")]
    json: Option<PathBuf>,
}

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().map_err(|e| Error::invalid(format!("cannot locate this executable: {e}")))?;
    let path = exe.with_file_name(name);
    if !path.exists() {
        return Err(Error::invalid(format!("{} not found: build it or pass --pyramid", path.display())));
    }
    Ok(path)
}

fn run(cmd: &mut Command) -> Result<()> {
    let out = cmd.output().map_err(|e| Error::invalid(format!("cannot run {cmd:?}: {e}")))?;
    if !out.status.success() {
        return Err(Error::invalid(format!("{cmd:?} failed: {}", String::from_utf8_lossy(&out.stderr))));
    }
    Ok(())
}

/// Makes the `edge` slab's pyramid and top-surface voxels in `dir`.
fn make_edge(dir: &Path) -> Result<(PathBuf, PathBuf)> {
    run(Command::new(sibling("make-volumes")?).args(["--only", "edge", "--quiet", "--out-dir"]).arg(dir))?;
    run(Command::new(sibling("surface-voxels")?)
        .arg("--volume")
        .arg(dir.join("edge.npy"))
        .args(["--faces", "+z", "--quiet", "-o"])
        .arg(dir.join("surface")))?;
    let p = dir.join("edge-gauss.npy");
    run(Command::new(sibling("blur-pyramid")?)
        .arg("--volume")
        .arg(dir.join("edge.npy"))
        .arg("--quiet")
        .arg("-o")
        .arg(&p))?;
    Ok((p, dir.join("surface/positions.npy")))
}

/// The per-level stencil region of the surface voxels in `path`.
fn region_of(path: &Path, data: &GridData) -> Result<Vec<Vec<u32>>> {
    let shape = [data.shape[0], data.shape[1], data.shape[2]];
    let centres: Vec<[usize; 3]> = Positions::read(path, None)?
        .indices()
        .into_iter()
        .filter(|p| p.iter().zip(&shape).all(|(&i, &n)| i < n))
        .collect();
    if centres.is_empty() {
        return Err(Error::format(path, "no surface voxels inside the volume"));
    }
    data.stencil_region(&centres)
}

struct Case {
    name: String,
    curve: Vec<(f64, u64, f64)>, // (training seconds, samples, error)
    samples_per_s: f64,
    queries_per_s: f64,
    final_error: f64,
    peak: Option<f64>,
    peak_is_case: bool,
}

/// PSNR over all levels and outputs pooled (image) or the region's nRMSE pooled over levels (slab).
fn error_of(record: &Value, image: bool) -> f64 {
    let v: Vec<f64> = record[if image { "psnr" } else { "region_nrmse" }]
        .as_array()
        .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
        .unwrap_or_default();
    if v.is_empty() {
        return f64::NAN;
    }
    if image {
        let mse = v.iter().map(|p| 10f64.powf(-p / 10.0)).sum::<f64>() / v.len() as f64;
        -10.0 * mse.log10()
    } else {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }
}

#[allow(clippy::too_many_arguments)]
fn bench_case(
    name: &str,
    data: &GridData,
    kind: &str,
    config: &RepresentationConfig,
    seconds: f64,
    plan: SamplePlan,
    eval_region: Option<Vec<Vec<u32>>>,
    cli: &Cli,
    eval_cells: usize,
) -> Result<Case> {
    let peak_is_case = printvol::log::reset_peak_rss();
    let domain = Domain {
        kind: kind.into(),
        shape: data.shape.clone(),
        level_sd: data.level_sd.clone(),
        output_max: data.output_max(),
        output_names: (0..data.outputs).map(|i| format!("out{i}")).collect(),
        source: name.into(),
        zero_faces: data.zero_faces,
    };
    let mut model = Model::new(config, domain, cli.seed.seed)?;
    let options = TrainOptions {
        epochs: usize::MAX / 2,
        time_budget_s: Some(seconds),
        sample_budget: None,
        seed: cli.seed.seed,
        checkpoint_dir: None,
        checkpoint_every_s: f64::INFINITY,
        eval_every_s: cli.eval_every,
        eval_cells,
        quiet: true,
        plan,
        eval_region,
    };
    let image = kind == "image";
    let mut curve = Vec::new();
    let log = Log::new("bench-repnet", true);
    let mut sink = |v: &Value| -> Result<()> {
        if matches!(v["event"].as_str(), Some("progress") | Some("trained")) {
            let samples = v["samples"].as_u64().unwrap_or(0);
            let sps = v["samples_per_s"].as_f64().unwrap_or(f64::NAN);
            let point = (samples as f64 / sps.max(1e-9), samples, error_of(v, image));
            // The final record repeats the last progress record when no step came between.
            if curve.last().is_some_and(|c: &(f64, u64, f64)| c.1 == samples) {
                curve.pop();
            }
            curve.push(point);
        }
        Ok(())
    };
    let summary = train(&mut model, data, &options, &log, &mut sink)?;
    let final_error = curve.last().map_or(f64::NAN, |c| c.2);
    let mut rng = printvol::rng::Pcg32::new(cli.seed.seed, 7);
    let positions: Vec<f32> = (0..QUERIES * model.dims()).map(|_| rng.uniform() as f32).collect();
    let t0 = std::time::Instant::now();
    let values = model.query_flat(&positions, &model.level_sigma(2.min(model.levels() - 1)));
    let queries_per_s = QUERIES as f64 / t0.elapsed().as_secs_f64();
    std::hint::black_box(values);
    Ok(Case {
        name: name.into(),
        curve,
        samples_per_s: summary.samples_per_s,
        queries_per_s,
        final_error,
        peak: printvol::log::peak_rss_mib(),
        peak_is_case,
    })
}

/// Positions per query-speed measurement.
const QUERIES: usize = 1 << 18;

fn main() -> ExitCode {
    run_tool(|| {
        let cli = Cli::parse();
        let configs = repo_root().join("data/configs/repnet");
        let image_path = cli.image.clone().unwrap_or_else(|| repo_root().join("data/images/astronaut128.png"));
        let tmp = tempdir()?;
        let (pyramid, surface) = match (&cli.pyramid, &cli.surface) {
            (Some(p), Some(s)) => (p.clone(), s.clone()),
            _ => make_edge(&tmp)?,
        };
        let image = image_data(&image_path, &[0.0])?;
        let t51 = Config::read(&configs.join("table-5.1.json"))?;
        let mut t51_ours = t51.clone();
        t51_ours.learning_rate = 2e-3;
        let (t51, t51_ours) = (t51.into(), t51_ours.into());
        let t56 = Config::read(&configs.join("table-5.6.json"))?.into();
        // Config C's grid, with the two outputs of one channel as the MLP's.
        let grid = match RepresentationConfig::read(&configs.join("grid.json"))? {
            RepresentationConfig::Grid(mut g) => {
                g.network.output_dimensions = 2;
                RepresentationConfig::Grid(g)
            }
            RepresentationConfig::Mlp(_) => return Err(Error::invalid("data/configs/repnet/grid.json is not a grid")),
        };
        let threads = rayon::current_num_threads();
        eprintln!(
            "bench-repnet: {threads} threads; image {} s per case, slab {} s per case",
            cli.image_seconds, cli.slab_seconds
        );
        let mut cases = vec![
            bench_case(
                "image, Table 5.1, thesis (lr 5e-5)",
                &image,
                "image",
                &t51,
                cli.image_seconds,
                SamplePlan::default(),
                None,
                &cli,
                1 << 20,
            )?,
            bench_case(
                "image, Table 5.1, ours (lr 2e-3)",
                &image,
                "image",
                &t51_ours,
                cli.image_seconds,
                SamplePlan::default(),
                None,
                &cli,
                1 << 20,
            )?,
        ];
        // The slab is loaded only now, so that the image cases' peak memory does not include it.
        drop(image);
        let slab = pyramid_data(&pyramid, Channel::One(0))?;
        let region = region_of(&surface, &slab)?;
        let ours = SamplePlan { region: Some(region.clone()), bandwidth_stride: Some(0.5), min_level_samples: 65536 };
        cases.extend([
            bench_case(
                "slab, Table 5.6, thesis (plain sampling)",
                &slab,
                "volume",
                &t56,
                cli.slab_seconds,
                SamplePlan::default(),
                Some(region.clone()),
                &cli,
                8192,
            )?,
            bench_case(
                "slab, Table 5.6, ours (region+bandwidth)",
                &slab,
                "volume",
                &t56,
                cli.slab_seconds,
                ours.clone(),
                None,
                &cli,
                8192,
            )?,
            bench_case(
                "slab, grid (region+bandwidth)",
                &slab,
                "volume",
                &grid,
                cli.slab_seconds,
                ours,
                None,
                &cli,
                8192,
            )?,
        ]);
        println!(
            "# error against training time ({threads} threads; image: PSNR dB, all pixels; slab: nRMSE pooled over the 9 levels over the top surface's stencil region, at most 8192 random voxels per level)"
        );
        println!(
            "{:<42} {:>8} {:>11} {:>10} {:>11} {:>11} {:>9}",
            "case", "train s", "samples", "error", "samples/s", "queries/s", "peak MiB"
        );
        for c in &cases {
            for (i, &(t, n, err)) in c.curve.iter().enumerate() {
                let last = i + 1 == c.curve.len();
                let (sps, qps, peak) = if last {
                    (
                        format!("{:.0}", c.samples_per_s),
                        format!("{:.0}", c.queries_per_s),
                        c.peak.map_or("-".into(), |p| format!("{p:.0}{}", if c.peak_is_case { "" } else { "*" })),
                    )
                } else {
                    (String::new(), String::new(), String::new())
                };
                let err = if c.name.starts_with("image") { format!("{err:.2} dB") } else { format!("{err:.4}") };
                println!(
                    "{:<42} {t:>8.1} {n:>11} {err:>10} {sps:>11} {qps:>11} {peak:>9}",
                    if i == 0 { c.name.as_str() } else { "" }
                );
            }
        }
        if cases.iter().any(|c| !c.peak_is_case) {
            println!("* peak of the whole process so far (VmHWM could not be reset)");
        }
        if let Some(path) = &cli.json {
            let mut text = String::new();
            for c in &cases {
                let rec = json!({"case": c.name, "samples_per_s": c.samples_per_s, "queries_per_s": c.queries_per_s, "final_error": c.final_error,
                    "peak_mib": c.peak, "curve": c.curve.iter().map(|&(t, n, e)| json!([t, n, e])).collect::<Vec<_>>()});
                text.push_str(&rec.to_string());
                text.push('\n');
            }
            std::fs::write(path, text).map_err(|e| Error::io(path, e))?;
        }
        let _ = std::fs::remove_dir_all(&tmp);
        Ok(())
    })
}

/// A fresh folder under the system's temporary directory.
fn tempdir() -> Result<PathBuf> {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    let dir = std::env::temp_dir().join(format!("bench-repnet-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    Ok(dir)
}
