//! What one volume's output folder holds: which configs ran (the fine-tuned variants included), their settings and wall times
//! (`log.json`), D's noise and spp, the representation network's training logs and Table 5.9's
//! `representation.json`. Reading only; the comparisons are in [`super::comparison`].

use super::Config;
use super::stage_log::{ConfigLog, StageRecord};
use crate::filters::pyramid::PyramidSidecar;
use crate::io::json::read_json;
use crate::io::npy::{read_array, read_array_shaped};
use crate::metrics::report::MetricsRecord;
use crate::repnet::train::TrainingDone;
use crate::surface::Positions;
use crate::transport::RenderSidecar;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One stage of a config, as the `stage` tool logged it ([`StageRecord`]), for the comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    pub stage: String,
    pub seconds: f64,
    pub command: String,
    /// Peak resident memory of the stage (MiB); `None` where it was not recorded.
    #[serde(default)]
    pub peak_mib: Option<f64>,
    /// False for measurement stages (`eval…`), which are not part of the config's time.
    pub counted: bool,
}

/// The representation's training of one colour channel (Config C with `mlp`), or of all three in
/// one model (`grid`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RepnetTraining {
    /// `None`: one model of all three channels.
    pub channel: Option<usize>,
    /// Epochs trained (fractional under a time budget); `None` when the log has no `done` event.
    pub epochs: Option<f64>,
    pub seconds: Option<f64>,
}

/// One config that ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigRun {
    pub config: Config,
    /// `quality` of `log.json` (`full` or `draft`).
    pub quality: Option<String>,
    /// The volume file it ran on (`log.json`).
    pub volume: Option<String>,
    /// The config's wall time: its counted stages, plus the Gaussian pyramid for C and C tuned
    /// (B's compact pyramid is built inside its stage).
    pub seconds: Option<f64>,
    /// The counted stages alone.
    pub stage_seconds: Option<f64>,
    /// The largest peak resident memory of the counted stages (MiB; the stages run one after
    /// another); `None` unless every counted stage recorded one.
    #[serde(default)]
    pub peak_mib: Option<f64>,
    /// The Gaussian pyramid's time (`pyramid-gauss.json`), C and C tuned only.
    pub pyramid_seconds: Option<f64>,
    pub stages: Vec<Stage>,
    /// D only: the `spp` setting of `mc-render`.
    pub spp: Option<f64>,
    /// D only: the render's own time (`appearance.json`).
    pub render_seconds: Option<f64>,
    /// C only: the representation networks' training, one per channel (C tuned uses C's networks
    /// and has none of its own).
    pub repnet: Option<Vec<RepnetTraining>>,
}

/// Everything read from `out/<v>/`.
pub struct VolumeDir {
    pub dir: PathBuf,
    /// The configs that ran (their `appearance.npy` exists), in the order of [`Config::ALL`].
    pub runs: BTreeMap<Config, ConfigRun>,
    /// Rows of every appearance (all equal, checked).
    pub rows: usize,
    /// D's standard error per value and, where written, its sample count per value.
    pub d_stderr: Option<Vec<f32>>,
    pub d_samples: Option<Vec<f64>>,
    /// `config-c/representation.json`, where it exists.
    pub representation: Option<(PathBuf, MetricsRecord)>,
    /// What was missing or odd, for the report.
    pub notes: Vec<String>,
}

impl VolumeDir {
    pub fn config_dir(&self, c: Config) -> PathBuf {
        self.dir.join(c.dir_name())
    }

    pub fn appearance(&self, c: Config) -> PathBuf {
        self.config_dir(c).join("appearance.npy")
    }
}

