//! `make-targets`: random target images for print preparation (docs/optimize.md §8), so that the
//! optimiser's own prints can become training data without ever aiming at the test image.

use clap::Parser;
use printvol::Error;
use printvol::generate::targets::target_image;
use printvol::io::atomic::OutputFolder;
use printvol::io::png::write_png;
use printvol::log::{Log, run_tool};
use printvol_bins::QuietArg;
use serde_json::json;
use std::path::PathBuf;

/// Writes DIR/target-<index>.png for index = first … first + count − 1: square 8-bit sRGB images
/// of a smooth colour field with, each by chance, a mosaic of flat cells over part of it, strokes,
/// a fine texture and a vignette (lib/src/generate/targets.rs). (seed, index) fixes an image on
/// every platform. The folder appears whole or not at all.
#[derive(Parser)]
#[command(version, about = "Random target images for optimize-print")]
struct Args {
    /// Number of images.
    #[arg(long)]
    count: u64,
    /// Index of the first image.
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// Seed of the series.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Width and height in pixels.
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Output folder.
    #[arg(short, long)]
    output: PathBuf,
    #[command(flatten)]
    quiet: QuietArg,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| {
        let log = Log::new("make-targets", args.quiet.quiet);
        if args.count == 0 || !(2..=4096).contains(&args.size) {
            return Err(Error::setting("count, size", "at least one image of 2 to 4096 pixels a side"));
        }
        let folder = OutputFolder::create(&args.output)?;
        let bar = log.progress(args.count, "images");
        for index in args.first..args.first + args.count {
            write_png(
                &folder.path().join(format!("target-{index:05}.png")),
                &target_image(args.seed, index, args.size),
            )?;
            bar.inc(1);
        }
        bar.finish_and_clear();
        folder.commit()?;
        log.event("done", json!({ "output": args.output, "count": args.count, "size": args.size, "seed": args.seed }));
        Ok(())
    })
}
