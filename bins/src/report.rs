//! `report`: REPORT.md over the volumes' comparisons.

use clap::Parser;
use printvol::evaluation::summary::{gather, report_markdown, this_machine};
use printvol::io::atomic::write_atomically;
use printvol::log::{Log, run_tool};
use printvol_bins::QuietArg;
use serde_json::json;
use std::path::PathBuf;

/// Gathers OUT/<v>/compare.json of each volume (written by `compare`) into one markdown report.
///
/// REPORT.md has: what Configs A–D are, the machine (/proc/cpuinfo) and the date; Table 5.9 and
/// Table 5.10 of all volumes beside the thesis's values; speed against error per volume and config
/// (B tuned and C tuned where they ran); "Fine-tuning (thesis §6)": RMSE and mean CIEDE2000 against D
/// of B beside B tuned and C beside C tuned, per volume where they ran; the pictures (OUT/<v>/compare.png, copied to IMAGES/<v>-compare.png and linked relative to the
/// report); and each volume's settings. Volumes without compare.json are listed as not run; it
/// fails when none has one.
#[derive(Parser)]
#[command(name = "report", version, verbatim_doc_comment)]
struct Args {
    /// The folder of the volumes' output folders.
    #[arg(long, value_name = "OUT", default_value = "out")]
    out: PathBuf,
    /// Comma-separated volume names.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "V,...",
        default_value = "edge,checker,stripes,colorchecker,sphere5mm9"
    )]
    volumes: Vec<String>,
    /// Where the pictures are copied.
    #[arg(long, value_name = "IMAGES", default_value = "docs/report")]
    images_dir: PathBuf,
    /// The report (markdown, written atomically).
    #[arg(short, long, value_name = "REPORT.md")]
    output: PathBuf,
    #[command(flatten)]
    quiet: QuietArg,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    run_tool(|| {
        let log = Log::new("report", args.quiet.quiet);
        let volumes: Vec<String> =
            args.volumes.iter().map(|v| v.trim().to_string()).filter(|v| !v.is_empty()).collect();
        if volumes.is_empty() {
            return Err(printvol::Error::invalid("--volumes names no volume"));
        }
        let entries = gather(&args.out, &volumes, &args.images_dir, &args.output)?;
        let markdown = report_markdown(&entries, &this_machine());
        write_atomically(&args.output, |w| std::io::Write::write_all(w, markdown.as_bytes()))?;
        let compared: Vec<&str> = entries.iter().filter(|e| e.comparison.is_some()).map(|e| e.name.as_str()).collect();
        let not_run: Vec<&str> = entries.iter().filter(|e| e.comparison.is_none()).map(|e| e.name.as_str()).collect();
        let pictures = entries.iter().filter(|e| e.picture.is_some()).count();
        log.event(
            "done",
            json!({"output": args.output, "compared": compared, "not_run": not_run, "pictures": pictures}),
        );
        Ok(())
    })
}
