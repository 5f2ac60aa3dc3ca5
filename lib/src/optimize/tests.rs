use super::*;
use crate::materials::{BLACK, CYAN, MAGENTA, Materials, WHITE, YELLOW};
use crate::rng::Pcg32;
use crate::rpnn::M34;
use crate::volume::PRINTER_VOXEL_MM_XYZ;

/// A small print: a white block with a two-colour top, air above it.
fn block() -> Volume {
    let shape = [22, 10, 14];
    let mut volume = Volume::filled(shape, AIR, PRINTER_VOXEL_MM_XYZ);
    for z in 0..18 {
        for y in 0..shape[1] {
            for x in 0..shape[2] {
                let i = volume.index(z, y, x);
                volume.labels[i] = if z >= 15 { if (x / 4 + y / 3) % 2 == 0 { CYAN } else { MAGENTA } } else { WHITE };
            }
        }
    }
    volume
}

fn shipped_model() -> M34 {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/models/m34");
    crate::rpnn::load_model(&dir).unwrap().0
}

fn top(volume: &Volume, depth_mm: f64) -> Layout {
    Layout::new(volume, Path::new("block"), Face::new(0, true), depth_mm).unwrap()
}

/// The block, its top 0.1 mm as the variables, the shipped m34 and thesis Table 3.1: what a
/// problem on the block borrows.
fn block_problem_parts() -> (Volume, Layout, M34, Materials) {
    let volume = block();
    let layout = top(&volume, 0.1);
    (volume, layout, shipped_model(), Materials::thesis_table())
}

#[test]
fn the_layout_is_the_columns_below_the_face() {
    let volume = block();
    // 0.1 mm at 0.027 mm layers: centres at 0.0135, 0.0405, 0.0675, 0.0945 mm, so 4 layers.
    let layout = top(&volume, 0.1);
    assert_eq!(layout.positions.len(), 10 * 14);
    assert!(layout.positions.iter().all(|p| p[0] == 17));
    assert_eq!(layout.variables.len(), 4 * 10 * 14);
    for (&v, &c) in layout.variables.iter().zip(&layout.column) {
        let p = layout.positions[c as usize];
        let (z, y, x) = (v / (10 * 14), v / 14 % 10, v % 14);
        assert!([y, x] == [p[1], p[2]] && (14..=17).contains(&z), "variable {v} in the column of {p:?}");
    }
    assert!(layout.variables.windows(2).all(|w| w[0] < w[1]));
    // Bad depths are refused with the setting named; a face nobody sees names the volume.
    let bad = Layout::new(&volume, Path::new("block"), Face::new(0, true), 0.01).unwrap_err().to_string();
    assert!(bad.contains("depth") && bad.contains("reaches no voxel"), "{bad}");
    assert!(Layout::new(&volume, Path::new("block"), Face::new(0, true), f64::NAN).is_err());
    let empty = Volume::filled([4, 4, 4], AIR, PRINTER_VOXEL_MM_XYZ);
    let none = Layout::new(&empty, Path::new("empty.npy"), Face::new(0, false), 1.0).unwrap_err().to_string();
    assert!(none.contains("empty.npy") && none.contains("-z"), "{none}");
}

