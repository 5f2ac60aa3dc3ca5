//! `.npy` arrays (C order) with dtype and rank checks, atomic writes, and a block writer that
//! streams arrays too large to hold in memory.

use crate::io::atomic::{Transaction, create_temp_beside, persist, write_atomically};
use crate::{Error, Result};
use npyz::{AutoSerialize, Deserialize, Order, WriterBuilder};
use std::io::{BufReader, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// A dense C-order array read from a `.npy` file.
#[derive(Debug, Clone, PartialEq)]
pub struct Array<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

impl<T> Array<T> {
    pub fn new(shape: Vec<usize>, data: Vec<T>) -> Self {
        assert_eq!(shape.iter().product::<usize>(), data.len(), "shape does not match data length");
        Array { shape, data }
    }
}

/// numpy's name for an element type, without the byte-order character (`f4`, `u1`, `i4`, …).
fn type_code<T: AutoSerialize>() -> String {
    strip_byte_order(&T::default_dtype().descr())
}

fn strip_byte_order(descr: &str) -> String {
    // `DType::descr` is a Python literal with quotes: `'<f4'`.
    descr.trim_matches('\'').trim_start_matches(['<', '>', '|', '=']).to_string()
}

fn human_type(code: &str) -> &str {
    match code {
        "f4" => "float32",
        "f8" => "float64",
        "u1" => "uint8",
        "i4" => "int32",
        "i8" => "int64",
        "u2" => "uint16",
        "u4" => "uint32",
        "b1" => "bool",
        other => other,
    }
}

/// Most bytes a `.npy` header may have (numpy writes a few hundred; 4 MiB is generous).
pub const MAX_HEADER_BYTES: u64 = 4 << 20;

/// The byte offset of the data in a `.npy` file: checks the magic, the version and the header
/// length (at most [`MAX_HEADER_BYTES`] and inside the file) before anything reads the header.
fn data_offset(path: &Path, file: &mut std::fs::File, file_len: u64) -> Result<u64> {
    use std::io::Read;
    let mut prefix = [0u8; 12];
    let n = file.read(&mut prefix).map_err(|e| Error::io(path, e))?;
    let mut got = n;
    while got < prefix.len() {
        let m = file.read(&mut prefix[got..]).map_err(|e| Error::io(path, e))?;
        if m == 0 {
            break;
        }
        got += m;
    }
    if got < 10 || &prefix[..6] != b"\x93NUMPY" {
        return Err(Error::format(path, "not a valid .npy file: no .npy magic number (\\x93NUMPY)"));
    }
    let (start, header_len) = match prefix[6] {
        1 => (10u64, u16::from_le_bytes([prefix[8], prefix[9]]) as u64),
        2 | 3 if got >= 12 => (12u64, u32::from_le_bytes(prefix[8..12].try_into().unwrap()) as u64),
        v => return Err(Error::format(path, format!("not a valid .npy file: unsupported format version {v}"))),
    };
    if header_len > MAX_HEADER_BYTES {
        return Err(Error::format(
            path,
            format!("not a valid .npy file: header length {header_len} bytes is more than {MAX_HEADER_BYTES}"),
        ));
    }
    let end = start + header_len;
    if end > file_len {
        return Err(Error::format(
            path,
            format!(
                "not a valid .npy file: header length {header_len} bytes runs past the end of the {file_len}-byte file"
            ),
        ));
    }
    file.rewind().map_err(|e| Error::io(path, e))?;
    Ok(end)
}

/// Reads a C-order array whose dtype must be exactly `T` (byte order may differ).
///
/// The header is bounded before it is read; the data must be exactly what the shape says
/// (shape × item size, computed with checked arithmetic and held to
/// [`crate::limits::check_allocation`]), neither shorter nor longer.
pub fn read_array<T: AutoSerialize + Deserialize>(path: &Path) -> Result<Array<T>> {
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let data_start = data_offset(path, &mut file, file_len)?;
    let npy = npyz::NpyFile::new(BufReader::with_capacity(1 << 20, file))
        .map_err(|e| Error::format(path, format!("not a valid .npy file: {e}")))?;
    let want = type_code::<T>();
    let found = strip_byte_order(&npy.dtype().descr());
    if want != found {
        return Err(Error::format(
            path,
            format!("wrong dtype: expected {} ({want}), found {} ({found})", human_type(&want), human_type(&found)),
        ));
    }
    if npy.order() != Order::C && npy.shape().len() > 1 {
        return Err(Error::format(path, "array is in Fortran order; save it in C order (np.ascontiguousarray)"));
    }
    let item = std::mem::size_of::<T>() as u128;
    let type_name = human_type(&want).to_string();
    let dims = npy.shape().to_vec();
    let Some(count) = crate::limits::checked_product(dims.iter().map(|&d| d as u128)) else {
        return Err(Error::format(path, format!("shape {dims:?}: the element count overflows")));
    };
    let Some(expected_bytes) = count.checked_mul(item).filter(|&b| b <= u64::MAX as u128) else {
        return Err(Error::format(path, format!("shape {dims:?} of {type_name}: the data size overflows")));
    };
    if count > usize::MAX as u128 || dims.iter().any(|&d| d > usize::MAX as u64) {
        return Err(Error::format(path, format!("shape {dims:?} is too large to address")));
    }
    let actual_bytes = (file_len - data_start) as u128;
    if actual_bytes != expected_bytes {
        let why = if actual_bytes < expected_bytes { "truncated" } else { "extra data after the array" };
        return Err(Error::format(
            path,
            format!(
                "{why}: the header's shape {dims:?} of {type_name} needs {expected_bytes} bytes of data \
                 ({count} elements), the file has {actual_bytes}"
            ),
        ));
    }
    crate::limits::check_allocation(&format!("array of shape {dims:?} of {type_name}"), path, expected_bytes)?;
    let shape: Vec<usize> = dims.iter().map(|&d| d as usize).collect();
    let expected = count as usize;
    let data = npy.into_vec::<T>().map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => {
            Error::format(path, format!("truncated: the header promises {expected} elements of shape {shape:?}"))
        }
        _ => Error::format(path, format!("cannot read array data: {e}")),
    })?;
    if data.len() != expected {
        return Err(Error::format(path, format!("truncated: {} of {expected} elements", data.len())));
    }
    Ok(Array { shape, data })
}

