//! `picture`: PNG figures of the pipeline's data.

use clap::{Parser, Subcommand};
use printvol::io::png::write_png;
use printvol::log::run_tool_naming;
use printvol::picture::charts::{self, FieldSelection};
use printvol::picture::figures::{self, CompareOptions, Labelled};
use printvol::picture::view::{self, Side};
use printvol_bins::{QuietArg, refuse_output_over_input};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "picture",
    version,
    about = "PNG figures: surface views, slices, scatter plots, training curves, panels, comparisons with ΔE2000 maps, several sides"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
    #[command(flatten)]
    quiet: QuietArg,
}

#[derive(Subcommand)]
enum Command {
    /// The surface appearance seen from one side (thesis Figs. 5.18–5.22): per pixel the first
    /// voxel of POSITIONS along the ray, its linear RGB encoded to sRGB; no voxel: grey.
    Surface {
        /// Appearance (N, 3) float32, linear RGB, in the order of the positions.
        #[arg(long)]
        values: PathBuf,
        /// Positions (N, 3) int32 (z, y, x).
        #[arg(long)]
        positions: PathBuf,
        /// The volume the positions index (for its shape and voxel size).
        #[arg(long, value_name = "VOLUME")]
        shape_like: PathBuf,
        /// The side the viewer stands on: +z, -z, +y, -y, +x or -x.
        #[arg(long, allow_hyphen_values = true, default_value = "+z")]
        axis: Side,
        /// Pixel size in mm; default the finer in-plane voxel size (pixels are square in mm).
        #[arg(long)]
        pixel_mm: Option<f64>,
        /// Output PNG (written atomically).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// A cut through a volume (materials in their colours, thesis Figs. 5.6–5.9) or through one
    /// field of a pyramid (viridis with a colour bar).
    Slice {
        /// A label volume: *_discrete_volume.gz or .npy with its sidecar.
        #[arg(long, conflicts_with = "pyramid", required_unless_present = "pyramid")]
        volume: Option<PathBuf>,
        /// A pyramid (channels, levels, z, y, x, 2) float32.
        #[arg(long)]
        pyramid: Option<PathBuf>,
        /// Pyramid colour channel (0 R, 1 G, 2 B).
        #[arg(long, default_value_t = 0)]
        channel: usize,
        /// Pyramid level.
        #[arg(long, default_value_t = 0)]
        level: usize,
        /// Pyramid coefficient: sigma_s or sigma_a.
        #[arg(long, default_value = "sigma_s", value_parser = charts::coefficient_index)]
        coefficient: usize,
        /// Top of the colour scale (default: the field's maximum).
        #[arg(long)]
        max: Option<f64>,
        /// For a pyramid: the volume it was made from, for the voxel size (default: the
        /// pyramid's .json settings, else cubic voxels).
        #[arg(long, value_name = "VOLUME")]
        shape_like: Option<PathBuf>,
        /// The axis cut across: z, y or x.
        #[arg(long, default_value = "z")]
        axis: Side,
        /// Index along the axis.
        #[arg(long)]
        index: usize,
        /// Pixel size in mm; default the finer in-plane voxel size.
        #[arg(long)]
        pixel_mm: Option<f64>,
        /// Output PNG (written atomically).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// (σs, σa) of every voxel or stencil cell, target black over prediction red, one panel
    /// per level (thesis Figs. 5.10, 5.12–5.16).
    Scatter {
        /// Target pyramid or stencils (float32).
        #[arg(long)]
        target: PathBuf,
        /// Prediction of the same shape.
        #[arg(long)]
        prediction: PathBuf,
        /// Only this level (default: all levels, three panels a row).
        #[arg(long)]
        level: Option<usize>,
        /// Colour channel (0 R, 1 G, 2 B); the thesis shows red.
        #[arg(long, default_value_t = 0)]
        channel: usize,
        /// Output PNG (written atomically).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Training curves from a JSON-lines log, one panel per field (thesis Figs. 5.2, 5.5).
    Curves {
        /// JSON-lines log; lines without numeric X and Y fields are skipped.
        #[arg(long)]
        log: PathBuf,
        #[arg(long, default_value = "epoch")]
        x: String,
        /// Comma-separated fields to plot.
        #[arg(long, value_delimiter = ',', default_value = "loss")]
        y: Vec<String>,
        /// Comma-separated fields among --y to draw on a log10 axis.
        #[arg(long, value_delimiter = ',')]
        log_y: Vec<String>,
        /// Output PNG (written atomically).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Configs side by side, large enough to look at, each with its ΔE2000 map against the
    /// reference: the top row shows each --config's appearance and then the --reference's, seen
    /// from --axis as `picture surface` draws it, enlarged by an integer factor (nearest
    /// neighbour) to at least --min-size pixels on the long side; the row below shows each
    /// config's CIEDE2000 against the reference per surface voxel in the same projection
    /// (viridis, 0 to --de-max, larger values in the top colour), its mean in the caption, and
    /// the colour bar under the reference. All appearances are (N, 3) float32 linear RGB in the
    /// order of --positions.
    Compare {
        /// Positions (N, 3) int32 (z, y, x), shared by every appearance.
        #[arg(long)]
        positions: PathBuf,
        /// The volume the positions index (for its shape and voxel size).
        #[arg(long, value_name = "VOLUME")]
        shape_like: PathBuf,
        /// The ground truth as LABEL=PATH, e.g. "D Monte Carlo=out/v/config-d/appearance.npy";
        /// without it only the appearance row is drawn.
        #[arg(long, value_name = "LABEL=PATH")]
        reference: Option<String>,
        /// A config as LABEL=PATH, e.g. "A box=out/v/config-a/appearance.npy"; repeat, in order.
        #[arg(long, value_name = "LABEL=PATH")]
        config: Vec<String>,
        /// The side the viewer stands on: +z, -z, +y, -y, +x or -x.
        #[arg(long, allow_hyphen_values = true, default_value = "+z")]
        axis: Side,
        /// Smallest long side of each view in pixels.
        #[arg(long, default_value_t = figures::MIN_SIZE)]
        min_size: usize,
        /// Top of the ΔE2000 scale; larger differences are drawn in its colour.
        #[arg(long, default_value_t = figures::DE_MAX)]
        de_max: f64,
        /// A title over the figure.
        #[arg(long)]
        title: Option<String>,
        /// Output PNG (written atomically).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// One volume seen from several sides, a row per --config, a column per side, every view at
    /// the same pixel size in mm (the finest voxel size divided by the integer factor that makes
    /// the longest view at least --min-size pixels), so the object keeps its size across views.
    Sides {
        /// Positions (N, 3) int32 (z, y, x), shared by every appearance.
        #[arg(long)]
        positions: PathBuf,
        /// The volume the positions index (for its shape and voxel size).
        #[arg(long, value_name = "VOLUME")]
        shape_like: PathBuf,
        /// A config as LABEL=PATH ((N, 3) float32 linear RGB); repeat, one row each, in order.
        #[arg(long, value_name = "LABEL=PATH", required = true)]
        config: Vec<String>,
        /// Comma-separated sides, one column each.
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_value = "+x,-x,+y,-y,+z")]
        sides: Vec<Side>,
        /// Smallest long side of the largest view in pixels.
        #[arg(long, default_value_t = figures::MIN_SIZE)]
        min_size: usize,
        /// A title over the figure.
        #[arg(long)]
        title: Option<String>,
        /// Output PNG (written atomically).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// PNGs side by side, each under its label: --label A --image a.png --label B --image b.png.
    Panel {
        /// One label per image, in order.
        #[arg(long)]
        label: Vec<String>,
        /// One PNG per label, in order.
        #[arg(long, required = true)]
        image: Vec<PathBuf>,
        /// Output PNG (written atomically).
        #[arg(short, long)]
        output: PathBuf,
    },
}

/// The library settings this tool's flags set, for its error messages.
const FLAGS: &[(&str, &str)] = &[
    ("minimum panel size", "--min-size"),
    ("configs", "--config"),
    ("ΔE2000 scale", "--de-max"),
    ("sides", "--sides"),
    ("plotted fields", "--y"),
    ("logarithmic fields", "--log-y"),
    ("panel labels", "--label"),
    ("pixel size", "--pixel-mm"),
];

impl Command {
    /// The output and every input file of the command.
    fn files(&self) -> (PathBuf, Vec<PathBuf>) {
        let labelled = |c: &String| c.rsplit_once('=').map(|(_, p)| PathBuf::from(p));
        match self {
            Command::Surface { values, positions, shape_like, output, .. } => {
                (output.clone(), vec![values.clone(), positions.clone(), shape_like.clone()])
            }
            Command::Slice { volume, pyramid, shape_like, output, .. } => {
                (output.clone(), [volume, pyramid, shape_like].into_iter().flatten().cloned().collect())
            }
            Command::Scatter { target, prediction, output, .. } => {
                (output.clone(), vec![target.clone(), prediction.clone()])
            }
            Command::Curves { log, output, .. } => (output.clone(), vec![log.clone()]),
            Command::Panel { image, output, .. } => (output.clone(), image.clone()),
            Command::Compare { positions, shape_like, reference, config, output, .. } => {
                let mut inputs = vec![positions.clone(), shape_like.clone()];
                inputs.extend(reference.iter().chain(config).filter_map(labelled));
                (output.clone(), inputs)
            }
            Command::Sides { positions, shape_like, config, output, .. } => {
                let mut inputs = vec![positions.clone(), shape_like.clone()];
                inputs.extend(config.iter().filter_map(labelled));
                (output.clone(), inputs)
            }
        }
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool_naming(FLAGS, || {
        let (output, inputs) = args.command.files();
        let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
        refuse_output_over_input(&[&output], &inputs)?;
        let (image, output) = match args.command {
            Command::Surface { values, positions, shape_like, axis, pixel_mm, output } => {
                (view::surface(&values, &positions, &shape_like, axis, pixel_mm)?, output)
            }
            Command::Slice {
                volume,
                pyramid,
                channel,
                level,
                coefficient,
                max,
                shape_like,
                axis,
                index,
                pixel_mm,
                output,
            } => {
                let image = match (volume, pyramid) {
                    (Some(v), _) => view::volume_slice(&v, axis.axis, index, pixel_mm)?,
                    (None, Some(p)) => {
                        let sel = FieldSelection { channel, level, coefficient, axis: axis.axis, index, max, pixel_mm };
                        charts::pyramid_slice(&p, shape_like.as_deref(), &sel)?
                    }
                    (None, None) => unreachable!("clap requires --volume or --pyramid"),
                };
                (image, output)
            }
            Command::Scatter { target, prediction, level, channel, output } => {
                (charts::scatter(&target, &prediction, level, channel)?, output)
            }
            Command::Curves { log, x, y, log_y, output } => (charts::curves(&log, &x, &y, &log_y)?, output),
            Command::Panel { label, image, output } => (charts::panel_of_files(&label, &image)?, output),
            Command::Compare { positions, shape_like, reference, config, axis, min_size, de_max, title, output } => {
                let reference = reference.as_deref().map(Labelled::parse).transpose()?;
                let configs = config.iter().map(|c| Labelled::parse(c)).collect::<printvol::Result<Vec<_>>>()?;
                let options = CompareOptions { side: axis, min_size, de_max, title };
                (figures::compare(&positions, &shape_like, reference.as_ref(), &configs, &options)?.image, output)
            }
            Command::Sides { positions, shape_like, config, sides, min_size, title, output } => {
                let configs = config.iter().map(|c| Labelled::parse(c)).collect::<printvol::Result<Vec<_>>>()?;
                (figures::sides(&positions, &shape_like, &configs, &sides, min_size, title.as_deref())?.image, output)
            }
        };
        write_png(&output, &image)
    })
}
