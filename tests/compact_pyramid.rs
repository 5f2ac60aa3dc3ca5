//! The compact Gaussian pyramid (`query-stencils --source gauss-compact`) against the full one of
//! blur-pyramid (`--source gauss`), at every stencil cell: exact levels, interpolated levels, the
//! five generated volumes, and the tool.

mod common;

use common::*;
use printvol::filters::compact_pyramid::level_stride;
use printvol::filters::pyramid::{Kernel, LEVELS, PyramidSettings, block_offset, build_pyramid, pyramid_shape};
use printvol::io::npy;
use printvol::materials::{AIR, CHANNELS, Materials};
use printvol::stencil::{
    CELLS, COMPACT_DEFAULT_QUALITY, CompactGaussStencils, GaussStencils, StencilFiles, VALUES_PER_CELL,
    VALUES_PER_VOXEL, compute_stencils,
};
use printvol::surface::{self, Options};
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};

/// The full pyramid of `volume` in memory, as blur-pyramid writes it.
fn full_pyramid(volume: &Volume, materials: &Materials) -> GaussStencils {
    let mut data = vec![0f32; pyramid_shape(volume).iter().product()];
    build_pyramid(volume, materials, &PyramidSettings::new(Kernel::Gauss), |level, channel, values| {
        let at = block_offset(volume, channel, level);
        data[at..at + values.len()].copy_from_slice(values);
        Ok(())
    })
    .unwrap();
    GaussStencils::new(volume.shape, data).unwrap()
}

/// Per level: the largest |value| of the full pyramid's cells, the largest |compact − full|, and
/// the sum of squared differences over the cells counted.
#[derive(Default, Clone, Copy)]
struct LevelError {
    max_value: f64,
    max_abs: f64,
    sum_sq: f64,
    values: u64,
}

impl LevelError {
    fn relative_max(&self) -> f64 {
        self.max_abs / self.max_value.max(f64::MIN_POSITIVE)
    }

    fn relative_rmse(&self) -> f64 {
        (self.sum_sq / self.values.max(1) as f64).sqrt() / self.max_value.max(f64::MIN_POSITIVE)
    }
}

/// The errors per level of the compact stencils of `positions` at `quality` against the full
/// pyramid's, in blocks of positions (the stencils of a whole volume would be GBs).
fn level_errors(volume: &Volume, positions: &[[usize; 3]], quality: u32) -> [LevelError; LEVELS] {
    let materials = Materials::thesis_table();
    let full = full_pyramid(volume, &materials);
    let compact = CompactGaussStencils::new(volume, &materials, positions, quality).unwrap();
    let mut errors = [LevelError::default(); LEVELS];
    for block in positions.chunks(2048) {
        let (want, got) = (compute_stencils(block, &full), compute_stencils(block, &compact));
        for (voxel_want, voxel_got) in want.chunks(VALUES_PER_VOXEL).zip(got.chunks(VALUES_PER_VOXEL)) {
            for channel in 0..CHANNELS {
                for (level, error) in errors.iter_mut().enumerate() {
                    let at = (channel * LEVELS + level) * CELLS * VALUES_PER_CELL;
                    let range = at..at + CELLS * VALUES_PER_CELL;
                    for (&w, &g) in voxel_want[range.clone()].iter().zip(&voxel_got[range]) {
                        let d = (g as f64 - w as f64).abs();
                        assert!(g.is_finite(), "non-finite compact value at level {level}");
                        error.max_value = error.max_value.max((w as f64).abs());
                        error.max_abs = error.max_abs.max(d);
                        error.sum_sq += d * d;
                        error.values += 1;
                    }
                }
            }
        }
    }
    errors
}

