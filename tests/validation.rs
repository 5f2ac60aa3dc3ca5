//! Validation of every argument and input (issue 12 item 5 and the panics and aborts it lists):
//! implausible voxel sizes, absurd kernel and picture sizes, NaN options, labels outside the
//! materials, empty work, an output equal to an input, a missing companion file and a pyramid
//! holding NaN. Each case runs a tool's binary on a tiny generated file and must exit 1 with a
//! message naming the file or the flag and the fault, without a panic, writing nothing.

mod common;

use common::*;
use printvol::volume::Volume;
use std::path::{Path, PathBuf};
use std::process::Command;

const PYRAMID: &str = env!("CARGO_BIN_EXE_blur-pyramid");
const SURFACE: &str = env!("CARGO_BIN_EXE_surface-voxels");
const PICTURE: &str = env!("CARGO_BIN_EXE_picture");
const STENCILS: &str = env!("CARGO_BIN_EXE_query-stencils");
const METRICS: &str = env!("CARGO_BIN_EXE_metrics");

/// Runs `exe` with `args`; it must exit 1 naming every needle, without a panic, and leave
/// `output` (and any temporary file beside it) absent.
#[track_caller]
fn refused(exe: &str, args: &[&str], needles: &[&str], output: &Path) {
    let out = Command::new(exe).args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{exe} {args:?} should exit 1:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{exe} {args:?} panicked:\n{stderr}");
    for needle in needles {
        assert!(stderr.contains(needle), "{exe} {args:?}: should mention {needle:?}:\n{stderr}");
    }
    assert_fails_cleanly(exe, args, needles[0], Some(output));
}

/// A 6 × 6 × 6 volume of 0.1 mm voxels: white with a cyan voxel, air on the border.
fn small_volume() -> Volume {
    let mut v = Volume::filled([6, 6, 6], printvol::materials::AIR, [0.1; 3]);
    for z in 1..5 {
        for y in 1..5 {
            for x in 1..5 {
                let i = v.index(z, y, x);
                v.labels[i] = printvol::materials::WHITE;
            }
        }
    }
    let i = v.index(2, 2, 2);
    v.labels[i] = printvol::materials::CYAN;
    v
}

fn save(dir: &Path, name: &str, volume: &Volume) -> PathBuf {
    let path = dir.join(name);
    volume.save(&path, None).unwrap();
    path
}

#[test]
fn implausible_voxel_sizes_are_refused_where_the_volume_is_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let volume = small_volume();
    // A sidecar voxel size of 1e-300 or 1e308 mm (the probe's panics in filters/separable.rs).
    for voxel in ["1e-300", "1e308"] {
        let npy = save(dir.path(), &format!("v{voxel}.npy"), &volume);
        let sidecar = npy.with_extension("json");
        std::fs::write(&sidecar, format!(r#"{{"voxel_size_mm": [{voxel}, 0.1, 0.1], "shape_zyx": [6, 6, 6]}}"#))
            .unwrap();
        let out = dir.path().join(format!("surf{voxel}"));
        refused(SURFACE, &["--volume", s(&npy), "-o", s(&out)], &[s(&sidecar), "implausible voxel size"], &out);
    }
    // A discrete volume whose bounding box gives voxels of 1e-304 mm.
    let mut tiny = volume.clone();
    tiny.bbox_max_xyz = [6e-304; 3];
    let gz = save(dir.path(), "tiny_discrete_volume.gz", &tiny);
    let out = dir.path().join("p.npy");
    refused(PYRAMID, &["--volume", s(&gz), "-o", s(&out)], &[s(&gz), "implausible voxel size", "1e-6"], &out);
    let out = dir.path().join("surf-tiny");
    refused(SURFACE, &["--volume", s(&gz), "-o", s(&out)], &[s(&gz), "implausible voxel size"], &out);
}

#[test]
fn huge_and_nan_arguments_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let vol = save(dir.path(), "v.npy", &small_volume());
    let out = dir.path().join("p.npy");
    refused(PYRAMID, &["--volume", s(&vol), "--truncate", "1e9", "-o", s(&out)], &["--truncate", "limit"], &out);
    refused(PYRAMID, &["--volume", s(&vol), "--truncate", "NaN", "-o", s(&out)], &["--truncate", "NaN"], &out);
    let surf = dir.path().join("surf");
    for sigma in ["1e9", "NaN", "inf"] {
        refused(
            SURFACE,
            &["--volume", s(&vol), "--normal-sigma-mm", sigma, "-o", s(&surf)],
            &["--normal-sigma-mm"],
            &surf,
        );
    }
    let png = dir.path().join("slice.png");
    refused(
        PICTURE,
        &["slice", "--volume", s(&vol), "--index", "2", "--pixel-mm", "1e-7", "-o", s(&png)],
        &["--pixel-mm", "16384", "600000"],
        &png,
    );
    refused(
        PICTURE,
        &["slice", "--volume", s(&vol), "--index", "2", "--pixel-mm", "NaN", "-o", s(&png)],
        &["--pixel-mm", "NaN"],
        &png,
    );
    // train-repnet image --levels 0,1e9: the library refuses the level before blurring.
    let image = dir.path().join("img.png");
    let mut rgb = printvol::io::png::Rgb8::new(4, 3, [10, 200, 30]);
    rgb.set(1, 1, [0, 0, 0]);
    printvol::io::png::write_png(&image, &rgb).unwrap();
    let err = printvol::repnet::data::image_data(&image, &[0.0, 1e9]).unwrap_err().to_string();
    assert!(err.contains("levels") && err.contains("1000000000") && err.contains("limit"), "{err}");
    assert!(printvol::repnet::data::image_data(&image, &[0.0, 1.0]).is_ok());
}

