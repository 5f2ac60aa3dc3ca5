//! to-vdb and the vdb module: every written grid read back by OpenVDB itself (pyopenvdb, OpenVDB
//! 10.0.1: names, class, type, voxel size, background, active voxel count, every value), float
//! grids also through our reader (`printvol::vdb::reader`), a byte-exact golden file, label grids (ours and OpenVDB's) loaded as
//! volumes, and bad input.
//!
//! The pyopenvdb checks run when `/usr/bin/python3 -c "import pyopenvdb"` works (Debian's
//! python3-openvdb); with CI=true a missing pyopenvdb fails the tests instead of skipping them.
//! Vec3 grids are checked by pyopenvdb only: our reader reads float and int32 grids.

mod common;

use common::*;
use printvol::io::npy::write_array;
use printvol::materials::AIR;
use printvol::vdb::{self, Compression, GridBuilder, Transform};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::Command;

const EXE: &str = env!("CARGO_BIN_EXE_to-vdb");
const PYTHON: &str = "/usr/bin/python3";

fn checker() -> PathBuf {
    repo_root().join("tests/python/check_vdb.py")
}

/// Whether pyopenvdb can be used; under CI=true its absence is a failure.
fn pyopenvdb() -> bool {
    let ok = Command::new(PYTHON).args(["-c", "import pyopenvdb"]).output().is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true but {PYTHON} cannot import pyopenvdb: apt-get install python3-openvdb"
        );
        eprintln!("skipping the OpenVDB checks: {PYTHON} cannot import pyopenvdb (apt-get install python3-openvdb)");
    }
    ok
}

/// Runs check_vdb.py on `files` (entries of its spec); returns its summary line.
fn openvdb_check(dir: &Path, files: Vec<Value>) -> Value {
    let spec = dir.join(format!("spec-{}.json", files.len()));
    std::fs::write(&spec, serde_json::to_vec(&json!({ "files": files })).unwrap()).unwrap();
    let out = Command::new(PYTHON).arg(checker()).arg("check").arg(&spec).output().unwrap();
    assert!(out.status.success(), "pyopenvdb check failed:\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The expected content of one grid, as check_vdb.py takes it (index x, y, z).
struct Expected {
    name: String,
    float: bool,
    background: Vec<f32>,
    ijk: Vec<[i32; 3]>,
    values: Vec<f32>,
}

impl Expected {
    fn spec(&self, dir: &Path, voxel: [f64; 3]) -> Value {
        let positions = dir.join(format!("want-{}-ijk.npy", self.name));
        let values = dir.join(format!("want-{}-values.npy", self.name));
        let n = self.ijk.len();
        write_array(&positions, &[n, 3], &self.ijk.concat()).unwrap();
        let shape = if self.float { vec![n] } else { vec![n, 3] };
        write_array(&values, &shape, &self.values).unwrap();
        json!({
            "name": self.name, "type": if self.float { "FloatGrid" } else { "Vec3SGrid" }, "class": "unknown",
            "voxel_size": voxel,
            "background": if self.float { json!(self.background[0]) } else { json!(self.background) },
            "positions": positions, "values": values,
        })
    }

    /// Compares with the grid as our reader reads it.
    fn assert_our_reader(&self, path: &Path, voxel: [f64; 3]) {
        assert!(self.float);
        let grid = vdb::read_scalar_grid(path, Some(&self.name)).unwrap();
        assert_eq!(grid.grid_type, "Tree_float_5_4_3");
        assert_eq!(grid.transform, Transform { voxel_size_xyz: voxel, translation_xyz: [0.0; 3] });
        assert_eq!(grid.background, self.background[0] as f64, "{}: background", self.name);
        let mut got = grid.voxels.clone();
        let mut want: Vec<([i32; 3], f64)> = self.ijk.iter().zip(&self.values).map(|(p, &v)| (*p, v as f64)).collect();
        got.sort_by_key(|v| v.0);
        want.sort_by_key(|v| v.0);
        assert_eq!(got.len(), want.len(), "{}: active voxels through our reader", self.name);
        assert!(got == want, "{}: our reader reads other voxels or values", self.name);
    }
}

fn file_spec(path: &Path, compression: &str, grids: Vec<Value>) -> Value {
    json!({"path": path, "compression": compression, "grids": grids})
}

/// A deterministic, non-round linear RGB per voxel.
fn colour(zyx: [i32; 3]) -> [f32; 3] {
    let [z, y, x] = zyx.map(|c| c as f32);
    [(0.37 * x + 0.11 * z).sin() * 0.5 + 0.5, (0.23 * y - 0.05 * x).cos() * 0.4 + 0.45, ((x + y + z) * 0.017).fract()]
}

/// The surface-like sample set: voxels of the 194 × 62 × 124 sphere5mm9 frame whose centre lies in
/// a shell 0.08 mm inside the 2.5 mm sphere (62 840 voxels), in raster order; positions (z, y, x).
fn sphere_shell() -> Vec<[i32; 3]> {
    let [nz, ny, nx] = [194, 62, 124];
    let [vx, vy, vz] = PRINTER_VOXEL_MM_XYZ;
    let c = [nx as f64 * vx / 2.0, ny as f64 * vy / 2.0, nz as f64 * vz / 2.0];
    let mut out = Vec::new();
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let d = (((x as f64 + 0.5) * vx - c[0]).powi(2)
                    + ((y as f64 + 0.5) * vy - c[1]).powi(2)
                    + ((z as f64 + 0.5) * vz - c[2]).powi(2))
                .sqrt();
                if d <= 2.5 && d > 2.5 - 0.08 {
                    out.push([z, y, x]);
                }
            }
        }
    }
    out
}

