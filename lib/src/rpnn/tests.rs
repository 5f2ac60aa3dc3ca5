use super::*;

fn random_model(seed: u64, scale: f32) -> M34 {
    let mut model = M34::zeros();
    let mut rng = Pcg32::new(seed, 7);
    for (name, _, values) in model.tensors_mut() {
        let bias = name.chars().next().unwrap().is_lowercase();
        for v in values.iter_mut() {
            *v = if bias { rng.range(0.01, 0.1) as f32 } else { rng.range(-1.0, 1.0) as f32 * scale };
        }
    }
    model
}

fn random_stencils(seed: u64, n: usize) -> Vec<f32> {
    let mut rng = Pcg32::new(seed, 9);
    (0..n * INPUTS).map(|_| rng.range(0.0, 8.0) as f32).collect()
}

/// m34 for one stencil, in f64, with the octant halves listed as in docs/rpnn.md §3.2.
fn naive(model: &M34, x: &[f32]) -> f64 {
    let dense = |layer: &Dense, v: &[f64], relu: bool| -> Vec<f64> {
        (0..layer.outputs)
            .map(|o| {
                let mut s = layer.bias.as_ref().map_or(0.0, |b| b[o] as f64);
                for (i, &vi) in v.iter().enumerate() {
                    s += vi * layer.weight[i * layer.outputs + o] as f64;
                }
                if relu { s.max(0.0) } else { s }
            })
            .collect()
    };
    let halves_z = [[0, 1, 2, 3, 4], [8, 7, 6, 5, 4]];
    let halves_y = [[0, 1], [2, 1]];
    let halves_x = [[0, 1, 2], [5, 4, 3]];
    let mut h = vec![0f64; STATE];
    for level in 0..LEVELS {
        let k = (1 << level) as f64;
        let mut u = Vec::new();
        for half_z in &halves_z {
            for half_y in &halves_y {
                for half_x in &halves_x {
                    let mut v = Vec::new();
                    for &z in half_z {
                        for &y in half_y {
                            for &xx in half_x {
                                for c in 0..2 {
                                    v.push(x[level * 324 + z * 36 + y * 12 + xx * 2 + c] as f64 * k / 128.0);
                                }
                            }
                        }
                    }
                    u.extend(dense(&model.w2, &dense(&model.w1, &v, true), true));
                }
            }
        }
        let ua = dense(&model.a, &u, false);
        let hp = dense(&model.p, &h, false);
        let a: Vec<f64> = ua.iter().zip(&hp).map(|(x, y)| (x + y).max(0.0)).collect();
        let aq = dense(&model.q, &a, false);
        h = aq.iter().zip(&h).map(|(x, y)| (x + y).max(0.0)).collect();
    }
    (0..OCTANTS)
        .map(|j| {
            let c = &h[j * 60..(j + 1) * 60];
            dense(&model.d3, &dense(&model.d2, &dense(&model.d1, c, true), true), true)[0]
        })
        .sum()
}

#[test]
fn parameter_count_is_the_references() {
    assert_eq!(M34::zeros().parameter_count(), 706_861);
    assert_eq!(PARAMETERS, 706_861);
    let total: usize = M34::zeros()
        .tensors()
        .iter()
        .map(|(_, s, v)| {
            assert_eq!(s.iter().product::<usize>(), v.len());
            v.len()
        })
        .sum();
    assert_eq!(total, 706_861);
    let names: Vec<&str> = M34::zeros().tensors().iter().map(|t| t.0).collect();
    assert_eq!(names, TENSOR_NAMES);
}

