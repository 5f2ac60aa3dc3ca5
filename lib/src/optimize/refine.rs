//! Discrete refinement of a print, guided by the gradient (docs/optimize.md §3): after the
//! continuous descent has been made discrete, swap single voxels' materials where m34 says the
//! print gets closer to the target, judged on the print itself rather than on mixtures m34 never
//! saw.
//!
//! Each round:
//! 1. at the current print, the gradient with respect to one-hot fractions gives every variable
//!    voxel's first-order loss change for each other material (∂L/∂p_m − ∂L/∂p_c);
//! 2. every column proposes its single most promising swap (leaving out those refused before),
//!    and the `share` of columns whose proposals promise most make them at once;
//! 3. m34 predicts that candidate (forward only); a swap is kept where the loss summed over the
//!    face's voxels within [`LOCAL_MM`] of its column fell, so that a round keeps the swaps that
//!    helped where they are and drops the rest (the first order is only a guide: a surface
//!    voxel's own material is a step, not a small change, in its finest stencil cells);
//! 4. the print with the kept swaps is evaluated with its gradient. If its loss is lower than
//!    the current print's it becomes the current print; if not, the round is undone and the next
//!    one makes half as many swaps.
//!
//! The loss never rises: the result is the best print evaluated.

use super::{INKS, Problem};
use crate::volume::Volume;
use rayon::prelude::*;

/// Radius on the face within which a swap's effect on the loss is summed, mm: about the reach of
/// scattering in these materials.
pub const LOCAL_MM: f64 = 0.1;

/// The refinement's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineSettings {
    pub rounds: usize,
    /// The share of columns with a promising swap that make it in the first round (0, 1].
    pub first_share: f64,
}

impl Default for RefineSettings {
    fn default() -> Self {
        RefineSettings { rounds: 0, first_share: 0.5 }
    }
}

/// What one round did.
#[derive(Debug, Clone, PartialEq)]
pub struct Round {
    pub round: usize,
    /// Swaps proposed, and kept after the local test.
    pub proposed: usize,
    pub kept: usize,
    /// Whether the print with the kept swaps lowered the loss (and became the current print).
    pub accepted: bool,
    /// Loss and mean ΔE2000 of the current print after the round.
    pub loss: f64,
    pub de2000: f64,
}

/// Refines `print` (whose variables each hold one of [`INKS`]) for `settings.rounds` rounds;
/// `on_round` sees the start as round 0, then each round. Returns the best print and its
/// evaluation (without the gradient).
pub fn refine(
    problem: &Problem,
    print: Volume,
    settings: RefineSettings,
    mut on_round: impl FnMut(&Round),
) -> (Volume, super::Evaluation) {
    let layout = problem.layout();
    let mut current = print;
    let mut evaluation = problem.evaluate_print(&current, settings.rounds > 0);
    let mut share = settings.first_share.clamp(f64::MIN_POSITIVE, 1.0);
    let neighbours = Neighbourhoods::new(problem, current.voxel_size_zyx());
    // Per variable, a bit per ink: swaps the local test refused, not proposed again until the
    // voxel changes (the gradient would propose most of them again).
    let mut refused = vec![0u8; layout.variables.len()];
    // The current print's loss per position, against which a candidate's is measured.
    let mut losses = position_losses(problem, &evaluation.appearance);
    on_round(&Round {
        round: 0,
        proposed: 0,
        kept: 0,
        accepted: true,
        loss: evaluation.loss,
        de2000: evaluation.de2000,
    });
    for round in 1..=settings.rounds {
        let swaps = proposals(problem, &current, &evaluation.gradient, &refused, share);
        if swaps.is_empty() {
            break;
        }
        let tried = problem.evaluate_print(&with_swaps(problem, &current, &swaps), false);
        let change: Vec<f64> =
            position_losses(problem, &tried.appearance).iter().zip(&losses).map(|(a, b)| a - b).collect();
        let (kept, dropped): (Vec<&Swap>, Vec<&Swap>) =
            swaps.iter().partition(|s| neighbours.sum(layout.column[s.variable] as usize, &change) < 0.0);
        for s in dropped {
            refused[s.variable] |= 1 << s.ink;
        }
        let accepted = !kept.is_empty() && {
            let next = with_swaps(problem, &current, kept.iter().copied());
            // The last round's gradient would not be used.
            let next_evaluation = problem.evaluate_print(&next, round < settings.rounds);
            let better = next_evaluation.loss < evaluation.loss;
            if better {
                for s in &kept {
                    refused[s.variable] = 0;
                }
                current = next;
                losses = position_losses(problem, &next_evaluation.appearance);
                evaluation = next_evaluation;
            }
            better
        };
        share = if accepted { (share * 1.25).min(1.0) } else { share * 0.5 };
        on_round(&Round {
            round,
            proposed: swaps.len(),
            kept: kept.len(),
            accepted,
            loss: evaluation.loss,
            de2000: evaluation.de2000,
        });
    }
    evaluation.gradient = Vec::new();
    (current, evaluation)
}

