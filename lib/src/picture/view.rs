//! Looking at a (z, y, x) grid along an axis: which array axes become the picture's columns and
//! rows, the surface seen from one side, slices, and resampling anisotropic voxels to square
//! pixels.

use super::colormap::{GREY, material_colour};
use crate::io::npy::read_array_shaped;
use crate::io::png::Rgb8;
use crate::metrics::color::linear_to_srgb8;
use crate::surface::Positions;
use crate::volume::Volume;
use crate::{Error, Result};
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// A side of the grid, as `+z`, `-z`, `+y`, `-y`, `+x`, `-x`: the viewer stands on that side
/// and looks back along the axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Side {
    /// Array axis (0 = z, 1 = y, 2 = x).
    pub axis: usize,
    pub positive: bool,
}

const AXIS_NAMES: [&str; 3] = ["z", "y", "x"];

impl FromStr for Side {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (sign, name) = s.split_at(s.len().min(1));
        let (positive, name) = match sign {
            "+" => (true, name),
            "-" => (false, name),
            _ => (true, s),
        };
        let axis = AXIS_NAMES
            .iter()
            .position(|&a| a == name.to_lowercase())
            .ok_or_else(|| format!("unknown axis {s:?}: use +z, -z, +y, -y, +x or -x"))?;
        Ok(Side { axis, positive })
    }
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "{}{}", if self.positive { "+" } else { "-" }, AXIS_NAMES[self.axis])
    }
}

/// How grid indices map to pixels: the picture's right and up directions as (array axis,
/// increasing along the direction).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Projection {
    pub right: (usize, bool),
    pub up: (usize, bool),
}

impl Projection {
    /// A right-handed camera on `side` looking back at the grid: right × up points at the viewer.
    /// From +z: x right, y up; from +y: −x right, z up; from +x: y right, z up; the − sides mirror
    /// the right direction.
    pub fn seen_from(side: Side) -> Projection {
        let (right_axis, up_axis, right_positive_from_plus) = match side.axis {
            0 => (2, 1, true),
            1 => (2, 0, false),
            _ => (1, 0, true),
        };
        Projection { right: (right_axis, right_positive_from_plus == side.positive), up: (up_axis, true) }
    }

    /// A cut perpendicular to `axis`, drawn as the thesis draws its views: a z slice from above
    /// (x right, y up), a y slice with x right and z up, an x slice with y right and z up.
    pub fn slice(axis: usize) -> Projection {
        match axis {
            0 => Projection { right: (2, true), up: (1, true) },
            1 => Projection { right: (2, true), up: (0, true) },
            _ => Projection { right: (1, true), up: (0, true) },
        }
    }

    /// (width, height) in voxels for a grid of `shape`.
    pub fn size(&self, shape: [usize; 3]) -> (usize, usize) {
        (shape[self.right.0], shape[self.up.0])
    }

    /// The pixel (column, row) of a voxel index (z, y, x); row 0 is the top.
    pub fn pixel(&self, shape: [usize; 3], index: [usize; 3]) -> (usize, usize) {
        let along = |(axis, positive): (usize, bool)| {
            if positive { index[axis] } else { shape[axis] - 1 - index[axis] }
        };
        let col = along(self.right);
        let row = shape[self.up.0] - 1 - along(self.up);
        (col, row)
    }

    /// The voxel index of pixel (column, row) on the plane `depth` along the remaining axis.
    pub fn voxel(&self, shape: [usize; 3], col: usize, row: usize, depth_axis: usize, depth: usize) -> [usize; 3] {
        let mut index = [0; 3];
        let set = |index: &mut [usize; 3], (axis, positive): (usize, bool), i: usize| {
            index[axis] = if positive { i } else { shape[axis] - 1 - i };
        };
        set(&mut index, self.right, col);
        set(&mut index, self.up, shape[self.up.0] - 1 - row);
        index[depth_axis] = depth;
        index
    }
}