/// Reads `dir`; fails when no config ran, or when the configs' positions differ.
pub fn read_volume_dir(dir: &Path) -> Result<VolumeDir> {
    if !dir.is_dir() {
        return Err(Error::io(dir, std::io::Error::new(std::io::ErrorKind::NotFound, "no such output folder")));
    }
    let present: Vec<Config> =
        Config::ALL.into_iter().filter(|c| dir.join(c.dir_name()).join("appearance.npy").is_file()).collect();
    if present.is_empty() {
        let folders: Vec<String> = Config::ALL.iter().map(|c| c.dir_name()).collect();
        return Err(Error::format(
            dir,
            format!(
                "no config has run here: none of {} holds appearance.npy (make config-a|b|c|d VOLUME=v writes them)",
                folders.join(", ")
            ),
        ));
    }
    let mut notes = Vec::new();
    let rows = check_rows(dir, &present)?;

    let pyramid_seconds = read_pyramid_seconds(dir, &present, &mut notes)?;
    let mut runs = BTreeMap::new();
    for &c in &present {
        let run = read_run(dir, c, pyramid_seconds, &mut notes)?;
        runs.insert(c, run);
    }

    let (mut d_stderr, mut d_samples) = (None, None);
    if present.contains(&Config::D) {
        let d = dir.join(Config::D.dir_name());
        let stderr_path = d.join("appearance.stderr.npy");
        if stderr_path.is_file() {
            let a = read_array_shaped::<f32>(&stderr_path, &[Some(rows), Some(3)])?;
            if let Some(bad) = a.data.iter().position(|s| !(s.is_finite() && *s >= 0.0)) {
                return Err(Error::format(
                    &stderr_path,
                    format!("value {} at element {bad} is not a standard error", a.data[bad]),
                ));
            }
            d_stderr = Some(a.data);
        } else {
            notes.push(format!(
                "{} is missing: D's noise is unknown, so no error against the noise-free truth is given",
                stderr_path.display()
            ));
        }
        let samples_path = d.join("appearance.samples.npy");
        if samples_path.is_file() {
            let a = read_array_shaped::<i32>(&samples_path, &[Some(rows), Some(3)])?;
            d_samples = Some(a.data.iter().map(|&k| k as f64).collect());
        }
    }

    let representation_path = dir.join(Config::C.dir_name()).join("representation.json");
    let representation = if representation_path.is_file() {
        Some((representation_path.clone(), read_json::<MetricsRecord>(&representation_path)?))
    } else {
        if present.contains(&Config::C) {
            notes.push(format!(
                "{} is missing: Table 5.9 (the representation network's stencil error) is not given",
                representation_path.display()
            ));
        }
        None
    };

    Ok(VolumeDir { dir: dir.to_path_buf(), runs, rows, d_stderr, d_samples, representation, notes })
}

/// Every present config's appearance is (N, 3) with the same N, and its positions are identical.
fn check_rows(dir: &Path, present: &[Config]) -> Result<usize> {
    let mut first: Option<(PathBuf, Vec<[i32; 3]>)> = None;
    let mut rows = 0;
    for &c in present {
        let cdir = dir.join(c.dir_name());
        let positions_path = cdir.join("positions.npy");
        if !positions_path.is_file() {
            return Err(Error::format(
                &positions_path,
                "missing: every config writes its positions beside appearance.npy, and without them the \
                 rows cannot be checked to be the same voxels in every config",
            ));
        }
        let positions = Positions::read(&positions_path, None)?.rows;
        let appearance_path = cdir.join("appearance.npy");
        let appearance = read_array::<f32>(&appearance_path)?;
        let n = positions.len();
        if appearance.shape != [n, 3] {
            return Err(Error::format(
                &appearance_path,
                format!("shape {:?} does not match its positions' {n} rows: expected ({n}, 3)", appearance.shape),
            ));
        }
        match &first {
            None => {
                rows = n;
                first = Some((positions_path, positions));
            }
            Some((first_path, first_rows)) => {
                if n != first_rows.len() {
                    return Err(Error::format(
                        &positions_path,
                        format!(
                            "{} surface voxels, but {} has {}: the configs were run on different surfaces; rerun them",
                            n,
                            first_path.display(),
                            first_rows.len()
                        ),
                    ));
                }
                if let Some(i) = (0..n).find(|&i| positions[i] != first_rows[i]) {
                    return Err(Error::format(
                        &positions_path,
                        format!(
                            "row {i} is voxel {:?} (z, y, x) but {:?} in {}: the configs' rows are not the same \
                             voxels in the same order; rerun them",
                            positions[i],
                            first_rows[i],
                            first_path.display()
                        ),
                    ));
                }
            }
        }
    }
    Ok(rows)
}

