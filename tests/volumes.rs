//! `make-volumes`: the five deterministic test volumes (docs/pipeline.md §3.4). Every property is checked
//! here from the written files, independently of the generators; the golden label hashes only
//! guard against unnoticed changes.

mod common;

use common::{golden_dir, run_ok, run_tool, update_golden};
use printvol::materials::{AIR, BLACK, CYAN, MAGENTA, WHITE, YELLOW};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;

const EXE: &str = env!("CARGO_BIN_EXE_make-volumes");

/// Names and shapes (z, y, x) as in the thesis.
const VOLUMES: [(&str, [usize; 3]); 5] = [
    ("edge", [86, 59, 136]),
    ("checker", [76, 49, 131]),
    ("stripes", [86, 59, 136]),
    ("colorchecker", [67, 48, 131]),
    ("sphere5mm9", [194, 62, 124]),
];
const SLABS: [&str; 4] = ["edge", "checker", "stripes", "colorchecker"];
const BORDER: usize = 2;
const PRINTING: [u8; 5] = [CYAN, MAGENTA, YELLOW, BLACK, WHITE];

/// One volume as the tool wrote it.
struct Written {
    npy: Volume,
    gz: Volume,
    sidecar: serde_json::Value,
    bytes: [Vec<u8>; 2],
}

fn write_all(dir: &Path) -> BTreeMap<String, Written> {
    run_ok(EXE, &["--quiet", "--out-dir", dir.to_str().unwrap()]);
    let read = |file: String| std::fs::read(dir.join(file)).unwrap();
    VOLUMES
        .iter()
        .map(|&(name, _)| {
            let written = Written {
                npy: Volume::load(&dir.join(format!("{name}.npy"))).unwrap(),
                gz: Volume::load(&dir.join(format!("{name}_discrete_volume.gz"))).unwrap(),
                sidecar: serde_json::from_slice(&read(format!("{name}.json"))).unwrap(),
                bytes: [read(format!("{name}.npy")), read(format!("{name}_discrete_volume.gz"))],
            };
            (name.to_string(), written)
        })
        .collect()
}

/// The five volumes, written once for all the tests of this file.
fn volumes() -> &'static BTreeMap<String, Written> {
    static VOLUMES: OnceLock<BTreeMap<String, Written>> = OnceLock::new();
    VOLUMES.get_or_init(|| write_all(tempfile::tempdir().unwrap().path()))
}

fn volume(name: &str) -> &'static Volume {
    &volumes()[name].npy
}

/// Voxel size (z, y, x) in mm.
fn voxel_zyx() -> [f64; 3] {
    let [x, y, z] = PRINTER_VOXEL_MM_XYZ;
    [z, y, x]
}

fn is_border(v: &Volume, at: [usize; 3]) -> bool {
    at.iter().zip(v.shape).any(|(&i, n)| i < BORDER || i >= n - BORDER)
}

fn every_voxel(v: &Volume) -> impl Iterator<Item = [usize; 3]> + '_ {
    let [nz, ny, nx] = v.shape;
    (0..nz).flat_map(move |z| (0..ny).flat_map(move |y| (0..nx).map(move |x| [z, y, x])))
}

fn get(v: &Volume, [z, y, x]: [usize; 3]) -> u8 {
    v.get(z, y, x)
}

/// The middle layer's inner (y, x) pattern, rows of y.
fn inner_pattern(v: &Volume) -> Vec<Vec<u8>> {
    let [nz, ny, nx] = v.shape;
    (BORDER..ny - BORDER).map(|y| (BORDER..nx - BORDER).map(|x| v.get(nz / 2, y, x)).collect()).collect()
}

/// Index of the `cell_mm` cell that holds the centre of inner voxel `i` along an axis.
fn cell(i: usize, voxel_mm: f64, cell_mm: f64) -> usize {
    ((i as f64 + 0.5) * voxel_mm / cell_mm).floor() as usize
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf29ce484222325, |h, &b| (h ^ b as u64).wrapping_mul(0x100000001b3))
}

#[test]
fn help_documents_every_volume() {
    let out = run_ok(EXE, &["--help"]);
    let help = String::from_utf8_lossy(&out.stdout);
    for (name, [z, y, x]) in VOLUMES {
        assert!(help.contains(name) && help.contains(&format!("{z} × {y} × {x}")), "--help lacks {name}:\n{help}");
    }
    assert!(help.contains("--only") && help.contains("--out-dir") && help.contains("--quiet"));
}