fn xyz(zyx: [i32; 3]) -> [i32; 3] {
    [zyx[2], zyx[1], zyx[0]]
}

fn voxel_arg() -> String {
    PRINTER_VOXEL_MM_XYZ.map(|v| v.to_string()).join(",")
}

fn write_positions(path: &Path, positions: &[[i32; 3]]) {
    write_array(path, &[positions.len(), 3], &positions.concat()).unwrap();
}

fn log_line(out: &std::process::Output) -> Value {
    let stderr = String::from_utf8_lossy(&out.stderr);
    let line = stderr.lines().rev().find(|l| l.contains("\"event\":\"written\"")).expect("a 'written' log line");
    serde_json::from_str(line).unwrap()
}

#[test]
fn prediction_grid_of_a_sphere_surface_read_by_openvdb() {
    let dir = tempfile::tempdir().unwrap();
    let positions = sphere_shell();
    assert_eq!(positions.len(), 62_840);
    let values: Vec<[f32; 3]> = positions.iter().map(|&p| colour(p)).collect();
    let (ppath, vpath) = (dir.path().join("positions.npy"), dir.path().join("appearance.npy"));
    write_positions(&ppath, &positions);
    write_array(&vpath, &[positions.len(), 3], &values.concat()).unwrap();
    let voxel = voxel_arg();
    let expected = Expected {
        name: "prediction".into(),
        float: false,
        background: vec![-1.0; 3],
        ijk: positions.iter().map(|&p| xyz(p)).collect(),
        values: values.concat(),
    };
    let mut files = Vec::new();
    let mut sizes = Vec::new();
    for compression in ["zip", "none"] {
        let out = dir.path().join(format!("appearance-{compression}.vdb"));
        let args = [
            "--values",
            vpath.to_str().unwrap(),
            "--positions",
            ppath.to_str().unwrap(),
            "--voxel-size",
            &voxel,
            "--grid-name",
            "prediction",
            "--compression",
            compression,
            "--quiet",
            "-o",
            out.to_str().unwrap(),
        ];
        let run = run_ok(EXE, &args);
        let log = log_line(&run);
        assert_eq!(log["active_voxels"], 62_840);
        eprintln!(
            "to-vdb, {compression}: {} voxels in {:.3} s (this build's profile), {} bytes",
            log["active_voxels"],
            log["seconds"].as_f64().unwrap(),
            log["bytes"]
        );
        sizes.push(std::fs::metadata(&out).unwrap().len());
        // Our reader lists the grid and its type (it does not read Vec3 values).
        assert_eq!(vdb::list_grids(&out).unwrap(), vec![("prediction".to_string(), "Tree_vec3s_5_4_3".to_string())]);
        files.push(file_spec(&out, compression, vec![expected.spec(dir.path(), PRINTER_VOXEL_MM_XYZ)]));
    }
    assert!(sizes[0] < sizes[1] / 2, "zip should shrink the file: {sizes:?}");
    if pyopenvdb() {
        let summary = openvdb_check(dir.path(), files);
        assert_eq!(summary["voxels"], 2 * 62_840, "{summary}");
    }
}

