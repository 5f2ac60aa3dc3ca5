//! `rpnn-predict`: the parameter count, the untrained initial model, the forward pass against an
//! independent NumPy implementation (tests/python/check_rpnn.py), the pipeline from
//! query-stencils, and clean failures on bad input.

mod common;

use common::{assert_fails_cleanly, repo_root, run_ok, s};
use printvol::io::npy;
use printvol::materials::Materials;
use printvol::rng::Pcg32;
use printvol::rpnn::{self, INPUTS, M34, ModelConfig};
use printvol::stencil::{BoxStencils, StencilFiles, VALUES_PER_VOXEL, compute_stencils, stencils_shape};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use std::path::Path;

const EXE: &str = env!("CARGO_BIN_EXE_rpnn-predict");

/// Fixed random weights large enough that the ReLUs are active on every level: kernels
/// uniform in ±0.08, biases uniform in [−0.02, 0.1).
fn random_model(seed: u64) -> M34 {
    let mut model = M34::zeros();
    let mut rng = Pcg32::new(seed, 11);
    for (name, _, values) in model.tensors_mut() {
        let bias = name.chars().next().unwrap().is_lowercase();
        for v in values.iter_mut() {
            *v = if bias { rng.range(-0.02, 0.1) } else { rng.range(-0.08, 0.08) } as f32;
        }
    }
    model
}

/// Writes random stencils (σ in [0, 8) mm⁻¹, a tenth of the cells air) and matching positions.
fn write_random_stencils(prefix: &Path, n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Pcg32::new(seed, 12);
    let data: Vec<f32> =
        (0..n * VALUES_PER_VOXEL).map(|_| if rng.uniform() < 0.1 { 0.0 } else { rng.range(0.0, 8.0) as f32 }).collect();
    let files = StencilFiles::new(prefix);
    npy::write_array(&files.stencils, &stencils_shape(n), &data).unwrap();
    let positions: Vec<i32> = (0..n as i32 * 3).collect();
    npy::write_array(&files.positions, &[n, 3], &positions).unwrap();
    npy::write_array(&files.out_shape, &[3], &[100i64, 100, 100]).unwrap();
    data
}

#[test]
fn params_prints_the_reference_count_last() {
    let out = run_ok(EXE, &["params"]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().last(), Some("706861"));
    assert_eq!(text.lines().count(), 16, "15 tensors and the count:\n{text}");
    assert_eq!(M34::zeros().parameter_count(), 706_861);
}

#[test]
fn init_writes_an_untrained_model_that_loads() {
    let dir = tempfile::tempdir().unwrap();
    let model_dir = dir.path().join("m");
    run_ok(EXE, &["init", "--seed", "5", "-o", s(&model_dir), "--quiet"]);
    let (model, config) = rpnn::load_model(&model_dir).unwrap();
    assert!(!config.trained);
    assert!(config.name.contains("untrained"), "{}", config.name);
    assert!(config.description.contains("UNTRAINED"));
    assert_eq!(config, ModelConfig::untrained(5));
    assert_eq!(model, M34::init(5));
    // Kernels within ±2σ, biases zero.
    for (name, _, v) in model.tensors() {
        let bias = name.chars().next().unwrap().is_lowercase();
        assert!(v.iter().all(|&w| if bias { w == 0.0 } else { w.abs() <= 0.012 }), "{name}");
    }
    // It predicts (non-negative) through the command line.
    let prefix = dir.path().join("st");
    write_random_stencils(&prefix, 3, 1);
    let out = dir.path().join("a.npy");
    let run = run_ok(EXE, &["--model", s(&model_dir), "--stencils", s(&prefix), "--quiet", "-o", s(&out)]);
    assert!(String::from_utf8_lossy(&run.stderr).contains("UNTRAINED"), "an untrained model must be flagged");
    let a = npy::read_array::<f32>(&out).unwrap();
    assert_eq!(a.shape, vec![3, 3]);
    assert!(a.data.iter().all(|&v| v >= 0.0 && v.is_finite()));
}

