mod common;

// `make-training-set` and the training-volume generator (issue 6 item 3, issue 11 item 1):
// determinism, the forms' sizes and colours, the air outside them, halftoned shells 0.1–1 mm thick,
// textured slabs, thin walls on their backing, the test volumes' exclusion, and the written set
// (manifest against files, ground truth in range) from a tiny run of the tool.

use common::{assert_fails_cleanly, run_ok};
use printvol::generate::Generator;
use printvol::generate::training::{self, Colour, Form, ShellTexture, TrainingOptions, TrainingVolume};
use printvol::io::npy::read_array;
use printvol::materials::{AIR, BLACK, CYAN, MAGENTA, WHITE, YELLOW};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const EXE: &str = env!("CARGO_BIN_EXE_make-training-set");
const MERGE: &str = env!("CARGO_BIN_EXE_merge-shards");
const BORDER: usize = 2;

fn voxel_zyx() -> [f64; 3] {
    let [x, y, z] = PRINTER_VOXEL_MM_XYZ;
    [z, y, x]
}

/// Volumes in [`set`]: enough for every kind (shells 35 %, textured slabs 30 %, walls 15 %,
/// patterns 20 %) to occur several times.
const SET_SIZE: u64 = 60;

/// `SET_SIZE` volumes of seed 7 with the default options, made once for the tests of this file.
fn set() -> &'static Vec<TrainingVolume> {
    static SET: OnceLock<Vec<TrainingVolume>> = OnceLock::new();
    SET.get_or_init(|| {
        let o = TrainingOptions { seed: 7, ..Default::default() };
        (0..SET_SIZE).map(|i| training::build(&o, i).unwrap()).collect()
    })
}

/// The array axis across an axis-aligned slab or wall (its local axis 0), and whether its local
/// low face (the textured face, the wall's side) lies on that axis's high side.
fn thin_axis(tv: &TrainingVolume) -> (usize, bool) {
    let r = tv.item.rotation;
    let a = (0..3).find(|&a| r[a][0] != 0.0).unwrap();
    assert!((r[a][0].abs() - 1.0).abs() < 1e-12, "{}: not axis-aligned: {r:?}", tv.id);
    (a, r[a][0] < 0.0)
}

/// The voxels inside the border, as columns across `axis`, each listed from the side `from_high`
/// (true: from the high end) inwards.
fn columns(v: &Volume, axis: usize, from_high: bool) -> Vec<Vec<[usize; 3]>> {
    let plane: Vec<usize> = (0..3).filter(|&a| a != axis).collect();
    let inner = |a: usize| BORDER..v.shape[a] - BORDER;
    let mut out = Vec::new();
    for i in inner(plane[0]) {
        for j in inner(plane[1]) {
            let mut column: Vec<[usize; 3]> = inner(axis)
                .map(|k| {
                    let mut at = [0; 3];
                    at[axis] = k;
                    at[plane[0]] = i;
                    at[plane[1]] = j;
                    at
                })
                .collect();
            if from_high {
                column.reverse();
            }
            out.push(column);
        }
    }
    out
}

fn count_materials(labels: impl Iterator<Item = u8>) -> usize {
    let mut seen = [false; 256];
    labels.for_each(|l| seen[l as usize] = true);
    seen.iter().filter(|&&s| s).count()
}

fn every_voxel(shape: [usize; 3]) -> impl Iterator<Item = [usize; 3]> {
    let [nz, ny, nx] = shape;
    (0..nz).flat_map(move |z| (0..ny).flat_map(move |y| (0..nx).map(move |x| [z, y, x])))
}

fn get(v: &Volume, [z, y, x]: [usize; 3]) -> u8 {
    v.get(z, y, x)
}

/// Whether a face neighbour of `at` is air (the volume's outside counts as air).
fn exposed(v: &Volume, at: [usize; 3]) -> bool {
    (0..3).any(|a| {
        [-1isize, 1].iter().any(|&d| {
            let mut n = at;
            match at[a].checked_add_signed(d).filter(|&i| i < v.shape[a]) {
                None => true,
                Some(i) => {
                    n[a] = i;
                    get(v, n) == AIR
                }
            }
        })
    })
}