/// Resamples a one-pixel-per-voxel picture to square pixels of `pixel_mm`, nearest neighbour;
/// `voxel_mm` is the voxel size along (right, up).
pub fn to_square_pixels(native: &Rgb8, voxel_mm: (f64, f64), pixel_mm: f64) -> Rgb8 {
    let width = ((native.width as f64 * voxel_mm.0 / pixel_mm).round() as usize).max(1);
    let height = ((native.height as f64 * voxel_mm.1 / pixel_mm).round() as usize).max(1);
    let mut out = Rgb8::new(width, height, GREY);
    for row in 0..height {
        let src_row = (((row as f64 + 0.5) * pixel_mm / voxel_mm.1) as usize).min(native.height - 1);
        for col in 0..width {
            let src_col = (((col as f64 + 0.5) * pixel_mm / voxel_mm.0) as usize).min(native.width - 1);
            out.set(col, row, native.get(src_col, src_row));
        }
    }
    out
}

/// The voxel size (mm) along the projection's (right, up) axes; `voxel_zyx` in array order.
pub fn voxel_size_along(projection: &Projection, voxel_zyx: [f64; 3]) -> (f64, f64) {
    (voxel_zyx[projection.right.0], voxel_zyx[projection.up.0])
}

/// The default pixel size: the finer of the two in-plane voxel sizes, so no voxel is lost.
pub fn default_pixel_mm(voxel_mm: (f64, f64)) -> f64 {
    voxel_mm.0.min(voxel_mm.1)
}

/// The longest side a picture may have, in pixels: a finer `--pixel-mm` is refused, not drawn.
pub const MAX_PICTURE_SIDE: usize = 16384;

/// The pixel size for a view of `native` (width, height) voxels of `voxel_mm`: `pixel_mm` or the
/// default; an error (the setting "pixel size") where it is not a positive number or would make
/// the picture longer than [`MAX_PICTURE_SIDE`] on a side.
pub(crate) fn check_pixel_mm(pixel_mm: Option<f64>, voxel_mm: (f64, f64), native: (usize, usize)) -> Result<f64> {
    let p = match pixel_mm {
        None => default_pixel_mm(voxel_mm),
        Some(p) if p.is_finite() && p > 0.0 => p,
        Some(p) => return Err(Error::setting("pixel size", format!("must be a positive number of mm, got {p}"))),
    };
    let width = (native.0 as f64 * voxel_mm.0 / p).round();
    let height = (native.1 as f64 * voxel_mm.1 / p).round();
    if !(width <= MAX_PICTURE_SIDE as f64 && height <= MAX_PICTURE_SIDE as f64) {
        return Err(Error::setting(
            "pixel size",
            format!(
                "{p} mm makes a picture of {width:.0} × {height:.0} pixels, more than {MAX_PICTURE_SIDE} on a side; \
                 use a larger pixel size"
            ),
        ));
    }
    Ok(p)
}

/// Loads a volume for a picture: its labels must be printer materials (thesis Table 3.1, labels
/// 0–6), the colours a picture knows; an unknown label is an error naming the file, the label and
/// its count.
pub fn load_volume(path: &Path) -> Result<Volume> {
    Volume::load_checked(path, &crate::materials::Materials::thesis_table())
}

/// Surface voxels and the volume they index, loaded once for any number of views.
#[derive(Debug, Clone)]
pub struct SurfaceVoxels {
    /// (z, y, x) per voxel, checked to lie inside `shape`.
    pub positions: Vec<[usize; 3]>,
    pub shape: [usize; 3],
    /// Voxel size in mm, array order (z, y, x).
    pub voxel_zyx: [f64; 3],
    pub positions_path: std::path::PathBuf,
}

