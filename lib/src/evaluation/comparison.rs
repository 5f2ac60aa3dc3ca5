//! One volume's comparison: Table 5.9, Table 5.10 with the full matrix of pairs, speed against
//! error and the settings, as a serialisable [`Comparison`] (`compare.json`, stable keys, `null`
//! where a config did not run) and as markdown (`compare.md`). Every metric comes from
//! [`crate::metrics`]. The fine-tuned variants (B tuned, C tuned) are optional: the JSON has their
//! keys like every config's, but the markdown shows their rows only where they ran.

use super::runs::{ConfigRun, VolumeDir, read_volume_dir};
use super::speed::{EqualError, EqualErrorStatus, McNoise, equal_error, true_error};
use super::{Config, thesis};
use crate::Result;
use crate::metrics::stats::GroupMetrics;
use crate::metrics::{Options, compare_files};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

/// The pairs compared, (prediction, reference): every prediction against D, the thesis's
/// predictions against each other, and each fine-tuned variant against the config whose stencils
/// it shares.
pub const PAIRS: [(Config, Config); 10] = [
    (Config::A, Config::D),
    (Config::B, Config::D),
    (Config::BTuned, Config::D),
    (Config::C, Config::D),
    (Config::CTuned, Config::D),
    (Config::B, Config::A),
    (Config::C, Config::A),
    (Config::C, Config::B),
    (Config::BTuned, Config::B),
    (Config::CTuned, Config::C),
];

pub fn pair_key(prediction: Config, reference: Config) -> String {
    format!("{}_vs_{}", prediction.key(), reference.key())
}

/// The metrics of one pair of appearances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairMetrics {
    pub prediction: Config,
    pub reference: Config,
    /// RMSE of the linear RGB values.
    pub rmse: f64,
    /// RMSE of their (clamped) sRGB encoding.
    pub rmse_srgb: Option<f64>,
    /// PSNR of the linear values with range 1, and of the sRGB values; `null` when identical.
    pub psnr: Option<f64>,
    pub psnr_srgb: Option<f64>,
    pub de2000_mean: Option<f64>,
    pub de2000_max: Option<f64>,
    /// Mean of prediction − reference per channel (R, G, B), linear: a bias (negative: darker)
    /// that the reference's noise averages out of. `None` in records written before it.
    #[serde(default)]
    pub mean_error: Option<[f64; 3]>,
}

/// Table 5.9 for one volume: the representation network's stencil values against the
/// Gaussian-blurred data, normalised by the reference maximum (`config-c/representation.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Representation {
    pub source: String,
    pub nrmse: Option<f64>,
    pub rmse: Option<f64>,
    /// nRMSE per colour channel (R, G, B).
    pub per_channel: BTreeMap<String, f64>,
    /// nRMSE per stencil level (0 … 8).
    pub per_level: BTreeMap<String, f64>,
    pub thesis_nrmse: Option<f64>,
    pub thesis_epochs: Option<u32>,
}

/// Table 5.10's pair for this volume (C vs A for the slabs, C vs D for the complex volume).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThesisPair {
    /// The thesis's name of the volume; `null` for a volume the thesis does not have.
    pub thesis_volume: Option<String>,
    pub pair: Option<String>,
    pub prediction: Option<Config>,
    pub reference: Option<Config>,
    /// Ours; `null` where either config did not run.
    pub rmse: Option<f64>,
    pub rmse_srgb: Option<f64>,
    pub thesis_rmse: Option<f64>,
}

/// One row of speed against error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedRow {
    pub config: Config,
    pub ran: bool,
    /// Wall time of the config (s).
    pub seconds: Option<f64>,
    /// Peak resident memory of its largest stage (MiB); `None` where not recorded.
    pub peak_mib: Option<f64>,
    /// RMSE against D (linear); `null` for D itself.
    pub rmse_vs_d: Option<f64>,
    /// Estimated RMSE against the noise-free truth, sqrt(max(0, RMSE_vs_D² − mean(stderr²))).
    pub e_true: Option<f64>,
    pub de2000_mean_vs_d: Option<f64>,
    /// What D would cost at e_true.
    pub equal_error: Option<EqualError>,
    /// D only: its own noise, sqrt(mean(stderr²)).
    pub noise_rmse: Option<f64>,
    /// D only: its samples per value.
    pub spp: Option<f64>,
}

