//! Readers and writers: the edge of the crate where files come in and go out.
//! Nothing here estimates; everything here names the file in its errors.

pub mod atomic;
pub mod image;
pub mod mesh;
pub mod ply;
pub mod published;
pub mod sequence;
pub mod wire;

pub use mesh::load_mesh;