impl SurfaceVoxels {
    /// Reads `positions_path` ((N, 3) int32, z y x) and the shape and voxel size of the volume at
    /// `volume_path`; a position outside the volume is an error naming the positions file.
    pub fn load(positions_path: &Path, volume_path: &Path) -> Result<SurfaceVoxels> {
        let volume = load_volume(volume_path)?;
        let shape = volume.shape;
        Ok(SurfaceVoxels {
            positions: Positions::read(positions_path, Some(shape))?.indices(),
            shape,
            voxel_zyx: volume.voxel_size_zyx(),
            positions_path: positions_path.to_path_buf(),
        })
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Reads per-voxel linear RGB ((N, 3) float32 in the order of the positions) from `path`,
    /// refusing another row count and non-finite values, with messages naming `path`.
    pub fn read_rgb(&self, path: &Path) -> Result<Vec<f32>> {
        let n = self.len();
        let appearance = read_array_shaped::<f32>(path, &[Some(n), Some(3)]).map_err(|e| match e {
            Error::Format { path, message } if message.starts_with("wrong shape") => Error::Format {
                path,
                message: format!("{message} (one linear RGB row per position of {})", self.positions_path.display()),
            },
            other => other,
        })?;
        if let Some(i) = appearance.data.iter().position(|v| !v.is_finite()) {
            return Err(Error::format(path, format!("non-finite value at row {}", i / 3)));
        }
        Ok(appearance.data)
    }

    /// The view from `side`, one pixel per voxel.
    pub fn seen_from(&self, side: Side) -> SurfaceView {
        let shape = self.shape;
        let projection = Projection::seen_from(side);
        let (width, height) = projection.size(shape);
        // Depth of the nearest voxel so far per pixel, as a distance from the viewer.
        let mut nearest = vec![usize::MAX; width * height];
        let mut rows = vec![None; width * height];
        for (row, &index) in self.positions.iter().enumerate() {
            let depth = index[side.axis];
            let distance = if side.positive { shape[side.axis] - 1 - depth } else { depth };
            let (col, r) = projection.pixel(shape, index);
            let slot = r * width + col;
            if distance < nearest[slot] {
                nearest[slot] = distance;
                rows[slot] = Some(row);
            }
        }
        SurfaceView { width, height, rows, voxel_mm: voxel_size_along(&projection, self.voxel_zyx) }
    }
}

/// Which surface voxel each pixel of a view shows: one pixel per voxel, before resampling.
#[derive(Debug, Clone)]
pub struct SurfaceView {
    pub width: usize,
    pub height: usize,
    /// Per pixel (row-major, top row first) the row of the nearest voxel, `None` where the ray
    /// meets none.
    pub rows: Vec<Option<usize>>,
    /// Voxel size (mm) along the picture's (right, up).
    pub voxel_mm: (f64, f64),
}

impl SurfaceView {
    /// Colours every pixel with a voxel by `colour(row)`, the others neutral grey; one pixel per
    /// voxel.
    pub fn paint(&self, colour: impl Fn(usize) -> [u8; 3]) -> Rgb8 {
        let mut native = Rgb8::new(self.width, self.height, GREY);
        for (i, row) in self.rows.iter().enumerate() {
            if let Some(row) = *row {
                native.set(i % self.width, i / self.width, colour(row));
            }
        }
        native
    }

