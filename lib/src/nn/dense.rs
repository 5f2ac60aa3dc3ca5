//! The dense (fully connected) layer in Keras layout, and ReLU.

use super::matmul;

/// A dense layer: `y = x · W + b`, W of shape (inputs, outputs), row-major (Keras's kernel layout).
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    /// (inputs, outputs), row-major.
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
}

impl Dense {
    /// A zero-initialised layer (the caller initialises the weights).
    pub fn new(inputs: usize, outputs: usize, bias: bool) -> Self {
        Dense { inputs, outputs, weight: vec![0.0; inputs * outputs], bias: bias.then(|| vec![0.0; outputs]) }
    }

    /// y (batch × outputs) = x (batch × inputs) · W + b.
    pub fn forward(&self, x: &[f32], batch: usize, y: &mut [f32]) {
        forward_raw(self.inputs, self.outputs, &self.weight, self.bias.as_deref(), x, batch, y);
    }

    /// Accumulates dW, db (+=) and writes dx (batch × inputs) if given.
    pub fn backward(
        &self,
        x: &[f32],
        dy: &[f32],
        batch: usize,
        dx: Option<&mut [f32]>,
        dw: &mut [f32],
        db: Option<&mut [f32]>,
    ) {
        backward_raw(self.inputs, self.outputs, &self.weight, x, dy, batch, dx, dw, db);
    }

    /// y (batch × outputs) = x · W, or y += x · W with `accumulate`; the bias is left to the
    /// caller (see [`bias_relu`]), so that adding it costs no pass of its own.
    pub fn forward_linear(&self, x: &[f32], batch: usize, y: &mut [f32], accumulate: bool) {
        let (inputs, outputs) = (self.inputs, self.outputs);
        assert!(x.len() >= batch * inputs, "dense: x too short");
        assert!(y.len() >= batch * outputs, "dense: y too short");
        matmul(batch, outputs, inputs, y, outputs, accumulate, x, inputs, 1, &self.weight, outputs, 1);
    }

    /// Accumulates dW += xᵀ·dy and db += Σ dy (if given).
    pub fn backward_weights(&self, x: &[f32], dy: &[f32], batch: usize, dw: &mut [f32], db: Option<&mut [f32]>) {
        weight_gradient(self.inputs, self.outputs, x, dy, batch, dw, db);
    }

    /// dx (batch × inputs) = dy · Wᵀ, or dx += dy · Wᵀ with `accumulate`.
    pub fn backward_input(&self, dy: &[f32], batch: usize, dx: &mut [f32], accumulate: bool) {
        let (inputs, outputs) = (self.inputs, self.outputs);
        assert!(dy.len() >= batch * outputs, "dense: dy too short");
        assert!(dx.len() >= batch * inputs, "dense: dx too short");
        matmul(batch, inputs, outputs, dx, inputs, accumulate, dy, outputs, 1, &self.weight, 1, outputs);
    }

    /// Weights plus biases.
    pub fn parameter_count(&self) -> usize {
        self.weight.len() + self.bias.as_ref().map_or(0, Vec::len)
    }
}

/// The forward pass of a dense layer over borrowed parameters (for flat parameter buffers).
pub fn forward_raw(
    inputs: usize,
    outputs: usize,
    weight: &[f32],
    bias: Option<&[f32]>,
    x: &[f32],
    batch: usize,
    y: &mut [f32],
) {
    assert_eq!(weight.len(), inputs * outputs, "dense: weight has the wrong size");
    assert!(x.len() >= batch * inputs, "dense: x too short");
    assert!(y.len() >= batch * outputs, "dense: y too short");
    let y = &mut y[..batch * outputs];
    let accumulate = match bias {
        Some(b) => {
            assert_eq!(b.len(), outputs, "dense: bias has the wrong size");
            for row in y.chunks_exact_mut(outputs) {
                row.copy_from_slice(b);
            }
            true
        }
        None => false,
    };
    matmul(batch, outputs, inputs, y, outputs, accumulate, x, inputs, 1, weight, outputs, 1);
}

