//! brdf: to be written.
