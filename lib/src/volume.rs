//! The labelled voxel volume: uint8 material labels in C order (z, y, x) with an anisotropic
//! voxel size in millimetres.

use crate::io::discrete::{self, DiscreteHeader};
use crate::io::{json, npy};
use crate::materials::{AIR, Materials};
use crate::vdb::LabelGrid;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The smallest voxel edge a loaded volume may have, in mm (1 nm): far below any printer's, so
/// only a corrupt header or sidecar gives less.
pub const MIN_VOXEL_MM: f64 = 1e-6;
/// The largest voxel edge a loaded volume may have, in mm (1 m).
pub const MAX_VOXEL_MM: f64 = 1e3;

/// Printer voxel size of a Stratasys J750-class printer, (x, y, z) in mm (docs/pipeline.md §1).
pub const PRINTER_VOXEL_MM_XYZ: [f64; 3] = [25.4 / 600.0, 25.4 / 300.0, 0.027];

#[derive(Debug, Clone, PartialEq)]
pub struct Volume {
    /// Array shape (z, y, x).
    pub shape: [usize; 3],
    /// Labels, z slowest, x fastest.
    pub labels: Vec<u8>,
    /// Bounding box corners in mm, (x, y, z) as in the discrete-volume header.
    pub bbox_min_xyz: [f64; 3],
    pub bbox_max_xyz: [f64; 3],
}

/// The JSON sidecar of an `.npy` label volume (`<name>.json` beside `<name>.npy`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    /// Voxel size (x, y, z) in mm.
    pub voxel_size_mm: [f64; 3],
    /// Bounding-box minimum (x, y, z) in mm; 0 when absent.
    #[serde(default)]
    pub bbox_min_mm: [f64; 3],
    /// Array shape (z, y, x), repeated here so a reader can check the `.npy`.
    pub shape_zyx: [usize; 3],
    /// Materials file, relative to the sidecar's folder; the thesis table when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub materials: Option<String>,
    /// How the volume was made (generator name and options), for generated volumes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generator: Option<serde_json::Value>,
}

impl Volume {
    /// A volume with its bounding box starting at the origin.
    pub fn new(shape: [usize; 3], labels: Vec<u8>, voxel_size_xyz: [f64; 3]) -> Self {
        assert_eq!(shape.iter().product::<usize>(), labels.len());
        let extent = |axis_xyz: usize| voxel_size_xyz[axis_xyz] * shape[2 - axis_xyz] as f64;
        Volume { shape, labels, bbox_min_xyz: [0.0; 3], bbox_max_xyz: [extent(0), extent(1), extent(2)] }
    }

    pub fn filled(shape: [usize; 3], label: u8, voxel_size_xyz: [f64; 3]) -> Self {
        Self::new(shape, vec![label; shape.iter().product()], voxel_size_xyz)
    }

    /// Voxel size (x, y, z) in mm.
    pub fn voxel_size_xyz(&self) -> [f64; 3] {
        std::array::from_fn(|a| (self.bbox_max_xyz[a] - self.bbox_min_xyz[a]) / self.shape[2 - a] as f64)
    }

    /// Voxel size (z, y, x) in mm, in array order.
    pub fn voxel_size_zyx(&self) -> [f64; 3] {
        let [x, y, z] = self.voxel_size_xyz();
        [z, y, x]
    }

