//! `metrics`: compares a prediction with a reference over the same positions.

use clap::Parser;
use printvol::io::json::write_json;
use printvol::log::run_tool_naming;
use printvol::metrics::{Options, compare_files};
use printvol_bins::{QuietArg, refuse_output_over_input};
use std::path::PathBuf;

/// Compares two results of one shape and prints a markdown table (and JSON).
///
/// Inputs are both .npy float32 arrays of one shape, or both 8-bit sRGB PNGs of one size.
/// (N, 3) arrays are appearance in linear RGB; (channels, levels, z, y, x, 2) are pyramids and
/// (N, channels, levels, 9, 3, 6, 2) stencils, broken down per channel, level and coefficient.
///
/// Metrics: rmse (linear), rmse_srgb (colour data), nrmse (RMSE / reference maximum, thesis
/// Table 5.9), psnr (-10 log10(MSE/range^2), thesis Eq. 1.8, range stated), mape (percent, Eq.
/// 1.9, over non-zero reference elements; the others counted), de2000 (CIEDE2000 from linear
/// RGB via XYZ D65 and CIELAB; mean, max), flip (LDR-FLIP for PNGs; mean, max).
#[derive(Parser)]
#[command(name = "metrics", version, verbatim_doc_comment)]
struct Args {
    /// The reference (ground truth): .npy or .png.
    #[arg(long, value_name = "A")]
    reference: PathBuf,
    /// The prediction, of the same kind and shape.
    #[arg(long, value_name = "B")]
    prediction: PathBuf,
    /// Write the JSON report here (atomically); without it the JSON follows the table on stdout.
    #[arg(long, value_name = "OUT.json")]
    json: Option<PathBuf>,
    /// PSNR data range; default 1 for appearance and images, the reference maximum otherwise.
    #[arg(long, value_name = "R")]
    range: Option<f64>,
    /// Leave out empty sites (thesis §5.4.2): rows or pixels zero in both inputs; for pyramids
    /// and stencils, voxels whose reference σs and σa are 0 on every channel. The count is reported.
    #[arg(long)]
    exclude_empty: bool,
    #[command(flatten)]
    quiet: QuietArg,
}

/// The library settings this tool's flags set, for its error messages.
const FLAGS: &[(&str, &str)] = &[("PSNR range", "--range")];

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool_naming(FLAGS, || {
        if let Some(json) = &args.json {
            refuse_output_over_input(&[json], &[&args.reference, &args.prediction])?;
        }
        let options = Options { range: args.range, exclude_empty: args.exclude_empty };
        let report = compare_files(&args.reference, &args.prediction, &options)?;
        let record = report.to_record();
        match &args.json {
            Some(path) => {
                write_json(path, &record)?;
                print!("{}", report.to_markdown());
            }
            None => {
                let json =
                    serde_json::to_string_pretty(&record).map_err(|e| printvol::Error::invalid(e.to_string()))?;
                print!("{}\n```json\n{json}\n```\n", report.to_markdown())
            }
        }
        Ok(())
    })
}
