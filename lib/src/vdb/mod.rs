//! OpenVDB files: a writer of our own for `FloatGrid`s and `Vec3SGrid`s that OpenVDB 10 reads,
//! and a tree reader of our own ([`reader`]: float and int32 grids, files of OpenVDB or ours) that
//! brings a label grid into a dense [`LabelGrid`], from which `Volume` builds itself.
//!
//! Conventions (docs/pipeline.md §1): OpenVDB index coordinates are (x, y, z) = (array x, y, z) of a
//! C-order (z, y, x) array, and world = index · voxel size (+ translation, zero unless set), in mm.
//! A voxel's world position is that of its index, i.e. of its (x, y, z)-minimum corner in the
//! volume's own box (see [`reader::read_label_grid`] for the way back).
//!
//! The writer produces the standard tree (root → 32³ internal → 16³ internal → 8³ leaf, "5-4-3"),
//! active voxels only in leaves (no tiles), file format 224 as written by OpenVDB 10.0, and a
//! `ScaleTranslateMap` transform (which every OpenVDB reads). Compression is zlib
//! ("zip", the default) or none; OpenVDB's own default, Blosc, is not written.

mod codec;
pub mod layout;
pub mod reader;
pub mod writer;

pub use reader::{LabelGrid, ScalarGrid, list_grids, read_label_grid, read_scalar_grid};
pub use writer::{VdbWriter, write_grids};

use crate::{Error, Result};
use std::collections::HashMap;
use std::fmt;
use std::str::FromStr;

/// How leaf and node values are stored in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Raw little-endian values (large: every internal node stores all its tile values).
    None,
    /// zlib per node buffer (OpenVDB's `COMPRESS_ZIP`), level 6; buffers that do not shrink are
    /// stored raw, as OpenVDB does.
    #[default]
    Zip,
}

impl Compression {
    /// OpenVDB's flag word (`io::COMPRESS_NONE` = 0, `COMPRESS_ZIP` = 1; no active-mask bit).
    pub fn flags(self) -> u32 {
        match self {
            Compression::None => 0,
            Compression::Zip => 1,
        }
    }
}

impl fmt::Display for Compression {
    /// The words OpenVDB's `compressionToString` uses (also the `file_compression` metadata).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Compression::None => "none",
            Compression::Zip => "zip",
        })
    }
}

impl FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "none" => Ok(Compression::None),
            "zip" => Ok(Compression::Zip),
            other => Err(format!("unknown compression '{other}': use zip or none")),
        }
    }
}

/// OpenVDB's grid class (`class` metadata).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GridClass {
    #[default]
    Unknown,
    LevelSet,
    FogVolume,
    Staggered,
}

impl GridClass {
    pub fn as_str(self) -> &'static str {
        match self {
            GridClass::Unknown => "unknown",
            GridClass::LevelSet => "level set",
            GridClass::FogVolume => "fog volume",
            GridClass::Staggered => "staggered",
        }
    }
}

/// A value type the writer can store: `f32` (`FloatGrid`), `i32` (`Int32Grid`) or `[f32; 3]`
/// (`Vec3SGrid`).
pub trait VdbValue: Copy + PartialEq + Send + Sync + fmt::Debug {
    /// The tree's type name in the file (the grid type).
    const TREE_TYPE: &'static str;
    /// OpenVDB's `vector_type` metadata, for vector grids.
    const VECTOR_TYPE: Option<&'static str>;
    /// Bytes per value.
    const SIZE: usize;
    /// A zero value (OpenVDB stores zero in the value slots of child nodes).
    const ZERO: Self;
    fn write_le(&self, out: &mut Vec<u8>);
    fn is_finite(&self) -> bool;
}

