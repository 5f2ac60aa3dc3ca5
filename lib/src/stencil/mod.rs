//! The appearance network's hierarchical stencils (Rittig et al. 2021; docs/rpnn.md §2,
//! docs/pipeline.md §7), in the thesis's three-file form.
//!
//! For each surface voxel c = (z, y, x) and colour channel, 9 levels l = 0…8 with kernel k = 2^l;
//! each level is a grid of 9 × 3 × 6 cells (z, y, x) of k × k × k voxels. On an axis with P cells
//! the level starts at `start = c − floor(P·k/2)` and cell i covers voxels
//! `[start + i·k, start + (i+1)·k)`. Each cell holds (σs, σa) of that channel. The positions are
//! already *material* surface voxels (those of `surface-voxels`), so they are used as the stencil
//! centre directly: the reference's inner-voxel search (docs/rpnn.md §2.5) is not needed.
//!
//! Sources of the cell values:
//!
//! - [`BoxStencils`] (Config A, `--source box`): the exact box mean over the cell's k³ voxels,
//!   zero outside the volume, divided by the full k³, from the exact integer label counts of
//!   [`LabelBoxSums`](crate::filters::box_sum::LabelBoxSums) combined with the materials' (σs, σa)
//!   in f64 and rounded once to f32;
//! - [`GaussStencils`] (Config B, `--source gauss`): the Gaussian pyramid of `blur-pyramid`
//!   sampled at the cell's centre. Stencil level l uses pyramid level l, whose SD is k/2 = 2^(l−1)
//!   voxels (0 at l = 0; thesis §3.2: "half of the box kernel radius"). The centre of a cell with
//!   even k lies on a voxel corner, so the level is sampled by trilinear interpolation at the exact
//!   centre (the mean of the 2 × 2 × 2 voxels around it); at k = 1 the centre is a voxel centre
//!   and the sample is that voxel. Centres outside the volume are clamped per axis to the nearest
//!   edge voxel's centre (thesis §3.2), before interpolating;
//! - [`CompactGaussStencils`] (Config B, `--source gauss-compact`): the same cells from a pyramid
//!   built in memory from the volume at the resolution each level's blur allows and only where
//!   the given positions' stencils look (exact at the levels stored at full resolution, cubic
//!   interpolation at the coarser ones; see its module);
//! - [`RepnetStencils`](crate::repnet::RepnetStencils) (Config C, `--source repnet`, in the
//!   representation module, which depends on this one): the representation networks of the three
//!   channels at the cells' centres with each level's attenuation (see its module).
//!
//! Files (docs/pipeline.md §7, thesis Appendix A.2), written in this order, each atomically:
//! `PREFIX_stencils.npy` float32 (N, 3 channels, 9 levels, 9, 3, 6, 2) with last axis (σs, σa),
//! `PREFIX_positions.npy` int32 (N, 3) (z, y, x), and last `PREFIX_out_shape.npy` int64 (3,), the
//! volume's shape (z, y, x).

mod boxes;
mod gauss;
mod gauss_compact;
mod read;

pub use boxes::BoxStencils;
pub use gauss::GaussStencils;
pub use gauss_compact::{
    CompactGaussStencils, DEFAULT_QUALITY as COMPACT_DEFAULT_QUALITY, MAX_QUALITY as COMPACT_MAX_QUALITY,
};
pub use read::StencilReader;

use crate::filters::pyramid::LEVELS;
use crate::io::npy::{self, NpyBlockWriter};
use crate::materials::CHANNELS;
use crate::surface::Positions;
use crate::{Error, Result};
use indicatif::ProgressBar;
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Cells per axis (z, y, x) of every level.
pub const PATCH: [usize; 3] = [9, 3, 6];
/// Cells per level.
pub const CELLS: usize = PATCH[0] * PATCH[1] * PATCH[2];
/// Values per cell: (σs, σa).
pub const VALUES_PER_CELL: usize = 2;
/// Floats per (voxel, channel): 9 levels × 162 cells × 2 = 2,916.
pub const VALUES_PER_CHANNEL: usize = LEVELS * CELLS * VALUES_PER_CELL;
/// Floats per voxel, all three channels: 8,748.
pub const VALUES_PER_VOXEL: usize = CHANNELS * VALUES_PER_CHANNEL;

/// Shape of the stencil array for `n` voxels: (N, 3, 9, 9, 3, 6, 2).
pub fn stencils_shape(n: usize) -> [usize; 7] {
    [n, CHANNELS, LEVELS, PATCH[0], PATCH[1], PATCH[2], VALUES_PER_CELL]
}

/// Edge of a level's cells in voxels: k = 2^l.
pub fn kernel(level: usize) -> i64 {
    1 << level
}

/// First voxel of a level on one axis: c − floor(P·k/2) (docs/rpnn.md §2.2).
pub fn level_start(centre: i64, cells: usize, level: usize) -> i64 {
    centre - (cells as i64 * kernel(level)).div_euclid(2)
}