#[test]
fn init_that_fails_leaves_nothing() {
    // A folder where init's config.json goes: the weights are written first, so a non-atomic init
    // would leave weights.safetensors behind; an atomic one leaves DIR as it was and no temporary.
    let dir = tempfile::tempdir().unwrap();
    let model_dir = dir.path().join("m");
    std::fs::create_dir_all(model_dir.join("config.json")).unwrap();
    let out = common::run_tool(EXE, &["init", "--seed", "5", "-o", s(&model_dir), "--quiet"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let names = |d: &Path| {
        let mut v: Vec<String> =
            std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    };
    assert_eq!(names(&model_dir), ["config.json"]);
    assert_eq!(names(dir.path()), ["m"]);
    // Into a new nested folder it works, parents created.
    let nested = dir.path().join("a/b/m");
    run_ok(EXE, &["init", "--seed", "5", "-o", s(&nested), "--quiet"]);
    assert_eq!(names(&nested), ["config.json", "weights.safetensors"]);
}

#[test]
fn forward_pass_matches_the_library_and_numpy() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = random_model(21);
    let config = ModelConfig { name: "test-random".into(), ..ModelConfig::untrained(0) };
    rpnn::save_model(&d.join("m"), &model, &config).unwrap();
    // The weights survive the file unchanged.
    assert_eq!(rpnn::load_model(&d.join("m")).unwrap().0, model);
    let n = 300; // more than one parallel batch of 256 evaluations
    let prefix = d.join("st");
    let data = write_random_stencils(&prefix, n, 22);
    let out = d.join("a.npy");
    run_ok(EXE, &["--model", s(&d.join("m")), "--stencils", s(&prefix), "--quiet", "-o", s(&out)]);
    let got = npy::read_array::<f32>(&out).unwrap();
    assert_eq!(got.shape, vec![n, 3]);
    assert_eq!(got.data, model.predict(&data), "the tool must equal the library");
    assert_eq!(data.len(), n * 3 * INPUTS);
    let positive = got.data.iter().filter(|&&v| v > 0.0).count();
    assert!(positive > n * 3 / 2, "only {positive} outputs positive: the weights test too little");

    let Some(python) = std::env::var_os("PRINTVOL_PYTHON").filter(|p| !p.is_empty()) else {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "PRINTVOL_PYTHON must be set in CI");
        eprintln!("skipped the NumPy check: PRINTVOL_PYTHON not set");
        return;
    };
    let script = repo_root().join("tests/python/check_rpnn.py");
    let result = std::process::Command::new(python)
        .args([s(&script), s(&d.join("m")), s(&prefix), s(&out), "1e-5"])
        .output()
        .expect("cannot run PRINTVOL_PYTHON");
    let stdout = String::from_utf8_lossy(&result.stdout);
    eprintln!("{stdout}");
    assert!(result.status.success(), "check_rpnn.py failed:\n{stdout}\n{}", String::from_utf8_lossy(&result.stderr));
}

/// `--precision bf16` runs the AMX pass where the CPU has AMX: within bf16 rounding of the f32
/// outputs (the products' inputs rounded to 8 bits of mantissa); elsewhere it fails, naming the flag.
#[test]
fn bf16_precision_is_close_to_f32_or_refused_without_amx() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The shipped model, whose outputs have the magnitudes of real appearances.
    let model_dir = repo_root().join("data/models/m34");
    let (model, _) = rpnn::load_model(&model_dir).unwrap();
    let prefix = d.join("st");
    let data = write_random_stencils(&prefix, 64, 24);
    let out = d.join("a.npy");
    let args = ["--model", s(&model_dir), "--stencils", s(&prefix), "--precision", "bf16", "--quiet", "-o", s(&out)];
    if !printvol::nn::amx::available() {
        assert_fails_cleanly(EXE, &args, "--precision (precision): bf16 inference needs Intel AMX", Some(&out));
        return;
    }
    run_ok(EXE, &args);
    let got = npy::read_array::<f32>(&out).unwrap().data;
    let want = model.predict(&data);
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    assert!(scale > 0.01, "the shipped model predicts next to nothing here ({scale}): the test tests too little");
    let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    println!("bf16 against f32: largest difference {worst:.2e} of outputs up to {scale:.3}");
    // bench-rpnn measures 2e-3 at most on outputs up to 0.2; 3 % of the largest output bounds it.
    assert!(worst <= 0.03 * scale, "bf16 differs from f32 by {worst} (outputs up to {scale})");
    assert_ne!(got, want, "bf16 should round somewhere: is the bf16 pass running?");
}

