//! Reading float and int32 grids through vdb-rs 0.6, and a label grid into a dense [`LabelGrid`].
//!
//! vdb-rs 0.6.0 reads the tree, but it panics on any map but `ScaleTranslateMap` and
//! `UniformScaleMap` (an anisotropic `ScaleMap`, the common case for printer voxels, included),
//! ignores the background and root tiles, reads 4-byte root values only (so Vec3 and double grids
//! come back empty), aborts on half-float grids and does not check the value type it is asked
//! for. So this module first walks the chosen grid's header itself: it checks the type, reads
//! the transform and background, refuses active root tiles, and then hands vdb-rs a view of the
//! file in which the transform is re-encoded as the equivalent `ScaleTranslateMap`
//! ([`Spliced`]); vdb-rs reads the nodes and leaves. Panics inside vdb-rs become errors.

use super::Transform;
use crate::materials::AIR;
use crate::{Error, Result};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;
use vdb_rs::{GridDescriptor, VdbReader};

const MAGIC: [u8; 8] = [0x20, 0x42, 0x44, 0x56, 0, 0, 0, 0];
/// OpenVDB 3.0's format (node-mask compression, per-grid compression flags); vdb-rs needs it.
const MIN_FILE_VERSION: u32 = 222;

/// One scalar grid as read from a file: every active voxel, tiles expanded to their voxels.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarGrid {
    pub name: String,
    /// `Tree_float_5_4_3` or `Tree_int32_5_4_3`.
    pub grid_type: String,
    pub transform: Transform,
    pub background: f64,
    /// Active voxels: index (x, y, z) and value, in vdb-rs's (tree) order.
    pub voxels: Vec<([i32; 3], f64)>,
}

/// The grids of a file: (name, grid type), in file order.
pub fn list_grids(path: &Path) -> Result<Vec<(String, String)>> {
    let reader = open_vdb(path, None)?;
    let mut grids: Vec<&GridDescriptor> = reader.grid_descriptors.values().collect();
    grids.sort_by_key(|g| g.grid_pos);
    Ok(grids.iter().map(|g| (g.name.clone(), g.grid_type.clone())).collect())
}

/// Reads the grid `name`, or, without a name, the file's only float/int32 grid (or the one
/// named "labels" among several).
pub fn read_scalar_grid(path: &Path, name: Option<&str>) -> Result<ScalarGrid> {
    let descriptor = choose_grid(path, name)?;
    let bad = |m: String| Error::format(path, format!("grid '{}': {m}", descriptor.name));
    let is_int = match descriptor.grid_type.as_str() {
        "Tree_float_5_4_3" => false,
        "Tree_int32_5_4_3" => true,
        t if t.ends_with("_HalfFloat") => {
            return Err(bad("half-float grids cannot be read (vdb-rs 0.6 aborts on them); re-save it as float".into()));
        }
        t => {
            return Err(bad(format!(
                "type {t} cannot be read; only float and int32 grids (Tree_float_5_4_3, Tree_int32_5_4_3)"
            )));
        }
    };
    if descriptor.meta_data.is_half_float() {
        return Err(bad("saved as half float, which vdb-rs 0.6 cannot read; re-save it as full float".into()));
    }
    let header = read_grid_header(path, &descriptor, is_int).map_err(|e| match e {
        HeaderError::Io(e) => {
            Error::format(path, format!("grid '{}': truncated or unreadable header: {e}", descriptor.name))
        }
        HeaderError::Bad(m) => bad(m),
    })?;
    let splice = Some((header.map_start, header.map_end, header.canonical_map.clone()));
    let mut reader = open_vdb(path, splice)?;
    let what = format!("vdb-rs could not read grid '{}'", descriptor.name);
    let mut voxels = Vec::new();
    if is_int {
        let grid = catch(path, &what, || reader.read_grid::<i32>(&descriptor.name))?;
        let items: Vec<_> = grid.iter().map(|(p, v, l)| ([p.x, p.y, p.z], v as f64, l.scale())).collect();
        expand(path, &descriptor.name, items, &mut voxels)?;
    } else {
        let grid = catch(path, &what, || reader.read_grid::<f32>(&descriptor.name))?;
        let items: Vec<_> = grid.iter().map(|(p, v, l)| ([p.x, p.y, p.z], v as f64, l.scale())).collect();
        expand(path, &descriptor.name, items, &mut voxels)?;
    }
    Ok(ScalarGrid {
        name: descriptor.name.clone(),
        grid_type: descriptor.grid_type.clone(),
        transform: header.transform,
        background: header.background,
        voxels,
    })
}

