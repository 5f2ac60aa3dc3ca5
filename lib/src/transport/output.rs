//! mc-render's files: `OUT.npy` (N, 3) float32 the appearance, with `OUT.stderr.npy` (N, 3)
//! float32 its standard error, `OUT.samples.npy` (N, 3) int32 the samples taken and `OUT.json`
//! the [`RenderSidecar`] beside it. The standard error is inf where a voxel's channel has fewer
//! than 2 samples (`--spp 1`, or a time budget that ran out in the first pass); that file alone
//! may hold inf, none may hold NaN.

use super::render::{Appearance, RenderSidecar};
use crate::Result;
use crate::io::atomic::Transaction;
use crate::io::json::write_json_in;
use crate::io::npy::{Finite, write_array_in};
use std::path::{Path, PathBuf};

/// `OUT.npy` → `OUT.<suffix>` in the same folder (`suffix` e.g. "stderr.npy").
pub fn side_path(output: &Path, suffix: &str) -> PathBuf {
    let stem = output.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    output.with_file_name(format!("{stem}.{suffix}"))
}

/// Writes `appearance` to `output` (OUT.npy) and its side files OUT.stderr.npy, OUT.samples.npy
/// and OUT.json (`sidecar`), all or nothing: every file is written as a temporary, and they are
/// renamed (the main output last) only once all four are complete.
pub fn write_appearance(output: &Path, appearance: &Appearance, sidecar: &RenderSidecar) -> Result<()> {
    let n = appearance.mean.len();
    let flat = |rows: &[[f32; 3]]| rows.iter().flatten().copied().collect::<Vec<f32>>();
    let samples: Vec<i32> = appearance.samples.iter().flatten().map(|&s| s as i32).collect();
    let mut tx = Transaction::new();
    let stderr = flat(&appearance.stderr);
    write_array_in(&mut tx, &side_path(output, "stderr.npy"), &[n, 3], &stderr, Finite::AllowInfinity)?;
    write_array_in(&mut tx, &side_path(output, "samples.npy"), &[n, 3], &samples, Finite::Required)?;
    write_json_in(&mut tx, &output.with_extension("json"), sidecar)?;
    write_array_in(&mut tx, output, &[n, 3], &flat(&appearance.mean), Finite::Required)?;
    tx.commit()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::json::read_json;
    use crate::io::npy::read_array;
    use crate::transport::{RenderReport, RenderSettings};

    #[test]
    fn side_files_are_named_after_the_output() {
        assert_eq!(side_path(Path::new("d/appearance.npy"), "stderr.npy"), Path::new("d/appearance.stderr.npy"));
        assert_eq!(side_path(Path::new("a.b.npy"), "samples.npy"), Path::new("a.b.samples.npy"));
    }

    #[test]
    fn the_appearance_and_its_side_files_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("appearance.npy");
        let appearance = Appearance {
            mean: vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]],
            stderr: vec![[0.01, 0.02, 0.03], [0.04, 0.05, 0.06]],
            samples: vec![[4, 4, 4], [2, 3, 4]],
            report: RenderReport::default(),
        };
        let sidecar = RenderSidecar {
            tool: "test".into(),
            volume: "v.npy".into(),
            positions: "p.npy".into(),
            faces: None,
            materials: "built-in".into(),
            settings: RenderSettings::default(),
            report: RenderReport::default(),
            quantity: RenderSidecar::QUANTITY.into(),
        };
        write_appearance(&out, &appearance, &sidecar).unwrap();
        let mean = read_array::<f32>(&out).unwrap();
        assert_eq!((mean.shape, mean.data), (vec![2, 3], vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6]));
        let stderr = read_array::<f32>(&dir.path().join("appearance.stderr.npy")).unwrap();
        assert_eq!(stderr.data, [0.01, 0.02, 0.03, 0.04, 0.05, 0.06]);
        let samples = read_array::<i32>(&dir.path().join("appearance.samples.npy")).unwrap();
        assert_eq!((samples.shape, samples.data), (vec![2, 3], vec![4, 4, 4, 2, 3, 4]));
        let back: RenderSidecar = read_json(&dir.path().join("appearance.json")).unwrap();
        assert_eq!(back, sidecar);

        // A NaN in the mean, or a main output that is a folder: none of the four files is written.
        let other = tempfile::tempdir().unwrap();
        let out = other.path().join("appearance.npy");
        let mut bad = appearance.clone();
        bad.mean[1][2] = f32::NAN;
        let err = write_appearance(&out, &bad, &sidecar).unwrap_err().to_string();
        assert!(err.contains("1 value(s) are NaN or infinite, the first at index [1, 2]"), "{err}");
        std::fs::create_dir(&out).unwrap();
        assert!(write_appearance(&out, &appearance, &sidecar).is_err());
        let names: Vec<_> = std::fs::read_dir(other.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["appearance.npy"]);
    }
}