impl VdbValue for f32 {
    const TREE_TYPE: &'static str = "Tree_float_5_4_3";
    const VECTOR_TYPE: Option<&'static str> = None;
    const SIZE: usize = 4;
    const ZERO: Self = 0.0;
    fn write_le(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn is_finite(&self) -> bool {
        f32::is_finite(*self)
    }
}

impl VdbValue for i32 {
    const TREE_TYPE: &'static str = "Tree_int32_5_4_3";
    const VECTOR_TYPE: Option<&'static str> = None;
    const SIZE: usize = 4;
    const ZERO: Self = 0;
    fn write_le(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn is_finite(&self) -> bool {
        true
    }
}

impl VdbValue for [f32; 3] {
    const TREE_TYPE: &'static str = "Tree_vec3s_5_4_3";
    // Colours do not change under a change of frame.
    const VECTOR_TYPE: Option<&'static str> = Some("invariant");
    const SIZE: usize = 12;
    const ZERO: Self = [0.0; 3];
    fn write_le(&self, out: &mut Vec<u8>) {
        for c in self {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    fn is_finite(&self) -> bool {
        self.iter().all(|c| c.is_finite())
    }
}

/// The index-to-world map, in mm: world = index · voxel size + translation, per axis (x, y, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    pub voxel_size_xyz: [f64; 3],
    pub translation_xyz: [f64; 3],
}

impl Transform {
    /// A transform without translation; the voxel size must be positive and finite.
    pub fn scale(voxel_size_xyz: [f64; 3]) -> Result<Self> {
        if voxel_size_xyz.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return Err(Error::invalid(format!("voxel size {voxel_size_xyz:?} mm must be positive and finite")));
        }
        Ok(Transform { voxel_size_xyz, translation_xyz: [0.0; 3] })
    }
}

/// Voxels per leaf (8³), and the leaf's value offset of a coordinate: x slowest, z fastest.
pub(crate) const LEAF_VOXELS: usize = 512;

#[inline]
pub(crate) fn leaf_offset(ijk: [i32; 3]) -> usize {
    (((ijk[0] & 7) << 6) | ((ijk[1] & 7) << 3) | (ijk[2] & 7)) as usize
}

/// An 8³ leaf: its origin (multiple of 8), active mask and all 512 values (background if inactive).
#[derive(Debug, Clone)]
pub(crate) struct Leaf<T> {
    pub origin: [i32; 3],
    pub mask: [u64; 8],
    pub values: Vec<T>,
}

/// Collects active voxels into leaves; [`GridBuilder::build`] orders them as OpenVDB's tree does.
#[derive(Debug, Clone)]
pub struct GridBuilder<T: VdbValue> {
    background: T,
    index: HashMap<[i32; 3], usize>,
    leaves: Vec<Leaf<T>>,
    last: Option<([i32; 3], usize)>,
    active: u64,
}

impl<T: VdbValue> GridBuilder<T> {
    pub fn new(background: T) -> Self {
        GridBuilder { background, index: HashMap::new(), leaves: Vec::new(), last: None, active: 0 }
    }

    /// Makes voxel `ijk` (x, y, z) active with `value`; returns false (and changes nothing) if it
    /// was already active.
    pub fn set(&mut self, ijk: [i32; 3], value: T) -> bool {
        let origin = [ijk[0] & !7, ijk[1] & !7, ijk[2] & !7];
        let slot = match self.last {
            Some((o, slot)) if o == origin => slot,
            _ => {
                let next = self.leaves.len();
                let slot = *self.index.entry(origin).or_insert(next);
                if slot == next {
                    self.leaves.push(Leaf { origin, mask: [0; 8], values: vec![self.background; LEAF_VOXELS] });
                }
                self.last = Some((origin, slot));
                slot
            }
        };
        let leaf = &mut self.leaves[slot];
        let n = leaf_offset(ijk);
        if leaf.mask[n / 64] >> (n % 64) & 1 == 1 {
            return false;
        }
        leaf.mask[n / 64] |= 1 << (n % 64);
        leaf.values[n] = value;
        self.active += 1;
        true
    }

    pub fn active_voxel_count(&self) -> u64 {
        self.active
    }

    /// The finished grid, leaves in the order OpenVDB visits them: root children by origin (x, y,
    /// z lexicographic, as `std::map<Coord>`), then by offset inside each internal node (x-major).
    pub fn build(self, name: impl Into<String>, transform: Transform) -> Grid<T> {
        let mut leaves = self.leaves;
        leaves.sort_unstable_by_key(|l| tree_order(l.origin));
        Grid {
            name: name.into(),
            class: GridClass::Unknown,
            background: self.background,
            transform,
            leaves,
            active: self.active,
        }
    }
}

/// Sort key of a leaf origin in tree order: (root child origin, 32³-node slot, 16³-node slot).
pub(crate) fn tree_order(o: [i32; 3]) -> ([i32; 3], u32, u32) {
    let slot = |shift: u32, bits: u32| {
        let m = (1 << bits) - 1;
        let a = |v: i32| ((v >> shift) & m) as u32;
        (a(o[0]) << (2 * bits)) | (a(o[1]) << bits) | a(o[2])
    };
    ([o[0] & !4095, o[1] & !4095, o[2] & !4095], slot(7, 5), slot(3, 4))
}

/// A sparse grid ready to write: named, with background, transform and active voxels in leaves.
#[derive(Debug, Clone)]
pub struct Grid<T: VdbValue> {
    pub name: String,
    pub class: GridClass,
    pub background: T,
    pub transform: Transform,
    pub(crate) leaves: Vec<Leaf<T>>,
    active: u64,
}

impl<T: VdbValue> Grid<T> {
    pub fn active_voxel_count(&self) -> u64 {
        self.active
    }

    pub fn leaf_count(&self) -> usize {
        self.leaves.len()
    }

    /// Inclusive (min, max) index box of the active voxels, or None for an empty grid.
    pub fn active_bbox(&self) -> Option<([i32; 3], [i32; 3])> {
        let mut lo = [i32::MAX; 3];
        let mut hi = [i32::MIN; 3];
        for leaf in &self.leaves {
            for n in 0..LEAF_VOXELS {
                if leaf.mask[n / 64] >> (n % 64) & 1 == 1 {
                    let local = [(n >> 6) as i32, ((n >> 3) & 7) as i32, (n & 7) as i32];
                    for a in 0..3 {
                        lo[a] = lo[a].min(leaf.origin[a] + local[a]);
                        hi[a] = hi[a].max(leaf.origin[a] + local[a]);
                    }
                }
            }
        }
        (self.active > 0).then_some((lo, hi))
    }
}
