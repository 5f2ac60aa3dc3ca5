//! The simple volumes of thesis §5.3.1: a 2D (y, x) pattern extruded along z inside an air border.

use super::{check_length, inner_shape};
use crate::Result;
use crate::materials::{AIR, BLACK, CYAN, MAGENTA, WHITE, YELLOW};
use crate::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use serde::{Deserialize, Serialize};

pub const EDGE_SHAPE: [usize; 3] = [86, 59, 136];
pub const CHECKER_SHAPE: [usize; 3] = [76, 49, 131];
pub const STRIPES_SHAPE: [usize; 3] = [86, 59, 136];
pub const COLORCHECKER_SHAPE: [usize; 3] = [67, 48, 131];

/// The five printing materials in stripe order, and the colour checker's palette.
const PRINTING: [u8; 5] = [CYAN, MAGENTA, YELLOW, BLACK, WHITE];

/// Options of `edge` and `stripes`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlabOptions {
    /// Air voxels on every side.
    pub border: usize,
}

impl Default for SlabOptions {
    fn default() -> Self {
        SlabOptions { border: 2 }
    }
}

/// Options of `checker` and `colorchecker`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CheckerOptions {
    /// Air voxels on every side.
    pub border: usize,
    /// Side of a square cell in mm; cells start at the inner corner (lowest y and x) of the slab.
    pub cell_mm: f64,
}

impl Default for CheckerOptions {
    fn default() -> Self {
        CheckerOptions { border: 2, cell_mm: 1.0 }
    }
}

/// Options of `tile`, the large benchmark volume (issue 13 item 5): a white block of `size_mm`
/// (x, y, z) whose top `top_mm` carry the colour checker's pattern of `cell_mm` cells.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TileOptions {
    /// Air voxels on every side.
    pub border: usize,
    /// The block's extent (x, y, z) in mm, air border not included.
    pub size_mm: [f64; 3],
    /// Side of a square cell of the top pattern in mm.
    pub cell_mm: f64,
    /// Depth of the coloured top layer in mm (at least one voxel layer).
    pub top_mm: f64,
}

impl Default for TileOptions {
    fn default() -> Self {
        TileOptions { border: 2, size_mm: [25.0, 25.0, 5.0], cell_mm: 1.0, top_mm: 0.5 }
    }
}

/// Voxels per axis (x, y, z) for an extent in mm: the voxels whose centres lie inside, at least one.
fn voxels_for(size_mm: [f64; 3]) -> [usize; 3] {
    std::array::from_fn(|a| ((size_mm[a] / PRINTER_VOXEL_MM_XYZ[a]).floor() as usize).max(1))
}

/// The shape (z, y, x) of a tile, air border included; refused beyond 2^31 voxels.
pub fn tile_shape(o: &TileOptions) -> Result<[usize; 3]> {
    for (a, mm) in o.size_mm.iter().enumerate() {
        check_length(["tile size x", "tile size y", "tile size z"][a], *mm)?;
    }
    check_length("tile cell_mm", o.cell_mm)?;
    check_length("tile top_mm", o.top_mm)?;
    if o.size_mm.iter().any(|&mm| mm > 1000.0) {
        return Err(crate::Error::invalid(format!("tile of {:?} mm: at most 1000 mm per side", o.size_mm)));
    }
    let [x, y, z] = voxels_for(o.size_mm);
    let shape = [z + 2 * o.border, y + 2 * o.border, x + 2 * o.border];
    let total = shape.iter().map(|&n| n as u128).product::<u128>();
    if total > 1 << 31 {
        return Err(crate::Error::invalid(format!("tile of {shape:?} (z, y, x) voxels: at most 2^31 voxels")));
    }
    Ok(shape)
}

/// A white block with the colour checker's five materials in the top `top_mm` (the (i + 2j) mod 5
/// pattern of [`colorchecker`]), inside an air border: the scale of a print people make.
pub fn tile(o: &TileOptions) -> Result<Volume> {
    let shape = tile_shape(o)?;
    let cell = Cells { cell_mm: o.cell_mm };
    let [nz, ny, nx] = shape;
    let b = o.border;
    let inner_z = nz - 2 * b;
    let top = ((o.top_mm / PRINTER_VOXEL_MM_XYZ[2]).round() as usize).clamp(1, inner_z);
    crate::limits::check_bytes("the tile's labels", (nz * ny * nx) as u128)?;
    let mut labels = vec![AIR; nz * ny * nx];
    for z in b..nz - b {
        let coloured = z >= nz - b - top;
        for y in b..ny - b {
            let row = &mut labels[(z * ny + y) * nx..(z * ny + y + 1) * nx];
            for x in b..nx - b {
                row[x] = if coloured { PRINTING[(cell.x(x - b) + 2 * cell.y(y - b)) % PRINTING.len()] } else { WHITE };
            }
        }
    }
    Ok(Volume::new(shape, labels, PRINTER_VOXEL_MM_XYZ))
}

