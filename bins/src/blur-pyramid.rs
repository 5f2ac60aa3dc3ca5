//! blur-pyramid: the 9-level (σs, σa) pyramid of a volume, per colour channel.

use clap::{Parser, ValueEnum};
use printvol::Error;
use printvol::filters::pyramid::{Kernel, PyramidSettings, PyramidSidecar, block_offset, build_pyramid, pyramid_shape};
use printvol::io::{json::write_json, npy::NpyBlockWriter};
use printvol::log::{Log, run_tool_naming};
use printvol::materials::Materials;
use printvol::volume::Volume;
use printvol_bins::{MaterialsArg, QuietArg, refuse_output_over_input};
use serde_json::json;
use std::path::PathBuf;

#[derive(Clone, Copy, ValueEnum)]
enum KernelArg {
    /// Gaussian, SD 0, 1, 2, 4, …, 128 voxels, nearest-edge boundary, border reset to air.
    Gauss,
    /// Box mean over k³ voxels (k = 2^level), zero outside the volume, from exact label counts.
    Box,
}

/// Writes OUT.npy, float32 of shape (3 colour channels, 9 levels, z, y, x, 2) with the last axis
/// (σs, σa) in mm⁻¹, and OUT.json with the settings. The array is streamed to disk level by
/// level, so memory stays at a few copies of the volume whatever the output size.
#[derive(Parser)]
#[command(version, about = "Blur a voxel volume into the 9-level (σs, σa) pyramid of the appearance network")]
struct Args {
    /// Input volume: *_discrete_volume.gz, or .npy with its .json sidecar.
    #[arg(long)]
    volume: PathBuf,
    #[command(flatten)]
    materials: MaterialsArg,
    #[arg(long, value_enum, default_value = "gauss")]
    kernel: KernelArg,
    /// Gaussian kernels are cut at TRUNCATE·SD (scipy's default).
    #[arg(long, default_value_t = 4.0)]
    truncate: f64,
    /// Keep the blurred values on the array's faces instead of resetting them to air (Gaussian only).
    #[arg(long)]
    no_border_reset: bool,
    #[command(flatten)]
    quiet: QuietArg,
    /// Output .npy; the settings go to the same name with .json.
    #[arg(short, long)]
    output: PathBuf,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool_naming(&[("Gaussian truncation", "--truncate")], || {
        let log = Log::new("blur-pyramid", args.quiet.quiet);
        let materials = Materials::load_or_default(args.materials.materials.as_deref())?;
        let settings_path = args.output.with_extension("json");
        let volume_sidecar = args.volume.with_extension("json");
        let mut inputs = vec![args.volume.as_path(), volume_sidecar.as_path()];
        inputs.extend(args.materials.materials.as_deref());
        refuse_output_over_input(&[&args.output, &settings_path], &inputs)?;
        let volume = Volume::load_checked(&args.volume, &materials)?;
        if volume.material_voxels() == 0 {
            return Err(Error::format(
                &args.volume,
                format!(
                    "the volume is all air (shape (z, y, x) {:?}, no material voxel): its pyramid would be all zeros",
                    volume.shape
                ),
            ));
        }
        let kernel = match args.kernel {
            KernelArg::Gauss => Kernel::Gauss,
            KernelArg::Box => Kernel::Box,
        };
        let mut settings = PyramidSettings::new(kernel);
        settings.truncate = args.truncate;
        settings.reset_border &= !args.no_border_reset;
        let shape = pyramid_shape(&volume);
        let bytes = shape.iter().product::<usize>() * 4;
        log.event("start", json!({"volume": args.volume, "shape_zyx": volume.shape, "kernel": kernel, "output_shape": shape, "output_bytes": bytes}));

        let mut writer = NpyBlockWriter::create(&args.output, &shape)?;
        let bar = log.progress(shape[0] as u64 * shape[1] as u64, "levels");
        let summary = build_pyramid(&volume, &materials, &settings, |level, channel, values| {
            bar.inc(1);
            writer.write_block(block_offset(&volume, channel, level), values)
        })
        .map_err(|e| match e {
            // The volume's own faults (too large to blur) name it.
            Error::Invalid(message) => Error::format(&args.volume, message),
            e => e,
        })?;
        bar.finish_and_clear();
        let seconds = log.elapsed_s();
        let sidecar = PyramidSidecar {
            tool: "blur-pyramid".into(),
            volume: args.volume.clone(),
            materials: Materials::source_description(args.materials.materials.as_deref()),
            volume_shape_zyx: volume.shape,
            voxel_size_mm_xyz: volume.voxel_size_xyz(),
            output: args.output.clone(),
            output_shape: shape,
            axes: PyramidSidecar::AXES.map(String::from).to_vec(),
            pyramid: summary.clone(),
            seconds,
        };
        writer.finish()?;
        write_json(&args.output.with_extension("json"), &sidecar)?;
        log.event("done", json!({"output": args.output, "fields_filtered": summary.fields_filtered, "labels_modelled": summary.labels_modelled, "voxels_per_s": (volume.len() * shape[1]) as f64 / seconds}));
        Ok(())
    })
}