#[test]
fn the_target_is_stretched_over_the_face() {
    let volume = block();
    let layout = top(&volume, 0.05);
    // A 2 × 2 image: left column black, right column white; the top row red in its left pixel.
    let mut image = Rgb8::new(2, 2, [0, 0, 0]);
    image.set(1, 0, [255, 255, 255]);
    image.set(1, 1, [255, 255, 255]);
    image.set(0, 0, [255, 0, 0]);
    let target = target_appearance(&image, &layout);
    for (p, t) in layout.positions.iter().zip(&target) {
        assert!(t.iter().all(|v| (0.0..=1.0).contains(v)));
        // Seen from +z, x runs right and y up: the far-left columns are black or red, the
        // far-right white, and red sits at high y (the image's top).
        if p[2] == 0 {
            assert_eq!(t[1], 0.0, "{p:?}: {t:?}");
            assert!(
                if p[1] == 9 {
                    t[0] == 1.0
                } else if p[1] == 0 {
                    t[0] == 0.0
                } else {
                    true
                },
                "{p:?}: {t:?}"
            );
        }
        if p[2] == 13 {
            assert_eq!(*t, [1.0; 3], "{p:?}");
        }
    }
    let mapped = media_relative(&target, [0.02, 0.03, 0.04], [0.8, 0.7, 0.6]);
    assert!(mapped.iter().all(|m| (0.02..=0.8).contains(&m[0]) && (0.04..=0.6).contains(&m[2])));
}

#[test]
fn discretizing_keeps_the_fractions_and_the_rest_of_the_volume() {
    let volume = block();
    let layout = top(&volume, 0.1);
    let fractions = vec![[0.5, 0.0, 0.25, 0.0, 0.25]; layout.variables.len()];
    let out = discretize(&volume, &layout, &fractions);
    let variable: std::collections::HashSet<usize> = layout.variables.iter().copied().collect();
    let mut counts = [0usize; 256];
    for (i, (&a, &b)) in volume.labels.iter().zip(&out.labels).enumerate() {
        if variable.contains(&i) {
            counts[b as usize] += 1;
        } else {
            assert_eq!(a, b, "voxel {i} is not a variable but changed");
        }
    }
    let n = layout.variables.len() as f64;
    for (ink, want) in [(CYAN, 0.5), (YELLOW, 0.25), (WHITE, 0.25), (MAGENTA, 0.0), (BLACK, 0.0)] {
        assert!((counts[ink as usize] as f64 / n - want).abs() < 0.03, "ink {ink}: {} of {n}", counts[ink as usize]);
    }
}

