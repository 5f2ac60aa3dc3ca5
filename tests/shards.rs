//! Sharded runs (issue 13 item 3): `mc-render --shard i/n` renders a slice of the surface voxels,
//! and `merge-shards` joins the slices into exactly what one unsharded run writes.

mod common;

use common::*;
use printvol::io::json::read_json;
use printvol::transport::RenderSidecar;
use std::path::{Path, PathBuf};

const MAKE_VOLUMES: &str = env!("CARGO_BIN_EXE_make-volumes");
const SURFACE: &str = env!("CARGO_BIN_EXE_surface-voxels");
const RENDER: &str = env!("CARGO_BIN_EXE_mc-render");
const MERGE: &str = env!("CARGO_BIN_EXE_merge-shards");

const SIDE_FILES: [&str; 3] = ["a.npy", "a.stderr.npy", "a.samples.npy"];

/// The `edge` test volume and its surface voxels in `dir`: (volume, positions, faces).
fn edge_surface(dir: &Path) -> (String, String, String) {
    let vols = dir.join("volumes");
    run_ok(MAKE_VOLUMES, &["--only", "edge", "--out-dir", vols.to_str().unwrap(), "--quiet"]);
    let surface = dir.join("surface");
    let volume = vols.join("edge_discrete_volume.gz");
    run_ok(SURFACE, &["--volume", volume.to_str().unwrap(), "-o", surface.to_str().unwrap(), "--quiet"]);
    let s = |p: PathBuf| p.to_str().unwrap().to_string();
    (s(volume), s(surface.join("positions.npy")), s(surface.join("faces.npy")))
}

/// mc-render at 4 spp into `dir/a.npy`, of `shard` if given, with `extra` flags.
fn render(input: &(String, String, String), dir: &Path, shard: Option<&str>, extra: &[&str]) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let out = dir.join("a.npy");
    let mut args = vec!["--volume", &input.0, "--positions", &input.1, "--faces", &input.2, "--spp", "4", "--quiet"];
    args.extend(["-o", out.to_str().unwrap()]);
    if let Some(s) = shard {
        args.extend(["--shard", s]);
    }
    args.extend(extra);
    run_ok(RENDER, &args);
    out
}

fn merge(parts: &[&Path], out: &Path) -> std::process::Output {
    let mut args = vec!["--kind", "appearance", "--quiet", "-o", out.to_str().unwrap()];
    args.extend(parts.iter().map(|p| p.to_str().unwrap()));
    run_tool(MERGE, &args)
}

#[test]
fn three_merged_shards_are_the_unsharded_run_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let input = edge_surface(dir.path());
    let whole = render(&input, &dir.path().join("whole"), None, &[]);
    let parts: Vec<PathBuf> =
        (0..3).map(|i| render(&input, &dir.path().join(format!("s{i}")), Some(&format!("{i}/3")), &[])).collect();

    // Each shard is its slice, and its sidecar records it.
    let total = printvol::io::npy::read_array::<i32>(Path::new(&input.1)).unwrap().shape[0];
    let mut rows = 0;
    for (i, part) in parts.iter().enumerate() {
        let sidecar: RenderSidecar = read_json(&part.with_extension("json")).unwrap();
        let of = sidecar.shard.expect("a shard's sidecar records the shard");
        assert_eq!((of.shard.index, of.shard.count, of.total), (i, 3, total));
        let n = printvol::io::npy::read_array::<f32>(part).unwrap().shape[0];
        assert_eq!(n, of.shard.range(total).len());
        rows += n;
    }
    assert_eq!(rows, total);

    let merged = dir.path().join("merged/a.npy");
    std::fs::create_dir_all(merged.parent().unwrap()).unwrap();
    let refs: Vec<&Path> = parts.iter().map(|p| p.as_path()).collect();
    let out = merge(&refs, &merged);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for name in SIDE_FILES {
        let a = std::fs::read(whole.with_file_name(name)).unwrap();
        let b = std::fs::read(merged.with_file_name(name)).unwrap();
        assert!(a == b, "{name}: the merge differs from the unsharded run");
    }
    let w: RenderSidecar = read_json(&whole.with_extension("json")).unwrap();
    let m: RenderSidecar = read_json(&merged.with_extension("json")).unwrap();
    assert_eq!(m.shard, None);
    assert_eq!((&m.volume, &m.positions, &m.faces, &m.settings), (&w.volume, &w.positions, &w.faces, &w.settings));
    let (wr, mr) = (&w.report, &m.report);
    assert_eq!(
        (mr.paths, mr.real_collisions, mr.null_collisions, mr.interface_hits, mr.voxel_steps),
        (wr.paths, wr.real_collisions, wr.null_collisions, wr.interface_hits, wr.voxel_steps)
    );
    assert_eq!((mr.longest_path, mr.escaped_by_face, mr.absorbed), (wr.longest_path, wr.escaped_by_face, wr.absorbed));
    let seconds: f64 =
        parts.iter().map(|p| read_json::<RenderSidecar>(&p.with_extension("json")).unwrap().report.seconds).sum();
    assert!((mr.seconds - seconds).abs() < 1e-9, "{} != {seconds}", mr.seconds);

    // Bad merges are refused, naming the file, and leave no output.
    let bad = dir.path().join("bad/a.npy");
    std::fs::create_dir_all(bad.parent().unwrap()).unwrap();
    let refused = |parts: &[&Path], needles: &[&str]| {
        let out = merge(parts, &bad);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{parts:?} should be refused: {err}");
        for n in needles {
            assert!(err.contains(n), "{parts:?}: expected {n:?} in {err}");
        }
        assert!(std::fs::read_dir(bad.parent().unwrap()).unwrap().next().is_none(), "a refused merge left files");
    };
    let json = |p: &Path| p.with_extension("json").display().to_string();
    refused(&[refs[1], refs[0], refs[2]], &[&json(refs[1]), "shard 1/3 is given in place 0"]);
    refused(&refs[..2], &[&json(refs[0]), "one of 3, but 2 shards are merged"]);
    refused(&[&whole], &[&json(&whole), "not a shard"]);
    let other = render(&input, &dir.path().join("seed1"), Some("2/3"), &["--seed", "1"]);
    refused(&[refs[0], refs[1], &other], &[&json(&other), "settings not as in the first shard"]);
    refused(&[refs[0], refs[1], &merged], &[&json(&merged), "not a shard"]);
    // The output may not be one of the inputs.
    let out = merge(&refs, refs[2]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("refusing to overwrite an input"));
}