/// Flat index of value `v` of cell (z, y, x) of `level` and `channel` inside one voxel's stencil.
#[inline]
pub fn value_index(channel: usize, level: usize, cell: [usize; 3], v: usize) -> usize {
    ((((channel * LEVELS + level) * PATCH[0] + cell[0]) * PATCH[1] + cell[1]) * PATCH[2] + cell[2]) * VALUES_PER_CELL
        + v
}

/// Something that fills one voxel's stencils (all channels and levels, [`VALUES_PER_VOXEL`] floats
/// in the file's order) for a centre inside the volume.
pub trait StencilSource: Sync + Send {
    fn fill(&self, centre: [usize; 3], out: &mut [f32]);
    /// The stencils of several centres, [`VALUES_PER_VOXEL`] floats each in their order: the same
    /// values as `fill` of each, which a source may compute faster together.
    fn fill_group(&self, centres: &[[usize; 3]], out: &mut [f32]) {
        for (&centre, out) in centres.iter().zip(out.chunks_exact_mut(VALUES_PER_VOXEL)) {
            self.fill(centre, out);
        }
    }
    /// Bytes of the tables built for the queries, where the source builds any (box: the label-count tables).
    fn table_bytes(&self) -> Option<usize> {
        None
    }
}

/// The three output paths of a prefix: `PREFIX_stencils.npy`, `PREFIX_positions.npy`,
/// `PREFIX_out_shape.npy`.
pub struct StencilFiles {
    pub stencils: PathBuf,
    pub positions: PathBuf,
    pub out_shape: PathBuf,
}

impl StencilFiles {
    pub fn new(prefix: &Path) -> Self {
        let with = |suffix: &str| {
            let mut name = prefix.as_os_str().to_os_string();
            name.push(suffix);
            PathBuf::from(name)
        };
        StencilFiles {
            stencils: with("_stencils.npy"),
            positions: with("_positions.npy"),
            out_shape: with("_out_shape.npy"),
        }
    }
}

/// Reads surface positions ([`Positions::read`] against `shape`), N ≥ 1, as array indices.
pub fn read_positions(path: &Path, shape: [usize; 3]) -> Result<Vec<[usize; 3]>> {
    let positions = Positions::read(path, Some(shape))?;
    if positions.is_empty() {
        return Err(Error::format(path, "no positions (the array is empty)"));
    }
    Ok(positions.indices())
}

/// Voxels per block handed to the workers and written at once (35 kB each, 18 MB a block).
const BLOCK: usize = 512;
/// Consecutive positions handed to one `fill_group` (neighbours on the surface share table reads).
const FILL_GROUP: usize = 8;

/// Where [`write_stencils`] puts the stencils.
pub enum StencilOutput<'a> {
    /// The three files of a prefix, each written atomically.
    Files(&'a Path),
    /// The stencils' `.npy` alone, written in order to a stream (`query-stencils -o -` to
    /// standard output, read by `rpnn-predict --stencils -`), named `name` in errors. The positions
    /// are the caller's: the rows come in their order.
    Stream { name: &'a str, writer: &'a mut (dyn Write + Send) },
}

/// Where the ordered blocks of values go: a file written at offsets, or a stream.
enum Sink<'a> {
    File(NpyBlockWriter),
    Stream { name: &'a str, writer: &'a mut (dyn Write + Send) },
}

impl Sink<'_> {
    fn write(&mut self, offset: usize, values: &[f32]) -> Result<()> {
        match self {
            Sink::File(file) => file.write_block(offset, values),
            Sink::Stream { name, writer } => {
                let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
                writer.write_all(&bytes).map_err(|e| Error::io(*name, e))
            }
        }
    }

    fn finish(self) -> Result<()> {
        match self {
            Sink::File(file) => file.finish(),
            Sink::Stream { name, writer } => writer.flush().map_err(|e| Error::io(name, e)),
        }
    }
}