#[test]
fn softmax_is_stable_and_its_backward_matches_finite_differences() {
    let p = softmax(&[1000.0, -1000.0, 0.0, 999.0, f32::MIN]);
    assert!(p[0].iter().all(|v| v.is_finite()) && (p[0].iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let logits = [0.3f32, -1.2, 0.8, 0.1, -0.4];
    let g = [[0.7, -0.2, 1.5, 0.3, -0.9]];
    let loss = |l: &[f32]| -> f64 { softmax(l)[0].iter().zip(&g[0]).map(|(p, g)| p * g).sum() };
    let analytic = softmax_backward(&softmax(&logits), &g);
    for m in 0..5 {
        let (mut plus, mut minus) = (logits, logits);
        plus[m] += 1e-3;
        minus[m] -= 1e-3;
        let numeric = (loss(&plus) - loss(&minus)) / (plus[m] as f64 - minus[m] as f64);
        assert!((analytic[m] as f64 - numeric).abs() < 1e-5, "logit {m}: {} vs {numeric}", analytic[m]);
    }
}

/// The end-to-end gradient (fractions → stencils → m34 → CIELAB loss) against central
/// differences of the loss itself.
#[test]
fn the_gradient_matches_finite_differences() {
    let (volume, layout, model, materials) = block_problem_parts();
    let target = vec![[0.3, 0.2, 0.1]; layout.positions.len()];
    let problem = Problem::new(&volume, &materials, &model, &layout, target);
    let mut rng = Pcg32::new(3, 1);
    let fractions: Vec<[f64; 5]> = (0..layout.variables.len())
        .map(|_| {
            let raw: [f64; 5] = std::array::from_fn(|_| rng.range(0.1, 1.0));
            let sum: f64 = raw.iter().sum();
            raw.map(|v| v / sum)
        })
        .collect();
    let at = problem.evaluate(&fractions, Relaxation::Continuous, true);
    assert!(at.loss.is_finite() && at.loss > 0.0);
    assert!(at.appearance.iter().flatten().all(|v| v.is_finite()));
    let (mut checked, mut kinks) = (0, 0);
    for _ in 0..12 {
        let i = rng.next_u32() as usize % fractions.len();
        let m = rng.next_u32() as usize % 5;
        let numeric = |h: f64| {
            let (mut plus, mut minus) = (fractions.clone(), fractions.clone());
            plus[i][m] += h;
            minus[i][m] -= h;
            (problem.evaluate(&plus, Relaxation::Continuous, false).loss
                - problem.evaluate(&minus, Relaxation::Continuous, false).loss)
                / (2.0 * h)
        };
        // m34 runs in f32, so a step below 1e-3 drowns in its rounding, and one above 1e-2
        // feels the curvature (the differences converge on the gradient from 0.04 down to 0.0025
        // and scatter below). Where the two disagree a ReLU kink lies within the step, and the
        // entry is skipped (counted).
        let (n1, n2) = (numeric(0.005), numeric(0.0025));
        if (n1 - n2).abs() > 0.02 * n1.abs().max(1e-3) {
            kinks += 1;
            continue;
        }
        let a = at.gradient[i][m];
        assert!((a - n1).abs() <= 0.02 * n1.abs().max(1e-3), "variable {i} ink {m}: analytic {a} vs numeric {n1}");
        checked += 1;
    }
    assert!(checked >= 9 && kinks <= 3, "checked {checked}, skipped at kinks {kinks}");
}

#[test]
fn descent_lowers_the_loss_and_the_discrete_prediction_is_config_a() {
    let (volume, layout, model, materials) = block_problem_parts();
    let target = vec![[0.15, 0.25, 0.35]; layout.positions.len()];
    let problem = Problem::new(&volume, &materials, &model, &layout, target);
    let start = vec![[0.0, 0.0, 0.0, 0.0, 1.0]; layout.variables.len()];
    let mut losses = Vec::new();
    let (best, evaluation) =
        optimize(&problem, &start, Settings { iterations: 6, learning_rate: 0.2, straight_through: 0 }, |_, r, e| {
            assert_eq!(r, Relaxation::Continuous);
            losses.push(e.loss)
        });
    assert_eq!(losses.len(), 7);
    assert!(losses.windows(2).all(|w| w[1] < w[0]) && evaluation.loss < 0.8 * losses[0], "losses {losses:?}");
    assert_eq!(evaluation.loss, losses.iter().cloned().fold(f64::INFINITY, f64::min));
    assert!(best.iter().all(|p| (p.iter().sum::<f64>() - 1.0).abs() < 1e-9));
    // The discrete print's prediction through the field equals Config A's pipeline.
    let print = discretize(&volume, &layout, &best);
    let predicted = problem.predict_volume(&print);
    let exact = crate::stencil::BoxStencils::new(&print, &materials).unwrap();
    let x = crate::stencil::compute_stencils(&layout.positions, &exact);
    let config_a = model.predict(&x);
    for (p, a) in predicted.appearance.iter().flatten().zip(&config_a) {
        assert!((p - a).abs() <= 1e-5 * a.abs().max(1e-2), "{p} vs Config A's {a}");
    }
}

#[test]
fn straight_through_evaluates_the_print_and_descends() {
    let (volume, layout, model, materials) = block_problem_parts();
    let target = vec![[0.15, 0.25, 0.35]; layout.positions.len()];
    let problem = Problem::new(&volume, &materials, &model, &layout, target);
    let start = vec![[0.1, 0.2, 0.1, 0.0, 0.6]; layout.variables.len()];
    // Its loss is the loss of the discrete print the fractions make.
    let at = problem.evaluate(&start, Relaxation::StraightThrough, true);
    let print = problem.predict_volume(&discretize(&volume, &layout, &start));
    assert_eq!(at.appearance, print.appearance);
    // The same terms, summed per chunk with the gradient and in one run without.
    assert!((at.loss - print.loss).abs() <= 1e-12 * print.loss);
    assert!(at.gradient.iter().flatten().all(|g| g.is_finite()) && at.gradient.iter().flatten().any(|&g| g != 0.0));
    let mut losses = Vec::new();
    let settings = Settings { iterations: 5, learning_rate: 0.3, straight_through: 6 };
    let (best, evaluation) = optimize(&problem, &start, settings, |_, r, e| {
        assert_eq!(r, Relaxation::StraightThrough);
        losses.push(e.loss)
    });
    assert!(evaluation.loss < 0.9 * losses[0], "losses {losses:?}");
    assert_eq!(problem.predict_volume(&discretize(&volume, &layout, &best)).appearance, evaluation.appearance);
}

#[test]
fn a_straight_through_end_follows_the_continuous_descent() {
    let settings = Settings { iterations: 5, learning_rate: 0.1, straight_through: 2 };
    let phases: Vec<Relaxation> = (0..=5).map(|i| settings.relaxation(i)).collect();
    use Relaxation::{Continuous as C, StraightThrough as S};
    assert_eq!(phases, [C, C, C, C, S, S]);
    assert_eq!(Settings { straight_through: 99, ..settings }.relaxation(0), S);
    assert_eq!(Settings { straight_through: 0, ..settings }.relaxation(5), C);
}

/// Refinement starts from a discrete print, never raises its loss, changes only variables (to
/// printing materials), and its evaluation is the returned print's.
#[test]
fn refinement_lowers_the_loss_of_the_print_and_keeps_it_a_print() {
    let (volume, layout, model, materials) = block_problem_parts();
    // A target the block's cyan and magenta top cannot show as it is.
    let target: Vec<[f64; 3]> =
        layout.positions.iter().map(|p| if p[2] < 7 { [0.45, 0.30, 0.12] } else { [0.10, 0.35, 0.30] }).collect();
    let problem = Problem::new(&volume, &materials, &model, &layout, target);
    let start = discretize(&volume, &layout, &vec![[0.2, 0.2, 0.2, 0.0, 0.4]; layout.variables.len()]);
    let before = problem.predict_volume(&start);
    let mut rounds = Vec::new();
    let settings = RefineSettings { rounds: 4, ..RefineSettings::default() };
    let (print, evaluation) = refine(&problem, start.clone(), settings, |r| rounds.push(r.clone()));
    assert_eq!(rounds.len(), 5, "the start and 4 rounds: {rounds:?}");
    // The same terms, summed per chunk with the gradient and in one run without.
    assert!((rounds[0].loss - before.loss).abs() <= 1e-12 * before.loss);
    assert!(rounds.windows(2).all(|w| w[1].loss <= w[0].loss), "{rounds:?}");
    for w in rounds.windows(2) {
        let r = &w[1];
        assert!(r.kept <= r.proposed && r.proposed > 0, "{r:?}");
        // A refused round leaves the print, and so its loss, as it was.
        assert!(r.accepted || r.loss == w[0].loss, "{r:?}");
    }
    assert!(evaluation.loss < 0.97 * before.loss, "refined {} from {}", evaluation.loss, before.loss);
    assert_eq!(problem.predict_volume(&print).appearance, evaluation.appearance);
    assert!(evaluation.gradient.is_empty());
    let variable: std::collections::HashSet<usize> = layout.variables.iter().copied().collect();
    let mut changed = 0;
    for (i, (&a, &b)) in start.labels.iter().zip(&print.labels).enumerate() {
        if a != b {
            assert!(variable.contains(&i) && INKS.contains(&b), "voxel {i}: {a} -> {b}");
            changed += 1;
        }
    }
    assert!(changed > 0);
    // No rounds: the print and its prediction as they were.
    let (same, unchanged) = refine(&problem, start.clone(), RefineSettings::default(), |_| {});
    assert_eq!(same.labels, start.labels);
    assert_eq!(unchanged.appearance, before.appearance);
}