#[test]
fn octants_share_the_centre_planes_and_mirror() {
    let t = octant_table();
    assert_eq!(t[0][0], 0);
    // Octant 1 is x-high: its first element is (z 0, y 0, x 5, σs).
    assert_eq!(t[1][0], 10);
    // Octant 2 is y-high: (z 0, y 2, x 0); octant 4 z-high: (z 8, y 0, x 0).
    assert_eq!(t[2][0], 24);
    assert_eq!(t[4][0], 8 * 36);
    // The last element of octant 7 is (z 4, y 1, x 3, σa).
    assert_eq!(t[7][59], 4 * 36 + 12 + 6 + 1);
    let mut seen = [0usize; LEVEL_VALUES];
    t.iter().flatten().for_each(|&i| seen[i] += 1);
    for z in 0..9 {
        for y in 0..3 {
            for x in 0..6 {
                let want = (1 + (z == 4) as usize) * (1 + (y == 1) as usize);
                assert_eq!(seen[z * 36 + y * 12 + x * 2], want, "cell {z} {y} {x}");
            }
        }
    }
}

#[test]
fn forward_matches_a_naive_implementation() {
    let model = random_model(3, 0.08);
    let n = 5;
    let x = random_stencils(4, n);
    let got = model.predict(&x);
    let mut positive = 0;
    for i in 0..n {
        let want = naive(&model, &x[i * INPUTS..(i + 1) * INPUTS]);
        assert!((got[i] as f64 - want).abs() <= 1e-5 * want.abs().max(1e-3), "sample {i}: {} vs {want}", got[i]);
        positive += (want > 0.0) as usize;
    }
    assert!(positive >= 3, "most outputs should be positive for the comparison to mean something");
}

#[test]
fn batches_and_threads_do_not_change_the_result() {
    let model = random_model(5, 0.08);
    let n = BATCH + 37;
    let x = random_stencils(6, n);
    let all = model.predict(&x);
    let mut ws = Workspace::new(3);
    for i in [0, 200, n - 1] {
        let mut y = [0f32];
        model.forward(&x[i * INPUTS..(i + 1) * INPUTS], 1, &mut ws, &mut y);
        // gemm's blocking depends on the batch size, so the sums may round differently.
        assert!((y[0] - all[i]).abs() <= 1e-6 * all[i].abs(), "sample {i}: {} vs {}", y[0], all[i]);
    }
}

#[test]
fn init_is_truncated_normal_with_zero_biases() {
    let model = M34::init(1);
    for (name, _, values) in model.tensors() {
        if name.chars().next().unwrap().is_lowercase() {
            assert!(values.iter().all(|&v| v == 0.0), "{name} should be zero");
        } else {
            assert!(values.iter().all(|&v| v.abs() <= 0.012), "{name} exceeds 2σ");
            if values.len() > 1000 {
                let sd = (values.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / values.len() as f64).sqrt();
                // A normal truncated at ±2σ has SD 0.8796σ.
                assert!((sd / 0.006 - 0.8796).abs() < 0.02, "{name}: SD {sd}");
            }
        }
    }
    assert_eq!(M34::init(1), M34::init(1));
    assert_ne!(M34::init(1), M34::init(2));
}

/// The loss Σ_b c_b·y_b for the finite-difference test, in f64 (the naive pass), so that a small
/// step neither drowns in f32 rounding nor crosses many ReLU kinks.
fn loss(model: &M34, x: &[f32], c: &[f32]) -> f64 {
    c.iter().enumerate().map(|(b, &c)| naive(model, &x[b * INPUTS..(b + 1) * INPUTS]) * c as f64).sum()
}