#[test]
fn pipeline_from_box_stencils() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut rng = Pcg32::new(23, 0);
    let shape = [12, 8, 10];
    let labels = (0..shape.iter().product::<usize>()).map(|_| (rng.next_u32() % 6) as u8).collect();
    let volume = Volume::new(shape, labels, PRINTER_VOXEL_MM_XYZ);
    volume.save(&d.join("v.npy"), None).unwrap();
    let centres = [[3usize, 4, 5], [0, 0, 0], [11, 7, 9]];
    let flat: Vec<i32> = centres.iter().flat_map(|p| p.map(|v| v as i32)).collect();
    npy::write_array(&d.join("p.npy"), &[3, 3], &flat).unwrap();
    run_ok(
        env!("CARGO_BIN_EXE_query-stencils"),
        &[
            "--source",
            "box",
            "--volume",
            s(&d.join("v.npy")),
            "--positions",
            s(&d.join("p.npy")),
            "--quiet",
            "-o",
            s(&d.join("st")),
        ],
    );
    let model = random_model(24);
    rpnn::save_model(&d.join("m"), &model, &ModelConfig::untrained(0)).unwrap();
    run_ok(EXE, &["--model", s(&d.join("m")), "--stencils", s(&d.join("st")), "--quiet", "-o", s(&d.join("a.npy"))]);
    let got = npy::read_array::<f32>(&d.join("a.npy")).unwrap();
    let stencils = compute_stencils(&centres, &BoxStencils::new(&volume, &Materials::thesis_table()).unwrap());
    assert_eq!(got.data, model.predict(&stencils));
    assert_eq!(got.shape, vec![3, 3]);
}

#[test]
fn bad_input_fails_cleanly_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let m = d.join("m");
    rpnn::save_model(&m, &random_model(25), &ModelConfig::untrained(0)).unwrap();
    let prefix = d.join("st");
    write_random_stencils(&prefix, 2, 3);
    let out = d.join("a.npy");
    let check = |model: &Path, stencils: &Path, needle: &str| {
        assert_fails_cleanly(EXE, &["--model", s(model), "--stencils", s(stencils), "-o", s(&out)], needle, Some(&out));
    };
    check(&d.join("nomodel"), &prefix, "nomodel");
    check(&m, &d.join("nostencils"), "nostencils_stencils.npy");
    assert_fails_cleanly(EXE, &["--model", s(&m), "-o", s(&out)], "--stencils", Some(&out));

    // A broken weights file, a wrong architecture, a wrongly shaped tensor.
    let broken = d.join("broken");
    std::fs::create_dir(&broken).unwrap();
    std::fs::copy(m.join("config.json"), broken.join("config.json")).unwrap();
    std::fs::write(broken.join("weights.safetensors"), b"\x10\x00\x00\x00\x00\x00\x00\x00{}").unwrap();
    check(&broken, &prefix, "weights.safetensors");
    let other = d.join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::copy(m.join("weights.safetensors"), other.join("weights.safetensors")).unwrap();
    let text = std::fs::read_to_string(m.join("config.json")).unwrap().replace("\"m34\"", "\"m24\"");
    std::fs::write(other.join("config.json"), text).unwrap();
    check(&other, &prefix, "architecture");

    // Stencils: wrong shape, wrong dtype, NaN, truncated, positions of another length.
    let bad = |name: &str, write: &dyn Fn(&Path)| {
        let p = d.join(name);
        write(&StencilFiles::new(&p).stencils);
        // The companion positions (a missing one is an error of its own), for the 2 voxels the
        // cases that get past the header hold.
        npy::write_array(&StencilFiles::new(&p).positions, &[2, 3], &[0i32; 6]).unwrap();
        p
    };
    let p = bad("shape", &|f| npy::write_array(f, &[2, 3, 9, 9, 3, 6, 1], &vec![0f32; 2 * 4374]).unwrap());
    check(&m, &p, "wrong shape");
    let p = bad("dtype", &|f| npy::write_array(f, &stencils_shape(1), &vec![0f64; VALUES_PER_VOXEL]).unwrap());
    check(&m, &p, "wrong dtype");
    let p = bad("nan", &|f| {
        let mut v = vec![0.5f32; 2 * VALUES_PER_VOXEL];
        v[VALUES_PER_VOXEL + 17] = f32::NAN;
        common::write_f32_npy_unchecked(f, &stencils_shape(2), &v)
    });
    check(&m, &p, "non-finite value NaN in the stencil of voxel 1");
    let p = bad("trunc", &|f| {
        npy::write_array(f, &stencils_shape(2), &vec![0.5f32; 2 * VALUES_PER_VOXEL]).unwrap();
        let bytes = std::fs::read(f).unwrap();
        std::fs::write(f, &bytes[..bytes.len() - 100]).unwrap();
    });
    check(&m, &p, "truncated");
    npy::write_array(&StencilFiles::new(&prefix).positions, &[5, 3], &[0i32; 15]).unwrap();
    check(&m, &prefix, "5 positions for 2 stencils");
}

