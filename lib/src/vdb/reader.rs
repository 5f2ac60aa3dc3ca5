//! Reading float and int32 grids of OpenVDB files with our own tree reader, and a label grid into
//! a dense [`LabelGrid`].
//!
//! What is read (names refer to OpenVDB's `io/Archive.cc`, `tree/RootNode.h`, `InternalNode.h`,
//! `LeafNode.h` and `io/Compression.h`; the layout is that of [`super::writer`]):
//!
//! - files of format 222 (OpenVDB 3.0) or later that carry grid offsets (every file OpenVDB or
//!   our writer saves; not a stream), any number of grids, of which one is read;
//! - `Tree_float_5_4_3` and `Tree_int32_5_4_3` grids (root → 32³ → 16³ → 8³ leaves); other types
//!   are listed but refused when read, and so are half-float grids (`_HalfFloat` types or
//!   `is_saved_as_half_float`) and instances of another grid's tree;
//! - `ScaleMap`, `UniformScaleMap`, `ScaleTranslateMap`, `UniformScaleTranslateMap` and
//!   `TranslationMap` transforms (axis-aligned voxels); others are refused;
//! - value blocks uncompressed, zip (zlib) or Blosc 1 with LZ4 or zlib (OpenVDB's default,
//!   byte-shuffled), with or without active-mask compression, and every per-node compression code
//!   0–6 (`NO_MASK_OR_INACTIVE_VALS` … `NO_MASK_AND_ALL_VALS`); only active values are kept, so
//!   the inactive values these codes describe are passed over;
//! - active tiles of the 32³ and 16³ nodes, expanded to their voxels; active root tiles (4096³
//!   voxels each) are refused.
//!
//! Bad input is an error naming the file and, past the descriptors, the grid: every count read
//! from the file (grids, metadata entries, string lengths, root tiles and children, child nodes,
//! compressed sizes) is checked against the bytes left in the grid before anything is read or
//! allocated for it, compressed data is decoded into a buffer of exactly the size the node needs
//! (inflating stops there), and the active voxels, tiles expanded, are counted against
//! [`crate::limits::check_allocation`] while the tree is walked, before they are stored.

use super::Transform;
use super::codec;
use crate::materials::AIR;
use crate::{Error, Result};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

const MAGIC: [u8; 8] = [0x20, 0x42, 0x44, 0x56, 0, 0, 0, 0];
/// OpenVDB 3.0's format (node-mask compression, per-grid compression flags), the oldest read.
const MIN_FILE_VERSION: u32 = 222;
/// `io::COMPRESS_ZIP`, `COMPRESS_ACTIVE_MASK`, `COMPRESS_BLOSC`.
const COMPRESS_ZIP: u32 = 0x1;
const COMPRESS_ACTIVE_MASK: u32 = 0x2;
const COMPRESS_BLOSC: u32 = 0x4;
/// `io::NO_MASK_AND_ALL_VALS`, the last per-node compression code.
const NO_MASK_AND_ALL_VALS: u8 = 6;
/// Longest string (names, types, map names) read.
const MAX_STRING: u32 = 1 << 16;
/// Fewest bytes a grid descriptor, a metadata entry and a root tile take in a file.
const MIN_DESCRIPTOR_BYTES: u64 = 3 * 4 + 3 * 8;
const MIN_METADATA_BYTES: u64 = 3 * 4;
const MIN_ROOT_TILE_BYTES: u64 = 12 + 4 + 1;
/// Fewest bytes a 32³ node (origin, two 4096-byte masks, a compression code) and a 16³ node
/// (two 512-byte masks and a code) take, and a leaf in the topology (its mask).
const MIN_NODE5_BYTES: u64 = 12 + 2 * 4096 + 1;
const MIN_NODE4_BYTES: u64 = 2 * 512 + 1;
const MIN_LEAF_BYTES: u64 = 64;
/// Bytes each stored voxel takes in [`ScalarGrid::voxels`].
const VOXEL_BYTES: u128 = std::mem::size_of::<([i32; 3], f64)>() as u128;

/// One scalar grid as read from a file: every active voxel, tiles expanded to their voxels.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarGrid {
    pub name: String,
    /// `Tree_float_5_4_3` or `Tree_int32_5_4_3`.
    pub grid_type: String,
    pub transform: Transform,
    pub background: f64,
    /// Active voxels: index (x, y, z) and value; the leaves' voxels in tree order, then those of
    /// the active tiles.
    pub voxels: Vec<([i32; 3], f64)>,
}

/// The grids of a file: (name, grid type), in file order.
pub fn list_grids(path: &Path) -> Result<Vec<(String, String)>> {
    let (_, grids) = read_descriptors(path)?;
    Ok(grids.into_iter().map(|g| (g.name, g.grid_type)).collect())
}

