//! Printer materials and their optical coefficients per colour channel.
//!
//! The file format is the reference implementation's: a JSON list of
//! `{label, name, albedo[3], density[3], anisotropy[3]}` with σs = albedo·density and
//! σa = density − σs, in mm⁻¹, channels R, G, B. The shipped default is thesis Table 3.1.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const CYAN: u8 = 0;
pub const MAGENTA: u8 = 1;
pub const YELLOW: u8 = 2;
pub const BLACK: u8 = 3;
pub const WHITE: u8 = 4;
pub const AIR: u8 = 5;
pub const TRANSPARENT: u8 = 6;

/// Number of colour channels (R, G, B).
pub const CHANNELS: usize = 3;

/// The thesis's Table 3.1, embedded so every tool has a default.
pub const THESIS_TABLE_JSON: &str = include_str!("../../data/materials/thesis-table-3.1.json");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Material {
    pub label: u8,
    pub name: String,
    pub albedo: [f64; CHANNELS],
    pub density: [f64; CHANNELS],
    pub anisotropy: [f64; CHANNELS],
}

impl Material {
    /// (σs, σa) in mm⁻¹ for one colour channel.
    pub fn coefficients(&self, channel: usize) -> (f64, f64) {
        let sigma_s = self.albedo[channel] * self.density[channel];
        (sigma_s, self.density[channel] - sigma_s)
    }
}

/// A validated set of materials, indexed by label.
#[derive(Debug, Clone, PartialEq)]
pub struct Materials {
    by_label: Vec<Option<Material>>,
}

/// An output's description of its materials when the built-in thesis table was used.
pub const BUILT_IN_DESCRIPTION: &str = "thesis Table 3.1 (built in)";

impl Materials {
    /// How a tool's output names its materials: the file it was given, or [`BUILT_IN_DESCRIPTION`].
    pub fn source_description(file: Option<&Path>) -> String {
        file.map_or_else(|| BUILT_IN_DESCRIPTION.to_string(), |p| p.display().to_string())
    }

    /// The materials file a [`Self::source_description`] names: `None` for the built-in table.
    pub fn file_of_description(description: &str) -> Option<&str> {
        (!description.starts_with("thesis Table 3.1")).then_some(description)
    }

    pub fn thesis_table() -> Self {
        Self::from_json(THESIS_TABLE_JSON, Path::new("<built-in thesis Table 3.1>")).expect("shipped table is valid")
    }

    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json(&text, path)
    }

    /// Loads `path`, or the thesis table when `None`.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self> {
        path.map_or_else(|| Ok(Self::thesis_table()), Self::load)
    }

    pub fn from_json(text: &str, path: &Path) -> Result<Self> {
        let list: Vec<Material> =
            serde_json::from_str(text).map_err(|e| Error::format(path, format!("invalid materials file: {e}")))?;
        Self::from_list(list).map_err(|message| Error::format(path, message))
    }

    fn from_list(list: Vec<Material>) -> std::result::Result<Self, String> {
        let mut by_label: Vec<Option<Material>> = vec![None; 256];
        for m in list {
            for c in 0..CHANNELS {
                let ok = m.density[c].is_finite()
                    && m.density[c] >= 0.0
                    && (0.0..=1.0).contains(&m.albedo[c])
                    && m.anisotropy[c].is_finite()
                    && m.anisotropy[c].abs() < 1.0;
                if !ok {
                    return Err(format!(
                        "material {} ({}): channel {c} needs density ≥ 0, albedo in [0, 1] and |anisotropy| < 1",
                        m.label, m.name
                    ));
                }
            }
            let slot = &mut by_label[m.label as usize];
            if slot.is_some() {
                return Err(format!("label {} is defined twice", m.label));
            }
            *slot = Some(m);
        }
        if by_label[AIR as usize].as_ref().is_some_and(|m| m.density.iter().any(|&d| d != 0.0)) {
            return Err("air (label 5) must have zero density".into());
        }
        Ok(Materials { by_label })
    }

    pub fn get(&self, label: u8) -> Option<&Material> {
        self.by_label[label as usize].as_ref()
    }

    pub fn list(&self) -> impl Iterator<Item = &Material> {
        self.by_label.iter().flatten()
    }

    /// (σs, σa) for a label and channel; labels not in the file are an error for the caller to
    /// have caught with [`Self::check_labels`], so this panics on them.
    pub fn coefficients(&self, label: u8, channel: usize) -> (f64, f64) {
        match self.get(label) {
            Some(m) => m.coefficients(channel),
            None if label == AIR || label == TRANSPARENT => (0.0, 0.0),
            None => panic!("label {label} is not in the materials table"),
        }
    }

    /// (σs, σa), with labels the file lacks treated as clear (0, 0); for renderers that have
    /// already checked the labels of their volume.
    pub fn coefficients_or_clear(&self, label: u8, channel: usize) -> (f64, f64) {
        self.get(label).map_or((0.0, 0.0), |m| m.coefficients(channel))
    }

    /// A 256-entry lookup of (σs, σa) for one channel.
    pub fn coefficient_table(&self, channel: usize) -> [(f64, f64); 256] {
        let mut table = [(0.0, 0.0); 256];
        for m in self.list() {
            table[m.label as usize] = m.coefficients(channel);
        }
        table
    }

    /// Errors naming `path` if any label that occurs (`present[label]`) has no material.
    /// Air and transparent default to (0, 0) when the file omits them (docs/pipeline.md §2).
    pub fn check_labels(&self, present: &[bool; 256], path: &Path) -> Result<()> {
        let missing: Vec<u8> = (0..=255u8)
            .filter(|&l| present[l as usize] && self.get(l).is_none() && l != AIR && l != TRANSPARENT)
            .collect();
        if missing.is_empty() {
            Ok(())
        } else {
            Err(Error::format(path, format!("labels {missing:?} are not in the materials file (known labels are 0–6)")))
        }
    }
}