#[test]
fn a_shard_out_of_range_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let input = edge_surface(dir.path());
    let out = dir.path().join("a.npy");
    for (spec, needle) in [
        ("3/3", "the shard index must be below the number of shards"),
        ("0/0", "the number of shards must be at least 1"),
        ("1-3", "expected i/n"),
    ] {
        let args =
            ["--volume", &input.0, "--positions", &input.1, "--spp", "1", "--shard", spec, "-o", out.to_str().unwrap()];
        let res = run_tool(RENDER, &args);
        let err = String::from_utf8_lossy(&res.stderr);
        assert!(!res.status.success() && err.contains(needle), "{spec}: {err}");
        assert!(!out.exists());
    }
}

// Config A in shards: query-stencils --shard i/n → rpnn-predict → merge-shards --kind plain.

const QUERY: &str = env!("CARGO_BIN_EXE_query-stencils");
const PREDICT: &str = env!("CARGO_BIN_EXE_rpnn-predict");

/// query-stencils --source box into `dir/q_*`, of `shard` if given; returns the prefix.
fn box_stencils(input: &(String, String, String), dir: &Path, shard: Option<&str>) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let prefix = dir.join("q");
    let mut args = vec!["--source", "box", "--volume", &input.0, "--positions", &input.1, "--quiet"];
    args.extend(["-o", prefix.to_str().unwrap()]);
    if let Some(s) = shard {
        args.extend(["--shard", s]);
    }
    run_ok(QUERY, &args);
    prefix
}

fn predict(model: &Path, prefix: &Path, out: &Path) {
    run_ok(
        PREDICT,
        &[
            "--model",
            model.to_str().unwrap(),
            "--stencils",
            prefix.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--quiet",
        ],
    );
}