/// Reads the grid `name`, or, without a name, the file's only float/int32 grid (or the one
/// named "labels" among several).
pub fn read_scalar_grid(path: &Path, name: Option<&str>) -> Result<ScalarGrid> {
    let (input, descriptor) = choose_grid(path, name)?;
    let bad = |m: String| Error::format(path, format!("grid '{}': {m}", descriptor.name));
    let is_int = match descriptor.grid_type.as_str() {
        "Tree_float_5_4_3" => false,
        "Tree_int32_5_4_3" => true,
        t if t.ends_with("_HalfFloat") => {
            return Err(bad("half-float grids cannot be read; re-save it as full float".into()));
        }
        t => {
            return Err(bad(format!(
                "type {t} cannot be read; only float and int32 grids (Tree_float_5_4_3, Tree_int32_5_4_3)"
            )));
        }
    };
    if !descriptor.parent.is_empty() {
        return Err(bad(format!(
            "an instance of grid '{}' (a shared tree), which cannot be read; re-save it without instancing",
            descriptor.parent
        )));
    }
    let limit = crate::limits::max_allocation_bytes()?;
    let mut reader = GridReader {
        path,
        name: &descriptor.name,
        input,
        compression: 0,
        is_int,
        limit,
        zip: flate2::Decompress::new(true),
        packed: Vec::new(),
        raw: Vec::new(),
        scratch: Vec::new(),
        leaves: Vec::new(),
        tiles: Vec::new(),
        voxels: 0,
    };
    let fail = |f: Fault| match f {
        Fault::Bad(m) => bad(m),
        Fault::Done(e) => e,
    };
    let (transform, background) = reader.read(&descriptor).map_err(fail)?;
    // Every voxel was counted against the limit on the way (`add_voxels`); this is the total.
    let count = reader.voxels;
    crate::limits::check_allocation(
        &format!("grid '{}': {count} active voxels (tiles expanded)", descriptor.name),
        path,
        count.saturating_mul(VOXEL_BYTES),
    )?;
    let mut voxels = Vec::with_capacity(count as usize);
    reader.read_leaf_buffers(&mut voxels).map_err(fail)?;
    for tile in &reader.tiles {
        let n = tile.size;
        for x in 0..n {
            for y in 0..n {
                for z in 0..n {
                    let p = [
                        tile.origin[0].wrapping_add(x),
                        tile.origin[1].wrapping_add(y),
                        tile.origin[2].wrapping_add(z),
                    ];
                    voxels.push((p, tile.value));
                }
            }
        }
    }
    Ok(ScalarGrid {
        name: descriptor.name.clone(),
        grid_type: descriptor.grid_type.clone(),
        transform,
        background,
        voxels,
    })
}

/// A label volume from a float or int32 grid: values rounded to uint8 labels, inactive voxels air.
///
/// The volume spans the active voxels' bounding box plus one voxel of air on every side (the thin
/// border of thesis §5.3). Index (x, y, z) is array (z, y, x) shifted by that box's corner, and
/// the volume's box starts at the corner's world position, world = index · voxel size +
/// translation, so a volume written with `to-vdb` (dense labels, background air) comes back
/// with the same box.
pub fn read_label_grid(path: &Path) -> Result<LabelGrid> {
    let grid = read_scalar_grid(path, None)?;
    let bad = |m: String| Error::format(path, format!("grid '{}': {m}", grid.name));
    if grid.voxels.is_empty() {
        return Err(bad("no active voxels".into()));
    }
    let voxel = grid.transform.voxel_size_xyz;
    if voxel.iter().any(|v| !v.is_finite() || *v <= 0.0) {
        return Err(bad(format!("voxel size {voxel:?} is not positive (flipped axes are not supported)")));
    }
    let mut lo = [i32::MAX; 3];
    let mut hi = [i32::MIN; 3];
    for (p, _) in &grid.voxels {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let lo = lo.map(|c| c as i64 - 1);
    let dims: [usize; 3] = std::array::from_fn(|a| (hi[a] as i64 + 1 - lo[a] + 1) as usize);
    let Some(total) = crate::limits::checked_product(dims.map(|d| d as u128)).filter(|&t| t <= 1 << 40) else {
        return Err(bad(format!("active box of {dims:?} voxels (x, y, z) is too large for a label volume")));
    };
    crate::limits::check_allocation(
        &format!("grid '{}': the active box of {dims:?} voxels (x, y, z) as dense labels", grid.name),
        path,
        total,
    )?;
    let total = total as usize;
    let shape = [dims[2], dims[1], dims[0]];
    let mut labels = vec![AIR; total];
    for &(p, v) in &grid.voxels {
        let label = v.round();
        if !(0.0..=255.0).contains(&label) {
            return Err(bad(format!("value {v} at index (x, y, z) = {p:?} is not a label 0–255")));
        }
        let [x, y, z] = std::array::from_fn(|a| (p[a] as i64 - lo[a]) as usize);
        labels[(z * shape[1] + y) * shape[2] + x] = label as u8;
    }
    let bbox_min_xyz = std::array::from_fn(|a| grid.transform.translation_xyz[a] + lo[a] as f64 * voxel[a]);
    Ok(LabelGrid { shape, labels, voxel_size_xyz: voxel, bbox_min_xyz })
}

/// A dense label grid read from an OpenVDB file: labels in C order (z, y, x), the grid's voxel size
/// and the world position (x, y, z) in mm of its first voxel's corner.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelGrid {
    pub shape: [usize; 3],
    pub labels: Vec<u8>,
    pub voxel_size_xyz: [f64; 3],
    pub bbox_min_xyz: [f64; 3],
}

/// A grid's entry in the file's table: names and the absolute positions of its parts.
struct Descriptor {
    name: String,
    grid_type: String,
    /// The grid whose tree this one shares (grid instancing); empty for most grids.
    parent: String,
    grid_pos: u64,
    end_pos: u64,
}

fn choose_grid(path: &Path, name: Option<&str>) -> Result<(Input, Descriptor)> {
    let (input, grids) = read_descriptors(path)?;
    let mut names: Vec<&String> = grids.iter().map(|g| &g.name).collect();
    names.sort();
    let position = if let Some(name) = name {
        grids
            .iter()
            .position(|g| g.name == name)
            .ok_or_else(|| Error::format(path, format!("no grid named '{name}'; the file has {names:?}")))?
    } else {
        let scalar: Vec<usize> = (0..grids.len())
            .filter(|&i| matches!(grids[i].grid_type.as_str(), "Tree_float_5_4_3" | "Tree_int32_5_4_3"))
            .collect();
        match scalar.as_slice() {
            [one] => *one,
            [] => {
                return Err(Error::format(
                    path,
                    format!("no float or int32 grid to read labels from; the file has {names:?}"),
                ));
            }
            _ => grids.iter().position(|g| g.name == "labels").ok_or_else(|| {
                Error::format(path, format!("several float/int32 grids {names:?}; name the label grid 'labels'"))
            })?,
        }
    };
    let mut grids = grids;
    Ok((input, grids.swap_remove(position)))
}

