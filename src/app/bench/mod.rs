//! `matfusion bench`: what the estimator's budgets buy, measured on ground-truth sequences.
//!
//! - [`sweep`]: the budgets (pixels per frame, Monte Carlo samples per element and per
//!   observation, the refinement and BRDF ray schedules) varied one at a time and all
//!   together around the defaults; for each setting a replay with the held-out views left
//!   out (`holdout/`, or else every [`SWEEP_HOLDOUT_EVERY`]-th frame), its errors against
//!   the sequence's `truth/materials.json` (albedo relative error of
//!   the Lambertian objects, roughness and specular error of the glossy ones) and the
//!   HDR-FLIP of the held-out views rendered with the estimate against the captured ones;
//!   against wall time and per-frame work. Writes `sweep.csv` and `sweep.png` (Pareto front
//!   per panel, default setting marked) and says where the default sits on each front.
//! - [`scale`]: the same estimator over the same frames on the mesh subdivided to 10k ..
//!   1M+ faces, the sequence's frames cycled to thousands of frames: time per frame and
//!   resident memory as the run goes on, per mesh size. Writes `scale.csv` and `scale.png`.
//! - [`zoo`]: the estimator on the scene zoo (rooms rendered by Mitsuba 3): its errors per
//!   object and per vertex against each scene's truth, and their distributions over scenes
//!   and seeds. Writes `zoo_objects.csv`, `zoo_runs.csv` and `zoo.json`.
//!
//! It runs replays and renders and writes files; the numbers it reports come from
//! [`crate::pipeline::Metrics`] and from comparisons with the truth.

mod front;
mod plot;
mod rows;
mod scale;
mod sweep;
pub mod zoo;

use std::path::Path;

pub use front::{default_position, knee, pareto_front, returns_knee, RETURNS_GAIN};
pub use rows::{fill_combined, overall, read_sweep_csv, SweepRow, ALL_SEQUENCES};
pub use scale::{memory_mb, scale, subdivide, Cycled, ScaleOptions, ScaleRow, ScaleRun};
pub use sweep::{plot_sweep, settings, sweep, Knob, Setting, SweepOptions, DEFAULT_KNOB, SWEEP_HOLDOUT_EVERY};

use crate::io::atomic::write_atomic;
use crate::snapshot::ObjectEstimate;
use crate::{Error, Result};

/// Errors of an estimate against the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MaterialErrors {
    /// Lambertian objects (truth specular 0): mean over objects of the largest per-channel
    /// relative albedo error.
    pub albedo_rel: f64,
    /// Glossy objects: mean |roughness - truth| (an object reported diffuse counts with
    /// roughness 1, specular 0, as published).
    pub roughness: f64,
    /// Glossy objects: mean |specular - truth|.
    pub specular: f64,
}

/// Compares published objects with a `truth/materials.json` document (emitters skipped).
pub fn material_errors(est: &[ObjectEstimate], truth: &serde_json::Value) -> MaterialErrors {
    let (mut alb, mut rgh, mut spc) = (Vec::new(), Vec::new(), Vec::new());
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    for t in truth["objects"].as_array().map_or(&[][..], |v| v.as_slice()) {
        if t["emitter"] == true {
            continue;
        }
        let Some(e) = t["id"].as_u64().and_then(|id| est.iter().find(|o| o.id as u64 == id)) else {
            continue;
        };
        if f(&t["specular"]) == 0.0 {
            let err = (0..3)
                .map(|c| match e.albedo {
                    Some(a) if a[c].is_finite() => {
                        (a[c] as f64 - f(&t["albedo"][c])).abs() / f(&t["albedo"][c]).max(1e-3)
                    }
                    _ => 1.0,
                })
                .fold(0.0, f64::max);
            alb.push(err);
        } else {
            rgh.push((e.roughness as f64 - f(&t["roughness"])).abs());
            spc.push((e.specular as f64 - f(&t["specular"])).abs());
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    MaterialErrors {
        albedo_rel: mean(&alb),
        roughness: mean(&rgh),
        specular: mean(&spc),
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| Error::Sequence {
        path: path.to_path_buf(),
        reason: format!("not JSON: {e}"),
    })
}

pub(crate) fn write_csv<T: serde::Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut text = String::new();
    for (i, r) in rows.iter().enumerate() {
        let v = serde_json::to_value(r).map_err(|e| Error::Invalid(format!("csv: {e}")))?;
        let obj = v
            .as_object()
            .ok_or_else(|| Error::Invalid("csv row is not an object".into()))?;
        if i == 0 {
            text += &obj.keys().cloned().collect::<Vec<_>>().join(",");
            text.push('\n');
        }
        let cells: Vec<String> = obj
            .values()
            .map(|c| match c {
                serde_json::Value::String(s) => s.replace(',', ";"),
                serde_json::Value::Null => "nan".into(),
                other => other.to_string(),
            })
            .collect();
        text += &cells.join(",");
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

/// Sequences under `dir` that [`sweep`] can use (a `truth/materials.json` and a mesh).
pub fn is_ground_truth(seq: &Path) -> bool {
    seq.join("truth/materials.json").exists() && seq.join("mesh.ply").exists()
}
