//! The relaxed problem: fractions → expected coefficients → box stencils → m34 → CIELAB loss,
//! with its exact gradient, and the Adam descent over softmax logits.

use super::field::{FIELD_VALUES, FieldAdjoint, FieldStencils, field_of};
use super::{INKS, Layout, discretize};
use crate::materials::{CHANNELS, Materials};
use crate::metrics::color::{delta_e2000, linear_rgb_to_lab, linear_rgb_to_lab_jacobian};
use crate::nn::adam::Adam;
use crate::rpnn::M34;
use crate::stencil::{VALUES_PER_VOXEL, compute_stencils};
use crate::volume::Volume;
use rayon::prelude::*;

/// Surface voxels whose stencils are held at once (35 kB each, and as much again for their
/// gradients: 72 MB a block).
const BLOCK: usize = 1024;

/// The fixed part of the problem: the network, the layout, the field of the voxels that do not
/// change, each material's coefficients and the target in CIELAB.
pub struct Problem<'a> {
    model: &'a M34,
    layout: &'a Layout,
    volume: &'a Volume,
    /// (σs, σa) per channel of every label.
    labels: Vec<[f64; FIELD_VALUES]>,
    /// The field of every voxel with the variables' entries at 0.
    base: Vec<[f64; FIELD_VALUES]>,
    /// (σs, σa) per channel of each of [`INKS`].
    inks: [[f64; FIELD_VALUES]; INKS.len()],
    target: Vec<[f64; CHANNELS]>,
    target_lab: Vec<[f64; 3]>,
}

/// The loss at one point, the predicted appearance and, if asked for, the gradient.
pub struct Evaluation {
    /// Mean over the target voxels of |Lab(prediction) − Lab(target)|² (ΔE76²).
    pub loss: f64,
    /// Mean ΔE2000 of the prediction against the target.
    pub de2000: f64,
    /// Predicted linear RGB per target voxel.
    pub appearance: Vec<[f32; CHANNELS]>,
    /// ∂loss/∂fractions per variable (empty unless asked for).
    pub gradient: Vec<[f64; INKS.len()]>,
}

impl<'a> Problem<'a> {
    /// Bytes the descent holds for a volume of `shape`: the fixed field, the current field, its
    /// summed-area table and the adjoint's difference array, [`FIELD_VALUES`] f64 per voxel each.
    pub fn bytes_needed(shape: [usize; 3]) -> u128 {
        let corners: u128 = shape.iter().map(|&n| n as u128 + 1).product();
        4 * corners * (FIELD_VALUES * std::mem::size_of::<f64>()) as u128
    }