/// Everything `compare` found for one volume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub tool: String,
    pub volume: String,
    pub dir: String,
    pub surface_voxels: usize,
    pub ran: Vec<Config>,
    /// The thesis's configs (A–D) that did not run; an optional tuned variant that did not run is
    /// not listed (its `configs` entry is `null`).
    pub not_run: Vec<Config>,
    /// Per config its settings and times; `null` where it did not run.
    pub configs: BTreeMap<Config, Option<ConfigRun>>,
    /// D's noise; `null` where D or its standard errors are missing.
    pub noise: Option<McNoise>,
    /// `null` where `config-c/representation.json` does not exist.
    pub table_5_9: Option<Representation>,
    pub table_5_10: ThesisPair,
    /// Keyed `<prediction>_vs_<reference>` ([`PAIRS`]); `null` where either did not run.
    pub pairs: BTreeMap<String, Option<PairMetrics>>,
    /// Every config of [`Config::ALL`] in order (`ran: false` where it did not run).
    pub speed: Vec<SpeedRow>,
    pub notes: Vec<String>,
}

/// Compares the configs found in `dir` (`out/<v>`); `name` picks the thesis's values.
pub fn compare_volume(dir: &Path, name: &str) -> Result<Comparison> {
    let v = read_volume_dir(dir)?;
    let ran: Vec<Config> = v.runs.keys().copied().collect();
    let not_run: Vec<Config> = Config::CORE.into_iter().filter(|c| !v.runs.contains_key(c)).collect();

    let mut pairs = BTreeMap::new();
    for (p, r) in PAIRS {
        let metrics =
            if v.runs.contains_key(&p) && v.runs.contains_key(&r) { Some(pair_metrics(&v, p, r)?) } else { None };
        pairs.insert(pair_key(p, r), metrics);
    }

    let d = v.runs.get(&Config::D);
    let noise = match (&v.d_stderr, d.and_then(|d| d.spp)) {
        (Some(stderr), Some(spp)) => {
            Some(McNoise::from_stderr(stderr, v.d_samples.as_deref(), spp, d.and_then(|d| d.stage_seconds)))
        }
        _ => None,
    };

    let speed = Config::ALL.into_iter().map(|c| speed_row(&v, c, &pairs, noise.as_ref())).collect();
    let thesis_volume = thesis::lookup(name);
    let table_5_10 = match thesis_volume {
        Some(t) => {
            let (p, r) = t.pair;
            let ours = pairs.get(&pair_key(p, r)).cloned().flatten();
            ThesisPair {
                thesis_volume: Some(t.label.to_string()),
                pair: Some(pair_key(p, r)),
                prediction: Some(p),
                reference: Some(r),
                rmse: ours.as_ref().map(|m| m.rmse),
                rmse_srgb: ours.as_ref().and_then(|m| m.rmse_srgb),
                thesis_rmse: Some(t.appearance_rmse),
            }
        }
        None => ThesisPair {
            thesis_volume: None,
            pair: None,
            prediction: None,
            reference: None,
            rmse: None,
            rmse_srgb: None,
            thesis_rmse: None,
        },
    };
    let table_5_9 = v.representation.as_ref().map(|(path, record)| Representation {
        source: path.display().to_string(),
        nrmse: record.overall.nrmse,
        rmse: Some(record.overall.rmse).filter(|r| r.is_finite()),
        per_channel: nrmse_breakdown(&record.per_channel),
        per_level: nrmse_breakdown(&record.per_level),
        thesis_nrmse: thesis_volume.map(|t| t.representation_nrmse),
        thesis_epochs: thesis_volume.map(|t| t.representation_epochs),
    });

    Ok(Comparison {
        tool: "compare".into(),
        volume: name.to_string(),
        dir: dir.display().to_string(),
        surface_voxels: v.rows,
        ran,
        not_run,
        configs: Config::ALL.into_iter().map(|c| (c, v.runs.get(&c).cloned())).collect(),
        noise,
        table_5_9,
        table_5_10,
        pairs,
        speed,
        notes: v.notes.clone(),
    })
}

