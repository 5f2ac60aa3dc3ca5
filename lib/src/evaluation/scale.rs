//! The cost of every stage of a volume's pipeline at its size (issue 13 item 5): time, peak memory
//! per voxel and per surface voxel, bytes written, and time per surface voxel against a reference
//! volume's, from the stage logs the Makefile leaves in `out/<v>/` (`stages.jsonl` of the surface
//! voxels and pyramids, `config-<x>/stages.jsonl` of the configs). `bench-scale` prints it.

use super::stage_log::{StageRecord, read_stages};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One stage of one volume, with its cost per unit of work.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageCost {
    /// `surface`, `pyramid-gauss`, or `config-<x>/<stage>`.
    pub stage: String,
    pub seconds: f64,
    pub peak_mib: Option<f64>,
    /// Peak resident memory over the volume's voxels, bytes per voxel.
    pub peak_bytes_per_voxel: Option<f64>,
    /// Peak resident memory over the surface voxels, bytes per surface voxel.
    pub peak_bytes_per_surface_voxel: Option<f64>,
    /// Wall time per surface voxel, microseconds.
    pub us_per_surface_voxel: f64,
}

/// One config end to end: its stages and the foundation stages it needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigCost {
    pub config: String,
    pub seconds: f64,
    /// The largest peak of any of its stages, MiB.
    pub peak_mib: Option<f64>,
    pub us_per_surface_voxel: f64,
}

/// A volume's costs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VolumeCost {
    pub volume: String,
    pub voxels: u64,
    pub surface_voxels: u64,
    pub stages: Vec<StageCost>,
    pub configs: Vec<ConfigCost>,
    /// Bytes of the intermediates on disk: surface files, pyramids and their sidecars, stored
    /// stencils (outputs, the configs' appearance files, not counted).
    pub intermediate_bytes: u64,
    /// Bytes of the configs' outputs (appearance `.npy` and side files, `.vdb`, `.png`).
    pub output_bytes: u64,
}

/// The foundation stages each config needs (pipelines/foundation.mk).
fn needs(config: &str) -> &'static [&'static str] {
    match config {
        // B builds its compact pyramid inside its own stage (query-stencils --source gauss-compact).
        "c" => &["surface", "pyramid-gauss"],
        _ => &["surface"],
    }
}