#[test]
fn backward_matches_finite_differences() {
    let model = random_model(8, 0.08);
    let n = 3;
    let x = random_stencils(9, n);
    let c = [1.0f32, -0.5, 0.75];
    let mut ws = Workspace::new(n);
    let mut y = vec![0f32; n];
    model.forward(&x, n, &mut ws, &mut y);
    assert!(y.iter().all(|&v| v > 0.0), "all outputs should be active: {y:?}");
    let mut grads = M34::zeros();
    model.backward(&mut ws, n, &c, &mut grads);
    let mut rng = Pcg32::new(10, 0);
    let (mut checked, mut kinks) = (0, 0);
    let analytic: Vec<(String, Vec<f32>)> =
        grads.tensors().iter().map(|(n, _, v)| (n.to_string(), v.to_vec())).collect();
    for (t, (name, g)) in analytic.iter().enumerate() {
        let picks: Vec<usize> = (0..3).map(|_| rng.next_u32() as usize % g.len()).chain([g.len() - 1]).collect();
        for i in picks {
            // Central differences at two steps; where they disagree a ReLU kink lies within the
            // step and the entry is skipped (counted). The weights are f32: divide by the true step.
            let w = model.tensors()[t].2[i];
            let numeric = |step: f32| {
                let (wp, wm) = (w + step, w - step);
                let mut plus = model.clone();
                plus.tensors_mut()[t].2[i] = wp;
                let mut minus = model.clone();
                minus.tensors_mut()[t].2[i] = wm;
                (loss(&plus, &x, &c) - loss(&minus, &x, &c)) / (wp as f64 - wm as f64)
            };
            let (n1, n2) = (numeric(1e-5), numeric(4e-6));
            if (n1 - n2).abs() > 1e-3 * n1.abs() + 1e-7 {
                kinks += 1;
                continue;
            }
            let a = g[i] as f64;
            assert!((a - n1).abs() <= 1e-3 * n1.abs() + 1e-6, "{name}[{i}]: analytic {a} vs numeric {n1}");
            checked += 1;
        }
        assert!(g.iter().any(|&v| v != 0.0), "{name}: gradient all zero");
    }
    assert!(checked >= 15 * 4 - 6 && kinks <= 6, "checked {checked}, skipped at kinks {kinks}");
}

#[test]
fn input_gradient_matches_finite_differences() {
    let model = random_model(8, 0.08);
    let n = 2;
    let x = random_stencils(14, n);
    let c = [0.8f32, -1.3];
    let mut ws = Workspace::new(n);
    let mut y = vec![0f32; n];
    model.forward(&x, n, &mut ws, &mut y);
    assert!(y.iter().all(|&v| v > 0.0), "all outputs should be active: {y:?}");
    let mut dx = vec![f32::NAN; n * INPUTS];
    model.input_gradient(&mut ws, n, &c, &mut dx);
    // Entries of every level, the centre planes (shared by two octants) among them.
    let mut rng = Pcg32::new(15, 0);
    let mut picks: Vec<usize> = (0..40).map(|_| rng.next_u32() as usize % (n * INPUTS)).collect();
    for level in [0, 4, 8] {
        let centre = level * LEVEL_VALUES + ((4 * PATCH[1] + 1) * PATCH[2] + 2) * VALUES_PER_CELL;
        picks.extend([centre, centre + 1, INPUTS + centre]);
    }
    let (mut checked, mut kinks) = (0, 0);
    for i in picks {
        let numeric = |step: f32| {
            let (mut plus, mut minus) = (x.clone(), x.clone());
            plus[i] += step;
            minus[i] -= step;
            (loss(&model, &plus, &c) - loss(&model, &minus, &c)) / (plus[i] as f64 - minus[i] as f64)
        };
        let (n1, n2) = (numeric(1e-3), numeric(4e-4));
        if (n1 - n2).abs() > 1e-3 * n1.abs() + 1e-7 {
            kinks += 1;
            continue;
        }
        let a = dx[i] as f64;
        assert!((a - n1).abs() <= 1e-3 * n1.abs() + 1e-6, "dx[{i}]: analytic {a} vs numeric {n1}");
        checked += 1;
    }
    assert!(checked >= 45 && kinks <= 4, "checked {checked}, skipped at kinks {kinks}");
    assert!(dx.iter().all(|v| v.is_finite()) && dx.iter().filter(|&&v| v != 0.0).count() > n * INPUTS / 2);
    // The weights' pass and the inputs' pass leave the same workspace and agree on the outputs.
    let mut grads = M34::zeros();
    model.backward(&mut ws, n, &c, &mut grads);
    let mut again = vec![0f32; n * INPUTS];
    model.input_gradient(&mut ws, n, &c, &mut again);
    assert_eq!(again, dx, "the input gradient depends on what ran before it");
}

