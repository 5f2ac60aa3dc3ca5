//! Hostile inputs (issue 12, item 1 and the readers' part of item 2): sizes taken from headers are
//! checked (checked arithmetic, then the allocation limit of `printvol::limits`) before anything of
//! that size is allocated. Every case is a small generated file; each must fail with an error that
//! names the file and the fault, quickly, without a panic.

mod common;

use common::*;
use flate2::Compression as GzLevel;
use flate2::write::GzEncoder;
use printvol::io::npy::read_array;
use printvol::io::tensors::TensorFile;
use printvol::repnet::config::Config;
use printvol::vdb::{self, Compression, GridBuilder, Transform};
use printvol::volume::Volume;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const SURFACE: &str = env!("CARGO_BIN_EXE_surface-voxels");
const PYRAMID: &str = env!("CARGO_BIN_EXE_blur-pyramid");
const TRAIN_REPNET: &str = env!("CARGO_BIN_EXE_train-repnet");

/// Asserts an error that names `path` and every phrase, within `seconds`.
#[track_caller]
fn expect_err<T>(start: Instant, result: printvol::Result<T>, path: &Path, phrases: &[&str]) {
    let elapsed = start.elapsed();
    let Err(err) = result else { panic!("expected an error for {}", path.display()) };
    let message = err.to_string();
    assert!(message.contains(&path.display().to_string()), "error should name {}, got: {message}", path.display());
    for phrase in phrases {
        assert!(message.contains(phrase), "error should contain {phrase:?}, got: {message}");
    }
    assert!(elapsed < Duration::from_secs(1), "took {elapsed:?} to fail: {message}");
}

/// Runs a tool that must exit 1 naming `path` and `needle`, with no panic, within a second.
#[track_caller]
fn tool_fails(exe: &str, args: &[&str], env: &[(&str, &str)], path: &Path, needle: &str) {
    let start = Instant::now();
    let out = Command::new(exe).args(args).envs(env.iter().copied()).output().unwrap();
    let elapsed = start.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{exe} {args:?} should exit 1:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{exe} {args:?} panicked:\n{stderr}");
    assert!(stderr.contains(&path.display().to_string()), "{exe}: should name {}:\n{stderr}", path.display());
    assert!(stderr.contains(needle), "{exe}: should mention {needle:?}:\n{stderr}");
    assert!(elapsed < Duration::from_secs(2), "{exe} took {elapsed:?} to fail");
}

fn u8_dict(shape: &str) -> String {
    format!("{{'descr': '|u1', 'fortran_order': False, 'shape': {shape}, }}")
}

fn write(path: &Path, bytes: &[u8]) -> PathBuf {
    std::fs::write(path, bytes).unwrap();
    path.to_path_buf()
}

/// A discrete volume's uncompressed header (res x, y, z; a 1 mm box).
fn discrete_header(res_xyz: [i32; 3]) -> Vec<u8> {
    let mut out = Vec::new();
    for r in res_xyz {
        out.extend_from_slice(&r.to_le_bytes());
    }
    for v in [0.0f64, 0.0, 0.0, 1.0, 1.0, 1.0] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The header, the labels, then `extra_zeros` zero bytes, gzip-compressed (fast, streamed).
fn gzip_volume(res_xyz: [i32; 3], labels: &[u8], extra_zeros: usize) -> Vec<u8> {
    let mut enc = GzEncoder::new(Vec::new(), GzLevel::fast());
    enc.write_all(&discrete_header(res_xyz)).unwrap();
    enc.write_all(labels).unwrap();
    let chunk = vec![0u8; 1 << 20];
    let mut left = extra_zeros;
    while left > 0 {
        let n = left.min(chunk.len());
        enc.write_all(&chunk[..n]).unwrap();
        left -= n;
    }
    enc.finish().unwrap()
}

// ---------------------------------------------------------------------------------------------
// .npy
// ---------------------------------------------------------------------------------------------

#[test]
fn npy_shape_whose_element_count_overflows_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(&dir.path().join("overflow.npy"), &npy_bytes(1, &u8_dict("(4294967296, 4294967296, 1)"), &[]));
    let t = Instant::now();
    expect_err(t, read_array::<u8>(&path), &path, &["4294967296", "overflows"]);
    // Through the volume loader too (the sidecar is never reached).
    let t = Instant::now();
    expect_err(t, Volume::load(&path), &path, &["overflows"]);
}

