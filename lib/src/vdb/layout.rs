//! What a float32 values array holds when it becomes OpenVDB grids (to-vdb's input), and the
//! names of the grids written from it.
//!
//! - sparse: (N,) or (N, 3) values, row i at voxel i of an int32 (N, 3) positions file;
//! - dense: (z, y, x) or (z, y, x, 3);
//! - pyramid: (3, L, z, y, x, 2) (L = 9), blur-pyramid's output, one FloatGrid per channel, level and
//!   coefficient, named `NAME_c<channel>_l<level>_sigma_s` and `..._sigma_a`.
//!
//! 3-component values become one Vec3SGrid `NAME`, or with per-channel grids three FloatGrids
//! `NAME_c0`, `NAME_c1`, `NAME_c2` (red, green, blue).

use crate::metrics::layout::COEFFICIENT_NAMES;
use crate::{Error, Result};
use std::path::Path;

/// The names of a pyramid's two coefficients, in the order of its last axis.
pub const PYRAMID_COEFFICIENTS: [&str; 2] = COEFFICIENT_NAMES;

/// What the values array holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Layout {
    /// (N,) or (N, 3) values at `positions`, index (x, y, z) each.
    Sparse { positions: Vec<[i32; 3]>, components: usize },
    /// (z, y, x) or (z, y, x, 3) values.
    Dense { shape: [usize; 3], components: usize },
    /// (3, levels, z, y, x, 2) pyramid coefficients.
    Pyramid { shape: [usize; 3], levels: usize },
}

impl Layout {
    /// Classifies values of `shape` (read from `values`) by rank and checks them against the
    /// positions file, if any, and against the (z, y, x) shape of the volume `fit` names, if any.
    /// A pyramid has `pyramid_levels` levels (the pyramid's `LEVELS`). The positions file is read
    /// with `read_positions(path, fit's shape)` (rows (z, y, x), row i holding values[i]) once
    /// the values' shape suits positions.
    pub fn classify(
        values: &Path,
        shape: &[usize],
        positions: Option<&Path>,
        fit: Option<(&Path, [usize; 3])>,
        pyramid_levels: usize,
        read_positions: impl FnOnce(&Path, Option<[usize; 3]>) -> Result<Vec<[i32; 3]>>,
    ) -> Result<Layout> {
        let check_fit = |zyx: [usize; 3]| match fit {
            Some((like, want)) if want != zyx => Err(Error::format(
                values,
                format!("grid shape (z, y, x) {zyx:?} differs from that of {} {want:?}", like.display()),
            )),
            _ => Ok(()),
        };
        if let Some(ppath) = positions {
            let components = match shape {
                [_] => 1,
                [_, 3] => 3,
                _ => {
                    return Err(Error::format(
                        values,
                        format!("with --positions, values must be (N,) or (N, 3) float32; found shape {shape:?}"),
                    ));
                }
            };
            let p = read_positions(ppath, fit.map(|(_, dims)| dims))?;
            if p.len() != shape[0] {
                return Err(Error::format(
                    values,
                    format!("{} rows of values but {} positions in {}", shape[0], p.len(), ppath.display()),
                ));
            }
            let positions = p.iter().map(|zyx| [zyx[2], zyx[1], zyx[0]]).collect();
            return Ok(Layout::Sparse { positions, components });
        }
        match *shape {
            [z, y, x] => check_fit([z, y, x]).map(|()| Layout::Dense { shape: [z, y, x], components: 1 }),
            [z, y, x, 3] => check_fit([z, y, x]).map(|()| Layout::Dense { shape: [z, y, x], components: 3 }),
            [3, l, z, y, x, 2] if l == pyramid_levels => {
                check_fit([z, y, x]).map(|()| Layout::Pyramid { shape: [z, y, x], levels: l })
            }
            [_] | [_, _] => Err(Error::format(
                values,
                format!("values of shape {shape:?} need their positions, an (N, 3) int32 array"),
            )),
            _ => Err(Error::format(
                values,
                format!(
                    "unsupported shape {shape:?}: expected (N,) or (N, 3) with --positions, (z, y, x), (z, y, x, 3) or (3, 9, z, y, x, 2)"
                ),
            )),
        }
    }

