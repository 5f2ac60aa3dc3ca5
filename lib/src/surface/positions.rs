//! Surface-voxel positions as the pipeline's files hold them (`positions.npy` of `surface-voxels`,
//! the training sets' `<id>_positions.npy`, the stencils' `PREFIX_positions.npy`): int32 (N, 3),
//! one (z, y, x) voxel index per row. One reader checks what every consumer needs.

use crate::io::npy;
use crate::{Error, Result};
use std::path::Path;

/// Voxel positions (z, y, x), every coordinate ≥ 0 (and, where read against a volume, inside it).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Positions {
    pub rows: Vec<[i32; 3]>,
}

impl Positions {
    /// Reads an int32 (N, 3) array whose coordinates are all ≥ 0; with `within`, each position
    /// must also lie inside a volume of that shape (z, y, x). N may be 0. Errors name the file, and
    /// for a bad position, its row.
    pub fn read(path: &Path, within: Option<[usize; 3]>) -> Result<Positions> {
        let array = npy::read_array_shaped::<i32>(path, &[None, Some(3)])?;
        let rows: Vec<[i32; 3]> = array.data.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
        for (row, p) in rows.iter().enumerate() {
            let why = if p.iter().any(|&c| c < 0) {
                "coordinates must be >= 0".to_string()
            } else {
                match within {
                    Some(shape) if p.iter().zip(&shape).any(|(&c, &n)| c as usize >= n) => {
                        format!("outside the volume of shape (z, y, x) {shape:?}")
                    }
                    _ => continue,
                }
            };
            return Err(Error::format(path, format!("row {row}: position (z, y, x) {p:?} is out of range: {why}")));
        }
        Ok(Positions { rows })
    }

    /// Writes `rows` as int32 (N, 3) (atomically).
    pub fn write(path: &Path, rows: &[[i32; 3]]) -> Result<()> {
        let flat: Vec<i32> = rows.iter().flatten().copied().collect();
        npy::write_array(path, &[rows.len(), 3], &flat)
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The positions as array indices.
    pub fn indices(&self) -> Vec<[usize; 3]> {
        self.rows.iter().map(|p| p.map(|c| c as usize)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_sign_and_bounds_and_names_the_file_and_row() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.npy");
        Positions::write(&path, &[[0, 1, 2], [3, 4, 5]]).unwrap();
        let p = Positions::read(&path, Some([4, 5, 6])).unwrap();
        assert_eq!(p.indices(), vec![[0, 1, 2], [3, 4, 5]]);
        let message = Positions::read(&path, Some([4, 5, 5])).unwrap_err().to_string();
        assert!(message.contains("p.npy") && message.contains("row 1") && message.contains("outside the volume"));
        assert_eq!(Positions::read(&path, None).unwrap(), p);

        Positions::write(&path, &[[0, -1, 0]]).unwrap();
        let message = Positions::read(&path, None).unwrap_err().to_string();
        assert!(message.contains("p.npy") && message.contains("row 0") && message.contains(">= 0"), "{message}");

        npy::write_array(&path, &[1, 2], &[0i32, 0]).unwrap();
        assert!(Positions::read(&path, None).unwrap_err().to_string().contains("wrong shape"));
        npy::write_array(&path, &[1, 3], &[0f32; 3]).unwrap();
        assert!(Positions::read(&path, None).unwrap_err().to_string().contains("wrong dtype"));
        npy::write_array(&path, &[0, 3], &[] as &[i32]).unwrap();
        assert!(Positions::read(&path, None).unwrap().is_empty());
    }
}
