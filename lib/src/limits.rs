//! The one limit on what a reader will allocate for a size it took from a file.
//!
//! Every size a header states (a `.npy` shape, a discrete volume's resolution, a `.vdb` grid's
//! active box, a safetensors header, a network configuration) is computed with checked arithmetic
//! and passed to [`check_allocation`] before anything of that size is allocated, so a hostile or
//! corrupt file fails with a message instead of exhausting memory.
//!
//! # The limit
//!
//! [`max_allocation_bytes`] is, by default, the smaller of
//!
//! - [`DEFAULT_MAX_ALLOCATION_BYTES`] (16 GiB), and
//! - [`AVAILABLE_FRACTION`] (3/4) of the machine's available memory (`MemAvailable` of
//!   `/proc/meminfo`; where that cannot be read, the fixed 16 GiB alone).
//!
//! The environment variable [`ENV_VAR`] (`PRINTVOL_MAX_ALLOCATION_BYTES`) replaces it: a number of
//! bytes with an optional binary suffix `K`, `M`, `G` or `T` (`KiB` … `TiB` also accepted), e.g.
//! `PRINTVOL_MAX_ALLOCATION_BYTES=64G`. It can raise the limit above the machine's memory (the
//! allocation may then fail) or lower it (useful in tests). A value that cannot be parsed is an
//! error, not a silent default.
//!
//! The limit applies to one request (one array, one volume, one network's parameters), not to
//! the sum over a tool's run.

use crate::{Error, Result};
use std::path::Path;

/// The environment variable that sets the allocation limit.
pub const ENV_VAR: &str = "PRINTVOL_MAX_ALLOCATION_BYTES";

/// The fixed part of the default limit: 16 GiB.
pub const DEFAULT_MAX_ALLOCATION_BYTES: u64 = 16 << 30;

/// The fraction of `MemAvailable` the default limit allows.
pub const AVAILABLE_FRACTION: f64 = 0.75;

/// Most bytes a single allocation may request, as documented in the [module](self).
pub fn max_allocation_bytes() -> Result<u64> {
    if let Ok(value) = std::env::var(ENV_VAR) {
        return parse_bytes(&value).ok_or_else(|| {
            Error::invalid(format!("{ENV_VAR}={value:?} is not a number of bytes (examples: 1000000, 512M, 64G)"))
        });
    }
    Ok(default_limit(available_memory_bytes()))
}

fn default_limit(available: Option<u64>) -> u64 {
    match available {
        Some(a) => DEFAULT_MAX_ALLOCATION_BYTES.min((a as f64 * AVAILABLE_FRACTION) as u64),
        None => DEFAULT_MAX_ALLOCATION_BYTES,
    }
}

/// `MemAvailable` of `/proc/meminfo` in bytes, where the system reports it.
pub fn available_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

fn parse_bytes(text: &str) -> Option<u64> {
    let t = text.trim();
    let split = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (digits, suffix) = t.split_at(split);
    let n: u64 = digits.parse().ok()?;
    let shift = match suffix.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 0,
        "K" | "KB" | "KIB" => 10,
        "M" | "MB" | "MIB" => 20,
        "G" | "GB" | "GIB" => 30,
        "T" | "TB" | "TIB" => 40,
        _ => return None,
    };
    n.checked_mul(1u64 << shift)
}

/// Bytes in human units (binary prefixes), for messages.
pub fn human_bytes(bytes: u128) -> String {
    const UNITS: [&str; 6] = ["bytes", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = bytes as f64;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    if unit == 0 { format!("{bytes} bytes") } else { format!("{v:.1} {}", UNITS[unit]) }
}

/// Refuses a request of `bytes` for `what` read from `path` when it exceeds the limit.
///
/// The error names the file, what was requested, its size and the limit (and how to raise it).
pub fn check_allocation(what: &str, path: &Path, bytes: u128) -> Result<()> {
    check_bytes(what, bytes).map_err(|e| match e {
        Error::Invalid(message) => Error::format(path, message),
        other => other,
    })
}

/// [`check_allocation`] for a request that comes from no file (an in-memory configuration); the
/// error is [`Error::Invalid`].
pub fn check_bytes(what: &str, bytes: u128) -> Result<()> {
    let limit = max_allocation_bytes()?;
    if bytes > limit as u128 {
        return Err(Error::invalid(format!(
            "{what}: {bytes} bytes ({}) is too large: more than the allocation limit of {limit} bytes ({}); \
             set {ENV_VAR} to raise it",
            human_bytes(bytes),
            human_bytes(limit as u128)
        )));
    }
    Ok(())
}

/// The product of `factors` (element counts, item sizes), or `None` where it overflows u128.
pub fn checked_product(factors: impl IntoIterator<Item = u128>) -> Option<u128> {
    factors.into_iter().try_fold(1u128, |n, f| n.checked_mul(f))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_binary_suffixes() {
        assert_eq!(parse_bytes("1000"), Some(1000));
        assert_eq!(parse_bytes("512M"), Some(512 << 20));
        assert_eq!(parse_bytes("64 GiB"), Some(64 << 30));
        assert_eq!(parse_bytes("2t"), Some(2 << 40));
        assert_eq!(parse_bytes("-1"), None);
        assert_eq!(parse_bytes("1.5G"), None);
        assert_eq!(parse_bytes("99999999999T"), None);
    }

    #[test]
    fn the_default_is_the_smaller_of_16_gib_and_most_of_the_available_memory() {
        assert_eq!(default_limit(None), 16 << 30);
        assert_eq!(default_limit(Some(64 << 30)), 16 << 30);
        assert_eq!(default_limit(Some(8 << 30)), 6 << 30);
    }

    #[test]
    fn a_refusal_names_the_file_the_request_and_the_limit() {
        let e = check_allocation("labels", Path::new("/x/v.gz"), 1 << 80).unwrap_err().to_string();
        assert!(e.starts_with("/x/v.gz: labels: "), "{e}");
        assert!(e.contains("too large") && e.contains("allocation limit") && e.contains(ENV_VAR), "{e}");
        assert!(check_allocation("labels", Path::new("v.gz"), 1000).is_ok());
        assert_eq!(checked_product([1u128 << 64, 1 << 64]), None);
        assert_eq!(checked_product([2u128, 3, 4]), Some(24));
    }
}
