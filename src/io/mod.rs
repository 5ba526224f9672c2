//! Readers and writers: the edge of the crate where files come in and go out.
//! Nothing here estimates; everything here names the file in its errors.

pub mod gltf;
pub mod image;
pub mod mitsuba;
pub mod ply;
pub mod sequence;
pub mod wire;
