//! The encoding (Eqs. 2.1, 2.2) and the MLP with skip connections, over one flat parameter buffer.
//!
//! Layer l's parameters are stored as its kernel (fan-in × outputs, row-major, Keras layout) followed
//! by its bias. A layer fed by a skip connection reads [previous output, encoded input]; its kernel's
//! first rows belong to the previous output and its last E rows to the encoded input, so the
//! concatenation is never materialised: y = h·W_h + enc·W_e + b.

use super::config::{Activation, Config};
use crate::nn::dense::{backward_raw, forward_raw};
use crate::nn::matmul;
use crate::rng::Pcg32;

/// The positional encoding: the raw position, then sin and cos of ω_j·p per axis, ω_j = s^j,
/// each attenuated by exp(−½·σ²·ω_j²) for a Gaussian blur of SD σ (per axis, normalised units).
#[derive(Debug, Clone)]
pub struct Encoding {
    pub dims: usize,
    pub frequencies: Vec<f64>,
}

impl Encoding {
    pub fn new(dims: usize, size: usize, scale: f64) -> Self {
        Encoding { dims, frequencies: (0..size).map(|j| scale.powi(j as i32)).collect() }
    }

    /// d + 2·d·L.
    pub fn size(&self) -> usize {
        self.dims * (1 + 2 * self.frequencies.len())
    }

    /// The attenuation factors, index j·d + a.
    pub fn attenuation(&self, sigma: &[f32], out: &mut [f32]) {
        let d = self.dims;
        for (j, &w) in self.frequencies.iter().enumerate() {
            for a in 0..d {
                let s = sigma[a] as f64;
                out[j * d + a] = (-0.5 * s * s * w * w).exp() as f32;
            }
        }
    }

    /// Encodes one position (d values) with the attenuation factors of [`Self::attenuation`].
    /// Layout: [p, sin(ω_0 p), cos(ω_0 p), sin(ω_1 p), cos(ω_1 p), …], each a block of d values.
    pub fn encode(&self, position: &[f32], attenuation: &[f32], out: &mut [f32]) {
        let d = self.dims;
        out[..d].copy_from_slice(&position[..d]);
        for (j, &w) in self.frequencies.iter().enumerate() {
            let base = d + 2 * d * j;
            for a in 0..d {
                let (s, c) = (w * position[a] as f64).sin_cos();
                let k = attenuation[j * d + a];
                out[base + a] = s as f32 * k;
                out[base + d + a] = c as f32 * k;
            }
        }
    }
}

/// One dense layer's place in the parameter buffer.
#[derive(Debug, Clone, Copy)]
pub struct Layer {
    /// Inputs from the previous layer (or the encoding, for the first layer).
    pub inputs: usize,
    /// Whether the encoded input is appended to the inputs (a skip connection).
    pub skip: bool,
    pub outputs: usize,
    /// Offset of the kernel ((inputs [+ E]) × outputs) in the parameter buffer.
    pub weight: usize,
    /// Offset of the bias (outputs).
    pub bias: usize,
}

/// The MLP: encoding, layers and their parameters.
#[derive(Debug, Clone)]
pub struct Network {
    pub config: Config,
    pub dims: usize,
    pub encoding: Encoding,
    pub layers: Vec<Layer>,
    pub params: Vec<f32>,
    pub activation: Activation,
}