/// Reads an array and checks its rank; `dims` entries of `Some(n)` must match exactly.
pub fn read_array_shaped<T: AutoSerialize + Deserialize>(path: &Path, dims: &[Option<usize>]) -> Result<Array<T>> {
    let array = read_array::<T>(path)?;
    let fits = array.shape.len() == dims.len() && array.shape.iter().zip(dims).all(|(&s, d)| d.is_none_or(|d| d == s));
    if !fits {
        let want: Vec<String> = dims.iter().map(|d| d.map_or("*".into(), |n| n.to_string())).collect();
        return Err(Error::format(
            path,
            format!("wrong shape: expected ({}), found {:?}", want.join(", "), array.shape),
        ));
    }
    Ok(array)
}

/// Which values a float array may hold when it is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finite {
    /// Every value finite: NaN or ±inf is an error (the default of every writer).
    Required,
    /// ±inf allowed, NaN still an error: mc-render's standard errors, where inf means fewer
    /// than 2 samples (docs/pipeline.md §8).
    AllowInfinity,
}

/// The count of values of `data` that `finite` does not allow and the flat index of the first;
/// `None` for a non-float `T` or when all are allowed.
fn disallowed<T: 'static>(data: &[T], finite: Finite) -> Option<(usize, usize)> {
    use std::any::Any;
    let bad = |x: &T| -> bool {
        let x = x as &dyn Any;
        let v = if let Some(v) = x.downcast_ref::<f32>() {
            *v as f64
        } else if let Some(v) = x.downcast_ref::<f64>() {
            *v
        } else {
            return false;
        };
        if finite == Finite::AllowInfinity { v.is_nan() } else { !v.is_finite() }
    };
    let id = std::any::TypeId::of::<T>();
    if id != std::any::TypeId::of::<f32>() && id != std::any::TypeId::of::<f64>() {
        return None;
    }
    let first = data.iter().position(bad)?;
    Some((data[first..].iter().filter(|x| bad(x)).count(), first))
}

/// `flat` as a C-order index into `shape`.
fn unravel(shape: &[usize], mut flat: usize) -> Vec<usize> {
    let mut index = vec![0; shape.len()];
    for (a, &n) in shape.iter().enumerate().rev() {
        if n > 0 {
            index[a] = flat % n;
            flat /= n;
        }
    }
    index
}

fn non_finite_error(path: &Path, shape: &[usize], count: usize, first: usize, finite: Finite) -> Error {
    let what = if finite == Finite::AllowInfinity { "NaN" } else { "NaN or infinite" };
    Error::invalid(format!(
        "{}: not written: {count} value(s) are {what}, the first at index {:?} (flat {first})",
        path.display(),
        unravel(shape, first)
    ))
}

