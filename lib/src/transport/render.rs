//! The appearance estimator (docs/pipeline.md §8.2) over many surface voxels, in parallel.
//!
//! For a surface voxel and channel, one sample starts on one of the voxel's exposed faces (chosen
//! in proportion to its area, since voxels are anisotropic), at a uniform point, with a
//! cosine-distributed direction from outside; the share 1 − F(θ) that the smooth n = 1.5 surface
//! lets in is the sample's weight, the direction refracts inward, and the walk scores the weight
//! if it leaves the bounding box. Dividing by 1 − F_d,ext turns "light that came back out" into
//! "light that came back out of the light that got in" (specular reflection excluded).
//!
//! Sample s of voxel v in channel c uses the random stream keyed by (v, c, s), so results do not
//! depend on the number of threads or on the order of work. Samples are taken in passes of
//! `batch` over all voxels still running, which gives a running error and lets a time budget or a
//! per-voxel target standard error stop the work evenly.

use super::medium::{Medium, clearance_map};
use super::optics::{diffuse_fresnel_external, fresnel, refract_at_axis_face, rotate_about, sample_azimuth};
use super::walk::{Deadline, Fate, WalkStats, walk};
use crate::io::shard::Shard;
use crate::materials::{CHANNELS, Materials};
use crate::rng::Pcg32;
use crate::volume::Volume;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderSettings {
    /// Samples per voxel and channel (the most, if a target error stops a voxel earlier).
    pub spp: u32,
    pub seed: u64,
    /// Refractive index of the print (1.5: acrylic-like resin; 1 gives the index-matched variant).
    pub ior: f64,
    /// Edge of the majorant super-voxels in mm.
    pub supervoxel_mm: f64,
    /// Stop a voxel's channel once its standard error is at most this (after `min_spp`).
    pub target_stderr: Option<f64>,
    pub min_spp: u32,
    /// Samples per voxel and channel in one pass.
    pub batch: u32,
    /// Stop after this many seconds (the voxels then have fewer samples; their errors say so).
    pub time_budget_s: Option<f64>,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            spp: 512,
            seed: 0,
            ior: 1.5,
            supervoxel_mm: 0.3,
            target_stderr: None,
            min_spp: 64,
            batch: 64,
            time_budget_s: None,
        }
    }
}

/// Running mean and variance (Welford) of one voxel and channel.
#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    n: u32,
    mean: f64,
    m2: f64,
}

impl Tally {
    fn add(&mut self, x: f64) {
        self.n += 1;
        let delta = x - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (x - self.mean);
    }

    /// Standard error of the mean (0 with fewer than 2 samples is not claimed: infinity).
    fn stderr(&self) -> f64 {
        if self.n < 2 { f64::INFINITY } else { (self.m2 / (self.n - 1) as f64 / self.n as f64).sqrt() }
    }
}

/// Appearance of every requested voxel: mean, standard error and samples per channel.
#[derive(Debug, Clone)]
pub struct Appearance {
    pub mean: Vec<[f32; CHANNELS]>,
    pub stderr: Vec<[f32; CHANNELS]>,
    pub samples: Vec<[u32; CHANNELS]>,
    pub report: RenderReport,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RenderReport {
    pub paths: u64,
    pub real_collisions: u64,
    pub null_collisions: u64,
    pub interface_hits: u64,
    pub voxel_steps: u64,
    /// Most collisions of any one path.
    pub longest_path: u64,
    /// Paths that left the box through each face (0 −z, 1 +z, 2 −y, 3 +y, 4 −x, 5 +x).
    pub escaped_by_face: [u64; 6],
    pub absorbed: u64,
    pub seconds: f64,
    pub stopped_by_time_budget: bool,
    pub diffuse_fresnel_external: f64,
    pub pure_supervoxel_fraction: [f64; CHANNELS],
}

/// `OUT.json` beside `mc-render`'s `OUT.npy`: what was rendered, how, and what the paths did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderSidecar {
    pub tool: String,
    pub volume: PathBuf,
    pub positions: PathBuf,
    /// The exposed faces' file; without it every voxel's faces are found from the volume.
    pub faces: Option<PathBuf>,
    /// The materials file, or a note that the built-in thesis table was used.
    pub materials: String,
    pub settings: RenderSettings,
    pub report: RenderReport,
    /// What each value is.
    pub quantity: String,
    /// The slice of --positions this run rendered (`mc-render --shard i/n`); absent for a whole run
    /// and for the merge of all shards.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<ShardOf>,
}

/// A shard `i/n` of a run over `total` rows: it covers `shard.range(total)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardOf {
    pub shard: Shard,
    /// Rows of the whole work (surface voxels in --positions).
    pub total: usize,
}

impl RenderSidecar {
    /// The quantity every value of the appearance is (docs/pipeline.md §8.1).
    pub const QUANTITY: &str = "diffuse body reflectance / (1 - F_d,ext), linear RGB, per surface voxel";
}