#[test]
fn same_seed_gives_identical_volumes_and_other_seeds_differ() {
    let o = TrainingOptions { seed: 7, ..Default::default() };
    // The first volume of every kind, and a few more.
    let mut indices = vec![0, 5, 13];
    for kind in ["shell", "pattern", "face", "wall"] {
        let first = set().iter().find(|t| t.item.colour.label().split(':').next() == Some(kind));
        indices.push(first.unwrap_or_else(|| panic!("no {kind} in the set")).index);
    }
    for i in indices {
        let again = training::build(&o, i).unwrap();
        assert_eq!(again.volume, set()[i as usize].volume, "volume {i}");
        assert_eq!(again.item, set()[i as usize].item, "volume {i}");
    }
    let other = training::build(&TrainingOptions { seed: 8, ..Default::default() }, 0).unwrap();
    assert_ne!(other.volume.labels, set()[0].volume.labels);
    // Neighbouring indices are different volumes too.
    assert_ne!(set()[0].volume.labels, set()[1].volume.labels);
}

#[test]
fn forms_are_within_the_size_range_and_cropped_to_a_two_voxel_border() {
    let o = TrainingOptions::default();
    let v = voxel_zyx();
    let [lo, hi] = o.size_mm;
    let in_range = |d: f64| (lo..=hi).contains(&d);
    for tv in set() {
        let dims: Vec<f64> = match tv.item.form {
            Form::Sphere { diameter_mm } => vec![diameter_mm],
            Form::Box { sides_mm } => sides_mm.to_vec(),
            Form::Cylinder { diameter_mm, height_mm } => vec![diameter_mm, height_mm],
            Form::Slab { sides_mm } => {
                // Shell slabs are thin_mm thick, textured slabs slab_mm.
                let [lo, hi] = if matches!(tv.item.colour, Colour::Face(_)) { o.slab_mm } else { o.thin_mm };
                assert!((lo..=hi).contains(&sides_mm[0]), "{}: {sides_mm:?}", tv.id);
                sides_mm[1..].to_vec()
            }
            Form::Wall { wall_mm, backing_mm, sides_mm } => {
                assert!((o.wall_mm[0]..=o.wall_mm[1]).contains(&wall_mm), "{}: wall {wall_mm} mm", tv.id);
                let backing = (o.backing_mm[0]..=o.backing_mm[1]).contains(&backing_mm);
                assert!(backing || backing_mm == 0.0, "{}: backing {backing_mm} mm", tv.id);
                sides_mm.to_vec()
            }
            Form::Torus { major_mm, minor_mm } => {
                assert!(minor_mm < major_mm, "{}: tube wider than the ring", tv.id);
                vec![2.0 * (major_mm + minor_mm)]
            }
        };
        assert!(dims.iter().all(|&d| in_range(d)), "{}: dimensions {dims:?} outside {lo}..{hi} mm", tv.id);
        // Voxelised: the solid's extent in mm is at least the smallest dimension (less a voxel)
        // and at most the diagonal of a box of the largest (plus a voxel), on every axis.
        let vol = &tv.volume;
        let extent: [f64; 3] = std::array::from_fn(|a| (vol.shape[a] - 2 * BORDER) as f64 * v[a]);
        let largest = extent.iter().cloned().fold(0.0, f64::max);
        assert!(largest >= lo - 2.0 * v[0] && largest <= hi * 3f64.sqrt() + v[1], "{}: extent {extent:?}", tv.id);
        // Tight: the outer layers are air, the next ones on each side hold material.
        let [nz, ny, nx] = vol.shape;
        for at in every_voxel(vol.shape) {
            let border = (0..3).any(|a| at[a] < BORDER || at[a] >= vol.shape[a] - BORDER);
            if border {
                assert_eq!(get(vol, at), AIR, "{}: border voxel {at:?}", tv.id);
            }
        }
        for a in 0..3 {
            for layer in [BORDER, vol.shape[a] - BORDER - 1] {
                let any = every_voxel(vol.shape).filter(|at| at[a] == layer).any(|at| get(vol, at) != AIR);
                assert!(any, "{}: layer {layer} of axis {a} ({nz}, {ny}, {nx}) is empty: not cropped", tv.id);
            }
        }
    }
}