/// Black for the lower half of x, white for the upper (equal halves when the inner width is even).
pub fn edge(o: &SlabOptions) -> Result<Volume> {
    let [_, _, nx] = inner_shape(EDGE_SHAPE, o.border)?;
    slab(EDGE_SHAPE, o.border, |_, x| if x < nx / 2 { BLACK } else { WHITE })
}

/// Black where the cell indices (i along x, j along y) have an even sum, white elsewhere.
pub fn checker(o: &CheckerOptions) -> Result<Volume> {
    check_length("checker cell_mm", o.cell_mm)?;
    let cell = Cells { cell_mm: o.cell_mm };
    slab(CHECKER_SHAPE, o.border, |y, x| if (cell.x(x) + cell.y(y)).is_multiple_of(2) { BLACK } else { WHITE })
}

/// C, M, Y, K, W along x; stripe k holds inner columns [k·n/5, (k+1)·n/5), so widths differ by at most one voxel.
pub fn stripes(o: &SlabOptions) -> Result<Volume> {
    let [_, _, nx] = inner_shape(STRIPES_SHAPE, o.border)?;
    slab(STRIPES_SHAPE, o.border, |_, x| PRINTING[x * PRINTING.len() / nx])
}

/// Material (i + 2j) mod 5 of C, M, Y, K, W: neighbours along x differ by 1 and along y by 2, so
/// no two cells that share an edge have the same material.
pub fn colorchecker(o: &CheckerOptions) -> Result<Volume> {
    check_length("colorchecker cell_mm", o.cell_mm)?;
    let cell = Cells { cell_mm: o.cell_mm };
    slab(COLORCHECKER_SHAPE, o.border, |y, x| PRINTING[(cell.x(x) + 2 * cell.y(y)) % PRINTING.len()])
}

/// Square cells in mm over the anisotropic voxel grid: a voxel belongs to the cell holding its centre.
struct Cells {
    cell_mm: f64,
}

impl Cells {
    fn index(&self, i: usize, voxel_mm: f64) -> usize {
        ((i as f64 + 0.5) * voxel_mm / self.cell_mm) as usize
    }
    fn x(&self, x: usize) -> usize {
        self.index(x, PRINTER_VOXEL_MM_XYZ[0])
    }
    fn y(&self, y: usize) -> usize {
        self.index(y, PRINTER_VOXEL_MM_XYZ[1])
    }
}