/// The most optical depth (σt times the longest voxel edge) a material may have per voxel: beyond
/// it a path takes ~τ² collisions to cross one voxel of a scattering material, so it cannot be
/// tracked in any useful time (the thesis's densest material has about 3).
pub const MAX_OPTICAL_DEPTH_PER_VOXEL: f64 = 1e4;

/// Refuses a material of the volume whose optical depth per voxel exceeds
/// [`MAX_OPTICAL_DEPTH_PER_VOXEL`] in some channel.
pub fn check_trackable(volume: &Volume, materials: &Materials) -> Result<()> {
    let edge = volume.voxel_size_zyx().into_iter().fold(0.0f64, f64::max);
    let present = volume.labels_present();
    for m in materials.list().filter(|m| present[m.label as usize] && m.label != crate::materials::AIR) {
        for c in 0..CHANNELS {
            let (s, a) = materials.coefficients(m.label, c);
            let tau = (s + a) * edge;
            if tau.is_nan() || tau > MAX_OPTICAL_DEPTH_PER_VOXEL {
                return Err(Error::setting(
                    "materials",
                    format!(
                        "material {} ({}) in channel {c}: σt {:e} /mm over a {edge} mm voxel is an optical depth of \
                         {tau:e} per voxel; the path tracer can follow at most {MAX_OPTICAL_DEPTH_PER_VOXEL:e}",
                        m.label,
                        m.name,
                        s + a
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Face areas (mm²) of a voxel, indexed by face bit (−z, +z, −y, +y, −x, +x).
fn face_areas(h: [f64; 3]) -> [f64; 6] {
    let [hz, hy, hx] = h;
    [hy * hx, hy * hx, hz * hx, hz * hx, hz * hy, hz * hy]
}

/// One sample for voxel `v` with exposed `faces`: its score and how the path ended.
/// A walk stopped by `deadline` scores 0 and is [`Fate::OutOfTime`] (the caller discards it).
pub fn sample(
    medium: &Medium,
    v: [i64; 3],
    faces: u8,
    rng: &mut Pcg32,
    stats: &mut WalkStats,
    deadline: &Deadline,
) -> (f64, Fate) {
    let h = medium.voxel_mm;
    let areas = face_areas(h);
    let total: f64 = (0..6).filter(|f| faces & (1 << f) != 0).map(|f| areas[f]).sum();
    let mut pick = rng.uniform() * total;
    let mut face = 0;
    for (f, &area) in areas.iter().enumerate() {
        if faces & (1 << f) != 0 {
            face = f;
            if pick < area {
                break;
            }
            pick -= area;
        }
    }
    let (axis, positive) = (face / 2, face % 2 == 1);
    let mut p: [f64; 3] = std::array::from_fn(|a| (v[a] as f64 + rng.uniform()) * h[a]);
    p[axis] = (v[axis] + positive as i64) as f64 * h[axis];
    let mut inward = [0.0; 3];
    inward[axis] = if positive { -1.0 } else { 1.0 };
    let cos_theta = rng.uniform().sqrt();
    let d = rotate_about(inward, cos_theta, sample_azimuth(rng));
    let (f, cos_t) = fresnel(cos_theta, 1.0, medium.ior);
    let d = refract_at_axis_face(d, axis, 1.0 / medium.ior, cos_t, inward[axis]);
    let fate = walk(medium, v, p, d, rng, stats, deadline);
    let score = match fate {
        Fate::Escaped { .. } => 1.0 - f,
        Fate::Absorbed | Fate::OutOfTime => 0.0,
    };
    (score, fate)
}

/// Renders the appearance of `positions` (z, y, x) whose exposed faces are `faces` (bit masks).
/// `progress(samples_done, mean_stderr)` is called after every pass.
pub fn render(
    volume: &Volume,
    materials: &Materials,
    positions: &[[i32; 3]],
    faces: &[u8],
    settings: &RenderSettings,
    progress: &(dyn Fn(u64, f64) + Sync),
) -> Result<Appearance> {
    if positions.len() != faces.len() {
        return Err(Error::invalid(format!("{} positions but {} face masks", positions.len(), faces.len())));
    }
    if !(settings.ior >= 1.0 && settings.ior.is_finite()) || settings.spp == 0 || settings.batch == 0 {
        return Err(Error::invalid("need ior ≥ 1, spp ≥ 1 and batch ≥ 1"));
    }
    if let Some(b) = settings.time_budget_s
        && (b.is_nan() || b <= 0.0)
    {
        return Err(Error::setting("time budget", format!("must be a positive number of seconds, not {b}")));
    }
    for (i, (p, &f)) in positions.iter().zip(faces).enumerate() {
        let inside = (0..3).all(|a| p[a] >= 0 && (p[a] as usize) < volume.shape[a]);
        if !inside || f & 0b11_1111 == 0 {
            return Err(Error::invalid(format!("position {i} {p:?} is outside the volume or has no exposed face")));
        }
        if volume.get(p[0] as usize, p[1] as usize, p[2] as usize) == crate::materials::AIR {
            return Err(Error::invalid(format!("position {i} {p:?} is air, not a surface voxel")));
        }
    }
    check_trackable(volume, materials)?;
    let start = Instant::now();
    // A budget too large for the clock is no budget.
    let deadline = Deadline::new(
        settings.time_budget_s.and_then(|b| Duration::try_from_secs_f64(b).ok()).and_then(|b| start.checked_add(b)),
    );
    let f_d = if settings.ior == 1.0 { 0.0 } else { diffuse_fresnel_external(settings.ior) };
    let clearance = clearance_map(volume);
    let media: Vec<Medium> = (0..CHANNELS)
        .map(|c| Medium::new(volume, &clearance, materials, c, settings.ior, settings.supervoxel_mm))
        .collect();
    let mut tallies = vec![[Tally::default(); CHANNELS]; positions.len()];
    let mut report = RenderReport {
        diffuse_fresnel_external: f_d,
        pure_supervoxel_fraction: std::array::from_fn(|c| media[c].pure_fraction()),
        ..Default::default()
    };
    let active = |t: &Tally| {
        t.n < settings.spp
            && !settings.target_stderr.is_some_and(|target| t.n >= settings.min_spp && t.stderr() <= target)
    };
    let mut done = 0u64;
    loop {
        if tallies.iter().all(|t| t.iter().all(|c| !active(c))) {
            break;
        }
        if deadline.check() {
            report.stopped_by_time_budget = true;
            break;
        }
        let pass = tallies
            .par_iter_mut()
            .zip(positions.par_iter().zip(faces.par_iter()))
            .map(|(tally, (p, &mask))| {
                let mut stats = WalkStats::default();
                let mut escaped = [0u64; 6];
                let mut absorbed = 0u64;
                let mut paths = 0u64;
                let v = [p[0] as i64, p[1] as i64, p[2] as i64];
                let key = ((v[0] as u64) << 42) | ((v[1] as u64) << 21) | v[2] as u64;
                for (c, t) in tally.iter_mut().enumerate() {
                    if !active(t) {
                        continue;
                    }
                    let end = (t.n + settings.batch).min(settings.spp);
                    for s in t.n..end {
                        if deadline.has_passed() {
                            break;
                        }
                        let mut rng = Pcg32::keyed(settings.seed, [key, c as u64, s as u64]);
                        let (score, fate) = sample(&media[c], v, mask, &mut rng, &mut stats, &deadline);
                        match fate {
                            Fate::Escaped { face } => escaped[face] += 1,
                            Fate::Absorbed => absorbed += 1,
                            Fate::OutOfTime => break,
                        }
                        t.add(score / (1.0 - f_d));
                        paths += 1;
                    }
                }
                (stats, escaped, absorbed, paths)
            })
            .reduce(
                || (WalkStats::default(), [0u64; 6], 0u64, 0u64),
                |mut a, b| {
                    a.0.add(&b.0);
                    (0..6).for_each(|f| a.1[f] += b.1[f]);
                    (a.0, a.1, a.2 + b.2, a.3 + b.3)
                },
            );
        report.real_collisions += pass.0.real_collisions;
        report.null_collisions += pass.0.null_collisions;
        report.interface_hits += pass.0.interface_hits;
        report.voxel_steps += pass.0.voxel_steps;
        report.longest_path = report.longest_path.max(pass.0.longest_path);
        (0..6).for_each(|f| report.escaped_by_face[f] += pass.1[f]);
        report.absorbed += pass.2;
        report.paths += pass.3;
        done += pass.3;
        let errors: Vec<f64> =
            tallies.iter().flat_map(|t| t.iter().map(Tally::stderr)).filter(|e| e.is_finite()).collect();
        progress(done, errors.iter().sum::<f64>() / errors.len().max(1) as f64);
    }
    report.seconds = start.elapsed().as_secs_f64();
    let unsampled = tallies.iter().flatten().filter(|t| t.n == 0).count();
    if unsampled > 0 {
        return Err(Error::setting(
            "time budget",
            format!(
                "{} s ran out before every voxel had a sample in every channel ({unsampled} of {} voxel channels \
                 have none); give more time or fewer voxels",
                settings.time_budget_s.unwrap_or(0.0),
                CHANNELS * tallies.len()
            ),
        ));
    }
    Ok(Appearance {
        mean: tallies.iter().map(|t| t.map(|c| c.mean as f32)).collect(),
        stderr: tallies.iter().map(|t| t.map(|c| c.stderr() as f32)).collect(),
        samples: tallies.iter().map(|t| t.map(|c| c.n)).collect(),
        report,
    })
}
