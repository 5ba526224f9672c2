//! `render`, `render-scene`, `eval` and `evaluate`: renders and the evaluation protocol.

use std::time::Instant;

use anyhow::{Context, Result};
use matfusion::app::protocol::{run_protocol, ProtocolRequest, ProtocolStep};
use matfusion::app::render::{render_scene as render_scene_camera, RenderRequest};
use matfusion::app::report::{evaluate as evaluate_report, summary, EvalConfig};
use matfusion::app::views::ViewSettings;
use matfusion::io::image::{write_exr, ExrCompression, ExrPrecision};
use matfusion::scene::Scene;

use super::args::{EvalArgs, EvaluateArgs, RenderArgs, RenderSceneArgs};
use super::progress_bar;
use super::replay::print_summary;

/// `matfusion render`.
pub fn render(a: &RenderArgs) -> Result<()> {
    let req = RenderRequest {
        seq: a.seq.clone(),
        materials: a.materials.clone(),
        poses: a.poses.clone(),
        cam: a.cam.clone(),
        mesh: a.mesh.clone(),
        out: a.out.clone(),
        diffuse_only: a.diffuse_only,
        holdout_every: a.holdout_every,
        frames: a.frames,
        edit: a.edit.clone(),
        view: ViewSettings {
            spp: a.spp,
            max_depth: a.max_depth,
            seed: a.seed,
            progressive: a.progressive,
        },
        preview: a.preview,
    };
    let pb = progress_bar(0, "render");
    let start = Instant::now();
    let done = matfusion::app::render::render(&req, &mut |n, total| {
        pb.set_length(total as u64);
        pb.set_position(n as u64);
    })?;
    pb.finish_and_clear();
    if let Some(e) = &done.edit {
        println!(
            "edit {}: {} virtual objects and lights (ids from {}), estimated emitters x {}",
            e.path.display(),
            e.parts,
            e.first_id,
            e.emitter_scale
        );
    }
    println!(
        "rendered {} {} views at {} spp in {:.1} s -> {}",
        done.views,
        if a.diffuse_only { "diffuse-only" } else { "estimated" },
        a.spp,
        start.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// `matfusion render-scene`.
pub fn render_scene(a: &RenderSceneArgs) -> Result<()> {
    let scene = Scene::load(&a.scene)?;
    let start = Instant::now();
    let r = render_scene_camera(&scene, a.camera, a.spp, a.seed, a.max_depth)
        .with_context(|| a.scene.display().to_string())?;
    let secs = start.elapsed().as_secs_f64();
    write_exr(&a.out, &r.image, ExrPrecision::Float, ExrCompression::ZIP16)?;
    let rays = r.stats.closest_rays + r.stats.shadow_rays;
    println!(
        "rendered camera {} at {} spp in {secs:.2} s: {rays} rays ({:.2} M rays/s) -> {}",
        a.camera,
        a.spp,
        rays as f64 / secs / 1e6,
        a.out.display()
    );
    Ok(())
}

/// `matfusion eval`: the report with a progress bar, its summary on stdout.
pub fn eval(a: &EvalArgs) -> Result<()> {
    let config = EvalConfig::new(
        a.reference.clone(),
        a.tests.clone(),
        a.names.clone(),
        a.out.clone(),
        a.ppd,
        a.top,
    )
    .context("eval")?;
    let pb = progress_bar(0, "eval");
    let start = Instant::now();
    let report = evaluate_report(&config, &|done, total| {
        pb.set_length(total);
        pb.set_position(done);
    })
    .context("eval")?;
    pb.finish_and_clear();
    print!("{}", summary(&report, &config.out, start.elapsed().as_secs_f64()));
    Ok(())
}

/// `matfusion evaluate`: the protocol, step by step.
pub fn evaluate(a: &EvaluateArgs, threads: Option<usize>) -> Result<()> {
    let req = ProtocolRequest {
        seq: a.seq.clone(),
        out: a.out.clone(),
        mesh: a.mesh.clone(),
        holdout_every: a.holdout_every,
        frames: a.frames,
        view: ViewSettings {
            spp: a.spp,
            max_depth: a.max_depth,
            seed: a.seed,
            progressive: false,
        },
        threads,
    };
    let pb = progress_bar(0, "evaluate");
    let start = Instant::now();
    let done = run_protocol(
        &req,
        &mut |step| {
            let line = match step {
                ProtocolStep::Replay => format!("== 1/4 replay {} (targets left out)", a.seq.display()),
                ProtocolStep::Targets(dir) => format!("== 2/4 targets from {}", dir.display()),
                ProtocolStep::Render(n) => {
                    format!("== 3/4 render {n} targets with the estimate and the diffuse-only baseline")
                }
                ProtocolStep::Eval => "== 4/4 eval".to_string(),
            };
            pb.set_position(0);
            if pb.is_hidden() {
                println!("{line}");
            } else {
                pb.println(line);
            }
        },
        &|n, total| {
            pb.set_length(total);
            pb.set_position(n);
        },
    )?;
    pb.finish_and_clear();
    print_summary(
        &format!("replay {} -> {}", a.seq.display(), a.out.join("estimate").display()),
        &done.replay,
    );
    print!(
        "{}",
        summary(&done.report, &a.out.join("report"), start.elapsed().as_secs_f64())
    );
    Ok(())
}