#[test]
fn only_writes_the_named_volumes_and_logs_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_ok(EXE, &["--only", "edge", "--only", "stripes", "--out-dir", dir.path().to_str().unwrap()]);
    let mut files: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into()).collect();
    files.sort();
    let expected = ["edge.json", "edge.npy", "edge_discrete_volume.gz", "stripes.json", "stripes.npy"];
    assert_eq!(files, [&expected[..], &["stripes_discrete_volume.gz"]].concat());

    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stderr)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not a JSON line ({e}): {l}")))
        .filter(|l: &serde_json::Value| l["event"] == "volume")
        .collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["name"], "edge");
    assert_eq!(lines[0]["shape_zyx"], serde_json::json!([86, 59, 136]));
    assert_eq!(lines[0]["counts"]["black"], lines[0]["counts"]["white"]);
    assert_eq!(lines[0]["material_voxels"], 2 * 66 * 55 * 82);
    assert!(lines[1]["seconds"].as_f64().unwrap() >= 0.0);
}

#[test]
fn unknown_volume_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = run_tool(EXE, &["--only", "cube", "--out-dir", dir.path().to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cube"));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn shapes_and_voxel_sizes_are_the_thesis_ones() {
    for (name, shape) in VOLUMES {
        let w = &volumes()[name];
        assert_eq!(w.npy.shape, shape, "{name}");
        assert_eq!(w.gz.shape, shape, "{name}");
        for (got, want) in w.npy.voxel_size_xyz().iter().zip(PRINTER_VOXEL_MM_XYZ) {
            assert!((got - want).abs() < 1e-12, "{name}: voxel size {got} mm, want {want}");
        }
        assert!(w.npy.labels.iter().all(|&l| l <= AIR), "{name} holds labels other than 0–5");
    }
}

#[test]
fn npy_and_discrete_volume_hold_the_same_volume() {
    for (name, w) in volumes() {
        assert_eq!(w.npy.shape, w.gz.shape, "{name}");
        assert!(w.npy.labels == w.gz.labels, "{name}: labels differ between .npy and .gz");
        for a in 0..3 {
            assert!((w.npy.bbox_min_xyz[a] - w.gz.bbox_min_xyz[a]).abs() < 1e-12, "{name}");
            assert!((w.npy.bbox_max_xyz[a] - w.gz.bbox_max_xyz[a]).abs() < 1e-12, "{name}");
        }
    }
}

#[test]
fn sidecar_records_how_to_make_the_volume_again() {
    for (name, w) in volumes() {
        let generator = &w.sidecar["generator"];
        assert_eq!(generator["name"], name.as_str());
        assert_eq!(generator["options"]["border"], BORDER);
        let again: printvol::generate::Generator = serde_json::from_value(generator.clone()).unwrap();
        assert!(again.build().unwrap().labels == w.npy.labels, "{name}: sidecar options do not rebuild it");
    }
    assert_eq!(volumes()["checker"].sidecar["generator"]["options"]["cell_mm"], 1.0);
    let sphere = &volumes()["sphere5mm9"].sidecar["generator"]["options"];
    assert_eq!((sphere["diameter_mm"].as_f64(), sphere["shell_mm"].as_f64()), (Some(5.0), Some(0.15)));
}

#[test]
fn two_runs_write_identical_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let again = write_all(dir.path());
    for (name, w) in volumes() {
        assert!(w.bytes[0] == again[name].bytes[0], "{name}.npy differs between runs");
        assert!(w.bytes[1] == again[name].bytes[1], "{name}_discrete_volume.gz differs between runs");
    }
}

#[test]
fn borders_are_air() {
    for (name, _) in VOLUMES {
        let v = volume(name);
        let stray = every_voxel(v).find(|&at| is_border(v, at) && get(v, at) != AIR);
        assert_eq!(stray, None, "{name}: material in the {BORDER}-voxel border");
    }
}

#[test]
fn slabs_are_extruded_and_solid() {
    for name in SLABS {
        let v = volume(name);
        let [nz, _, _] = v.shape;
        let layer = v.shape[1] * v.shape[2];
        let middle = &v.labels[nz / 2 * layer..][..layer];
        for z in BORDER..nz - BORDER {
            assert!(&v.labels[z * layer..][..layer] == middle, "{name}: layer {z} differs from layer {}", nz / 2);
        }
        assert!(inner_pattern(v).iter().flatten().all(|&l| l != AIR), "{name} has air inside");
    }
}

#[test]
fn edge_is_black_then_white_halves() {
    for row in inner_pattern(volume("edge")) {
        assert_eq!(row.len(), 132);
        assert!(row[..66].iter().all(|&l| l == BLACK) && row[66..].iter().all(|&l| l == WHITE));
    }
}

#[test]
fn checker_has_black_and_white_millimetre_cells() {
    let [_, vy, vx] = voxel_zyx();
    for (y, row) in inner_pattern(volume("checker")).iter().enumerate() {
        for (x, &l) in row.iter().enumerate() {
            let black = (cell(x, vx, 1.0) + cell(y, vy, 1.0)).is_multiple_of(2);
            assert_eq!(l, if black { BLACK } else { WHITE }, "inner voxel (y {y}, x {x})");
        }
    }
}