    pub fn len(&self) -> usize {
        self.labels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    #[inline]
    pub fn index(&self, z: usize, y: usize, x: usize) -> usize {
        (z * self.shape[1] + y) * self.shape[2] + x
    }

    #[inline]
    pub fn get(&self, z: usize, y: usize, x: usize) -> u8 {
        self.labels[self.index(z, y, x)]
    }

    /// Which labels occur.
    pub fn labels_present(&self) -> [bool; 256] {
        let mut present = [false; 256];
        for &l in &self.labels {
            present[l as usize] = true;
        }
        present
    }

    /// Number of non-air voxels.
    pub fn material_voxels(&self) -> usize {
        self.labels.iter().filter(|&&l| l != AIR).count()
    }

    /// The volume as a discrete-volume file describes it.
    pub fn from_discrete(header: DiscreteHeader, labels: Vec<u8>) -> Self {
        let DiscreteHeader { shape, bbox_min_xyz, bbox_max_xyz } = header;
        Volume { shape, labels, bbox_min_xyz, bbox_max_xyz }
    }

    /// The header of this volume's discrete-volume file.
    pub fn discrete_header(&self) -> DiscreteHeader {
        DiscreteHeader { shape: self.shape, bbox_min_xyz: self.bbox_min_xyz, bbox_max_xyz: self.bbox_max_xyz }
    }

    /// The volume of an OpenVDB label grid: its box starts at the grid's first voxel.
    pub fn from_label_grid(grid: LabelGrid) -> Self {
        let mut volume = Volume::new(grid.shape, grid.labels, grid.voxel_size_xyz);
        for a in 0..3 {
            volume.bbox_min_xyz[a] = grid.bbox_min_xyz[a];
            volume.bbox_max_xyz[a] = grid.bbox_min_xyz[a] + grid.shape[2 - a] as f64 * grid.voxel_size_xyz[a];
        }
        volume
    }

    /// Loads a volume by its extension: `*.gz` (discrete volume), `*.npy` with its sidecar, or `*.vdb`
    /// (a label or float grid, read by [`crate::vdb::reader`]).
    ///
    /// Every voxel edge must lie in [`MIN_VOXEL_MM`]..=[`MAX_VOXEL_MM`] and the bounding box must be
    /// finite; anything else is an error naming the file (the sidecar for `.npy`).
    pub fn load(path: &Path) -> Result<Self> {
        let volume = Self::load_unchecked_geometry(path)?;
        let voxel = volume.voxel_size_xyz();
        let finite_box = volume.bbox_min_xyz.iter().chain(&volume.bbox_max_xyz).all(|v| v.is_finite());
        if !finite_box || voxel.iter().any(|v| !(MIN_VOXEL_MM..=MAX_VOXEL_MM).contains(v)) {
            let named = if extension_of(path) == "npy" { sidecar_path(path) } else { path.to_path_buf() };
            return Err(Error::format(
                named,
                format!(
                    "implausible voxel size (x, y, z) {voxel:?} mm (bounding box {:?} to {:?} mm): \
                     each edge must be between {MIN_VOXEL_MM:e} and {MAX_VOXEL_MM:e} mm",
                    volume.bbox_min_xyz, volume.bbox_max_xyz
                ),
            ));
        }
        Ok(volume)
    }

    fn load_unchecked_geometry(path: &Path) -> Result<Self> {
        match extension_of(path).as_str() {
            "gz" => discrete::read_discrete_volume(path).map(|(header, labels)| Self::from_discrete(header, labels)),
            "npy" => load_npy(path),
            "vdb" => crate::vdb::read_label_grid(path).map(Self::from_label_grid),
            other => Err(Error::format(
                path,
                format!(
                    "unsupported volume format '.{other}': use *_discrete_volume.gz, .npy with a .json sidecar, or .vdb"
                ),
            )),
        }
    }

    /// How many voxels hold each label.
    pub fn label_counts(&self) -> [u64; 256] {
        let mut counts = [0u64; 256];
        for &l in &self.labels {
            counts[l as usize] += 1;
        }
        counts
    }

    /// Loads a volume and checks that every label it holds has a material: an unknown label is an
    /// error naming the file, the label and how many voxels hold it.
    pub fn load_checked(path: &Path, materials: &Materials) -> Result<Self> {
        let volume = Self::load(path)?;
        materials.check_label_counts(&volume.label_counts(), path)?;
        Ok(volume)
    }

    /// Saves by extension: `*.gz` (discrete volume) or `*.npy` plus its `.json` sidecar.
    pub fn save(&self, path: &Path, generator: Option<serde_json::Value>) -> Result<()> {
        match extension_of(path).as_str() {
            "gz" => discrete::write_discrete_volume(path, &self.discrete_header(), &self.labels),
            "npy" => {
                npy::write_array(path, &self.shape, &self.labels)?;
                let sidecar = Sidecar {
                    voxel_size_mm: self.voxel_size_xyz(),
                    bbox_min_mm: self.bbox_min_xyz,
                    shape_zyx: self.shape,
                    materials: None,
                    generator,
                };
                json::write_json(&sidecar_path(path), &sidecar)
            }
            other => Err(Error::invalid(format!("{}: cannot write volumes as '.{other}'", path.display()))),
        }
    }
}

fn extension_of(path: &Path) -> String {
    path.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default()
}

/// `<name>.json` beside `<name>.npy`.
pub fn sidecar_path(npy_path: &Path) -> PathBuf {
    npy_path.with_extension("json")
}

fn load_npy(path: &Path) -> Result<Volume> {
    let array = npy::read_array_shaped::<u8>(path, &[None, None, None])?;
    let shape = [array.shape[0], array.shape[1], array.shape[2]];
    let sidecar_file = sidecar_path(path);
    if !sidecar_file.exists() {
        return Err(Error::format(
            path,
            format!("missing JSON sidecar {} with the voxel size", sidecar_file.display()),
        ));
    }
    let sidecar: Sidecar = json::read_json(&sidecar_file)?;
    if sidecar.shape_zyx != shape {
        return Err(Error::format(
            &sidecar_file,
            format!("sidecar shape {:?} does not match the array's {:?}", sidecar.shape_zyx, shape),
        ));
    }
    validate_geometry(&sidecar_file, shape, sidecar.voxel_size_mm, sidecar.bbox_min_mm)?;
    let mut volume = Volume::new(shape, array.data, sidecar.voxel_size_mm);
    volume.bbox_min_xyz = sidecar.bbox_min_mm;
    for a in 0..3 {
        volume.bbox_max_xyz[a] += sidecar.bbox_min_mm[a];
    }
    Ok(volume)
}

/// Checks a non-empty shape and a positive, finite voxel size.
pub(crate) fn validate_geometry(path: &Path, shape: [usize; 3], voxel_xyz: [f64; 3], min_xyz: [f64; 3]) -> Result<()> {
    if shape.contains(&0) {
        return Err(Error::format(path, format!("empty volume: shape (z, y, x) = {shape:?}")));
    }
    if voxel_xyz.iter().any(|v| !v.is_finite() || *v <= 0.0) || min_xyz.iter().any(|v| !v.is_finite()) {
        return Err(Error::format(path, format!("voxel size {voxel_xyz:?} mm must be positive and finite")));
    }
    Ok(())
}
