//! The appearance network m34 of Rittig et al. 2021 (`3d_radial_symmetry_4_level_shared`,
//! docs/rpnn.md §3), its forward and backward passes, and its model folder.
//!
//! One evaluation maps one colour channel's stencil, 9 levels × (9 × 3 × 6 cells) × (σs, σa) =
//! 2,916 floats in the stencil file's (level, z, y, x, c) order, to one non-negative scalar; the same
//! network serves R, G and B (three evaluations per surface voxel). Per level l (k = 2^l, finest
//! first):
//!
//! 1. the level slice is multiplied by k/128 (both channels);
//! 2. it is split into 8 octants of (5, 2, 3, 2) = 60 values: per axis the low half is indices
//!    0…H−1 and the high half D−1 down to floor(D/2) (mirrored, outer edge to centre), so the centre
//!    planes z = 4 and y = 1 belong to both halves; octant j = 4·zh + 2·yh + xh, flattened (z, y, x, c);
//! 3. a shared encoder E(v) = ReLU(ReLU(v·W1 + b1)·W2 + b2) maps each octant to 60 values, giving
//!    u_l (480, octant-major);
//! 4. the shared residual level block: a_l = ReLU(u_l·A + h_{l−1}·P + p),
//!    h_l = ReLU(a_l·Q + q + h_{l−1}), from h_{−1} = 0.
//!
//! Then h_8 is cut into 8 chunks of 60, each decoded by the shared
//! D(c) = ReLU(ReLU(ReLU(c·D1 + d1)·D2 + d2)·D3 + d3), and the 8 outputs are summed. 706,861
//! parameters. The dense layers are the shared engine [`crate::nn::Dense`] (kernels (in, out), as
//! Keras stores them); a batch is evaluated as matrix products, batches in parallel with rayon.

pub mod checkpoint;
pub mod dataset;
mod model_dir;
pub mod train;

pub use model_dir::{CONFIG_FILE, ModelConfig, WEIGHTS_FILE, load_model, save_model};

use crate::nn::amx::{self, Aligned, GatherTable, PackedBf16, matmul_bf16};
use crate::nn::{Dense, bias_relu, bias_residual_relu, column_sums, relu_backward};
use crate::rng::Pcg32;
use crate::stencil::{CELLS, PATCH, VALUES_PER_CELL, VALUES_PER_CHANNEL};
use crate::{Error, Result};
use rayon::prelude::*;

/// Stencil levels (the pyramid's).
pub use crate::filters::pyramid::LEVELS;
/// Floats per level: 9 × 3 × 6 cells × (σs, σa) = 324.
pub const LEVEL_VALUES: usize = CELLS * VALUES_PER_CELL;
/// Floats per evaluation (one voxel and colour channel): 2,916.
pub const INPUTS: usize = VALUES_PER_CHANNEL;
/// Octants per level and floats per octant.
pub const OCTANTS: usize = 8;
pub const OCTANT: usize = 60;
/// The level state: 8 × 60.
pub const STATE: usize = OCTANTS * OCTANT;
/// Parameters of m34 (docs/rpnn.md §3.7).
pub const PARAMETERS: usize = 706_861;
/// TruncatedNormal SD of the reference's kernel initialiser.
pub const INIT_SD: f64 = 0.006;
/// The tensor names of the weight file, in the reference's `get_weights()` order (docs/rpnn.md §4.2).
pub const TENSOR_NAMES: [&str; 15] =
    ["W1", "b1", "W2", "b2", "A", "P", "p", "Q", "q", "D1", "d1", "D2", "d2", "D3", "d3"];
/// Evaluations per batch handed to one worker.
pub const BATCH: usize = 256;

/// Input multiplier of level l: k/128 = 2^l/128.
pub fn level_multiplier(level: usize) -> f32 {
    (1u32 << level) as f32 / 128.0
}

/// `table[j][e]`: index inside a level slice (z, y, x, c of 9 × 3 × 6 × 2) of element e of octant j.
pub fn octant_table() -> [[usize; OCTANT]; OCTANTS] {
    // Per axis the low half and the mirrored high half (docs/rpnn.md §3.2).
    fn half(d: usize, high: bool) -> Vec<usize> {
        if high { (d / 2..d).rev().collect() } else { (0..d.div_ceil(2)).collect() }
    }
    let mut table = [[0; OCTANT]; OCTANTS];
    for (j, row) in table.iter_mut().enumerate() {
        let (zs, ys, xs) = (half(PATCH[0], j & 4 != 0), half(PATCH[1], j & 2 != 0), half(PATCH[2], j & 1 != 0));
        let mut e = 0;
        for &z in &zs {
            for &y in &ys {
                for &x in &xs {
                    for c in 0..VALUES_PER_CELL {
                        row[e] = ((z * PATCH[1] + y) * PATCH[2] + x) * VALUES_PER_CELL + c;
                        e += 1;
                    }
                }
            }
        }
        assert_eq!(e, OCTANT);
    }
    table
}