#[test]
fn every_voxel_outside_the_form_is_air_and_inside_is_material() {
    // Tolerance: a voxel centre within half a voxel diagonal of the surface may go either way.
    let v = voxel_zyx();
    let slack = 1e-9;
    for tv in set() {
        let vol = &tv.volume;
        for at in every_voxel(vol.shape) {
            let d = tv.item.sdf_at_voxel(at);
            let solid = get(vol, at) != AIR;
            assert_eq!(solid, d <= 0.0, "{} {at:?}: distance {d} mm", tv.id);
            // Independently of the library's distance: spheres and axis-aligned boxes.
            let p: [f64; 3] = std::array::from_fn(|a| (at[a] as f64 + 0.5) * v[a] - tv.item.centre_mm[a]);
            match tv.item.form {
                Form::Sphere { diameter_mm } => {
                    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    if r > diameter_mm / 2.0 + slack {
                        assert!(!solid, "{} {at:?}: {r} mm from the centre of a {diameter_mm} mm sphere", tv.id);
                    }
                    if r < diameter_mm / 2.0 - slack {
                        assert!(solid, "{} {at:?}: hole in the sphere", tv.id);
                    }
                }
                Form::Box { .. } | Form::Slab { .. } | Form::Wall { .. } if !tv.item.rotated => {
                    // Axis-aligned, the local axes permuted: the sides along the array axes.
                    let r = &tv.item.rotation;
                    let local = tv.item.form.half_extent().map(|h| 2.0 * h);
                    let sides_mm: [f64; 3] = std::array::from_fn(|a| (0..3).map(|b| r[a][b].abs() * local[b]).sum());
                    let outside = (0..3).any(|a| p[a].abs() > sides_mm[a] / 2.0 + slack);
                    let inside = (0..3).all(|a| p[a].abs() < sides_mm[a] / 2.0 - slack);
                    assert!(!outside || !solid, "{} {at:?}: material outside the box", tv.id);
                    assert!(!inside || solid, "{} {at:?}: air inside the box", tv.id);
                }
                _ => {}
            }
        }
    }
    let spheres = set().iter().filter(|t| matches!(t.item.form, Form::Sphere { .. })).count();
    assert!(spheres >= 2, "only {spheres} spheres among {SET_SIZE} volumes");
}

#[test]
fn shells_have_a_white_core_and_a_coloured_mostly_white_shell() {
    let mut inks_seen = BTreeMap::new();
    let (mut smooth_white, mut image_white) = (Vec::new(), Vec::new());
    for tv in set() {
        let Colour::Shell { shell_mm, ref texture, .. } = tv.item.colour else { continue };
        let vol = &tv.volume;
        let (mut core, mut surface, mut surface_white) = (0usize, 0usize, 0usize);
        for at in every_voxel(vol.shape) {
            let label = get(vol, at);
            if label == AIR {
                continue;
            }
            let d = tv.item.sdf_at_voxel(at);
            if d <= -shell_mm && !exposed(vol, at) {
                assert_eq!(label, WHITE, "{} {at:?}: core voxel {d} mm deep is not white", tv.id);
                core += 1;
            } else {
                assert!([CYAN, MAGENTA, YELLOW, BLACK, WHITE].contains(&label), "{} {at:?}: label {label}", tv.id);
                *inks_seen.entry(label).or_insert(0usize) += 1;
            }
            if exposed(vol, at) {
                surface += 1;
                surface_white += usize::from(label == WHITE);
                // Visible voxels are shell voxels: at most a voxel's side (0.085 mm) below the surface.
                assert!(d > -shell_mm.max(voxel_zyx()[1]) - 1e-9, "{} {at:?}: exposed at {d} mm deep", tv.id);
            }
        }
        assert!(core > 0, "{}: no white core", tv.id);
        let white = surface_white as f64 / surface as f64;
        assert!(white < 1.0, "{}: the visible shell has no colour", tv.id);
        match texture {
            ShellTexture::Smooth(_) => smooth_white.push(white),
            ShellTexture::Image { .. } => image_white.push(white),
        }
    }
    assert!(smooth_white.len() >= 8, "only {} smooth shells among {SET_SIZE} volumes", smooth_white.len());
    assert!(image_white.len() >= 4, "only {} image shells among {SET_SIZE} volumes", image_white.len());
    for (ink, name) in [(CYAN, "cyan"), (MAGENTA, "magenta"), (YELLOW, "yellow"), (BLACK, "black")] {
        assert!(inks_seen.get(&ink).copied().unwrap_or(0) > 100, "{name} is (nearly) absent: {inks_seen:?}");
    }
    // Smooth fields are light tints; colour images carry more ink (saturated, full-colour cells).
    let median = |w: &mut Vec<f64>| {
        w.sort_by(f64::total_cmp);
        w[w.len() / 2]
    };
    let smooth = median(&mut smooth_white);
    assert!(smooth > 0.65, "the median smooth visible shell is only {smooth:.2} white: {smooth_white:?}");
    assert!(smooth_white[0] > 0.4, "a smooth shell is nearly all ink: {smooth_white:?}");
    let image = median(&mut image_white);
    assert!(image < smooth, "image shells ({image_white:?}) are no more coloured than smooth ones ({smooth_white:?})");
}