    /// `volume`'s labels must all be in `materials`; `target` is linear RGB per position.
    pub fn new(
        volume: &'a Volume,
        materials: &Materials,
        model: &'a M34,
        layout: &'a Layout,
        target: Vec<[f64; CHANNELS]>,
    ) -> Problem<'a> {
        assert_eq!(target.len(), layout.positions.len(), "problem: one target per position");
        let labels: Vec<[f64; FIELD_VALUES]> = (0..=255u8).map(|l| field_of(materials, l)).collect();
        let mut base: Vec<[f64; FIELD_VALUES]> = volume.labels.par_iter().map(|&l| labels[l as usize]).collect();
        for &v in &layout.variables {
            base[v] = [0.0; FIELD_VALUES];
        }
        let inks = INKS.map(|ink| field_of(materials, ink));
        let target_lab = target.iter().map(|&t| linear_rgb_to_lab(t)).collect();
        Problem { model, layout, volume, labels, base, inks, target, target_lab }
    }

    pub fn target(&self) -> &[[f64; CHANNELS]] {
        &self.target
    }

    /// The field with each variable at the expected coefficients of its fractions.
    fn field(&self, fractions: &[[f64; INKS.len()]]) -> Vec<[f64; FIELD_VALUES]> {
        let mut field = self.base.clone();
        for (&v, p) in self.layout.variables.iter().zip(fractions) {
            field[v] = std::array::from_fn(|i| (0..INKS.len()).map(|m| p[m] * self.inks[m][i]).sum());
        }
        field
    }

    /// The field of the print that [`discretize`] makes of `fractions`.
    fn discrete_field(&self, fractions: &[[f64; INKS.len()]]) -> Vec<[f64; FIELD_VALUES]> {
        let print = discretize(self.volume, self.layout, fractions);
        let mut field = self.base.clone();
        for &v in &self.layout.variables {
            field[v] = self.labels[print.labels[v] as usize];
        }
        field
    }

    /// The loss and prediction at `fractions` (one vector per variable, in [`INKS`] order), and
    /// the gradient with respect to them if `gradient`, under `relaxation`.
    pub fn evaluate(&self, fractions: &[[f64; INKS.len()]], relaxation: Relaxation, gradient: bool) -> Evaluation {
        assert_eq!(fractions.len(), self.layout.variables.len(), "problem: one fraction vector per variable");
        let field = match relaxation {
            Relaxation::Continuous => self.field(fractions),
            Relaxation::StraightThrough => self.discrete_field(fractions),
        };
        self.evaluate_field(&field, gradient)
    }

    /// The prediction for a discrete volume of the same shape (the print as it will be made),
    /// through the same stencils: Config A's, up to f64 rounding.
    pub fn predict_volume(&self, volume: &Volume) -> Evaluation {
        self.evaluate_print(volume, false)
    }

    /// [`Problem::predict_volume`], and if `gradient` the gradient with respect to each
    /// variable's fractions at the print (one-hot at its material): ∂loss/∂p_m − ∂loss/∂p_c is
    /// the first-order change of the loss when the voxel's material c becomes m.
    pub fn evaluate_print(&self, volume: &Volume, gradient: bool) -> Evaluation {
        assert_eq!(volume.shape, self.volume.shape, "problem: the print's shape differs");
        let field: Vec<[f64; FIELD_VALUES]> = volume.labels.par_iter().map(|&l| self.labels[l as usize]).collect();
        self.evaluate_field(&field, gradient)
    }

    fn evaluate_field(&self, field: &[[f64; FIELD_VALUES]], gradient: bool) -> Evaluation {
        let (loss, appearance, field_gradient) = self.predict_field(field, gradient);
        let gradient = match field_gradient {
            Some(g) => self
                .layout
                .variables
                .par_iter()
                .map(|&v| std::array::from_fn(|m| (0..FIELD_VALUES).map(|i| g[v][i] * self.inks[m][i]).sum()))
                .collect(),
            None => Vec::new(),
        };
        let de2000 = self.mean_de2000(&appearance);
        Evaluation { loss, de2000, appearance, gradient }
    }

    pub fn layout(&self) -> &Layout {
        self.layout
    }

    /// The loss term of one position: |Lab(`rgb`) − Lab(target)|² (ΔE76²); the loss is their mean.
    pub fn position_loss(&self, position: usize, rgb: [f32; CHANNELS]) -> f64 {
        let lab = linear_rgb_to_lab(rgb.map(f64::from));
        let t = self.target_lab[position];
        (0..3).map(|l| (lab[l] - t[l]).powi(2)).sum()
    }

    fn mean_de2000(&self, appearance: &[[f32; CHANNELS]]) -> f64 {
        let sum: f64 = appearance
            .par_iter()
            .zip(&self.target_lab)
            .map(|(a, &t)| delta_e2000(linear_rgb_to_lab(a.map(|v| v as f64)), t))
            .sum();
        sum / appearance.len() as f64
    }

    /// The loss and prediction of `field`, and ∂loss/∂field of every voxel if `gradient`.
    #[allow(clippy::type_complexity)]
    fn predict_field(
        &self,
        field: &[[f64; FIELD_VALUES]],
        gradient: bool,
    ) -> (f64, Vec<[f32; CHANNELS]>, Option<Vec<[f64; FIELD_VALUES]>>) {
        let shape = self.layout.shape;
        let stencils = FieldStencils::new(shape, field);
        let n = self.layout.positions.len();
        let mut adjoint = gradient.then(|| FieldAdjoint::new(shape));
        let mut appearance = vec![[0f32; CHANNELS]; n];
        let mut loss = 0.0;
        let scale = 1.0 / n as f64;
        for (b, centres) in self.layout.positions.chunks(BLOCK).enumerate() {
            let first = b * BLOCK;
            let x = compute_stencils(centres, &stencils);
            let mut y = vec![0f32; centres.len() * CHANNELS];
            match adjoint.as_mut() {
                Some(adjoint) => {
                    let mut dx = vec![0f32; centres.len() * VALUES_PER_VOXEL];
                    loss += self.model.predict_with_input_gradient(&x, CHANNELS, &mut y, &mut dx, &|group, y, dy| {
                        let mut sum = 0.0;
                        for (g, (y, dy)) in y.chunks_exact(CHANNELS).zip(dy.chunks_exact_mut(CHANNELS)).enumerate() {
                            let rgb = [y[0] as f64, y[1] as f64, y[2] as f64];
                            let (lab, j) = linear_rgb_to_lab_jacobian(rgb);
                            let t = self.target_lab[first + group + g];
                            let e: [f64; 3] = std::array::from_fn(|l| lab[l] - t[l]);
                            sum += e.iter().map(|v| v * v).sum::<f64>();
                            for c in 0..CHANNELS {
                                dy[c] = (2.0 * scale * (0..3).map(|l| e[l] * j[l][c]).sum::<f64>()) as f32;
                            }
                        }
                        sum
                    });
                    adjoint.add(centres, &dx);
                }
                None => {
                    self.model.predict_into(&x, &mut y);
                    loss += y
                        .chunks_exact(CHANNELS)
                        .enumerate()
                        .map(|(g, y)| self.position_loss(first + g, [y[0], y[1], y[2]]))
                        .sum::<f64>();
                }
            }
            for (a, y) in appearance[first..].iter_mut().zip(y.chunks_exact(CHANNELS)) {
                *a = [y[0], y[1], y[2]];
            }
        }
        (loss * scale, appearance, adjoint.map(FieldAdjoint::finish))
    }
}