fn check_array<T: 'static>(path: &Path, shape: &[usize], data: &[T], finite: Finite) -> Result<Vec<u64>> {
    let total: usize = shape.iter().product();
    if total != data.len() {
        return Err(Error::invalid(format!(
            "{}: shape {shape:?} holds {total} elements but {} were given",
            path.display(),
            data.len()
        )));
    }
    if let Some((count, first)) = disallowed(data, finite) {
        return Err(non_finite_error(path, shape, count, first, finite));
    }
    Ok(shape.iter().map(|&d| d as u64).collect())
}

fn encode<T: AutoSerialize + Clone>(w: &mut impl Write, shape: &[u64], data: &[T]) -> std::io::Result<()> {
    let mut writer = npyz::WriteOptions::<T>::new().default_dtype().shape(shape).writer(w).begin_nd()?;
    writer.extend(data.iter().cloned())?;
    writer.finish()
}

/// Writes a C-order array atomically. A float array holding NaN or ±inf is refused (nothing is
/// written), naming the count and the first index.
pub fn write_array<T: AutoSerialize + Clone + 'static>(path: &Path, shape: &[usize], data: &[T]) -> Result<()> {
    write_array_checked(path, shape, data, Finite::Required)
}

/// [`write_array`] with the given rule for non-finite values.
pub fn write_array_checked<T: AutoSerialize + Clone + 'static>(
    path: &Path,
    shape: &[usize],
    data: &[T],
    finite: Finite,
) -> Result<()> {
    let shape_u64 = check_array(path, shape, data, finite)?;
    write_atomically(path, |w| encode(w, &shape_u64, data))
}

/// [`write_array_checked`] as one file of `tx` (renamed when the transaction commits).
pub fn write_array_in<T: AutoSerialize + Clone + 'static>(
    tx: &mut Transaction,
    path: &Path,
    shape: &[usize],
    data: &[T],
    finite: Finite,
) -> Result<()> {
    let shape_u64 = check_array(path, shape, data, finite)?;
    tx.write(path, |w| encode(w, &shape_u64, data))
}

/// The `.npy` header of a C-order float32 array of `shape`: what precedes its data, in a file or in
/// a stream.
pub fn f32_header(shape: &[usize]) -> std::io::Result<Vec<u8>> {
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut header = Vec::new();
    npyz::WriteOptions::new_header_only()
        .dtype(f32::default_dtype())
        .shape(&shape)
        .writer(&mut header)
        .write_header_only()?;
    Ok(header)
}

/// Streams a large float32 array to disk block by block, at any offsets, in any order.
///
/// The header is written first and the file is sized up front; [`Self::finish`] renames it onto
/// the destination. Dropping the writer without finishing removes the temporary file. NaN or
/// ±inf in any block makes [`Self::finish`] fail (with the count and the first index) and
/// remove the temporary.
pub struct NpyBlockWriter {
    path: PathBuf,
    temp: tempfile::NamedTempFile,
    data_start: u64,
    len: u64,
    shape: Vec<usize>,
    /// Non-finite values written so far and the least flat index among them.
    non_finite: (usize, usize),
}

impl NpyBlockWriter {
    pub fn create(path: &Path, shape: &[usize]) -> Result<Self> {
        let mut temp = create_temp_beside(path)?;
        let header = f32_header(shape).map_err(|e| Error::io(path, e))?;
        let len: u64 = shape.iter().map(|&d| d as u64).product();
        let file = temp.as_file_mut();
        file.write_all(&header).map_err(|e| Error::io(path, e))?;
        file.set_len(header.len() as u64 + 4 * len).map_err(|e| Error::io(path, e))?;
        Ok(NpyBlockWriter {
            path: path.to_path_buf(),
            temp,
            data_start: header.len() as u64,
            len,
            shape: shape.to_vec(),
            non_finite: (0, usize::MAX),
        })
    }

    /// Writes `values` starting at flat element index `offset`.
    pub fn write_block(&mut self, offset: usize, values: &[f32]) -> Result<()> {
        if offset as u64 + values.len() as u64 > self.len {
            return Err(Error::invalid(format!("{}: block past the end of the array", self.path.display())));
        }
        if let Some((count, first)) = disallowed(values, Finite::Required) {
            self.non_finite.0 += count;
            self.non_finite.1 = self.non_finite.1.min(offset + first);
        }
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let file = self.temp.as_file_mut();
        file.seek(SeekFrom::Start(self.data_start + 4 * offset as u64)).map_err(|e| Error::io(&self.path, e))?;
        file.write_all(&bytes).map_err(|e| Error::io(&self.path, e))
    }

    pub fn finish(self) -> Result<()> {
        let (count, first) = self.non_finite;
        if count > 0 {
            return Err(non_finite_error(&self.path, &self.shape, count, first, Finite::Required));
        }
        persist(self.temp, &self.path)
    }
}
