//! mc-render's files: `OUT.npy` (N, 3) float32 the appearance, with `OUT.stderr.npy` (N, 3)
//! float32 its standard error, `OUT.samples.npy` (N, 3) int32 the samples taken and `OUT.json`
//! the [`RenderSidecar`] beside it. The standard error is inf where a voxel's channel has fewer
//! than 2 samples (`--spp 1`, or a time budget that ran out in the first pass); that file alone
//! may hold inf, none may hold NaN.

use super::render::{Appearance, RenderReport, RenderSidecar};
use crate::io::atomic::Transaction;
use crate::io::json::{read_json, write_json_in};
use crate::io::npy::{Finite, read_array_shaped, write_array_in};
use crate::{Error, Result};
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

/// Joins the shards `parts` of one mc-render run (`--shard 0/n` … `(n-1)/n`, in that order) into
/// `output` and its side files, exactly as the unsharded run writes them: the rows concatenated,
/// the sidecar without a shard and with the report's counters and seconds summed (the longest path
/// the longest of any shard, stopped by the time budget if any shard was). Refuses, naming the
/// file, a part that is not a shard, shards of another count or out of order, of a different
/// run (volume, positions, faces, materials, settings), or whose rows are not its shard's slice.
pub fn merge_appearance_shards(parts: &[PathBuf], output: &Path) -> Result<RenderSidecar> {
    let Some(first_part) = parts.first() else {
        return Err(Error::invalid("no shards to merge"));
    };
    let mut merged: Option<RenderSidecar> = None;
    let mut all = Appearance { mean: vec![], stderr: vec![], samples: vec![], report: RenderReport::default() };
    let mut report = RenderReport::default();
    for (k, part) in parts.iter().enumerate() {
        let json = part.with_extension("json");
        let sidecar: RenderSidecar = read_json(&json)?;
        let Some(of) = sidecar.shard else {
            return Err(Error::format(&json, "not a shard: its run has no --shard i/n"));
        };
        if of.shard.count != parts.len() {
            return Err(Error::format(
                &json,
                format!("shard {} is one of {}, but {} shards are merged", of.shard, of.shard.count, parts.len()),
            ));
        }
        if of.shard.index != k {
            return Err(Error::format(
                &json,
                format!("shard {} is given in place {k}: the shards must be 0/n … (n-1)/n in order", of.shard),
            ));
        }
        if let Some(m) = &merged {
            let differs = [
                ("tool", sidecar.tool != m.tool),
                ("volume", sidecar.volume != m.volume),
                ("positions", sidecar.positions != m.positions),
                ("faces", sidecar.faces != m.faces),
                ("materials", sidecar.materials != m.materials),
                ("settings", sidecar.settings != m.settings),
                ("quantity", sidecar.quantity != m.quantity),
                ("number of surface voxels", m.shard.map(|b| b.total) != Some(of.total)),
                ("Fresnel reflectance", sidecar.report.diffuse_fresnel_external != m.report.diffuse_fresnel_external),
                ("majorant super-voxels", sidecar.report.pure_supervoxel_fraction != m.report.pure_supervoxel_fraction),
            ];
            if let Some((what, _)) = differs.iter().find(|(_, d)| *d) {
                return Err(Error::format(
                    &json,
                    format!("{what} not as in the first shard {}: not shards of one run", first_part.display()),
                ));
            }
        }
        let rows = of.shard.range(of.total).len();
        let mean = read_array_shaped::<f32>(part, &[Some(rows), Some(3)])?.data;
        let stderr = read_array_shaped::<f32>(&side_path(part, "stderr.npy"), &[Some(rows), Some(3)])?.data;
        let samples_path = side_path(part, "samples.npy");
        let samples = read_array_shaped::<i32>(&samples_path, &[Some(rows), Some(3)])?.data;
        if let Some(bad) = samples.iter().position(|&s| s < 0) {
            return Err(Error::format(&samples_path, format!("negative sample count at row {}", bad / 3)));
        }
        let triples = |v: &[f32]| v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>();
        all.mean.extend(triples(&mean));
        all.stderr.extend(triples(&stderr));
        all.samples.extend(samples.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]));
        let r = &sidecar.report;
        report.paths += r.paths;
        report.real_collisions += r.real_collisions;
        report.null_collisions += r.null_collisions;
        report.interface_hits += r.interface_hits;
        report.voxel_steps += r.voxel_steps;
        report.longest_path = report.longest_path.max(r.longest_path);
        for (sum, e) in report.escaped_by_face.iter_mut().zip(r.escaped_by_face) {
            *sum += e;
        }
        report.absorbed += r.absorbed;
        report.seconds += r.seconds;
        report.stopped_by_time_budget |= r.stopped_by_time_budget;
        report.diffuse_fresnel_external = r.diffuse_fresnel_external;
        report.pure_supervoxel_fraction = r.pure_supervoxel_fraction;
        merged.get_or_insert(sidecar);
    }
    let mut sidecar = merged.expect("at least one shard");
    sidecar.shard = None;
    sidecar.report = report.clone();
    all.report = report;
    write_appearance(output, &all, &sidecar)?;
    Ok(sidecar)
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
            shard: None,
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
