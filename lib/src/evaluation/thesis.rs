//! The thesis's own numbers for the five test volumes (Nejedlý 2024, Tables 5.9 and 5.10), to set
//! ours beside.

use super::Config;

/// One test volume as the thesis reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThesisVolume {
    /// Our name of the volume (`data/volumes/<name>.npy`).
    pub name: &'static str,
    /// The thesis's name of it.
    pub label: &'static str,
    /// Table 5.9: normalised RMSE of the representation network's stencil values against the
    /// Gaussian-blurred data.
    pub representation_nrmse: f64,
    /// Table 5.9: the epochs the representation network was trained for.
    pub representation_epochs: u32,
    /// Table 5.10: RMSE of the appearance between `pair.0` (prediction) and `pair.1` (reference).
    pub appearance_rmse: f64,
    pub pair: (Config, Config),
}

/// Thesis Tables 5.9 and 5.10. The slabs compare Config C with Config A (the thesis had no
/// ground truth for them); the complex volume compares C with the Monte Carlo reference D.
pub const VOLUMES: [ThesisVolume; 5] = [
    ThesisVolume {
        name: "edge",
        label: "edge",
        representation_nrmse: 0.141,
        representation_epochs: 15,
        appearance_rmse: 0.190,
        pair: (Config::C, Config::A),
    },
    ThesisVolume {
        name: "checker",
        label: "checker",
        representation_nrmse: 0.148,
        representation_epochs: 15,
        appearance_rmse: 0.145,
        pair: (Config::C, Config::A),
    },
    ThesisVolume {
        name: "stripes",
        label: "stripes",
        representation_nrmse: 0.131,
        representation_epochs: 15,
        appearance_rmse: 0.154,
        pair: (Config::C, Config::A),
    },
    ThesisVolume {
        name: "colorchecker",
        label: "colorchecker",
        representation_nrmse: 0.114,
        representation_epochs: 35,
        appearance_rmse: 0.171,
        pair: (Config::C, Config::A),
    },
    ThesisVolume {
        name: "sphere5mm9",
        label: "Complex volume",
        representation_nrmse: 0.205,
        representation_epochs: 100,
        appearance_rmse: 0.356,
        pair: (Config::C, Config::D),
    },
];

/// The thesis's entry for a volume of ours, by name.
pub fn lookup(name: &str) -> Option<&'static ThesisVolume> {
    VOLUMES.iter().find(|v| v.name == name)
}