#[test]
fn per_channel_and_scalar_grids_read_by_openvdb_and_our_reader() {
    let dir = tempfile::tempdir().unwrap();
    // A volume to take the voxel size from (--like), anisotropic and not the printer's.
    let volume = Volume::filled([40, 30, 50], AIR, [0.05, 0.08, 0.02]);
    let like = dir.path().join("frame.npy");
    volume.save(&like, None).unwrap();
    let positions: Vec<[i32; 3]> = (0..700).map(|i| [(i * 7) % 40, (i * 13) % 30, (i * 31) % 50]).collect();
    let mut seen = std::collections::HashSet::new();
    let positions: Vec<[i32; 3]> = positions.into_iter().filter(|p| seen.insert(*p)).collect();
    let values: Vec<[f32; 3]> = positions.iter().map(|&p| colour(p)).collect();
    let (ppath, vpath, spath) = (dir.path().join("p.npy"), dir.path().join("rgb.npy"), dir.path().join("s.npy"));
    write_positions(&ppath, &positions);
    write_array(&vpath, &[positions.len(), 3], &values.concat()).unwrap();
    let scalar: Vec<f32> = values.iter().map(|v| v[0] - v[1]).collect();
    write_array(&spath, &[positions.len()], &scalar).unwrap();
    let ijk: Vec<[i32; 3]> = positions.iter().map(|&p| xyz(p)).collect();
    let voxel = volume.voxel_size_xyz();

    let channels = dir.path().join("channels.vdb");
    let like_s = like.to_str().unwrap();
    run_ok(
        EXE,
        &[
            "--values",
            vpath.to_str().unwrap(),
            "--positions",
            ppath.to_str().unwrap(),
            "--like",
            like_s,
            "--grid-name",
            "rgb",
            "--per-channel",
            "--compression",
            "none",
            "-o",
            channels.to_str().unwrap(),
        ],
    );
    let single = dir.path().join("single.vdb");
    run_ok(
        EXE,
        &[
            "--values",
            spath.to_str().unwrap(),
            "--positions",
            ppath.to_str().unwrap(),
            "--like",
            like_s,
            "--grid-name",
            "difference",
            "--background",
            "0.25",
            "-o",
            single.to_str().unwrap(),
        ],
    );

    let per_channel: Vec<Expected> = (0..3)
        .map(|c| Expected {
            name: format!("rgb_c{c}"),
            float: true,
            background: vec![-1.0],
            ijk: ijk.clone(),
            values: values.iter().map(|v| v[c]).collect(),
        })
        .collect();
    let difference =
        Expected { name: "difference".into(), float: true, background: vec![0.25], ijk: ijk.clone(), values: scalar };
    for e in &per_channel {
        e.assert_our_reader(&channels, voxel);
    }
    difference.assert_our_reader(&single, voxel);
    if pyopenvdb() {
        let files = vec![
            file_spec(&channels, "none", per_channel.iter().map(|e| e.spec(dir.path(), voxel)).collect()),
            file_spec(&single, "zip", vec![difference.spec(dir.path(), voxel)]),
        ];
        let summary = openvdb_check(dir.path(), files);
        assert_eq!(summary["grids"], 4, "{summary}");
    }
}

/// A dense (z, y, x) array with zeros (inactive) and non-zero values (active).
fn dense_field(shape: [usize; 3]) -> Vec<f32> {
    let [nz, ny, nx] = shape;
    let mut out = vec![0.0f32; nz * ny * nx];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                if (x * 3 + y * 5 + z * 7) % 4 != 0 {
                    out[(z * ny + y) * nx + x] = colour([z as i32, y as i32, x as i32])[0] + 0.01;
                }
            }
        }
    }
    out
}

/// The non-zero voxels of a dense array as check_vdb.py's expectation.
fn nonzero(name: &str, shape: [usize; 3], at: impl Fn(usize) -> Vec<f32>, float: bool) -> Expected {
    let [nz, ny, nx] = shape;
    let (mut ijk, mut values) = (Vec::new(), Vec::new());
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let v = at((z * ny + y) * nx + x);
                if v.iter().any(|&c| c != 0.0) {
                    ijk.push([x as i32, y as i32, z as i32]);
                    values.extend(v);
                }
            }
        }
    }
    Expected { name: name.into(), float, background: vec![0.0; if float { 1 } else { 3 }], ijk, values }
}

