//! `*_discrete_volume.gz`: the thesis's and the reference implementation's volume format.
//!
//! A gzip stream of little-endian binary: 3 × int32 (res_x, res_y, res_z), 3 × float64 bbox_min
//! (x, y, z) in mm, 3 × float64 bbox_max, then res_x·res_y·res_z uint8 labels, z slowest and
//! x fastest. Reading then writing reproduces the decompressed bytes exactly.

use crate::io::atomic::write_atomically;
use crate::{Error, Result};
use flate2::{Compression, GzBuilder, read::MultiGzDecoder};
use std::io::{BufReader, Read, Write};
use std::path::Path;

const HEADER_BYTES: usize = 3 * 4 + 6 * 8;

/// The header of a discrete volume, in array terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteHeader {
    /// Array shape (z, y, x): the header's (res_x, res_y, res_z) reversed.
    pub shape: [usize; 3],
    /// Bounding box corners in mm, (x, y, z).
    pub bbox_min_xyz: [f64; 3],
    pub bbox_max_xyz: [f64; 3],
}

/// Most bytes past the promised payload that are counted for the message before giving up.
const EXTRA_BYTES_COUNTED: u64 = 1 << 20;

/// Reads the header and the labels (z slowest, x fastest) of a discrete volume.
///
/// The gzip stream is inflated as a stream: the header first, whose label count (checked
/// arithmetic) is held to [`crate::limits::check_allocation`]; then exactly that many bytes; then
/// the stream must end. A stream that inflates to more than the header promises (a gzip bomb)
/// fails after at most [`EXTRA_BYTES_COUNTED`] more bytes, without holding them.
pub fn read_discrete_volume(path: &Path) -> Result<(DiscreteHeader, Vec<u8>)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut gz = MultiGzDecoder::new(BufReader::with_capacity(1 << 20, file));
    let gz_error = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => Error::format(path, "truncated gzip stream"),
        _ => Error::format(path, format!("not a valid gzip stream: {e}")),
    };
    let mut head = Vec::with_capacity(HEADER_BYTES);
    (&mut gz).take(HEADER_BYTES as u64).read_to_end(&mut head).map_err(gz_error)?;
    let (header, count) = decode_header(&head).map_err(|message| Error::format(path, message))?;
    crate::limits::check_allocation(
        &format!(
            "resolution (x, y, z) = {:?} needs {count} labels",
            [header.shape[2], header.shape[1], header.shape[0]]
        ),
        path,
        count as u128,
    )?;
    let mut labels = Vec::with_capacity(count);
    (&mut gz).take(count as u64).read_to_end(&mut labels).map_err(gz_error)?;
    let mut extra = 0u64;
    if labels.len() == count {
        extra = std::io::copy(&mut (&mut gz).take(EXTRA_BYTES_COUNTED + 1), &mut std::io::sink()).map_err(gz_error)?;
    }
    if labels.len() != count || extra > 0 {
        let res = [header.shape[2], header.shape[1], header.shape[0]];
        let payload = if extra > EXTRA_BYTES_COUNTED {
            format!("more than {} bytes", count as u64 + EXTRA_BYTES_COUNTED)
        } else {
            format!("{} bytes", labels.len() as u64 + extra)
        };
        return Err(Error::format(
            path,
            format!("header says {} × {} × {} = {count} labels but the payload has {payload}", res[0], res[1], res[2]),
        ));
    }
    Ok((header, labels))
}

/// The header of the decompressed bytes and the number of labels it promises.
fn decode_header(bytes: &[u8]) -> std::result::Result<(DiscreteHeader, usize), String> {
    if bytes.len() < HEADER_BYTES {
        return Err(format!("truncated header: {} bytes, the header alone needs {HEADER_BYTES}", bytes.len()));
    }
    let int = |i: usize| i32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().unwrap());
    let float = |i: usize| f64::from_le_bytes(bytes[12 + 8 * i..20 + 8 * i].try_into().unwrap());
    let res_xyz = [int(0), int(1), int(2)];
    if res_xyz.iter().any(|&r| r <= 0) {
        return Err(format!("resolution (x, y, z) = {res_xyz:?} must be positive"));
    }
    let min = [float(0), float(1), float(2)];
    let max = [float(3), float(4), float(5)];
    if !(0..3).all(|a| min[a].is_finite() && max[a].is_finite() && max[a] > min[a]) {
        return Err(format!(
            "inconsistent bounding box: min {min:?} mm, max {max:?} mm (need max > min on every axis)"
        ));
    }
    let Some(count) = res_xyz.iter().try_fold(1usize, |n, &r| n.checked_mul(r as usize)) else {
        return Err(format!("resolution (x, y, z) = {res_xyz:?} is too large"));
    };
    let shape = [res_xyz[2] as usize, res_xyz[1] as usize, res_xyz[0] as usize];
    Ok((DiscreteHeader { shape, bbox_min_xyz: min, bbox_max_xyz: max }, count))
}

/// The uncompressed bytes of a volume in the discrete format.
pub fn encode(header: &DiscreteHeader, labels: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_BYTES + labels.len());
    for r in [header.shape[2], header.shape[1], header.shape[0]] {
        out.extend_from_slice(&(r as i32).to_le_bytes());
    }
    for v in header.bbox_min_xyz.iter().chain(&header.bbox_max_xyz) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(labels);
    out
}

/// Writes a volume gzip-compressed (no file name, mtime 0, so the output is deterministic).
pub fn write_discrete_volume(path: &Path, header: &DiscreteHeader, labels: &[u8]) -> Result<()> {
    let shape = header.shape;
    let fits = shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d)) == Some(labels.len());
    if !fits || shape.iter().any(|&d| d == 0 || d > i32::MAX as usize) {
        return Err(Error::invalid(format!(
            "{}: shape {:?} with {} labels cannot be stored",
            path.display(),
            shape,
            labels.len()
        )));
    }
    let bytes = encode(header, labels);
    write_atomically(path, |w| {
        let mut gz = GzBuilder::new().mtime(0).write(w, Compression::new(6));
        gz.write_all(&bytes)?;
        gz.finish()?;
        Ok(())
    })
}