/// Voxels of leaves, and of active tiles (vdb-rs reports a tile once, at its origin, with its size).
///
/// The voxels the tiles expand to are counted (checked arithmetic) and held to
/// [`crate::limits::check_allocation`] before any is stored.
fn expand(path: &Path, grid: &str, items: Vec<([f32; 3], f64, f32)>, out: &mut Vec<([i32; 3], f64)>) -> Result<()> {
    let mut count: u128 = 0;
    for (p, _, scale) in &items {
        if !(scale.is_finite() && *scale >= 1.0 && *scale <= 4096.0) || p.iter().any(|c| !c.is_finite()) {
            return Err(Error::format(
                path,
                format!("grid '{grid}': a node at {p:?} has an impossible size {scale} (not a readable OpenVDB file)"),
            ));
        }
        count = count.saturating_add((*scale as u128).pow(3));
    }
    let bytes = count.saturating_mul(std::mem::size_of::<([i32; 3], f64)>() as u128);
    crate::limits::check_allocation(&format!("grid '{grid}': {count} active voxels (tiles expanded)"), path, bytes)?;
    out.reserve(count as usize);
    for (p, v, scale) in items {
        let o = p.map(|c| c as i32);
        let n = scale as i32;
        for x in 0..n {
            for y in 0..n {
                for z in 0..n {
                    out.push(([o[0].saturating_add(x), o[1].saturating_add(y), o[2].saturating_add(z)], v));
                }
            }
        }
    }
    Ok(())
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

fn choose_grid(path: &Path, name: Option<&str>) -> Result<GridDescriptor> {
    let reader = open_vdb(path, None)?;
    let grids = &reader.grid_descriptors;
    let mut names: Vec<&String> = grids.keys().collect();
    names.sort();
    if let Some(name) = name {
        return grids
            .get(name)
            .cloned()
            .ok_or_else(|| Error::format(path, format!("no grid named '{name}'; the file has {names:?}")));
    }
    let scalar: Vec<&GridDescriptor> =
        grids.values().filter(|g| matches!(g.grid_type.as_str(), "Tree_float_5_4_3" | "Tree_int32_5_4_3")).collect();
    match scalar.as_slice() {
        [one] => Ok((*one).clone()),
        [] => Err(Error::format(path, format!("no float or int32 grid to read labels from; the file has {names:?}"))),
        _ => grids.get("labels").cloned().ok_or_else(|| {
            Error::format(path, format!("several float/int32 grids {names:?}; name the label grid 'labels'"))
        }),
    }
}

/// Opens a file with vdb-rs after checking the magic number and version (vdb-rs's own check is
/// inverted and it panics on old versions).
fn open_vdb(path: &Path, splice: Option<(u64, u64, Vec<u8>)>) -> Result<VdbReader<Spliced<BufReader<File>>>> {
    let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut start = [0u8; 12];
    file.read_exact(&mut start).map_err(|_| Error::format(path, "not an OpenVDB file (too short)"))?;
    if start[..8] != MAGIC {
        return Err(Error::format(path, "not an OpenVDB file (wrong magic number)"));
    }
    let version = u32::from_le_bytes(start[8..12].try_into().unwrap());
    if version < MIN_FILE_VERSION {
        return Err(Error::format(
            path,
            format!(
                "file format {version} is older than {MIN_FILE_VERSION} (OpenVDB 3); re-save it with a newer OpenVDB"
            ),
        ));
    }
    file.rewind().map_err(|e| Error::io(path, e))?;
    let (start, end, replacement) = splice.unwrap_or((u64::MAX, u64::MAX, Vec::new()));
    let inner = Spliced { inner: BufReader::new(file), pos: 0, start, end, replacement, in_splice: None };
    catch(path, "vdb-rs could not read the file header", move || VdbReader::new(inner))
}

thread_local! {
    /// Set while this thread runs a vdb-rs call: its panics become errors and are not printed.
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Installs, once, a panic hook that stays silent for panics inside [`catch`] on this thread and
/// passes every other panic to the hook that was there before.
fn install_quiet_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(|q| q.get()) {
                previous(info);
            }
        }));
    });
}