/// The m34 network: every weight, in the reference's names.
#[derive(Clone, Debug, PartialEq)]
pub struct M34 {
    /// Octant encoder: W1/b1, W2/b2 (60 → 60 → 60).
    pub w1: Dense,
    pub w2: Dense,
    /// Level block: A (480 → 480, no bias), P/p and Q/q (480 → 480).
    pub a: Dense,
    pub p: Dense,
    pub q: Dense,
    /// Octant decoder: D1/d1, D2/d2 (60 → 60), D3/d3 (60 → 1).
    pub d1: Dense,
    pub d2: Dense,
    pub d3: Dense,
}

impl M34 {
    /// All weights zero (also the gradient accumulator of [`Self::backward`]).
    pub fn zeros() -> Self {
        M34 {
            w1: Dense::new(OCTANT, OCTANT, true),
            w2: Dense::new(OCTANT, OCTANT, true),
            a: Dense::new(STATE, STATE, false),
            p: Dense::new(STATE, STATE, true),
            q: Dense::new(STATE, STATE, true),
            d1: Dense::new(OCTANT, OCTANT, true),
            d2: Dense::new(OCTANT, OCTANT, true),
            d3: Dense::new(OCTANT, 1, true),
        }
    }

    /// The reference initialisation: kernels TruncatedNormal(0, 0.006) cut at ±2σ (TF's
    /// truncated_normal), biases zero; each kernel from its own seeded stream.
    pub fn init(seed: u64) -> Self {
        let mut model = Self::zeros();
        for (i, layer) in model.layers_mut().into_iter().enumerate() {
            let mut rng = Pcg32::keyed(seed, [0x52504E4E, i as u64, 0]);
            for w in &mut layer.weight {
                *w = truncated_normal(&mut rng, INIT_SD) as f32;
            }
        }
        model
    }

    pub fn layers(&self) -> [&Dense; 8] {
        [&self.w1, &self.w2, &self.a, &self.p, &self.q, &self.d1, &self.d2, &self.d3]
    }

    pub fn layers_mut(&mut self) -> [&mut Dense; 8] {
        [&mut self.w1, &mut self.w2, &mut self.a, &mut self.p, &mut self.q, &mut self.d1, &mut self.d2, &mut self.d3]
    }

    /// The 15 tensors in [`TENSOR_NAMES`] order with their shapes: (name, shape, values).
    pub fn tensors(&self) -> Vec<(&'static str, Vec<usize>, &[f32])> {
        let mut out = Vec::new();
        let mut names = TENSOR_NAMES.iter();
        for layer in self.layers() {
            out.push((*names.next().unwrap(), vec![layer.inputs, layer.outputs], &layer.weight[..]));
            if let Some(b) = &layer.bias {
                out.push((*names.next().unwrap(), vec![layer.outputs], &b[..]));
            }
        }
        out
    }

    /// Mutable views of the tensors, in [`TENSOR_NAMES`] order.
    pub fn tensors_mut(&mut self) -> Vec<(&'static str, Vec<usize>, &mut [f32])> {
        let mut out = Vec::new();
        let mut names = TENSOR_NAMES.iter();
        for layer in self.layers_mut() {
            let (inputs, outputs) = (layer.inputs, layer.outputs);
            out.push((*names.next().unwrap(), vec![inputs, outputs], &mut layer.weight[..]));
            if let Some(b) = &mut layer.bias {
                out.push((*names.next().unwrap(), vec![outputs], &mut b[..]));
            }
        }
        out
    }

    /// One Adam step on every weight with the gradient `grads`, the tensors in [`TENSOR_NAMES`]
    /// order (the optimiser's state layout).
    pub fn adam_step(&mut self, adam: &mut crate::nn::adam::Adam, grads: &M34) {
        adam.step_segments(
            self.tensors_mut().into_iter().map(|(_, _, p)| p).zip(grads.tensors().into_iter().map(|(_, _, g)| g)),
        );
    }

    pub fn parameter_count(&self) -> usize {
        self.layers().iter().map(|l| l.parameter_count()).sum()
    }

    /// Floating-point operations of one evaluation, counted from the layer shapes (2 per
    /// multiply-add of the matrix products; biases, ReLUs and the octant gather are not counted).
    pub fn flops(&self) -> Flops {
        let mac = |l: &Dense| (l.inputs * l.outputs) as u64;
        let (levels, octants) = (LEVELS as u64, OCTANTS as u64);
        let encoder = octants * (mac(&self.w1) + mac(&self.w2));
        let decoder = octants * (mac(&self.d1) + mac(&self.d2) + mac(&self.d3));
        let block = mac(&self.a) + mac(&self.p) + mac(&self.q);
        let architecture = 2 * (levels * (encoder + block) + decoder);
        // h_{-1} = 0: P's product at level 0 is skipped.
        let forward = architecture - 2 * mac(&self.p);
        // Every product once for dW and once for dx, except dx of W1 (the input's gradient).
        let backward = 2 * forward - 2 * levels * octants * mac(&self.w1);
        Flops { architecture, forward, backward }
    }