#[test]
fn npy_huge_header_length_is_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = b"\x93NUMPY\x02\x00".to_vec();
    bytes.extend_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
    bytes.extend_from_slice(b"{'descr': '|u1', 'fortran_order': False, 'shape': (1,), }\n");
    let path = write(&dir.path().join("header.npy"), &bytes);
    let t = Instant::now();
    expect_err(t, read_array::<u8>(&path), &path, &["header length 4294967280"]);
    // A plausible length that runs past the end of the file.
    let mut bytes = b"\x93NUMPY\x02\x00".to_vec();
    bytes.extend_from_slice(&100_000u32.to_le_bytes());
    bytes.extend_from_slice(b"{'descr': '|u1', 'fortran_order': False, 'shape': (1,), }\n");
    let path = write(&dir.path().join("past_end.npy"), &bytes);
    let t = Instant::now();
    expect_err(t, read_array::<u8>(&path), &path, &["header length 100000", "past the end"]);
}

#[test]
fn npy_data_length_must_be_exactly_what_the_header_says() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(&dir.path().join("extra.npy"), &npy_bytes(1, &u8_dict("(8, 8, 7)"), &[3u8; 512]));
    let t = Instant::now();
    expect_err(t, read_array::<u8>(&path), &path, &["extra data", "448 bytes", "has 512"]);
    let path = write(&dir.path().join("short.npy"), &npy_bytes(1, &u8_dict("(8, 8, 7)"), &[3u8; 400]));
    let t = Instant::now();
    expect_err(t, read_array::<u8>(&path), &path, &["truncated", "448 bytes", "has 400"]);
    // float32: the item size counts.
    let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (10,), }";
    let path = write(&dir.path().join("f4.npy"), &npy_bytes(1, dict, &[0u8; 41]));
    let t = Instant::now();
    expect_err(t, read_array::<f32>(&path), &path, &["extra data", "40 bytes", "has 41"]);
    // Exactly right still reads.
    let path = write(&dir.path().join("ok.npy"), &npy_bytes(1, &u8_dict("(8, 8, 7)"), &[3u8; 448]));
    assert_eq!(read_array::<u8>(&path).unwrap().shape, vec![8, 8, 7]);
}

#[test]
fn npy_over_the_allocation_limit_is_refused_by_a_tool() {
    let dir = tempfile::tempdir().unwrap();
    // 2^40 bytes promised and (a lie) present: the size check must come before any read.
    let path = write(&dir.path().join("big.npy"), &npy_bytes(1, &u8_dict("(1024, 1024, 1048576)"), &[]));
    let t = Instant::now();
    expect_err(t, read_array::<u8>(&path), &path, &["truncated", "1099511627776 bytes"]);
    let out = dir.path().join("surface");
    tool_fails(SURFACE, &["--volume", path.to_str().unwrap(), "-o", out.to_str().unwrap()], &[], &path, "truncated");
}

// ---------------------------------------------------------------------------------------------
// Discrete .gz volumes
// ---------------------------------------------------------------------------------------------

#[test]
fn gzip_bomb_fails_fast_after_the_promised_payload() {
    let dir = tempfile::tempdir().unwrap();
    // 1000 labels promised, then 64 MiB of zeros (a 64 KiB file).
    let gz = gzip_volume([10, 10, 10], &[1u8; 1000], 64 << 20);
    assert!(gz.len() < 1 << 20);
    let path = write(&dir.path().join("bomb_discrete_volume.gz"), &gz);
    let t = Instant::now();
    expect_err(t, Volume::load(&path), &path, &["10 × 10 × 10 = 1000 labels", "more than"]);
    assert!(t.elapsed() < Duration::from_millis(500), "the bomb was inflated: {:?}", t.elapsed());
    let out = dir.path().join("p.npy");
    tool_fails(PYRAMID, &["--volume", path.to_str().unwrap(), "-o", out.to_str().unwrap()], &[], &path, "more than");
    assert!(!out.exists());
}