/// One voxel's change of material: `variable` indexes the layout's variables, `ink` [`INKS`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Swap {
    variable: usize,
    ink: usize,
    /// The first-order change of the loss.
    change: f64,
}

/// Each column's most promising swap (the most negative first-order change) among those not
/// `refused`, then the `share` of them that promise most (ties broken by variable, so a round is
/// the same on any machine).
fn proposals(
    problem: &Problem,
    print: &Volume,
    gradient: &[[f64; INKS.len()]],
    refused: &[u8],
    share: f64,
) -> Vec<Swap> {
    let layout = problem.layout();
    let mut best: Vec<Option<Swap>> = vec![None; layout.positions.len()];
    for (variable, (&v, g)) in layout.variables.iter().zip(gradient).enumerate() {
        let Some(c) = INKS.iter().position(|&ink| ink == print.labels[v]) else {
            continue;
        };
        for ink in (0..INKS.len()).filter(|&m| m != c && refused[variable] & (1 << m) == 0) {
            let change = g[ink] - g[c];
            let column = &mut best[layout.column[variable] as usize];
            if change < 0.0 && column.is_none_or(|b| change < b.change) {
                *column = Some(Swap { variable, ink, change });
            }
        }
    }
    let mut swaps: Vec<Swap> = best.into_iter().flatten().collect();
    swaps.sort_by(|a, b| a.change.total_cmp(&b.change).then(a.variable.cmp(&b.variable)));
    let take = ((swaps.len() as f64 * share).ceil() as usize).min(swaps.len());
    swaps.truncate(take);
    swaps
}

/// `print` with `swaps` made.
fn with_swaps<'a>(problem: &Problem, print: &Volume, swaps: impl IntoIterator<Item = &'a Swap>) -> Volume {
    let mut out = print.clone();
    for s in swaps {
        out.labels[problem.layout().variables[s.variable]] = INKS[s.ink];
    }
    out
}

/// Each position's term of the loss ([`Problem::position_loss`]).
fn position_losses(problem: &Problem, appearance: &[[f32; 3]]) -> Vec<f64> {
    appearance.par_iter().enumerate().map(|(p, &a)| problem.position_loss(p, a)).collect()
}

/// For every position of the face, the positions within [`LOCAL_MM`] of it on the face.
struct Neighbourhoods {
    /// Position index at each (column, row) of the face's pixel grid, or `usize::MAX`.
    grid: Vec<usize>,
    width: usize,
    height: usize,
    pixels: Vec<(usize, usize)>,
    reach: (usize, usize),
}

impl Neighbourhoods {
    fn new(problem: &Problem, voxel_mm_zyx: [f64; 3]) -> Neighbourhoods {
        let layout = problem.layout();
        let pixels = layout.pixels();
        let width = pixels.iter().map(|p| p.0).max().unwrap_or(0) + 1;
        let height = pixels.iter().map(|p| p.1).max().unwrap_or(0) + 1;
        let mut grid = vec![usize::MAX; width * height];
        for (i, &(c, r)) in pixels.iter().enumerate() {
            grid[r * width + c] = i;
        }
        let (dc, dr) = super::face_pixel_mm(layout.face, voxel_mm_zyx);
        let reach = ((LOCAL_MM / dc).round() as usize, (LOCAL_MM / dr).round() as usize);
        Neighbourhoods { grid, width, height, pixels, reach }
    }

    /// The sum of `values` (one per position) over the neighbourhood of `position`.
    fn sum(&self, position: usize, values: &[f64]) -> f64 {
        let (c, r) = self.pixels[position];
        let (c0, c1) = (c.saturating_sub(self.reach.0), (c + self.reach.0).min(self.width - 1));
        let (r0, r1) = (r.saturating_sub(self.reach.1), (r + self.reach.1).min(self.height - 1));
        (r0..=r1)
            .flat_map(|r| (c0..=c1).map(move |c| (r, c)))
            .filter_map(|(r, c)| values.get(self.grid[r * self.width + c]))
            .sum()
    }
}