    /// Components per voxel (1 or 3) of sparse and dense values; `None` for a pyramid.
    pub fn components(&self) -> Option<usize> {
        match self {
            Layout::Sparse { components, .. } | Layout::Dense { components, .. } => Some(*components),
            Layout::Pyramid { .. } => None,
        }
    }

    /// The background unless one is given: -1 for positioned values (the reference's
    /// "prediction" grid), 0 for dense arrays and pyramids.
    pub fn default_background(&self) -> f32 {
        if matches!(self, Layout::Sparse { .. }) { -1.0 } else { 0.0 }
    }
}

/// Where a grid's values come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// All three components, as one Vec3SGrid.
    Vec3,
    /// One component of the values (0 for scalar values).
    Component(usize),
    /// One coefficient (0: sigma_s, 1: sigma_a) of one channel and level of a pyramid.
    Level { channel: usize, level: usize, coefficient: usize },
}

/// One grid to write: its name and the values it holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GridSpec {
    pub name: String,
    pub source: Source,
}

/// `NAME_c<channel>`: one colour channel's grid of 3-component values written per channel.
pub fn channel_grid_name(name: &str, channel: usize) -> String {
    format!("{name}_c{channel}")
}

/// `NAME_c<channel>_l<level>_sigma_s` (coefficient 0) or `..._sigma_a` (coefficient 1).
pub fn pyramid_grid_name(name: &str, channel: usize, level: usize, coefficient: usize) -> String {
    format!("{name}_c{channel}_l{level}_{}", PYRAMID_COEFFICIENTS[coefficient])
}