/// Softmax of each row of logits, in f64.
pub fn softmax(logits: &[f32]) -> Vec<[f64; INKS.len()]> {
    logits
        .par_chunks_exact(INKS.len())
        .map(|row| {
            let top = row.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64;
            // Shifted by the largest logit, so the exponentials neither overflow nor all underflow.
            let e: [f64; INKS.len()] = std::array::from_fn(|m| (row[m] as f64 - top).exp());
            let sum: f64 = e.iter().sum();
            e.map(|v| v / sum)
        })
        .collect()
}

/// The gradient with respect to the logits from the gradient `gradient` with respect to their
/// softmax `fractions`: ∂/∂θ_m = p_m (g_m − Σ_k p_k g_k).
pub fn softmax_backward(fractions: &[[f64; INKS.len()]], gradient: &[[f64; INKS.len()]]) -> Vec<f32> {
    fractions
        .par_iter()
        .zip(gradient)
        .flat_map_iter(|(p, g)| {
            let mean: f64 = (0..INKS.len()).map(|k| p[k] * g[k]).sum();
            (0..INKS.len()).map(move |m| (p[m] * (g[m] - mean)) as f32)
        })
        .collect()
}

/// Logits whose softmax is `fractions`, with every material given at least `floor` so that the
/// descent can bring in one the start lacks.
pub fn logits_of(fractions: &[[f64; INKS.len()]], floor: f64) -> Vec<f32> {
    fractions.iter().flat_map(|p| p.map(|v| (v.max(0.0) + floor).ln() as f32)).collect()
}

/// Where the loss and its gradient are evaluated during the descent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Relaxation {
    /// At the fractions themselves: every variable voxel a mixture. m34 never saw mixed voxels
    /// in training, and the optimum it finds there loses much of its gain when made discrete.
    Continuous,
    /// At the print that the fractions discretise to (the loss of a real print), with the
    /// gradient of the mixture passed straight through to the fractions: the error diffusion
    /// keeps each region's mean fractions, so it moves the print as the mixture would move.
    StraightThrough,
}

impl Relaxation {
    pub fn name(self) -> &'static str {
        match self {
            Relaxation::Continuous => "continuous",
            Relaxation::StraightThrough => "straight-through",
        }
    }
}

/// The descent's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub iterations: usize,
    /// Adam's rate on the logits.
    pub learning_rate: f64,
    /// How many of the last iterations are [`Relaxation::StraightThrough`]; the ones before are
    /// [`Relaxation::Continuous`]: the continuous descent moves fast, and the straight-through
    /// end corrects what discretising its optimum would lose.
    pub straight_through: usize,
}

impl Settings {
    /// The relaxation of iteration `i` (0 ..= iterations).
    pub fn relaxation(&self, i: usize) -> Relaxation {
        if i + self.straight_through.min(self.iterations + 1) > self.iterations {
            Relaxation::StraightThrough
        } else {
            Relaxation::Continuous
        }
    }
}

/// Adam on the softmax logits from `start` for `settings.iterations` steps; `on_iteration(i,
/// relaxation, evaluation)` sees each point's evaluation (the gradient included). Returns the
/// fractions with the lowest loss seen under the last iteration's relaxation (with a
/// straight-through end, the best print), and its evaluation without the gradient.
pub fn optimize(
    problem: &Problem,
    start: &[[f64; INKS.len()]],
    settings: Settings,
    mut on_iteration: impl FnMut(usize, Relaxation, &Evaluation),
) -> (Vec<[f64; INKS.len()]>, Evaluation) {
    let judged_by = settings.relaxation(settings.iterations);
    let mut logits = logits_of(start, 0.01);
    let mut adam = Adam::new(logits.len(), settings.learning_rate);
    let mut best: Option<(Vec<[f64; INKS.len()]>, Evaluation)> = None;
    for i in 0..=settings.iterations {
        let fractions = softmax(&logits);
        // The last point is only evaluated: no step follows it.
        let last = i == settings.iterations;
        let relaxation = settings.relaxation(i);
        let evaluation = problem.evaluate(&fractions, relaxation, !last);
        on_iteration(i, relaxation, &evaluation);
        if !last {
            adam.step(&mut logits, &softmax_backward(&fractions, &evaluation.gradient));
        }
        if relaxation == judged_by && best.as_ref().is_none_or(|(_, b)| evaluation.loss < b.loss) {
            best = Some((fractions, Evaluation { gradient: Vec::new(), ..evaluation }));
        }
    }
    best.expect("at least one evaluation")
}