#[test]
fn halftoned_shells_are_0_1_to_1_mm_thick_and_ink_runs_through_them() {
    let o = TrainingOptions::default();
    assert_eq!(o.shell_mm, [0.1, 1.0]);
    let mut thick = 0;
    for tv in set() {
        let Colour::Shell { shell_mm, .. } = tv.item.colour else { continue };
        let cap = 0.4 * tv.item.form.inner_radius();
        assert!(shell_mm <= o.shell_mm[1], "{}: shell {shell_mm} mm", tv.id);
        // Below 0.1 mm only where the form is too thin for more (0.4 of its inner radius).
        assert!(shell_mm >= o.shell_mm[0] || shell_mm == cap, "{}: shell {shell_mm} mm, cap {cap} mm", tv.id);
        if shell_mm < 0.3 {
            continue;
        }
        thick += 1;
        // The ink reaches the shell's depth: the deepest inked voxel lies in its lower half.
        let vol = &tv.volume;
        let deepest = every_voxel(vol.shape)
            .filter(|&at| ![AIR, WHITE].contains(&get(vol, at)))
            .map(|at| -tv.item.sdf_at_voxel(at))
            .fold(0.0, f64::max);
        assert!(
            deepest > 0.5 * shell_mm && deepest < shell_mm + 1e-9,
            "{}: ink {deepest} mm deep in a {shell_mm} mm shell",
            tv.id
        );
    }
    assert!(thick >= 3, "only {thick} shells of 0.3 mm or more");
}

#[test]
fn textured_slabs_show_their_design_on_the_face_over_the_backing() {
    let o = TrainingOptions::default();
    let v = voxel_zyx();
    let mut faces = 0;
    for tv in set() {
        let Colour::Face(face) = &tv.item.colour else { continue };
        faces += 1;
        let Form::Slab { sides_mm } = tv.item.form else { panic!("{}: a textured slab is a slab", tv.id) };
        assert!(!tv.item.rotated, "{}", tv.id);
        let (axis, from_high) = thin_axis(tv);
        let vol = &tv.volume;
        // The slab is solid inside its border (axis-aligned box).
        assert_eq!(vol.material_voxels(), vol.shape.iter().map(|n| n - 2 * BORDER).product::<usize>(), "{}", tv.id);
        // At least two materials on the textured face, the outermost layer across the thin axis.
        let cols = columns(vol, axis, from_high);
        let on_face = count_materials(cols.iter().map(|c| get(vol, c[0])));
        assert!(on_face >= 2, "{}: {} shows {on_face} material on its face", tv.id, tv.item.colour.label());
        let thickness = sides_mm[0];
        assert!(face.depth_mm >= o.layer_mm[0].min(thickness) && face.depth_mm <= thickness, "{}: {face:?}", tv.id);
        match face.backing {
            None => assert_eq!(face.depth_mm, thickness, "{}: no backing under a partial layer", tv.id),
            Some(backing) => {
                // Below the top layer (at least a voxel deep), every voxel is the backing.
                let layer_voxels = (face.depth_mm.max(v[axis]) / v[axis]).ceil() as usize;
                let mut under = 0;
                for column in &cols {
                    for &at in column.iter().skip(layer_voxels) {
                        assert_eq!(get(vol, at), backing, "{} {at:?}: not the backing", tv.id);
                        under += 1;
                    }
                }
                let room = cols[0].len() > layer_voxels;
                assert!(!room || under > 0, "{}: no backing shows under a {} mm layer", tv.id, face.depth_mm);
            }
        }
    }
    assert!(faces >= 8, "only {faces} textured slabs among {SET_SIZE} volumes");
}