#[test]
fn stripes_are_the_five_materials_in_near_equal_widths() {
    for row in inner_pattern(volume("stripes")) {
        let mut runs: Vec<(u8, usize)> = Vec::new();
        for l in row {
            match runs.last_mut() {
                Some((m, n)) if *m == l => *n += 1,
                _ => runs.push((l, 1)),
            }
        }
        assert_eq!(runs.iter().map(|r| r.0).collect::<Vec<_>>(), PRINTING);
        assert!(runs.iter().all(|r| r.1 == 26 || r.1 == 27), "widths {runs:?} of 132 voxels");
    }
}

#[test]
fn colorchecker_cells_are_uniform_and_neighbours_differ() {
    let [_, vy, vx] = voxel_zyx();
    let pattern = inner_pattern(volume("colorchecker"));
    let mut seen = [false; 256];
    for (y, row) in pattern.iter().enumerate() {
        for (x, &l) in row.iter().enumerate() {
            seen[l as usize] = true;
            // Next voxel along x and along y: same label inside a cell, another across its edge.
            let steps = [
                (x + 1 < row.len()).then(|| (row[x + 1], cell(x, vx, 1.0) == cell(x + 1, vx, 1.0))),
                (y + 1 < pattern.len()).then(|| (pattern[y + 1][x], cell(y, vy, 1.0) == cell(y + 1, vy, 1.0))),
            ];
            for (next, same_cell) in steps.into_iter().flatten() {
                assert_eq!(next == l, same_cell, "inner voxel (y {y}, x {x})");
            }
        }
    }
    assert!(PRINTING.iter().all(|&m| seen[m as usize]), "not all five materials occur");
}

/// Sphere voxel centres' squared distance in mm from the box centre.
fn sphere_r2(v: &Volume, at: [usize; 3]) -> f64 {
    let voxel = voxel_zyx();
    (0..3).map(|a| ((at[a] as f64 + 0.5 - v.shape[a] as f64 / 2.0) * voxel[a]).powi(2)).sum()
}

#[test]
fn sphere_is_a_5mm_ball_with_a_white_core() {
    let v = volume("sphere5mm9");
    let (radius, core) = (2.5, 2.5 - 0.15);
    let [vz, vy, vx] = voxel_zyx();
    let analytic = 4.0 / 3.0 * std::f64::consts::PI * radius * radius * radius / (vx * vy * vz);
    let material = v.labels.iter().filter(|&&l| l != AIR).count() as f64;
    assert!((material / analytic - 1.0).abs() < 0.01, "{material} material voxels, analytic {analytic:.0}");
    for at in every_voxel(v) {
        let (l, r2) = (get(v, at), sphere_r2(v, at));
        assert!(l == AIR || r2 <= radius * radius, "material at {at:?}, outside the 2.5 mm radius");
        assert!(r2 > core * core || l == WHITE, "core voxel {at:?} is {l}, not white");
    }
}

#[test]
fn sphere_shell_is_mostly_white_with_every_ink() {
    let v = volume("sphere5mm9");
    let core = 2.5 - 0.15;
    let mut counts = [0usize; 256];
    for at in every_voxel(v).filter(|&at| get(v, at) != AIR && sphere_r2(v, at) > core * core) {
        counts[get(v, at) as usize] += 1;
    }
    let shell: usize = counts.iter().sum();
    assert!(counts[WHITE as usize] as f64 > 0.7 * shell as f64, "shell {counts:?} is not mostly white");
    for ink in [CYAN, MAGENTA, YELLOW, BLACK] {
        assert!(counts[ink as usize] > 0, "no voxel of label {ink} in the shell {:?}", &counts[..6]);
    }
}

#[test]
fn sphere_colour_shows_on_every_side() {
    // Material voxels with an air face neighbour, by the side that face looks to.
    let v = volume("sphere5mm9");
    let mut sides = [[0usize; 2]; 6];
    for at in every_voxel(v).filter(|&at| !is_border(v, at) && get(v, at) != AIR) {
        for side in 0..6 {
            let mut next = at;
            next[side / 2] = if side % 2 == 0 { at[side / 2] - 1 } else { at[side / 2] + 1 };
            if get(v, next) == AIR {
                sides[side][0] += 1;
                sides[side][1] += usize::from(get(v, at) != WHITE);
            }
        }
    }
    for (side, [exposed, coloured]) in sides.iter().enumerate() {
        let share = *coloured as f64 / *exposed as f64;
        assert!((0.05..0.5).contains(&share), "side {side}: {coloured} of {exposed} exposed voxels coloured");
    }
}

#[test]
fn labels_match_the_golden_hashes() {
    let got: BTreeMap<String, String> =
        volumes().iter().map(|(name, w)| (name.clone(), format!("{:016x}", fnv1a(&w.npy.labels)))).collect();
    let path = golden_dir("volumes").join("hashes.json");
    if update_golden() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
    }
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}; run with UPDATE_GOLDEN=1 to create it", path.display()));
    let want: BTreeMap<String, String> = serde_json::from_str(&text).unwrap();
    assert_eq!(got, want, "labels changed (FNV-1a 64 of the labels); if on purpose, rerun with UPDATE_GOLDEN=1");
}
