//! A replay of a recorded sequence (`matfusion replay`): the sequence and its mesh opened,
//! object names read, and the pipeline run into an output folder.

use std::collections::BTreeMap;
use std::path::Path;

use crate::color::Response;
use crate::io::load_mesh;
use crate::io::sequence::{open_sequence_with, SequenceReader};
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

/// Opens the sequence in `seq` (8-bit frames linearised with `response`) and its mesh
/// (`mesh`, default `SEQ/mesh.ply`).
pub fn open_replay(seq: &Path, mesh: Option<&Path>, response: Response) -> Result<ReplayInputs> {
    let reader = open_sequence_with(seq, response)?;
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
    let inputs = open_replay(seq, mesh, Response::Srgb)?;
    if let Some(w) = &inputs.mesh_warning {
        log::warn!("{w}");
    }
    Pipeline::replay(inputs.reader, inputs.mesh, out, opts).run()
}

/// A camera response from its command-line form: `srgb`, `linear`, `gamma:G` (G > 0), or
/// the path of a table file (256 linear values, one per 8-bit code from 0 to 255, separated
/// by white space or commas; `#` starts a comment). Errors name the file and the value.
pub fn parse_response(text: &str) -> Result<Response> {
    match text {
        "srgb" => return Ok(Response::Srgb),
        "linear" => return Ok(Response::Linear),
        _ => {}
    }
    if let Some(g) = text.strip_prefix("gamma:") {
        return match g.parse::<f32>() {
            Ok(g) if g.is_finite() && g > 0.0 => Ok(Response::Gamma(g)),
            _ => Err(Error::Invalid(format!(
                "camera response {text:?}: gamma must be a positive number"
            ))),
        };
    }
    let path = Path::new(text);
    if !path.is_file() {
        return Err(Error::Invalid(format!(
            "camera response {text:?}: not srgb, linear or gamma:G, and no such table file"
        )));
    }
    let body = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |reason: String| Error::Invalid(format!("{}: {reason}", path.display()));
    let mut values = Vec::with_capacity(256);
    for (n, line) in body.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("");
        for tok in line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty())
        {
            let v: f32 = tok
                .parse()
                .map_err(|_| bad(format!("line {}: {tok:?} is not a number", n + 1)))?;
            values.push(v);
        }
    }
    let table: [f32; 256] = values.try_into().map_err(|v: Vec<f32>| {
        bad(format!(
            "a response table has 256 values (codes 0-255), found {}",
            v.len()
        ))
    })?;
    Response::from_table(table).map_err(bad)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn responses_parse_and_bad_tables_are_named() {
        assert_eq!(parse_response("srgb").unwrap(), Response::Srgb);
        assert_eq!(parse_response("linear").unwrap(), Response::Linear);
        assert_eq!(parse_response("gamma:2.2").unwrap(), Response::Gamma(2.2));
        assert!(parse_response("gamma:-1").unwrap_err().to_string().contains("positive"));
        assert!(parse_response("nonsense")
            .unwrap_err()
            .to_string()
            .contains("no such table file"));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("response.txt");
        let values: Vec<String> = (0..256).map(|i| format!("{}", (i as f32 / 255.0).powf(2.0))).collect();
        std::fs::write(&path, format!("# measured\n{}\n", values.join(", "))).unwrap();
        let r = parse_response(path.to_str().unwrap()).unwrap();
        assert!((r.decode(0.5) - 0.25).abs() < 1e-3);
        std::fs::write(&path, values[..200].join(" ")).unwrap();
        let e = parse_response(path.to_str().unwrap()).unwrap_err().to_string();
        assert!(e.contains("response.txt") && e.contains("found 200"), "{e}");
        std::fs::write(&path, format!("{} x", values[..255].join(" "))).unwrap();
        let e = parse_response(path.to_str().unwrap()).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("\"x\""), "{e}");
    }
}