/// The grids written from values of `layout`, in file order: for a pyramid, per channel, per
/// level of `levels` (default: all the pyramid's, in order), sigma_s then sigma_a; 3-component values as one
/// Vec3SGrid, or three FloatGrids with `per_channel`; scalar values as one FloatGrid.
pub fn grid_specs(name: &str, layout: &Layout, per_channel: bool, levels: Option<&[usize]>) -> Vec<GridSpec> {
    match layout {
        Layout::Sparse { components: 3, .. } | Layout::Dense { components: 3, .. } if per_channel => {
            (0..3).map(|c| GridSpec { name: channel_grid_name(name, c), source: Source::Component(c) }).collect()
        }
        Layout::Sparse { components: 3, .. } | Layout::Dense { components: 3, .. } => {
            vec![GridSpec { name: name.to_string(), source: Source::Vec3 }]
        }
        Layout::Sparse { .. } | Layout::Dense { .. } => {
            vec![GridSpec { name: name.to_string(), source: Source::Component(0) }]
        }
        Layout::Pyramid { levels: count, .. } => {
            let all: Vec<usize> = (0..*count).collect();
            let levels = levels.unwrap_or(&all);
            let mut specs = Vec::new();
            for channel in 0..3 {
                for &level in levels {
                    for coefficient in 0..PYRAMID_COEFFICIENTS.len() {
                        specs.push(GridSpec {
                            name: pyramid_grid_name(name, channel, level, coefficient),
                            source: Source::Level { channel, level, coefficient },
                        });
                    }
                }
            }
            specs
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    const LEVELS: usize = 9;

    fn classify(shape: &[usize], fit: Option<[usize; 3]>) -> Result<Layout> {
        let like = PathBuf::from("like.npy");
        let unread = |_: &Path, _: Option<[usize; 3]>| -> Result<Vec<[i32; 3]>> { panic!("no positions") };
        Layout::classify(Path::new("v.npy"), shape, None, fit.map(|f| (like.as_path(), f)), LEVELS, unread)
    }

    #[test]
    fn values_are_classified_by_rank() {
        assert_eq!(classify(&[4, 5, 6], None).unwrap(), Layout::Dense { shape: [4, 5, 6], components: 1 });
        assert_eq!(classify(&[4, 5, 6, 3], None).unwrap(), Layout::Dense { shape: [4, 5, 6], components: 3 });
        assert_eq!(
            classify(&[3, LEVELS, 4, 5, 6, 2], None).unwrap(),
            Layout::Pyramid { shape: [4, 5, 6], levels: LEVELS }
        );
        assert_eq!(
            classify(&[3, LEVELS, 4, 5, 6, 2], Some([4, 5, 6])).unwrap(),
            Layout::Pyramid { shape: [4, 5, 6], levels: LEVELS }
        );
        let e = classify(&[10, 3], None).unwrap_err().to_string();
        assert!(e.starts_with("v.npy: ") && e.contains("need their positions"), "{e}");
        let e = classify(&[4, 5, 6, 2], None).unwrap_err().to_string();
        assert!(e.contains("unsupported shape [4, 5, 6, 2]"), "{e}");
        let e = classify(&[4, 5, 6], Some([4, 5, 7])).unwrap_err().to_string();
        assert!(e.contains("differs from that of like.npy [4, 5, 7]"), "{e}");
    }

    #[test]
    fn positioned_values_read_their_positions() {
        let v = Path::new("v.npy");
        let p = Path::new("p.npy");
        let read = |path: &Path, within: Option<[usize; 3]>| -> Result<Vec<[i32; 3]>> {
            assert_eq!((path, within), (p, None));
            Ok(vec![[1, 2, 3], [4, 5, 6]])
        };
        let layout = Layout::classify(v, &[2, 3], Some(p), None, LEVELS, read).unwrap();
        assert_eq!(layout, Layout::Sparse { positions: vec![[3, 2, 1], [6, 5, 4]], components: 3 });
        assert_eq!(layout.components(), Some(3));
        assert_eq!(layout.default_background(), -1.0);
        assert_eq!(Layout::classify(v, &[2], Some(p), None, LEVELS, read).unwrap().components(), Some(1));
        let e = Layout::classify(v, &[3, 3], Some(p), None, LEVELS, read).unwrap_err().to_string();
        assert!(e.contains("3 rows of values but 2 positions"), "{e}");
        let unread =
            |_: &Path, _: Option<[usize; 3]>| -> Result<Vec<[i32; 3]>> { panic!("read before the shape check") };
        let e = Layout::classify(v, &[2, 2, 2], Some(p), None, LEVELS, unread).unwrap_err().to_string();
        assert!(e.contains("(N,) or (N, 3)"), "{e}");
    }

    #[test]
    fn grids_are_named_by_channel_level_and_coefficient() {
        let dense = Layout::Dense { shape: [1, 1, 1], components: 3 };
        let names = |specs: Vec<GridSpec>| specs.into_iter().map(|s| s.name).collect::<Vec<_>>();
        assert_eq!(names(grid_specs("rgb", &dense, false, None)), ["rgb"]);
        assert_eq!(grid_specs("rgb", &dense, false, None)[0].source, Source::Vec3);
        assert_eq!(names(grid_specs("rgb", &dense, true, None)), ["rgb_c0", "rgb_c1", "rgb_c2"]);
        let scalar = Layout::Dense { shape: [1, 1, 1], components: 1 };
        assert_eq!(
            grid_specs("s", &scalar, false, None),
            [GridSpec { name: "s".into(), source: Source::Component(0) }]
        );
        let pyramid = Layout::Pyramid { shape: [1, 1, 1], levels: LEVELS };
        assert_eq!(pyramid.components(), None);
        assert_eq!(pyramid.default_background(), 0.0);
        let specs = grid_specs("p", &pyramid, false, Some(&[3, 0]));
        assert_eq!(
            names(specs.clone()),
            [
                "p_c0_l3_sigma_s",
                "p_c0_l3_sigma_a",
                "p_c0_l0_sigma_s",
                "p_c0_l0_sigma_a",
                "p_c1_l3_sigma_s",
                "p_c1_l3_sigma_a",
                "p_c1_l0_sigma_s",
                "p_c1_l0_sigma_a",
                "p_c2_l3_sigma_s",
                "p_c2_l3_sigma_a",
                "p_c2_l0_sigma_s",
                "p_c2_l0_sigma_a",
            ]
        );
        assert_eq!(specs[5].source, Source::Level { channel: 1, level: 3, coefficient: 1 });
        assert_eq!(grid_specs("p", &pyramid, false, None).len(), 3 * LEVELS * 2);
    }
}
