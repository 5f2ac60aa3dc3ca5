//! Exact box sums over a labelled volume: summed-area tables of integer counts per label, plain
//! (dense) for volumes up to a few tens of millions of voxels and tiled beyond.
//!
//! A float32 summed-area table over σ values loses digits as the prefix sums grow (a 512³ volume
//! sums 1.3·10⁸ values into 24-bit mantissas); integer counts are exact for any box, and a box
//! mean of σ is then Σ_label σ_label · count_label / k³ computed in f64. The same structure serves
//! the box pyramid (Config A's blurred grid) and the box stencils.
//!
//! A plain table of u32 prefix counts costs 4 bytes per voxel per label (20 B/voxel for five
//! materials: 26 GB for a 1.3 G-voxel figurine). Where it takes at most [`DENSE_LIMIT_BYTES`]
//! (256 MiB), `LabelBoxSums::new` builds it, the labels' counts side by side at each corner, so
//! that all labels' counts at a corner are one read (last paragraph). Beyond that the volume is
//! cut into tiles of T³
//! voxels (T = 16) and the prefix count P(z, y, x) of the box [0, z)×[0, y)×[0, x) is split at
//! the tile corner (Z, Y, X) below (z, y, x) into eight disjoint parts, one per subset S of the
//! axes: the count over Π_{a∈S}[A_a, a) × Π_{a∉S}[0, A_a).
//!
//! - S = {}: P at the tile corners (one u32 per tile).
//! - S = {a}: the slab of tiles with tile index a fixed and the other two below: a table over
//!   (a at full resolution) × (the other axes' tile counts), voxels/T² u32.
//! - S = two axes b, c: the tiles before this one along the third axis a, in the box's partial
//!   range on b and c. Along each line of tiles on axis a, the *constant* tiles (the label fills
//!   every voxel of the tile that lies in the volume, or none) add their extent on a times
//!   (d_b·d_c), so only a running count of voxels is kept per tile; the *mixed* tiles' sums are
//!   kept as one T×T u32 slab per mixed tile (the running sum of the mixed tiles before it).
//! - S = all axes: the prefix count within the tile, u16 (T³ ≤ 32 768 fits): stored only for
//!   mixed tiles; an empty tile gives 0 and a full tile d_z·d_y·d_x.
//!
//! So memory grows with the number of (label, tile) pairs where the label is neither absent nor
//! filling the tile: 2·T³ + 12·T² bytes each (2.75 B per voxel of such a tile at T = 16), plus
//! about 0.055 B/voxel per label for the corners, the running counts and the S = {a} tables. Each
//! count is exactly the former untiled table's (`tests::reference` keeps it to compare).
//!
//! Measured (release, `examples/sat_bytes.rs`; the volumes of `make-volumes`, and a 12.5 mm
//! sphere of 21 M voxels, 300×152×467, with a 0.15 mm shell of random C/M/Y/K/W voxels), bytes
//! per voxel of the tables, untiled → T = 8 / 16 / 32: sphere5mm9 (5 labels) 20.6 → 6.3 / 8.4 /
//! 12.6; colorchecker (5) 20.9 → 8.3 / 10.9 / 22.9; stripes (5) 20.7 → 4.9 / 5.2 / 6.2; edge (2)
//! 8.3 → 2.8 / 3.3 / 4.1; checker (2) 8.3 → 6.3 / 6.5 / 9.6; sphere 12.5 mm (5) 20.2 → 4.0 / 4.3 /
//! 6.8. T = 16 is the default: T = 32 wastes whole tiles on these small volumes' partial tiles
//! and mixes twice the voxels along a surface; T = 8 saves little more on the large sphere and
//! costs 0.25 B/voxel per label even where every tile is constant. A halftoned shell mixes every
//! label in every surface tile, so the tables are 4–10 B/voxel there, not 1: only volumes with
//! large constant regions come near the fixed ~0.055 B/voxel per label.
//!
//! Speed: a prefix count takes up to eight reads (corner, three edges, three slabs, one local
//! count) where the untiled table took one, so the labels' tables are interleaved: a tile
//! corner's entry and an edge-table entry hold every label's value side by side, and
//! `prefix_all` finds all labels' counts at one corner through one lookup path (the slabs and
//! local counts stay per (label, mixed tile), in one pool each, so the bytes are the same).
//! `query-stencils --source box` on sphere5mm9 (38 744 positions, 2 threads on a shared 2-core
//! machine, run alternately with the untiled build of `main`): untiled 13.5 / 11.8 / 13.9 s,
//! tiled 13.4 / 11.2 / 11.3 s, byte-identical stencils; with one `count` per label and corner
//! it had been 36–38 s against 15.8–17.9 s.
//!
//! The interleaved pools open with sentinels (an empty and a full local tile, a zero slab), so
//! `prefix_all` adds a pool entry for every label instead of branching on the tile's kind, and
//! the box stencils difference their corners one axis at a time and visit each corner for a
//! group of neighbouring centres in turn (`stencil::boxes`). The same query on the 2-vCPU AMD
//! EPYC, alternating with the build before (24 December 2026): 8.0 / 8.6 / 9.1 s of CPU before,
//! 7.0 / 6.7 / 7.0 s after (−20 %), byte-identical stencils. What is left is mostly the
//! slab and local lookups' cache misses (one line per label and lookup).
//!
//! The dense table reads one corner's labels from one or two cache lines. The same query, dense
//! against tiled, alternating (2-vCPU AMD EPYC, 24 December 2026): 3.3 / 3.1 / 2.7 s of CPU
//! against 6.7 / 6.3 / 6.3 (1.6–1.9 s wall against 3.5–3.7), byte-identical stencils, for 31 MB
//! of tables instead of 13 MB; `blur-pyramid --kernel box` 1.6–1.7 s of CPU against 3.8–4.1;
//! `train-rpnn`, one epoch of `part-00`, 3 113 / 3 273 samples/s against 2 570 / 2 930 with the
//! same weights.

use crate::volume::Volume;
use crate::{Error, Result};
use rayon::prelude::*;

