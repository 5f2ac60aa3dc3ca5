//! optimize-print and measure-mixtures end to end on a tiny print (issue 15), and their refusals
//! of bad input: each names the file or the setting, exits 1 and leaves no output.

mod common;

use common::*;
use printvol::io::npy::read_array;
use printvol::materials::{AIR, CYAN, WHITE, YELLOW};
use printvol::optimize::report::{Report, Summary};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use std::path::{Path, PathBuf};

const OPTIMIZE: &str = env!("CARGO_BIN_EXE_optimize-print");
const MIXTURES: &str = env!("CARGO_BIN_EXE_measure-mixtures");
const RENDER: &str = env!("CARGO_BIN_EXE_mc-render");

/// A 1 × 1 × 0.4 mm white block with a cyan/yellow top, air above and around.
fn tiny_print(dir: &Path) -> PathBuf {
    let shape = [18, 16, 28];
    let mut volume = Volume::filled(shape, AIR, PRINTER_VOXEL_MM_XYZ);
    for z in 1..16 {
        for y in 2..14 {
            for x in 2..26 {
                let i = volume.index(z, y, x);
                volume.labels[i] = if z >= 13 { if x < 14 { CYAN } else { YELLOW } } else { WHITE };
            }
        }
    }
    let path = dir.join("tiny.npy");
    volume.save(&path, None).unwrap();
    path
}

fn target_image(dir: &Path) -> PathBuf {
    let mut image = printvol::io::png::Rgb8::new(4, 2, [200, 60, 40]);
    image.set(3, 1, [30, 90, 220]);
    let path = dir.join("target.png");
    printvol::io::png::write_png(&path, &image).unwrap();
    path
}

/// The five solid materials on small slabs, at few samples: enough for a baseline.
fn mixtures(dir: &Path) -> PathBuf {
    let path = dir.join("mixtures.json");
    run_ok(
        MIXTURES,
        &[
            "--steps",
            "1",
            "--slab-mm",
            "1x1x0.3",
            "--patch-mm",
            "0.5",
            "--spp",
            "8",
            "--quiet",
            "-o",
            path.to_str().unwrap(),
        ],
    );
    path
}

fn model() -> String {
    repo_root().join("data/models/m34").display().to_string()
}

