//! Adam (Kingma & Ba 2015) as Keras implements it (TF 1.15 / TF 2 defaults: β1 0.9, β2 0.999,
//! ε 1e-7), over a flat f32 parameter buffer or over a model's tensors taken in a fixed order, and
//! over a flat buffer whose gradient arrives as several partial sums (one per worker), summed in
//! the step in a fixed order, in parallel, with the learning rate of a schedule.
//!
//! Per step t (from 1): m ← β1·m + (1 − β1)·g, v ← β2·v + (1 − β2)·g², and
//! p ← p − lr_t · m / (√v + ε) with lr_t = lr · √(1 − β2^t) / (1 − β1^t) — Keras's form, with ε
//! added to the uncorrected √v. A step allocates nothing.

/// Keras's default β1.
pub const BETA1: f64 = 0.9;
/// Keras's default β2.
pub const BETA2: f64 = 0.999;
/// Keras's default ε (`backend.epsilon()`).
pub const EPSILON: f64 = 1e-7;

/// The optimiser's state for `len` parameters: the moment estimates and the step count.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    pub learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
    /// First and second moment estimates, one per parameter.
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

impl Adam {
    /// Keras defaults for `len` parameters at `learning_rate`.
    pub fn new(len: usize, learning_rate: f64) -> Self {
        Adam { learning_rate, beta1: BETA1, beta2: BETA2, epsilon: EPSILON, m: vec![0.0; len], v: vec![0.0; len], t: 0 }
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.m.len()
    }

    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// One step over the whole flat buffer: `params` −= update(`grads`).
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        self.step_segments(std::iter::once((params, grads)));
    }

    /// One step over a flat buffer with the gradient Σ `partials` (per-worker buffers of the same
    /// length, added in their order, so the result does not depend on the thread count) at
    /// learning rate `learning_rate` (a schedule's value for this step), in parallel.
    pub fn step_summed(&mut self, params: &mut [f32], partials: &[&[f32]], learning_rate: f64) {
        use rayon::prelude::*;
        const CHUNK: usize = 8192;
        assert_eq!(
            params.len(),
            self.m.len(),
            "adam: {} parameters for an optimiser of {}",
            params.len(),
            self.m.len()
        );
        assert!(partials.iter().all(|g| g.len() == params.len()), "adam: a partial gradient differs in length");
        self.t += 1;
        let t = self.t.min(i32::MAX as u64) as i32;
        let lr_t = (learning_rate * (1.0 - self.beta2.powi(t)).sqrt() / (1.0 - self.beta1.powi(t))) as f32;
        let (b1, b2, eps) = (self.beta1 as f32, self.beta2 as f32, self.epsilon as f32);
        params
            .par_chunks_mut(CHUNK)
            .zip(self.m.par_chunks_mut(CHUNK))
            .zip(self.v.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, ((p, m), v))| {
                let offset = c * CHUNK;
                for i in 0..p.len() {
                    let g: f32 = partials.iter().map(|g| g[offset + i]).sum();
                    m[i] = b1 * m[i] + (1.0 - b1) * g;
                    v[i] = b2 * v[i] + (1.0 - b2) * g * g;
                    p[i] -= lr_t * m[i] / (v[i].sqrt() + eps);
                }
            });
    }

    /// One step over parameters held in several buffers (a model's tensors), given as
    /// (parameters, gradient) pairs in a fixed order that together cover [`Self::len`] values;
    /// the state is laid out in that order.
    pub fn step_segments<'a>(&mut self, segments: impl IntoIterator<Item = (&'a mut [f32], &'a [f32])>) {
        self.t += 1;
        let t = self.t.min(i32::MAX as u64) as i32;
        let lr_t = (self.learning_rate * (1.0 - self.beta2.powi(t)).sqrt() / (1.0 - self.beta1.powi(t))) as f32;
        let (b1, b2, eps) = (self.beta1 as f32, self.beta2 as f32, self.epsilon as f32);
        let mut offset = 0;
        for (params, grads) in segments {
            assert_eq!(params.len(), grads.len(), "adam: a segment's parameters and gradient differ in length");
            let n = params.len();
            assert!(offset + n <= self.m.len(), "adam: segments exceed the optimiser's {} parameters", self.m.len());
            let m = &mut self.m[offset..offset + n];
            let v = &mut self.v[offset..offset + n];
            for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= lr_t * *m / (v.sqrt() + eps);
            }
            offset += n;
        }
        assert_eq!(offset, self.m.len(), "adam: segments cover {offset} of {} parameters", self.m.len());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The summed step is the plain step on the summed gradient, at the given learning rate.
    #[test]
    fn summed_partials_step_like_their_sum() {
        let n = 20_000; // more than one parallel chunk
        let mut plain = Adam::new(n, 0.0);
        let mut summed = Adam::new(n, 0.0);
        let mut p1: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut p2 = p1.clone();
        for step in 0..5 {
            let a: Vec<f32> = (0..n).map(|i| ((i + step) as f32 * 0.11).cos()).collect();
            let b: Vec<f32> = (0..n).map(|i| ((i * 3 + step) as f32 * 0.07).sin() * 0.5).collect();
            let sum: Vec<f32> = a.iter().zip(&b).map(|(x, y)| x + y).collect();
            plain.learning_rate = 0.01 / (step + 1) as f64;
            plain.step(&mut p1, &sum);
            summed.step_summed(&mut p2, &[&a, &b], 0.01 / (step + 1) as f64);
        }
        assert_eq!(p1, p2);
        assert_eq!(plain.t, summed.t);
    }

    /// f(x) = Σ a_i (x_i − c_i)², gradient 2 a_i (x_i − c_i).
    fn gradient(x: &[f32], a: &[f32], c: &[f32], g: &mut [f32]) {
        for i in 0..x.len() {
            g[i] = 2.0 * a[i] * (x[i] - c[i]);
        }
    }

    #[test]
    fn minimises_a_quadratic() {
        let a = [1.0f32, 10.0, 0.1, 3.0];
        let c = [0.5f32, -2.0, 1.5, 0.0];
        let mut x = [3.0f32, 3.0, -3.0, 1.0];
        let mut g = [0f32; 4];
        let mut adam = Adam::new(4, 0.05);
        for _ in 0..3000 {
            gradient(&x, &a, &c, &mut g);
            adam.step(&mut x, &g);
        }
        for i in 0..4 {
            assert!((x[i] - c[i]).abs() < 1e-3, "x[{i}] = {} should be {}", x[i], c[i]);
        }
        assert_eq!(adam.t, 3000);
    }

    #[test]
    fn first_step_is_the_learning_rate_times_the_sign() {
        // m̂ = g and v̂ = g², so the first update is lr·g/(|g| + ε/√(1−β2)) ≈ lr·sign(g).
        let mut x = [0f32, 0.0, 0.0];
        let mut adam = Adam::new(3, 1e-3);
        adam.step(&mut x, &[4.0, -0.25, 0.0]);
        assert!((x[0] + 1e-3).abs() < 1e-7, "{}", x[0]);
        assert!((x[1] - 1e-3).abs() < 1e-7, "{}", x[1]);
        assert_eq!(x[2], 0.0);
    }

    #[test]
    fn matches_the_keras_formula_over_steps() {
        // An independent f64 re-computation of Keras's update over a few steps.
        let grads = [[0.3f32, -1.2], [0.1, 0.5], [-0.7, 0.05]];
        let mut x = [1.0f32, -1.0];
        let mut adam = Adam::new(2, 0.01);
        let (mut xr, mut m, mut v) = ([1.0f64, -1.0], [0f64; 2], [0f64; 2]);
        for (t, g) in grads.iter().enumerate() {
            adam.step(&mut x, g);
            let t = (t + 1) as i32;
            let lr_t = 0.01 * (1.0 - 0.999f64.powi(t)).sqrt() / (1.0 - 0.9f64.powi(t));
            for i in 0..2 {
                m[i] = 0.9 * m[i] + 0.1 * g[i] as f64;
                v[i] = 0.999 * v[i] + 0.001 * (g[i] as f64).powi(2);
                xr[i] -= lr_t * m[i] / (v[i].sqrt() + 1e-7);
            }
        }
        for i in 0..2 {
            assert!((x[i] as f64 - xr[i]).abs() < 1e-6, "{} vs {}", x[i], xr[i]);
        }
    }

    #[test]
    fn segments_equal_one_flat_buffer() {
        let g = [0.5f32, -0.25, 2.0, 1.0, -3.0];
        let mut flat = [1.0f32, 2.0, 3.0, 4.0, 5.0];
        let (mut a, mut b) = ([1.0f32, 2.0], [3.0f32, 4.0, 5.0]);
        let mut one = Adam::new(5, 0.1);
        let mut two = Adam::new(5, 0.1);
        for _ in 0..3 {
            one.step(&mut flat, &g);
            two.step_segments([(&mut a[..], &g[..2]), (&mut b[..], &g[2..])]);
        }
        assert_eq!(&flat[..2], &a[..]);
        assert_eq!(&flat[2..], &b[..]);
        assert_eq!(one, two);
    }

    #[test]
    #[should_panic(expected = "segments cover")]
    fn short_segments_are_refused() {
        let mut adam = Adam::new(3, 0.1);
        let mut x = [0f32; 2];
        adam.step(&mut x, &[1.0, 1.0]);
    }
}