/// Default tile edge T = 2^4 = 16 (T ≤ 32 keeps T³ within the u16 local counts); measured
/// against 8 and 32 in the module doc.
pub const TILE_SHIFT: u32 = 4;

/// `TileEntry::local` of a tile without the label, and of a tile that the label fills.
const EMPTY: u32 = u32::MAX;
const FULL: u32 = u32::MAX - 1;
/// `TileEntry::slab` when no mixed tile lies before this one on the line.
const NO_SLAB: u32 = u32::MAX;

/// What one label needs at one tile corner (iz, iy, ix), 0 ≤ i ≤ tiles per axis.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct TileEntry {
    /// P at the corner (iz·T, iy·T, ix·T).
    corner: u32,
    /// EMPTY, FULL, or the index of the tile's local prefix counts (tile (iz, iy, ix)).
    local: u32,
    /// Per axis a: voxels on a of the full tiles before this one on its line along a (same tile
    /// indices on the other axes).
    full: [u32; 3],
    /// Per axis a: the slab of the mixed tiles before this one on its line along a, or NO_SLAB.
    slab: [u32; 3],
}

impl Default for TileEntry {
    fn default() -> Self {
        TileEntry { corner: 0, local: EMPTY, full: [0; 3], slab: [NO_SLAB; 3] }
    }
}

/// The tables of one label as built (then interleaved into `LabelBoxSums`).
struct LabelTables {
    /// (tz+1)·(ty+1)·(tx+1) entries, z slowest.
    tiles: Vec<TileEntry>,
    /// Per axis a, the S = {a} term: shape (n_a + 1 on axis a, tiles + 1 on the other axes), in
    /// (z, y, x) order.
    edges: [Vec<u32>; 3],
    /// Per axis a, T×T slabs over the other two axes (in (z, y, x) order), inclusive: entry
    /// (d_b − 1)·T + d_c − 1 is the count in [B, B + d_b) × [C, C + d_c).
    slabs: [Vec<u32>; 3],
    /// T³ inclusive local prefix counts per mixed tile: entry ((d_z−1)·T + d_y−1)·T + d_x−1.
    locals: Vec<u16>,
}

/// Every label's prefix counts, in one of two layouts with the same counts: [`Layout::Dense`] for
/// volumes whose plain table fits [`DENSE_LIMIT_BYTES`], [`Layout::Tiled`] above it.
pub struct LabelBoxSums {
    shape: [usize; 3],
    labels: Vec<u8>,
    layout: Layout,
}

enum Layout {
    /// P at every corner 0..=shape (z slowest), the labels' counts side by side: one read of
    /// 4·labels bytes per corner.
    Dense(Vec<u32>),
    Tiled(Tiled),
}

/// All labels' tiled tables, interleaved so that one lookup path serves every label: per tile
/// corner and per edge-table entry the labels' values lie side by side; the slabs and local counts
/// of all labels share one pool each (a label's `slab` and `local` values index the pools).
///
/// The pools open with sentinels so that a lookup never branches on a tile's kind (a branch per
/// label and corner that the processor mispredicted cost more than the lookups): local tile
/// [`LOCAL_EMPTY`] holds zeros, [`LOCAL_FULL`] the counts of a tile the label fills (d_z·d_y·d_x),
/// and slab [`SLAB_NONE`] of each axis zeros.
struct Tiled {
    shift: u32,
    /// Tiles per axis: ceil(n / T).
    tiles: [usize; 3],
    /// Per tile corner (z slowest), `ENTRY_FIELDS` × labels u32: the fields of `TileEntry`
    /// (corner, local, full[3], slab[3]), each for all labels in turn.
    entries: Vec<u32>,
    /// Per axis a, the S = {a} term, `labels` values per entry (see `LabelTables::edges`).
    edges: [Vec<u32>; 3],
    /// Per axis a, the T×T slabs of all labels, after the zero slab [`SLAB_NONE`].
    slabs: [Vec<u32>; 3],
    /// T³ local prefix counts per (label, mixed tile), after the two sentinel tiles.
    locals: Vec<u16>,
}

/// The largest plain (dense) table `LabelBoxSums::new` builds: 4 B per corner and label, 256 MiB
/// (13 M voxels of five labels; sphere5mm9's is 30 MB). Larger volumes get the tiled tables.
pub const DENSE_LIMIT_BYTES: usize = 256 << 20;

/// Local tile of the interleaved pool for a tile without the label, and for one the label fills.
const LOCAL_EMPTY: u32 = 0;
const LOCAL_FULL: u32 = 1;
/// Sentinel tiles at the start of the local pool.
const SENTINEL_TILES: usize = 2;
/// Slab of the interleaved pools where no mixed tile lies before this one on the line.
const SLAB_NONE: u32 = 0;

/// u32 fields per label in an interleaved tile entry: corner, local, full[3], slab[3].
const ENTRY_FIELDS: usize = 8;
const CORNER: usize = 0;
const LOCAL: usize = 1;
const FULL_AT: usize = 2;
const SLAB_AT: usize = 5;

impl LabelBoxSums {
    /// Builds the tables for each of `labels`: the dense table where it takes at most
    /// [`DENSE_LIMIT_BYTES`], else the tiled one.
    pub fn new(volume: &Volume, labels: &[u8]) -> Result<Self> {
        if dense_bytes(volume.shape, labels.len()) <= DENSE_LIMIT_BYTES as u128 {
            Self::dense(volume, labels)
        } else {
            Self::with_tile_shift(volume, labels, TILE_SHIFT)
        }
    }

