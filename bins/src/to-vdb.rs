//! `to-vdb`: appearance, positions or any grid from `.npy` into an OpenVDB file.

use clap::{ArgGroup, Parser};
use printvol::filters::pyramid::LEVELS;
use printvol::io::npy::{Array, read_array};
use printvol::log::{Log, run_tool};
use printvol::surface::Positions;
use printvol::vdb::layout::{GridSpec, Layout, Source, grid_specs};
use printvol::vdb::{Compression, Grid, GridBuilder, Transform, VdbValue, VdbWriter};
use printvol::volume::Volume;
use printvol::{Error, Result};
use printvol_bins::QuietArg;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Writes an OpenVDB file (format 224, as OpenVDB 10 writes; tree 5-4-3; active voxels only)
/// from float32 .npy values:
///
///   (N, 3) with --positions P.npy (N, 3) int32 (z, y, x)  → a Vec3SGrid NAME (linear RGB:
///                                       "prediction" is the reference implementation's name)
///   (N,) with --positions              → a FloatGrid NAME
///   dense (z, y, x, 3) / (z, y, x)     → a Vec3SGrid / FloatGrid; voxels equal to the
///                                       background are inactive
///   pyramid (3, 9, z, y, x, 2)         → FloatGrids NAME_c<channel>_l<level>_sigma_s and
///                                       _sigma_a (blur-pyramid's output), --levels to pick
///
/// --per-channel writes 3-component values as three FloatGrids NAME_c0, NAME_c1, NAME_c2 (red,
/// green, blue) instead of one Vec3SGrid. Index (x, y, z) = array (x, y, z); world = index ·
/// voxel size, in mm (a ScaleTranslateMap without translation). The background is -1 (each
/// component) for positioned values, as the reference's "prediction" grid, and 0 for dense
/// arrays and pyramids. Logs one JSON line with the grids written.
#[derive(Parser)]
#[command(name = "to-vdb", version, verbatim_doc_comment)]
#[command(group(ArgGroup::new("geometry").required(true).args(["voxel_size", "like"])))]
struct Args {
    /// float32 values: (N, 3) or (N,) with --positions; (z, y, x, 3), (z, y, x) or
    /// (3, 9, z, y, x, 2) without.
    #[arg(long, value_name = "V.npy")]
    values: PathBuf,

    /// int32 (N, 3) voxel positions (z, y, x), row i holding values[i]; each >= 0 (and inside
    /// the volume with --like), no position twice.
    #[arg(long, value_name = "P.npy")]
    positions: Option<PathBuf>,

    /// Voxel size in mm, x first.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_xyz)]
    voxel_size: Option<[f64; 3]>,

    /// Take the voxel size from a volume file (*_discrete_volume.gz, .npy with sidecar, .vdb);
    /// positions and dense arrays must then fit its shape.
    #[arg(long, value_name = "VOLUME")]
    like: Option<PathBuf>,

    /// Grid name, or the prefix of the names with --per-channel and for pyramids.
    #[arg(long, value_name = "NAME")]
    grid_name: String,

    /// zip (zlib per node, OpenVDB's COMPRESS_ZIP) or none; both are read by OpenVDB 10.
    #[arg(long, default_value = "zip", value_name = "zip|none")]
    compression: Compression,

    /// Three FloatGrids (NAME_c0, _c1, _c2) instead of one Vec3SGrid.
    #[arg(long)]
    per_channel: bool,

    /// Pyramid levels to write, comma-separated, 0–8 (default: all).
    #[arg(long, value_name = "L,L,…", value_delimiter = ',')]
    levels: Option<Vec<usize>>,

    /// Background value (each component): -1 for positioned values, 0 for dense ones.
    #[arg(long, value_name = "B", allow_hyphen_values = true)]
    background: Option<f32>,

    #[command(flatten)]
    quiet: QuietArg,

