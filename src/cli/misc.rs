//! `synth`, `export`, `export-scene`, `inspect` and `send`.

use std::time::Instant;

use anyhow::Result;
use matfusion::app::export::{export_published, export_scene as export_scene_files};
use matfusion::scene::Scene;
use matfusion::synth::{synthesize, SynthOptions};

use super::args::{ExportArgs, ExportSceneArgs, InspectArgs, LdrArgs, ResampleArgs, SendArgs, SynthArgs};
use super::progress_bar;

/// `matfusion synth`.
pub fn synth(a: &SynthArgs) -> Result<()> {
    let scene = Scene::load(&a.scene)?;
    let n = a.frames.unwrap_or(usize::MAX).min(scene.trajectory.len()) + scene.holdout.len();
    let pb = progress_bar(n as u64, "synth");
    let start = Instant::now();
    let mut done = 0u64;
    let opts = SynthOptions {
        spp: a.spp,
        max_frames: a.frames,
    };
    let report = synthesize(&scene, &a.out, &opts, &mut |_, _| {
        done += 1;
        pb.set_position(done);
    })?;
    pb.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let rays = report.stats.closest_rays + report.stats.shadow_rays;
    println!(
        "synth {}: {} frames + {} held-out views into {} in {:.1} s ({:.2} M rays/s)",
        scene.name,
        report.frames,
        report.holdout_frames,
        a.out.display(),
        secs,
        rays as f64 / secs / 1e6
    );
    Ok(())
}

/// `matfusion export`.
pub fn export(a: &ExportArgs) -> Result<()> {
    let s = export_published(&a.dir, a.out.as_deref(), a.up)?;
    println!(
        "wrote {} and {} ({} objects, {} triangles, snapshot {})",
        s.glb.display(),
        s.mitsuba_scene.display(),
        s.objects,
        s.triangles,
        s.version
    );
    Ok(())
}

/// `matfusion export-scene`.
pub fn export_scene(a: &ExportSceneArgs) -> Result<()> {
    let scene = Scene::load(&a.scene)?;
    let (objects, cameras) = export_scene_files(&scene, &a.out)?;
    println!(
        "exported {objects} objects and {cameras} cameras to {}",
        a.out.display()
    );
    Ok(())
}

/// `matfusion ldr`.
pub fn ldr(a: &LdrArgs) -> Result<()> {
    use matfusion::app::ldr::{convert_to_ldr, Exposure, LdrOptions};
    let opts = LdrOptions {
        exposure: match a.exposure {
            Some(x) => Exposure::Fixed(x),
            None => Exposure::ClipShare(a.clip_percent / 100.0),
        },
        response: matfusion::app::replay::parse_response(&a.response)?,
        jpeg_quality: (!a.png).then_some(a.quality),
        nice_slam: a.nice_slam.clone(),
    };
    let r = convert_to_ldr(&a.seq, &a.out, &opts)?;
    println!(
        "wrote {} frames to {}: exposure {:.4}, response {}, {}, {:.2} % of the pixels clipped",
        r.frames,
        r.sequence.display(),
        r.exposure,
        r.response,
        r.jpeg_quality
            .map_or("PNG".to_string(), |q| format!("JPEG quality {q}")),
        100.0 * r.clipped_share
    );
    Ok(())
}

/// `matfusion resample`.
pub fn resample(a: &ResampleArgs) -> Result<()> {
    let r = matfusion::app::resample::resample_sequence(&a.seq, &a.out, a.size)?;
    println!(
        "wrote {} frames of {}x{} to {} (from {}x{}, scale {:.4}, cropped about the centre)",
        r.frames,
        r.to[0],
        r.to[1],
        r.sequence.display(),
        r.from[0],
        r.from[1],
        r.scale
    );
    Ok(())
}

/// `matfusion inspect`.
pub fn inspect(a: &InspectArgs) -> Result<()> {
    let s = matfusion::app::inspect::inspect(&a.seq)?;
    let k = s.intrinsics;
    println!("sequence {} ({:?} layout)", a.seq.display(), s.layout);
    println!("  frames: {} at {:.2} fps", s.frames, s.fps);
    println!(
        "  intrinsics: {}x{} fx {:.3} fy {:.3} cx {:.3} cy {:.3}",
        k.width, k.height, k.fx, k.fy, k.cx, k.cy
    );
    let d = &s.diagnostics;
    println!(
        "  bad poses {}, dropped without pose {}, dropped invalid pose {}, without depth {}, unused files {}",
        d.bad_poses, d.dropped_without_pose, d.dropped_invalid_pose, d.without_depth, d.unused_frame_files
    );
    println!("  camera centres within {} .. {} m", s.centres.0, s.centres.1);
    for f in &s.first_frames {
        match &f.decoded {
            Ok(d) => println!(
                "  frame {}: t = {:.3} s, mean radiance {:.4}, {} flagged pixels, depth {}, decoded in {:.1} ms",
                f.index,
                d.timestamp,
                d.mean_radiance,
                d.flagged_pixels,
                if d.depth { "yes" } else { "no" },
                d.decode_ms
            ),
            Err(e) => println!("  frame {}: {e}", f.index),
        }
    }
    if let Some(n) = s.pixel_noise {
        println!(
            "  pixel noise: {:.1} % of the radiance (smooth surfaces of these frames; a lobe's view dependence \
             much below it is hard to tell from noise)",
            100.0 * n
        );
    }
    if let Some((triangles, objects)) = s.mesh {
        println!("  mesh: {triangles} triangles, {objects} objects");
    }
    Ok(())
}

/// `matfusion send`.
pub fn send(a: &SendArgs) -> Result<()> {
    let reader = matfusion::io::sequence::open_sequence(&a.seq)?;
    let opts = matfusion::live::SendOptions {
        realtime: a.realtime,
        format: a.format.into(),
        max_frames: a.frames,
        preload: a.preload,
        name: format!("matfusion send {}", a.seq.display()),
    };
    let r = matfusion::live::send_sequence(reader.as_ref(), &a.to, &opts)?;
    println!(
        "send {} -> {}: {} frames sent ({} not sent), {} queued, {} dropped, {} rejected; \
         {:.1} MB in {:.2} s ({:.1} frames/s); server: {}",
        a.seq.display(),
        a.to,
        r.sent,
        r.not_sent,
        r.queued,
        r.dropped,
        r.rejected,
        r.bytes as f64 / 1e6,
        r.seconds,
        r.frames_per_second,
        r.server_summary
    );
    Ok(())
}