    /// The plain table: every corner's prefix counts, 4 B per corner and label.
    pub fn dense(volume: &Volume, labels: &[u8]) -> Result<Self> {
        check_counts_fit(volume)?;
        let n = labels.len();
        crate::limits::check_bytes(
            &format!("the box-sum table of {} voxels and {n} labels", volume.len()),
            dense_bytes(volume.shape, n),
        )?;
        let [nz, ny, nx] = volume.shape;
        let (row, plane) = ((nx + 1) * n, (ny + 1) * (nx + 1) * n);
        let mut table = vec![0u32; (nz + 1) * plane];
        if n == 0 {
            // No label to count (a volume of air): nothing to look up.
            return Ok(LabelBoxSums { shape: volume.shape, labels: Vec::new(), layout: Layout::Dense(table) });
        }
        // Each plane z + 1 gets its own 2D prefix counts, in parallel; then the planes are summed
        // along z, each in parallel over its rows.
        table[plane..].par_chunks_mut(plane).enumerate().for_each(|(z, counts)| {
            let mut run = vec![0u32; n];
            for y in 0..ny {
                run.fill(0);
                let voxels = &volume.labels[(z * ny + y) * nx..(z * ny + y + 1) * nx];
                let (above, this) = counts[y * row..(y + 2) * row].split_at_mut(row);
                for (x, &v) in voxels.iter().enumerate() {
                    let at = (x + 1) * n;
                    for (l, &label) in labels.iter().enumerate() {
                        run[l] += (v == label) as u32;
                        this[at + l] = above[at + l] + run[l];
                    }
                }
            }
        });
        for z in 1..nz {
            let (before, this) = table[z * plane..(z + 2) * plane].split_at_mut(plane);
            this.par_chunks_mut(row).zip(before.par_chunks(row)).for_each(|(t, b)| {
                for (t, &b) in t.iter_mut().zip(b) {
                    *t += b;
                }
            });
        }
        Ok(LabelBoxSums { shape: volume.shape, labels: labels.to_vec(), layout: Layout::Dense(table) })
    }

    /// The tiled tables, with tiles of 2^`shift` voxels per axis (1 ≤ shift ≤ 5); the counts are
    /// the same whatever the tile or layout, only memory and speed differ.
    pub fn with_tile_shift(volume: &Volume, labels: &[u8], shift: u32) -> Result<Self> {
        check_counts_fit(volume)?;
        if !(1..=5).contains(&shift) {
            return Err(Error::invalid(format!("tile shift {shift} is outside 1..=5")));
        }
        let t = 1usize << shift;
        let (t2, t3) = (t * t, t * t * t);
        let tiles: [usize; 3] = std::array::from_fn(|a| volume.shape[a].div_ceil(t));
        let histograms = tile_histograms(volume, shift, tiles);
        let n = labels.len();
        let grid: usize = tiles.iter().map(|v| v + 1).product();
        let edge_len: [usize; 3] = std::array::from_fn(|a| {
            let mut dims = tiles.map(|v| v + 1);
            dims[a] = volume.shape[a] + 1;
            dims.iter().product()
        });
        let mut sums = Tiled {
            shift,
            tiles,
            entries: vec![0; grid * ENTRY_FIELDS * n],
            edges: std::array::from_fn(|a| vec![0; edge_len[a] * n]),
            slabs: std::array::from_fn(|_| vec![0; t2]),
            locals: full_tile_locals(shift),
        };
        // One label at a time, moved into the interleaved tables (its own tables dropped after).
        for (l, &label) in labels.iter().enumerate() {
            let table = build_label(volume, label, shift, tiles, &histograms);
            let local_base = (sums.locals.len() / t3) as u32;
            let slab_base: [u32; 3] = std::array::from_fn(|a| (sums.slabs[a].len() / t2) as u32);
            for (j, e) in table.tiles.iter().enumerate() {
                let row = &mut sums.entries[j * ENTRY_FIELDS * n..(j + 1) * ENTRY_FIELDS * n];
                row[CORNER * n + l] = e.corner;
                row[LOCAL * n + l] = match e.local {
                    EMPTY => LOCAL_EMPTY,
                    FULL => LOCAL_FULL,
                    k => local_base + k,
                };
                for a in 0..3 {
                    row[(FULL_AT + a) * n + l] = e.full[a];
                    row[(SLAB_AT + a) * n + l] =
                        if e.slab[a] == NO_SLAB { SLAB_NONE } else { slab_base[a] + e.slab[a] };
                }
            }
            for a in 0..3 {
                for (j, &v) in table.edges[a].iter().enumerate() {
                    sums.edges[a][j * n + l] = v;
                }
                sums.slabs[a].extend_from_slice(&table.slabs[a]);
            }
            sums.locals.extend_from_slice(&table.locals);
        }
        Ok(LabelBoxSums { shape: volume.shape, labels: labels.to_vec(), layout: Layout::Tiled(sums) })
    }

    pub fn labels(&self) -> &[u8] {
        &self.labels
    }

    /// Bytes of the tables (all labels).
    pub fn bytes(&self) -> usize {
        match &self.layout {
            Layout::Dense(table) => table.len() * 4,
            Layout::Tiled(t) => {
                (t.entries.len() + t.edges.iter().chain(&t.slabs).map(Vec::len).sum::<usize>()) * 4 + t.locals.len() * 2
            }
        }
    }

    /// Number of (label, tile) pairs with stored local counts (tiles the label neither misses nor
    /// fills), the two sentinel tiles not counted; None for the dense table.
    pub fn mixed_tiles(&self) -> Option<usize> {
        match &self.layout {
            Layout::Dense(_) => None,
            Layout::Tiled(t) => Some((t.locals.len() >> (3 * t.shift)) - SENTINEL_TILES),
        }
    }

    /// Number of voxels of the `i`-th label in the box `lo..hi` per axis (z, y, x); the box may
    /// reach outside the volume, where nothing is counted.
    #[inline]
    pub fn count(&self, i: usize, lo: [i64; 3], hi: [i64; 3]) -> u32 {
        let clip = |a: usize, v: i64| v.clamp(0, self.shape[a] as i64) as usize;
        let (z0, z1) = (clip(0, lo[0]), clip(0, hi[0]));
        let (y0, y1) = (clip(1, lo[1]), clip(1, hi[1]));
        let (x0, x1) = (clip(2, lo[2]), clip(2, hi[2]));
        if z0 >= z1 || y0 >= y1 || x0 >= x1 {
            return 0;
        }
        let at = |z: usize, y: usize, x: usize| self.prefix(i, [z, y, x]);
        // Inclusion–exclusion in wrapping arithmetic: the exact result is non-negative and fits.
        at(z1, y1, x1)
            .wrapping_sub(at(z0, y1, x1))
            .wrapping_sub(at(z1, y0, x1))
            .wrapping_sub(at(z1, y1, x0))
            .wrapping_add(at(z0, y0, x1))
            .wrapping_add(at(z0, y1, x0))
            .wrapping_add(at(z1, y0, x0))
            .wrapping_sub(at(z0, y0, x0))
    }