    /// Evaluates `batch` stencils (`x`: batch × [`INPUTS`]) into `y` (batch), keeping the
    /// activations in `ws` for [`Self::backward`].
    pub fn forward(&self, x: &[f32], batch: usize, ws: &mut Workspace, y: &mut [f32]) {
        assert!(batch <= ws.capacity, "batch {batch} exceeds the workspace's {}", ws.capacity);
        assert!(x.len() >= batch * INPUTS && y.len() >= batch, "rpnn forward: buffers too short");
        let rows = batch * OCTANTS;
        let cap = ws.capacity * STATE;
        for level in 0..LEVELS {
            // The octant gather: per stencil one pass over 480 precomputed indices.
            let mult = level_multiplier(level);
            let xs = &mut ws.x[level * cap..][..rows * OCTANT];
            for (b, dst) in xs.chunks_exact_mut(STATE).enumerate() {
                let slice = &x[b * INPUTS + level * LEVEL_VALUES..][..LEVEL_VALUES];
                for (d, &i) in dst.iter_mut().zip(ws.gather.iter()) {
                    *d = slice[i as usize] * mult;
                }
            }
            // Encoder: u = ReLU(ReLU(x·W1 + b1)·W2 + b2), the 8 octants as rows.
            let h1 = &mut ws.h1[level * cap..][..rows * OCTANT];
            self.w1.forward_linear(xs, rows, h1, false);
            bias_relu(h1, bias_of(&self.w1));
            let u = &mut ws.u[level * cap..][..batch * STATE];
            self.w2.forward_linear(h1, rows, u, false);
            bias_relu(u, bias_of(&self.w2));
            // Level block: a = ReLU(u·A + h_{l−1}·P + p), h = ReLU(a·Q + q + h_{l−1}).
            let a = &mut ws.a[level * cap..][..batch * STATE];
            self.a.forward_linear(u, batch, a, false);
            let (before, current) = ws.h.split_at_mut(level * cap);
            let h = &mut current[..batch * STATE];
            if level > 0 {
                let previous = &before[(level - 1) * cap..][..batch * STATE];
                self.p.forward_linear(previous, batch, a, true);
            }
            bias_relu(a, bias_of(&self.p));
            self.q.forward_linear(a, batch, h, false);
            if level > 0 {
                let previous = &before[(level - 1) * cap..][..batch * STATE];
                bias_residual_relu(h, bias_of(&self.q), previous);
            } else {
                bias_relu(h, bias_of(&self.q));
            }
        }
        // Decoder on the 8 chunks of h_8, as rows.
        let h8 = &ws.h[(LEVELS - 1) * cap..][..rows * OCTANT];
        let r1 = &mut ws.r1[..rows * OCTANT];
        self.d1.forward_linear(h8, rows, r1, false);
        bias_relu(r1, bias_of(&self.d1));
        let r2 = &mut ws.r2[..rows * OCTANT];
        self.d2.forward_linear(r1, rows, r2, false);
        bias_relu(r2, bias_of(&self.d2));
        let o = &mut ws.o[..rows];
        self.d3.forward_linear(r2, rows, o, false);
        bias_relu(o, bias_of(&self.d3));
        for (out, o) in y[..batch].iter_mut().zip(o.chunks_exact(OCTANTS)) {
            *out = o.iter().sum();
        }
    }

    /// Accumulates into `grads` the gradient of Σ_b dy[b]·y[b] with respect to every weight, for
    /// the batch that [`Self::forward`] last evaluated with `ws`.
    pub fn backward(&self, ws: &mut Workspace, batch: usize, dy: &[f32], grads: &mut M34) {
        self.backward_pass(ws, batch, dy, Some(grads), None);
    }

    /// Writes into `dx` (batch × [`INPUTS`], overwritten) the gradient of Σ_b dy[b]·y[b] with
    /// respect to the stencils that [`Self::forward`] last evaluated with `ws`; the weights'
    /// gradients are not computed. The centre planes z = 4 and y = 1 of a level feed two octants
    /// each, and their gradients are summed.
    pub fn input_gradient(&self, ws: &mut Workspace, batch: usize, dy: &[f32], dx: &mut [f32]) {
        assert!(dx.len() >= batch * INPUTS, "rpnn input gradient: dx too short");
        dx[..batch * INPUTS].fill(0.0);
        self.backward_pass(ws, batch, dy, None, Some(dx));
    }

