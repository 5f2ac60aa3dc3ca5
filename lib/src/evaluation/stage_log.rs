//! The time and memory of each stage of a config (docs/pipeline.md): the `stage` tool runs a stage,
//! appends one [`StageRecord`] line to the config's `stages.jsonl`, and at the end joins the lines
//! into the config's `log.json` ([`ConfigLog`]), which `compare` reads.

use crate::io::atomic::write_atomically;
use crate::io::json::write_json;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One stage of a config: what ran, for how long, and its peak resident memory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    /// The stage's name; stages named `eval…` measure and are not counted in the config's time.
    pub stage: String,
    /// Wall time in seconds, to the millisecond.
    pub seconds: f64,
    /// Peak resident memory of the stage's process in MiB, to 0.1 MiB; `null` where unknown.
    pub peak_mib: Option<f64>,
    /// The command line, its words joined by spaces.
    pub command: String,
}

impl StageRecord {
    /// Whether the stage counts towards the config's time (the `eval…` stages only measure).
    pub fn counted(&self) -> bool {
        !self.stage.starts_with("eval")
    }
}

/// `config-*/log.json`: the volume, the quality preset and every stage, in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigLog {
    pub volume: String,
    pub quality: String,
    pub stages: Vec<StageRecord>,
}

/// Appends one record as a JSON line. The line is written with one `write` call on a file opened
/// for appending, so an interrupted stage leaves either the whole line or nothing.
pub fn append_stage(log: &Path, record: &StageRecord) -> Result<()> {
    use std::io::Write;
    let mut line = serde_json::to_string(record).map_err(|e| Error::invalid(format!("{}: {e}", log.display())))?;
    line.push('\n');
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .and_then(|mut f| f.write_all(line.as_bytes()))
        .map_err(|e| Error::io(log, e))
}

/// The records of a `stages.jsonl`, in order; a line that is not a record is an error naming it.
pub fn read_stages(log: &Path) -> Result<Vec<StageRecord>> {
    let text = std::fs::read_to_string(log).map_err(|e| Error::io(log, e))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| Error::format(log, format!("line {}: not a stage record: {e}", i + 1)))
        })
        .collect()
}

/// Writes the stage lines `records` as a new `stages.jsonl` (atomically), for a config that
/// reuses another's stages.
pub fn write_stages(log: &Path, records: &[StageRecord]) -> Result<()> {
    let mut text = String::new();
    for r in records {
        text += &serde_json::to_string(r).map_err(|e| Error::invalid(format!("{}: {e}", log.display())))?;
        text.push('\n');
    }
    write_atomically(log, |w| std::io::Write::write_all(w, text.as_bytes()))
}

/// Writes `log.json` from the stage lines.
pub fn write_config_log(path: &Path, log: &ConfigLog) -> Result<()> {
    write_json(path, log)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_lines_round_trip_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("stages.jsonl");
        let a = StageRecord { stage: "stencils".into(), seconds: 1.25, peak_mib: Some(38.5), command: "x -o y".into() };
        let b = StageRecord { stage: "eval-x".into(), seconds: 0.5, peak_mib: None, command: "e".into() };
        append_stage(&log, &a).unwrap();
        append_stage(&log, &b).unwrap();
        assert_eq!(read_stages(&log).unwrap(), [a.clone(), b.clone()]);
        assert!(a.counted() && !b.counted());
        std::fs::write(&log, "{\"stage\": \"x\"}\n").unwrap();
        let e = read_stages(&log).unwrap_err().to_string();
        assert!(e.contains("stages.jsonl") && e.contains("line 1") && e.contains("seconds"), "{e}");
    }
}
