//! One random walk through the voxel medium: free flights, collisions, refractive faces.
//!
//! Free flights sample an optical depth τ ~ Exp(1) and spend it along the ray. Inside a box with no
//! refractive face (a pure super-voxel, all material or all air, or a material voxel's clearance
//! box) the spending is delta tracking against the box's majorant, with null collisions where the
//! local σt is smaller; next to air the walk goes voxel by voxel with the exact piecewise-constant
//! σt, which finds every material–air face. Both are unbiased.
//! Absorption is analog (a real collision scatters with probability albedo, else the path ends),
//! so the throughput is always 1: a path ends only by absorption or escape, with no weight to
//! roulette and no cap on its length. A [`Deadline`] (the time budget) is checked every
//! [`CHECK_EVERY`] events of a path, so a path that would run for ever still stops.

use super::medium::Medium;
use super::optics::{fresnel, refract_at_axis_face, rotate_about, sample_azimuth, sample_hg_cos};
use crate::rng::Pcg32;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// A walk looks at the clock once every this many events (collisions and voxel steps).
pub const CHECK_EVERY: u32 = 1 << 12;

/// When walks must stop (shared by every thread): once the clock has passed it, every walk that
/// looks ends [`Fate::OutOfTime`].
#[derive(Debug, Default)]
pub struct Deadline {
    at: Option<Instant>,
    passed: AtomicBool,
}

impl Deadline {
    pub fn new(at: Option<Instant>) -> Self {
        Deadline { at, passed: AtomicBool::new(false) }
    }

    /// Looks at the clock (and remembers a passed deadline for every thread).
    #[inline]
    pub fn check(&self) -> bool {
        if self.passed.load(Ordering::Relaxed) {
            return true;
        }
        let passed = self.at.is_some_and(|at| Instant::now() >= at);
        if passed {
            self.passed.store(true, Ordering::Relaxed);
        }
        passed
    }

    /// Whether some walk or pass has already found the deadline passed (no clock read).
    #[inline]
    pub fn has_passed(&self) -> bool {
        self.passed.load(Ordering::Relaxed)
    }
}

/// Counts a walk's events and looks at the deadline every [`CHECK_EVERY`]th.
struct Budget<'d> {
    deadline: &'d Deadline,
    events: u32,
}

impl Budget<'_> {
    #[inline]
    fn exhausted(&mut self) -> bool {
        self.events = self.events.wrapping_add(1);
        self.events.is_multiple_of(CHECK_EVERY) && self.deadline.check()
    }
}

/// How a walk ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    /// Left the bounding box through face `face` (bit numbering of the face masks: 0 −z, 1 +z, …).
    Escaped {
        face: usize,
    },
    Absorbed,
    /// Stopped by the deadline; the sample is not scored.
    OutOfTime,
}

/// Event counts of one or many walks.
#[derive(Debug, Default, Clone, Copy)]
pub struct WalkStats {
    pub real_collisions: u64,
    pub null_collisions: u64,
    pub interface_hits: u64,
    pub voxel_steps: u64,
    /// Most collisions (real and null) of any one path.
    pub longest_path: u64,
}

impl WalkStats {
    pub fn add(&mut self, other: &WalkStats) {
        self.real_collisions += other.real_collisions;
        self.null_collisions += other.null_collisions;
        self.interface_hits += other.interface_hits;
        self.voxel_steps += other.voxel_steps;
        self.longest_path = self.longest_path.max(other.longest_path);
    }
}

/// A walker's state: position (mm, z y x, from the bounding box's corner), unit direction and its
/// reciprocal, and the voxel it is in (kept as integers so that faces are crossed exactly once).
struct Walker {
    p: [f64; 3],
    d: [f64; 3],
    inv_d: [f64; 3],
    v: [i64; 3],
}

impl Walker {
    fn set_direction(&mut self, d: [f64; 3]) {
        self.d = d;
        self.inv_d = d.map(|c| 1.0 / c);
    }