#[test]
fn thin_walls_are_0_2_to_2_mm_thick_and_touch_their_backing() {
    let o = TrainingOptions::default();
    let v = voxel_zyx();
    let (mut backed, mut free) = (0, 0);
    for tv in set() {
        let Colour::Wall(wall) = &tv.item.colour else { continue };
        let Form::Wall { wall_mm, backing_mm, .. } = tv.item.form else { panic!("{}: a wall is a wall", tv.id) };
        assert!((0.2..=2.0).contains(&wall_mm), "{}: wall {wall_mm} mm", tv.id);
        let (axis, from_high) = thin_axis(tv);
        let vol = &tv.volume;
        // Wall and backing are one solid box, no air between them.
        assert_eq!(vol.material_voxels(), vol.shape.iter().map(|n| n - 2 * BORDER).product::<usize>(), "{}", tv.id);
        let measured = (vol.shape[axis] - 2 * BORDER) as f64 * v[axis];
        let total = wall_mm + backing_mm;
        assert!((measured - total).abs() <= v[axis] + 1e-9, "{}: {measured} mm thick, drawn {total} mm", tv.id);
        match wall.backing {
            None => {
                assert_eq!(backing_mm, 0.0, "{}", tv.id);
                free += 1;
            }
            Some(backing) => {
                assert!(backing_mm > 0.0 && training::PRINTING.contains(&backing), "{}: {wall:?}", tv.id);
                backed += 1;
                // Behind the wall only the backing; the wall's own thickness, measured as the
                // deepest voxel of another material, is the drawn one within a voxel.
                let mut wall_voxels = 0;
                for column in columns(vol, axis, from_high) {
                    let last_other = column.iter().rposition(|&at| get(vol, at) != backing).map_or(0, |k| k + 1);
                    wall_voxels = wall_voxels.max(last_other);
                    assert_eq!(get(vol, *column.last().unwrap()), backing, "{}: the back is not the backing", tv.id);
                }
                let wall_measured = wall_voxels as f64 * v[axis];
                assert!(
                    (wall_measured - wall_mm).abs() <= v[axis] + 1e-9,
                    "{}: wall {wall_measured} mm thick before the backing, drawn {wall_mm} mm",
                    tv.id
                );
            }
        }
    }
    assert!(backed >= 2 && free >= 1, "walls: {backed} backed, {free} free-standing among {SET_SIZE} volumes");
    assert_eq!(o.wall_mm, [0.2, 2.0]);
}

#[test]
fn volumes_stay_within_max_voxels() {
    let o = TrainingOptions::default();
    for tv in set() {
        assert!(tv.volume.len() <= o.max_voxels, "{}: {} voxels", tv.id, tv.volume.len());
    }
    // A tight cap is met too, by drawing smaller forms.
    let small = TrainingOptions { seed: 7, max_voxels: 150_000, ..Default::default() };
    for i in 0..20 {
        let tv = training::build(&small, i).unwrap();
        assert!(tv.volume.len() <= small.max_voxels, "{}: {} voxels", tv.id, tv.volume.len());
    }
}

#[test]
fn patterns_run_through_the_whole_depth_with_several_materials() {
    let mut kinds = BTreeMap::new();
    for tv in set() {
        let Colour::Pattern(p) = &tv.item.colour else { continue };
        *kinds.entry(p.kind.clone()).or_insert(0) += 1;
        let vol = &tv.volume;
        let mut materials = [false; 256];
        for at in every_voxel(vol.shape) {
            let inner = (0..3).all(|a| at[a] >= BORDER && at[a] < vol.shape[a] - BORDER);
            let label = get(vol, at);
            assert_eq!(label != AIR, inner, "{} {at:?}: a pattern box is solid inside its border", tv.id);
            if inner {
                materials[label as usize] = true;
                let mut first = at;
                first[p.axis] = BORDER;
                assert_eq!(label, get(vol, first), "{} {at:?}: pattern changes along axis {}", tv.id, p.axis);
            }
        }
        let used = materials.iter().filter(|&&m| m).count();
        assert!(used >= 2 && used <= p.palette.len(), "{}: {used} materials, palette {:?}", tv.id, p.palette);
    }
    assert!(kinds.values().sum::<i32>() >= 4, "too few pattern volumes: {kinds:?}");
}