#[test]
fn discrete_header_over_the_allocation_limit_is_refused_before_inflating() {
    let dir = tempfile::tempdir().unwrap();
    // 4096 × 4096 × 2048 = 32 GiB of labels: over the 16 GiB cap whatever the machine.
    let path = write(&dir.path().join("huge_discrete_volume.gz"), &gzip_volume([4096, 4096, 2048], &[], 1 << 20));
    let t = Instant::now();
    expect_err(t, Volume::load(&path), &path, &["resolution", "34359738368", "allocation limit"]);
    // A tool under a lowered limit refuses a small volume, naming the variable.
    let small = write(&dir.path().join("small_discrete_volume.gz"), &gzip_volume([10, 10, 10], &[1u8; 1000], 0));
    let out = dir.path().join("surface");
    let env = [("PRINTVOL_MAX_ALLOCATION_BYTES", "999")];
    let args = ["--volume", small.to_str().unwrap(), "-o", out.to_str().unwrap()];
    tool_fails(SURFACE, &args, &env, &small, "PRINTVOL_MAX_ALLOCATION_BYTES");
    tool_fails(SURFACE, &args, &[("PRINTVOL_MAX_ALLOCATION_BYTES", "lots")], &small, "");
}

// ---------------------------------------------------------------------------------------------
// .vdb
// ---------------------------------------------------------------------------------------------

/// Two active voxels `span` apart on every axis.
fn two_voxels(path: &Path, span: i32) {
    let mut builder = GridBuilder::<i32>::new(0);
    builder.set([0, 0, 0], 1);
    builder.set([span, span, span], 2);
    let transform = Transform { voxel_size_xyz: [0.042333, 0.084667, 0.027], translation_xyz: [0.0; 3] };
    vdb::write_grids(path, &[builder.build("labels", transform)], Compression::Zip).unwrap();
}

#[test]
fn vdb_active_box_counts_against_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sparse.vdb");
    // 4002³ = 64 GB of labels: over the 16 GiB cap.
    two_voxels(&path, 4000);
    let t = Instant::now();
    expect_err(t, vdb::read_label_grid(&path), &path, &["active box", "allocation limit"]);
    // 1602³ (the issue's case, 4.1 GB) under a lowered limit, through a tool.
    let path = dir.path().join("span1600.vdb");
    two_voxels(&path, 1600);
    let out = dir.path().join("p.npy");
    let env = [("PRINTVOL_MAX_ALLOCATION_BYTES", "1G")];
    tool_fails(PYRAMID, &["--volume", path.to_str().unwrap(), "-o", out.to_str().unwrap()], &env, &path, "active box");
    assert!(!out.exists());
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind: {leftovers:?}");
}

/// A volume the readers accept may still be too large to blur: blur-pyramid holds 48 bytes per
/// voxel of working values, which are checked against the limit before they are allocated (found by
/// the fuzz campaign: a flipped byte in a `.vdb` leaf's origin made a 705 M-voxel volume, and the
/// 34 GB request aborted the tool).
#[test]
fn a_volume_too_large_to_blur_is_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("span200.vdb");
    two_voxels(&path, 200); // 201³ = 8.1 M voxels: 8.1 MB of labels, 390 MB to blur
    let out = dir.path().join("p.npy");
    let env = [("PRINTVOL_MAX_ALLOCATION_BYTES", "64M")];
    tool_fails(
        PYRAMID,
        &["--volume", path.to_str().unwrap(), "-o", out.to_str().unwrap()],
        &env,
        &path,
        "working values",
    );
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(left, vec![std::ffi::OsString::from("span200.vdb")], "nothing but the input is left");
}

