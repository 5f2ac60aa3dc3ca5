//! The representation network of the thesis (§3.1, §5.1–5.3): a Mip-NeRF-style MLP that stores an
//! image, a set of blurred images or a volume's blur pyramid of (σs, σa) in its weights.
//!
//! - [`config`]: the JSON configuration (thesis Table A.1 keys plus ours) and the parameter count;
//! - [`network`]: the positional encoding (Eqs. 2.1, 2.2) and the MLP, forward and backward;
//! - [`grid`]: the `grid` representation: a prefiltered multiresolution feature grid and a small
//!   MLP decoder (issue 14);
//! - [`data`]: training data from a PNG (with blurred levels) or a `blur-pyramid` output;
//! - [`model`]: a network with its domain and output normalisation; save, load and parallel query;
//! - [`train`]: Adam, MSE, the cosine schedule, random sampling over positions and levels.

pub mod config;
pub mod data;
pub mod grid;
pub mod model;
pub mod network;
pub mod sampling;
pub mod stencils;
pub mod train;

pub use config::Config;
pub use model::{Domain, Model};
pub use sampling::{SamplePlan, drop_faces, interior_region, stencil_region};
pub use stencils::RepnetStencils;
pub use train::{GridData, TrainOptions, TrainSummary, evaluate, evaluate_per_level, train};