#[test]
fn the_five_test_volumes_are_never_generated() {
    let test: Vec<Volume> = Generator::all().iter().map(|g| g.build().unwrap()).collect();
    let shapes = training::test_shapes();
    assert_eq!(shapes, test.iter().map(|v| v.shape).collect::<Vec<_>>());
    for tv in set() {
        assert!(!shapes.contains(&tv.volume.shape), "{} has a test volume's shape", tv.id);
        assert!(test.iter().all(|t| t != &tv.volume), "{} is a test volume", tv.id);
    }
    let redrawn = set().iter().filter(|t| t.item.attempt > 0).count();
    assert!(redrawn <= 3, "{redrawn} of {SET_SIZE} volumes were redrawn: the exclusion is hit too often");
}

/// Runs the tool into `dir` with a tiny set: 2 volumes of 1–2 mm, 8 samples, 8 spp.
fn tiny_run(dir: &Path, extra: &[&str]) {
    let mut args = vec![
        "--count",
        "2",
        "--seed",
        "3",
        "--samples-per-volume",
        "8",
        "--spp",
        "8",
        "--options",
        r#"{"size_mm": [1.0, 2.0]}"#,
        "--quiet",
        "-o",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run_ok(EXE, &args);
}

fn tiny() -> &'static tempfile::TempDir {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        tiny_run(dir.path(), &[]);
        dir
    })
}

fn manifest(dir: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap()
}

/// The manifest without its timings.
fn untimed(mut m: Value) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(map) => {
                map.retain(|k, _| !k.starts_with("seconds") && !k.ends_with("seconds"));
                map.values_mut().for_each(strip);
            }
            Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut m);
    m
}

#[test]
fn cli_run_is_deterministic_byte_for_byte() {
    let again = tempfile::tempdir().unwrap();
    tiny_run(again.path(), &[]);
    let files = |dir: &Path| {
        let mut names: Vec<String> = Vec::new();
        for sub in ["", "volumes"] {
            for e in std::fs::read_dir(dir.join(sub)).unwrap().flatten() {
                if e.path().is_file() && e.file_name() != "manifest.json" {
                    names.push(format!("{sub}/{}", e.file_name().to_string_lossy()));
                }
            }
        }
        names.sort();
        names
    };
    let names = files(tiny().path());
    assert_eq!(names, files(again.path()));
    assert_eq!(names.len(), 2 * 2 + 2 * 4, "{names:?}");
    for name in &names {
        let read = |dir: &Path| std::fs::read(dir.join(name.trim_start_matches('/'))).unwrap();
        assert!(read(tiny().path()) == read(again.path()), "{name} differs between runs");
    }
    assert_eq!(untimed(manifest(tiny().path())), untimed(manifest(again.path())));
    // Volume 1 alone (--first 1) is the same volume with the same samples.
    let part = tempfile::tempdir().unwrap();
    run_ok(
        EXE,
        &[
            "--count",
            "1",
            "--first",
            "1",
            "--seed",
            "3",
            "--samples-per-volume",
            "8",
            "--spp",
            "8",
            "--options",
            r#"{"size_mm": [1.0, 2.0]}"#,
            "--quiet",
            "-o",
            part.path().to_str().unwrap(),
        ],
    );
    for name in ["volumes/train-00001.npy", "train-00001_positions.npy", "train-00001_appearance.npy"] {
        let a = std::fs::read(tiny().path().join(name)).unwrap();
        assert!(a == std::fs::read(part.path().join(name)).unwrap(), "{name} depends on --first");
    }
}