    /// The backward pass of [`Self::backward`] and [`Self::input_gradient`]: the weights'
    /// gradients accumulated into `weights`, the inputs' accumulated into `inputs`, each if given.
    fn backward_pass(
        &self,
        ws: &mut Workspace,
        batch: usize,
        dy: &[f32],
        mut weights: Option<&mut M34>,
        mut inputs: Option<&mut [f32]>,
    ) {
        assert!(batch <= ws.capacity && dy.len() >= batch, "rpnn backward: buffers too short");
        let rows = batch * OCTANTS;
        let cap = ws.capacity * STATE;
        let Workspace { gather, x, h1, u, a, h, r1, r2, o, dz, dh, da, du, dh1, .. } = ws;
        let (dh, da, du, dh1) =
            (&mut dh[..batch * STATE], &mut da[..batch * STATE], &mut du[..batch * STATE], &mut dh1[..rows * OCTANT]);
        // Decoder: the sum of the 8 octant outputs, each ReLU'd (da and du serve as its scratch).
        let dz3 = &mut dz[..rows];
        for (r, d) in dz3.iter_mut().enumerate() {
            *d = if o[r] > 0.0 { dy[r / OCTANTS] } else { 0.0 };
        }
        let (r1, r2) = (&r1[..rows * OCTANT], &r2[..rows * OCTANT]);
        let (dr2, dr1) = (&mut *da, &mut *du);
        // dW += xᵀ·dy (and db) of one layer, when the weights' gradients are wanted.
        macro_rules! weight_gradient {
            ($layer:ident, $x:expr, $dy:expr, $rows:expr) => {
                if let Some(g) = weights.as_deref_mut() {
                    self.$layer.backward_weights($x, $dy, $rows, &mut g.$layer.weight, g.$layer.bias.as_deref_mut());
                }
            };
        }
        weight_gradient!(d3, r2, dz3, rows);
        self.d3.backward_input(dz3, rows, dr2, false);
        relu_backward(r2, dr2);
        weight_gradient!(d2, r1, dr2, rows);
        self.d2.backward_input(dr2, rows, dr1, false);
        relu_backward(r1, dr1);
        // dh: the gradient with respect to h_8, then h_{l−1} going down the levels.
        let h8 = &h[(LEVELS - 1) * cap..][..rows * OCTANT];
        weight_gradient!(d1, h8, dr1, rows);
        self.d1.backward_input(dr1, rows, dh, false);
        for level in (0..LEVELS).rev() {
            let hl = &h[level * cap..][..batch * STATE];
            let al = &a[level * cap..][..batch * STATE];
            let ul = &u[level * cap..][..batch * STATE];
            let h1l = &h1[level * cap..][..rows * OCTANT];
            let xl = &x[level * cap..][..rows * OCTANT];
            // h_l = ReLU(g), g = a_l·Q + q + h_{l−1}: dh becomes dg.
            relu_backward(hl, dh);
            weight_gradient!(q, al, dh, batch);
            self.q.backward_input(dh, batch, da, false);
            // a_l = ReLU(f), f = u_l·A + h_{l−1}·P + p: da becomes df.
            relu_backward(al, da);
            if let Some(g) = weights.as_deref_mut() {
                self.a.backward_weights(ul, da, batch, &mut g.a.weight, None);
            }
            self.a.backward_input(da, batch, du, false);
            if level > 0 {
                // dh_{l−1} = dg (the residual, already in dh) + df·Pᵀ.
                let previous = &h[(level - 1) * cap..][..batch * STATE];
                weight_gradient!(p, previous, da, batch);
                self.p.backward_input(da, batch, dh, true);
            } else if let Some(g) = weights.as_deref_mut() {
                // h_{−1} = 0: P's kernel sees nothing, its bias p still acts.
                column_sums(da, batch, g.p.bias.as_deref_mut().unwrap());
            }
            // Encoder: u_l = ReLU(h1·W2 + b2), h1 = ReLU(x·W1 + b1).
            relu_backward(ul, du);
            weight_gradient!(w2, h1l, du, rows);
            self.w2.backward_input(du, rows, dh1, false);
            relu_backward(h1l, dh1);
            weight_gradient!(w1, xl, dh1, rows);
            if let Some(dx) = inputs.as_deref_mut() {
                // The octant inputs' gradient (du is free again), scattered back through the
                // gather and the level's multiplier.
                self.w1.backward_input(dh1, rows, du, false);
                let mult = level_multiplier(level);
                for (b, src) in du.chunks_exact(STATE).enumerate() {
                    let slice = &mut dx[b * INPUTS + level * LEVEL_VALUES..][..LEVEL_VALUES];
                    for (&g, &i) in src.iter().zip(gather.iter()) {
                        slice[i as usize] += g * mult;
                    }
                }
            }
        }
    }

    /// Evaluates `n` stencils (`x`: n × [`INPUTS`]) in parallel batches.
    pub fn predict(&self, x: &[f32]) -> Vec<f32> {
        assert_eq!(x.len() % INPUTS, 0, "rpnn predict: input is not a whole number of stencils");
        let n = x.len() / INPUTS;
        let mut y = vec![0f32; n];
        self.predict_into(x, &mut y);
        y
    }