    /// The counts of every label in the prefix box [0, p_z)×[0, p_y)×[0, p_x) (clipped to the
    /// volume), into `out` (one per label, in the order of `labels`): one lookup path for all
    /// labels, which is what the box stencils need at each corner of their cells.
    #[inline]
    pub fn prefix_all(&self, p: [i64; 3], out: &mut [u32]) {
        let n = self.labels.len();
        assert_eq!(out.len(), n, "one count per label");
        let p: [usize; 3] = std::array::from_fn(|a| p[a].clamp(0, self.shape[a] as i64) as usize);
        match &self.layout {
            Layout::Dense(table) => {
                let at = self.dense_index(p) * n;
                out.copy_from_slice(&table[at..at + n]);
            }
            Layout::Tiled(tiled) => tiled.prefix_all(self.shape, p, out),
        }
    }

    /// P(p) of the `l`-th label: its voxels in [0, p_z)×[0, p_y)×[0, p_x), for p within 0..=shape.
    #[inline]
    fn prefix(&self, l: usize, p: [usize; 3]) -> u32 {
        let n = self.labels.len();
        match &self.layout {
            Layout::Dense(table) => table[self.dense_index(p) * n + l],
            Layout::Tiled(tiled) => tiled.prefix(self.shape, n, l, p),
        }
    }

    /// The corner p's entry in the dense table.
    #[inline]
    fn dense_index(&self, p: [usize; 3]) -> usize {
        (p[0] * (self.shape[1] + 1) + p[1]) * (self.shape[2] + 1) + p[2]
    }
}

/// Bytes of the dense table of a volume of `shape` with `labels` labels.
fn dense_bytes(shape: [usize; 3], labels: usize) -> u128 {
    shape.iter().map(|&n| n as u128 + 1).product::<u128>() * labels as u128 * 4
}

fn check_counts_fit(volume: &Volume) -> Result<()> {
    if volume.len() > u32::MAX as usize {
        return Err(Error::invalid(format!("volume of {} voxels is too large for 32-bit counts", volume.len())));
    }
    Ok(())
}

impl Tiled {
    /// `prefix_all` for p within 0..=shape.
    #[inline]
    fn prefix_all(&self, shape: [usize; 3], p: [usize; 3], out: &mut [u32]) {
        let n = out.len();
        if p[0] == 0 || p[1] == 0 || p[2] == 0 {
            out.fill(0);
            return;
        }
        let (shift, mask) = (self.shift, (1usize << self.shift) - 1);
        let tile = 1usize << shift;
        let i = p.map(|v| v >> shift);
        let d = p.map(|v| v & mask);
        let [_, gy, gx] = self.tiles.map(|v| v + 1);
        let e = ((i[0] * gy + i[1]) * gx + i[2]) * ENTRY_FIELDS * n;
        let entry = &self.entries[e..e + ENTRY_FIELDS * n];
        let field = |f: usize| &entry[f * n..(f + 1) * n];
        // S = {} and S = {a}: the corner and the edge tables (zero where d_a = 0).
        let e0 = ((p[0] * gy + i[1]) * gx + i[2]) * n;
        let e1 = ((i[0] * (shape[1] + 1) + p[1]) * gx + i[2]) * n;
        let e2 = ((i[0] * gy + i[1]) * (shape[2] + 1) + p[2]) * n;
        let (edge0, edge1, edge2) =
            (&self.edges[0][e0..e0 + n], &self.edges[1][e1..e1 + n], &self.edges[2][e2..e2 + n]);
        for (l, o) in out.iter_mut().enumerate() {
            *o = field(CORNER)[l] + edge0[l] + edge1[l] + edge2[l];
        }
        // S = the two axes other than a: full tiles' running count and mixed tiles' slab.
        for (a, (b, c)) in [(0, (1, 2)), (1, (0, 2)), (2, (0, 1))] {
            if d[b] > 0 && d[c] > 0 {
                let m = (d[b] * d[c]) as u32;
                let (full, slab) = (field(FULL_AT + a), field(SLAB_AT + a));
                let (slabs, at) = (&self.slabs[a], (d[b] - 1) * tile + d[c] - 1);
                for (l, o) in out.iter_mut().enumerate() {
                    *o += full[l] * m + slabs[((slab[l] as usize) << (2 * shift)) + at];
                }
            }
        }
        // S = all axes: within the tile.
        if d[0] > 0 && d[1] > 0 && d[2] > 0 {
            let at = (((d[0] - 1) << shift | (d[1] - 1)) << shift) | (d[2] - 1);
            for (&k, o) in field(LOCAL).iter().zip(out.iter_mut()) {
                *o += self.locals[((k as usize) << (3 * shift)) + at] as u32;
            }
        }
    }

    /// P(p) of the `l`-th of `n` labels, for p within 0..=shape.
    #[inline]
    fn prefix(&self, shape: [usize; 3], n: usize, l: usize, p: [usize; 3]) -> u32 {
        if p[0] == 0 || p[1] == 0 || p[2] == 0 {
            return 0;
        }
        let (shift, mask) = (self.shift, (1usize << self.shift) - 1);
        let i = p.map(|v| v >> shift);
        let d = p.map(|v| v & mask);
        let [_, gy, gx] = self.tiles.map(|v| v + 1);
        let entry = &self.entries[((i[0] * gy + i[1]) * gx + i[2]) * ENTRY_FIELDS * n..];
        let field = |f: usize| entry[f * n + l];
        let mut sum = field(CORNER);
        // S = {a}: the edge tables (zero where d_a = 0).
        sum += self.edges[0][((p[0] * gy + i[1]) * gx + i[2]) * n + l];
        sum += self.edges[1][((i[0] * (shape[1] + 1) + p[1]) * gx + i[2]) * n + l];
        sum += self.edges[2][((i[0] * gy + i[1]) * (shape[2] + 1) + p[2]) * n + l];
        // S = the two axes other than a: full tiles' running count and mixed tiles' slab.
        let tile = 1usize << shift;
        for (a, (b, c)) in [(0, (1, 2)), (1, (0, 2)), (2, (0, 1))] {
            if d[b] > 0 && d[c] > 0 {
                sum += field(FULL_AT + a) * (d[b] * d[c]) as u32;
                sum += self.slabs[a][(field(SLAB_AT + a) as usize * tile + d[b] - 1) * tile + d[c] - 1];
            }
        }
        // S = all axes: within the tile.
        if d[0] > 0 && d[1] > 0 && d[2] > 0 {
            let at = (((d[0] - 1) << shift | (d[1] - 1)) << shift) | (d[2] - 1);
            sum += self.locals[((field(LOCAL) as usize) << (3 * shift)) + at] as u32;
        }
        sum
    }
}