    /// Output .vdb (written to a temporary file and renamed; nothing is left on failure).
    #[arg(short = 'o', long = "output", value_name = "OUT.vdb")]
    output: PathBuf,
}

fn parse_xyz(s: &str) -> std::result::Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let v: Vec<f64> = parts.iter().filter_map(|p| p.trim().parse().ok()).collect();
    if parts.len() != 3 || v.len() != 3 || v.iter().any(|x| !x.is_finite() || *x <= 0.0) {
        return Err(format!("'{s}': give three positive sizes in mm, x first: X,Y,Z"));
    }
    Ok([v[0], v[1], v[2]])
}

fn main() -> ExitCode {
    let args = Args::parse();
    run_tool(|| {
        let log = Log::new("to-vdb", args.quiet.quiet);
        let (voxel, fit) = match (&args.voxel_size, &args.like) {
            (Some(v), _) => (*v, None),
            (None, Some(path)) => {
                let volume = Volume::load(path)?;
                (volume.voxel_size_xyz(), Some((path.as_path(), volume.shape)))
            }
            (None, None) => unreachable!("clap requires one of them"),
        };
        let transform = Transform::scale(voxel)?;
        let values = read_array::<f32>(&args.values)?;
        if let Some(i) = values.data.iter().position(|v| !v.is_finite()) {
            return Err(Error::format(
                &args.values,
                format!(
                    "value {} at {:?} (flat element {i}): values must be finite",
                    values.data[i],
                    unravel(i, &values.shape)
                ),
            ));
        }
        let read_positions = |path: &Path, within| Positions::read(path, within).map(|p| p.rows);
        let layout =
            Layout::classify(&args.values, &values.shape, args.positions.as_deref(), fit, LEVELS, read_positions)?;
        let background = args.background.unwrap_or(layout.default_background());
        if !background.is_finite() {
            return Err(Error::invalid(format!("--background {background} must be finite")));
        }
        check_options(&args, &layout)?;

        let started = std::time::Instant::now();
        let specs = grid_specs(&args.grid_name, &layout, args.per_channel, args.levels.as_deref());
        let mut writer = VdbWriter::create(&args.output, specs.len(), args.compression)?;
        let bar = log.progress(specs.len() as u64, "grids");
        let mut written = Vec::new();
        let mut voxels = 0u64;
        for spec in &specs {
            let (kind, active) = match spec.source {
                Source::Vec3 => put(&mut writer, build_vec3(&args, &layout, &values, background)?, spec, transform)?,
                Source::Component(c) => {
                    put(&mut writer, build_scalar(&args, &layout, &values, background, c)?, spec, transform)?
                }
                Source::Level { channel, level, coefficient } => {
                    let Layout::Pyramid { shape, .. } = layout else { unreachable!() };
                    let n = shape.iter().product::<usize>();
                    let base = (channel * LEVELS + level) * n;
                    let at = |i: usize| values.data[(base + i) * 2 + coefficient];
                    put(&mut writer, dense_grid(shape, background, at), spec, transform)?
                }
            };
            voxels += active;
            written.push(json!({"name": spec.name, "type": kind, "active_voxels": active}));
            bar.inc(1);
        }
        writer.finish()?;
        bar.finish_and_clear();
        let seconds = started.elapsed().as_secs_f64();
        let bytes = std::fs::metadata(&args.output).map(|m| m.len()).unwrap_or(0);
        log.event(
            "written",
            json!({"values": args.values, "positions": args.positions, "output": args.output,
                   "compression": args.compression.to_string(), "voxel_size_mm_xyz": voxel,
                   "background": background, "grids": written, "active_voxels": voxels,
                   "bytes": bytes, "seconds": seconds}),
        );
        Ok(())
    })
}

/// Multi-index of flat element `i` of an array of `shape`.
fn unravel(mut i: usize, shape: &[usize]) -> Vec<usize> {
    let mut index = vec![0; shape.len()];
    for (a, &n) in shape.iter().enumerate().rev() {
        index[a] = i % n.max(1);
        i /= n.max(1);
    }
    index
}