    /// [`Self::predict`] into a caller's buffer of `x.len() / INPUTS` outputs.
    pub fn predict_into(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), y.len() * INPUTS, "rpnn predict: input and output sizes differ");
        let size = chunk_size(y.len());
        x.par_chunks(size * INPUTS).zip(y.par_chunks_mut(size)).for_each(|(x, y)| {
            with_workspace(|ws| self.forward(x, y.len(), ws, y));
        });
    }
}

/// A layer's bias (empty for none).
fn bias_of(layer: &Dense) -> &[f32] {
    layer.bias.as_deref().unwrap_or(&[])
}

/// The batch of one worker for `n` evaluations: chunks of at most [`BATCH`] and of equal size, as
/// few as that allows, rounded up to a multiple of 8 from 8 on (so that 2, 4 or 8 workers get even
/// shares). It depends on `n` alone, never on the thread count, so results do not either.
pub fn chunk_size(n: usize) -> usize {
    let mut chunks = n.div_ceil(BATCH).max(1);
    if chunks >= 8 {
        chunks = chunks.next_multiple_of(8);
    }
    n.div_ceil(chunks).max(1)
}

/// Runs `f` with this thread's workspace of [`BATCH`], kept between calls (allocating 22 MB per
/// task costs page faults).
fn with_workspace<R>(f: impl FnOnce(&mut Workspace) -> R) -> R {
    thread_local! {
        static WORKSPACE: std::cell::RefCell<Option<Workspace>> = const { std::cell::RefCell::new(None) };
    }
    WORKSPACE.with(|cell| match cell.try_borrow_mut() {
        Ok(mut slot) => f(slot.get_or_insert_with(|| Workspace::new(BATCH))),
        // Re-entered (a task of this thread waits on rayon and runs another): a fresh one.
        Err(_) => f(&mut Workspace::new(BATCH)),
    })
}

impl M34 {
    /// The mean squared error of the predictions of `x` (n × [`INPUTS`]) against `targets` (n),
    /// the reference's training loss, and its gradient, written to `grads` (overwritten).
    pub fn mse_gradient(&self, x: &[f32], targets: &[f32], grads: &mut M34) -> f64 {
        self.loss_gradient(
            x,
            targets,
            &|y, t| {
                let e = y - t;
                (e * e, 2.0 * e)
            },
            grads,
        )
    }

    /// The mean of `loss(y, t)` over the predictions `y` of `x` (n × [`INPUTS`]) and `targets` (n),
    /// and its gradient with respect to every weight, written to `grads` (overwritten). `loss`
    /// returns the per-sample loss and its derivative in y. Chunks of [`chunk_size`] run in parallel,
    /// each in its worker's workspace and into a gradient of its own; the gradients are summed in
    /// chunk order (so the result does not depend on the thread count).
    pub fn loss_gradient(
        &self,
        x: &[f32],
        targets: &[f32],
        loss: &(dyn Fn(f64, f64) -> (f64, f64) + Sync),
        grads: &mut M34,
    ) -> f64 {
        let n = targets.len();
        assert_eq!(x.len(), n * INPUTS, "rpnn loss_gradient: inputs and targets differ in number");
        assert!(n > 0, "rpnn loss_gradient: empty batch");
        let size = chunk_size(n);
        let partial: Vec<(f64, M34)> = x
            .par_chunks(size * INPUTS)
            .zip(targets.par_chunks(size))
            .map(|(x, t)| {
                let batch = t.len();
                let mut g = M34::zeros();
                let sum = with_workspace(|ws| {
                    let mut y = [0f32; BATCH];
                    self.forward(x, batch, ws, &mut y);
                    let mut sum = 0f64;
                    let mut dy = [0f32; BATCH];
                    for ((d, &y), &t) in dy.iter_mut().zip(&y[..batch]).zip(t) {
                        let (l, dl) = loss(y as f64, t as f64);
                        sum += l;
                        *d = (dl / n as f64) as f32;
                    }
                    self.backward(ws, batch, &dy, &mut g);
                    sum
                });
                (sum, g)
            })
            .collect();
        // The partial gradients summed in chunk order, element by element, in parallel.
        let sources: Vec<Vec<&[f32]>> =
            partial.iter().map(|(_, g)| g.tensors().into_iter().map(|(_, _, v)| v).collect()).collect();
        for (t, (_, _, dst)) in grads.tensors_mut().into_iter().enumerate() {
            const CHUNK: usize = 16_384;
            dst.par_chunks_mut(CHUNK).enumerate().for_each(|(c, dst)| {
                let offset = c * CHUNK;
                dst.fill(0.0);
                for src in &sources {
                    let src = &src[t][offset..offset + dst.len()];
                    dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
                }
            });
        }
        partial.iter().map(|(l, _)| l).sum::<f64>() / n as f64
    }
}

/// `output_gradient(first, y, dy)` of [`M34::predict_with_input_gradient`]: the loss of whole
/// groups' outputs `y` from group `first` on, with its derivative in `y` written into `dy`.
pub type OutputGradient<'a> = dyn Fn(usize, &[f32], &mut [f32]) -> f64 + Sync + 'a;

