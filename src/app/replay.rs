//! A replay of a recorded sequence (`matfusion replay`): the sequence and its mesh opened,
//! object names read, and the pipeline run into an output folder.

use std::collections::BTreeMap;
use std::path::Path;

use crate::io::load_mesh;
use crate::io::sequence::{open_sequence, SequenceReader};
use crate::mesh::Mesh;
use crate::pipeline::{Pipeline, PipelineOptions, RunReport};
use crate::{Error, Result};

/// A replay's inputs, opened.
pub struct ReplayInputs {
    /// The sequence's reader.
    pub reader: Box<dyn SequenceReader>,
    /// The mesh with per-face object ids.
    pub mesh: Mesh,
    /// Said when the mesh has no per-face object ids (its connected components are used).
    pub mesh_warning: Option<String>,
}

/// Opens the sequence in `seq` and its mesh (`mesh`, default `SEQ/mesh.ply`).
pub fn open_replay(seq: &Path, mesh: Option<&Path>) -> Result<ReplayInputs> {
    let reader = open_sequence(seq)?;
    let mesh_path = mesh.map_or_else(|| seq.join("mesh.ply"), Path::to_path_buf);
    let (mesh, mesh_warning) = load_mesh(&mesh_path)?;
    Ok(ReplayInputs {
        reader,
        mesh,
        mesh_warning,
    })
}

/// Replays `seq` (mesh `mesh`, default `SEQ/mesh.ply`) into `out` with `opts` and returns
/// the run's report; the mesh warning, if any, is logged.
pub fn replay(seq: &Path, out: &Path, mesh: Option<&Path>, opts: PipelineOptions) -> Result<RunReport> {
    let inputs = open_replay(seq, mesh)?;
    if let Some(w) = &inputs.mesh_warning {
        log::warn!("{w}");
    }
    Pipeline::replay(inputs.reader, inputs.mesh, out, opts).run()
}

/// The decisions a real-time run recorded, from its `metrics.json` (the `decisions`
/// field), for [`crate::pipeline::PipelineOptions::decisions`]; errors name the file and
/// what is wrong.
pub fn read_decisions(path: &Path) -> Result<crate::pipeline::budget::RunDecisions> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |reason: String| Error::Invalid(format!("{}: {reason}", path.display()));
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let d = v
        .get("decisions")
        .ok_or_else(|| bad("no \"decisions\" field (not a metrics.json of this version?)".into()))?;
    let d: crate::pipeline::budget::RunDecisions =
        serde_json::from_value(d.clone()).map_err(|e| bad(format!("decisions: {e}")))?;
    d.validate().map_err(bad)?;
    Ok(d)
}

/// Reads a JSON map of object names, `{"<id>": "<name>", ...}`.
pub fn read_names(path: &Path) -> Result<BTreeMap<u32, String>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |reason: String| Error::Invalid(format!("{}: {reason}", path.display()));
    let raw: BTreeMap<String, String> =
        serde_json::from_str(&text).map_err(|e| bad(format!("expected {{\"<id>\": \"<name>\"}}: {e}")))?;
    raw.into_iter()
        .map(|(k, v)| {
            let id = k
                .parse::<u32>()
                .map_err(|_| bad(format!("key {k:?} is not an object id")))?;
            Ok((id, v))
        })
        .collect()
}