#[test]
fn dense_arrays_and_pyramid_levels() {
    let dir = tempfile::tempdir().unwrap();
    let voxel = [0.1, 0.2, 0.05];
    let voxel_s = "0.1,0.2,0.05";
    let shape = [9, 20, 37]; // crosses leaf boundaries on every axis
    let n: usize = shape.iter().product();
    let field = dense_field(shape);
    let fpath = dir.path().join("field.npy");
    write_array(&fpath, &shape, &field).unwrap();
    let colours: Vec<f32> = (0..n)
        .flat_map(|i| {
            let v = field[i];
            if v == 0.0 { [0.0; 3] } else { [v, v * 0.5, 1.0 - v] }
        })
        .collect();
    let cpath = dir.path().join("colours.npy");
    write_array(&cpath, &[shape[0], shape[1], shape[2], 3], &colours).unwrap();
    // A small pyramid (3, 9, z, y, x, 2) with zeros in some voxels.
    let pshape = [4usize, 6, 11];
    let pn: usize = pshape.iter().product();
    let pyramid: Vec<f32> = (0..3 * 9 * pn * 2)
        .map(|i| if (i / 2) % 5 == 0 { 0.0 } else { ((i as f32) * 0.618).fract() * (1 + i % 3) as f32 })
        .collect();
    let ppath = dir.path().join("pyramid.npy");
    write_array(&ppath, &[3, 9, pshape[0], pshape[1], pshape[2], 2], &pyramid).unwrap();

    let outs = ["field.vdb", "colours.vdb", "pyramid.vdb"].map(|f| dir.path().join(f));
    let o = outs.each_ref().map(|p| p.to_str().unwrap());
    run_ok(EXE, &["--values", fpath.to_str().unwrap(), "--voxel-size", voxel_s, "--grid-name", "field", "-o", o[0]]);
    run_ok(EXE, &["--values", cpath.to_str().unwrap(), "--voxel-size", voxel_s, "--grid-name", "colours", "-o", o[1]]);
    let run = run_ok(
        EXE,
        &[
            "--values",
            ppath.to_str().unwrap(),
            "--voxel-size",
            voxel_s,
            "--grid-name",
            "pyr",
            "--levels",
            "0,3",
            "--compression",
            "none",
            "-o",
            o[2],
        ],
    );
    let names: Vec<String> =
        log_line(&run)["grids"].as_array().unwrap().iter().map(|g| g["name"].as_str().unwrap().to_string()).collect();
    assert_eq!(names.len(), 12);
    assert_eq!(names[..4], ["pyr_c0_l0_sigma_s", "pyr_c0_l0_sigma_a", "pyr_c0_l3_sigma_s", "pyr_c0_l3_sigma_a"]);

    let field_grid = nonzero("field", shape, |i| vec![field[i]], true);
    assert!(field_grid.ijk.len() > n / 2 && field_grid.ijk.len() < n);
    field_grid.assert_our_reader(&outs[0], voxel);
    let colour_grid = nonzero("colours", shape, |i| colours[3 * i..3 * i + 3].to_vec(), false);
    let mut levels = Vec::new();
    for c in 0..3 {
        for l in [0, 3] {
            for (s, what) in ["sigma_s", "sigma_a"].iter().enumerate() {
                let at = |i: usize| vec![pyramid[((c * 9 + l) * pn + i) * 2 + s]];
                let e = nonzero(&format!("pyr_c{c}_l{l}_{what}"), pshape, at, true);
                e.assert_our_reader(&outs[2], voxel);
                levels.push(e);
            }
        }
    }
    if pyopenvdb() {
        let files = vec![
            file_spec(&outs[0], "zip", vec![field_grid.spec(dir.path(), voxel)]),
            file_spec(&outs[1], "zip", vec![colour_grid.spec(dir.path(), voxel)]),
            file_spec(&outs[2], "none", levels.iter().map(|e| e.spec(dir.path(), voxel)).collect()),
        ];
        let summary = openvdb_check(dir.path(), files);
        assert_eq!(summary["grids"], 14, "{summary}");
    }
}

