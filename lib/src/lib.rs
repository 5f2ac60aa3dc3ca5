//! `printvol`: the core library of the print-appearance pipeline.
//!
//! The modules follow the pipeline's stages in order (see `docs/pipeline.md` of the project):
//!
//! - [`error`]: one error type whose messages name the file and the fault;
//! - [`io`]: `.npy` arrays, `*_discrete_volume.gz` volumes and JSON sidecars, all written atomically;
//! - [`limits`]: the one documented limit on what a reader allocates for a size taken from a file;
//! - [`materials`]: printer materials and their (σs, σa) per colour channel;
//! - [`volume`]: the labelled voxel volume with its anisotropic voxel size;
//! - [`generate`]: the deterministic test volumes (`edge`, `checker`, `stripes`, `colorchecker`, `sphere5mm9`);
//! - [`filters`]: separable Gaussian filtering, the summed-area table and the 9-level blur pyramid;
//! - [`surface`]: the visible outer voxels, their exposed faces and normals;
//! - [`transport`]: Monte Carlo volumetric path tracing of the raw volume (Config D, the ground truth);
//! - [`rng`]: the seeded, keyed random streams shared by the generators and the renderer;
//! - [`vdb`]: OpenVDB files: our writer of `FloatGrid`s and `Vec3SGrid`s, label grids read by our own tree reader;
//! - [`metrics`]: RMSE, nRMSE, PSNR, MAPE, ΔE2000 and FLIP between two results, with breakdowns;
//! - [`nn`]: the small neural-network engine (dense layers, ReLU, their backward passes) over `gemm`;
//! - [`repnet`]: the representation network (encoding, MLP, training, save/load, query);
//! - [`stencil`]: the appearance network's 9-level stencils from box sums (Config A) or the Gaussian pyramid (Config B);
//! - [`rpnn`]: the appearance network m34 (Rittig et al. 2021): forward and backward passes, model folders;
//! - [`evaluation`]: Configs A–D of a volume against each other and the thesis (Tables 5.9, 5.10, speed against error);
//! - [`picture`]: PNG figures: surface views, slices, scatter plots, training curves, panels;
//! - [`optimize`]: print preparation: the materials under a face chosen by gradient descent through
//!   box stencils and m34 so that the face shows a target texture;
//! - [`log`]: JSON-lines logs and progress bars shared by every tool.

pub mod error;
pub mod evaluation;
pub mod filters;
pub mod generate;
pub mod io;
pub mod limits;
pub mod log;
pub mod materials;
pub mod metrics;
pub mod nn;
pub mod optimize;
pub mod picture;
pub mod repnet;
pub mod rng;
pub mod rpnn;
pub mod stencil;
pub mod surface;
pub mod transport;
pub mod vdb;
pub mod volume;

pub use error::{Error, Result};