fn pair_metrics(v: &VolumeDir, prediction: Config, reference: Config) -> Result<PairMetrics> {
    let report = compare_files(&v.appearance(reference), &v.appearance(prediction), &Options::default())?;
    let finite = |x: Option<f64>| x.filter(|x| x.is_finite());
    Ok(PairMetrics {
        prediction,
        reference,
        rmse: report.overall.rmse,
        rmse_srgb: report.overall.rmse_srgb,
        psnr: finite(report.overall.psnr),
        psnr_srgb: finite(report.overall.psnr_srgb),
        de2000_mean: report.de2000.as_ref().map(|d| d.mean),
        de2000_max: report.de2000.as_ref().map(|d| d.max),
        mean_error: report.rgb_mean_error(),
    })
}

fn speed_row(
    v: &VolumeDir,
    c: Config,
    pairs: &BTreeMap<String, Option<PairMetrics>>,
    noise: Option<&McNoise>,
) -> SpeedRow {
    let run = v.runs.get(&c);
    let mut row = SpeedRow {
        config: c,
        ran: run.is_some(),
        seconds: run.and_then(|r| r.seconds),
        peak_mib: run.and_then(|r| r.peak_mib),
        rmse_vs_d: None,
        e_true: None,
        de2000_mean_vs_d: None,
        equal_error: None,
        noise_rmse: None,
        spp: None,
    };
    if c == Config::D {
        row.noise_rmse = noise.map(|n| n.noise_rmse);
        row.spp = noise.map(|n| n.spp).or(run.and_then(|r| r.spp));
        return row;
    }
    if let Some(Some(m)) = pairs.get(&pair_key(c, Config::D)) {
        row.rmse_vs_d = Some(m.rmse);
        row.de2000_mean_vs_d = m.de2000_mean;
        if let Some(noise) = noise {
            let e = true_error(m.rmse, noise);
            row.e_true = Some(e);
            row.equal_error = Some(equal_error(e, noise, row.seconds));
        }
    }
    row
}

/// `{name: nrmse}` of a breakdown of the metrics tool's JSON.
fn nrmse_breakdown(groups: &BTreeMap<String, GroupMetrics>) -> BTreeMap<String, f64> {
    groups.iter().filter_map(|(k, g)| Some((k.clone(), g.nrmse?))).collect()
}

// ---------------------------------------------------------------------------------------------
// Markdown
// ---------------------------------------------------------------------------------------------

/// A signed value per channel, "R, G, B" to four decimals; `–` for none.
pub fn signed_rgb(x: Option<[f64; 3]>) -> String {
    x.map_or("–".into(), |e| format!("{:+.4}, {:+.4}, {:+.4}", e[0], e[1], e[2]))
}

/// Four significant digits, fixed-point where that stays short; `–` for none.
pub fn num(x: Option<f64>) -> String {
    match x {
        None => "–".into(),
        Some(x) if !x.is_finite() => if x > 0.0 { "∞" } else { "−∞" }.into(),
        Some(0.0) => "0".into(),
        Some(x) if x.fract() == 0.0 && x.abs() < 1e15 => format!("{x:.0}"),
        Some(x) => {
            let magnitude = x.abs().log10().floor() as i32;
            if (-3..4).contains(&magnitude) {
                format!("{:.*}", (3 - magnitude).max(0) as usize, x)
            } else if magnitude >= 4 {
                format!("{x:.0}")
            } else {
                format!("{x:.3e}")
            }
        }
    }
}

/// Seconds, to 0.1 s.
/// Peak memory in MiB, or `–` where it was not recorded.
pub fn mib(x: Option<f64>) -> String {
    x.map_or("–".into(), |m| format!("{m:.0}"))
}