/// Runs a vdb-rs call, turning both its errors and its panics into errors naming the file (a
/// panic quietly: "not a readable OpenVDB file: ..."). An abort (a failed allocation inside
/// vdb-rs) cannot be caught; what can be bounded is bounded before the call.
fn catch<T, E: std::fmt::Display>(path: &Path, what: &str, f: impl FnOnce() -> std::result::Result<T, E>) -> Result<T> {
    install_quiet_hook();
    let was = QUIET.with(|q| q.replace(true));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET.with(|q| q.set(was));
    match result {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(Error::format(path, format!("{what}: {e}"))),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "internal error".into());
            Err(Error::format(path, format!("not a readable OpenVDB file: {what}: {msg}")))
        }
    }
}

struct GridHeader {
    transform: Transform,
    background: f64,
    /// The transform's bytes in the file, [map_start, map_end), and the same map re-encoded.
    map_start: u64,
    map_end: u64,
    canonical_map: Vec<u8>,
}

enum HeaderError {
    Io(std::io::Error),
    Bad(String),
}

impl From<std::io::Error> for HeaderError {
    fn from(e: std::io::Error) -> Self {
        HeaderError::Io(e)
    }
}

/// Walks a grid's header: compression flags, metadata, transform, and the root of the topology.
fn read_grid_header(
    path: &Path,
    descriptor: &GridDescriptor,
    is_int: bool,
) -> std::result::Result<GridHeader, HeaderError> {
    let mut r = BufReader::new(File::open(path)?);
    r.seek(SeekFrom::Start(descriptor.grid_pos))?;
    let _compression = read_u32(&mut r)?;
    for _ in 0..read_u32(&mut r)? {
        // Metadata entries: name, type name, then a sized value.
        read_string(&mut r)?;
        read_string(&mut r)?;
        let size = read_u32(&mut r)?;
        r.seek_relative(size as i64)?;
    }
    let map_start = r.stream_position()?;
    let map = read_string(&mut r)?;
    let mut vec3 = || -> std::io::Result<[f64; 3]> { Ok([read_f64(&mut r)?, read_f64(&mut r)?, read_f64(&mut r)?]) };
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
            return Err(HeaderError::Bad(format!(
                "transform {other} is not supported: only scale and translation maps (axis-aligned voxels)"
            )));
        }
    };
    let map_end = r.stream_position()?;
    let buffers = read_u32(&mut r)?;
    if buffers != 1 {
        return Err(HeaderError::Bad(format!("{buffers} value buffers per leaf; only 1 is supported")));
    }
    let background = read_value(&mut r, is_int)?;
    let tiles = read_u32(&mut r)?;
    let _children = read_u32(&mut r)?;
    for _ in 0..tiles {
        let mut origin = [0u8; 12];
        r.read_exact(&mut origin)?;
        let _value = read_value(&mut r, is_int)?;
        let mut active = [0u8];
        r.read_exact(&mut active)?;
        if active[0] != 0 {
            return Err(HeaderError::Bad("active root tiles (4096³-voxel regions) are not supported".into()));
        }
    }
    Ok(GridHeader {
        transform: Transform { voxel_size_xyz: scale, translation_xyz: translation },
        background,
        map_start,
        map_end,
        canonical_map: scale_translate_map(translation, scale),
    })
}