/// The backward pass of a dense layer over borrowed parameters: dW += xᵀ·dy, db += Σ dy,
/// dx = dy·Wᵀ (overwritten) if given.
#[allow(clippy::too_many_arguments)]
pub fn backward_raw(
    inputs: usize,
    outputs: usize,
    weight: &[f32],
    x: &[f32],
    dy: &[f32],
    batch: usize,
    dx: Option<&mut [f32]>,
    dw: &mut [f32],
    db: Option<&mut [f32]>,
) {
    assert_eq!(weight.len(), inputs * outputs, "dense: weight has the wrong size");
    weight_gradient(inputs, outputs, x, dy, batch, dw, db);
    if batch == 0 {
        return;
    }
    if let Some(dx) = dx {
        assert!(dx.len() >= batch * inputs, "dense: dx too short");
        // dx (batch × inputs) = dy (batch × outputs) · Wᵀ (outputs × inputs)
        matmul(batch, inputs, outputs, dx, inputs, false, dy, outputs, 1, weight, 1, outputs);
    }
}

/// dW (inputs × outputs) += xᵀ (inputs × batch) · dy (batch × outputs), and db += Σ dy if given.
fn weight_gradient(
    inputs: usize,
    outputs: usize,
    x: &[f32],
    dy: &[f32],
    batch: usize,
    dw: &mut [f32],
    db: Option<&mut [f32]>,
) {
    assert_eq!(dw.len(), inputs * outputs, "dense: dw has the wrong size");
    assert!(x.len() >= batch * inputs, "dense: x too short");
    assert!(dy.len() >= batch * outputs, "dense: dy too short");
    if batch == 0 {
        return;
    }
    matmul(inputs, outputs, batch, dw, outputs, true, x, 1, inputs, dy, outputs, 1);
    if let Some(db) = db {
        assert_eq!(db.len(), outputs, "dense: db has the wrong size");
        column_sums(dy, batch, db);
    }
}

/// db += the sum of the `batch` rows of `dy` (rows of db.len()).
pub fn column_sums(dy: &[f32], batch: usize, db: &mut [f32]) {
    let outputs = db.len();
    for row in dy[..batch * outputs].chunks_exact(outputs) {
        for (d, &g) in db.iter_mut().zip(row) {
            *d += g;
        }
    }
}

/// y ← ReLU(y + b) row by row (rows of b.len()): a dense layer's bias and activation in one pass.
pub fn bias_relu(y: &mut [f32], bias: &[f32]) {
    for row in y.chunks_exact_mut(bias.len()) {
        for (v, &b) in row.iter_mut().zip(bias) {
            *v = (*v + b).max(0.0);
        }
    }
}

/// y ← ReLU(y + b + r) row by row (rows of b.len()), r of y's length: a residual block's sum.
pub fn bias_residual_relu(y: &mut [f32], bias: &[f32], residual: &[f32]) {
    assert_eq!(y.len(), residual.len(), "bias_residual_relu: lengths differ");
    for (row, res) in y.chunks_exact_mut(bias.len()).zip(residual.chunks_exact(bias.len())) {
        for ((v, &b), &r) in row.iter_mut().zip(bias).zip(res) {
            *v = (*v + b + r).max(0.0);
        }
    }
}

/// ReLU in place.
pub fn relu(values: &mut [f32]) {
    for v in values {
        *v = v.max(0.0);
    }
}