/// "channel 0" … "channel 2", or "all channels" for one model of all three (`grid`).
fn channel_label(channel: Option<usize>) -> String {
    channel.map_or("all channels".into(), |c| format!("channel {c}"))
}

pub fn secs(x: Option<f64>) -> String {
    x.map_or("–".into(), |s| format!("{s:.1}"))
}

/// The equal-error cells (D's spp, D's time, speed-up) of a prediction's speed row.
pub fn equal_error_cells(row: &SpeedRow) -> [String; 3] {
    match &row.equal_error {
        None => ["–".into(), "–".into(), "–".into()],
        Some(e) => match e.status {
            EqualErrorStatus::BelowNoise => ["below D's noise, not resolvable".into(), "–".into(), "–".into()],
            EqualErrorStatus::Ok => {
                [num(e.spp), secs(e.seconds), e.speedup.map_or("–".into(), |s| format!("{}×", num(Some(s))))]
            }
            EqualErrorStatus::BelowOneSpp => [
                format!("< 1 spp ({})", num(e.spp)),
                e.seconds.map_or("–".into(), |s| format!("< {}", secs(Some(s / e.spp.unwrap_or(1.0))))),
                e.speedup.map_or("–".into(), |s| format!("< {}×", num(Some(s / e.spp.unwrap_or(1.0))))),
            ],
        },
    }
}

/// The paragraph that says how speed against error is worked out.
pub const SPEED_EXPLANATION: &str = "D is itself noisy: its per-value standard error is known \
(`appearance.stderr.npy`). A prediction's error and D's noise are independent, so their mean squared \
errors add, RMSE_vs_D² = e_true² + mean(stderr²), and the prediction's error against the noise-free \
truth is estimated as e_true = sqrt(max(0, RMSE_vs_D² − mean(stderr²))). D's noise falls as 1/n: at n \
samples per value its MSE is mean(stderr²)·spp_D/n, so D is as accurate as the prediction at \
n_eq = spp_D·mean(stderr²)/e_true² samples, which takes t_D·n_eq/spp_D seconds (D's time grows \
linearly in its samples); the speed-up at equal error is that time over the prediction's. Where \
e_true is 0 the prediction's error is hidden in D's noise and cannot be resolved; where n_eq < 1 \
even one sample per value of D is more accurate, and the time and speed-up shown are those of one \
sample, upper bounds.";

impl Comparison {
    pub fn run(&self, c: Config) -> Option<&ConfigRun> {
        self.configs.get(&c).and_then(|r| r.as_ref())
    }

    pub fn pair(&self, prediction: Config, reference: Config) -> Option<&PairMetrics> {
        self.pairs.get(&pair_key(prediction, reference)).and_then(|p| p.as_ref())
    }

    pub fn speed_row(&self, c: Config) -> Option<&SpeedRow> {
        self.speed.iter().find(|r| r.config == c)
    }

    /// Whether `c` has rows in the tables: the thesis's configs always (as not run where they did
    /// not), the optional tuned variants only where they ran.
    pub fn shown(&self, c: Config) -> bool {
        !c.is_optional() || self.run(c).is_some()
    }

    /// The configs with rows in the tables, in order.
    pub fn shown_configs(&self) -> Vec<Config> {
        Config::ALL.into_iter().filter(|&c| self.shown(c)).collect()
    }

    /// The pairs with rows in the tables: those of [`PAIRS`] whose both configs are shown.
    pub fn shown_pairs(&self) -> Vec<(Config, Config)> {
        PAIRS.into_iter().filter(|&(p, r)| self.shown(p) && self.shown(r)).collect()
    }

    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let labels = |cs: &[Config]| cs.iter().map(|c| c.label()).collect::<Vec<_>>().join(", ");
        let _ = writeln!(s, "# Configs A–D on `{}`\n", self.volume);
        let _ = writeln!(
            s,
            "From `{}`: {} surface voxels. Ran: {}.{}\n",
            self.dir,
            self.surface_voxels,
            labels(&self.ran),
            if self.not_run.is_empty() { String::new() } else { format!(" Not run: {}.", labels(&self.not_run)) }
        );
        for c in self.shown_configs() {
            let _ = writeln!(s, "- {}: {}", c.label(), c.description());
        }

