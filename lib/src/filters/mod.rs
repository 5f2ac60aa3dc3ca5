//! Filters over voxel fields: separable linear operators along the axes (Gaussian blur and its
//! derivative, with the boundary folded in), the exact summed-area table of label counts, and
//! the 9-level blur pyramid built from them.

pub mod box_sum;
pub mod compact_pyramid;
pub mod pyramid;
pub mod separable;
