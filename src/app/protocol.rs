//! The source paper's evaluation protocol in one call (`matfusion evaluate`): replay a
//! sequence with the target frames left out, render the targets with the estimate and with
//! its diffuse-only reconstruction (the baseline), and evaluate both against the captured
//! targets ([`crate::app::report`]).
//!
//! The output folder gets `estimate/` (the replay's outputs), `targets/` (the captured
//! targets as float EXRs, whatever the sequence's layout), `ours/`, `baseline/` (the
//! renders) and `report/`.

use std::path::PathBuf;

use crate::app::replay::replay;
use crate::app::report::{evaluate, EvalConfig, Report};
use crate::app::views::{held_out_views, Holdout, ViewSettings};
use crate::eval::DEFAULT_PIXELS_PER_DEGREE;
use crate::io::image::{write_exr, ExrCompression, ExrPrecision};
use crate::io::load_mesh;
use crate::io::published::read_published;
use crate::pipeline::{PipelineOptions, RunReport};
use crate::render::estimated::{EstimatedMaterials, Reconstruction};
use crate::{Error, Result};

/// What the protocol evaluates.
#[derive(Clone, Debug)]
pub struct ProtocolRequest {
    /// The sequence folder (any supported layout).
    pub seq: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Mesh with per-face object ids (default: `SEQ/mesh.ply`).
    pub mesh: Option<PathBuf>,
    /// Leave every K-th frame out and evaluate on those (default: `SEQ/holdout/`).
    pub holdout_every: Option<usize>,
    /// Use only the first N frames of the sequence (and of `SEQ/holdout/`).
    pub frames: Option<usize>,
    /// How the targets are rendered (the seed is also the estimate's).
    pub view: ViewSettings,
    /// Threads of the replay's pool.
    pub threads: Option<usize>,
}

/// The protocol's steps, reported as they start.
#[derive(Clone, Debug, PartialEq)]
pub enum ProtocolStep {
    /// 1/4: the replay with the targets left out.
    Replay,
    /// 2/4: the targets read from this folder.
    Targets(PathBuf),
    /// 3/4: this many targets rendered with the estimate and with the baseline.
    Render(usize),
    /// 4/4: the evaluation.
    Eval,
}

/// What the protocol produced.
#[derive(Clone, Debug)]
pub struct ProtocolReport {
    /// The replay's report.
    pub replay: RunReport,
    /// The evaluation's report (`report/report.json`).
    pub report: Report,
}

/// Runs the protocol; `step` is told each step as it starts, `progress(done, total)` of the
/// renders and of the evaluation as they go.
pub fn run_protocol(
    req: &ProtocolRequest,
    step: &mut dyn FnMut(ProtocolStep),
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<ProtocolReport> {
    let estimate = req.out.join("estimate");
    let targets_dir = req.out.join("targets");
    let rule = Holdout::for_sequence(&req.seq, req.holdout_every).ok_or_else(|| Error::Sequence {
        path: req.seq.clone(),
        reason: "no holdout/ folder of held-out views: give --holdout-every K".into(),
    })?;
    step(ProtocolStep::Replay);
    let opts = PipelineOptions {
        seed: req.view.seed,
        holdout_every: rule.replay_every(),
        max_frames: req.frames,
        threads: req.threads,
        ..Default::default()
    };
    let replayed = replay(&req.seq, &estimate, req.mesh.as_deref(), opts)?;

    step(ProtocolStep::Targets(rule.folder(&req.seq)));
    std::fs::create_dir_all(&targets_dir).map_err(|e| Error::io(&targets_dir, e))?;
    let views = held_out_views(&req.seq, rule, req.frames)?;
    for v in &views {
        let name = targets_dir.join(format!("frame{:06}.exr", v.number));
        write_exr(&name, &v.image, ExrPrecision::Float, ExrCompression::ZIP16)?;
    }
    let poses: Vec<_> = views.iter().map(|v| (v.number, v.camera.pose)).collect();
    let intrinsics = views[0].camera.intrinsics;

    step(ProtocolStep::Render(poses.len()));
    let mesh_path = req.mesh.clone().unwrap_or_else(|| req.seq.join("mesh.ply"));
    let (mesh, _) = load_mesh(&mesh_path)?;
    let published = read_published(&estimate, &mesh)?;
    let total = 2 * poses.len();
    for (k, (which, dir)) in [
        (Reconstruction::Full, "ours"),
        (Reconstruction::DiffuseOnly, "baseline"),
    ]
    .into_iter()
    .enumerate()
    {
        let est = EstimatedMaterials::new(&mesh, &published.objects, &published.vertex_albedo, which)
            .map_err(|e| Error::Invalid(format!("{}: {e}", estimate.display())))?;
        let view = ViewSettings {
            progressive: false,
            ..req.view
        };
        let mut done = |n: usize, _| progress((k * poses.len() + n) as u64, total as u64);
        super::render::render_views(
            &mesh,
            &est,
            intrinsics,
            &poses,
            &req.out.join(dir),
            &view,
            false,
            &mut done,
        )?;
    }

    step(ProtocolStep::Eval);
    let config = EvalConfig::new(
        targets_dir,
        vec![req.out.join("ours"), req.out.join("baseline")],
        vec!["ours".into(), "baseline".into()],
        req.out.join("report"),
        DEFAULT_PIXELS_PER_DEGREE,
        3,
    )?;
    let report = evaluate(&config, progress)?;
    Ok(ProtocolReport {
        replay: replayed,
        report,
    })
}