/// Reads the file header and the grid descriptors (each followed by a seek to the grid's end).
fn read_descriptors(path: &Path) -> Result<(Input, Vec<Descriptor>)> {
    let mut input = Input::open(path)?;
    let mut start = [0u8; 12];
    input.read(&mut start, "the header").map_err(|_| Error::format(path, "not an OpenVDB file (too short)"))?;
    if start[..8] != MAGIC {
        return Err(Error::format(path, "not an OpenVDB file (wrong magic number)"));
    }
    let version = u32::from_le_bytes([start[8], start[9], start[10], start[11]]);
    if version < MIN_FILE_VERSION {
        return Err(Error::format(
            path,
            format!(
                "file format {version} is older than {MIN_FILE_VERSION} (OpenVDB 3); re-save it with a newer OpenVDB"
            ),
        ));
    }
    let grids = descriptors(&mut input).map_err(|m| Error::format(path, m))?;
    Ok((input, grids))
}

fn descriptors(input: &mut Input) -> std::result::Result<Vec<Descriptor>, String> {
    input.skip(8, "the library version")?;
    let offsets = input.u8("the grid-offsets flag")?;
    input.skip(36, "the file's UUID")?;
    read_metadata(input, "the file's metadata")?;
    if offsets == 0 {
        return Err("written as a stream, without grid offsets; re-save it as a file".into());
    }
    let count = input.u32("the grid count")?;
    if count as u64 > input.left() / MIN_DESCRIPTOR_BYTES {
        return Err(format!("{count} grids cannot fit in the {} bytes left", input.left()));
    }
    let mut grids = Vec::with_capacity(count as usize);
    for i in 0..count {
        let what = format!("grid descriptor {i}");
        let name = input.string(&what)?;
        let grid_type = input.string(&what)?;
        let parent = input.string(&what)?;
        let [grid_pos, block_pos, end_pos] =
            [input.i64(&what)?, input.i64(&what)?, input.i64(&what)?].map(|p| u64::try_from(p).unwrap_or(u64::MAX));
        if !(input.pos <= grid_pos && grid_pos <= block_pos && block_pos <= end_pos && end_pos <= input.end) {
            return Err(format!(
                "grid '{name}': its positions (grid {grid_pos}, blocks {block_pos}, end {end_pos}) are not in order \
                 between byte {} and the file's end at {}",
                input.pos, input.end
            ));
        }
        grids.push(Descriptor { name, grid_type, parent, grid_pos, end_pos });
        input.seek_to(end_pos, &what)?;
    }
    Ok(grids)
}

/// Walks a metadata table; returns whether it holds a true `is_saved_as_half_float`.
fn read_metadata(input: &mut Input, what: &str) -> std::result::Result<bool, String> {
    let count = input.u32(what)?;
    if count as u64 > input.left() / MIN_METADATA_BYTES {
        return Err(format!("{what}: {count} entries cannot fit in the {} bytes left", input.left()));
    }
    let mut half = false;
    for _ in 0..count {
        let name = input.string(what)?;
        input.string(what)?; // the type name
        let size = input.u32(what)? as u64;
        if name == "is_saved_as_half_float" && size >= 1 {
            half = input.u8(what)? != 0;
            input.skip(size - 1, what)?;
        } else {
            input.skip(size, what)?;
        }
    }
    Ok(half)
}

/// Why a grid could not be read: a fault in the file (the caller names file and grid), or an
/// error already complete (the allocation limit).
enum Fault {
    Bad(String),
    Done(Error),
}

impl From<String> for Fault {
    fn from(m: String) -> Self {
        Fault::Bad(m)
    }
}

impl Fault {
    fn within(self, node: impl FnOnce() -> String) -> Self {
        match self {
            Fault::Bad(m) => Fault::Bad(format!("{}: {m}", node())),
            done => done,
        }
    }
}

type Walk<T> = std::result::Result<T, Fault>;

/// An active tile: its first voxel, its edge in voxels (128 or 8) and its value.
struct Tile {
    origin: [i32; 3],
    size: i32,
    value: f64,
}

/// A leaf as the topology gives it: origin and active mask (the copy before its values is
/// passed over, as OpenVDB does when it reads a file).
struct LeafTopology {
    origin: [i32; 3],
    mask: [u64; 8],
}

/// One grid being read: the file, its compression, the decoders' buffers (reused from node to
/// node) and what the topology gave.
struct GridReader<'a> {
    path: &'a Path,
    name: &'a str,
    input: Input,
    compression: u32,
    is_int: bool,
    /// The allocation limit, in bytes, that the active voxels are counted against.
    limit: u64,
    zip: flate2::Decompress,
    /// A block as stored, its decoded values, and Blosc's unshuffle buffer.
    packed: Vec<u8>,
    raw: Vec<u8>,
    scratch: Vec<u8>,
    leaves: Vec<LeafTopology>,
    tiles: Vec<Tile>,
    /// Active voxels so far, tiles expanded.
    voxels: u128,
}

