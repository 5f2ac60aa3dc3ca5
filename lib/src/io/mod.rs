//! File formats between the stages. Every writer goes through [`atomic`], so a failed or
//! interrupted run never leaves a half-written output behind.

pub mod atomic;
pub mod discrete;
pub mod interrupt;
pub mod json;
pub mod npy;
pub mod png;
pub mod shard;
pub mod tensors;
