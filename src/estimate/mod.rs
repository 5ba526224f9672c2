//! The estimator core (no IO, no threads).
pub mod brdf_fit;