/// A `ScaleTranslateMap` as the writer stores it (string, then 6 × vec3d).
fn scale_translate_map(t: [f64; 3], s: [f64; 3]) -> Vec<u8> {
    let mut out = Vec::new();
    let name = "ScaleTranslateMap";
    out.extend_from_slice(&(name.len() as u32).to_le_bytes());
    out.extend_from_slice(name.as_bytes());
    for row in [t, s, s, s.map(|v| 1.0 / v), s.map(|v| 1.0 / (v * v)), s.map(|v| 0.5 / v)] {
        for v in row {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

fn read_u32(r: &mut impl Read) -> std::io::Result<u32> {
    let mut b = [0u8; 4];
    r.read_exact(&mut b)?;
    Ok(u32::from_le_bytes(b))
}

fn read_f64(r: &mut impl Read) -> std::io::Result<f64> {
    let mut b = [0u8; 8];
    r.read_exact(&mut b)?;
    Ok(f64::from_le_bytes(b))
}

fn read_value(r: &mut impl Read, is_int: bool) -> std::io::Result<f64> {
    let mut b = [0u8; 4];
    r.read_exact(&mut b)?;
    Ok(if is_int { i32::from_le_bytes(b) as f64 } else { f32::from_le_bytes(b) as f64 })
}

fn read_string(r: &mut impl Read) -> std::result::Result<String, HeaderError> {
    let len = read_u32(r)? as usize;
    if len > 1 << 16 {
        return Err(HeaderError::Bad(format!("implausible string length {len}")));
    }
    let mut b = vec![0u8; len];
    r.read_exact(&mut b)?;
    Ok(String::from_utf8_lossy(&b).into_owned())
}

/// A reader that presents the bytes [start, end) of `inner` as `replacement` (of any length)
/// while keeping the file's own positions for seeks, so the absolute offsets stored in the file
/// stay valid. Reading forward into `start` serves the replacement, then continues at `end`.
struct Spliced<R> {
    inner: R,
    pos: u64,
    start: u64,
    end: u64,
    replacement: Vec<u8>,
    in_splice: Option<usize>,
}

impl<R: Read + Seek> Read for Spliced<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        if self.in_splice.is_none() && self.pos == self.start {
            self.in_splice = Some(0);
        }
        if let Some(i) = self.in_splice {
            let n = buf.len().min(self.replacement.len() - i);
            buf[..n].copy_from_slice(&self.replacement[i..i + n]);
            if i + n == self.replacement.len() {
                self.inner.seek(SeekFrom::Start(self.end))?;
                self.pos = self.end;
                self.in_splice = None;
            } else {
                self.in_splice = Some(i + n);
            }
            return Ok(n);
        }
        let limit =
            if self.pos < self.start { (self.start - self.pos).min(buf.len() as u64) as usize } else { buf.len() };
        let n = self.inner.read(&mut buf[..limit])?;
        self.pos += n as u64;
        Ok(n)
    }
}

impl<R: Read + Seek> Seek for Spliced<R> {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match (to, self.in_splice) {
            (SeekFrom::Start(p), _) => p,
            (SeekFrom::Current(0), None) => return Ok(self.pos),
            (SeekFrom::Current(d), None) => self.pos.checked_add_signed(d).ok_or(std::io::ErrorKind::InvalidInput)?,
            _ => {
                return Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "seek inside a re-encoded transform"));
            }
        };
        if target > self.start && target < self.end {
            return Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "seek inside a re-encoded transform"));
        }
        self.inner.seek(SeekFrom::Start(target))?;
        self.pos = target;
        self.in_splice = None;
        Ok(target)
    }
}