#[test]
fn config_a_in_three_merged_shards_is_the_unsharded_run_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let input = edge_surface(dir.path());
    let model = dir.path().join("model");
    run_ok(PREDICT, &["init", "--seed", "5", "-o", model.to_str().unwrap(), "--quiet"]);

    let whole = box_stencils(&input, &dir.path().join("whole"), None);
    let whole_out = dir.path().join("whole/a.npy");
    predict(&model, &whole, &whole_out);

    let file = |prefix: &Path, name: &str| prefix.with_file_name(format!("q_{name}.npy"));
    let whole_stencils = printvol::io::npy::read_array::<f32>(&file(&whole, "stencils")).unwrap();
    let whole_positions = printvol::io::npy::read_array::<i32>(&file(&whole, "positions")).unwrap();
    let total = whole_positions.shape[0];
    assert!(total >= 3, "the edge volume has {total} surface voxels");
    let per_row = whole_stencils.data.len() / total;

    let mut parts = Vec::new();
    for i in 0..3 {
        let shard: printvol::io::shard::Shard = format!("{i}/3").parse().unwrap();
        let prefix = box_stencils(&input, &dir.path().join(format!("s{i}")), Some(&shard.to_string()));
        // The shard's three files: its rows of the unsharded run's, and the same out_shape.
        let rows = shard.range(total);
        let stencils = printvol::io::npy::read_array::<f32>(&file(&prefix, "stencils")).unwrap();
        assert_eq!(stencils.shape[0], rows.len());
        assert_eq!(stencils.shape[1..], whole_stencils.shape[1..]);
        assert!(stencils.data == whole_stencils.data[rows.start * per_row..rows.end * per_row], "{shard}: stencils");
        let positions = printvol::io::npy::read_array::<i32>(&file(&prefix, "positions")).unwrap();
        assert_eq!(positions.shape, vec![rows.len(), 3]);
        assert!(positions.data == whole_positions.data[rows.start * 3..rows.end * 3], "{shard}: positions");
        let shape = std::fs::read(file(&prefix, "out_shape")).unwrap();
        assert!(shape == std::fs::read(file(&whole, "out_shape")).unwrap(), "{shard}: out_shape");
        let out = prefix.with_file_name("a.npy");
        predict(&model, &prefix, &out);
        parts.push(out);
    }

    let merged = dir.path().join("merged.npy");
    let mut args = vec!["--kind", "plain", "--positions", &input.1, "--quiet", "-o", merged.to_str().unwrap()];
    args.extend(parts.iter().map(|p| p.to_str().unwrap()));
    run_ok(MERGE, &args);
    assert!(std::fs::read(&merged).unwrap() == std::fs::read(&whole_out).unwrap(), "the merged appearance differs");

    // rpnn-predict --shard i/3 on the unsharded stencils: the same rows, from a file and a stream.
    let whole_appearance = printvol::io::npy::read_array::<f32>(&whole_out).unwrap();
    let stencil_bytes = std::fs::read(file(&whole, "stencils")).unwrap();
    for i in 0..3 {
        let shard = format!("{i}/3");
        let rows = shard.parse::<printvol::io::shard::Shard>().unwrap().range(total);
        let out = dir.path().join(format!("p{i}.npy"));
        let (m, w, o) = (model.to_str().unwrap(), whole.to_str().unwrap(), out.to_str().unwrap());
        run_ok(PREDICT, &["--model", m, "--stencils", w, "--shard", &shard, "--quiet", "-o", o]);
        let got = printvol::io::npy::read_array::<f32>(&out).unwrap();
        assert!(got.data == whole_appearance.data[rows.start * 3..rows.end * 3], "rpnn-predict --shard {shard}");
        use std::io::Write;
        let mut child = std::process::Command::new(PREDICT)
            .args(["--model", m, "--stencils", "-", "--shard", &shard, "--quiet", "-o", o])
            .stdin(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let _ = child.stdin.take().unwrap().write_all(&stencil_bytes);
        let res = child.wait_with_output().unwrap();
        assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
        let streamed = printvol::io::npy::read_array::<f32>(&out).unwrap();
        assert!(streamed.data == got.data, "rpnn-predict --stencils - --shard {shard}");
    }

    // A part of another dtype (int32 positions, also 3 columns) is refused, naming the file, and
    // nothing is written.
    let bad = dir.path().join("bad.npy");
    let other = file(&whole, "positions");
    let plain = |files: &[&Path]| {
        let mut args = vec!["--kind", "plain", "--positions", &input.1, "-o", bad.to_str().unwrap()];
        args.extend(files.iter().map(|p| p.to_str().unwrap()));
        run_tool(MERGE, &args)
    };
    let out = plain(&[&parts[0], &parts[1], &other]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains(other.to_str().unwrap()), "{err}");
    assert!(!bad.exists());
    // Shards that do not cover the positions: one missing (shard 0/2 of N has other rows than 0/3).
    let out = plain(&[&parts[0], &parts[1]]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.code() == Some(1) && err.contains("not the shards 0/2"), "{err}");
    assert!(!bad.exists());
}

#[test]
fn query_stencils_refuses_a_bad_shard_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let input = edge_surface(dir.path());
    let prefix = dir.path().join("out/q");
    std::fs::create_dir_all(prefix.parent().unwrap()).unwrap();
    let total = printvol::io::npy::read_array::<i32>(Path::new(&input.1)).unwrap().shape[0];
    let empty = format!("{total}/{}", total + 1);
    for (spec, needle) in [
        ("3/3", "the shard index must be below the number of shards"),
        ("0/0", "the number of shards must be at least 1"),
        ("1-3", "expected i/n"),
        (empty.as_str(), "no rows"),
    ] {
        let args = ["--source", "box", "--volume", &input.0, "--positions", &input.1, "--shard", spec];
        let res = run_tool(QUERY, &[&args[..], &["-o", prefix.to_str().unwrap()]].concat());
        let err = String::from_utf8_lossy(&res.stderr);
        assert!(!res.status.success() && err.contains(needle), "{spec}: {err}");
        assert!(std::fs::read_dir(prefix.parent().unwrap()).unwrap().next().is_none(), "{spec} left files");
    }
}
