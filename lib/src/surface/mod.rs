//! The visible outer voxels of a volume: their positions, exposed faces and outward normals.
//!
//! A *surface voxel* is a material voxel (any label but [`AIR`]) with at least one face on
//! *exterior air*: air 6-connected to the outside of the array, the outside itself included.
//! Air in closed cavities is not exterior, so a hollow print has the surface of a solid one.
//! Two ways to find the exposed faces ([`Method`]):
//!
//! - [`Method::Flood`] floods the exterior air from the array's border and marks every face
//!   that touches it: the whole visible surface, overhangs and concave pockets included;
//! - [`Method::Raymarch`] is the thesis's (§3.2) and Rittig et al.'s way: from outside, march
//!   along an axis to the first non-air voxel and mark the face the ray entered. It misses faces
//!   that no axis-aligned ray reaches, so its faces are always a subset of the flood's.
//!
//! A [`FaceSet`] restricts either method: flood keeps only the selected faces (the thesis
//! used the top layer of its slabs, §5.4.1), raymarch marches only from the selected sides.
//! The normals ([`outward_normals`]) come from the occupancy alone, whichever method found the
//! voxels. Output order is z-y-x raster order, the order of every later per-voxel file.

mod exterior;
mod normals;
mod positions;

pub use exterior::{exposed_by_flood, exposed_by_raymarch, exterior_air};
pub use normals::{TRUNCATE, check_sigma, outward_normals};
pub use positions::Positions;

use crate::Result;
use crate::io::npy;
use crate::materials::AIR;
use crate::volume::Volume;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// File names inside the output folder (docs/pipeline.md §6).
pub const POSITIONS_FILE: &str = "positions.npy";
pub const FACES_FILE: &str = "faces.npy";
pub const NORMALS_FILE: &str = "normals.npy";

/// SD of the Gaussian that smooths the occupancy before its gradient is taken, in mm: about two
/// printer voxels in x, enough to hide the staircase without rounding off millimetre features.
pub const DEFAULT_NORMAL_SIGMA_MM: f64 = 0.1;

/// One of the six faces of a voxel, numbered as the bits of the face mask (docs/pipeline.md §6):
/// 0 −z, 1 +z, 2 −y, 3 +y, 4 −x, 5 +x.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Face(u8);

impl Face {
    pub const ALL: [Face; 6] = [Face(0), Face(1), Face(2), Face(3), Face(4), Face(5)];
    const NAMES: [&'static str; 6] = ["-z", "+z", "-y", "+y", "-x", "+x"];

    /// The face across which `axis` (0 = z, 1 = y, 2 = x) increases (`positive`) or decreases.
    pub fn new(axis: usize, positive: bool) -> Face {
        assert!(axis < 3, "axis must be 0, 1 or 2");
        Face(2 * axis as u8 + positive as u8)
    }

    pub fn index(self) -> usize {
        self.0 as usize
    }

    pub fn axis(self) -> usize {
        (self.0 / 2) as usize
    }

    pub fn positive(self) -> bool {
        self.0 % 2 == 1
    }

    pub fn bit(self) -> u8 {
        1 << self.0
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self.index()]
    }

    /// The outward unit normal of the face, (z, y, x).
    pub fn normal(self) -> [f64; 3] {
        let mut n = [0.0; 3];
        n[self.axis()] = if self.positive() { 1.0 } else { -1.0 };
        n
    }
}

/// A set of faces, stored as a face bit mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaceSet(pub u8);

impl FaceSet {
    pub const ALL: FaceSet = FaceSet(0b11_1111);

    pub fn contains(self, face: Face) -> bool {
        self.0 & face.bit() != 0
    }

    pub fn faces(self) -> impl Iterator<Item = Face> {
        Face::ALL.into_iter().filter(move |&f| self.contains(f))
    }
}

impl FromStr for FaceSet {
    type Err = String;

    /// A comma-separated list of `+z`, `-z`, `+y`, `-y`, `+x`, `-x` (a Unicode minus is fine),
    /// or `all`.
    fn from_str(text: &str) -> std::result::Result<Self, String> {
        let mut set = 0u8;
        for token in text.split(',').map(str::trim) {
            let token = token.replace('\u{2212}', "-");
            if token == "all" {
                set |= FaceSet::ALL.0;
                continue;
            }
            let face = Face::ALL.into_iter().find(|f| f.name() == token).ok_or_else(|| {
                format!("unknown face '{token}': use a comma-separated list of +z, -z, +y, -y, +x, -x, or all")
            })?;
            set |= face.bit();
        }
        Ok(FaceSet(set))
    }
}