/// Computes the stencils of `positions` from `source` and writes them to `output`: for a prefix,
/// the stencils, then the positions, then the out shape, each atomically, and on error nothing new
/// is left; for a stream, the stencils' `.npy`, whose end is missing if it fails part way (the
/// reader reports it as cut short).
pub fn write_stencils(
    output: StencilOutput,
    shape: [usize; 3],
    positions: &[[usize; 3]],
    source: &dyn StencilSource,
    progress: &ProgressBar,
) -> Result<()> {
    let n = positions.len();
    let (sink, prefix) = match output {
        StencilOutput::Files(prefix) => {
            (Sink::File(NpyBlockWriter::create(&StencilFiles::new(prefix).stencils, &stencils_shape(n))?), Some(prefix))
        }
        StencilOutput::Stream { name, writer } => {
            let header = npy::f32_header(&stencils_shape(n)).map_err(|e| Error::io(name, e))?;
            writer.write_all(&header).map_err(|e| Error::io(name, e))?;
            (Sink::Stream { name, writer }, None)
        }
    };
    // The workers fill one block while a writer thread stores the previous one.
    let (to_writer, blocks) = std::sync::mpsc::sync_channel::<(usize, Vec<f32>)>(1);
    let (recycle, spare) = std::sync::mpsc::channel::<Vec<f32>>();
    let sink = std::thread::scope(|scope| -> Result<Sink> {
        let thread = scope.spawn(move || -> Result<Sink> {
            let mut sink = sink;
            for (offset, buffer) in blocks {
                sink.write(offset, &buffer)?;
                let _ = recycle.send(buffer);
            }
            Ok(sink)
        });
        let mut failure = None;
        for (b, block) in positions.chunks(BLOCK).enumerate() {
            let mut buffer = spare.try_recv().unwrap_or_default();
            buffer.resize(block.len() * VALUES_PER_VOXEL, 0.0);
            fill_in_parallel(source, block, &mut buffer);
            if let Some(i) = buffer.iter().position(|v| !v.is_finite()) {
                let voxel = b * BLOCK + i / VALUES_PER_VOXEL;
                failure = Some(Error::invalid(format!(
                    "the stencil of position {voxel} {:?} holds a non-finite value",
                    positions[voxel]
                )));
                break;
            }
            if to_writer.send((b * BLOCK * VALUES_PER_VOXEL, buffer)).is_err() {
                break; // the writer failed; its error is reported below
            }
            progress.inc(block.len() as u64);
        }
        drop(to_writer);
        let written = thread.join().expect("the stencil writer thread panicked");
        match failure {
            Some(e) => Err(e),
            None => written,
        }
    })?;
    sink.finish()?;
    let Some(prefix) = prefix else { return Ok(()) };
    let files = StencilFiles::new(prefix);
    let rows: Vec<[i32; 3]> = positions.iter().map(|p| p.map(|v| v as i32)).collect();
    let rest = Positions::write(&files.positions, &rows).and_then(|()| {
        let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
        npy::write_array(&files.out_shape, &[3], &dims)
    });
    if rest.is_err() {
        let _ = std::fs::remove_file(&files.stencils);
        let _ = std::fs::remove_file(&files.positions);
    }
    rest
}

/// Computes the stencils of `positions` in memory, (N × [`VALUES_PER_VOXEL`]) floats.
pub fn compute_stencils(positions: &[[usize; 3]], source: &dyn StencilSource) -> Vec<f32> {
    let mut out = vec![0f32; positions.len() * VALUES_PER_VOXEL];
    fill_in_parallel(source, positions, &mut out);
    out
}

/// Fills `out` (N × [`VALUES_PER_VOXEL`]) with the stencils of `positions`, groups of
/// [`FILL_GROUP`] consecutive positions to a worker.
fn fill_in_parallel(source: &dyn StencilSource, positions: &[[usize; 3]], out: &mut [f32]) {
    out.par_chunks_mut(FILL_GROUP * VALUES_PER_VOXEL)
        .zip(positions.par_chunks(FILL_GROUP))
        .for_each(|(o, group)| source.fill_group(group, o));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_extents_match_the_reference_table() {
        // docs/rpnn.md §2.2: offsets of each level's extent relative to c.
        let table: [(i64, [i64; 3], [i64; 3]); 4] = [
            (1, [-4, -1, -3], [5, 2, 3]),
            (2, [-9, -3, -6], [9, 3, 6]),
            (4, [-18, -6, -12], [18, 6, 12]),
            (256, [-1152, -384, -768], [1152, 384, 768]),
        ];
        for (k, lo, hi) in table {
            let level = k.trailing_zeros() as usize;
            for a in 0..3 {
                let start = level_start(100, PATCH[a], level) - 100;
                assert_eq!(start, lo[a], "k {k} axis {a} start");
                assert_eq!(start + PATCH[a] as i64 * k, hi[a], "k {k} axis {a} end");
            }
        }
    }

    #[test]
    fn value_index_is_c_order() {
        assert_eq!(value_index(0, 0, [0, 0, 1], 0), 2);
        assert_eq!(value_index(0, 1, [0, 0, 0], 0), CELLS * 2);
        assert_eq!(value_index(2, 8, [8, 2, 5], 1), VALUES_PER_VOXEL - 1);
    }

    #[test]
    fn prefixes_name_the_three_files() {
        let f = StencilFiles::new(Path::new("/tmp/a/b"));
        assert_eq!(f.stencils, Path::new("/tmp/a/b_stencils.npy"));
        assert_eq!(f.positions, Path::new("/tmp/a/b_positions.npy"));
        assert_eq!(f.out_shape, Path::new("/tmp/a/b_out_shape.npy"));
    }
}