impl M34 {
    /// Evaluates `x` (n × [`INPUTS`], n a multiple of `group`) into `y` and writes into `dx`
    /// (n × [`INPUTS`]) the gradient of a loss with respect to the stencils, where
    /// `output_gradient(first, y, dy)` gives the loss of the groups from group `first` on (the
    /// outputs `y` of whole groups) and writes its derivative in those outputs into `dy`. A group
    /// is the evaluations one loss term needs together (a voxel's three channels). Chunks of whole
    /// groups run in parallel, each forward and backward in one workspace; the losses are summed
    /// in chunk order, so the result does not depend on the thread count.
    pub fn predict_with_input_gradient(
        &self,
        x: &[f32],
        group: usize,
        y: &mut [f32],
        dx: &mut [f32],
        output_gradient: &OutputGradient<'_>,
    ) -> f64 {
        let n = y.len();
        assert!(
            group > 0 && group <= BATCH && n.is_multiple_of(group),
            "rpnn input gradient: {n} outputs in groups of {group}"
        );
        assert!(x.len() == n * INPUTS && dx.len() == n * INPUTS, "rpnn input gradient: buffer sizes differ");
        let size = BATCH / group * group;
        let losses: Vec<f64> = x
            .par_chunks(size * INPUTS)
            .zip(y.par_chunks_mut(size))
            .zip(dx.par_chunks_mut(size * INPUTS))
            .enumerate()
            .map(|(c, ((x, y), dx))| {
                let batch = y.len();
                with_workspace(|ws| {
                    self.forward(x, batch, ws, y);
                    let mut dy = [0f32; BATCH];
                    let loss = output_gradient(c * size / group, y, &mut dy[..batch]);
                    self.input_gradient(ws, batch, &dy, dx);
                    loss
                })
            })
            .collect();
        losses.iter().sum()
    }
}

/// An inference pass of m34: [`M34::predict_into`] in f32, or [`M34Bf16`] on Intel AMX.
pub trait Predict: Sync {
    /// Evaluates `x.len() / INPUTS` stencils into `y`.
    fn predict_into(&self, x: &[f32], y: &mut [f32]);
}

impl Predict for M34 {
    fn predict_into(&self, x: &[f32], y: &mut [f32]) {
        M34::predict_into(self, x, y)
    }
}

impl<T: Predict + ?Sized> Predict for &T {
    fn predict_into(&self, x: &[f32], y: &mut [f32]) {
        (**self).predict_into(x, y)
    }
}

impl Predict for M34Bf16<'_> {
    fn predict_into(&self, x: &[f32], y: &mut [f32]) {
        M34Bf16::predict_into(self, x, y)
    }
}

/// The arithmetic of inference. `F32` is the reference and gives the same outputs on every
/// machine; `Bf16` rounds the inputs of the encoder's and the level block's products to bf16 and
/// needs Intel AMX, so its outputs are those of this CPU family only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    F32,
    Bf16,
}

impl Precision {
    pub fn parse(name: &str) -> Result<Precision> {
        match name {
            "f32" => Ok(Precision::F32),
            "bf16" => Ok(Precision::Bf16),
            other => Err(Error::setting("precision", format!("'{other}' is not a precision: give f32 or bf16"))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }

    /// The inference pass of `model` at this precision; an error where bf16 has no AMX to run on.
    pub fn pass(self, model: &M34) -> Result<Box<dyn Predict + '_>> {
        match self {
            Precision::F32 => Ok(Box::new(model)),
            Precision::Bf16 => match M34Bf16::new(model) {
                Some(pass) => Ok(Box::new(pass)),
                None => {
                    Err(Error::setting("precision", "bf16 inference needs Intel AMX, which this CPU does not have"))
                }
            },
        }
    }
}

/// m34's forward pass for inference with the encoder's and the level block's products in bf16 on
/// Intel AMX ([`crate::nn::amx`]): bf16 inputs to every product, f32 sums, the residual state h
/// and the decoder in f32. The only error beyond the f32 pass's is the rounding of the products'
/// inputs to bf16 (relative 2⁻⁹ each); `bench-rpnn` reports how far the outputs move. Built by
/// [`M34Bf16::new`], which packs the weights once, and `None` where AMX is not available.
pub struct M34Bf16<'a> {
    model: &'a M34,
    /// W1 and W2 (60 × 60, padded to 64 × 64), [A; P] (960 × 480, so that u_l·A + h_{l−1}·P is
    /// one product over [u_l, h_{l−1}]) and Q (480 × 480).
    w1: PackedBf16,
    w2: PackedBf16,
    ap: PackedBf16,
    q: PackedBf16,
}

/// Octant inputs and encoder activations per row of 64 (60 used) in the bf16 pass.
const ROW64: usize = 64;