/// The interleaved local pool's sentinel tiles: [`LOCAL_EMPTY`] (zeros), then [`LOCAL_FULL`],
/// whose entry for [0, d) is d_z·d_y·d_x (at most T³ = 32 768, within u16).
fn full_tile_locals(shift: u32) -> Vec<u16> {
    let t = 1usize << shift;
    let mut locals = vec![0u16; SENTINEL_TILES * t * t * t];
    for (at, count) in locals[LOCAL_FULL as usize * t * t * t..].iter_mut().enumerate() {
        let d = [at >> (2 * shift), (at >> shift) & (t - 1), at & (t - 1)];
        *count = ((d[0] + 1) * (d[1] + 1) * (d[2] + 1)) as u16;
    }
    locals
}

/// The label's count in [0, d) of a tile (0 ≤ d ≤ the tile's extent) from its `local` tag.
#[inline]
fn local_count(local: u32, locals: &[u16], shift: u32, d: [usize; 3]) -> u32 {
    if d[0] == 0 || d[1] == 0 || d[2] == 0 {
        return 0;
    }
    match local {
        EMPTY => 0,
        FULL => (d[0] * d[1] * d[2]) as u32,
        k => locals[(((k as usize) << shift | (d[0] - 1)) << shift | (d[1] - 1)) << shift | (d[2] - 1)] as u32,
    }
}

/// Per tile (z slowest), the number of voxels of each label value.
fn tile_histograms(volume: &Volume, shift: u32, tiles: [usize; 3]) -> Vec<[u32; 256]> {
    let [_, ny, nx] = volume.shape;
    (0..tiles.iter().product::<usize>())
        .into_par_iter()
        .map(|index| {
            let (origin, extent) = tile_box(volume.shape, shift, tiles, index);
            let mut h = [0u32; 256];
            for z in origin[0]..origin[0] + extent[0] {
                for y in origin[1]..origin[1] + extent[1] {
                    let row = (z * ny + y) * nx + origin[2];
                    for &l in &volume.labels[row..row + extent[2]] {
                        h[l as usize] += 1;
                    }
                }
            }
            h
        })
        .collect()
}

/// Origin and extent (voxels inside the volume) of tile `index` (z slowest).
fn tile_box(shape: [usize; 3], shift: u32, tiles: [usize; 3], index: usize) -> ([usize; 3], [usize; 3]) {
    let i = [index / (tiles[1] * tiles[2]), index / tiles[2] % tiles[1], index % tiles[2]];
    let origin: [usize; 3] = std::array::from_fn(|a| i[a] << shift);
    let extent = std::array::from_fn(|a| (shape[a] - origin[a]).min(1 << shift));
    (origin, extent)
}

/// One line of tiles along an axis, as `build_label` builds it: per tile the (full-tile count,
/// slab) before it, and the line's own slabs.
type LineSlabs = (Vec<(u32, u32)>, Vec<u32>);