#[test]
fn a_tiny_print_is_optimised_and_judged() {
    let dir = tempfile::tempdir().unwrap();
    let (volume, target, table) = (tiny_print(dir.path()), target_image(dir.path()), mixtures(dir.path()));
    let out = dir.path().join("opt");
    let args = [
        "--volume",
        volume.to_str().unwrap(),
        "--target",
        target.to_str().unwrap(),
        "--model",
        &model(),
        "--mixtures",
        table.to_str().unwrap(),
        "--iterations",
        "3",
        "--learning-rate",
        "0.3",
        "--depth-mm",
        "0.2",
        "--judge-stride",
        "2",
        "--naive-steps",
        "3",
        "--refine",
        "2",
        "--quiet",
        "-o",
        out.to_str().unwrap(),
    ];
    run_ok(OPTIMIZE, &args);
    let summary: Summary = printvol::io::json::read_json(&out.join("optimize.json")).unwrap();
    // The top face: 12 × 24 voxels; 0.2 mm = 7 layers of 0.027 mm (centres up to 0.1755 mm).
    assert_eq!(summary.positions, 12 * 24);
    assert_eq!(summary.variables, 7 * 12 * 24);
    assert_eq!(summary.judged, 6 * 12);
    assert_eq!(summary.naive_steps, 3);
    // 3 steps and the last point, then the discretised print and 2 rounds of refinement.
    assert_eq!(summary.history.len(), 4 + 3);
    assert!(summary.history.iter().all(|h| h.loss.is_finite() && h.de2000.is_finite()));
    assert_eq!(summary.refine_rounds, 2);
    let rounds = &summary.history[4..];
    assert!(rounds.iter().all(|h| h.relaxation == "discrete" && h.swaps.is_some()), "{rounds:?}");
    assert!(rounds.windows(2).all(|w| w[1].loss <= w[0].loss), "{rounds:?}");
    assert_eq!(summary.predicted_de2000_discretized, Some(rounds[0].de2000));
    assert_eq!(summary.predicted_de2000_optimized, rounds[2].de2000);
    assert!(summary.predicted_de2000_relaxed <= summary.history[0].de2000 + 1e-9);
    let original = Volume::load(&volume).unwrap();
    for name in ["optimized_discrete_volume.gz", "naive_discrete_volume.gz"] {
        let print = Volume::load(&out.join(name)).unwrap();
        assert_eq!(print.shape, original.shape);
        // Only the top 7 layers of the block change, and only between printing materials.
        for (i, (&a, &b)) in original.labels.iter().zip(&print.labels).enumerate() {
            let z = i / (16 * 28);
            if a == AIR || z < 9 {
                assert_eq!(a, b, "{name}: voxel {i} (z {z}) changed");
            }
        }
    }
    let positions = read_array::<i32>(&out.join("positions.npy")).unwrap();
    assert_eq!(positions.shape, vec![12 * 24, 3]);
    for name in ["target.npy", "predicted_relaxed.npy", "predicted_optimized.npy", "predicted_naive.npy"] {
        let a = read_array::<f32>(&out.join(name)).unwrap();
        assert_eq!(a.shape, vec![12 * 24, 3], "{name}");
        assert!(a.data.iter().all(|v| v.is_finite() && *v >= 0.0), "{name}");
    }
    // The judge: mc-render at the judged positions, then the report.
    for print in ["optimized", "naive"] {
        let volume = out.join(format!("{print}_discrete_volume.gz"));
        let mc = out.join(format!("{print}_mc.npy"));
        run_ok(
            RENDER,
            &[
                "--volume",
                volume.to_str().unwrap(),
                "--positions",
                out.join("judged_positions.npy").to_str().unwrap(),
                "--spp",
                "16",
                "--quiet",
                "-o",
                mc.to_str().unwrap(),
            ],
        );
    }
    run_ok(OPTIMIZE, &["report", "--dir", out.to_str().unwrap(), "--quiet"]);
    let report: Report = printvol::io::json::read_json(&out.join("report.json")).unwrap();
    assert_eq!(report.voxels, 6 * 12);
    for v in [report.de2000_mc_naive, report.de2000_mc_optimized, report.de2000_pred_vs_mc_optimized] {
        assert!(v.is_finite() && v > 0.0, "{report:?}");
    }
    assert!(report.mc_naive.p95 >= report.mc_naive.mean * 0.5);
    // The table's quantisation: every judged target against the mixture nearest it, searched here
    // over the whole table the baseline picked from (the measured steps of 1, interpolated to 1/3 in
    // K/S, the default).
    let measured = printvol::optimize::MixtureTable::load(&summary.mixtures).unwrap();
    assert_eq!(summary.naive_interpolation.as_deref(), Some("ks"));
    let table = measured.refined(3, printvol::optimize::Interpolation::KubelkaMunk, &summary.mixtures).unwrap();
    assert_eq!(table.mixtures.len(), 35); // C(7, 4)
    let target = read_array::<f32>(&out.join("target.npy")).unwrap().data;
    let judged = read_array::<i32>(&out.join("judged.npy")).unwrap().data;
    let lab = |rgb: [f64; 3]| printvol::metrics::color::linear_rgb_to_lab(rgb);
    let nearest: Vec<f64> = judged
        .iter()
        .map(|&i| {
            let t = lab(std::array::from_fn(|c| target[3 * i as usize + c] as f64));
            table
                .mixtures
                .iter()
                .map(|m| printvol::metrics::color::delta_e2000(t, lab(m.appearance)))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let mean = nearest.iter().sum::<f64>() / nearest.len() as f64;
    // The report holds the table's appearances as f32, like the other arrays it compares.
    assert!((report.naive_table.mean - mean).abs() < 1e-5, "{:?} vs {mean}", report.naive_table);
    assert!(out.join("optimize.png").exists());
}

#[test]
fn bad_input_is_refused_by_name_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (volume, target, table) = (tiny_print(dir.path()), target_image(dir.path()), mixtures(dir.path()));
    let out = dir.path().join("opt");
    let model = model();
    let run_with = |volume: &Path, target: &Path, table: &Path, extra: &[&str], needle: &str| {
        let mut args = vec![
            "--volume",
            volume.to_str().unwrap(),
            "--target",
            target.to_str().unwrap(),
            "--model",
            &model,
            "--mixtures",
            table.to_str().unwrap(),
            "--iterations",
            "1",
            "--quiet",
            "-o",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        assert_fails_cleanly(OPTIMIZE, &args, needle, Some(&out));
    };
    let run =
        |volume: &Path, target: &Path, extra: &[&str], needle: &str| run_with(volume, target, &table, extra, needle);
    // Target images: unreadable, empty, not RGB.
    let garbage = dir.path().join("garbage.png");
    std::fs::write(&garbage, b"not a png at all").unwrap();
    run(&volume, &garbage, &[], "garbage.png");
    let missing = dir.path().join("missing.png");
    run(&volume, &missing, &[], "missing.png");
    let grey = dir.path().join("grey.png");
    image::GrayImage::from_pixel(3, 3, image::Luma([90])).save(&grey).unwrap();
    run(&volume, &grey, &[], "not an 8-bit RGB image");
    // A face with no surface voxels: an all-air volume.
    let air = dir.path().join("air.npy");
    Volume::filled([6, 6, 6], AIR, PRINTER_VOXEL_MM_XYZ).save(&air, None).unwrap();
    run(&air, &target, &[], "air.npy");
    // A depth that reaches no voxel, and more than one face.
    run(&volume, &target, &["--depth-mm", "0.01"], "reaches no voxel");
    run(&volume, &target, &["--faces", "+z,-x"], "exactly one face");
    // A baseline grid past the finest the interpolation makes.
    run(&volume, &target, &["--naive-steps", "40"], "--naive-steps");
    run(&volume, &target, &["--naive-steps", "2", "--naive-interpolation", "cubic"], "--naive-interpolation");
    // Labels the materials file lacks.
    let mut odd = Volume::load(&volume).unwrap();
    let i = odd.index(5, 5, 5);
    odd.labels[i] = 9;
    let odd_path = dir.path().join("odd.npy");
    odd.save(&odd_path, None).unwrap();
    run(&odd_path, &target, &[], "odd.npy");
    // A volume whose descent would need more memory than the allocation limit allows.
    let limited = std::process::Command::new(OPTIMIZE)
        .args(["--volume", volume.to_str().unwrap(), "--target", target.to_str().unwrap(), "--model", &model])
        .args(["--mixtures", table.to_str().unwrap(), "--quiet", "-o", out.to_str().unwrap()])
        .env("PRINTVOL_MAX_ALLOCATION_BYTES", "1M")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&limited.stderr);
    assert_eq!(limited.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("tiny.npy") && stderr.contains("allocation limit"), "{stderr}");
    assert!(!out.exists());
    // A run that would replace the volume it reads (a print of an earlier run, rerun in place).
    let again = dir.path().join("again");
    std::fs::create_dir_all(&again).unwrap();
    let earlier = again.join("optimized_discrete_volume.gz");
    Volume::load(&volume).unwrap().save(&earlier, None).unwrap();
    let args = [
        "--volume",
        earlier.to_str().unwrap(),
        "--target",
        target.to_str().unwrap(),
        "--model",
        &model,
        "--mixtures",
        table.to_str().unwrap(),
        "--quiet",
        "-o",
        again.to_str().unwrap(),
    ];
    assert_fails_cleanly(OPTIMIZE, &args, "refusing to overwrite an input", None);
    assert!(earlier.exists());
    // A mixture table without solid white.
    let mut broken: serde_json::Value = printvol::io::json::read_json(&table).unwrap();
    broken["mixtures"].as_array_mut().unwrap().retain(|m| m["fractions"][4].as_f64() != Some(1.0));
    let broken_path = dir.path().join("broken.json");
    printvol::io::json::write_json(&broken_path, &broken).unwrap();
    run_with(&volume, &target, &broken_path, &[], "no solid white");
}

/// `--correct-by DIR` (docs/optimize.md §7): the second run aims at the target less the first
/// run's network error (Monte Carlo less prediction of its optimised print), keeps the target and
/// the naive print, and refuses a run judged at fewer voxels, one without Monte Carlo, and an
/// output over the run it reads.
#[test]
fn a_run_is_corrected_by_an_earlier_runs_monte_carlo() {
    let dir = tempfile::tempdir().unwrap();
    let (volume, target, table) = (tiny_print(dir.path()), target_image(dir.path()), mixtures(dir.path()));
    let model = model();
    let optimise = |out: &Path, extra: &[&str]| -> Vec<String> {
        let common = ["--volume", s(&volume), "--target", s(&target), "--model", &model, "--mixtures", s(&table)];
        let settings = ["--iterations", "2", "--depth-mm", "0.2", "--quiet", "-o", s(out)];
        common.iter().chain(&settings).chain(extra).map(|a| a.to_string()).collect()
    };
    fn refs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    let first = dir.path().join("first");
    run_ok(OPTIMIZE, &refs(&optimise(&first, &[])));
    let mc = first.join("optimized_mc.npy");
    let print = first.join("optimized_discrete_volume.gz");
    let judged = first.join("judged_positions.npy");
    run_ok(RENDER, &["--volume", s(&print), "--positions", s(&judged), "--spp", "16", "--quiet", "-o", s(&mc)]);
    let second = dir.path().join("second");
    run_ok(OPTIMIZE, &refs(&optimise(&second, &["--correct-by", s(&first)])));
    let read = |d: &Path, name: &str| read_array::<f32>(&d.join(name)).unwrap().data;
    let (t, m, p) =
        (read(&first, "target.npy"), read(&first, "optimized_mc.npy"), read(&first, "predicted_optimized.npy"));
    assert_eq!(read(&second, "target.npy"), t);
    assert_eq!(read(&first, "aim.npy"), t, "an uncorrected run aims at the target");
    let aim = read(&second, "aim.npy");
    for i in 0..t.len() {
        let expected = (t[i] as f64 - (m[i] - p[i]) as f64).clamp(0.0, 1.0);
        assert!((aim[i] as f64 - expected).abs() < 1e-6, "value {i}: aim {} for {expected}", aim[i]);
    }
    assert!(aim != t, "the correction changed nothing");
    let naive = |d: &Path| Volume::load(&d.join("naive_discrete_volume.gz")).unwrap().labels;
    assert!(naive(&first) == naive(&second), "the naive print is the target's, not the aim's");
    let summary: Summary = printvol::io::json::read_json(&second.join("optimize.json")).unwrap();
    assert_eq!(summary.corrected_by.as_deref(), Some(first.as_path()));

    // Refusals, each leaving no output.
    let third = dir.path().join("third");
    let strided = dir.path().join("strided");
    run_ok(OPTIMIZE, &refs(&optimise(&strided, &["--judge-stride", "2"])));
    std::fs::copy(&mc, strided.join("optimized_mc.npy")).unwrap();
    let by_strided = optimise(&third, &["--correct-by", s(&strided)]);
    assert_fails_cleanly(OPTIMIZE, &refs(&by_strided), "--judge-stride 1", Some(&third));
    std::fs::remove_file(&mc).unwrap();
    let without_mc = optimise(&third, &["--correct-by", s(&first)]);
    assert_fails_cleanly(OPTIMIZE, &refs(&without_mc), "optimized_mc.npy", Some(&third));
    let over_itself = optimise(&second, &["--correct-by", s(&second)]);
    assert_fails_cleanly(OPTIMIZE, &refs(&over_itself), "refusing to overwrite an input", None);
    assert!(second.join("aim.npy").exists());
}

#[test]
fn make_targets_writes_readable_reproducible_images_and_refuses_a_bad_size() {
    const TARGETS: &str = env!("CARGO_BIN_EXE_make-targets");
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for out in [&a, &b] {
        run_ok(
            TARGETS,
            &["--count", "3", "--first", "5", "--seed", "2", "--size", "20", "--quiet", "-o", out.to_str().unwrap()],
        );
    }
    for i in 5..8 {
        let name = format!("target-{i:05}.png");
        let image = printvol::io::png::read_rgb_png(&a.join(&name)).unwrap();
        assert_eq!((image.width, image.height), (20, 20));
        assert_eq!(std::fs::read(a.join(&name)).unwrap(), std::fs::read(b.join(&name)).unwrap(), "{name}");
    }
    assert_eq!(std::fs::read_dir(&a).unwrap().count(), 3);
    let bad = dir.path().join("bad");
    assert_fails_cleanly(TARGETS, &["--count", "2", "--size", "0", "-o", bad.to_str().unwrap()], "size", Some(&bad));
}