#[test]
fn golden_prediction_file() {
    let dir = tempfile::tempdir().unwrap();
    // A small sphere's shell in a 20 × 12 × 16 frame (z, y, x), printer voxels.
    let mut positions = Vec::new();
    for z in 0..20i32 {
        for y in 0..12i32 {
            for x in 0..16i32 {
                let d = ((x as f64 - 7.5) / 7.0).powi(2)
                    + ((y as f64 - 5.5) / 5.0).powi(2)
                    + ((z as f64 - 9.5) / 9.0).powi(2);
                if (0.75..=1.0).contains(&d) {
                    positions.push([z, y, x]);
                }
            }
        }
    }
    let values: Vec<f32> = positions.iter().flat_map(|&p| colour(p)).collect();
    let (ppath, vpath) = (dir.path().join("p.npy"), dir.path().join("v.npy"));
    write_positions(&ppath, &positions);
    write_array(&vpath, &[positions.len(), 3], &values).unwrap();
    let out = dir.path().join("prediction.vdb");
    run_ok(
        EXE,
        &[
            "--values",
            vpath.to_str().unwrap(),
            "--positions",
            ppath.to_str().unwrap(),
            "--voxel-size",
            &voxel_arg(),
            "--grid-name",
            "prediction",
            "-o",
            out.to_str().unwrap(),
        ],
    );
    let bytes = std::fs::read(&out).unwrap();
    let golden = golden_dir("vdb").join("prediction.vdb");
    if update_golden() {
        std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
        std::fs::write(&golden, &bytes).unwrap();
    }
    let want =
        std::fs::read(&golden).unwrap_or_else(|e| panic!("{}: {e} (UPDATE_GOLDEN=1 writes it)", golden.display()));
    assert!(want.len() < 50_000, "golden file too large: {} bytes", want.len());
    assert!(bytes == want, "to-vdb output differs from {} ({} vs {} bytes)", golden.display(), bytes.len(), want.len());
    if pyopenvdb() {
        let expected = Expected {
            name: "prediction".into(),
            float: false,
            background: vec![-1.0; 3],
            ijk: positions.iter().map(|&p| xyz(p)).collect(),
            values,
        };
        openvdb_check(
            dir.path(),
            vec![file_spec(&golden, "zip", vec![expected.spec(dir.path(), PRINTER_VOXEL_MM_XYZ)])],
        );
    }
}

/// A label volume with all seven labels inside a one-voxel air border.
fn label_volume() -> Volume {
    let shape = [7, 9, 12];
    let mut labels = vec![AIR; shape.iter().product()];
    for z in 1..6 {
        for y in 1..8 {
            for x in 1..11 {
                labels[(z * 9 + y) * 12 + x] = ((x * 3 + y * 5 + z) % 7) as u8;
            }
        }
    }
    Volume::new(shape, labels, PRINTER_VOXEL_MM_XYZ)
}