impl GridReader<'_> {
    /// Reads the grid's header and topology: returns its transform and background.
    fn read(&mut self, d: &Descriptor) -> Walk<(Transform, f64)> {
        self.input.seek_to(d.grid_pos, "the grid")?;
        // From here on, counts are checked against the bytes of this grid.
        self.input.end = d.end_pos;
        let input = &mut self.input;
        let compression = input.u32("the compression flags")?;
        if compression & !(COMPRESS_ZIP | COMPRESS_ACTIVE_MASK | COMPRESS_BLOSC) != 0 {
            return Err(format!("unknown compression flags {compression:#x}").into());
        }
        self.compression = compression;
        if read_metadata(input, "the grid's metadata")? {
            return Err("saved as half float, which cannot be read; re-save it as full float".to_string().into());
        }
        let transform = read_transform(input)?;
        let buffers = input.u32("the buffer count")?;
        if buffers != 1 {
            return Err(format!("{buffers} value buffers per leaf; only 1 is supported").into());
        }
        let background = value(self.is_int, input.u32("the background")?);
        let tiles = input.u32("the root's tile count")?;
        let children = input.u32("the root's child count")?;
        if tiles as u64 > input.left() / MIN_ROOT_TILE_BYTES {
            return Err(format!("the root's {tiles} tiles cannot fit in the {} bytes left", input.left()).into());
        }
        for _ in 0..tiles {
            input.skip(12 + 4, "a root tile")?;
            if input.u8("a root tile")? != 0 {
                return Err("active root tiles (4096³-voxel regions) are not supported".to_string().into());
            }
        }
        if children as u64 > input.left() / MIN_NODE5_BYTES {
            return Err(format!("the root's {children} children cannot fit in the {} bytes left", input.left()).into());
        }
        let mut previous: Option<[i32; 3]> = None;
        for _ in 0..children {
            let input = &mut self.input;
            let origin = [input.i32("a root child")?, input.i32("a root child")?, input.i32("a root child")?];
            if origin.iter().any(|c| c & 4095 != 0) {
                return Err(format!("a root child at {origin:?} is not on the 4096-voxel grid").into());
            }
            if let Some(p) = previous.filter(|p| *p >= origin) {
                return Err(format!("root children out of order: {origin:?} after {p:?}").into());
            }
            previous = Some(origin);
            self.read_internal(origin, 5).map_err(|f| f.within(|| format!("the 32³ node at {origin:?}")))?;
        }
        Ok((transform, background))
    }

    fn value(&self, bits: u32) -> f64 {
        value(self.is_int, bits)
    }

    /// Counts `n` more active voxels against the allocation limit.
    fn add_voxels(&mut self, n: u128) -> Walk<()> {
        self.voxels = self.voxels.saturating_add(n);
        let bytes = self.voxels.saturating_mul(VOXEL_BYTES);
        if bytes > self.limit as u128 {
            let what = format!("grid '{}': {} or more active voxels (tiles expanded)", self.name, self.voxels);
            crate::limits::check_allocation(&what, self.path, bytes).map_err(Fault::Done)?;
        }
        Ok(())
    }

    /// An internal node of 2^log2 slots per axis (5 or 4) at `origin`, and its children.
    fn read_internal(&mut self, origin: [i32; 3], log2: u32) -> Walk<()> {
        let slots = 1usize << (3 * log2);
        // log2 of a child's edge in voxels: 16³ nodes (128) under 32³, leaves (8) under 16³.
        let child_log2 = if log2 == 5 { 7 } else { 3 };
        let mut child_mask = vec![0u64; slots / 64];
        let mut value_mask = vec![0u64; slots / 64];
        self.input.words(&mut child_mask, "the child mask")?;
        self.input.words(&mut value_mask, "the value mask")?;
        let full = self.read_values(&value_mask, slots)?;
        let slot_origin = |n: usize| {
            let d = (1usize << log2) - 1;
            let local = [(n >> (2 * log2)) & d, (n >> log2) & d, n & d];
            std::array::from_fn(|a| origin[a].wrapping_add((local[a] << child_log2) as i32))
        };
        let mut tiles = 0u128;
        for (k, n) in on_bits(&value_mask).enumerate() {
            if child_mask[n / 64] >> (n % 64) & 1 == 1 {
                continue; // a child's slot: its value bit means nothing
            }
            let bits = self.raw_value(if full { n } else { k });
            let value = self.value(bits);
            self.tiles.push(Tile { origin: slot_origin(n), size: 1 << child_log2, value });
            tiles += 1;
        }
        self.add_voxels(tiles << (3 * child_log2))?;
        let children = count_on(&child_mask);
        let min = if log2 == 5 { MIN_NODE4_BYTES } else { MIN_LEAF_BYTES };
        if children.saturating_mul(min) > self.input.left() {
            return Err(format!("{children} children cannot fit in the {} bytes left", self.input.left()).into());
        }
        for n in on_bits(&child_mask) {
            let o = slot_origin(n);
            if log2 == 5 {
                self.read_internal(o, 4).map_err(|f| f.within(|| format!("the 16³ node at {o:?}")))?;
            } else {
                let mut mask = [0u64; 8];
                self.input.words(&mut mask, "a leaf's mask").map_err(|m| format!("the leaf at {o:?}: {m}"))?;
                self.add_voxels(count_on(&mask) as u128)?;
                self.leaves.push(LeafTopology { origin: o, mask });
            }
        }
        Ok(())
    }

    /// The leaves' values, in topology order: appends their active voxels to `out`.
    fn read_leaf_buffers(&mut self, out: &mut Vec<([i32; 3], f64)>) -> Walk<()> {
        let leaves = std::mem::take(&mut self.leaves);
        for leaf in &leaves {
            let o = leaf.origin;
            let within = |f: Fault| f.within(|| format!("the leaf at {o:?}"));
            self.input.skip(64, "a leaf's mask").map_err(|m| within(m.into()))?;
            let full = self.read_values(&leaf.mask, 512).map_err(within)?;
            for (k, n) in on_bits(&leaf.mask).enumerate() {
                let value = self.value(self.raw_value(if full { n } else { k }));
                let p = [
                    o[0].wrapping_add((n >> 6) as i32),
                    o[1].wrapping_add((n >> 3 & 7) as i32),
                    o[2].wrapping_add((n & 7) as i32),
                ];
                out.push((p, value));
            }
        }
        Ok(())
    }

    /// Value `i` of the block last read (4 little-endian bytes).
    fn raw_value(&self, i: usize) -> u32 {
        let b = &self.raw[4 * i..4 * i + 4];
        u32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }

    /// One node's values (`readCompressedValues`): the compression code, the inactive values
    /// and selection mask it announces (passed over), then all `slots` values or, with
    /// active-mask compression, only the active ones, into `raw`. Returns whether all were stored
    /// (value i at slot i) rather than the active ones only (the k-th active value at k).
    fn read_values(&mut self, mask: &[u64], slots: usize) -> Walk<bool> {
        let input = &mut self.input;
        let code = input.u8("a compression code")?;
        if code > NO_MASK_AND_ALL_VALS {
            return Err(format!("unknown per-node compression code {code} (0–6 are defined)").into());
        }
        // NO_MASK_AND_ONE_INACTIVE_VAL, MASK_AND_ONE_INACTIVE_VAL: one inactive value;
        // MASK_AND_TWO_INACTIVE_VALS: two; the MASK_AND_* codes then a selection mask.
        let inactive_values = match code {
            2 | 4 => 1,
            5 => 2,
            _ => 0,
        };
        input.skip(4 * inactive_values, "the inactive values")?;
        if matches!(code, 3..=5) {
            input.skip(slots as u64 / 8, "the selection mask")?;
        }
        let masked = self.compression & COMPRESS_ACTIVE_MASK != 0 && code != NO_MASK_AND_ALL_VALS;
        let count = if masked { count_on(mask) as usize } else { slots };
        let bytes = 4 * count;
        self.raw.clear();
        self.raw.resize(bytes, 0);
        if self.compression & (COMPRESS_BLOSC | COMPRESS_ZIP) == 0 {
            input.read(&mut self.raw, "the values")?;
            return Ok(count == slots);
        }
        let blosc = self.compression & COMPRESS_BLOSC != 0;
        let kind = if blosc { "Blosc" } else { "zip" };
        let size = input.i64("a compressed block's size")?;
        if size <= 0 {
            if size.unsigned_abs() != bytes as u64 {
                return Err(format!("a {kind} block stores {} bytes raw, {bytes} expected", size.unsigned_abs()).into());
            }
            input.read(&mut self.raw, "the values")?;
            return Ok(count == slots);
        }
        // Neither codec makes data much larger (OpenVDB stores what does not shrink raw).
        let bound = 2 * bytes as u64 + 1024;
        if size as u64 > bound {
            return Err(
                format!("a {kind} block of {size} bytes for {bytes} bytes of values (more than {bound})").into()
            );
        }
        input.need(size as u64, "a compressed block")?;
        self.packed.clear();
        self.packed.resize(size as usize, 0);
        input.read(&mut self.packed, "a compressed block")?;
        if blosc {
            codec::blosc(&mut self.zip, &self.packed, &mut self.raw, &mut self.scratch)?;
        } else {
            codec::inflate(&mut self.zip, &self.packed, &mut self.raw)?;
        }
        Ok(count == slots)
    }
}