fn build_label(volume: &Volume, label: u8, shift: u32, tiles: [usize; 3], histograms: &[[u32; 256]]) -> LabelTables {
    let shape = volume.shape;
    let tile = 1usize << shift;
    let t3 = tile * tile * tile;
    let tile_count = tiles.iter().product::<usize>();
    let extent_of = |index: usize| tile_box(shape, shift, tiles, index).1;
    // Kinds, and the local prefix counts of the mixed tiles.
    let mut kinds = vec![EMPTY; tile_count];
    let mut mixed = Vec::new();
    for (index, kind) in kinds.iter_mut().enumerate() {
        let n = histograms[index][label as usize] as usize;
        let e = extent_of(index);
        if n == e[0] * e[1] * e[2] {
            *kind = FULL;
        } else if n > 0 {
            *kind = mixed.len() as u32;
            mixed.push(index);
        }
    }
    let mut locals = vec![0u16; mixed.len() * t3];
    locals.par_chunks_mut(t3.max(1)).zip(mixed.par_iter()).for_each(|(table, &index)| {
        let (origin, extent) = tile_box(shape, shift, tiles, index);
        local_prefix(volume, label, origin, extent, tile, table)
    });
    // The tile's count in [0, d) for 0 ≤ d ≤ its extent.
    let in_tile = |i: [usize; 3], d: [usize; 3]| {
        local_count(kinds[(i[0] * tiles[1] + i[1]) * tiles[2] + i[2]], &locals, shift, d)
    };
    let extents = |i: [usize; 3]| -> [usize; 3] { std::array::from_fn(|a| (shape[a] - (i[a] << shift)).min(tile)) };
    let grid = tiles.map(|n| n + 1);
    let mut entries = vec![TileEntry::default(); grid.iter().product()];
    let at = |i: [usize; 3]| (i[0] * grid[1] + i[1]) * grid[2] + i[2];
    // S = {}: P at the tile corners, a 3D prefix of the tiles' totals.
    for iz in 0..tiles[0] {
        for iy in 0..tiles[1] {
            for ix in 0..tiles[2] {
                let index = (iz * tiles[1] + iy) * tiles[2] + ix;
                let n = histograms[index][label as usize];
                let c = |dz: usize, dy: usize, dx: usize| entries[at([iz + dz, iy + dy, ix + dx])].corner;
                let v = n
                    .wrapping_add(c(0, 1, 1))
                    .wrapping_add(c(1, 0, 1))
                    .wrapping_add(c(1, 1, 0))
                    .wrapping_sub(c(0, 0, 1))
                    .wrapping_sub(c(0, 1, 0))
                    .wrapping_sub(c(1, 0, 0))
                    .wrapping_add(c(0, 0, 0));
                entries[at([iz + 1, iy + 1, ix + 1])].corner = v;
                entries[at([iz, iy, ix])].local = kinds[index];
            }
        }
    }
    // S = {a}: for each position p on axis a, a 2D prefix over the other axes' tiles of the
    // tiles' counts in [A, p) on a and whole on the others.
    let edges: [Vec<u32>; 3] = std::array::from_fn(|a| {
        let (b, c) = others(a);
        let planes: Vec<Vec<u32>> = (0..=shape[a])
            .into_par_iter()
            .map(|p| {
                let mut plane = vec![0u32; grid[b] * grid[c]];
                let (ia, da) = (p >> shift, p & (tile - 1));
                if da == 0 {
                    return plane;
                }
                for jb in 0..tiles[b] {
                    for jc in 0..tiles[c] {
                        let mut i = [0; 3];
                        (i[a], i[b], i[c]) = (ia, jb, jc);
                        let mut d = extents(i);
                        d[a] = da;
                        let v = in_tile(i, d);
                        let q = |kb: usize, kc: usize| plane[kb * grid[c] + kc];
                        plane[(jb + 1) * grid[c] + jc + 1] =
                            v.wrapping_add(q(jb, jc + 1)).wrapping_add(q(jb + 1, jc)).wrapping_sub(q(jb, jc));
                    }
                }
                plane
            })
            .collect();
        let mut dims = grid;
        dims[a] = shape[a] + 1;
        let mut table = vec![0u32; dims.iter().product()];
        for (p, plane) in planes.iter().enumerate() {
            for kb in 0..grid[b] {
                for kc in 0..grid[c] {
                    let mut k = [0; 3];
                    (k[a], k[b], k[c]) = (p, kb, kc);
                    table[(k[0] * dims[1] + k[1]) * dims[2] + k[2]] = plane[kb * grid[c] + kc];
                }
            }
        }
        table
    });
    // S = two axes b, c: along each line of tiles on axis a, the running voxel count of the full
    // tiles and the running slab of the mixed tiles' counts in [B, B + d_b) × [C, C + d_c).
    let mut slabs: [Vec<u32>; 3] = Default::default();
    for a in 0..3 {
        let (b, c) = others(a);
        let lines: Vec<LineSlabs> = (0..tiles[b] * tiles[c])
            .into_par_iter()
            .map(|line| {
                let (jb, jc) = (line / tiles[c], line % tiles[c]);
                let mut per_tile = Vec::with_capacity(grid[a]);
                let mut line_slabs: Vec<u32> = Vec::new();
                let (mut full, mut slab) = (0u32, NO_SLAB);
                for ia in 0..=tiles[a] {
                    per_tile.push((full, slab));
                    if ia == tiles[a] {
                        break;
                    }
                    let mut i = [0; 3];
                    (i[a], i[b], i[c]) = (ia, jb, jc);
                    let e = extents(i);
                    match kinds[(i[0] * tiles[1] + i[1]) * tiles[2] + i[2]] {
                        EMPTY => {}
                        FULL => full += e[a] as u32,
                        _ => {
                            let previous = slab;
                            slab = (line_slabs.len() / (tile * tile)) as u32;
                            for db in 1..=tile {
                                for dc in 1..=tile {
                                    let mut d = [0; 3];
                                    (d[a], d[b], d[c]) = (e[a], db.min(e[b]), dc.min(e[c]));
                                    let before = if previous == NO_SLAB {
                                        0
                                    } else {
                                        line_slabs[(previous as usize * tile + db - 1) * tile + dc - 1]
                                    };
                                    line_slabs.push(before + in_tile(i, d));
                                }
                            }
                        }
                    }
                }
                (per_tile, line_slabs)
            })
            .collect();
        let mut pool = Vec::with_capacity(lines.iter().map(|l| l.1.len()).sum());
        for (line, (per_tile, line_slabs)) in lines.into_iter().enumerate() {
            let first = (pool.len() / (tile * tile)) as u32;
            pool.extend_from_slice(&line_slabs);
            let (jb, jc) = (line / tiles[c], line % tiles[c]);
            for (ia, (full, slab)) in per_tile.into_iter().enumerate() {
                let mut i = [0; 3];
                (i[a], i[b], i[c]) = (ia, jb, jc);
                let entry = &mut entries[at(i)];
                entry.full[a] = full;
                entry.slab[a] = if slab == NO_SLAB { NO_SLAB } else { first + slab };
            }
        }
        slabs[a] = pool;
    }
    LabelTables { tiles: entries, edges, slabs, locals }
}

/// The two axes other than `a`, in (z, y, x) order.
fn others(a: usize) -> (usize, usize) {
    match a {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    }
}