/// A volume of `shape` whose inner z layers all hold `pattern(y, x)` (inner indices) and whose
/// border is air.
fn slab(shape: [usize; 3], border: usize, pattern: impl Fn(usize, usize) -> u8) -> Result<Volume> {
    let inner = inner_shape(shape, border)?;
    let [nz, ny, nx] = shape;
    let mut layer = vec![AIR; ny * nx];
    for y in 0..inner[1] {
        for x in 0..inner[2] {
            layer[(y + border) * nx + x + border] = pattern(y, x);
        }
    }
    let air = vec![AIR; ny * nx];
    let mut labels = Vec::with_capacity(nz * ny * nx);
    for z in 0..nz {
        labels.extend_from_slice(if (border..nz - border).contains(&z) { &layer } else { &air });
    }
    Ok(Volume::new(shape, labels, PRINTER_VOXEL_MM_XYZ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The middle z layer's inner (y, x) pattern.
    fn inner_layer(v: &Volume, border: usize) -> Vec<Vec<u8>> {
        let [nz, ny, nx] = v.shape;
        (border..ny - border).map(|y| (border..nx - border).map(|x| v.get(nz / 2, y, x)).collect()).collect()
    }

    #[test]
    fn edge_halves_are_equal() {
        let v = edge(&SlabOptions::default()).unwrap();
        for row in inner_layer(&v, 2) {
            assert_eq!(row.iter().filter(|&&l| l == BLACK).count(), 66);
            assert!(row[..66].iter().all(|&l| l == BLACK) && row[66..].iter().all(|&l| l == WHITE));
        }
    }

    #[test]
    fn stripes_have_near_equal_widths_in_order() {
        let v = stripes(&SlabOptions::default()).unwrap();
        let row = &inner_layer(&v, 2)[0];
        let mut runs: Vec<(u8, usize)> = Vec::new();
        for &l in row {
            match runs.last_mut() {
                Some((m, n)) if *m == l => *n += 1,
                _ => runs.push((l, 1)),
            }
        }
        assert_eq!(runs.iter().map(|r| r.0).collect::<Vec<_>>(), PRINTING);
        assert!(runs.iter().all(|r| r.1 == 26 || r.1 == 27), "{runs:?}");
    }

    #[test]
    fn checker_cells_are_square_in_mm() {
        // 0.5 mm cells: about 11.8 voxels in x and 5.9 in y.
        let v = checker(&CheckerOptions { cell_mm: 0.5, ..Default::default() }).unwrap();
        let layer = inner_layer(&v, 2);
        let first_change = |cells: &[u8]| cells.iter().position(|&l| l != cells[0]).unwrap();
        assert_eq!(first_change(&layer[0]), 12); // x-centres below 0.5 mm: (i + 0.5)·0.042333 < 0.5
        let column: Vec<u8> = layer.iter().map(|row| row[0]).collect();
        assert_eq!(first_change(&column), 6);
        assert_eq!(layer[0][0], BLACK);
    }

    #[test]
    fn colorchecker_neighbours_differ() {
        let v = colorchecker(&CheckerOptions::default()).unwrap();
        let layer = inner_layer(&v, 2);
        assert!(layer.iter().flatten().all(|l| PRINTING.contains(l)));
        // Cell (i, j) sampled at the voxel holding its centre.
        let [vx, vy, _] = PRINTER_VOXEL_MM_XYZ;
        let at = |i: usize, j: usize| layer[((j as f64 + 0.5) / vy) as usize][((i as f64 + 0.5) / vx) as usize];
        for j in 0..3 {
            for i in 0..4 {
                assert_ne!(at(i, j), at(i + 1, j), "cells ({i}, {j}) and ({}, {j})", i + 1);
                assert_ne!(at(i, j), at(i, j + 1), "cells ({i}, {j}) and ({i}, {})", j + 1);
            }
        }
        assert_eq!(v.labels_present().iter().filter(|&&p| p).count(), 6);
    }

    #[test]
    fn bad_cell_size_is_rejected() {
        let err = checker(&CheckerOptions { cell_mm: 0.0, ..Default::default() }).unwrap_err();
        assert!(err.to_string().contains("cell_mm"), "{err}");
    }
}

#[cfg(test)]
mod tile_tests {
    use super::*;

    #[test]
    fn the_default_tile_is_25_by_25_by_5_mm_with_a_coloured_top() {
        let o = TileOptions::default();
        assert_eq!(tile_shape(&o).unwrap(), [185 + 4, 295 + 4, 590 + 4]);
        let small = TileOptions { size_mm: [2.0, 1.0, 0.6], top_mm: 0.1, ..Default::default() };
        let v = tile(&small).unwrap();
        let [nz, ny, nx] = v.shape;
        assert_eq!(v.shape, [22 + 4, 11 + 4, 47 + 4]);
        let top = (0.1f64 / PRINTER_VOXEL_MM_XYZ[2]).round() as usize;
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let inside = (2..nz - 2).contains(&z) && (2..ny - 2).contains(&y) && (2..nx - 2).contains(&x);
                    let l = v.get(z, y, x);
                    if !inside {
                        assert_eq!(l, AIR);
                    } else if z >= nz - 2 - top {
                        // 1 mm cells: the cell index is the voxel centre's position in mm, floored.
                        let i = (((x - 2) as f64 + 0.5) * PRINTER_VOXEL_MM_XYZ[0]) as usize;
                        let j = (((y - 2) as f64 + 0.5) * PRINTER_VOXEL_MM_XYZ[1]) as usize;
                        assert_eq!(l, PRINTING[(i + 2 * j) % 5], "top at {z} {y} {x}");
                    } else {
                        assert_eq!(l, WHITE, "below the top at {z} {y} {x}");
                    }
                }
            }
        }
        for bad in [[0.0, 1.0, 1.0], [f64::NAN, 1.0, 1.0], [2000.0, 1.0, 1.0]] {
            assert!(tile_shape(&TileOptions { size_mm: bad, ..Default::default() }).is_err(), "{bad:?}");
        }
    }
}