/// Reads `out_dir/<volume>`: the foundation stage log (the last record of each name counts), the
/// configs' stage logs among `configs` that exist, and the files' sizes. `voxels` is the volume's.
pub fn volume_cost(out_dir: &Path, volume: &str, voxels: u64, configs: &[&str]) -> Result<VolumeCost> {
    let dir = out_dir.join(volume);
    let positions = dir.join("positions.npy");
    let surface_voxels = crate::surface::Positions::read(&positions, None)?.len() as u64;
    if surface_voxels == 0 || voxels == 0 {
        return Err(Error::format(&positions, "no surface voxels to count costs by"));
    }
    let cost = |stage: String, r: &StageRecord| StageCost {
        stage,
        seconds: r.seconds,
        peak_mib: r.peak_mib,
        peak_bytes_per_voxel: r.peak_mib.map(|m| m * 1_048_576.0 / voxels as f64),
        peak_bytes_per_surface_voxel: r.peak_mib.map(|m| m * 1_048_576.0 / surface_voxels as f64),
        us_per_surface_voxel: r.seconds * 1e6 / surface_voxels as f64,
    };
    let mut stages = Vec::new();
    let foundation_log = dir.join("stages.jsonl");
    if foundation_log.exists() {
        // Each name once, in the order it first ran, with its latest record.
        for r in read_stages(&foundation_log)? {
            match stages.iter_mut().find(|s: &&mut StageCost| s.stage == r.stage) {
                Some(s) => *s = cost(r.stage.clone(), &r),
                None => stages.push(cost(r.stage.clone(), &r)),
            }
        }
    }
    let mut config_costs = Vec::new();
    let mut intermediate_bytes = ["positions.npy", "faces.npy", "normals.npy"]
        .iter()
        .chain(&["pyramid-gauss.npy", "pyramid-gauss.json", "pyramid-box.npy", "pyramid-box.json"])
        .map(|f| file_size(&dir.join(f)))
        .sum::<u64>();
    let mut output_bytes = 0;
    for &x in configs {
        let config_dir = dir.join(format!("config-{x}"));
        let log = config_dir.join("stages.jsonl");
        if !log.exists() {
            continue;
        }
        let records: Vec<StageRecord> = read_stages(&log)?.into_iter().filter(StageRecord::counted).collect();
        let mut seconds = 0.0;
        let mut peak: Option<f64> = None;
        for need in needs(x) {
            if let Some(s) = stages.iter().find(|s| s.stage == *need) {
                seconds += s.seconds;
                peak = max_peak(peak, s.peak_mib);
            }
        }
        for r in &records {
            seconds += r.seconds;
            peak = max_peak(peak, r.peak_mib);
            stages.push(cost(format!("config-{x}/{}", r.stage), r));
        }
        config_costs.push(ConfigCost {
            config: x.to_string(),
            seconds,
            peak_mib: peak,
            us_per_surface_voxel: seconds * 1e6 / surface_voxels as f64,
        });
        for entry in std::fs::read_dir(&config_dir).map_err(|e| Error::io(&config_dir, e))?.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let size = entry.metadata().map(|m| if m.is_file() { m.len() } else { 0 }).unwrap_or(0);
            if name.starts_with("appearance") {
                output_bytes += size;
            } else if name.ends_with("_stencils.npy") {
                intermediate_bytes += size;
            }
        }
    }
    Ok(VolumeCost {
        volume: volume.to_string(),
        voxels,
        surface_voxels,
        stages,
        configs: config_costs,
        intermediate_bytes,
        output_bytes,
    })
}