#[test]
fn labels_outside_the_materials_are_refused_with_their_counts() {
    let dir = tempfile::tempdir().unwrap();
    let mut volume = small_volume();
    for (z, y, x, label) in [(1, 1, 1, 7u8), (1, 1, 2, 7), (1, 1, 3, 7), (3, 3, 3, 200)] {
        let i = volume.index(z, y, x);
        volume.labels[i] = label;
    }
    let gz = save(dir.path(), "odd_discrete_volume.gz", &volume);
    let needles = [s(&gz), "labels [7, 200]", "label 7: 3 voxels", "label 200: 1 voxel"];
    let surf = dir.path().join("surf");
    refused(SURFACE, &["--volume", s(&gz), "-o", s(&surf)], &needles, &surf);
    let png = dir.path().join("slice.png");
    refused(PICTURE, &["slice", "--volume", s(&gz), "--index", "3", "-o", s(&png)], &needles, &png);
    let out = dir.path().join("p.npy");
    refused(PYRAMID, &["--volume", s(&gz), "-o", s(&out)], &needles, &out);
}

#[test]
fn empty_work_and_outputs_over_inputs_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    // blur-pyramid of an all-air volume.
    let air = save(dir.path(), "air.npy", &Volume::filled([4, 4, 4], printvol::materials::AIR, [0.1; 3]));
    let out = dir.path().join("p.npy");
    refused(PYRAMID, &["--volume", s(&air), "-o", s(&out)], &[s(&air), "all air"], &out);

    // query-stencils with zero positions.
    let vol = save(dir.path(), "v.npy", &small_volume());
    let positions = dir.path().join("none.npy");
    printvol::io::npy::write_array::<i32>(&positions, &[0, 3], &[]).unwrap();
    let prefix = dir.path().join("st");
    let stencils = dir.path().join("st_stencils.npy");
    refused(
        STENCILS,
        &["--source", "box", "--volume", s(&vol), "--positions", s(&positions), "-o", s(&prefix)],
        &[s(&positions), "no positions"],
        &stencils,
    );

    // -o equal to an input, also through another spelling of the path.
    let before = std::fs::read(&vol).unwrap();
    let other_spelling = dir.path().join(".").join("v.npy");
    refused(
        PYRAMID,
        &["--volume", s(&vol), "-o", s(&other_spelling)],
        &["is the input", "refusing"],
        &dir.path().join("never"),
    );
    let png = dir.path().join("v.png");
    std::fs::copy(&vol, &png).unwrap();
    let out =
        Command::new(PICTURE).args(["slice", "--volume", s(&vol), "--index", "1", "-o", s(&vol)]).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is the input"));
    let a = dir.path().join("a.npy");
    printvol::io::npy::write_array::<f32>(&a, &[2, 3], &[0.5; 6]).unwrap();
    let out =
        Command::new(METRICS).args(["--reference", s(&a), "--prediction", s(&a), "--json", s(&a)]).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is the input"));
    let surf_over_volume = dir.path().join("v.npy");
    let out = Command::new(SURFACE).args(["--volume", s(&vol), "-o", s(&surf_over_volume)]).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(&vol).unwrap(), before, "an input was overwritten");

    // A missing PREFIX_positions.npy beside PREFIX_stencils.npy.
    let lonely = dir.path().join("lonely");
    let shape = printvol::stencil::stencils_shape(1);
    let n: usize = shape.iter().product();
    common::write_f32_npy_unchecked(&dir.path().join("lonely_stencils.npy"), &shape, &vec![0.0; n]);
    let err = printvol::stencil::StencilReader::open(&lonely).err().expect("a missing companion must be an error");
    let message = err.to_string();
    assert!(message.contains("lonely_positions.npy") && message.contains("missing"), "{message}");
}

#[test]
fn a_pyramid_holding_nan_is_not_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [3usize, 9, 2, 3, 4, 2];
    let mut data = vec![0.25f32; shape.iter().product()];
    // Element (channel 1, level 4, z 1, y 2, x 3, σa) and one more after it, in another field.
    let channel = 1;
    let first = ((((channel * 9 + 4) * 2 + 1) * 3 + 2) * 4 + 3) * 2 + 1;
    data[first] = f32::NAN;
    data[first + 40] = f32::INFINITY;
    let pyramid = dir.path().join("p.npy");
    common::write_f32_npy_unchecked(&pyramid, &shape, &data);
    let png = dir.path().join("slice.png");
    refused(
        PICTURE,
        &["slice", "--pyramid", s(&pyramid), "--index", "0", "-o", s(&png)],
        &[s(&pyramid), "2 non-finite values", &format!("element {first}"), "[1, 4, 1, 2, 3, 1]"],
        &png,
    );
}