fn check_options(args: &Args, layout: &Layout) -> Result<()> {
    let components = layout.components();
    if args.per_channel && components != Some(3) {
        return Err(Error::invalid("--per-channel needs 3-component values ((N, 3) or (z, y, x, 3))"));
    }
    if let Some(levels) = &args.levels {
        if components.is_some() {
            return Err(Error::invalid("--levels applies to pyramids (3, 9, z, y, x, 2) only"));
        }
        if let Some(l) = levels.iter().find(|&&l| l >= LEVELS) {
            return Err(Error::invalid(format!("--levels: level {l} does not exist (0–8)")));
        }
        if levels.iter().enumerate().any(|(i, l)| levels[..i].contains(l)) {
            return Err(Error::invalid(format!("--levels {levels:?} names a level twice")));
        }
    }
    Ok(())
}

fn put<T: VdbValue>(
    writer: &mut VdbWriter,
    builder: GridBuilder<T>,
    spec: &GridSpec,
    transform: Transform,
) -> Result<(&'static str, u64)> {
    let grid: Grid<T> = builder.build(spec.name.clone(), transform);
    writer.write_grid(&grid)?;
    Ok((T::TREE_TYPE, grid.active_voxel_count()))
}

/// Positioned voxels (all active); a repeated position is an error naming its row.
fn sparse_grid<T: VdbValue>(
    args: &Args,
    positions: &[[i32; 3]],
    background: T,
    at: impl Fn(usize) -> T,
) -> Result<GridBuilder<T>> {
    let mut builder = GridBuilder::new(background);
    for (row, &ijk) in positions.iter().enumerate() {
        if !builder.set(ijk, at(row)) {
            let ppath = args.positions.as_deref().unwrap_or(Path::new("positions"));
            let zyx = [ijk[2], ijk[1], ijk[0]];
            return Err(Error::format(ppath, format!("row {row}: position (z, y, x) {zyx:?} repeats an earlier row")));
        }
    }
    Ok(builder)
}

/// Every voxel of a dense (z, y, x) array that differs from the background.
fn dense_grid<T: VdbValue>(shape: [usize; 3], background: T, at: impl Fn(usize) -> T) -> GridBuilder<T> {
    let mut builder = GridBuilder::new(background);
    let [nz, ny, nx] = shape;
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let v = at((z * ny + y) * nx + x);
                if v != background {
                    builder.set([x as i32, y as i32, z as i32], v);
                }
            }
        }
    }
    builder
}

fn build_vec3(args: &Args, layout: &Layout, values: &Array<f32>, background: f32) -> Result<GridBuilder<[f32; 3]>> {
    let at = |i: usize| [values.data[3 * i], values.data[3 * i + 1], values.data[3 * i + 2]];
    Ok(match layout {
        Layout::Sparse { positions, .. } => sparse_grid(args, positions, [background; 3], at)?,
        Layout::Dense { shape, .. } => dense_grid(*shape, [background; 3], at),
        Layout::Pyramid { .. } => unreachable!("pyramids are written per level"),
    })
}

fn build_scalar(
    args: &Args,
    layout: &Layout,
    values: &Array<f32>,
    background: f32,
    c: usize,
) -> Result<GridBuilder<f32>> {
    let (components, dense) = match layout {
        Layout::Sparse { components, .. } => (*components, None),
        Layout::Dense { components, shape } => (*components, Some(*shape)),
        Layout::Pyramid { .. } => unreachable!("pyramids are written per level"),
    };
    let at = |i: usize| values.data[components * i + c];
    Ok(match (layout, dense) {
        (Layout::Sparse { positions, .. }, _) => sparse_grid(args, positions, background, at)?,
        (_, Some(shape)) => dense_grid(shape, background, at),
        _ => unreachable!(),
    })
}