#[test]
fn label_volumes_round_trip_through_vdb() {
    let dir = tempfile::tempdir().unwrap();
    let volume = label_volume();
    let like = dir.path().join("labels.npy");
    volume.save(&like, None).unwrap();
    let floats: Vec<f32> = volume.labels.iter().map(|&l| l as f32).collect();
    let fpath = dir.path().join("labels-f32.npy");
    write_array(&fpath, &volume.shape, &floats).unwrap();
    // Dense labels with air as the background: air inactive, every material voxel (cyan 0 too) active.
    let out = dir.path().join("labels.vdb");
    run_ok(
        EXE,
        &[
            "--values",
            fpath.to_str().unwrap(),
            "--like",
            like.to_str().unwrap(),
            "--grid-name",
            "labels",
            "--background",
            "5",
            "-o",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(Volume::load(&out).unwrap(), volume);
    // --like takes a .vdb volume too.
    let again = dir.path().join("again.vdb");
    run_ok(
        EXE,
        &[
            "--values",
            fpath.to_str().unwrap(),
            "--like",
            out.to_str().unwrap(),
            "--grid-name",
            "labels",
            "--background",
            "5",
            "-o",
            again.to_str().unwrap(),
        ],
    );
    assert_eq!(std::fs::read(&again).unwrap(), std::fs::read(&out).unwrap());

    // An int32 grid with a translation, written through the library.
    let mut builder = GridBuilder::<i32>::new(5);
    let [nz, ny, nx] = volume.shape;
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                if volume.get(z, y, x) != AIR {
                    builder.set([x as i32 + 100, y as i32 - 40, z as i32 + 3], volume.get(z, y, x) as i32);
                }
            }
        }
    }
    let transform = Transform { voxel_size_xyz: PRINTER_VOXEL_MM_XYZ, translation_xyz: [1.0, 2.0, -3.0] };
    let ints = dir.path().join("ints.vdb");
    vdb::write_grids(&ints, &[builder.build("material", transform)], Compression::Zip).unwrap();
    let loaded = Volume::load(&ints).unwrap();
    assert_eq!((loaded.shape, &loaded.labels), (volume.shape, &volume.labels));
    let v = PRINTER_VOXEL_MM_XYZ;
    let min = [1.0 + 100.0 * v[0], 2.0 - 40.0 * v[1], -3.0 + 3.0 * v[2]];
    for a in 0..3 {
        assert!((loaded.bbox_min_xyz[a] - min[a]).abs() < 1e-12, "bbox_min {:?} vs {min:?}", loaded.bbox_min_xyz);
        assert!((loaded.voxel_size_xyz()[a] - v[a]).abs() < 1e-12);
    }

    // Not a label grid, not a VDB file.
    let rgb = dir.path().join("rgb.vdb");
    let mut b3 = GridBuilder::<[f32; 3]>::new([0.0; 3]);
    b3.set([1, 2, 3], [0.5; 3]);
    vdb::write_grids(&rgb, &[b3.build("prediction", Transform::scale([0.1; 3]).unwrap())], Compression::None).unwrap();
    let err = Volume::load(&rgb).unwrap_err().to_string();
    assert!(err.contains("rgb.vdb") && err.contains("no float or int32 grid"), "{err}");
    let junk = dir.path().join("junk.vdb");
    std::fs::write(&junk, b"not a vdb file at all").unwrap();
    let err = Volume::load(&junk).unwrap_err().to_string();
    assert!(err.contains("junk.vdb") && err.contains("not an OpenVDB file"), "{err}");
    let err = Volume::load(&dir.path().join("missing.vdb")).unwrap_err().to_string();
    assert!(err.contains("missing.vdb"), "{err}");
}

#[test]
fn label_grids_written_by_openvdb_load_as_volumes() {
    if !pyopenvdb() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(PYTHON).arg(checker()).arg("fixtures").arg(dir.path()).output().unwrap();
    assert!(out.status.success(), "fixtures: {}", String::from_utf8_lossy(&out.stderr));
    let fixtures: Value = serde_json::from_slice(&std::fs::read(dir.path().join("fixtures.json")).unwrap()).unwrap();
    let mut maps = Vec::new();
    for f in fixtures.as_array().unwrap() {
        let path = dir.path().join(f["file"].as_str().unwrap());
        maps.push(f["map"].as_str().unwrap().to_string());
        let volume = Volume::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let voxels: Vec<[i64; 4]> = f["voxels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| {
                let v: Vec<i64> = v.as_array().unwrap().iter().map(|c| c.as_i64().unwrap()).collect();
                [v[0], v[1], v[2], v[3]]
            })
            .collect();
        let lo: [i64; 3] = std::array::from_fn(|a| voxels.iter().map(|v| v[a]).min().unwrap() - 1);
        let hi: [i64; 3] = std::array::from_fn(|a| voxels.iter().map(|v| v[a]).max().unwrap() + 1);
        assert_eq!(volume.shape, [hi[2] - lo[2] + 1, hi[1] - lo[1] + 1, hi[0] - lo[0] + 1].map(|d| d as usize));
        assert_eq!(volume.material_voxels(), voxels.len(), "{}", path.display());
        for v in &voxels {
            let [x, y, z] = std::array::from_fn(|a| (v[a] - lo[a]) as usize);
            assert_eq!(volume.get(z, y, x) as i64, v[3], "{} at {v:?}", path.display());
        }
        for a in 0..3 {
            let vs = f["voxel_size"][a].as_f64().unwrap();
            let t = f["translation"][a].as_f64().unwrap();
            assert!((volume.voxel_size_xyz()[a] - vs).abs() < 1e-12 * vs.max(1.0));
            assert!((volume.bbox_min_xyz[a] - (t + lo[a] as f64 * vs)).abs() < 1e-9);
        }
    }
    // OpenVDB's own maps, Blosc (LZ4) with active-mask compression, and an active tile (expanded).
    assert_eq!(maps, ["ScaleMap", "UniformScaleTranslateMap"]);
    assert_eq!(fixtures[1]["tiles"], 1);
}