fn max_peak(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

fn file_size(path: &Path) -> u64 {
    std::fs::metadata(path).map(|m| m.len()).unwrap_or(0)
}

/// `us` over the reference's time per surface voxel, "—" where the reference has no such stage.
fn ratio(us: f64, reference_us: Option<f64>) -> String {
    reference_us.map_or("—".to_string(), |r| format!("{:.2}×", us / r.max(1e-12)))
}

/// The markdown table of `volume`'s stages and configs, each with its time per surface voxel
/// relative to the same stage of `reference` (where it ran there).
pub fn markdown(volume: &VolumeCost, reference: &VolumeCost) -> String {
    let mib = |m: Option<f64>| m.map_or("—".to_string(), |m| format!("{m:.0}"));
    let per = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.1}"));
    let mut text = format!(
        "{}: {} voxels, {} surface voxels; {}: {} voxels, {} surface voxels\n\n\
         | stage | s | peak MiB | peak B/voxel | peak B/surface voxel | µs/surface voxel | vs {} |\n|---|---|---|---|---|---|---|\n",
        volume.volume,
        volume.voxels,
        volume.surface_voxels,
        reference.volume,
        reference.voxels,
        reference.surface_voxels,
        reference.volume
    );
    for s in &volume.stages {
        let ratio = ratio(
            s.us_per_surface_voxel,
            reference.stages.iter().find(|r| r.stage == s.stage).map(|r| r.us_per_surface_voxel),
        );
        text += &format!(
            "| {} | {:.1} | {} | {} | {} | {:.1} | {ratio} |\n",
            s.stage,
            s.seconds,
            mib(s.peak_mib),
            per(s.peak_bytes_per_voxel),
            per(s.peak_bytes_per_surface_voxel),
            s.us_per_surface_voxel
        );
    }
    text += &format!(
        "\n| config, end to end | s | peak MiB | µs/surface voxel | vs {} |\n|---|---|---|---|---|\n",
        reference.volume
    );
    for c in &volume.configs {
        let ratio = ratio(
            c.us_per_surface_voxel,
            reference.configs.iter().find(|r| r.config == c.config).map(|r| r.us_per_surface_voxel),
        );
        text += &format!(
            "| {} | {:.1} | {} | {:.1} | {ratio} |\n",
            c.config,
            c.seconds,
            mib(c.peak_mib),
            c.us_per_surface_voxel
        );
    }
    text += &format!(
        "\nIntermediates on disk: {:.1} MB ({}: {:.1} MB); outputs {:.1} MB.\n",
        volume.intermediate_bytes as f64 / 1e6,
        reference.volume,
        reference.intermediate_bytes as f64 / 1e6,
        volume.output_bytes as f64 / 1e6
    );
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluation::stage_log::append_stage;

    fn record(stage: &str, seconds: f64, peak_mib: f64) -> StageRecord {
        StageRecord { stage: stage.into(), seconds, peak_mib: Some(peak_mib), command: "x".into() }
    }

    #[test]
    fn stage_costs_per_voxel_and_configs_with_the_stages_they_need() {
        let dir = tempfile::tempdir().unwrap();
        let v = dir.path().join("v");
        std::fs::create_dir_all(v.join("config-a")).unwrap();
        std::fs::create_dir_all(v.join("config-b")).unwrap();
        crate::surface::Positions::write(&v.join("positions.npy"), &[[0, 0, 0], [0, 0, 1], [0, 1, 0], [1, 0, 0]])
            .unwrap();
        // An older surface record is replaced by the newer one.
        append_stage(&v.join("stages.jsonl"), &record("surface", 9.0, 1.0)).unwrap();
        append_stage(&v.join("stages.jsonl"), &record("surface", 2.0, 4.0)).unwrap();
        append_stage(&v.join("stages.jsonl"), &record("pyramid-gauss", 3.0, 16.0)).unwrap();
        append_stage(&v.join("config-a/stages.jsonl"), &record("stencils-rpnn", 8.0, 2.0)).unwrap();
        append_stage(&v.join("config-b/stages.jsonl"), &record("stencils-rpnn", 4.0, 8.0)).unwrap();
        append_stage(&v.join("config-b/stages.jsonl"), &record("eval-x", 100.0, 99.0)).unwrap();
        std::fs::write(v.join("config-a/appearance.npy"), [0u8; 100]).unwrap();
        let cost = volume_cost(dir.path(), "v", 1 << 20, &["a", "b", "d"]).unwrap();
        assert_eq!(cost.surface_voxels, 4);
        let names: Vec<&str> = cost.stages.iter().map(|s| s.stage.as_str()).collect();
        assert_eq!(names, ["surface", "pyramid-gauss", "config-a/stencils-rpnn", "config-b/stencils-rpnn"]);
        let surface = &cost.stages[0];
        assert_eq!((surface.seconds, surface.us_per_surface_voxel), (2.0, 0.5e6));
        assert_eq!(surface.peak_bytes_per_voxel, Some(4.0));
        assert_eq!(surface.peak_bytes_per_surface_voxel, Some(4.0 * 1_048_576.0 / 4.0));
        // A and B = surface + their stage (B's pyramid is built inside it; eval stages not counted).
        assert_eq!(cost.configs.len(), 2, "config-d never ran");
        assert_eq!((cost.configs[0].seconds, cost.configs[0].peak_mib), (10.0, Some(4.0)));
        assert_eq!((cost.configs[1].seconds, cost.configs[1].peak_mib), (6.0, Some(8.0)));
        assert_eq!(cost.output_bytes, 100);
        assert!(cost.intermediate_bytes > 0, "positions.npy counts");
        let text = markdown(&cost, &cost);
        assert!(text.contains("| config-b/stencils-rpnn | 4.0 | 8 |") && text.contains("1.00×"), "{text}");
    }
}