/// Inclusive prefix counts of `label` within one tile (voxels outside the volume count 0).
fn local_prefix(volume: &Volume, label: u8, origin: [usize; 3], extent: [usize; 3], tile: usize, table: &mut [u16]) {
    let [_, ny, nx] = volume.shape;
    let plane = tile * tile;
    for dz in 0..tile {
        for dy in 0..tile {
            let at = (dz * tile + dy) * tile;
            let mut run = 0u16;
            if dz < extent[0] && dy < extent[1] {
                let row = ((origin[0] + dz) * ny + origin[1] + dy) * nx + origin[2];
                let labels = &volume.labels[row..row + extent[2]];
                for (dx, &l) in labels.iter().enumerate() {
                    run += (l == label) as u16;
                    table[at + dx] = run;
                }
            }
            for v in &mut table[at + extent[2].min(tile)..at + tile] {
                *v = run;
            }
            // Inclusion–exclusion with the row above and the plane before, in wrapping u16
            // arithmetic: the exact result is at most T³ and fits.
            for dx in 0..tile {
                let mut v = table[at + dx];
                if dy > 0 {
                    v = v.wrapping_add(table[at - tile + dx]);
                }
                if dz > 0 {
                    v = v.wrapping_add(table[at - plane + dx]);
                    if dy > 0 {
                        v = v.wrapping_sub(table[at - plane - tile + dx]);
                    }
                }
                table[at + dx] = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The former implementation: per label, inclusive prefix counts of shape (z+1, y+1, x+1).
    pub(super) mod reference {
        use crate::volume::Volume;

        pub struct ReferenceSums {
            shape: [usize; 3],
            tables: Vec<Vec<u32>>,
        }

        impl ReferenceSums {
            pub fn new(volume: &Volume, labels: &[u8]) -> Self {
                ReferenceSums {
                    shape: volume.shape,
                    tables: labels.iter().map(|&l| prefix_counts(volume, l)).collect(),
                }
            }

            pub fn bytes(&self) -> usize {
                self.tables.iter().map(|t| t.len() * 4).sum()
            }

            pub fn count(&self, i: usize, lo: [i64; 3], hi: [i64; 3]) -> u32 {
                let clip = |a: usize, v: i64| v.clamp(0, self.shape[a] as i64) as usize;
                let (z0, z1) = (clip(0, lo[0]), clip(0, hi[0]));
                let (y0, y1) = (clip(1, lo[1]), clip(1, hi[1]));
                let (x0, x1) = (clip(2, lo[2]), clip(2, hi[2]));
                if z0 >= z1 || y0 >= y1 || x0 >= x1 {
                    return 0;
                }
                let t = &self.tables[i];
                let (sy, sz) = (self.shape[2] + 1, (self.shape[1] + 1) * (self.shape[2] + 1));
                let at = |z: usize, y: usize, x: usize| t[z * sz + y * sy + x];
                at(z1, y1, x1)
                    .wrapping_sub(at(z0, y1, x1))
                    .wrapping_sub(at(z1, y0, x1))
                    .wrapping_sub(at(z1, y1, x0))
                    .wrapping_add(at(z0, y0, x1))
                    .wrapping_add(at(z0, y1, x0))
                    .wrapping_add(at(z1, y0, x0))
                    .wrapping_sub(at(z0, y0, x0))
            }
        }

        fn prefix_counts(volume: &Volume, label: u8) -> Vec<u32> {
            let [nz, ny, nx] = volume.shape;
            let (sy, sz) = (nx + 1, (ny + 1) * (nx + 1));
            let mut table = vec![0u32; (nz + 1) * sz];
            for z in 0..nz {
                for y in 0..ny {
                    let mut run = 0u32;
                    for x in 0..nx {
                        run += (volume.labels[(z * ny + y) * nx + x] == label) as u32;
                        let above = table[(z + 1) * sz + y * sy + x + 1];
                        table[(z + 1) * sz + (y + 1) * sy + x + 1] = above + run;
                    }
                }
                for j in 0..sz {
                    table[(z + 1) * sz + j] += table[z * sz + j];
                }
            }
            table
        }
    }

    use reference::ReferenceSums;

    /// splitmix64: a small deterministic generator for the randomized tests.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n.max(1)
        }
        fn range(&mut self, lo: i64, hi: i64) -> i64 {
            lo + self.below((hi - lo) as u64) as i64
        }
    }

    /// Large constant regions (a ball, a slab, layers) and a noisy block of random labels.
    fn mixed_volume(shape: [usize; 3], seed: u64) -> Volume {
        let mut rng = Rng(seed);
        let [nz, ny, nx] = shape;
        let centre = [nz as f64 * 0.6, ny as f64 * 0.4, nx as f64 * 0.5];
        let radius = nz.max(ny).max(nx) as f64 * 0.35;
        let noise = [nz / 5..nz / 5 + nz / 3 + 1, 0..ny / 2 + 1, nx / 3..nx / 3 + nx / 4 + 1];
        let mut labels = Vec::with_capacity(shape.iter().product());
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let r2 = (z as f64 - centre[0]).powi(2)
                        + (y as f64 - centre[1]).powi(2)
                        + (x as f64 - centre[2]).powi(2);
                    let l = if noise[0].contains(&z) && noise[1].contains(&y) && noise[2].contains(&x) {
                        rng.below(4) as u8
                    } else if r2 < radius * radius {
                        2
                    } else if x < nx / 4 {
                        1
                    } else if z % 7 < 2 {
                        3
                    } else {
                        0
                    };
                    labels.push(l);
                }
            }
        }
        Volume::new(shape, labels, [1.0; 3])
    }

    #[test]
    fn counts_match_brute_force_including_boxes_outside_the_volume() {
        let shape = [5, 6, 7];
        let labels: Vec<u8> = (0..210).map(|i| ((i * 7 + i / 3) % 4) as u8).collect();
        let volume = Volume::new(shape, labels.clone(), [1.0; 3]);
        for shift in [1, 2, 4, 5] {
            let sums = LabelBoxSums::with_tile_shift(&volume, &[0, 3], shift).unwrap();
            for (i, &label) in [0u8, 3].iter().enumerate() {
                for lo in [[-2i64, 1, 0], [0, 0, 0], [3, -4, 5], [4, 5, 6]] {
                    for size in [1i64, 2, 4, 8] {
                        let hi = [lo[0] + size, lo[1] + size, lo[2] + size];
                        let mut brute = 0;
                        for z in lo[0].max(0)..hi[0].min(5) {
                            for y in lo[1].max(0)..hi[1].min(6) {
                                for x in lo[2].max(0)..hi[2].min(7) {
                                    brute += (labels[((z * 6 + y) * 7 + x) as usize] == label) as u32;
                                }
                            }
                        }
                        assert_eq!(sums.count(i, lo, hi), brute, "label {label} lo {lo:?} size {size} shift {shift}");
                    }
                }
            }
        }
    }

    #[test]
    fn counts_match_the_untiled_table_on_mixed_volumes() {
        // Labels 0..=3 occur; 9 never does; 2 twice (the same table twice).
        let labels = [0u8, 1, 2, 3, 9, 2];
        for (n, shape) in
            [[37, 50, 29], [1, 1, 1], [70, 3, 65], [64, 32, 33], [33, 64, 1], [0, 4, 5]].into_iter().enumerate()
        {
            let volume = mixed_volume(shape, n as u64);
            let reference = ReferenceSums::new(&volume, &labels);
            // Shift 0: the dense table.
            for shift in [0, 1, 3, 4, 5] {
                let sums = if shift == 0 {
                    LabelBoxSums::dense(&volume, &labels).unwrap()
                } else {
                    LabelBoxSums::with_tile_shift(&volume, &labels, shift).unwrap()
                };
                let s = shape.map(|v| v as i64);
                // Every prefix box, including corners beyond the volume.
                for z in -1..=s[0] + 1 {
                    for y in -1..=s[1] + 1 {
                        for x in -1..=s[2] + 1 {
                            let mut all = vec![0u32; labels.len()];
                            sums.prefix_all([z, y, x], &mut all);
                            for i in 0..labels.len() {
                                assert_eq!(all[i], reference.count(i, [0; 3], [z, y, x]), "prefix_all {:?}", [z, y, x]);
                                assert_eq!(
                                    sums.count(i, [0; 3], [z, y, x]),
                                    reference.count(i, [0; 3], [z, y, x]),
                                    "shape {shape:?} shift {shift} label {} prefix {:?}",
                                    labels[i],
                                    [z, y, x]
                                );
                            }
                        }
                    }
                }
                // Random boxes, partly or wholly outside, some empty or inverted.
                let mut rng = Rng(1000 + n as u64 * 10 + shift as u64);
                for _ in 0..20_000 {
                    let lo: [i64; 3] = std::array::from_fn(|a| rng.range(-40, s[a] + 10));
                    let hi: [i64; 3] = std::array::from_fn(|a| lo[a] + rng.range(-2, s[a] + 40));
                    let i = rng.below(labels.len() as u64) as usize;
                    assert_eq!(
                        sums.count(i, lo, hi),
                        reference.count(i, lo, hi),
                        "shape {shape:?} shift {shift} label {} box {lo:?}..{hi:?}",
                        labels[i]
                    );
                }
            }
        }
    }

    #[test]
    fn constant_tiles_store_no_local_tables() {
        // Regions aligned to the 16-voxel tiles, and a partial last tile on every axis.
        let shape = [70, 64, 45];
        let labels: Vec<u8> = (0..shape.iter().product::<usize>())
            .map(|i| {
                let (z, x) = (i / (shape[1] * shape[2]), i % shape[2]);
                ((z / 32 + 2 * (x / 32)) % 3) as u8
            })
            .collect();
        let volume = Volume::new(shape, labels, [1.0; 3]);
        let sums = LabelBoxSums::with_tile_shift(&volume, &[0, 1, 2], TILE_SHIFT).unwrap();
        assert_eq!(sums.mixed_tiles(), Some(0));
        let reference = ReferenceSums::new(&volume, &[0, 1, 2]);
        let voxels = volume.len() as f64;
        // Only the sentinels: two local tiles and one slab per axis.
        let (t2, t3) = (16 * 16, 16 * 16 * 16);
        let Layout::Tiled(tiled) = &sums.layout else { panic!("tiled tables asked for") };
        assert!(tiled.locals.len() == SENTINEL_TILES * t3 && tiled.slabs.iter().all(|s| s.len() == t2));
        let sentinel_bytes = SENTINEL_TILES * t3 * 2 + 3 * t2 * 4;
        // What is left is per tile and per row of tiles (0.32 B/voxel with only 5×4×3 tiles).
        let bytes = sums.bytes() - sentinel_bytes;
        assert!((bytes as f64 / voxels) < 0.4, "{bytes} bytes for {voxels} voxels");
        assert!(bytes * 30 < reference.bytes());
        let mut rng = Rng(7);
        for _ in 0..5_000 {
            let lo: [i64; 3] = std::array::from_fn(|a| rng.range(-5, shape[a] as i64));
            let hi: [i64; 3] = std::array::from_fn(|a| lo[a] + rng.range(0, shape[a] as i64 + 5));
            let i = rng.below(3) as usize;
            assert_eq!(sums.count(i, lo, hi), reference.count(i, lo, hi), "box {lo:?}..{hi:?}");
        }
        // One label everywhere: every tile is full (the partial ones too), nothing is stored per voxel.
        let filled = Volume::filled([37, 50, 29], 4, [1.0; 3]);
        let sums = LabelBoxSums::with_tile_shift(&filled, &[4, 5], TILE_SHIFT).unwrap();
        assert_eq!(sums.mixed_tiles(), Some(0));
        assert_eq!(sums.count(0, [-3, 10, 2], [40, 20, 7]), 37 * 10 * 5);
        assert_eq!(sums.count(1, [-3, 10, 2], [40, 20, 7]), 0);
    }

    #[test]
    fn small_volumes_get_the_dense_table() {
        let volume = mixed_volume([37, 50, 29], 3);
        let sums = LabelBoxSums::new(&volume, &[0, 1, 2, 3]).unwrap();
        assert!(matches!(sums.layout, Layout::Dense(_)));
        assert_eq!(sums.bytes(), 38 * 51 * 30 * 4 * 4);
        assert_eq!(dense_bytes([1 << 20, 1 << 20, 1 << 20], 5), ((1u128 << 20) + 1).pow(3) * 20);
        // No label at all (air only): an empty table, empty counts.
        let air = LabelBoxSums::new(&Volume::filled([3, 4, 5], 0, [1.0; 3]), &[]).unwrap();
        assert_eq!(air.bytes(), 0);
        air.prefix_all([2, 2, 2], &mut []);
    }

    #[test]
    fn bad_tile_shifts_are_refused() {
        let volume = Volume::filled([2, 2, 2], 1, [1.0; 3]);
        assert!(LabelBoxSums::with_tile_shift(&volume, &[1], 0).is_err());
        assert!(LabelBoxSums::with_tile_shift(&volume, &[1], 6).is_err());
    }
}
