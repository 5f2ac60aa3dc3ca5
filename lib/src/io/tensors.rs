//! Named float32 tensors in safetensors files (model weights), written atomically and read with
//! errors that name the file and the tensor. One reader and writer for every model folder.

use crate::io::atomic::write_atomically;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Writes `tensors` (name, shape, values) as float32 with `metadata` in the header.
pub fn write_f32_tensors(
    path: &Path,
    tensors: &[(String, Vec<usize>, &[f32])],
    metadata: &[(&str, &str)],
) -> Result<()> {
    let bytes: Vec<Vec<u8>> =
        tensors.iter().map(|(_, _, v)| v.iter().flat_map(|x| x.to_le_bytes()).collect()).collect();
    let mut views = Vec::with_capacity(tensors.len());
    for ((name, shape, _), b) in tensors.iter().zip(&bytes) {
        let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), b)
            .map_err(|e| Error::invalid(format!("{}: tensor {name}: {e}", path.display())))?;
        views.push((name.clone(), view));
    }
    let info = metadata.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    let blob = safetensors::serialize(views, Some(info))
        .map_err(|e| Error::invalid(format!("{}: cannot serialise the weights: {e}", path.display())))?;
    write_atomically(path, |w| std::io::Write::write_all(w, &blob))
}

/// A safetensors file read into memory.
pub struct TensorFile {
    path: PathBuf,
    blob: Vec<u8>,
}

/// Most bytes a safetensors JSON header may have (the safetensors crate's own cap).
pub const MAX_HEADER_BYTES: u64 = 100_000_000;

impl TensorFile {
    /// Reads the file after holding its size to [`crate::limits::check_allocation`] and checking the
    /// header length (at most [`MAX_HEADER_BYTES`], inside the file); the tensors' offsets are
    /// checked against the data by the parser, their sizes again by [`Self::read_into`].
    pub fn open(path: &Path) -> Result<Self> {
        let len = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
        crate::limits::check_allocation("safetensors file", path, len as u128)?;
        let blob = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        if blob.len() < 8 {
            return Err(Error::format(
                path,
                format!("not a safetensors file: {} bytes, shorter than the 8-byte header length", blob.len()),
            ));
        }
        let header_len = u64::from_le_bytes(blob[..8].try_into().unwrap());
        let file_len = blob.len() as u64;
        if header_len > MAX_HEADER_BYTES || header_len.checked_add(8).is_none_or(|end| end > file_len) {
            return Err(Error::format(
                path,
                format!(
                    "not a safetensors file: header length {header_len} bytes does not fit in the {file_len}-byte \
                     file (at most {MAX_HEADER_BYTES})"
                ),
            ));
        }
        let file = TensorFile { path: path.to_path_buf(), blob };
        file.parse()?;
        Ok(file)
    }

    fn parse(&self) -> Result<safetensors::SafeTensors<'_>> {
        safetensors::SafeTensors::deserialize(&self.blob)
            .map_err(|e| Error::format(&self.path, format!("not a safetensors file: {e}")))
    }

    pub fn names(&self) -> Result<Vec<String>> {
        Ok(self.parse()?.names().into_iter().map(|n| n.to_string()).collect())
    }

    /// Copies tensor `name`, which must be float32 of `shape`, into `dst`; rejects non-finite values.
    pub fn read_into(&self, name: &str, shape: &[usize], dst: &mut [f32]) -> Result<()> {
        let st = self.parse()?;
        let t = st.tensor(name).map_err(|e| Error::format(&self.path, format!("tensor {name}: {e}")))?;
        if t.dtype() != safetensors::Dtype::F32 || t.shape() != shape {
            return Err(Error::format(
                &self.path,
                format!(
                    "tensor {name}: expected F32 {shape:?} (kernels are (in, out)), found {:?} {:?}",
                    t.dtype(),
                    t.shape()
                ),
            ));
        }
        let want = crate::limits::checked_product(shape.iter().map(|&d| d as u128)).and_then(|n| n.checked_mul(4));
        if want != Some(t.data().len() as u128) || dst.len() as u128 * 4 != t.data().len() as u128 {
            return Err(Error::format(
                &self.path,
                format!("tensor {name}: {} bytes of data, shape {shape:?} of F32 needs {want:?}", t.data().len()),
            ));
        }
        for (d, src) in dst.iter_mut().zip(t.data().chunks_exact(4)) {
            *d = f32::from_le_bytes([src[0], src[1], src[2], src[3]]);
        }
        if let Some(i) = dst.iter().position(|v| !v.is_finite()) {
            return Err(Error::format(&self.path, format!("tensor {name}: element {i} is {}", dst[i])));
        }
        Ok(())
    }
}