#[test]
fn manifest_agrees_with_the_files_and_ground_truth_is_in_range() {
    let dir = tiny().path();
    let m = manifest(dir);
    assert_eq!(m["tool"], "make-training-set");
    assert_eq!(m["count"], 2);
    assert_eq!(m["spp"], 8);
    assert_eq!(m["samples_per_volume"], 8);
    assert_eq!(m["generator"]["options"]["size_mm"], serde_json::json!([1.0, 2.0]));
    assert_eq!(m["generator"]["options"]["seed"], 3);
    let items = m["items"].as_array().unwrap();
    assert_eq!(items.len(), 2);
    let mut total = 0;
    for (i, item) in items.iter().enumerate() {
        let id = item["id"].as_str().unwrap();
        assert_eq!(id, format!("train-{i:05}"));
        let volume = Volume::load(&dir.join(item["volume"].as_str().unwrap())).unwrap();
        assert_eq!(serde_json::json!(volume.shape), item["shape_zyx"]);
        let sidecar: Value =
            serde_json::from_slice(&std::fs::read(dir.join(item["sidecar"].as_str().unwrap())).unwrap()).unwrap();
        assert_eq!(sidecar["generator"]["options"], m["generator"]["options"], "{id}");
        assert_eq!(sidecar["generator"]["index"], i, "{id}");
        let surface = printvol::surface::find(&volume, &Default::default()).unwrap();
        assert_eq!(item["surface_voxels"], surface.len(), "{id}");
        let k = item["samples"].as_u64().unwrap() as usize;
        assert_eq!(k, 8.min(surface.len()), "{id}");
        total += k;
        let positions = read_array::<i32>(&dir.join(item["positions"].as_str().unwrap())).unwrap();
        let faces = read_array::<u8>(&dir.join(item["faces"].as_str().unwrap())).unwrap();
        let appearance = read_array::<f32>(&dir.join(item["appearance"].as_str().unwrap())).unwrap();
        let stderr = read_array::<f32>(&dir.join(item["stderr"].as_str().unwrap())).unwrap();
        assert_eq!(positions.shape, [k, 3], "{id}");
        assert_eq!(faces.shape, [k], "{id}");
        assert_eq!(appearance.shape, [k, 3], "{id}");
        assert_eq!(stderr.shape, [k, 3], "{id}");
        let mut seen = std::collections::BTreeSet::new();
        for (j, p) in positions.data.chunks_exact(3).enumerate() {
            let at = [p[0] as usize, p[1] as usize, p[2] as usize];
            assert!(seen.insert(at), "{id}: position {at:?} twice");
            let s = surface.positions.iter().position(|q| q == &[p[0], p[1], p[2]]);
            let s = s.unwrap_or_else(|| panic!("{id}: {at:?} is not a surface voxel"));
            assert_eq!(faces.data[j], surface.faces[s], "{id}: faces of {at:?}");
            assert!(get(&volume, at) != AIR && exposed(&volume, at), "{id}: {at:?}");
        }
        assert!(
            appearance.data.iter().all(|a| a.is_finite() && (0.0..=1.2).contains(a)),
            "{id}: {:?}",
            appearance.data
        );
        assert!(appearance.data.iter().any(|&a| a > 0.0), "{id}: all black");
        assert!(stderr.data.iter().all(|e| e.is_finite() && *e >= 0.0), "{id}: {:?}", stderr.data);
        let mean: f64 = appearance.data.iter().map(|&a| a as f64).sum::<f64>() / (3 * k) as f64;
        let listed: f64 = item["mean_rgb"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).sum::<f64>() / 3.0;
        assert!((mean - listed).abs() < 1e-5, "{id}: manifest mean {listed}, files {mean}");
    }
    assert_eq!(m["total_samples"], total);
}

#[test]
fn bad_arguments_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("set");
    let manifest = out.join("manifest.json");
    let o = out.to_str().unwrap();
    assert_fails_cleanly(EXE, &["--count", "0", "--quiet", "-o", o], "--count", Some(&manifest));
    assert_fails_cleanly(
        EXE,
        &["--count", "1", "--options", "{\"size\": 3}", "--quiet", "-o", o],
        "--options",
        Some(&manifest),
    );
    assert_fails_cleanly(
        EXE,
        &["--count", "1", "--options", "{\"size_mm\": [4, 2]}", "--quiet", "-o", o],
        "size_mm",
        Some(&manifest),
    );
}