#[test]
fn mutated_vdb_files_fail_without_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.vdb");
    let mut builder = GridBuilder::<i32>::new(0);
    for z in 0..6 {
        for y in 0..5 {
            for x in 0..4 {
                builder.set([x, y, z], 1 + (x + y + z) % 4);
            }
        }
    }
    let transform = Transform { voxel_size_xyz: [0.042333, 0.084667, 0.027], translation_xyz: [0.0; 3] };
    vdb::write_grids(&good, &[builder.build("labels", transform)], Compression::None).unwrap();
    vdb::read_label_grid(&good).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let path = dir.path().join("mutated.vdb");
    let mut rng = SplitMix(12);
    let start = Instant::now();
    let mut slowest = (Duration::ZERO, 0);
    for case in 0..60 {
        let one = Instant::now();
        let mut m = bytes.clone();
        match case % 3 {
            0 => m.truncate((rng.next() as usize) % bytes.len()),
            1 => {
                let i = (rng.next() as usize) % m.len();
                m[i] ^= 1 << (rng.next() % 8);
            }
            _ => {
                // A 4-byte field set to an extreme (sizes, counts), past the file header.
                let i = 12 + (rng.next() as usize) % (m.len() - 16);
                let v: u32 = [0xFFFF_FFFF, 0x8000_0000, 0x7FFF_FFFF, 0][(rng.next() % 4) as usize];
                m[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        std::fs::write(&path, &m).unwrap();
        if let Err(e) = vdb::read_label_grid(&path) {
            let message = e.to_string();
            assert!(message.contains(&path.display().to_string()), "case {case}: {message}");
        }
        slowest = slowest.max((one.elapsed(), case));
    }
    eprintln!("slowest mutated case: {slowest:?}");
    assert!(start.elapsed() < Duration::from_secs(20), "60 mutated files took {:?}", start.elapsed());
}

// ---------------------------------------------------------------------------------------------
// safetensors
// ---------------------------------------------------------------------------------------------

#[test]
fn safetensors_header_and_offsets_are_checked_against_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut huge = u64::MAX.to_le_bytes().to_vec();
    huge.extend_from_slice(b"{}");
    let path = write(&dir.path().join("huge.safetensors"), &huge);
    let t = Instant::now();
    expect_err(t, TensorFile::open(&path), &path, &["header length 18446744073709551615"]);
    let mut past = 1000u64.to_le_bytes().to_vec();
    past.extend_from_slice(b"{}");
    let path = write(&dir.path().join("past.safetensors"), &past);
    let t = Instant::now();
    expect_err(t, TensorFile::open(&path), &path, &["header length 1000", "10-byte file"]);
    let path = write(&dir.path().join("short.safetensors"), b"abc");
    let t = Instant::now();
    expect_err(t, TensorFile::open(&path), &path, &["shorter than"]);
    // Offsets past the data.
    let header = br#"{"w":{"dtype":"F32","shape":[1000000,1000000],"data_offsets":[0,4000000000000]}}"#;
    let mut bad = (header.len() as u64).to_le_bytes().to_vec();
    bad.extend_from_slice(header);
    bad.extend_from_slice(&[0u8; 16]);
    let path = write(&dir.path().join("offsets.safetensors"), &bad);
    let t = Instant::now();
    expect_err(t, TensorFile::open(&path), &path, &["not a safetensors file"]);
}

// ---------------------------------------------------------------------------------------------
// Model configs
// ---------------------------------------------------------------------------------------------

#[test]
fn a_representation_network_too_large_to_allocate_is_refused_at_validation() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("config.json");
    std::fs::write(
        &path,
        r#"{"posenc_size": 16, "posenc_scale": 2.0, "layer_depth": 64, "layer_width": 8192, "skip_connection": 4,
            "layer_depth_2": 1, "layer_width_2": 16, "output_dimensions": 2, "batch_size": 64,
            "learning_rate": 0.01, "final_activation": "sigmoid", "log": "No log", "epochs": 1}"#,
    )
    .unwrap();
    let t = Instant::now();
    expect_err(t, Config::read(&path), &path, &["layer_width", "layer_depth 64 × layer_width 8192", "parameters"]);
    // The thesis's largest (Table 5.8) passes.
    let table = repo_root().join("data/configs/repnet/table-5.8.json");
    if table.exists() {
        Config::read(&table).unwrap();
    }
    tool_fails(TRAIN_REPNET, &["params", "--config", path.to_str().unwrap()], &[], &path, "layer_width");
}