/// A value's 4 bytes as an int32 or a float.
fn value(is_int: bool, bits: u32) -> f64 {
    if is_int { bits as i32 as f64 } else { f32::from_bits(bits) as f64 }
}

/// The positions of the set bits of a mask, in order.
fn on_bits(mask: &[u64]) -> impl Iterator<Item = usize> + '_ {
    mask.iter().enumerate().flat_map(|(w, &word)| {
        let mut rest = word;
        std::iter::from_fn(move || {
            (rest != 0).then(|| {
                let b = rest.trailing_zeros() as usize;
                rest &= rest - 1;
                w * 64 + b
            })
        })
    })
}

fn count_on(mask: &[u64]) -> u64 {
    mask.iter().map(|w| w.count_ones() as u64).sum()
}

/// The grid's transform: voxel size and translation of the axis-aligned maps.
fn read_transform(input: &mut Input) -> Walk<Transform> {
    let map = input.string("the transform")?;
    let mut vec3 = || -> std::result::Result<[f64; 3], String> {
        Ok([input.f64("the transform")?, input.f64("the transform")?, input.f64("the transform")?])
    };
    let (translation, scale) = match map.as_str() {
        "ScaleMap" | "UniformScaleMap" => {
            let scale = vec3()?;
            for _ in 0..4 {
                vec3()?; // voxel size and the derived inverses
            }
            ([0.0; 3], scale)
        }
        "ScaleTranslateMap" | "UniformScaleTranslateMap" => {
            let translation = vec3()?;
            let scale = vec3()?;
            for _ in 0..4 {
                vec3()?;
            }
            (translation, scale)
        }
        "TranslationMap" => (vec3()?, [1.0; 3]),
        other => {
            return Err(format!(
                "transform {other} is not supported: only scale and translation maps (axis-aligned voxels)"
            )
            .into());
        }
    };
    Ok(Transform { voxel_size_xyz: scale, translation_xyz: translation })
}

/// The file, read forward through a buffer, with its position and the end that counts are
/// checked against (the file's, then the grid's).
struct Input {
    r: BufReader<File>,
    pos: u64,
    end: u64,
}

