//! Evaluation of the four configs of one volume (and, where they ran, the two fine-tuned variants
//! B tuned and C tuned) against each other and against the thesis:
//! Table 5.9 (the representation network's stencil error), Table 5.10 (RMSE of the appearance),
//! speed against error (what Monte Carlo would cost at a prediction's error), and the settings
//! that produced each config. `compare` writes one volume's [`Comparison`]; `report` gathers
//! several into `REPORT.md` ([`summary`]), with the fine-tuned variants beside B and C.
//!
//! - [`runs`]: reading `out/<v>/`: which configs ran, their `log.json` times and commands, D's
//!   noise, the representation network's logs; the configs' positions must be identical;
//! - [`comparison`]: the numbers, through [`crate::metrics`], as JSON and markdown;
//! - [`speed`]: the equal-error cost of Monte Carlo;
//! - [`thesis`]: the thesis's values for the five test volumes;
//! - [`summary`]: the combined report over volumes;
//! - [`scale`]: each stage's time and memory per voxel and per surface voxel (`bench-scale`).

pub mod comparison;
pub mod runs;
pub mod scale;
pub mod speed;
pub mod stage_log;
pub mod summary;
pub mod thesis;

pub use comparison::{Comparison, compare_volume};

use serde::{Deserialize, Serialize};

/// The thesis's four configurations (§5.4, Fig. 5.17) and the two fine-tuned variants of its
/// proposal (§5.4, §6): B's Gaussian stencils and C's representation-network stencils through an
/// RPNN fine-tuned on stencils of that kind. The variants are optional: where they did not run they
/// are left out of the tables rather than listed as not run. The order of the variants here is the
/// order of every table: A, B, B tuned, C, C tuned, D.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Config {
    A,
    B,
    /// B's Gaussian stencils through the RPNN fine-tuned on Gaussian stencils (`data/models/m34-gauss`).
    #[serde(rename = "b-tuned")]
    BTuned,
    C,
    /// C's representation-network stencils through the RPNN fine-tuned on them (`data/models/m34-repnet`).
    #[serde(rename = "c-tuned")]
    CTuned,
    D,
}

impl Config {
    /// Every config, in table order.
    pub const ALL: [Config; 6] = [Config::A, Config::B, Config::BTuned, Config::C, Config::CTuned, Config::D];

    /// The thesis's four, which are always reported (as not run where they did not).
    pub const CORE: [Config; 4] = [Config::A, Config::B, Config::C, Config::D];

    /// The fine-tuned variants, reported only where they ran.
    pub const TUNED: [Config; 2] = [Config::BTuned, Config::CTuned];

    /// `a` … `d`, `b-tuned`, `c-tuned`: JSON keys and folder suffixes.
    pub fn key(self) -> &'static str {
        match self {
            Config::A => "a",
            Config::B => "b",
            Config::BTuned => "b-tuned",
            Config::C => "c",
            Config::CTuned => "c-tuned",
            Config::D => "d",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Config::A => "A",
            Config::B => "B",
            Config::BTuned => "B tuned",
            Config::C => "C",
            Config::CTuned => "C tuned",
            Config::D => "D",
        }
    }

    /// `config-<key>`.
    pub fn dir_name(self) -> String {
        format!("config-{}", self.key())
    }

    pub fn description(self) -> &'static str {
        match self {
            Config::A => "box-blurred grid (summed-area table) → stencils → RPNN",
            Config::B => "Gaussian-blurred grid → stencils → RPNN",
            Config::BTuned => "Gaussian-blurred grid → stencils → RPNN fine-tuned on Gaussian stencils",
            Config::C => "representation network → stencils → RPNN",
            Config::CTuned => "representation network → stencils → RPNN fine-tuned on representation-network stencils",
            Config::D => "Monte Carlo path tracing of the raw volume (ground truth)",
        }
    }

    /// C and its tuned variant train on the Gaussian pyramid file, whose time is part of theirs
    /// (B builds its compact pyramid inside its own stage, `query-stencils --source gauss-compact`).
    pub fn uses_gauss_pyramid(self) -> bool {
        matches!(self, Config::C | Config::CTuned)
    }

    /// The fine-tuned variants: optional, left out of the tables where they did not run.
    pub fn is_optional(self) -> bool {
        matches!(self, Config::BTuned | Config::CTuned)
    }

    /// The config whose stencils a tuned variant shares (B for B tuned, C for C tuned); itself
    /// for the others.
    pub fn untuned(self) -> Config {
        match self {
            Config::BTuned => Config::B,
            Config::CTuned => Config::C,
            c => c,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Config;

    #[test]
    fn keys_folders_and_order() {
        let keys: Vec<&str> = Config::ALL.iter().map(|c| c.key()).collect();
        assert_eq!(keys, ["a", "b", "b-tuned", "c", "c-tuned", "d"]);
        assert_eq!(Config::BTuned.dir_name(), "config-b-tuned");
        assert_eq!(Config::CTuned.dir_name(), "config-c-tuned");
        for c in Config::ALL {
            // The JSON name is the key, both as a value and as a map key, and reads back.
            assert_eq!(serde_json::to_value(c).unwrap(), serde_json::json!(c.key()));
            assert_eq!(serde_json::from_value::<Config>(serde_json::json!(c.key())).unwrap(), c);
            assert_eq!(c.is_optional(), Config::TUNED.contains(&c));
            assert!(!c.untuned().is_optional());
        }
        let map: std::collections::BTreeMap<Config, u8> = Config::ALL.iter().map(|&c| (c, 0)).collect();
        let text = serde_json::to_string(&map).unwrap();
        assert_eq!(text, r#"{"a":0,"b":0,"b-tuned":0,"c":0,"c-tuned":0,"d":0}"#);
        // Table order is the sort order, so maps keyed by config list them as ALL does.
        assert!(Config::ALL.windows(2).all(|w| w[0] < w[1]));
        assert_eq!((Config::BTuned.untuned(), Config::CTuned.untuned()), (Config::B, Config::C));
        assert!(!Config::BTuned.uses_gauss_pyramid() && Config::CTuned.uses_gauss_pyramid());
    }
}