/// Fails cleanly (naming `needle`) and also names `also` in its message.
fn fails(args: &[&str], needle: &str, also: &str, output: &Path) {
    assert_fails_cleanly(EXE, args, needle, Some(output));
    let stderr = String::from_utf8_lossy(&run_tool(EXE, args).stderr).into_owned();
    assert!(stderr.contains(also), "{args:?}: error should mention {also:?}, got:\n{stderr}");
}

#[test]
fn bad_input_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let d = |f: &str| dir.path().join(f);
    let s = |p: &PathBuf| p.to_str().unwrap().to_string();
    let out = d("out.vdb");
    let o = s(&out);
    let voxel = voxel_arg();
    let positions: Vec<[i32; 3]> = (0..10).map(|i| [i, 2 * i, 3 * i]).collect();
    write_positions(&d("p.npy"), &positions);
    write_array(&d("v.npy"), &[10, 3], &[0.5f32; 30]).unwrap();
    write_array(&d("v9.npy"), &[9, 3], &[0.5f32; 27]).unwrap();
    write_array(&d("v64.npy"), &[10, 3], &vec![0.5f64; 30]).unwrap();
    write_array(&d("p64.npy"), &[10, 3], &vec![1i64; 30]).unwrap();
    let mut nan = vec![0.5f32; 30];
    nan[17] = f32::NAN;
    common::write_f32_npy_unchecked(&d("nan.npy"), &[10, 3], &nan);
    let mut negative = positions.clone();
    negative[4][1] = -1;
    write_positions(&d("neg.npy"), &negative);
    let mut twice = positions.clone();
    twice[7] = twice[2];
    write_positions(&d("twice.npy"), &twice);
    let frame = Volume::filled([10, 10, 10], AIR, PRINTER_VOXEL_MM_XYZ);
    frame.save(&d("frame.npy"), None).unwrap();
    write_array(&d("dense.npy"), &[4, 5, 6], &vec![1.0f32; 120]).unwrap();
    write_array(&d("s.npy"), &[10], &[1.0f32; 10]).unwrap();

    let sparse = |v: &str, p: &str| {
        vec![
            "--values".to_string(),
            s(&d(v)),
            "--positions".into(),
            s(&d(p)),
            "--voxel-size".into(),
            voxel.clone(),
            "--grid-name".into(),
            "prediction".into(),
            "-o".into(),
            o.clone(),
        ]
    };
    let run = |args: Vec<String>, needle: &str, also: &str| {
        let args: Vec<&str> = args.iter().map(|a| a.as_str()).collect();
        fails(&args, needle, also, &out);
    };
    run(sparse("v64.npy", "p.npy"), "v64.npy", "float64");
    run(sparse("v.npy", "p64.npy"), "p64.npy", "int64");
    run(sparse("v9.npy", "p.npy"), "v9.npy", "10 positions");
    run(sparse("nan.npy", "p.npy"), "nan.npy", "finite");
    run(sparse("v.npy", "neg.npy"), "neg.npy", "out of range");
    run(sparse("v.npy", "twice.npy"), "twice.npy", "repeats");
    run(sparse("missing.npy", "p.npy"), "missing.npy", "No such file");
    run(sparse("v.npy", "nowhere.npy"), "nowhere.npy", "No such file");
    run(sparse("dense.npy", "p.npy"), "dense.npy", "(N,) or (N, 3)");
    let mut beyond = sparse("v.npy", "p.npy");
    beyond.splice(4..6, ["--like".to_string(), s(&d("frame.npy"))]);
    run(beyond, "p.npy", "outside the volume");
    let mut no_frame = sparse("v.npy", "p.npy");
    no_frame.splice(4..6, ["--like".to_string(), s(&d("noframe.npy"))]);
    run(no_frame, "noframe.npy", "No such file");
    let like_dense = vec![
        "--values".to_string(),
        s(&d("dense.npy")),
        "--like".into(),
        s(&d("frame.npy")),
        "--grid-name".into(),
        "g".into(),
        "-o".into(),
        o.clone(),
    ];
    run(like_dense, "dense.npy", "differs");
    let unpositioned = vec![
        "--values".to_string(),
        s(&d("v.npy")),
        "--voxel-size".into(),
        voxel.clone(),
        "--grid-name".into(),
        "g".into(),
        "-o".into(),
        o.clone(),
    ];
    run(unpositioned, "v.npy", "need their positions");
    let mut per_channel = sparse("s.npy", "p.npy");
    per_channel.push("--per-channel".into());
    run(per_channel, "--per-channel", "3-component");
    let mut levels = sparse("v.npy", "p.npy");
    levels.extend(["--levels".to_string(), "1".into()]);
    run(levels, "--levels", "pyramid");
    let mut bad_voxel = sparse("v.npy", "p.npy");
    bad_voxel[5] = "0.1,0,0.2".into();
    run(bad_voxel, "--voxel-size", "positive");
    let mut empty_name = sparse("v.npy", "p.npy");
    empty_name[7] = String::new();
    run(empty_name, "out.vdb", "grid name");
    // The output folder must exist; nothing is created elsewhere.
    let mut no_dir = sparse("v.npy", "p.npy");
    let deep = d("no/such/dir/out.vdb");
    *no_dir.last_mut().unwrap() = s(&deep);
    let args: Vec<&str> = no_dir.iter().map(|a| a.as_str()).collect();
    assert_fails_cleanly(EXE, &args, "out.vdb", Some(&deep));
    // And the same inputs, made right, succeed.
    run_ok(EXE, &sparse("v.npy", "p.npy").iter().map(|a| a.as_str()).collect::<Vec<_>>());
    assert!(out.exists());
}

