//! PNG pictures of the pipeline's data, the counterparts of the thesis's figures: the surface
//! appearance seen along an axis (Figs. 5.18–5.22), material and coefficient slices (Figs.
//! 5.6–5.9), (σs, σa) scatter plots (Figs. 5.10, 5.12–5.16), training curves (Figs. 5.2, 5.5),
//! labelled panels, and the comparison (appearance and ΔE2000 maps) and several-sides figures.
//!
//! Anisotropic voxels are resampled (nearest neighbour) to square pixels in millimetres, by
//! default of the finer in-plane voxel size. Text uses a built-in 5 × 7 pixel font. Every PNG
//! is written atomically.

pub mod charts;
pub mod colormap;
pub mod figures;
pub mod font;
pub mod plot;
pub mod view;