/// A small volume with all five materials and air, whose material reaches the array's faces on
/// some sides (so the border reset and the clamping matter), the same every time. Long in x, so
/// that even level 8 (cells 256 voxels wide) has cells inside it.
fn small_volume(shape: [usize; 3]) -> Volume {
    let mut labels = vec![AIR; shape.iter().product()];
    for z in 0..shape[0] {
        for y in 0..shape[1] {
            for x in 1..shape[2] {
                if z + 2 < shape[0] {
                    labels[(z * shape[1] + y) * shape[2] + x] = ((x * 3 + y * 5 + z * 7) % 6) as u8;
                }
            }
        }
    }
    Volume::new(shape, labels, PRINTER_VOXEL_MM_XYZ)
}

fn surface_positions(volume: &Volume) -> Vec<[usize; 3]> {
    let found = surface::find(volume, &Options::default()).unwrap();
    found.positions.iter().map(|p| p.map(|c| c as usize)).collect()
}

/// Levels stored at one voxel (all of them at quality 7) are the full pyramid's values but for
/// the order of the f32 sum over the fields: within 4e-7 of the level's largest value (about 3
/// f32 ulps; the full pyramid rounds each value once from f64). Level 0 is bit for bit.
#[test]
fn levels_at_one_voxel_equal_the_full_pyramid() {
    let volume = small_volume([20, 12, 260]);
    let positions = surface_positions(&volume);
    assert!(positions.len() > 100);
    let errors = level_errors(&volume, &positions, 7);
    assert_eq!(errors[0].max_abs, 0.0, "level 0");
    for (level, e) in errors.iter().enumerate() {
        assert!(e.max_value > 0.0, "level {level} is all zero: the test shows nothing");
        assert!(e.relative_max() < 4e-7, "level {level}: max error {:.3e} of {:.3e}", e.max_abs, e.max_value);
    }
}

/// The default quality on the five generated volumes at every surface voxel (all faces, as
/// `make surface`): levels 1–3 (one voxel apart) within 4e-7 of each level's largest value, the
/// interpolated levels 4–8 within 1e-4 (the bound of README "At print size"; worst found 9.3e-5,
/// checker level 4) and their RMSE within 1e-5. Prints the errors per level.
#[test]
fn the_default_quality_on_the_generated_volumes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    run_ok(env!("CARGO_BIN_EXE_make-volumes"), &["--out-dir", d, "--quiet"]);
    let quality = COMPACT_DEFAULT_QUALITY;
    for name in ["edge", "checker", "stripes", "colorchecker", "sphere5mm9"] {
        let volume = Volume::load(&dir.path().join(format!("{name}.npy"))).unwrap();
        let positions = surface_positions(&volume);
        let errors = level_errors(&volume, &positions, quality);
        let row: Vec<String> =
            errors.iter().map(|e| format!("{:.1e}/{:.1e}", e.relative_max(), e.relative_rmse())).collect();
        eprintln!("{name} q={quality} (max/RMSE relative to the level's max): {}", row.join(" "));
        for (level, e) in errors.iter().enumerate() {
            let bound = if level_stride(level.max(1), quality) == 1 { 4e-7 } else { 1e-4 };
            assert!(
                e.relative_max() < bound && e.relative_rmse() < bound / 10.0,
                "{name} level {level}: max error {:.3e} of {:.3e}, RMSE {:.3e} relative (bound {bound:e}, RMSE a tenth)",
                e.max_abs,
                e.max_value,
                e.relative_rmse()
            );
        }
    }
}

const EXE: &str = env!("CARGO_BIN_EXE_query-stencils");