#[test]
fn two_shards_into_one_folder_merge_into_the_unsharded_set() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    tiny_run(d, &["--shard", "1/2"]);
    tiny_run(d, &["--shard", "0/2"]);
    assert!(!d.join("manifest.json").exists(), "a shard wrote the whole set's manifest");
    let part = |i: usize| d.join(format!("manifest.shard-{i}-of-2.json"));
    let merge = |parts: &[PathBuf], out: &Path| {
        let mut args = vec!["--kind".to_string(), "training-set".into(), "--quiet".into(), "-o".into()];
        args.push(out.to_str().unwrap().into());
        args.extend(parts.iter().map(|p| p.to_str().unwrap().to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        common::run_tool(MERGE, &args)
    };
    let out = merge(&[part(0), part(1)], &d.join("manifest.json"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The volumes' files are the whole run's byte for byte, and the manifest is too, but for its
    // seconds.
    for e in std::fs::read_dir(tiny().path()).unwrap().chain(std::fs::read_dir(tiny().path().join("volumes")).unwrap())
    {
        let path = e.unwrap().path();
        if path.is_file() && path.file_name().unwrap() != "manifest.json" {
            let rel = path.strip_prefix(tiny().path()).unwrap();
            assert!(
                std::fs::read(&path).unwrap() == std::fs::read(d.join(rel)).unwrap(),
                "{rel:?} differs when sharded"
            );
        }
    }
    assert_eq!(untimed(manifest(d)), untimed(manifest(tiny().path())));

    // Parts out of order, a part missing, a part of another set: refused naming the file.
    let bad = d.join("bad.json");
    let refused = |parts: &[PathBuf], needle: &str, file: &Path| {
        let out = merge(parts, &bad);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(needle) && err.contains(file.to_str().unwrap()),
            "{needle}: {err}"
        );
        assert!(!bad.exists());
    };
    refused(&[part(1), part(0)], "expected 0/2", &part(1));
    refused(&[part(0)], "expected 0/1", &part(0));
    let other = tempfile::tempdir().unwrap();
    tiny_run(other.path(), &["--shard", "1/2", "--first", "5"]);
    refused(
        &[part(0), other.path().join("manifest.shard-1-of-2.json")],
        "not a shard of the same set",
        &other.path().join("manifest.shard-1-of-2.json"),
    );
    refused(&[d.join("manifest.json")], "a whole set's manifest", &d.join("manifest.json"));
    // A shard with no volumes is refused before anything is made.
    let empty = d.join("empty");
    common::assert_fails_cleanly(
        EXE,
        &["--count", "2", "--shard", "2/3", "--quiet", "-o", empty.to_str().unwrap()],
        "no volumes",
        Some(&empty.join("manifest.shard-2-of-3.json")),
    );
}

#[test]
fn given_volumes_become_items_and_a_refused_one_leaves_nothing() {
    use printvol::generate::TileOptions;
    let dir = tempfile::tempdir().unwrap();
    let tile = Generator::Tile(TileOptions { size_mm: [1.0, 1.0, 0.5], ..Default::default() }).build().unwrap();
    let print = dir.path().join("print_discrete_volume.gz");
    tile.save(&print, None).unwrap();
    let set = dir.path().join("set");
    let p = |path: &Path| path.to_str().unwrap().to_string();
    let (print_s, set_s) = (p(&print), p(&set));
    let args = ["--volumes", &print_s, &print_s, "--faces", "+z", "--first", "7", "--samples-per-volume", "12"];
    run_ok(EXE, &[&args[..], &["--spp", "2", "--quiet", "-o", &set_s]].concat());
    let m = manifest(&set);
    assert_eq!((m["generator"]["name"].as_str(), m["generator"]["faces"].as_str()), (Some("given"), Some("+z")));
    assert_eq!(m["count"], 2);
    let ids: Vec<&str> = m["items"].as_array().unwrap().iter().map(|i| i["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["given-00007", "given-00008"]);
    for item in m["items"].as_array().unwrap() {
        let faces: Vec<u8> = read_array(&set.join(item["faces"].as_str().unwrap())).unwrap().data;
        assert!(faces.len() == 12 && faces.iter().all(|&f| f & 0b10 != 0), "{faces:?}");
        let copy = Volume::load(&set.join(item["volume"].as_str().unwrap())).unwrap();
        assert_eq!(copy.labels, tile.labels);
    }

    // A test volume among them: refused before anything is written.
    let checker = dir.path().join("checker_discrete_volume.gz");
    Generator::by_name("checker").unwrap().build().unwrap().save(&checker, None).unwrap();
    let refused = dir.path().join("refused");
    let (checker_s, refused_s) = (p(&checker), p(&refused));
    let args = ["--volumes", &print_s, &checker_s, "--samples-per-volume", "4", "--spp", "2", "-o", &refused_s];
    assert_fails_cleanly(EXE, &args, "test volume", Some(&refused));
}