/// `seconds` of `pyramid-gauss.json`, wanted where B, C or a tuned variant ran.
fn read_pyramid_seconds(dir: &Path, present: &[Config], notes: &mut Vec<String>) -> Result<Option<f64>> {
    if !present.iter().any(|c| c.uses_gauss_pyramid()) {
        return Ok(None);
    }
    let path = dir.join("pyramid-gauss.json");
    if !path.is_file() {
        let users: Vec<&str> = present.iter().filter(|c| c.uses_gauss_pyramid()).map(|c| c.label()).collect();
        notes.push(format!(
            "{} is missing: the times of {} leave out the Gaussian pyramid",
            path.display(),
            users.join(", ")
        ));
        return Ok(None);
    }
    Ok(Some(read_json::<PyramidSidecar>(&path)?.seconds))
}

fn read_run(dir: &Path, c: Config, pyramid_seconds: Option<f64>, notes: &mut Vec<String>) -> Result<ConfigRun> {
    let cdir = dir.join(c.dir_name());
    let log_path = cdir.join("log.json");
    let mut run = ConfigRun {
        config: c,
        quality: None,
        volume: None,
        seconds: None,
        stage_seconds: None,
        peak_mib: None,
        pyramid_seconds: if c.uses_gauss_pyramid() { pyramid_seconds } else { None },
        stages: Vec::new(),
        spp: None,
        render_seconds: None,
        repnet: None,
    };
    if log_path.is_file() {
        let log: ConfigLog = read_json(&log_path)?;
        run.quality = Some(log.quality);
        run.volume = Some(log.volume);
        for record in log.stages {
            let counted = record.counted();
            let StageRecord { stage, seconds, peak_mib, command } = record;
            run.stages.push(Stage { stage, seconds, command, peak_mib, counted });
        }
        run.stage_seconds = Some(run.stages.iter().filter(|s| s.counted).map(|s| s.seconds).sum());
        // Unknown unless every counted stage recorded its peak (a partial maximum would mislead).
        run.peak_mib = run
            .stages
            .iter()
            .filter(|s| s.counted)
            .map(|s| s.peak_mib)
            .try_fold(None, |m: Option<f64>, p| p.map(|p| Some(m.map_or(p, |m| m.max(p)))))
            .flatten();
    } else {
        notes.push(format!("{} is missing: config {}'s settings and time are unknown", log_path.display(), c.label()));
    }

    if c == Config::D {
        let path = cdir.join("appearance.json");
        if path.is_file() {
            let sidecar: RenderSidecar = read_json(&path)?;
            run.spp = Some(sidecar.settings.spp as f64);
            run.render_seconds = Some(sidecar.report.seconds);
        } else {
            notes.push(format!("{} is missing: D's spp is unknown", path.display()));
        }
        if run.stage_seconds.is_none() {
            run.stage_seconds = run.render_seconds;
        }
    }

    if c == Config::C {
        let mut trainings = Vec::new();
        // One model of all channels (grid) at repnet/, or one per channel (mlp) at repnet/<c>/.
        let channels: Vec<Option<usize>> =
            if cdir.join("repnet/log.jsonl").is_file() { vec![None] } else { (0..3).map(Some).collect() };
        for channel in channels {
            let (path, name) = match channel {
                Some(c) => (cdir.join("repnet").join(c.to_string()).join("log.jsonl"), format!("channel {c}'s")),
                None => (cdir.join("repnet/log.jsonl"), "the representation's".to_string()),
            };
            if !path.is_file() {
                notes.push(format!("{} is missing: {name} training is unknown", path.display()));
                trainings.push(RepnetTraining { channel, epochs: None, seconds: None });
                continue;
            }
            let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
            let done = TrainingDone::last_in(&path, &text)?;
            if done.is_none() {
                notes.push(format!("{} has no \"done\" event: {name} training did not finish", path.display()));
            }
            let (epochs, seconds) = (done.as_ref().map(|d| d.epochs), done.as_ref().map(|d| d.seconds));
            trainings.push(RepnetTraining { channel, epochs, seconds });
        }
        run.repnet = Some(trainings);
    }

    run.seconds = match (run.stage_seconds, c.uses_gauss_pyramid()) {
        (Some(s), true) => Some(s + run.pyramid_seconds.unwrap_or(0.0)),
        (s, _) => s,
    };
    Ok(run)
}