    /// Distance to the boundary of the box `[lo, hi)` (mm), and the axis and side of the exit.
    #[inline]
    fn exit(&self, lo: [f64; 3], hi: [f64; 3]) -> (f64, usize, bool) {
        let mut best = (f64::INFINITY, 0usize, true);
        for a in 0..3 {
            if self.d[a] == 0.0 {
                continue;
            }
            let positive = self.d[a] > 0.0;
            let t = ((if positive { hi[a] } else { lo[a] }) - self.p[a]) * self.inv_d[a];
            if t < best.0 {
                best = (t.max(0.0), a, positive);
            }
        }
        best
    }

    #[inline]
    fn advance(&mut self, t: f64) {
        self.p = std::array::from_fn(|a| self.p[a] + t * self.d[a]);
    }
}

#[inline]
fn exp1(rng: &mut Pcg32) -> f64 {
    // 1 − u lies in (0, 1], so the logarithm is finite.
    -(1.0 - rng.uniform()).ln()
}

/// Traces one path starting at `p` inside voxel `v`, heading `d` (already refracted inward),
/// until it escapes, is absorbed or finds `deadline` passed.
pub fn walk(
    medium: &Medium,
    v: [i64; 3],
    p: [f64; 3],
    d: [f64; 3],
    rng: &mut Pcg32,
    stats: &mut WalkStats,
    deadline: &Deadline,
) -> Fate {
    let before = stats.real_collisions + stats.null_collisions;
    let mut budget = Budget { deadline, events: 0 };
    let fate = walk_events(medium, v, p, d, rng, stats, &mut budget);
    stats.longest_path = stats.longest_path.max(stats.real_collisions + stats.null_collisions - before);
    fate
}

/// How a delta-tracked box was left.
enum Tracked {
    Exit(usize, bool),
    Absorbed,
    OutOfTime,
}

/// What a real collision did.
enum Collision {
    Scattered,
    Absorbed,
}

/// At a real collision in voxel label `label`: absorb with probability 1 − albedo, else scatter.
#[inline]
fn collide(medium: &Medium, w: &mut Walker, label: u8, rng: &mut Pcg32) -> Collision {
    if rng.uniform() >= medium.albedo[label as usize] {
        return Collision::Absorbed;
    }
    let cos = sample_hg_cos(medium.anisotropy[label as usize], rng.uniform());
    w.set_direction(rotate_about(w.d, cos, sample_azimuth(rng)));
    Collision::Scattered
}

fn walk_events(
    medium: &Medium,
    v: [i64; 3],
    p: [f64; 3],
    d: [f64; 3],
    rng: &mut Pcg32,
    stats: &mut WalkStats,
    budget: &mut Budget,
) -> Fate {
    let mut w = Walker { p, d, inv_d: [0.0; 3], v };
    w.set_direction(d);
    let h = medium.voxel_mm;
    let mut tau = exp1(rng);
    loop {
        if budget.exhausted() {
            return Fate::OutOfTime;
        }
        let (pure, majorant) = medium.supervoxel_info(medium.supervoxel(w.v));
        let clearance = if pure { 0 } else { medium.clearance(w.v) as i64 };
        let (axis, positive) = if pure || clearance > 0 {
            // Delta tracking inside a box without refractive faces: the super-voxel (air: majorant
            // 0, straight across) or the voxel's clearance box.
            let (lo_v, hi_v, majorant) = if pure {
                let (lo_v, hi_v) = medium.supervoxel_range(w.v);
                (lo_v, hi_v, majorant)
            } else {
                let lo_v: [i64; 3] = std::array::from_fn(|a| w.v[a] - clearance);
                let hi_v: [i64; 3] = std::array::from_fn(|a| w.v[a] + clearance + 1);
                (lo_v, hi_v, medium.material_majorant)
            };
            match delta_track(medium, &mut w, lo_v, hi_v, majorant, &mut tau, rng, stats, budget) {
                Tracked::Exit(axis, positive) => (axis, positive),
                Tracked::Absorbed => return Fate::Absorbed,
                Tracked::OutOfTime => return Fate::OutOfTime,
            }
        } else {
            // One voxel at a time, with its exact σt; collisions stay inside the voxel.
            let label = medium.label(w.v);
            let sigma_t = if medium.is_material[label as usize] { medium.sigma_t[label as usize] } else { 0.0 };
            let lo: [f64; 3] = std::array::from_fn(|a| w.v[a] as f64 * h[a]);
            let hi: [f64; 3] = std::array::from_fn(|a| (w.v[a] + 1) as f64 * h[a]);
            stats.voxel_steps += 1;
            loop {
                let (t_exit, axis, positive) = w.exit(lo, hi);
                if !(sigma_t > 0.0 && tau < sigma_t * t_exit) {
                    tau -= sigma_t * t_exit;
                    w.advance(t_exit);
                    break (axis, positive);
                }
                w.advance(tau / sigma_t);
                stats.real_collisions += 1;
                tau = exp1(rng);
                if let Collision::Absorbed = collide(medium, &mut w, label, rng) {
                    return Fate::Absorbed;
                }
                if budget.exhausted() {
                    return Fate::OutOfTime;
                }
            }
        };
        if let Some(fate) = cross_face(medium, &mut w, axis, positive, rng, stats) {
            return fate;
        }
    }
}