type Io<T> = std::result::Result<T, String>;

impl Input {
    fn open(path: &Path) -> Result<Input> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let end = file.metadata().map_err(|e| Error::io(path, e))?.len();
        Ok(Input { r: BufReader::with_capacity(1 << 16, file), pos: 0, end })
    }

    fn left(&self) -> u64 {
        self.end.saturating_sub(self.pos)
    }

    fn need(&self, n: u64, what: &str) -> Io<()> {
        if n > self.left() {
            return Err(format!(
                "truncated: {what} needs {n} bytes at byte {}, only {} are left",
                self.pos,
                self.left()
            ));
        }
        Ok(())
    }

    fn read(&mut self, buf: &mut [u8], what: &str) -> Io<()> {
        self.need(buf.len() as u64, what)?;
        self.r.read_exact(buf).map_err(|e| format!("{what}: read error at byte {}: {e}", self.pos))?;
        self.pos += buf.len() as u64;
        Ok(())
    }

    fn skip(&mut self, n: u64, what: &str) -> Io<()> {
        self.need(n, what)?;
        let d = i64::try_from(n).map_err(|_| format!("{what}: {n} bytes to skip"))?;
        self.r.seek_relative(d).map_err(|e| format!("{what}: seek error at byte {}: {e}", self.pos))?;
        self.pos += n;
        Ok(())
    }

    fn seek_to(&mut self, to: u64, what: &str) -> Io<()> {
        if to > self.end {
            return Err(format!("{what} starts at byte {to}, past the end at {}", self.end));
        }
        self.r.seek(SeekFrom::Start(to)).map_err(|e| format!("{what}: seek error at byte {to}: {e}"))?;
        self.pos = to;
        Ok(())
    }

    fn array<const N: usize>(&mut self, what: &str) -> Io<[u8; N]> {
        let mut b = [0u8; N];
        self.read(&mut b, what)?;
        Ok(b)
    }

    fn u8(&mut self, what: &str) -> Io<u8> {
        Ok(self.array::<1>(what)?[0])
    }

    fn u32(&mut self, what: &str) -> Io<u32> {
        self.array(what).map(u32::from_le_bytes)
    }

    fn i32(&mut self, what: &str) -> Io<i32> {
        self.array(what).map(i32::from_le_bytes)
    }

    fn i64(&mut self, what: &str) -> Io<i64> {
        self.array(what).map(i64::from_le_bytes)
    }

    fn f64(&mut self, what: &str) -> Io<f64> {
        self.array(what).map(f64::from_le_bytes)
    }

    /// A mask: `out.len()` little-endian u64 words.
    fn words(&mut self, out: &mut [u64], what: &str) -> Io<()> {
        let mut bytes = [0u8; 4096];
        let n = out.len() * 8;
        if n > bytes.len() {
            return Err(format!("{what}: a mask of {n} bytes"));
        }
        self.read(&mut bytes[..n], what)?;
        for (w, b) in out.iter_mut().zip(bytes.chunks_exact(8)) {
            *w = u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]);
        }
        Ok(())
    }

    /// A u32 length and that many bytes (lossy UTF-8).
    fn string(&mut self, what: &str) -> Io<String> {
        let len = self.u32(what)?;
        if len > MAX_STRING {
            return Err(format!("{what}: implausible string length {len}"));
        }
        let mut b = vec![0u8; 0];
        self.need(len as u64, what)?;
        b.resize(len as usize, 0);
        self.read(&mut b, what)?;
        Ok(String::from_utf8_lossy(&b).into_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vdb::{Compression, GridBuilder, write_grids};

    fn sorted(mut v: Vec<([i32; 3], f64)>) -> Vec<([i32; 3], f64)> {
        v.sort_by_key(|a| a.0);
        v
    }

    /// Voxels in several root children, 32³ and 16³ nodes (negative coordinates too).
    fn scattered() -> Vec<[i32; 3]> {
        let mut out = Vec::new();
        for i in 0..300i32 {
            out.push([i * 37 % 211 - 100, i * 13 % 97, i * 7 % 61 - 30]);
        }
        out.extend([[5000, -7000, 12], [-4097, 4096, 4095], [0, 0, 0]]);
        out.sort();
        out.dedup();
        out
    }

    #[test]
    fn float_and_int32_grids_of_our_writer_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let transform = Transform { voxel_size_xyz: [0.042, 0.084, 0.027], translation_xyz: [1.5, -2.0, 0.25] };
        for compression in [Compression::Zip, Compression::None] {
            let mut floats = GridBuilder::<f32>::new(-1.0);
            let mut ints = GridBuilder::<i32>::new(5);
            let mut want_f = Vec::new();
            let mut want_i = Vec::new();
            for (k, &p) in scattered().iter().enumerate() {
                let f = (k as f32 * 0.37).sin();
                floats.set(p, f);
                want_f.push((p, f as f64));
                let i = (k as i32 * 7919) % 1000 - 500;
                ints.set(p, i);
                want_i.push((p, i as f64));
            }
            let fpath = dir.path().join(format!("f-{compression}.vdb"));
            write_grids(&fpath, &[floats.build("density", transform)], compression).unwrap();
            let ipath = dir.path().join(format!("i-{compression}.vdb"));
            write_grids(&ipath, &[ints.build("labels", transform)], compression).unwrap();
            let g = read_scalar_grid(&fpath, None).unwrap();
            assert_eq!((g.name.as_str(), g.grid_type.as_str()), ("density", "Tree_float_5_4_3"));
            assert_eq!((g.transform, g.background), (transform, -1.0));
            assert_eq!(sorted(g.voxels), sorted(want_f.clone()));
            let g = read_scalar_grid(&ipath, Some("labels")).unwrap();
            assert_eq!((g.grid_type.as_str(), g.background), ("Tree_int32_5_4_3", 5.0));
            assert_eq!(sorted(g.voxels), sorted(want_i.clone()));
            assert_eq!(list_grids(&ipath).unwrap(), vec![("labels".into(), "Tree_int32_5_4_3".into())]);
        }
    }

    /// A hand-made file of one float grid: a root tile (inactive) and one root child at the
    /// origin whose 32³ node has an active 128³ tile (slot 1: z 128..256) and a 16³ child (slot
    /// 0) with an active 8³ tile (slot 1: z 8..16) and one leaf (slot 0) of 3 active voxels.
    /// `codes` are the per-node compression codes of the 32³ node, the 16³ node and the leaf.
    struct Hand {
        bytes: Vec<u8>,
        /// Where the root's child count and the leaf's block size (with zip or Blosc) are.
        root_children_at: usize,
        leaf_size_at: Option<usize>,
    }

    const LEAF: [([i32; 3], f32); 3] = [([0, 0, 0], 1.0), ([1, 2, 3], 2.0), ([7, 7, 7], 3.0)];

    fn put_u32(b: &mut Vec<u8>, v: u32) {
        b.extend(v.to_le_bytes());
    }

    fn put_str(b: &mut Vec<u8>, s: &str) {
        put_u32(b, s.len() as u32);
        b.extend(s.as_bytes());
    }

    fn put_mask(b: &mut Vec<u8>, slots: usize, on: &[usize]) {
        let mut words = vec![0u64; slots / 64];
        for &n in on {
            words[n / 64] |= 1 << (n % 64);
        }
        for w in words {
            b.extend(w.to_le_bytes());
        }
    }

    /// One value block: `values` holds every slot; `active` the value mask's slots.
    fn put_block(b: &mut Vec<u8>, compression: u32, code: u8, values: &[f32], active: &[usize]) -> usize {
        b.push(code);
        match code {
            2 | 4 => b.extend(7.0f32.to_le_bytes()),
            5 => {
                b.extend(7.0f32.to_le_bytes());
                b.extend(8.0f32.to_le_bytes());
            }
            _ => {}
        }
        if matches!(code, 3..=5) {
            put_mask(b, values.len(), &[]);
        }
        let stored: Vec<f32> = if compression & COMPRESS_ACTIVE_MASK != 0 && code != 6 {
            active.iter().map(|&n| values[n]).collect()
        } else {
            values.to_vec()
        };
        let raw: Vec<u8> = stored.iter().flat_map(|v| v.to_le_bytes()).collect();
        let size_at = b.len();
        if compression & COMPRESS_BLOSC != 0 {
            // A stored ("memcpyed") Blosc chunk.
            let mut chunk = vec![2, 1, 0x02, 4];
            for v in [raw.len(), raw.len(), 16 + raw.len()] {
                chunk.extend((v as u32).to_le_bytes());
            }
            chunk.extend(&raw);
            b.extend((chunk.len() as i64).to_le_bytes());
            b.extend(chunk);
        } else if compression & COMPRESS_ZIP != 0 {
            use std::io::Write;
            let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(6));
            e.write_all(&raw).unwrap();
            let z = e.finish().unwrap();
            b.extend((z.len() as i64).to_le_bytes());
            b.extend(z);
        } else {
            b.extend(raw);
        }
        size_at
    }

    fn hand_file(compression: u32, codes: [u8; 3]) -> Hand {
        let mut b = Vec::new();
        b.extend(MAGIC);
        put_u32(&mut b, 224);
        put_u32(&mut b, 10);
        put_u32(&mut b, 0);
        b.push(1);
        b.extend([b'0'; 36]);
        put_u32(&mut b, 0); // file metadata
        put_u32(&mut b, 1); // grids
        put_str(&mut b, "labels");
        put_str(&mut b, "Tree_float_5_4_3");
        put_str(&mut b, "");
        let positions_at = b.len();
        b.extend([0u8; 24]);
        let grid_pos = b.len();
        put_u32(&mut b, compression);
        put_u32(&mut b, 1); // one metadata entry, passed over
        put_str(&mut b, "class");
        put_str(&mut b, "string");
        put_str(&mut b, "unknown");
        put_str(&mut b, "UniformScaleTranslateMap");
        for row in [[1.0, -2.0, 0.5], [0.05; 3], [0.05; 3], [20.0; 3], [400.0; 3], [10.0; 3]] {
            for v in row {
                b.extend(f64::to_le_bytes(v));
            }
        }
        put_u32(&mut b, 1); // buffers
        b.extend(0.0f32.to_le_bytes()); // background
        put_u32(&mut b, 1); // root tiles
        let root_children_at = b.len();
        put_u32(&mut b, 1); // root children
        for c in [4096i32, 0, 0] {
            b.extend(c.to_le_bytes());
        }
        b.extend(9.0f32.to_le_bytes());
        b.push(0); // inactive
        b.extend([0u8; 12]); // the child at the origin
        let mut values5 = vec![0.0f32; 32768];
        values5[1] = 4.0;
        put_mask(&mut b, 32768, &[0]);
        put_mask(&mut b, 32768, &[1]);
        put_block(&mut b, compression, codes[0], &values5, &[1]);
        let mut values4 = vec![0.0f32; 4096];
        values4[1] = 5.0;
        put_mask(&mut b, 4096, &[0]);
        put_mask(&mut b, 4096, &[1]);
        put_block(&mut b, compression, codes[1], &values4, &[1]);
        let offset = |p: [i32; 3]| (p[0] << 6 | p[1] << 3 | p[2]) as usize;
        let on: Vec<usize> = LEAF.iter().map(|(p, _)| offset(*p)).collect();
        put_mask(&mut b, 512, &on);
        let block_pos = b.len();
        put_mask(&mut b, 512, &on);
        let mut leaf = vec![0.0f32; 512];
        for (p, v) in LEAF {
            leaf[offset(p)] = v;
        }
        let size_at = put_block(&mut b, compression, codes[2], &leaf, &on);
        let end = b.len();
        for (i, p) in [grid_pos, block_pos, end].into_iter().enumerate() {
            b[positions_at + 8 * i..positions_at + 8 * i + 8].copy_from_slice(&(p as i64).to_le_bytes());
        }
        let compressed = compression & (COMPRESS_ZIP | COMPRESS_BLOSC) != 0;
        Hand { bytes: b, root_children_at, leaf_size_at: compressed.then_some(size_at) }
    }

    #[test]
    fn tiles_compression_codes_and_mask_compression_of_hand_made_files() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hand.vdb");
        for compression in [0, 1, 2, 3, 4, 6] {
            for code in 0..=6u8 {
                let hand = hand_file(compression, [code, (code + 3) % 7, (code + 5) % 7]);
                std::fs::write(&path, &hand.bytes).unwrap();
                let g = read_scalar_grid(&path, None).unwrap_or_else(|e| panic!("{compression} {code}: {e}"));
                assert_eq!(g.transform, Transform { voxel_size_xyz: [0.05; 3], translation_xyz: [1.0, -2.0, 0.5] });
                assert_eq!(g.voxels.len(), 3 + 512 + 128 * 128 * 128, "compression {compression}, code {code}");
                // The leaf first, in tree order, then the 128³ tile (found first) and the 8³ one.
                let leaf: Vec<([i32; 3], f64)> = LEAF.iter().map(|&(p, v)| (p, v as f64)).collect();
                assert_eq!(g.voxels[..3], leaf[..]);
                assert_eq!(g.voxels[3], ([0, 0, 128], 4.0));
                assert_eq!(*g.voxels.last().unwrap(), ([7, 7, 15], 5.0));
                assert!(g.voxels[3..3 + (1 << 21)].iter().all(|(p, v)| *v == 4.0 && (128..256).contains(&p[2])));
            }
        }
    }

    fn expect_error(path: &Path, bytes: &[u8], needle: &str) {
        std::fs::write(path, bytes).unwrap();
        let e = read_scalar_grid(path, None).unwrap_err().to_string();
        assert!(e.contains(&path.display().to_string()) && e.contains(needle), "want {needle:?}: {e}");
    }

    #[test]
    fn mutated_files_give_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.vdb");
        for compression in [COMPRESS_ZIP, COMPRESS_BLOSC | COMPRESS_ACTIVE_MASK] {
            let hand = hand_file(compression, [6, 6, 6]);
            // A huge compressed size, one that overruns the file, a negative (stored) size.
            let at = hand.leaf_size_at.unwrap();
            for (size, needle) in [(1i64 << 40, "more than"), (4000, "truncated"), (-1 << 40, "raw")] {
                let mut m = hand.bytes.clone();
                m[at..at + 8].copy_from_slice(&size.to_le_bytes());
                expect_error(&path, &m, needle);
            }
            // Corrupt compressed data.
            let mut m = hand.bytes.clone();
            for b in &mut m[at + 8..at + 20] {
                *b ^= 0x5a;
            }
            expect_error(&path, &m, "grid 'labels'");
            // A huge root child count, and no children past the first.
            let at = hand.root_children_at;
            let mut m = hand.bytes.clone();
            m[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            expect_error(&path, &m, "children cannot fit");
            m[at..at + 4].copy_from_slice(&2u32.to_le_bytes());
            expect_error(&path, &m, "grid 'labels'");
            // Every truncation.
            for len in (0..hand.bytes.len()).step_by(97) {
                std::fs::write(&path, &hand.bytes[..len]).unwrap();
                let e = read_scalar_grid(&path, None).unwrap_err().to_string();
                assert!(e.contains(&path.display().to_string()), "{len}: {e}");
            }
        }
        // Our writer's file: a huge grid count, a huge metadata count, an unknown compression code.
        let mut builder = GridBuilder::<f32>::new(0.0);
        builder.set([1, 2, 3], 1.0);
        let good = dir.path().join("good.vdb");
        write_grids(&good, &[builder.build("labels", Transform::scale([0.1; 3]).unwrap())], Compression::Zip).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let grids_at = 8 + 4 + 8 + 1 + 36 + 4;
        let mut m = bytes.clone();
        m[grids_at..grids_at + 4].copy_from_slice(&0x7FFF_FFFFu32.to_le_bytes());
        expect_error(&path, &m, "grids cannot fit");
        let grid_pos = grids_at + 4 + 4 + 6 + 4 + 16 + 4 + 24;
        let mut m = bytes.clone();
        m[grid_pos + 4..grid_pos + 8].copy_from_slice(&u32::MAX.to_le_bytes());
        expect_error(&path, &m, "entries cannot fit");
        let mut m = bytes.clone();
        m[grid_pos..grid_pos + 4].copy_from_slice(&0x10u32.to_le_bytes());
        expect_error(&path, &m, "unknown compression flags");
        // An active 128³ tile set in every slot of a 32³ node is counted against the limit
        // before anything is stored.
        let hand = hand_file(0, [6, 6, 6]);
        let mask_at = hand.root_children_at + 4 + 17 + 12 + 4096;
        let mut m = hand.bytes.clone();
        for b in &mut m[mask_at + 1..mask_at + 4096] {
            *b = 0xff;
        }
        expect_error(&path, &m, "allocation limit");
    }
}