        s += "\n## Table 5.9: the representation network's stencil values against the Gaussian-blurred data\n\n";
        self.table_5_9_markdown(&mut s);

        s += "\n## Table 5.10: RMSE of the appearance\n\n";
        let t = &self.table_5_10;
        match (&t.thesis_volume, t.prediction, t.reference) {
            (Some(name), Some(p), Some(r)) => {
                let _ = writeln!(
                    s,
                    "The thesis compares {} with {} for its volume \"{name}\" (C vs A for the slabs, C vs D for \
                     the complex volume):\n\n| pair | ours, RMSE | ours, RMSE sRGB | thesis, RMSE |\n|---|---|---|---|\n\
                     | {} vs {} | {} | {} | {} |\n",
                    p.label(),
                    r.label(),
                    p.label(),
                    r.label(),
                    if t.rmse.is_some() { num(t.rmse) } else { "not run".into() },
                    num(t.rmse_srgb),
                    num(t.thesis_rmse)
                );
            }
            _ => {
                let _ = writeln!(s, "The thesis has no volume `{}`.\n", self.volume);
            }
        }
        s += "All pairs (linear RGB; PSNR with range 1; ΔE2000 through XYZ D65 and CIELAB):\n\n";
        s += "| prediction vs reference | RMSE | RMSE sRGB | PSNR (dB) | PSNR sRGB (dB) | ΔE2000 mean | ΔE2000 max | mean error R, G, B |\n";
        s += "|---|---|---|---|---|---|---|---|\n";
        for (p, r) in self.shown_pairs() {
            let _ = match self.pair(p, r) {
                Some(m) => writeln!(
                    s,
                    "| {} vs {} | {} | {} | {} | {} | {} | {} | {} |",
                    p.label(),
                    r.label(),
                    num(Some(m.rmse)),
                    num(m.rmse_srgb),
                    num(m.psnr),
                    num(m.psnr_srgb),
                    num(m.de2000_mean),
                    num(m.de2000_max),
                    signed_rgb(m.mean_error)
                ),
                None => writeln!(s, "| {} vs {} | not run | | | | | | |", p.label(), r.label()),
            };
        }