#[test]
fn mse_gradient_splits_batches_and_matches_one_backward_pass() {
    let model = random_model(11, 0.08);
    let n = BATCH + 20; // two parallel chunks
    let x = random_stencils(12, n);
    let mut rng = Pcg32::new(13, 0);
    let targets: Vec<f32> = (0..n).map(|_| rng.range(0.0, 2.0) as f32).collect();
    let mut grads = M34::init(99); // overwritten, not accumulated
    let loss = model.mse_gradient(&x, &targets, &mut grads);
    // One workspace for the whole batch.
    let mut ws = Workspace::new(n);
    let mut y = vec![0f32; n];
    model.forward(&x, n, &mut ws, &mut y);
    let want_loss = y.iter().zip(&targets).map(|(&y, &t)| (y as f64 - t as f64).powi(2)).sum::<f64>() / n as f64;
    assert!((loss - want_loss).abs() <= 1e-6 * want_loss, "{loss} vs {want_loss}");
    let dy: Vec<f32> = y.iter().zip(&targets).map(|(&y, &t)| 2.0 * (y - t) / n as f32).collect();
    let mut want = M34::zeros();
    model.backward(&mut ws, n, &dy, &mut want);
    for ((name, _, g), (_, _, w)) in grads.tensors().into_iter().zip(want.tensors()) {
        let scale = w.iter().map(|v| v.abs()).fold(0f32, f32::max);
        assert!(scale > 0.0, "{name}: zero gradient");
        for (i, (a, b)) in g.iter().zip(w).enumerate() {
            assert!((a - b).abs() <= 1e-4 * scale, "{name}[{i}]: {a} vs {b}");
        }
    }
}

/// The gradient and the predictions are bit-identical on 1, 2 and 3 threads: the chunks depend on
/// the batch size alone and their gradients are summed in chunk order.
#[test]
fn results_do_not_depend_on_the_thread_count() {
    let model = random_model(14, 0.08);
    let n = 2 * BATCH + 77; // three chunks
    let x = random_stencils(15, n);
    let mut rng = Pcg32::new(16, 0);
    let targets: Vec<f32> = (0..n).map(|_| rng.range(0.0, 2.0) as f32).collect();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut grads = M34::zeros();
            let loss = model.mse_gradient(&x, &targets, &mut grads);
            (loss, grads, model.predict(&x))
        })
    };
    let one = run(1);
    for threads in [2, 3] {
        let other = run(threads);
        assert_eq!(one.0.to_bits(), other.0.to_bits(), "loss on {threads} threads");
        assert!(one.1 == other.1, "gradient on {threads} threads");
        assert!(one.2 == other.2, "predictions on {threads} threads");
    }
}

/// The bf16 pass on AMX (where the machine has it) stays within bf16's rounding of the f32 pass:
/// every product's inputs rounded to 8 significant bits, the sums and the residual state in f32.
#[test]
fn bf16_pass_follows_the_f32_pass() {
    let model = random_model(17, 0.08);
    let Some(fast) = M34Bf16::new(&model) else {
        eprintln!("skipped: no AMX-BF16 on this machine");
        return;
    };
    let n = BATCH + 45; // a full chunk and a padded one
    let x = random_stencils(18, n);
    let want = model.predict(&x);
    let mut got = vec![0f32; n];
    fast.predict_into(&x, &mut got);
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
    let diff: Vec<f64> = want.iter().zip(&got).map(|(a, b)| (*a as f64 - *b as f64).abs()).collect();
    let max = diff.iter().fold(0f64, |m, &d| m.max(d));
    let rms = (diff.iter().map(|d| d * d).sum::<f64>() / n as f64).sqrt();
    eprintln!("bf16 against f32: max {max:.3e}, RMS {rms:.3e}, outputs up to {scale:.3}");
    assert!(scale > 0.1, "the outputs should be active for the comparison to mean something");
    assert!(max <= 1e-2 * scale && rms <= 3e-3 * scale, "bf16 differs from f32: max {max}, RMS {rms} of {scale}");
    // Thread-independent like the f32 pass.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut one = vec![0f32; n];
    pool.install(|| fast.predict_into(&x, &mut one));
    assert!(one == got, "bf16 predictions depend on the thread count");
}