/// Delta tracking inside the voxel box `lo_v..hi_v`, which holds no refractive face, against
/// `majorant` (≥ every σt inside). Collisions stay inside; returns the exit face with the walker on
/// the box's boundary and in the box's voxel there, or how the path ended inside.
#[allow(clippy::too_many_arguments)]
#[inline]
fn delta_track(
    medium: &Medium,
    w: &mut Walker,
    lo_v: [i64; 3],
    hi_v: [i64; 3],
    majorant: f64,
    tau: &mut f64,
    rng: &mut Pcg32,
    stats: &mut WalkStats,
    budget: &mut Budget,
) -> Tracked {
    let h = medium.voxel_mm;
    let lo: [f64; 3] = std::array::from_fn(|a| lo_v[a] as f64 * h[a]);
    let hi: [f64; 3] = std::array::from_fn(|a| hi_v[a] as f64 * h[a]);
    let cell_at = |p: [f64; 3]| -> [i64; 3] {
        std::array::from_fn(|a| medium.voxel_coordinate(p[a], a).clamp(lo_v[a], hi_v[a] - 1))
    };
    loop {
        let (t_exit, axis, positive) = w.exit(lo, hi);
        if !(majorant > 0.0 && *tau < majorant * t_exit) {
            *tau -= majorant * t_exit;
            w.advance(t_exit);
            let mut last = cell_at(w.p);
            last[axis] = if positive { hi_v[axis] - 1 } else { lo_v[axis] };
            w.v = last;
            return Tracked::Exit(axis, positive);
        }
        if budget.exhausted() {
            return Tracked::OutOfTime;
        }
        w.advance(*tau / majorant);
        let cell = cell_at(w.p);
        let here = medium.label(cell);
        *tau = exp1(rng);
        if rng.uniform() * majorant >= medium.sigma_t[here as usize] {
            stats.null_collisions += 1;
            continue;
        }
        stats.real_collisions += 1;
        w.v = cell;
        if let Collision::Absorbed = collide(medium, w, here, rng) {
            return Tracked::Absorbed;
        }
    }
}

/// Moves the walker across the face of its voxel on `axis`, with Fresnel reflection or
/// refraction where the refractive index changes. Returns the fate if the path left the box.
#[inline]
fn cross_face(
    medium: &Medium,
    w: &mut Walker,
    axis: usize,
    positive: bool,
    rng: &mut Pcg32,
    stats: &mut WalkStats,
) -> Option<Fate> {
    let from_material = medium.is_material[medium.label(w.v) as usize];
    let mut next = w.v;
    next[axis] += if positive { 1 } else { -1 };
    let inside = medium.inside(next);
    let to_material = inside && medium.is_material[medium.label(next) as usize];
    let (n_i, n_t) = (medium.index_of(from_material), medium.index_of(to_material));
    if n_i != n_t {
        stats.interface_hits += 1;
        let cos_i = w.d[axis].abs();
        let (f, cos_t) = fresnel(cos_i, n_i, n_t);
        if f >= 1.0 || rng.uniform() < f {
            let mut d = w.d;
            d[axis] = -d[axis];
            w.set_direction(d);
            return None;
        }
        w.set_direction(refract_at_axis_face(w.d, axis, n_i / n_t, cos_t, w.d[axis]));
    }
    if !inside {
        return Some(Fate::Escaped { face: 2 * axis + positive as usize });
    }
    w.v = next;
    None
}