// =============================================================================================
// Issue 12 items 3 and 4: nothing left behind (interrupts, several files, folder outputs), no
// hang and no NaN (mc-render's budget and materials, float writers).
// =============================================================================================

mod nothing_left_behind {
    use super::common::*;
    use printvol::io::npy::{NpyBlockWriter, write_array};
    use printvol::materials::WHITE;
    use printvol::surface::Positions;
    use printvol::volume::Volume;
    use std::path::{Path, PathBuf};
    use std::process::{Child, Command, Stdio};
    use std::time::{Duration, Instant};

    const PYRAMID: &str = env!("CARGO_BIN_EXE_blur-pyramid");
    const SURFACE: &str = env!("CARGO_BIN_EXE_surface-voxels");
    const MC_RENDER: &str = env!("CARGO_BIN_EXE_mc-render");
    const TRAIN_REPNET: &str = env!("CARGO_BIN_EXE_train-repnet");

    fn s(p: &Path) -> &str {
        p.to_str().unwrap()
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        names
    }

    /// A white block of `shape` (z, y, x) saved as V.npy + V.json in `dir`.
    fn block(dir: &Path, shape: [usize; 3]) -> PathBuf {
        let path = dir.join("v.npy");
        let n = shape.iter().product();
        Volume::new(shape, vec![WHITE; n], [0.042333, 0.084667, 0.027]).save(&path, None).unwrap();
        path
    }

