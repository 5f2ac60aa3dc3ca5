//! Streams stencils block by block, from a `PREFIX_stencils.npy` file or from a stream (standard
//! input, `rpnn-predict --stencils -`), so that the stencils of a large object never need to fit
//! in memory. Checks the header, that the data is exactly as long as the header says (cut short or
//! followed by extra bytes is an error naming the file or stream), and that every value is finite.

use super::{StencilFiles, VALUES_PER_VOXEL, stencils_shape};
use crate::surface::Positions;
use crate::{Error, Result};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

pub struct StencilReader {
    /// The file, or the stream's name (e.g. "standard input"), for errors.
    path: PathBuf,
    reader: Box<dyn Read + Send>,
    voxels: usize,
    done: usize,
    bytes: Vec<u8>,
    /// Whether data may follow the voxels read (after [`Self::restrict`]): then the end is not
    /// checked for extra bytes.
    trailing: bool,
}

/// Name of standard input in errors and logs.
pub const STDIN_NAME: &str = "standard input";

/// The longest `.npy` header text accepted (the stencils' is about 128 bytes).
const MAX_HEADER_TEXT: usize = 1 << 16;

impl StencilReader {
    /// Opens `PREFIX_stencils.npy`: float32 (N ≥ 1, 3, 9, 9, 3, 6, 2), C order, with its companion
    /// `PREFIX_positions.npy`, which must exist and have the same N.
    pub fn open(prefix: &Path) -> Result<Self> {
        let files = StencilFiles::new(prefix);
        let path = files.stencils;
        let file = File::open(&path).map_err(|e| Error::io(&path, e))?;
        let file_len = file.metadata().map_err(|e| Error::io(&path, e))?.len();
        let (reader, n, header_len) = Self::header(&path, Box::new(BufReader::with_capacity(1 << 22, file)))?;
        let expected = (n as u128) * (VALUES_PER_VOXEL as u128) * 4 + header_len as u128;
        if file_len as u128 != expected {
            return Err(Error::format(
                &path,
                format!(
                    "{} bytes, but the header's {n} voxels' stencils take {expected} bytes ({})",
                    file_len,
                    if (file_len as u128) < expected { "truncated" } else { "extra data after the array" }
                ),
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
        Ok(StencilReader { path, reader, voxels: n, done: 0, bytes: Vec::new(), trailing: false })
    }

    /// Reads a stencils `.npy` from a stream, in the order query-stencils wrote it (there are no
    /// positions beside a stream: they are the writer's `--positions`). `name` names it in errors.
    pub fn from_stream(name: &str, stream: Box<dyn Read + Send>) -> Result<Self> {
        let path = PathBuf::from(name);
        let (reader, n, _) = Self::header(&path, Box::new(BufReader::with_capacity(1 << 22, stream)))?;
        Ok(StencilReader { path, reader, voxels: n, done: 0, bytes: Vec::new(), trailing: false })
    }

    /// Standard input, for `--stencils -`.
    pub fn stdin() -> Result<Self> {
        Self::from_stream(STDIN_NAME, Box::new(std::io::stdin()))
    }

    /// Parses and checks the header; returns the reader positioned at the data, N and the
    /// header's length in bytes. The header's own length field is checked before the header is
    /// read (a stream cannot be measured beforehand).
    fn header(path: &Path, mut reader: Box<dyn Read + Send>) -> Result<(Box<dyn Read + Send>, usize, u64)> {
        let short = |e: std::io::Error| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => Error::format(path, "cut short inside the .npy header"),
            _ => Error::io(path, e),
        };
        let mut bytes = vec![0u8; 8];
        reader.read_exact(&mut bytes).map_err(short)?;
        if &bytes[..6] != b"\x93NUMPY" {
            return Err(Error::format(path, "not a .npy stream of stencils (no \\x93NUMPY magic)"));
        }
        let text_len = match bytes[6] {
            1 => {
                let mut len = [0u8; 2];
                reader.read_exact(&mut len).map_err(short)?;
                bytes.extend_from_slice(&len);
                u16::from_le_bytes(len) as usize
            }
            2 | 3 => {
                let mut len = [0u8; 4];
                reader.read_exact(&mut len).map_err(short)?;
                bytes.extend_from_slice(&len);
                u32::from_le_bytes(len) as usize
            }
            v => return Err(Error::format(path, format!("unknown .npy format version {v}"))),
        };
        if text_len > MAX_HEADER_TEXT {
            return Err(Error::format(
                path,
                format!(
                    "a .npy header of {text_len} bytes (a stencil header takes about 128; at most {MAX_HEADER_TEXT})"
                ),
            ));
        }
        let prefix = bytes.len();
        bytes.resize(prefix + text_len, 0);
        reader.read_exact(&mut bytes[prefix..]).map_err(short)?;
        let npy = npyz::NpyFile::new(std::io::Cursor::new(&bytes))
            .map_err(|e| Error::format(path, format!("not a valid .npy header of stencils: {e}")))?;
        let descr = npy.dtype().descr();
        let descr = descr.trim_matches('\'');
        if descr != "<f4" {
            return Err(Error::format(
                path,
                format!("wrong dtype: expected little-endian float32 (<f4), found {descr}"),
            ));
        }
        if npy.order() != npyz::Order::C {
            return Err(Error::format(path, "array is in Fortran order; save it in C order"));
        }
        let shape: Vec<u64> = npy.shape().to_vec();
        let n = shape.first().copied().unwrap_or(0);
        let fits = usize::try_from(n).is_ok_and(|n| shape == stencils_shape(n).map(|d| d as u64));
        if !fits || n == 0 {
            return Err(Error::format(
                path,
                format!("wrong shape: expected (N ≥ 1, 3, 9, 9, 3, 6, 2) stencils, found {shape:?}"),
            ));
        }
        Ok((reader, n as usize, bytes.len() as u64))
    }

    /// N, the number of voxels.
    pub fn len(&self) -> usize {
        self.voxels
    }

    pub fn is_empty(&self) -> bool {
        self.voxels == 0
    }

    /// The file, or the stream's name.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Keeps only the voxels `range` of the remaining ones: skips (reads past) those before it, and
    /// ends after it, as if the stencils held those voxels alone (`rpnn-predict --shard`).
    pub fn restrict(&mut self, range: std::ops::Range<usize>) -> Result<()> {
        let remaining = self.voxels - self.done;
        if range.start > range.end || range.end > remaining {
            return Err(Error::invalid(format!("{}: voxels {range:?} of {remaining}", self.path.display())));
        }
        let skip = (range.start * VALUES_PER_VOXEL * 4) as u64;
        let copied = std::io::copy(&mut (&mut self.reader).take(skip), &mut std::io::sink())
            .map_err(|e| Error::io(&self.path, e))?;
        if copied != skip {
            return Err(Error::format(
                &self.path,
                format!("cut short: the header promises {} voxels' stencils", self.voxels),
            ));
        }
        self.done = 0;
        self.voxels = range.len();
        self.trailing = true;
        Ok(())
    }

    /// Reads the next up to `voxels` voxels' stencils into `out` (resized to voxels ×
    /// [`VALUES_PER_VOXEL`]); returns how many were read (0 at the end). At the end, a stream must
    /// end too: a byte after the last stencil is an error.
    pub fn read_block(&mut self, voxels: usize, out: &mut Vec<f32>) -> Result<usize> {
        let count = voxels.min(self.voxels - self.done);
        if count == 0 && self.trailing {
            return Ok(0);
        }
        if count == 0 {
            let mut extra = [0u8; 1];
            return match self.reader.read(&mut extra) {
                Ok(0) => Ok(0),
                Ok(_) => Err(Error::format(
                    &self.path,
                    format!("extra data after the {} voxels' stencils that the header promises", self.voxels),
                )),
                Err(e) => Err(Error::io(&self.path, e)),
            };
        }
        let values = count * VALUES_PER_VOXEL;
        self.bytes.resize(values * 4, 0);
        self.reader.read_exact(&mut self.bytes).map_err(|e| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => Error::format(
                &self.path,
                format!(
                    "cut short: the header promises {} voxels' stencils, and the data ends within voxel {}",
                    self.voxels, self.done
                ),
            ),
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