    /// [`paint`](Self::paint), resampled to square pixels of `pixel_mm` (default the finer
    /// in-plane voxel size).
    pub fn picture(&self, pixel_mm: Option<f64>, colour: impl Fn(usize) -> [u8; 3]) -> Result<Rgb8> {
        Ok(to_square_pixels(
            &self.paint(colour),
            self.voxel_mm,
            check_pixel_mm(pixel_mm, self.voxel_mm, (self.width, self.height))?,
        ))
    }
}

/// The sRGB pixel of row `row` of (N, 3) linear RGB.
pub fn srgb_of(rgb: &[f32], row: usize) -> [u8; 3] {
    std::array::from_fn(|c| linear_to_srgb8(rgb[3 * row + c] as f64))
}

/// The surface appearance seen from `side` (thesis Figs. 5.18–5.22): for each pixel the first
/// voxel of `positions` along the ray from that side, its linear RGB encoded to sRGB; pixels
/// with no voxel are neutral grey.
pub fn surface(
    appearance_path: &Path,
    positions_path: &Path,
    volume_path: &Path,
    side: Side,
    pixel_mm: Option<f64>,
) -> Result<Rgb8> {
    let voxels = SurfaceVoxels::load(positions_path, volume_path)?;
    let appearance = voxels.read_rgb(appearance_path)?;
    voxels.seen_from(side).picture(pixel_mm, |row| srgb_of(&appearance, row))
}

pub(crate) fn check_index(path: &Path, shape: [usize; 3], axis: usize, index: usize) -> Result<()> {
    if index >= shape[axis] {
        return Err(Error::format(
            path,
            format!(
                "slice index {index} is outside the {} axis (0–{}) of shape {shape:?}",
                AXIS_NAMES[axis],
                shape[axis] - 1
            ),
        ));
    }
    Ok(())
}

/// A cut through a label volume, each material in its own colour (thesis Figs. 5.6–5.9).
pub fn volume_slice(volume_path: &Path, axis: usize, index: usize, pixel_mm: Option<f64>) -> Result<Rgb8> {
    let volume = load_volume(volume_path)?;
    check_index(volume_path, volume.shape, axis, index)?;
    let projection = Projection::slice(axis);
    let (w, h) = projection.size(volume.shape);
    let mut native = Rgb8::new(w, h, GREY);
    for row in 0..h {
        for col in 0..w {
            let [z, y, x] = projection.voxel(volume.shape, col, row, axis, index);
            let label = volume.get(z, y, x);
            let rgb = material_colour(label).ok_or_else(|| {
                Error::format(
                    volume_path,
                    format!("label {label} at (z, y, x) = ({z}, {y}, {x}) is not a printer material (0–6)"),
                )
            })?;
            native.set(col, row, rgb);
        }
    }
    let voxel_mm = voxel_size_along(&projection, volume.voxel_size_zyx());
    Ok(to_square_pixels(&native, voxel_mm, check_pixel_mm(pixel_mm, voxel_mm, (w, h))?))
}

/// One (z, y, x) field cut along `axis` at `index`: the values in picture order (row-major,
/// top row first) with the picture's size in voxels.
pub fn field_slice(field: &[f32], shape: [usize; 3], axis: usize, index: usize) -> (Vec<f32>, usize, usize) {
    let projection = Projection::slice(axis);
    let (w, h) = projection.size(shape);
    let mut values = Vec::with_capacity(w * h);
    for row in 0..h {
        for col in 0..w {
            let [z, y, x] = projection.voxel(shape, col, row, axis, index);
            values.push(field[(z * shape[1] + y) * shape[2] + x]);
        }
    }
    (values, w, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cameras_are_right_handed_and_mirror_on_the_far_side() {
        let shape = [4, 5, 6];
        // From +z, voxel x = 0, y = 0 is bottom-left.
        let top = Projection::seen_from("+z".parse().unwrap());
        assert_eq!(top.pixel(shape, [0, 0, 0]), (0, 4));
        // From −z the x axis runs right to left.
        let bottom = Projection::seen_from("-z".parse().unwrap());
        assert_eq!(bottom.pixel(shape, [0, 0, 0]), (5, 4));
        // From +x: y right, z up.
        let side = Projection::seen_from("+x".parse().unwrap());
        assert_eq!(side.pixel(shape, [3, 4, 0]), (4, 0));
        // voxel() inverts pixel() on the plane.
        for p in [top, bottom, side, Projection::slice(1)] {
            let depth_axis = 3 - p.right.0 - p.up.0;
            let v = [1, 2, 3];
            let (c, r) = p.pixel(shape, v);
            assert_eq!(p.voxel(shape, c, r, depth_axis, v[depth_axis]), v);
        }
        assert!("+w".parse::<Side>().is_err());
        assert_eq!("-y".parse::<Side>().unwrap().to_string(), "-y");
    }

    #[test]
    fn square_pixels_scale_the_coarse_axis() {
        let mut native = Rgb8::new(2, 1, [0; 3]);
        native.set(1, 0, [255; 3]);
        let out = to_square_pixels(&native, (0.1, 0.2), 0.1);
        assert_eq!((out.width, out.height), (2, 2));
        assert_eq!((out.get(0, 1), out.get(1, 1)), ([0; 3], [255; 3]));
    }
}
