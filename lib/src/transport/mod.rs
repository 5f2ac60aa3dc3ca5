//! Monte Carlo volumetric path tracing of the raw voxel volume: the ground truth of Config D.
//!
//! Light transport of thesis Eq. 1.17 (no emission) with σs, σa per voxel and channel,
//! Henyey–Greenstein scattering, and a smooth dielectric surface (n = 1.5 by default) at every
//! material–air face (docs/pipeline.md §8).
//!
//! - [`optics`]: Fresnel, refraction, phase-function sampling;
//! - [`medium`]: per-channel properties and the majorant super-voxel grid;
//! - [`walk`]: one path (delta tracking in pure super-voxels, exact voxel walk at interfaces);
//! - [`render`]: the appearance estimator over many voxels, with errors and stopping rules;
//! - [`output`]: mc-render's files (the appearance, its standard error and samples, the sidecar).

pub mod medium;
pub mod optics;
pub mod output;
pub mod render;
pub mod walk;

pub use output::{merge_appearance_shards, write_appearance};
pub use render::{Appearance, RenderReport, RenderSettings, RenderSidecar, ShardOf, render};
