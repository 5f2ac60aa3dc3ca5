//! JSON-lines logs on standard error and progress bars that stay quiet off a terminal.

use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Map, Value, json};
use std::io::{IsTerminal, Write};
use std::time::Instant;

/// One JSON object per line on standard error: `{"tool": …, "event": …, …fields}`.
pub struct Log {
    tool: String,
    start: Instant,
    quiet: bool,
}

impl Log {
    pub fn new(tool: &str, quiet: bool) -> Self {
        Log { tool: tool.to_string(), start: Instant::now(), quiet }
    }

    /// Whether progress bars should be hidden (asked for, or standard error is not a terminal).
    pub fn quiet(&self) -> bool {
        self.quiet || !std::io::stderr().is_terminal()
    }

    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Writes `{"tool", "event", "elapsed_s", ...fields}`; `fields` must be a JSON object.
    pub fn event(&self, event: &str, fields: Value) {
        let mut line = Map::new();
        line.insert("tool".into(), json!(self.tool));
        line.insert("event".into(), json!(event));
        line.insert("elapsed_s".into(), json!((self.elapsed_s() * 1e3).round() / 1e3));
        if let Value::Object(extra) = fields {
            line.extend(extra);
        }
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err, "{}", Value::Object(line));
    }

    /// A progress bar of `len` steps, hidden when [`Self::quiet`].
    pub fn progress(&self, len: u64, message: &str) -> ProgressBar {
        if self.quiet() {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new(len);
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_message(message.to_string());
        bar
    }
}

/// Peak resident memory of this process in MiB (Linux `VmHWM`), for the benchmarks' reports.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Resets `VmHWM` to the current resident size (Linux ≥ 4.0: 5 written to `clear_refs`), so that
/// the next [`peak_rss_mib`] is the peak of what follows; false where that is not allowed.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Runs a tool's body and turns an error into `error: …` on standard error and exit code 1.
pub fn run_tool(body: impl FnOnce() -> crate::Result<()>) -> std::process::ExitCode {
    run_tool_naming(&[], body)
}

/// [`run_tool`] for a tool whose flags set library settings: an [`Error::Setting`] is reported
/// with the tool's flag for it, from `flags` of (setting, flag) pairs.
///
/// [`Error::Setting`]: crate::Error::Setting
pub fn run_tool_naming(flags: &[(&str, &str)], body: impl FnOnce() -> crate::Result<()>) -> std::process::ExitCode {
    // SIGINT/SIGTERM remove this process's temporary outputs and exit 130/143.
    crate::io::interrupt::install();
    match body() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", e.naming_flags(flags));
            std::process::ExitCode::FAILURE
        }
    }
}