impl fmt::Display for FaceSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = self.faces().map(Face::name).collect();
        f.write_str(&names.join(","))
    }
}

/// How the exposed faces are found (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    #[default]
    Flood,
    Raymarch,
}

impl FromStr for Method {
    type Err = String;

    fn from_str(text: &str) -> std::result::Result<Self, String> {
        match text {
            "flood" => Ok(Method::Flood),
            "raymarch" => Ok(Method::Raymarch),
            other => Err(format!("unknown method '{other}': use flood or raymarch")),
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Method::Flood => "flood",
            Method::Raymarch => "raymarch",
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    pub method: Method,
    /// Flood: the faces kept; raymarch: the sides the rays come from.
    pub faces: FaceSet,
    /// SD of the occupancy smoothing for the normals, in mm (> 0).
    pub normal_sigma_mm: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options { method: Method::Flood, faces: FaceSet::ALL, normal_sigma_mm: DEFAULT_NORMAL_SIGMA_MM }
    }
}

/// The surface voxels in z-y-x raster order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Surface {
    /// (z, y, x) voxel indices.
    pub positions: Vec<[i32; 3]>,
    /// Exposed faces (of those selected) as a face bit mask; never 0.
    pub faces: Vec<u8>,
    /// Outward unit normals (z, y, x) in millimetre space.
    pub normals: Vec<[f32; 3]>,
}

/// Finds the surface voxels of `volume`, their exposed faces and normals.
pub fn find(volume: &Volume, options: &Options) -> Result<Surface> {
    let sigma = options.normal_sigma_mm;
    normals::check_sigma(volume, sigma)?;
    let masks = match options.method {
        Method::Flood => exposed_by_flood(volume, options.faces),
        Method::Raymarch => exposed_by_raymarch(volume, options.faces),
    };
    let (positions, faces) = collect_surface(volume, &masks);
    let normals = outward_normals(volume, &positions, &faces, sigma)?;
    Ok(Surface { positions, faces, normals })
}

/// The voxels with a non-zero mask, in raster order, with their masks.
fn collect_surface(volume: &Volume, masks: &[u8]) -> (Vec<[i32; 3]>, Vec<u8>) {
    let [_, ny, nx] = volume.shape;
    masks
        .iter()
        .enumerate()
        .filter(|&(_, &m)| m != 0)
        .map(|(i, &m)| ([(i / (ny * nx)) as i32, (i / nx % ny) as i32, (i % nx) as i32], m))
        .unzip()
}

impl Surface {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// How many voxels have each face exposed, in face order (−z, +z, −y, +y, −x, +x).
    pub fn face_counts(&self) -> [usize; 6] {
        Face::ALL.map(|f| self.faces.iter().filter(|&&m| m & f.bit() != 0).count())
    }

    /// Writes `positions.npy` (N, 3) int32, `faces.npy` (N,) uint8 and `normals.npy` (N, 3)
    /// float32 into the existing folder `dir`, each atomically. If one write fails, all three
    /// files are removed, so the folder never holds a mixture of two runs.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let n = self.len();
        let normals: Vec<f32> = self.normals.iter().flatten().copied().collect();
        let result = Positions::write(&dir.join(POSITIONS_FILE), &self.positions)
            .and_then(|()| npy::write_array(&dir.join(FACES_FILE), &[n], &self.faces))
            .and_then(|()| npy::write_array(&dir.join(NORMALS_FILE), &[n, 3], &normals));
        if result.is_err() {
            for name in [POSITIONS_FILE, FACES_FILE, NORMALS_FILE] {
                let _ = std::fs::remove_file(dir.join(name));
            }
        }
        result
    }
}

/// The index of the voxel across `face` of voxel `p` (z, y, x), or `None` outside the array.
#[inline]
fn across(shape: [usize; 3], p: [usize; 3], face: Face) -> Option<usize> {
    let a = face.axis();
    let mut q = p;
    if face.positive() {
        q[a] += 1;
        if q[a] == shape[a] {
            return None;
        }
    } else {
        q[a] = p[a].checked_sub(1)?;
    }
    Some((q[0] * shape[1] + q[1]) * shape[2] + q[2])
}

fn is_material(label: u8) -> bool {
    label != AIR
}

#[cfg(test)]
mod tests;