/// The tool writes what the library computes, logs the pyramid's bytes per voxel, and its
/// stencils are those of `--source gauss` on blur-pyramid's file within the bound.
#[test]
fn cli_gauss_compact_writes_the_library_stencils_and_logs_its_memory() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let volume = small_volume([21, 13, 40]);
    volume.save(&d.join("v.npy"), None).unwrap();
    let positions = surface_positions(&volume);
    let flat: Vec<i32> = positions.iter().flat_map(|p| p.map(|v| v as i32)).collect();
    npy::write_array(&d.join("p.npy"), &[positions.len(), 3], &flat).unwrap();
    let (v, p) = (d.join("v.npy"), d.join("p.npy"));
    let out =
        run_ok(EXE, &["--source", "gauss-compact", "--volume", s(&v), "--positions", s(&p), "-o", s(&d.join("c"))]);
    let log = String::from_utf8_lossy(&out.stderr);
    let pyramid: serde_json::Value =
        serde_json::from_str(log.lines().find(|l| l.contains("\"event\":\"pyramid\"")).expect("a pyramid event"))
            .unwrap();
    let bytes_per_voxel = pyramid["bytes_per_voxel"].as_f64().unwrap();
    assert!(bytes_per_voxel > 0.0 && bytes_per_voxel < 216.0, "{bytes_per_voxel} B/voxel");
    assert_eq!(pyramid["levels"].as_array().unwrap().len(), LEVELS - 1);
    assert_eq!(pyramid["quality"], COMPACT_DEFAULT_QUALITY);

    let read = |prefix: &str| npy::read_array::<f32>(&StencilFiles::new(&d.join(prefix)).stencils).unwrap().data;
    let compact =
        CompactGaussStencils::new(&volume, &Materials::thesis_table(), &positions, COMPACT_DEFAULT_QUALITY).unwrap();
    assert_eq!(read("c"), compute_stencils(&positions, &compact), "the tool's stencils are the library's");

    run_ok(env!("CARGO_BIN_EXE_blur-pyramid"), &["--volume", s(&v), "--quiet", "-o", s(&d.join("pyr.npy"))]);
    let pyr = d.join("pyr.npy");
    run_ok(
        EXE,
        &["--source", "gauss", "--pyramid", s(&pyr), "--volume", s(&v), "--positions", s(&p), "-o", s(&d.join("g"))],
    );
    let (got, want) = (read("c"), read("g"));
    let largest = want.iter().fold(0f64, |m, &w| m.max((w as f64).abs()));
    assert_close("gauss-compact against gauss", &got, &want, 1e-4 * largest, 0.0);
}

/// Options that do not belong to the source are refused, naming them, and nothing is written.
#[test]
fn cli_refuses_options_of_other_sources() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let volume = small_volume([9, 8, 12]);
    volume.save(&d.join("v.npy"), None).unwrap();
    npy::write_array(&d.join("p.npy"), &[1, 3], &[4i32, 4, 4]).unwrap();
    let (v, p, prefix) = (d.join("v.npy"), d.join("p.npy"), d.join("o"));
    let stencils = StencilFiles::new(&prefix).stencils;
    let base = ["--volume", s(&v), "--positions", s(&p), "-o", s(&prefix)];
    for (extra, needle) in [
        (vec!["--source", "box", "--quality", "2"], "--quality"),
        (vec!["--source", "gauss", "--pyramid", s(&v), "--quality", "1"], "--quality"),
        (vec!["--source", "gauss-compact", "--pyramid", s(&v)], "--pyramid"),
        (vec!["--source", "gauss-compact", "--quality", "8"], "--quality"),
        (vec!["--source", "gauss-compact", "--quality=-1"], "--quality"),
        (vec!["--source", "gauss-compact", "--quality", "fine"], "--quality"),
    ] {
        let args: Vec<&str> = extra.iter().copied().chain(base).collect();
        assert_fails_cleanly(EXE, &args, needle, Some(&stencils));
    }
    // A position outside the volume is refused before anything is built.
    npy::write_array(&d.join("far.npy"), &[1, 3], &[9i32, 0, 0]).unwrap();
    let far = d.join("far.npy");
    assert_fails_cleanly(
        EXE,
        &["--source", "gauss-compact", "--volume", s(&v), "--positions", s(&far), "-o", s(&prefix)],
        "outside the volume",
        Some(&stencils),
    );
}
