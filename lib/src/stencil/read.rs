//! Streams a `PREFIX_stencils.npy` block by block (the file of a large object does not need to fit
//! in memory), checking its header, its length and that every value is finite.

use super::{StencilFiles, VALUES_PER_VOXEL, stencils_shape};
use crate::surface::Positions;
use crate::{Error, Result};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

pub struct StencilReader {
    path: PathBuf,
    reader: BufReader<File>,
    voxels: usize,
    done: usize,
    bytes: Vec<u8>,
}

impl StencilReader {
    /// Opens `PREFIX_stencils.npy`: float32 (N ≥ 1, 3, 9, 9, 3, 6, 2), C order, with its companion
    /// `PREFIX_positions.npy`, which must exist and have the same N.
    pub fn open(prefix: &Path) -> Result<Self> {
        let files = StencilFiles::new(prefix);
        let path = files.stencils;
        let file = File::open(&path).map_err(|e| Error::io(&path, e))?;
        let npy = npyz::NpyFile::new(BufReader::with_capacity(1 << 22, file))
            .map_err(|e| Error::format(&path, format!("not a valid .npy file: {e}")))?;
        let descr = npy.dtype().descr();
        let descr = descr.trim_matches('\'');
        if descr != "<f4" {
            return Err(Error::format(
                &path,
                format!("wrong dtype: expected little-endian float32 (<f4), found {descr}"),
            ));
        }
        if npy.order() != npyz::Order::C {
            return Err(Error::format(&path, "array is in Fortran order; save it in C order"));
        }
        let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
        let n = shape.first().copied().unwrap_or(0);
        if shape != stencils_shape(n) || n == 0 {
            return Err(Error::format(
                &path,
                format!("wrong shape: expected (N ≥ 1, 3, 9, 9, 3, 6, 2) stencils, found {shape:?}"),
            ));
        }
        if !files.positions.exists() {
            return Err(Error::format(
                &files.positions,
                format!(
                    "missing: the positions of the {n} stencils in {} (query-stencils writes both)",
                    path.display()
                ),
            ));
        }
        let positions = Positions::read(&files.positions, None)?;
        if positions.len() != n {
            return Err(Error::format(
                &files.positions,
                format!("{} positions for {n} stencils in {}", positions.len(), path.display()),
            ));
        }
        Ok(StencilReader { path, reader: npy.into_inner(), voxels: n, done: 0, bytes: Vec::new() })
    }

    /// N, the number of voxels.
    pub fn len(&self) -> usize {
        self.voxels
    }

    pub fn is_empty(&self) -> bool {
        self.voxels == 0
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads the next up to `voxels` voxels' stencils into `out` (resized to voxels ×
    /// [`VALUES_PER_VOXEL`]); returns how many were read (0 at the end).
    pub fn read_block(&mut self, voxels: usize, out: &mut Vec<f32>) -> Result<usize> {
        let count = voxels.min(self.voxels - self.done);
        let values = count * VALUES_PER_VOXEL;
        self.bytes.resize(values * 4, 0);
        self.reader.read_exact(&mut self.bytes).map_err(|e| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => {
                Error::format(&self.path, format!("truncated: the header promises {} voxels' stencils", self.voxels))
            }
            _ => Error::io(&self.path, e),
        })?;
        out.clear();
        out.extend(self.bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])));
        if let Some(i) = out.iter().position(|v| !v.is_finite()) {
            return Err(Error::format(
                &self.path,
                format!("non-finite value {} in the stencil of voxel {}", out[i], self.done + i / VALUES_PER_VOXEL),
            ));
        }
        self.done += count;
        Ok(count)
    }
}