    /// Waits (up to 20 s) until an entry of `dir` whose name ends with `.tmp` appears.
    fn wait_for_temporary(child: &mut Child, dir: &Path) {
        let start = Instant::now();
        loop {
            if names(dir).iter().any(|n| n.ends_with(".tmp")) {
                return;
            }
            if let Some(status) = child.try_wait().unwrap() {
                panic!("the tool ended ({status}) before its temporary appeared");
            }
            assert!(start.elapsed() < Duration::from_secs(20), "no temporary appeared in {}", dir.display());
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn interrupt(child: &mut Child, signal: i32) -> (Option<i32>, String) {
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
        let out = std::mem::replace(child, Command::new("true").spawn().unwrap()).wait_with_output().unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    }

    #[test]
    fn sigint_and_sigterm_remove_the_temporary_and_exit_130_and_143() {
        let dir = tempfile::tempdir().unwrap();
        let volume = block(dir.path(), [40, 140, 140]);
        for (signal, code) in [(libc::SIGINT, 130), (libc::SIGTERM, 143)] {
            let out_dir = tempfile::tempdir().unwrap();
            let out = out_dir.path().join("pyramid.npy");
            let mut child = Command::new(PYRAMID)
                .args(["--volume", s(&volume), "--quiet", "-o", s(&out)])
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            wait_for_temporary(&mut child, out_dir.path());
            let t = Instant::now();
            let (status, stderr) = interrupt(&mut child, signal);
            assert_eq!(status, Some(code), "signal {signal}:\n{stderr}");
            assert!(stderr.contains("interrupted"), "{stderr}");
            assert!(t.elapsed() < Duration::from_secs(2));
            assert_eq!(names(out_dir.path()), Vec::<String>::new(), "left behind after signal {signal}");
        }
    }

    #[test]
    fn an_interrupted_training_leaves_no_model_folder() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("tiny.json");
        write_tiny_repnet_config(&config);
        let text =
            std::fs::read_to_string(&config).unwrap().replace("\"output_dimensions\": 2", "\"output_dimensions\": 3");
        std::fs::write(&config, text).unwrap();
        let png = repo_root().join("data/images/astronaut128.png");
        let out_dir = tempfile::tempdir().unwrap();
        let model = out_dir.path().join("model");
        let mut child = Command::new(TRAIN_REPNET)
            .args(["image", "--image", s(&png), "--config", s(&config), "--time-budget", "30", "--quiet"])
            .args(["-o", s(&model)])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_for_temporary(&mut child, out_dir.path());
        std::thread::sleep(Duration::from_millis(200));
        let (status, stderr) = interrupt(&mut child, libc::SIGINT);
        assert_eq!(status, Some(130), "{stderr}");
        assert_eq!(names(out_dir.path()), Vec::<String>::new());
    }

    #[test]
    fn folder_outputs_appear_whole_and_keep_other_files() {
        let dir = tempfile::tempdir().unwrap();
        let volume = block(dir.path(), [3, 4, 5]);
        // A new nested folder: created with its parent at the end.
        let fresh = dir.path().join("a").join("surface");
        run_ok(SURFACE, &["--volume", s(&volume), "--quiet", "-o", s(&fresh)]);
        assert_eq!(names(&fresh), ["faces.npy", "normals.npy", "positions.npy"]);
        assert_eq!(names(&dir.path().join("a")), ["surface"]);
        // An existing folder: its other files stay.
        run_ok(SURFACE, &["--volume", s(&volume), "--quiet", "-o", s(dir.path())]);
        assert_eq!(names(dir.path()), ["a", "faces.npy", "normals.npy", "positions.npy", "v.json", "v.npy"]);
        // An output that is a file: refused, nothing created.
        let file = dir.path().join("v.json");
        let out = run_tool(SURFACE, &["--volume", s(&volume), "--quiet", "-o", s(&file)]);
        assert_eq!(out.status.code(), Some(1));
        assert!(String::from_utf8_lossy(&out.stderr).contains("not a folder"));
        assert!(!names(dir.path()).iter().any(|n| n.ends_with(".tmp")));
    }

    /// A 4³ white block with its 56 surface voxels, for mc-render.
    fn render_inputs(dir: &Path) -> (PathBuf, PathBuf) {
        let volume = block(dir, [4, 4, 4]);
        let rows: Vec<[i32; 3]> =
            (0..64).map(|i| [i / 16, i / 4 % 4, i % 4]).filter(|p| p.iter().any(|&c| c == 0 || c == 3)).collect();
        let positions = dir.join("positions.npy");
        Positions::write(&positions, &rows).unwrap();
        (volume, positions)
    }

    #[test]
    fn mc_render_writes_all_four_files_or_none() {
        let dir = tempfile::tempdir().unwrap();
        let (volume, positions) = render_inputs(dir.path());
        let out = dir.path().join("out.npy");
        std::fs::create_dir(&out).unwrap();
        let args = ["--volume", s(&volume), "--positions", s(&positions), "--spp", "4", "--quiet", "-o", s(&out)];
        let o = run_tool(MC_RENDER, &args);
        assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(names(dir.path()), ["out.npy", "positions.npy", "v.json", "v.npy"]);
        std::fs::remove_dir(&out).unwrap();
        run_ok(MC_RENDER, &args);
        assert_eq!(
            names(dir.path()),
            ["out.json", "out.npy", "out.samples.npy", "out.stderr.npy", "positions.npy", "v.json", "v.npy"]
        );
    }

    /// The thesis table with white's density set to `density` and albedo 1 in every channel.
    fn materials_with_white(dir: &Path, density: f64) -> PathBuf {
        let text = std::fs::read_to_string(repo_root().join("data/materials/thesis-table-3.1.json")).unwrap();
        let mut table: serde_json::Value = serde_json::from_str(&text).unwrap();
        for m in table.as_array_mut().unwrap() {
            if m["label"] == WHITE as u64 {
                m["density"] = serde_json::json!([density, density, density]);
                m["albedo"] = serde_json::json!([1.0, 1.0, 1.0]);
            }
        }
        let path = dir.join(format!("materials-{density:e}.json"));
        std::fs::write(&path, table.to_string()).unwrap();
        path
    }

    #[test]
    fn mc_render_refuses_an_untrackable_material_and_a_budget_that_is_not_positive() {
        let dir = tempfile::tempdir().unwrap();
        let (volume, positions) = render_inputs(dir.path());
        let out = dir.path().join("out.npy");
        let huge = materials_with_white(dir.path(), 1e300);
        let base = ["--volume", s(&volume), "--positions", s(&positions), "--quiet", "-o", s(&out)];
        let t = Instant::now();
        let mut args = base.to_vec();
        args.extend(["--materials", s(&huge)]);
        assert_fails_cleanly(MC_RENDER, &args, "optical depth", Some(&out));
        assert_fails_cleanly(MC_RENDER, &args, "at most 1e4", Some(&out));
        for budget in ["0", "-0.5", "NaN"] {
            let mut args = base.to_vec();
            let flag = format!("--time-budget={budget}");
            args.push(&flag);
            assert_fails_cleanly(MC_RENDER, &args, "--time-budget", Some(&out));
        }
        assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
        assert_eq!(names(dir.path()), ["materials-1e300.json", "positions.npy", "v.json", "v.npy"]);
    }

    #[test]
    fn mc_render_time_budget_stops_paths_that_would_run_for_hours() {
        // Optical depth 100 per voxel with albedo 1 (under the limit): a path takes about 10⁴
        // collisions per voxel it crosses, and the 4³ block has no absorption at all.
        let dir = tempfile::tempdir().unwrap();
        let (volume, positions) = render_inputs(dir.path());
        let dense = materials_with_white(dir.path(), 100.0 / 0.084667);
        let out = dir.path().join("out.npy");
        let t = Instant::now();
        let args = ["--volume", s(&volume), "--positions", s(&positions), "--materials", s(&dense)];
        let o = run_tool(
            MC_RENDER,
            &[&args[..], &["--spp", "100000", "--time-budget", "0.3", "--quiet", "-o", s(&out)]].concat(),
        );
        assert!(t.elapsed() < Duration::from_secs(2), "took {:?}", t.elapsed());
        let stderr = String::from_utf8_lossy(&o.stderr);
        match o.status.code() {
            // Every voxel got its samples before the budget ran out: four files, no NaN.
            Some(0) => {
                let mean = printvol::io::npy::read_array::<f32>(&out).unwrap();
                assert!(mean.data.iter().all(|v| v.is_finite()));
            }
            Some(1) => {
                assert!(stderr.contains("--time-budget"), "{stderr}");
                assert!(!out.exists());
            }
            other => panic!("exit {other:?}: {stderr}"),
        }
        assert!(!names(dir.path()).iter().any(|n| n.ends_with(".tmp")));
    }

    #[test]
    fn float_writers_refuse_nan_and_inf_naming_the_count_and_the_first_index() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.npy");
        let mut data = vec![0.5f32; 12];
        data[7] = f32::NAN;
        data[9] = f32::INFINITY;
        let err = write_array(&path, &[3, 4], &data).unwrap_err().to_string();
        assert!(err.contains("a.npy") && err.contains("2 value(s)") && err.contains("[1, 3]"), "{err}");
        write_array(&path, &[3, 4], &[1u8; 12]).unwrap();
        std::fs::remove_file(&path).unwrap();

        let mut w = NpyBlockWriter::create(&path, &[2, 3]).unwrap();
        w.write_block(3, &[1.0, f32::NEG_INFINITY, 1.0]).unwrap();
        w.write_block(0, &[1.0, 1.0, 1.0]).unwrap();
        let err = w.finish().unwrap_err().to_string();
        assert!(err.contains("1 value(s)") && err.contains("[1, 1]"), "{err}");
        assert_eq!(names(dir.path()), Vec::<String>::new());
    }
}
