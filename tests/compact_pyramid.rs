//! The compact Gaussian pyramid (`query-stencils --source gauss-compact`) against the full one of
//! blur-pyramid (`--source gauss`), at every stencil cell: exact levels, interpolated levels, the
//! five generated volumes, and the tool.

mod common;

use common::*;
use printvol::filters::compact_pyramid::level_stride;
use printvol::filters::pyramid::{Kernel, LEVELS, PyramidSettings, block_offset, build_pyramid, pyramid_shape};
use printvol::materials::{AIR, CHANNELS, Materials};
use printvol::stencil::{
    CELLS, COMPACT_DEFAULT_QUALITY, CompactGaussStencils, GaussStencils, StencilSource, VALUES_PER_CELL,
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
