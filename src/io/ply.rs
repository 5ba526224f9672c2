//! TEMPORARY stub.
use crate::{mesh::Mesh, Result};
/// stub
pub fn read_ply(path: &std::path::Path) -> Result<Mesh> {
    Err(crate::Error::Mesh { path: path.into(), reason: "stub".into() })
}
/// stub
pub fn write_ply(_path: &std::path::Path, _mesh: &Mesh, _v: &[()], _ids: bool) -> Result<()> {
    Ok(())
}
