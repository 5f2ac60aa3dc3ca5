//! JSON documents (settings, sidecars) read with file-naming errors and written atomically.

use crate::io::atomic::{Transaction, write_atomically};
use crate::{Error, Result};
use serde::{Serialize, de::DeserializeOwned};
use std::path::Path;

pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, format!("invalid JSON: {e}")))
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    write_atomically(path, |w| encode(w, value))
}

/// [`write_json`] as one file of `tx` (renamed when the transaction commits).
pub fn write_json_in<T: Serialize>(tx: &mut Transaction, path: &Path, value: &T) -> Result<()> {
    tx.write(path, |w| encode(w, value))
}

fn encode<T: Serialize>(w: &mut impl std::io::Write, value: &T) -> std::io::Result<()> {
    serde_json::to_writer_pretty(&mut *w, value).map_err(std::io::Error::other)?;
    w.write_all(b"\n")
}
