//! Deterministic test volumes (docs/pipeline.md §3.4, thesis §5.3).
//!
//! Four slabs whose 2D (y, x) pattern is extruded along z (`edge`, `checker`, `stripes`,
//! `colorchecker`, thesis Figs. 5.6–5.9) and a 5 mm sphere with a halftoned colour shell
//! (`sphere5mm9`, standing in for "Sphere 5 mm 9", Fig. 5.15). Every volume has a thin air border.
//! A [`Generator`] is a volume's name with its options; serialised, it is the sidecar's
//! `generator` field, so a sidecar says exactly how to make its volume again.
//! [`training`] draws the appearance network's random training volumes (never one of the five).

pub mod halftone;
mod slabs;
mod sphere;
pub mod targets;
pub mod training;
pub mod training_set;

pub use slabs::{CheckerOptions, SlabOptions, TileOptions};
pub use sphere::SphereOptions;

use crate::materials::Materials;
use crate::volume::Volume;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The volumes' names, in the order `make-volumes` writes them.
pub const NAMES: [&str; 5] = ["edge", "checker", "stripes", "colorchecker", "sphere5mm9"];

/// A volume and the options it is made with; `{"name": …, "options": {…}}` in JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", content = "options", rename_all = "lowercase")]
pub enum Generator {
    /// Black | white halves split along x.
    Edge(SlabOptions),
    /// Black/white checkerboard in (y, x).
    Checker(CheckerOptions),
    /// C, M, Y, K, W stripes along x.
    Stripes(SlabOptions),
    /// Checkerboard of all five printing materials.
    ColorChecker(CheckerOptions),
    /// A sphere with a white core and a halftoned colour shell.
    Sphere5mm9(SphereOptions),
    /// The large benchmark block (`make-volumes --tile`), not one of the five test volumes.
    Tile(TileOptions),
}

impl Generator {
    /// The five volumes with their default options, in the order of [`NAMES`].
    pub fn all() -> [Generator; 5] {
        [
            Generator::Edge(SlabOptions::default()),
            Generator::Checker(CheckerOptions::default()),
            Generator::Stripes(SlabOptions::default()),
            Generator::ColorChecker(CheckerOptions::default()),
            Generator::Sphere5mm9(SphereOptions::default()),
        ]
    }

    /// The volume `name` with default options.
    pub fn by_name(name: &str) -> Result<Generator> {
        Self::all().into_iter().find(|g| g.name() == name).ok_or_else(|| {
            Error::invalid(format!("unknown volume '{name}': the generated volumes are {}", NAMES.join(", ")))
        })
    }

    pub fn name(&self) -> &'static str {
        match self {
            Generator::Edge(_) => "edge",
            Generator::Checker(_) => "checker",
            Generator::Stripes(_) => "stripes",
            Generator::ColorChecker(_) => "colorchecker",
            Generator::Sphere5mm9(_) => "sphere5mm9",
            Generator::Tile(_) => "tile",
        }
    }

    /// Array shape (z, y, x): fixed per volume, as in the thesis.
    pub fn shape(&self) -> [usize; 3] {
        match self {
            Generator::Edge(_) => slabs::EDGE_SHAPE,
            Generator::Checker(_) => slabs::CHECKER_SHAPE,
            Generator::Stripes(_) => slabs::STRIPES_SHAPE,
            Generator::ColorChecker(_) => slabs::COLORCHECKER_SHAPE,
            Generator::Sphere5mm9(_) => sphere::SPHERE_SHAPE,
            Generator::Tile(o) => slabs::tile_shape(o).unwrap_or([0; 3]),
        }
    }

    /// One line on what the volume shows.
    pub fn description(&self) -> &'static str {
        match self {
            Generator::Edge(_) => "black | white halves split along x (thesis Fig. 5.6)",
            Generator::Checker(_) => "black/white checkerboard in (y, x), 1 mm cells (Fig. 5.7)",
            Generator::Stripes(_) => "equal stripes of cyan, magenta, yellow, black, white along x (Fig. 5.8)",
            Generator::ColorChecker(_) => "checkerboard of all five materials, 1 mm cells (Fig. 5.9)",
            Generator::Sphere5mm9(_) => "5 mm sphere, white core, halftoned C/M/Y/K/W shell of 0.15 mm (Fig. 5.15)",
            Generator::Tile(_) => "white block with the colour checker's pattern in its top layer (benchmark)",
        }
    }

    /// Makes the volume; the same options always give the same labels, on every platform.
    pub fn build(&self) -> Result<Volume> {
        match self {
            Generator::Edge(o) => slabs::edge(o),
            Generator::Checker(o) => slabs::checker(o),
            Generator::Stripes(o) => slabs::stripes(o),
            Generator::ColorChecker(o) => slabs::colorchecker(o),
            Generator::Sphere5mm9(o) => sphere::sphere5mm9(o),
            Generator::Tile(o) => slabs::tile(o),
        }
    }

    /// The sidecar's `generator` field.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("options are plain numbers")
    }
}