impl Materials {
    /// [`Self::check_labels`] with each label's voxel count (`counts[label]`), which the error
    /// gives for every label that has no material.
    pub fn check_label_counts(&self, counts: &[u64; 256], path: &Path) -> Result<()> {
        let missing: Vec<u8> = (0..=255u8)
            .filter(|&l| counts[l as usize] > 0 && self.get(l).is_none() && l != AIR && l != TRANSPARENT)
            .collect();
        if missing.is_empty() {
            return Ok(());
        }
        let known: Vec<String> = self.list().map(|m| m.label.to_string()).collect();
        let each: Vec<String> = missing
            .iter()
            .map(|&l| {
                let n = counts[l as usize];
                format!("label {l}: {n} voxel{}", if n == 1 { "" } else { "s" })
            })
            .collect();
        Err(Error::format(
            path,
            format!(
                "labels {missing:?} are not in the materials file ({}; it has labels {})",
                each.join(", "),
                known.join(", ")
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_table_round_trips_the_coefficients() {
        let m = Materials::thesis_table();
        // Table 3.1, white: σs 5.99, 9.00, 23.98; σa 0.01, 0.003, 0.02.
        let expected = [(5.99, 0.01), (9.00, 0.003), (23.98, 0.02)];
        for (c, &(s, a)) in expected.iter().enumerate() {
            let (gs, ga) = m.coefficients(WHITE, c);
            assert!((gs - s).abs() < 1e-9 && (ga - a).abs() < 1e-9, "white channel {c}: {gs} {ga}");
        }
        let (s, a) = m.coefficients(CYAN, 0);
        assert!((s - 0.45).abs() < 1e-12 && (a - 8.55).abs() < 1e-12);
        assert_eq!(m.coefficients(AIR, 1), (0.0, 0.0));
    }

    #[test]
    fn missing_label_is_named() {
        let m = Materials::from_json(
            r#"[{"label":4,"name":"white","albedo":[1,1,1],"density":[1,1,1],"anisotropy":[0.4,0.4,0.4]}]"#,
            Path::new("m.json"),
        )
        .unwrap();
        let mut present = [false; 256];
        present[4] = true;
        present[2] = true;
        present[5] = true;
        let err = m.check_labels(&present, Path::new("vol.npy")).unwrap_err().to_string();
        assert!(err.contains("vol.npy") && err.contains("[2]"), "{err}");
    }

    #[test]
    fn missing_label_is_named_with_its_count() {
        let m = Materials::thesis_table();
        let mut counts = [0u64; 256];
        counts[4] = 10;
        counts[7] = 3;
        counts[200] = 1;
        let err = m.check_label_counts(&counts, Path::new("vol.gz")).unwrap_err().to_string();
        assert!(
            err.contains("vol.gz")
                && err.contains("labels [7, 200]")
                && err.contains("label 7: 3 voxels")
                && err.contains("label 200: 1 voxel"),
            "{err}"
        );
        counts[7] = 0;
        counts[200] = 0;
        counts[5] = 2;
        assert!(m.check_label_counts(&counts, Path::new("vol.gz")).is_ok());
    }

    #[test]
    fn invalid_albedo_is_rejected() {
        let err = Materials::from_json(
            r#"[{"label":4,"name":"white","albedo":[1.5,1,1],"density":[1,1,1],"anisotropy":[0.4,0.4,0.4]}]"#,
            Path::new("m.json"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("m.json") && err.contains("albedo"), "{err}");
    }
}
