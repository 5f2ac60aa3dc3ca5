//! Evaluation of the four configs of one volume against each other and against the thesis:
//! Table 5.9 (the representation network's stencil error), Table 5.10 (RMSE of the appearance),
//! speed against error (what Monte Carlo would cost at a prediction's error), and the settings
//! that produced each config. `compare` writes one volume's [`Comparison`]; `report` gathers
//! several into `REPORT.md` ([`summary`]).
//!
//! - [`runs`]: reading `out/<v>/`: which configs ran, their `log.json` times and commands, D's
//!   noise, the representation network's logs; the configs' positions must be identical;
//! - [`comparison`]: the numbers, through [`crate::metrics`], as JSON and markdown;
//! - [`speed`]: the equal-error cost of Monte Carlo;
//! - [`thesis`]: the thesis's values for the five test volumes;
//! - [`summary`]: the combined report over volumes.

pub mod comparison;
pub mod runs;
pub mod speed;
pub mod summary;
pub mod thesis;

pub use comparison::{Comparison, compare_volume};

use serde::{Deserialize, Serialize};

/// The thesis's four configurations (§5.4, Fig. 5.17).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Config {
    A,
    B,
    C,
    D,
}

impl Config {
    pub const ALL: [Config; 4] = [Config::A, Config::B, Config::C, Config::D];

    /// `a` … `d`: JSON keys and folder suffixes.
    pub fn key(self) -> &'static str {
        match self {
            Config::A => "a",
            Config::B => "b",
            Config::C => "c",
            Config::D => "d",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Config::A => "A",
            Config::B => "B",
            Config::C => "C",
            Config::D => "D",
        }
    }

    pub fn dir_name(self) -> String {
        format!("config-{}", self.key())
    }

    pub fn description(self) -> &'static str {
        match self {
            Config::A => "box-blurred grid (summed-area table) → stencils → RPNN",
            Config::B => "Gaussian-blurred grid → stencils → RPNN",
            Config::C => "representation network → stencils → RPNN",
            Config::D => "Monte Carlo path tracing of the raw volume (ground truth)",
        }
    }

    /// B and C sample the Gaussian pyramid, whose time is part of theirs.
    pub fn uses_gauss_pyramid(self) -> bool {
        matches!(self, Config::B | Config::C)
    }
}