/// The volumes with their sizes, for a tool's `--help`.
pub fn catalogue() -> String {
    let [vx, vy, vz] = crate::volume::PRINTER_VOXEL_MM_XYZ;
    let mut text =
        String::from("Volumes (z × y × x voxels, printer voxels of 0.0423 × 0.0847 × 0.027 mm in x, y, z):\n");
    for g in Generator::all() {
        let [z, y, x] = g.shape();
        let mm = format!("{:.2} × {:.2} × {:.2} mm", z as f64 * vz, y as f64 * vy, x as f64 * vx);
        text += &format!("  {:<13}{z} × {y} × {x} ({mm}): {}\n", g.name(), g.description());
    }
    text + "Each has an air border of 2 voxels; options and defaults are in data/volumes/README.md.\n\
            --tile XxYxZ (mm) writes the benchmark block tile<X>x<Y>x<Z>: white, with the colour checker's\n\
            pattern in its top 0.5 mm (make bench-tile uses 25x25x5: 590 x 295 x 185 voxels inside the border)."
}

/// How many voxels of each label the volume holds, keyed by material name (labels that occur only).
pub fn label_counts(volume: &Volume) -> BTreeMap<String, usize> {
    let mut counts = [0usize; 256];
    for &l in &volume.labels {
        counts[l as usize] += 1;
    }
    let materials = Materials::thesis_table();
    (0..=255u8)
        .filter(|&l| counts[l as usize] > 0)
        .map(|l| (materials.get(l).map_or_else(|| format!("label {l}"), |m| m.name.clone()), counts[l as usize]))
        .collect()
}

/// The array extent inside an air border of `border` voxels, or an error if none is left.
fn inner_shape(shape: [usize; 3], border: usize) -> Result<[usize; 3]> {
    if shape.iter().any(|&n| n <= 2 * border) {
        return Err(Error::invalid(format!(
            "an air border of {border} voxels leaves nothing inside a volume of {shape:?} (z, y, x) voxels"
        )));
    }
    Ok(shape.map(|n| n - 2 * border))
}

/// A length option that must be positive and finite.
fn check_length(what: &str, mm: f64) -> Result<()> {
    if mm.is_finite() && mm > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(format!("{what} must be a positive length in mm, got {mm}")))
    }
}

// Smooth functions shared by the colour textures of the generators (only +, −, ×, ÷, so every
// platform computes them identically).

/// 3t² − 2t³ of t clamped to [0, 1].
pub(crate) fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A smooth wave of period 1 between 0 and 1: smoothstep of a triangle wave.
pub(crate) fn wave(s: f64) -> f64 {
    let f = s - s.floor();
    smoothstep(1.0 - (2.0 * f - 1.0).abs())
}

/// A unit vector of the plane, by rejection from the square (no trigonometry).
pub(crate) fn unit2(rng: &mut crate::rng::Pcg32) -> [f64; 2] {
    loop {
        let v = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
        let r2 = v[0] * v[0] + v[1] * v[1];
        if r2 > 1e-4 && r2 <= 1.0 {
            return v.map(|c| c / r2.sqrt());
        }
    }
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::materials::AIR;

    #[test]
    fn names_shapes_and_json_agree() {
        for (g, name) in Generator::all().iter().zip(NAMES) {
            assert_eq!(g.name(), name);
            let json = g.to_json();
            assert_eq!(json["name"], name, "{json}");
            let back: Generator = serde_json::from_value(json).unwrap();
            assert_eq!(&back, g);
            assert_eq!(g.build().unwrap().shape, g.shape());
        }
        assert!(Generator::by_name("cube").unwrap_err().to_string().contains("cube"));
    }

    #[test]
    fn missing_options_take_their_defaults() {
        let g: Generator = serde_json::from_str(r#"{"name": "sphere5mm9", "options": {"seed": 3}}"#).unwrap();
        assert_eq!(g, Generator::Sphere5mm9(SphereOptions { seed: 3, ..SphereOptions::default() }));
    }

    #[test]
    fn border_option_is_air_and_checked() {
        let g = Generator::Edge(SlabOptions { border: 5 });
        let v = g.build().unwrap();
        let [nz, ny, nx] = v.shape;
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let outside = [z, y, x].iter().zip(v.shape).any(|(&i, n)| i < 5 || i >= n - 5);
                    assert_eq!(v.get(z, y, x) == AIR, outside, "({z}, {y}, {x})");
                }
            }
        }
        let err = Generator::Checker(CheckerOptions { border: 40, ..Default::default() }).build().unwrap_err();
        assert!(err.to_string().contains("border of 40"), "{err}");
    }

    #[test]
    fn counts_are_named() {
        let counts = label_counts(&Generator::Edge(SlabOptions::default()).build().unwrap());
        assert_eq!(counts.keys().collect::<Vec<_>>(), ["air", "black", "white"]);
        assert_eq!(counts["black"], counts["white"]);
    }
}
