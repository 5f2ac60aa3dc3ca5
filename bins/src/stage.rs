//! `stage`: runs and logs the stages of a config (the Makefile's configs call it for every step).

use clap::{Parser, Subcommand};
use printvol::evaluation::stage_log::{
    ConfigLog, StageRecord, append_stage, read_stages, write_config_log, write_stages,
};
use printvol::log::run_tool;
use printvol::{Error, Result};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

/// Runs one stage of a config and logs its wall time and peak memory, or assembles a config's
/// log.json from its stage lines.
///
///   stage run --log STAGES.jsonl --name NAME -- COMMAND [ARGS...]
///       runs COMMAND; when it succeeds, appends {"stage", "seconds", "peak_mib", "command"} to
///       STAGES.jsonl. Exits with the command's status (128 + signal when a signal ended it).
///   stage reuse --from OTHER.jsonl --skip NAME ... --log STAGES.jsonl
///       starts STAGES.jsonl with OTHER's stages, less those named (a trailing * matches a prefix).
///   stage finish --log STAGES.jsonl --volume V --quality Q -o log.json
///       writes the config's log.json: {"volume", "quality", "stages": [...]}.
///
/// peak_mib is the largest resident set of the command's process tree (getrusage of the waited-for
/// children), in MiB.
#[derive(Parser)]
#[command(name = "stage", version, verbatim_doc_comment)]
struct Args {
    #[command(subcommand)]
    command: Step,
}

#[derive(Subcommand)]
enum Step {
    /// Runs a command and appends its record.
    Run {
        #[arg(long, value_name = "STAGES.jsonl")]
        log: PathBuf,
        #[arg(long)]
        name: String,
        /// The command and its arguments, after `--`.
        #[arg(last = true, required = true, value_name = "COMMAND")]
        command: Vec<String>,
    },
    /// Starts a stage log with another config's stages.
    Reuse {
        #[arg(long, value_name = "OTHER.jsonl")]
        from: PathBuf,
        /// A stage to leave out; `eval*` leaves out every stage whose name starts with `eval`.
        #[arg(long, value_name = "NAME")]
        skip: Vec<String>,
        #[arg(long, value_name = "STAGES.jsonl")]
        log: PathBuf,
    },
    /// Writes the config's log.json.
    Finish {
        #[arg(long, value_name = "STAGES.jsonl")]
        log: PathBuf,
        #[arg(long)]
        volume: String,
        #[arg(long, default_value = "")]
        quality: String,
        #[arg(short, long, value_name = "log.json")]
        output: PathBuf,
    },
}

/// Peak resident memory of the waited-for children, in KiB (Linux reports `ru_maxrss` in KiB).
fn children_peak_kib() -> Option<f64> {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes a rusage into the pointer it is given and nothing else.
    let ok = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, usage.as_mut_ptr()) } == 0;
    // SAFETY: zero-initialised, and filled by getrusage when it succeeded.
    let usage = unsafe { usage.assume_init() };
    (ok && usage.ru_maxrss > 0).then_some(usage.ru_maxrss as f64)
}

fn run_stage(log: &Path, name: &str, command: &[String]) -> Result<ExitCode> {
    let start = Instant::now();
    let status = Command::new(&command[0])
        .args(&command[1..])
        .status()
        .map_err(|e| Error::invalid(format!("stage {name}: cannot start {}: {e}", command[0])))?;
    let seconds = start.elapsed().as_secs_f64();
    if !status.success() {
        use std::os::unix::process::ExitStatusExt;
        let code = status.code().or_else(|| status.signal().map(|s| 128 + s)).unwrap_or(1);
        return Ok(ExitCode::from(code.clamp(1, 255) as u8));
    }
    let record = StageRecord {
        stage: name.to_string(),
        seconds: (seconds * 1000.0).round() / 1000.0,
        peak_mib: children_peak_kib().map(|kib| (kib / 1024.0 * 10.0).round() / 10.0),
        command: command.join(" "),
    };
    append_stage(log, &record)?;
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let args = Args::parse();
    let mut exit = ExitCode::SUCCESS;
    let code = run_tool(|| {
        match args.command {
            Step::Run { log, name, command } => exit = run_stage(&log, &name, &command)?,
            Step::Reuse { from, skip, log } => {
                let skipped = |stage: &str| {
                    skip.iter().any(|s| match s.strip_suffix('*') {
                        Some(prefix) => stage.starts_with(prefix),
                        None => stage == s,
                    })
                };
                let kept: Vec<StageRecord> = read_stages(&from)?.into_iter().filter(|r| !skipped(&r.stage)).collect();
                write_stages(&log, &kept)?;
            }
            Step::Finish { log, volume, quality, output } => {
                let stages = read_stages(&log)?;
                write_config_log(&output, &ConfigLog { volume, quality, stages })?;
            }
        }
        Ok(())
    });
    if code == ExitCode::SUCCESS { exit } else { code }
}