impl<'a> M34Bf16<'a> {
    /// The packed weights of `model`, or `None` where [`crate::nn::amx::available`] is false.
    pub fn new(model: &'a M34) -> Option<Self> {
        if !amx::available() {
            return None;
        }
        let pack = |layers: &[&Dense], k: usize| {
            let mut packed = PackedBf16::zeros(k, layers[0].outputs);
            let mut row = 0;
            for layer in layers {
                packed.set(row, &layer.weight, layer.inputs, layer.outputs);
                row += layer.inputs;
            }
            packed
        };
        Some(M34Bf16 {
            model,
            w1: pack(&[&model.w1], OCTANT),
            w2: pack(&[&model.w2], OCTANT),
            ap: pack(&[&model.a, &model.p], 2 * STATE),
            q: pack(&[&model.q], STATE),
        })
    }

    /// Evaluates `x.len() / INPUTS` stencils into `y`, in parallel chunks as [`M34::predict_into`].
    pub fn predict_into(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), y.len() * INPUTS, "rpnn predict: input and output sizes differ");
        thread_local! {
            static WORKSPACE: std::cell::RefCell<Option<Bf16Workspace>> = const { std::cell::RefCell::new(None) };
        }
        let size = chunk_size(y.len());
        x.par_chunks(size * INPUTS).zip(y.par_chunks_mut(size)).for_each(|(x, y)| {
            WORKSPACE.with(|cell| match cell.try_borrow_mut() {
                Ok(mut slot) => self.forward(x, y, slot.get_or_insert_with(Bf16Workspace::new)),
                Err(_) => self.forward(x, y, &mut Bf16Workspace::new()),
            })
        });
    }

    /// [`M34::forward`] in bf16 for `y.len()` ≤ [`BATCH`] stencils.
    fn forward(&self, x: &[f32], y: &mut [f32], ws: &mut Bf16Workspace) {
        let batch = y.len();
        assert!(batch <= BATCH && x.len() >= batch * INPUTS, "rpnn bf16 forward: buffers too short");
        // The products run on whole 32-row tiles; rows past the batch hold stale, finite values
        // whose outputs are never read.
        let padded = batch.next_multiple_of(32);
        let rows = padded * OCTANTS;
        let m = self.model;
        let Bf16Workspace { gather, xs, c, h1, uh, af, a, hq, h, r1, r2, o } = ws;
        let h = &mut h[..padded * STATE];
        for level in 0..LEVELS {
            let mult = level_multiplier(level);
            let xs16 = xs.as_mut_slice();
            for b in 0..batch {
                let slice = &x[b * INPUTS + level * LEVEL_VALUES..][..LEVEL_VALUES];
                if b + 1 < batch {
                    amx::prefetch(&x[(b + 1) * INPUTS + level * LEVEL_VALUES..][..LEVEL_VALUES]);
                }
                amx::gather_bf16(gather, slice, mult, &mut xs16[b * OCTANTS * ROW64..][..OCTANTS * ROW64]);
            }
            matmul_bf16(rows, ROW64, xs.as_slice(), ROW64, &self.w1, c.as_mut_slice(), ROW64, false);
            amx::bias_relu_bf16(c.as_slice(), ROW64, bias_of(&m.w1), h1.as_mut_slice(), ROW64, rows);
            matmul_bf16(rows, ROW64, h1.as_slice(), ROW64, &self.w2, c.as_mut_slice(), ROW64, false);
            // u_l into the first half of each row of [u_l, h_{l−1}].
            for b in 0..padded {
                let src = &c.as_slice()[b * OCTANTS * ROW64..];
                let dst = &mut uh.as_mut_slice()[b * 2 * STATE..];
                amx::bias_relu_bf16(src, ROW64, bias_of(&m.w2), dst, OCTANT, OCTANTS);
            }
            // a = ReLU([u_l, h_{l−1}]·[A; P] + p) (h_{−1} = 0: only A at level 0).
            let k = if level == 0 { STATE } else { 2 * STATE };
            matmul_bf16(padded, k, uh.as_slice(), 2 * STATE, &self.ap, af.as_mut_slice(), STATE, false);
            amx::bias_relu_bf16(af.as_slice(), STATE, bias_of(&m.p), a.as_mut_slice(), STATE, padded);
            // h_l = ReLU(a·Q + q + h_{l−1}), kept in f32 and, as bf16, in the second half of the rows.
            matmul_bf16(padded, STATE, a.as_slice(), STATE, &self.q, hq.as_mut_slice(), STATE, false);
            let hu = &mut uh.as_mut_slice()[STATE..];
            amx::residual_relu_bf16(hq.as_slice(), bias_of(&m.q), h, level > 0, hu, 2 * STATE);
        }
        // The decoder in f32, on the batch's rows.
        let rows = batch * OCTANTS;
        let h8 = &h[..rows * OCTANT];
        let r1 = &mut r1[..rows * OCTANT];
        m.d1.forward_linear(h8, rows, r1, false);
        bias_relu(r1, bias_of(&m.d1));
        let r2 = &mut r2[..rows * OCTANT];
        m.d2.forward_linear(r1, rows, r2, false);
        bias_relu(r2, bias_of(&m.d2));
        let o = &mut o[..rows];
        m.d3.forward_linear(r2, rows, o, false);
        bias_relu(o, bias_of(&m.d3));
        for (out, o) in y.iter_mut().zip(o.chunks_exact(OCTANTS)) {
            *out = o.iter().sum();
        }
    }
}

