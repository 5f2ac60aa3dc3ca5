//! Shared helpers of the stage tests: paths, running the tools, and golden files.
//!
//! Golden files live in `tests/golden/<stage>/`. They are produced by the code once, checked by an
//! independent computation in the same test, and compared with a stated tolerance. Set
//! `UPDATE_GOLDEN=1` (`make update-golden`) to regenerate them on purpose; nothing else writes them.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

pub fn golden_dir(stage: &str) -> PathBuf {
    repo_root().join("tests/golden").join(stage)
}

pub fn update_golden() -> bool {
    std::env::var("UPDATE_GOLDEN").is_ok_and(|v| v == "1")
}

/// A path as a tool's argument (the tests' paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs a tool of this package with `args`, returning its output (never panics on failure).
pub fn run_tool(exe: &str, args: &[&str]) -> Output {
    Command::new(exe).args(args).output().unwrap_or_else(|e| panic!("cannot start {exe}: {e}"))
}

/// Runs a tool and panics with its stderr if it fails.
pub fn run_ok(exe: &str, args: &[&str]) -> Output {
    let out = run_tool(exe, args);
    assert!(out.status.success(), "{exe} {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    out
}

/// Asserts that a tool failed, named `needle` in its message, and left no `output` behind.
pub fn assert_fails_cleanly(exe: &str, args: &[&str], needle: &str, output: Option<&Path>) {
    let out = run_tool(exe, args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{exe} {args:?} should have failed");
    assert!(stderr.contains(needle), "{exe} {args:?}: error should mention {needle:?}, got:\n{stderr}");
    if let Some(path) = output {
        assert!(!path.exists(), "{} was left behind after a failure", path.display());
        if let Some(dir) = path.parent() {
            let leftovers: Vec<_> = std::fs::read_dir(dir)
                .map(|d| d.flatten().filter(|e| e.file_name().to_string_lossy().ends_with(".tmp")).collect())
                .unwrap_or_default();
            assert!(leftovers.is_empty(), "temporary files left in {}", dir.display());
        }
    }
}

/// Compares `got` to `want` elementwise: |got − want| ≤ abs + rel·|want|; reports the worst.
pub fn assert_close(what: &str, got: &[f32], want: &[f32], abs: f64, rel: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    let mut worst = (0.0f64, 0usize);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let excess = (g as f64 - w as f64).abs() - (abs + rel * (w as f64).abs());
        if excess > worst.0 {
            worst = (excess, i);
        }
    }
    assert!(
        worst.0 <= 0.0,
        "{what}: element {} is {} but should be {} (tolerance {abs} + {rel}·|want|)",
        worst.1,
        got[worst.1],
        want[worst.1]
    );
}

/// SplitMix64 as a stream (state += the golden gamma, then the library's finaliser): the same
/// numbers on every machine, for the tests' synthetic data.
pub struct SplitMix(pub u64);

impl SplitMix {
    pub fn next(&mut self) -> u64 {
        let out = printvol::rng::splitmix64(self.0);
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        out
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// Writes a tiny representation-network config (2 layers of 16, 4 encoding frequencies) for tests
/// that need trained networks in seconds.
pub fn write_tiny_repnet_config(path: &Path) {
    std::fs::write(
        path,
        r#"{"posenc_size": 4, "posenc_scale": 2.0, "layer_depth": 2, "layer_width": 16, "skip_connection": 4,
            "layer_depth_2": 1, "layer_width_2": 8, "output_dimensions": 2, "batch_size": 64,
            "learning_rate": 0.01, "final_activation": "sigmoid", "log": "No log", "epochs": 1}"#,
    )
    .unwrap();
}

/// The bytes of a `.npy` file built by hand, independently of the library's encoder, as numpy
/// writes it: magic, version `major`.0, the header length (u16 for version 1, u32 from 2), the
/// header dictionary padded with spaces and ended by a newline to a multiple of 64 bytes, `data`.
pub fn npy_bytes(major: u8, dict: &str, data: &[u8]) -> Vec<u8> {
    let prefix = if major == 1 { 10 } else { 12 };
    let mut header = dict.to_string();
    while !(prefix + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY".to_vec();
    out.extend_from_slice(&[major, 0]);
    if major == 1 {
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// Writes a little-endian float32 `.npy` by hand, with no check of its values: for tests that need
/// a file holding NaN or inf, which the library's writers refuse to produce.
pub fn write_f32_npy_unchecked(path: &Path, shape: &[usize], data: &[f32]) {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "shape and data disagree");
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_text}, }}");
    let values: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, npy_bytes(1, &dict, &values)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}