/// The acceptance case: the Config D appearance of the generated `sphere5mm9` (mc-render at
/// 4 samples per voxel and channel, on the surface of surface-voxels) written by to-vdb and read back
/// by OpenVDB itself, every value compared.
#[test]
fn sphere5mm9_config_d_appearance_read_by_openvdb() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    run_ok(env!("CARGO_BIN_EXE_make-volumes"), &["--only", "sphere5mm9", "--out-dir", &s(d), "--quiet"]);
    let volume = d.join("sphere5mm9.npy");
    let surface = d.join("surface");
    run_ok(env!("CARGO_BIN_EXE_surface-voxels"), &["--volume", &s(&volume), "--quiet", "-o", &s(&surface)]);
    let positions = surface.join("positions.npy");
    let appearance = d.join("appearance.npy");
    run_ok(
        env!("CARGO_BIN_EXE_mc-render"),
        &[
            "--volume",
            &s(&volume),
            "--positions",
            &s(&positions),
            "--faces",
            &s(&surface.join("faces.npy")),
            "--spp",
            "4",
            "--quiet",
            "-o",
            &s(&appearance),
        ],
    );
    let vdb_path = d.join("appearance.vdb");
    run_ok(
        EXE,
        &[
            "--values",
            &s(&appearance),
            "--positions",
            &s(&positions),
            "--like",
            &s(&volume),
            "--grid-name",
            "prediction",
            "--quiet",
            "-o",
            &s(&vdb_path),
        ],
    );
    let p = printvol::io::npy::read_array::<i32>(&positions).unwrap();
    let v = printvol::io::npy::read_array::<f32>(&appearance).unwrap();
    let zyx: Vec<[i32; 3]> = p.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    assert!(zyx.len() > 30_000, "sphere5mm9 has {} surface voxels", zyx.len());
    let expected = Expected {
        name: "prediction".into(),
        float: false,
        background: vec![-1.0; 3],
        ijk: zyx.iter().map(|&q| xyz(q)).collect(),
        values: v.data,
    };
    if pyopenvdb() {
        // The transform carries the volume's own voxel size ((bbox max − min)/res, x first).
        let voxel = printvol::volume::Volume::load(&volume).unwrap().voxel_size_xyz();
        let summary = openvdb_check(d, vec![file_spec(&vdb_path, "zip", vec![expected.spec(d, voxel)])]);
        assert_eq!(summary["voxels"], zyx.len(), "{summary}");
    }
}
