//! Reading the mesh of a run: a PLY with per-face object ids, or one without them (each
//! connected component then becomes an object, with a warning the caller shows).

use std::path::Path;

use crate::mesh::Mesh;
use crate::{Error, Result};

/// Reads the mesh of a run. A mesh whose faces carry no `object_id` gets one object per
/// connected component (as [`crate::io::ply::read_ply`] does); the returned warning says so.
pub fn load_mesh(path: &Path) -> Result<(Mesh, Option<String>)> {
    let mesh = crate::io::ply::read_ply(path)?;
    let head = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let end = head
        .windows(10)
        .position(|w| w == b"end_header")
        .unwrap_or(head.len().min(65536));
    let header = String::from_utf8_lossy(&head[..end]);
    let mut in_face = false;
    let mut has_ids = false;
    for line in header.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["element", name, ..] => in_face = *name == "face",
            ["property", .., "object_id"] if in_face => has_ids = true,
            _ => {}
        }
    }
    let warning = (!has_ids).then(|| {
        format!(
            "mesh {} has no per-face object_id: using its {} connected components as objects",
            path.display(),
            mesh.object_ids().len()
        )
    });
    Ok((mesh, warning))
}