/// Buffers for a forward and backward pass of up to `capacity` samples.
#[derive(Debug, Clone)]
pub struct Workspace {
    pub capacity: usize,
    /// Encoded inputs, capacity × E.
    pub encoded: Vec<f32>,
    /// Outputs of every layer after its activation.
    pub activations: Vec<Vec<f32>>,
    /// Gradient buffers (the current layer's output gradient and its input gradient).
    pub grad_a: Vec<f32>,
    pub grad_b: Vec<f32>,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl Network {
    /// A network with Glorot-uniform kernels and zero biases (Keras's defaults), seeded.
    pub fn new(config: &Config, dims: usize, seed: u64) -> Self {
        let encoding = Encoding::new(dims, config.posenc_size, config.posenc_scale);
        let e = encoding.size();
        let mut layers = Vec::new();
        let mut offset = 0;
        for (inputs, skip, outputs) in config.layer_shapes(dims) {
            let fan_in = inputs + if skip { e } else { 0 };
            layers.push(Layer { inputs, skip, outputs, weight: offset, bias: offset + fan_in * outputs });
            offset += fan_in * outputs + outputs;
        }
        let mut params = vec![0.0f32; offset];
        let mut rng = Pcg32::keyed(seed, [0x7265_706e_6574, dims as u64, offset as u64]);
        for layer in &layers {
            let fan_in = layer.bias - layer.weight;
            let fan_in = fan_in / layer.outputs;
            let limit = (6.0 / (fan_in + layer.outputs) as f64).sqrt();
            for w in &mut params[layer.weight..layer.bias] {
                *w = rng.range(-limit, limit) as f32;
            }
        }
        let activation = config.activation().expect("validated config");
        Network { config: config.clone(), dims, encoding, layers, params, activation }
    }

    pub fn parameter_count(&self) -> usize {
        self.params.len()
    }

    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    pub fn workspace(&self, capacity: usize) -> Workspace {
        Workspace {
            capacity,
            encoded: vec![0.0; capacity * self.encoding.size()],
            activations: self.layers.iter().map(|l| vec![0.0; capacity * l.outputs]).collect(),
            grad_a: vec![0.0; capacity * self.max_width()],
            grad_b: vec![0.0; capacity * self.max_width()],
        }
    }

    fn max_width(&self) -> usize {
        self.layers.iter().map(|l| l.outputs.max(l.inputs)).max().unwrap_or(0)
    }

    /// Forward pass of `n` samples whose encodings are in `ws.encoded`; the output (n × O) is
    /// `ws.activations.last()`.
    pub fn forward(&self, ws: &mut Workspace, n: usize) {
        self.forward_with(&self.params, ws, n)
    }

    /// Forward pass over the given parameters (same layout as `self.params`).
    pub fn forward_with(&self, params: &[f32], ws: &mut Workspace, n: usize) {
        assert!(n <= ws.capacity, "forward: batch larger than the workspace");
        let e = self.encoding.size();
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, rest) = ws.activations.split_at_mut(l);
            let y = &mut rest[0][..n * layer.outputs];
            let x: &[f32] = if l == 0 { &ws.encoded[..n * e] } else { &before[l - 1][..n * layer.inputs] };
            let wh_end = layer.weight + layer.inputs * layer.outputs;
            forward_raw(
                layer.inputs,
                layer.outputs,
                &params[layer.weight..wh_end],
                Some(&params[layer.bias..layer.bias + layer.outputs]),
                x,
                n,
                y,
            );
            if layer.skip {
                matmul(
                    n,
                    layer.outputs,
                    e,
                    y,
                    layer.outputs,
                    true,
                    &ws.encoded,
                    e,
                    1,
                    &params[wh_end..layer.bias],
                    layer.outputs,
                    1,
                );
            }
            if l < last {
                crate::nn::relu(y);
            } else {
                match self.activation {
                    Activation::Sigmoid => y.iter_mut().for_each(|v| *v = sigmoid(*v)),
                    Activation::Relu => crate::nn::relu(y),
                    Activation::Linear => {}
                }
            }
        }
    }

    /// Backward pass after [`Self::forward`]: `ws.grad_a[..n·O]` holds dLoss/dOutput; the parameter
    /// gradients are added to `grad` (same layout as the parameters).
    pub fn backward(&self, ws: &mut Workspace, n: usize, grad: &mut [f32]) {
        self.backward_with(&self.params, ws, n, grad)
    }

    pub fn backward_with(&self, params: &[f32], ws: &mut Workspace, n: usize, grad: &mut [f32]) {
        self.backward_inner(params, ws, n, grad, false)
    }

    /// [`Self::backward_with`] that also leaves dLoss/dInput (n × E) in `ws.grad_a`: the gradient
    /// a representation that computes the inputs (the feature grid) passes on. Only for networks
    /// without skip connections (the input would have a second path).
    pub fn backward_to_input(&self, params: &[f32], ws: &mut Workspace, n: usize, grad: &mut [f32]) {
        assert!(self.layers.iter().all(|l| !l.skip), "backward_to_input: a network with skip connections");
        self.backward_inner(params, ws, n, grad, true)
    }

    fn backward_inner(&self, params: &[f32], ws: &mut Workspace, n: usize, grad: &mut [f32], to_input: bool) {
        let e = self.encoding.size();
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate().rev() {
            let y = &ws.activations[l][..n * layer.outputs];
            let dy = &mut ws.grad_a[..n * layer.outputs];
            if l < last {
                crate::nn::relu_backward(y, dy);
            } else {
                match self.activation {
                    Activation::Sigmoid => dy.iter_mut().zip(y).for_each(|(d, &v)| *d *= v * (1.0 - v)),
                    Activation::Relu => crate::nn::relu_backward(y, dy),
                    Activation::Linear => {}
                }
            }
            let x: &[f32] = if l == 0 { &ws.encoded[..n * e] } else { &ws.activations[l - 1][..n * layer.inputs] };
            let wh_end = layer.weight + layer.inputs * layer.outputs;
            let (g_w, g_rest) = grad[layer.weight..layer.bias + layer.outputs].split_at_mut(layer.bias - layer.weight);
            let (g_wh, g_we) = g_w.split_at_mut(layer.inputs * layer.outputs);
            let dx = if l > 0 || to_input { Some(&mut ws.grad_b[..n * layer.inputs]) } else { None };
            backward_raw(layer.inputs, layer.outputs, &params[layer.weight..wh_end], x, dy, n, dx, g_wh, Some(g_rest));
            if layer.skip {
                // dW_e += encᵀ · dy (the encoding needs no gradient).
                matmul(e, layer.outputs, n, g_we, layer.outputs, true, &ws.encoded, 1, e, dy, layer.outputs, 1);
            }
            if l > 0 || to_input {
                std::mem::swap(&mut ws.grad_a, &mut ws.grad_b);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(activation: &str, skip: usize) -> Config {
        Config {
            posenc_size: 3,
            posenc_scale: 1.7,
            layer_depth: 5,
            layer_width: 6,
            skip_connection: skip,
            layer_depth_2: 1,
            layer_width_2: 4,
            output_dimensions: 2,
            batch_size: 8,
            learning_rate: 1e-3,
            final_activation: activation.into(),
            log: "No log".into(),
            input_dimensions: Some(3),
            epochs: 1,
            restarts: 0,
            super_sampling: false,
            output_range: [0.05, 0.95],
        }
    }

    #[test]
    fn encoding_layout_and_attenuation() {
        let enc = Encoding::new(2, 3, 2.0);
        assert_eq!(enc.size(), 14);
        let mut att = vec![0.0; 6];
        enc.attenuation(&[0.0, 0.5], &mut att);
        assert_eq!(att[0], 1.0);
        // j = 2, axis 1: ω = 4, σ = 0.5 → exp(−½·0.25·16) = exp(−2).
        assert!((att[2 * 2 + 1] - (-2.0f32).exp()).abs() < 1e-6);
        let mut out = vec![0.0; 14];
        enc.encode(&[0.25, 0.5], &att, &mut out);
        assert_eq!(&out[..2], &[0.25, 0.5]);
        // j = 1 (ω = 2): sin block then cos block.
        assert!((out[2 + 4] - (0.5f32).sin()).abs() < 1e-6);
        assert!((out[2 + 4 + 2] - (0.5f32).cos()).abs() < 1e-6);
        assert!((out[2 + 8 + 1] - (2.0f32).sin() * (-2.0f32).exp()).abs() < 1e-6);
    }

    /// L = Σ c ⊙ output for a random batch; its parameter gradient must match central differences.
    #[test]
    fn whole_network_gradient_matches_finite_differences() {
        for (act, skip) in [("sigmoid", 2), ("linear", 4), ("relu", 0)] {
            let config = tiny(act, skip);
            let mut net = Network::new(&config, 3, 11);
            let mut rng = Pcg32::new(5, 1);
            for b in net.layers.iter().map(|l| (l.bias, l.outputs)).collect::<Vec<_>>() {
                for v in &mut net.params[b.0..b.0 + b.1] {
                    *v = rng.range(-0.3, 0.3) as f32;
                }
            }
            let n = 7;
            let mut ws = net.workspace(n);
            let e = net.encoding.size();
            let mut att = vec![0.0; 3 * config.posenc_size];
            for i in 0..n {
                let p = [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32];
                net.encoding.attenuation(&[0.01 * i as f32, 0.1, 0.0], &mut att);
                net.encoding.encode(&p, &att, &mut ws.encoded[i * e..(i + 1) * e]);
            }
            let o = net.outputs();
            let c: Vec<f32> = (0..n * o).map(|_| rng.range(-1.0, 1.0) as f32).collect();
            let loss = |net: &Network, params: &[f32], ws: &mut Workspace| -> f64 {
                net.forward_with(params, ws, n);
                ws.activations.last().unwrap()[..n * o].iter().zip(&c).map(|(&y, &k)| y as f64 * k as f64).sum()
            };
            net.forward(&mut ws, n);
            ws.grad_a[..n * o].copy_from_slice(&c);
            let mut grad = vec![0.0f32; net.params.len()];
            net.backward(&mut ws, n, &mut grad);
            let h = 1e-2f32;
            let base = loss(&net, &net.params, &mut ws);
            let (mut checked, mut nonzero, mut kinks) = (0, 0, 0);
            for i in (0..net.params.len()).step_by(3) {
                let mut p = net.params.clone();
                p[i] += h;
                let plus = loss(&net, &p, &mut ws);
                p[i] -= 2.0 * h;
                let minus = loss(&net, &p, &mut ws);
                let numeric = (plus - minus) / (2.0 * h as f64);
                let analytic = grad[i] as f64;
                // A ReLU kink inside [−h, h] makes the one-sided quotients disagree: skip those.
                let (fwd, bwd) = ((plus - base) / h as f64, (base - minus) / h as f64);
                if (fwd - bwd).abs() > 1e-2 * (1.0 + numeric.abs()) {
                    kinks += 1;
                    continue;
                }
                assert!(
                    (analytic - numeric).abs() <= 2e-3 * (1.0 + numeric.abs()),
                    "{act}/{skip}: param {i}: analytic {analytic} vs numeric {numeric}"
                );
                checked += 1;
                nonzero += (analytic.abs() > 1e-4) as usize;
            }
            assert!(checked > 50 && nonzero > checked / 4, "{act}: too few informative checks ({nonzero}/{checked})");
            assert!(kinks * 10 < checked, "{act}: {kinks} kinks in {checked} checks");
        }
    }

    #[test]
    fn skip_layers_read_the_encoding() {
        let config = tiny("linear", 2);
        let net = Network::new(&config, 3, 1);
        let e = net.encoding.size();
        let skips: Vec<usize> = net.layers.iter().enumerate().filter(|(_, l)| l.skip).map(|(i, _)| i).collect();
        assert_eq!(skips, vec![2, 4]); // after first-block layers 2 and 4 (of 5)
        assert_eq!(net.layers[2].bias - net.layers[2].weight, (6 + e) * 6);
        assert_eq!(net.parameter_count(), config.parameter_count(3));
    }
}