/// Buffers of one worker of [`M34Bf16`], for [`BATCH`] stencils (rows of 64-byte-aligned tiles).
struct Bf16Workspace {
    /// The octant gather of one level slice into a stencil's 8 rows of 64.
    gather: GatherTable,
    xs: Aligned<u16>,
    c: Aligned<f32>,
    h1: Aligned<u16>,
    /// Rows [u_l, h_{l−1}] of 960 bf16.
    uh: Aligned<u16>,
    af: Aligned<f32>,
    a: Aligned<u16>,
    hq: Aligned<f32>,
    h: Vec<f32>,
    r1: Vec<f32>,
    r2: Vec<f32>,
    o: Vec<f32>,
}

impl Bf16Workspace {
    fn new() -> Self {
        let table: Vec<Vec<usize>> = octant_table().iter().map(|row| row.to_vec()).collect();
        let rows = BATCH * OCTANTS;
        Bf16Workspace {
            gather: GatherTable::new(&table, ROW64, LEVEL_VALUES),
            xs: Aligned::zeros(rows * ROW64),
            c: Aligned::zeros(rows * ROW64),
            h1: Aligned::zeros(rows * ROW64),
            uh: Aligned::zeros(BATCH * 2 * STATE),
            af: Aligned::zeros(BATCH * STATE),
            a: Aligned::zeros(BATCH * STATE),
            hq: Aligned::zeros(BATCH * STATE),
            h: vec![0.0; BATCH * STATE],
            r1: vec![0.0; BATCH * STATE],
            r2: vec![0.0; BATCH * STATE],
            o: vec![0.0; rows],
        }
    }
}

/// TruncatedNormal(0, sd) cut at ±2 sd by rejection, from Box–Muller.
fn truncated_normal(rng: &mut Pcg32, sd: f64) -> f64 {
    loop {
        let u1 = 1.0 - rng.uniform(); // (0, 1]
        let u2 = rng.uniform();
        let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        if z.abs() <= 2.0 {
            return z * sd;
        }
    }
}

/// Floating-point operations per evaluation, from [`M34::flops`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Flops {
    /// The forward pass as the network is defined: 9 levels × (8 octants × encoder 60→60→60 and the
    /// level block's A, P, Q, 480×480 each) + 8 × decoder 60→60→60→1.
    pub architecture: u64,
    /// The forward pass as evaluated (without P·h₋₁ at level 0, which is zero).
    pub forward: u64,
    /// The backward pass as evaluated (dW and dx of every product, no dx of the input).
    pub backward: u64,
}

/// Buffers of one worker: the activations of every level for a batch of up to `capacity`.
pub struct Workspace {
    capacity: usize,
    /// Per stencil, level-slice index of each of the 480 octant inputs (octant-major).
    gather: [u16; STATE],
    /// Per level (stride capacity × 480): octant inputs, encoder hidden, u, a, h.
    x: Vec<f32>,
    h1: Vec<f32>,
    u: Vec<f32>,
    a: Vec<f32>,
    h: Vec<f32>,
    /// Decoder activations and output (capacity × 480, capacity × 8).
    r1: Vec<f32>,
    r2: Vec<f32>,
    o: Vec<f32>,
    /// Scratch of the backward pass: the decoder's output gradient (capacity × 8) and the
    /// gradients with respect to h, a, u and the encoder's hidden layer (capacity × 480 each).
    dz: Vec<f32>,
    dh: Vec<f32>,
    da: Vec<f32>,
    du: Vec<f32>,
    dh1: Vec<f32>,
}

impl Workspace {
    pub fn new(capacity: usize) -> Self {
        let level = LEVELS * capacity * STATE;
        let one = capacity * STATE;
        let mut gather = [0u16; STATE];
        for (j, indices) in octant_table().iter().enumerate() {
            for (e, &i) in indices.iter().enumerate() {
                gather[j * OCTANT + e] = i as u16;
            }
        }
        Workspace {
            capacity,
            gather,
            x: vec![0.0; level],
            h1: vec![0.0; level],
            u: vec![0.0; level],
            a: vec![0.0; level],
            h: vec![0.0; level],
            r1: vec![0.0; one],
            r2: vec![0.0; one],
            o: vec![0.0; capacity * OCTANTS],
            dz: vec![0.0; capacity * OCTANTS],
            dh: vec![0.0; one],
            da: vec![0.0; one],
            du: vec![0.0; one],
            dh1: vec![0.0; one],
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }
}

#[cfg(test)]
mod tests;