/// dy ← dy · [y > 0], with y the ReLU's output.
pub fn relu_backward(y: &[f32], dy: &mut [f32]) {
    assert_eq!(y.len(), dy.len(), "relu_backward: lengths differ");
    for (d, &v) in dy.iter_mut().zip(y) {
        if v <= 0.0 {
            *d = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;

    fn random(rng: &mut Pcg32, n: usize) -> Vec<f32> {
        (0..n).map(|_| rng.range(-1.0, 1.0) as f32).collect()
    }

    /// The loss L = Σ c ⊙ y, whose gradient with respect to y is c.
    fn loss(layer: &Dense, x: &[f32], batch: usize, c: &[f32]) -> f64 {
        let mut y = vec![0.0; batch * layer.outputs];
        layer.forward(x, batch, &mut y);
        y.iter().zip(c).map(|(&a, &b)| a as f64 * b as f64).sum()
    }

    #[test]
    fn forward_matches_a_naive_product() {
        let mut rng = Pcg32::new(1, 0);
        let (batch, n_in, n_out) = (5, 7, 3);
        let mut layer = Dense::new(n_in, n_out, true);
        layer.weight = random(&mut rng, n_in * n_out);
        layer.bias = Some(random(&mut rng, n_out));
        let x = random(&mut rng, batch * n_in);
        let mut y = vec![f32::NAN; batch * n_out];
        layer.forward(&x, batch, &mut y);
        for b in 0..batch {
            for o in 0..n_out {
                let mut want = layer.bias.as_ref().unwrap()[o] as f64;
                for i in 0..n_in {
                    want += x[b * n_in + i] as f64 * layer.weight[i * n_out + o] as f64;
                }
                assert!((y[b * n_out + o] as f64 - want).abs() < 1e-5, "y[{b},{o}] = {} != {want}", y[b * n_out + o]);
            }
        }
        assert_eq!(layer.parameter_count(), n_in * n_out + n_out);
        assert_eq!(Dense::new(4, 6, false).parameter_count(), 24);
    }

    #[test]
    fn backward_matches_finite_differences() {
        for &(batch, n_in, n_out, bias) in &[(4, 6, 5, true), (3, 9, 2, false), (70, 33, 17, true)] {
            let mut rng = Pcg32::new(7, batch as u64);
            let mut layer = Dense::new(n_in, n_out, bias);
            layer.weight = random(&mut rng, n_in * n_out);
            if let Some(b) = layer.bias.as_mut() {
                *b = random(&mut rng, n_out);
            }
            let x = random(&mut rng, batch * n_in);
            let c = random(&mut rng, batch * n_out);
            let mut dx = vec![f32::NAN; batch * n_in];
            // Accumulation: start dW and db at 1 and check that the gradient is added.
            let mut dw = vec![1.0; n_in * n_out];
            let mut db = vec![1.0; n_out];
            layer.backward(&x, &c, batch, Some(&mut dx), &mut dw, bias.then_some(&mut db[..]));
            let h = 1e-2f32;
            let check = |what: &str, analytic: f64, plus: f64, minus: f64| {
                let numeric = (plus - minus) / (2.0 * h as f64);
                assert!(
                    (analytic - numeric).abs() <= 1e-3 * (1.0 + numeric.abs()),
                    "{what}: analytic {analytic} vs numeric {numeric}"
                );
            };
            for i in (0..n_in * n_out).step_by(3) {
                let mut p = layer.clone();
                p.weight[i] += h;
                let mut m = layer.clone();
                m.weight[i] -= h;
                check(&format!("dW[{i}]"), dw[i] as f64 - 1.0, loss(&p, &x, batch, &c), loss(&m, &x, batch, &c));
            }
            if bias {
                for (o, &g) in db.iter().enumerate().take(n_out) {
                    let mut p = layer.clone();
                    p.bias.as_mut().unwrap()[o] += h;
                    let mut m = layer.clone();
                    m.bias.as_mut().unwrap()[o] -= h;
                    check(&format!("db[{o}]"), g as f64 - 1.0, loss(&p, &x, batch, &c), loss(&m, &x, batch, &c));
                }
            }
            for i in (0..batch * n_in).step_by(5) {
                let mut xp = x.clone();
                xp[i] += h;
                let mut xm = x.clone();
                xm[i] -= h;
                check(&format!("dx[{i}]"), dx[i] as f64, loss(&layer, &xp, batch, &c), loss(&layer, &xm, batch, &c));
            }
        }
    }

    #[test]
    fn large_products_take_the_parallel_path_and_agree() {
        let mut rng = Pcg32::new(3, 3);
        let (batch, n_in, n_out) = (256, 128, 128);
        let mut layer = Dense::new(n_in, n_out, false);
        layer.weight = random(&mut rng, n_in * n_out);
        let x = random(&mut rng, batch * n_in);
        let mut y = vec![0.0; batch * n_out];
        layer.forward(&x, batch, &mut y);
        for &(b, o) in &[(0, 0), (255, 127), (100, 17)] {
            let want: f64 = (0..n_in).map(|i| x[b * n_in + i] as f64 * layer.weight[i * n_out + o] as f64).sum();
            assert!((y[b * n_out + o] as f64 - want).abs() < 1e-4);
        }
    }

    #[test]
    fn relu_and_its_backward_pass() {
        let mut v = vec![-1.0, 0.0, 2.5, -0.1];
        relu(&mut v);
        assert_eq!(v, vec![0.0, 0.0, 2.5, 0.0]);
        let mut dy = vec![1.0, 2.0, 3.0, 4.0];
        relu_backward(&v, &mut dy);
        assert_eq!(dy, vec![0.0, 0.0, 3.0, 0.0]);
    }
}