        s += "\n## Speed against error\n\n";
        s += "| config | wall time (s) | peak memory (MiB) | RMSE vs D | e_true (vs noise-free truth) | \
              ΔE2000 mean vs D | D's spp at equal error | D's time at equal error (s) | speed-up at equal error |\n";
        s += "|---|---|---|---|---|---|---|---|---|\n";
        for row in self.speed.iter().filter(|r| self.shown(r.config)) {
            let name = row.config.label();
            if !row.ran {
                let _ = writeln!(s, "| {name} | not run | | | | | | | |");
            } else if row.config == Config::D {
                let _ = writeln!(
                    s,
                    "| D ({} spp) | {} | {} | noise: {} | – | – | {} | {} | 1× |",
                    num(row.spp),
                    secs(row.seconds),
                    mib(row.peak_mib),
                    num(row.noise_rmse),
                    num(row.spp),
                    secs(row.seconds)
                );
            } else {
                let [spp, time, speedup] = equal_error_cells(row);
                let _ = writeln!(
                    s,
                    "| {name} | {} | {} | {} | {} | {} | {spp} | {time} | {speedup} |",
                    secs(row.seconds),
                    mib(row.peak_mib),
                    num(row.rmse_vs_d),
                    num(row.e_true),
                    num(row.de2000_mean_vs_d)
                );
            }
        }
        s += "\n";
        let pyramid: Vec<String> = Config::ALL
            .into_iter()
            .filter(|c| c.uses_gauss_pyramid())
            .filter_map(|c| self.run(c))
            .filter_map(|r| {
                r.pyramid_seconds
                    .map(|p| format!("{} includes the Gaussian pyramid's {} s", r.config.label(), secs(Some(p))))
            })
            .collect();
        if !pyramid.is_empty() {
            let _ = writeln!(
                s,
                "Wall times are the sum of each config's stages (without `eval…` stages, which only measure); {} (`pyramid-gauss.json`).\n",
                pyramid.join(", ")
            );
        } else {
            s += "Wall times are the sum of each config's stages (without `eval…` stages, which only measure).\n\n";
        }
        if let Some(n) = &self.noise {
            let _ = writeln!(
                s,
                "D: mean(stderr²) = {}, noise RMSE {}, {} samples per value, one sample's variance {}.\n",
                num(Some(n.mean_stderr_sq)),
                num(Some(n.noise_rmse)),
                num(Some(n.spp)),
                num(Some(n.variance_per_sample))
            );
        }
        s += SPEED_EXPLANATION;
        s += "\n\n## Settings\n\n";
        for c in self.shown_configs() {
            match self.run(c) {
                None => {
                    let _ = writeln!(s, "- **{}**: not run.", c.label());
                }
                Some(r) => {
                    let mut head =
                        format!("- **{}**: quality `{}`", c.label(), r.quality.as_deref().unwrap_or("unknown"));
                    if let Some(v) = &r.volume {
                        let _ = write!(head, ", volume `{v}`");
                    }
                    if let Some(spp) = r.spp {
                        let _ = write!(head, ", {} spp", num(Some(spp)));
                    }
                    let _ = write!(head, ", {} s", secs(r.seconds));
                    if let Some(trainings) = &r.repnet {
                        let parts: Vec<String> = trainings
                            .iter()
                            .map(|t| {
                                format!(
                                    "{}: {} epochs in {} s",
                                    channel_label(t.channel),
                                    num(t.epochs),
                                    secs(t.seconds)
                                )
                            })
                            .collect();
                        let _ = write!(head, "; representation networks {}", parts.join(", "));
                    }
                    let _ = writeln!(s, "{head}.");
                    for st in &r.stages {
                        let _ = writeln!(
                            s,
                            "  - `{}` ({} s{}): `{}`",
                            st.stage,
                            secs(Some(st.seconds)),
                            if st.counted { "" } else { ", a measurement, not counted" },
                            st.command
                        );
                    }
                }
            }
        }
        if !self.notes.is_empty() {
            s += "\n## Notes\n\n";
            for n in &self.notes {
                let _ = writeln!(s, "- {n}");
            }
        }
        s
    }

    fn table_5_9_markdown(&self, s: &mut String) {
        let Some(t) = &self.table_5_9 else {
            let why = if self.run(Config::C).is_some() {
                "`config-c/representation.json` is missing"
            } else {
                "C did not run"
            };
            let _ = writeln!(s, "Not run ({why}).");
            return;
        };
        let _ = writeln!(
            s,
            "RMSE of the stencil values against the Gaussian-blurred data at all cells of all stencils, divided \
             by the reference maximum (`{}`).\n",
            t.source
        );
        s.push_str("| part | ours, nRMSE | thesis, nRMSE |\n|---|---|---|\n");
        let thesis = match (t.thesis_nrmse, t.thesis_epochs) {
            (Some(n), Some(e)) => format!("{} ({e} epochs)", num(Some(n))),
            _ => "–".into(),
        };
        let _ = writeln!(s, "| all | {} | {thesis} |", num(t.nrmse));
        for c in ["R", "G", "B"] {
            let _ = writeln!(s, "| channel {c} | {} | |", num(t.per_channel.get(c).copied()));
        }
        for (l, v) in &t.per_level {
            let _ = writeln!(s, "| level {l} | {} | |", num(Some(*v)));
        }
        if let Some(trainings) = self.run(Config::C).and_then(|r| r.repnet.as_ref()) {
            s.push_str("\n| channel | epochs | training (s) |\n|---|---|---|\n");
            for tr in trainings {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} |",
                    tr.channel.map_or("RGB", |c| ["R", "G", "B"][c.min(2)]),
                    num(tr.epochs),
                    secs(tr.seconds)
                );
            }
        }
    }
}