/// Runs rpnn-predict --stencils - on `stdin`; returns its output.
fn predict_from_stdin(model: &Path, stdin: &[u8], out: &Path) -> std::process::Output {
    use std::io::Write;
    let mut child = std::process::Command::new(EXE)
        .args(["--model", s(model), "--stencils", "-", "--quiet", "-o", s(out)])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The tool may stop reading at a bad header: a broken pipe here is its answer, not ours.
    let _ = child.stdin.take().unwrap().write_all(stdin);
    child.wait_with_output().unwrap()
}

#[test]
fn stencil_pipe_equals_the_files_and_bad_streams_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut rng = Pcg32::new(29, 0);
    let shape = [12, 8, 10];
    let labels = (0..shape.iter().product::<usize>()).map(|_| (rng.next_u32() % 6) as u8).collect();
    Volume::new(shape, labels, PRINTER_VOXEL_MM_XYZ).save(&d.join("v.npy"), None).unwrap();
    // More voxels than one block of either tool (512 and 1024), so the stream spans blocks.
    let centres: Vec<i32> = (0..1500)
        .flat_map(|_| [rng.next_u32() % 12, rng.next_u32() % 8, rng.next_u32() % 10])
        .map(|v| v as i32)
        .collect();
    npy::write_array(&d.join("p.npy"), &[1500, 3], &centres).unwrap();
    let (volume_path, positions_path) = (d.join("v.npy"), d.join("p.npy"));
    let query = |output: &str| {
        let args = ["--source", "box", "--volume", s(&volume_path), "--positions", s(&positions_path), "--quiet"];
        let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_query-stencils"));
        command.args(args).args(["-o", output]);
        command
    };
    let model = d.join("m");
    rpnn::save_model(&model, &random_model(30), &ModelConfig::untrained(0)).unwrap();

    // Files: query-stencils -o PREFIX, rpnn-predict --stencils PREFIX.
    assert!(query(s(&d.join("st"))).output().unwrap().status.success());
    run_ok(EXE, &["--model", s(&model), "--stencils", s(&d.join("st")), "--quiet", "-o", s(&d.join("files.npy"))]);
    let file_bytes = std::fs::read(StencilFiles::new(&d.join("st")).stencils).unwrap();

    // The stream is the stencil file's bytes exactly, and the prediction through it is the same.
    let streamed = query("-").output().unwrap();
    assert!(streamed.status.success(), "{}", String::from_utf8_lossy(&streamed.stderr));
    assert!(streamed.stdout == file_bytes, "query-stencils -o - differs from PREFIX_stencils.npy");
    let out = predict_from_stdin(&model, &streamed.stdout, &d.join("pipe.npy"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(d.join("pipe.npy")).unwrap(), std::fs::read(d.join("files.npy")).unwrap());

    // Bad streams: each refused, naming standard input and the fault, with no output left.
    let bad_out = d.join("bad.npy");
    let refuse = |stdin: &[u8], needle: &str| {
        let out = predict_from_stdin(&model, stdin, &bad_out);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "a bad stream ({needle}) was accepted");
        assert!(stderr.contains("standard input") && stderr.contains(needle), "{needle:?} not in:\n{stderr}");
        assert!(!bad_out.exists(), "output left behind after a bad stream ({needle})");
    };
    let bytes = &streamed.stdout;
    refuse(&bytes[..bytes.len() - 1000], "cut short");
    refuse(&bytes[..40], "cut short inside the .npy header");
    refuse(&[bytes.as_slice(), b"x"].concat(), "extra data");
    refuse(b"", "cut short inside the .npy header");
    refuse(b"not a numpy stream at all", "magic");
    refuse(
        &common::npy_bytes(2, "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 3, 9, 9, 3, 6, 2), }", &[])[..8],
        "cut short",
    );
    let mut huge_header = b"\x93NUMPY\x02\x00".to_vec();
    huge_header.extend_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
    refuse(&huge_header, "a .npy header of 4294967280 bytes");
    let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000000000, 3, 9, 9, 3, 6, 2), }";
    refuse(&common::npy_bytes(1, dict, &[]), "the appearance of 1000000000000000 voxels");
    let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 9, 9, 3, 6, 1), }";
    refuse(&common::npy_bytes(1, dict, &[0; 64]), "wrong shape");

    // The writer's side: a reader that goes away makes query-stencils fail, naming its output.
    let mut child =
        query("-").stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("standard output"), "{stderr}");
}
