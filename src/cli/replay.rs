//! `replay` and `live`: a run of the pipeline with a progress bar (and, with `--rerun`, the
//! Rerun live view), then its one-screen summary.

use anyhow::{bail, Context, Result};
use matfusion::app::replay::{open_replay, read_decisions, read_names};
use matfusion::io::load_mesh;
use matfusion::pipeline::{Budget, Pipeline, PipelineOptions, RunReport};

use super::args::{BatchArgs, LiveArgs, ReplayArgs};
use super::progress_bar;

/// `matfusion replay`.
pub fn replay(a: &ReplayArgs, threads: Option<usize>) -> Result<()> {
    #[cfg(not(feature = "rerun"))]
    if let Some(t) = &a.rerun {
        bail!("--rerun {t}: this matfusion was built without the Rerun live view (build it with `cargo build --release --features rerun`)");
    }
    let budget = a.budget.map_or(
        if a.realtime || a.decisions.is_some() {
            Budget::Realtime
        } else {
            Budget::Full
        },
        Budget::from,
    );
    let mut opts = PipelineOptions {
        realtime: a.realtime,
        seed: a.seed,
        holdout_every: a.holdout_every,
        max_frames: a.frames,
        threads,
        ..PipelineOptions::preset(budget)
    };
    if let Some(p) = a.pixel_budget {
        opts.budget.pixels = p;
    }
    if let Some(t) = a.publish_interval {
        opts.publish_interval = Some(publish_interval(t)?);
        opts.budget.publish_every = 0;
    }
    opts.finish = finish(a.finish)?;
    if let Some(n) = a.publish_every {
        opts.budget.publish_every = n;
    }
    if let Some(n) = &a.names {
        opts.names = Some(read_names(n)?);
    }
    if a.fixed_budget {
        opts.adaptive = None;
    }
    if let Some(d) = &a.decisions {
        opts.decisions = Some(read_decisions(d)?);
    }
    opts.up = a.up;
    let response = matfusion::app::replay::parse_response(&a.response)?;
    let inputs = open_replay(&a.seq, a.mesh.as_deref(), response)?;
    if let Some(w) = &inputs.mesh_warning {
        log::warn!("{w}");
    }
    let total = opts
        .max_frames
        .map_or(inputs.reader.len(), |m| m.min(inputs.reader.len())) as u64;
    let pb = progress_bar(total, "replay");
    let mut run = Pipeline::replay(inputs.reader, inputs.mesh, &a.out, opts);
    let progress = run.progress();
    #[cfg(feature = "rerun")]
    let view = match &a.rerun {
        Some(t) => Some(matfusion::viewer::Follow {
            view: matfusion::viewer::RerunView::open(t, Default::default())?,
            progress: run.progress(),
            snapshots: run.subscribe(),
            reader: matfusion::io::sequence::open_sequence(&a.seq)?,
        }),
        None => None,
    };
    let report = std::thread::scope(|s| {
        let handle = s.spawn(move || run.run());
        #[cfg(feature = "rerun")]
        let logger = view.map(|v| s.spawn(move || v.run()));
        for p in progress {
            pb.set_position(p.frames_seen);
            pb.set_message(progress_message(&p));
        }
        #[cfg(feature = "rerun")]
        if let Some(l) = logger {
            let _ = l.join();
        }
        handle.join()
    });
    pb.finish_and_clear();
    let report = match report {
        Ok(r) => r?,
        Err(_) => bail!("the replay panicked"),
    };
    print_summary(&format!("replay {} -> {}", a.seq.display(), a.out.display()), &report);
    Ok(())
}

/// `matfusion batch`.
pub fn batch(a: &BatchArgs, threads: Option<usize>) -> Result<()> {
    use matfusion::app::batch::{read_manifest, run_batch, run_entries, summarize, EntryStatus};
    if a.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let mut entries = read_manifest(&a.manifest)?;
    if a.list {
        for e in &entries {
            println!("{}", serde_json::to_string(e)?);
        }
        return Ok(());
    }
    if a.summarize {
        let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let s = summarize(&entries, &a.out, a.jobs, threads)?;
        println!(
            "batch {} -> {}: {} done, {} reused, {} failed (summarised from {})",
            a.manifest.display(),
            a.out.display(),
            s.done,
            s.reused,
            s.failed,
            a.out.join(".rows").display()
        );
        return Ok(());
    }
    if !a.only.is_empty() {
        let known: Vec<String> = entries.iter().filter_map(|e| e.name.clone()).collect();
        if let Some(unknown) = a.only.iter().find(|n| !known.contains(n)) {
            bail!(
                "--only {unknown}: {} has no entry of that name (names: {})",
                a.manifest.display(),
                known.join(", ")
            );
        }
        entries.retain(|e| e.name.as_ref().is_some_and(|n| a.only.contains(n)));
    }
    let pb = progress_bar(entries.len() as u64, "batch");
    let report = |r: &matfusion::app::batch::BatchRow| {
        pb.inc(1);
        let line = match r.status {
            EntryStatus::Done => format!("{}: done, {} frames used, {:.1} s", r.name, r.frames_used, r.wall_s),
            EntryStatus::Reused => format!("{}: unchanged since its finished run, reused", r.name),
            EntryStatus::Failed => format!("{}: FAILED: {}", r.name, r.reason),
        };
        if pb.is_hidden() {
            eprintln!("{line}");
        } else {
            pb.println(line);
        }
    };
    if !a.only.is_empty() {
        let (rows, _, _) = run_entries(&entries, &a.out, a.jobs, threads, &report)?;
        pb.finish_and_clear();
        let failed = rows.iter().filter(|r| r.status == EntryStatus::Failed).count();
        if failed > 0 {
            bail!(
                "{failed} of {} sequences failed (reasons in {})",
                rows.len(),
                a.out.join(".rows").display()
            );
        }
        return Ok(());
    }
    let s = run_batch(&entries, &a.out, a.jobs, threads, &report)?;
    pb.finish_and_clear();
    println!(
        "batch {} -> {}: {} done, {} reused, {} failed, {} at a time ({} threads each), wall {:.1} s; {}",
        a.manifest.display(),
        a.out.display(),
        s.done,
        s.reused,
        s.failed,
        s.jobs,
        s.threads_per_job,
        s.wall_s,
        a.out.join("batch.json").display()
    );
    if s.failed > 0 {
        bail!(
            "{} of {} sequences failed (reasons in batch.json)",
            s.failed,
            s.entries.len()
        );
    }
    Ok(())
}

/// `matfusion live`.
pub fn live(a: &LiveArgs, threads: Option<usize>) -> Result<()> {
    let mut opts = PipelineOptions {
        realtime: !a.deterministic,
        seed: a.seed,
        threads,
        ..PipelineOptions::preset(a.budget.into())
    };
    if let Some(p) = a.pixel_budget {
        opts.budget.pixels = p;
    }
    if let Some(t) = a.publish_interval {
        opts.publish_interval = Some(publish_interval(t)?);
        opts.budget.publish_every = 0;
    }
    opts.finish = finish(a.finish)?;
    if let Some(n) = a.publish_every {
        opts.budget.publish_every = n;
    }
    if let Some(n) = &a.names {
        opts.names = Some(read_names(n)?);
    }
    if a.fixed_budget {
        opts.adaptive = None;
    }
    opts.up = a.up;
    if !(a.idle_timeout.is_finite() && a.idle_timeout > 0.0) {
        bail!("--idle-timeout must be a positive number of seconds");
    }
    let (mesh, warning) = load_mesh(&a.mesh)?;
    if let Some(w) = warning {
        log::warn!("{w}");
    }
    let live = matfusion::live::LiveOptions {
        limits: matfusion::io::wire::Limits {
            max_pixels: a.max_pixels,
        },
        idle_timeout: std::time::Duration::from_secs_f64(a.idle_timeout),
        max_streams: a.max_streams,
    };
    let server = matfusion::live::LiveServer::bind(&a.listen, live)?;
    let stop = server.shutdown_handle();
    let mut signals = signal_hook::iterator::Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
        .context("installing the SIGINT/SIGTERM handler")?;
    let signal_handle = signals.handle();
    let watcher = std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            eprintln!("matfusion live: signal {sig}: ending the stream and writing the final snapshot");
            stop.shutdown();
        }
    });
    eprintln!(
        "matfusion live: listening on {} (wire v{}), publishing into {}",
        server.local_addr(),
        matfusion::io::wire::VERSION,
        a.out.display()
    );
    // The terminal's status line: frames used, the budget scale, drops, latency.
    let status = |p: &mut Pipeline| {
        let rx = p.progress();
        std::thread::spawn(move || {
            let pb = live_status_line();
            for m in rx {
                pb.set_message(format!(
                    "{}, latency {:.1} ms",
                    progress_message(&m),
                    m.latency.as_secs_f64() * 1e3
                ));
                pb.tick();
            }
            pb.finish_and_clear();
        });
    };
    let report = server.run(mesh, &a.out, opts, status);
    signal_handle.close();
    let _ = watcher.join();
    let report = report?;
    print_summary(&format!("live {} -> {}", a.listen, a.out.display()), &report);
    Ok(())
}

/// The finish phase's line of the summary.
fn print_finish(f: &matfusion::pipeline::FinishMetrics) {
    let s = &f.spent;
    let outcome = if s.complete {
        "everything the frames deferred was done".to_string()
    } else {
        format!(
            "stopped by its budget with {} elements still without irradiance and {} glossy objects not fully topped up",
            s.elements_pending, s.glossy_pending
        )
    };
    let to_snapshot = f
        .last_frame_to_snapshot_s
        .map_or(String::new(), |t| format!("; last frame to final snapshot {t:.2} s"));
    println!(
        "finish: {:.2} s of {:.2} s ({:.2} s kept for the final snapshot){to_snapshot}; {} steps, {:.3} M rays \
         (initial samples {}, BRDF offers and top-ups {} ({} deferred offers made, {} left), unobserved {}, refinement {}): {outcome}",
        f.work_s,
        f.budget_s.unwrap_or(f64::INFINITY),
        f.reserve_s,
        s.steps,
        (s.initial_rays + s.brdf_rays + s.unobserved_rays + s.refine_rays) as f64 / 1e6,
        s.initial_rays,
        s.brdf_rays,
        s.offers,
        s.offers_pending,
        s.unobserved_rays,
        s.refine_rays
    );
}

/// `--finish`: a non-negative number of seconds, `inf` for no bound (`None`).
fn finish(seconds: f64) -> Result<Option<std::time::Duration>> {
    if seconds.is_nan() || seconds < 0.0 {
        bail!("--finish must be 0, a positive number of seconds or inf, not {seconds}");
    }
    Ok((seconds.is_finite()).then(|| std::time::Duration::from_secs_f64(seconds)))
}

/// `--publish-interval`: a positive, finite number of seconds.
fn publish_interval(seconds: f64) -> Result<std::time::Duration> {
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--publish-interval must be a positive number of seconds, not {seconds}");
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}

/// The live run's status line (hidden when stderr is not a terminal).
fn live_status_line() -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new_spinner();
    pb.set_style(
        indicatif::ProgressStyle::with_template("live {spinner} {elapsed_precise} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    pb
}

/// The progress line's message: frames used, and in real time the budget scale and the
/// frames dropped.
fn progress_message(p: &matfusion::pipeline::Progress) -> String {
    let mut m = format!("{} used", p.frames_used);
    if p.scale < 1.0 {
        m += &format!(", budget x{:.2}", p.scale);
    }
    if p.dropped > 0 {
        m += &format!(", {} dropped", p.dropped);
    }
    m
}

/// The one-screen summary of a run (replay or live).
pub fn print_summary(title: &str, report: &RunReport) {
    let m = &report.metrics;
    let f = &m.frames;
    let reasons: Vec<String> = f
        .skipped_by_reason
        .iter()
        .map(|(r, n)| format!("{n} {}", r.name()))
        .collect();
    let drops: Vec<String> = f.dropped_by_reason.iter().map(|(r, n)| format!("{n} {r}")).collect();
    println!(
        "{title}: {} frames in, {} used, {} skipped{}, {} dropped{}",
        f.frames_in,
        f.used,
        f.skipped,
        if reasons.is_empty() {
            String::new()
        } else {
            format!(" ({})", reasons.join(", "))
        },
        f.dropped,
        if drops.is_empty() {
            String::new()
        } else {
            format!(" ({})", drops.join(", "))
        }
    );
    let b = &m.budget_scale;
    if b.reduced > 0 {
        println!(
            "budget adapted to the machine: {} of {} frames below the full budget (scale mean {:.2}, min {:.2}); \
             the scale of every frame is in metrics.json (decisions.scale)",
            b.reduced, b.frames, b.mean, b.min
        );
    }
    print_objects(report);
    print_light(report);
    let l = &m.latency_ms;
    println!(
        "latency p50 {:.1} ms p99 {:.1} ms (decode p50 {:.1} ms, associate {:.1} ms, accumulate {:.1} ms, snapshot {:.1} ms); \
         {} snapshots; {:.2} M rays; wall {:.2} s ({:.1} frames/s, {} threads)",
        l.overall.p50,
        l.overall.p99,
        l.decode.p50,
        l.associate.p50,
        l.accumulate.p50,
        l.snapshot.p50,
        m.snapshots,
        m.rays.total as f64 / 1e6,
        m.wall_time_s,
        m.frames_per_second,
        m.threads
    );
    if let Some(fin) = m.finish.as_ref().filter(|f| f.budget_s.is_some() || m.realtime) {
        print_finish(fin);
    }
    println!(
        "work skipped: {} redundant frames observed lightly; BRDF fits stopped (found diffuse) for objects {:?}; \
         {} invalid pixels cast no ray ({} clipped pixels kept as lower bounds); {} snapshot states superseded",
        f.redundant,
        m.diffuse_objects_frozen.keys().collect::<Vec<_>>(),
        m.pixels.flagged - m.pixels.clipped,
        m.pixels.clipped,
        m.states_superseded
    );
    if let Some(g) = &m.ingest {
        println!(
            "live: {} connections, {} streams ({} refused, {} protocol errors, {} disconnects), {:.1} MB in; \
             arrival to published snapshot p50 {:.0} ms p99 {:.0} ms",
            g.connections,
            g.streams,
            g.refused_connections,
            g.protocol_errors,
            g.disconnects,
            g.bytes_in as f64 / 1e6,
            m.latency_ms.to_snapshot.p50,
            m.latency_ms.to_snapshot.p99
        );
    }
}

/// The final snapshot's light balance: light inferred where no frame saw it, or a warning
/// when the light seen does not account for the surfaces' radiance.
fn print_light(report: &RunReport) {
    let l = &report.snapshot.light;
    for x in &l.inferred {
        println!(
            "inferred light on object {}{}, never seen: radiance {:.2} {:.2} {:.2} (sigma {:.2} {:.2} {:.2}) over {:.2} m^2",
            x.id,
            x.name.as_deref().map(|n| format!(" ({n})")).unwrap_or_default(),
            x.emission[0],
            x.emission[1],
            x.emission[2],
            x.emission_sigma[0],
            x.emission_sigma[1],
            x.emission_sigma[2],
            x.area_m2
        );
    }
    if l.accepted {
        println!(
            "light no frame saw: {:.0} % of the observed surfaces' irradiance, inferred (F {:.0}); albedos rest on it",
            100.0 * l.unexplained,
            l.f_statistic
        );
    } else if l.unexplained >= 0.1 {
        println!(
            "warning: the light seen accounts for {:.0} % of what the surfaces send; the rest was not resolved \
             (F {:.0}), so albedos may read up to {:.0} % high (per object: uncertainty.unexplained_light)",
            100.0 * (1.0 - l.unexplained),
            l.f_statistic,
            100.0 * l.unexplained
        );
    }
    if !l.clipped.is_empty() {
        let constrained = l.clipped.iter().filter(|c| c.constrained).count();
        println!(
            "{} emitters clipped (beyond the camera's range): radiance solved from the light they cast, {} of them \
             constrained",
            l.clipped.len(),
            constrained
        );
        for c in &l.clipped {
            let rel = c.relative_sigma();
            println!(
                "  object {}{}: {:.0} % of its pixels clipped at {:.2}; radiance {:.2} {:.2} {:.2} (camera units), {}",
                c.id,
                c.name.as_deref().map(|n| format!(" ({n})")).unwrap_or_default(),
                100.0 * c.clipped_share,
                c.floor.iter().copied().fold(0.0f32, f32::max),
                c.emission[0],
                c.emission[1],
                c.emission[2],
                if c.constrained {
                    format!("sigma {:.0} %", 100.0 * rel)
                } else {
                    "NOT constrained: a lower bound only, albedos lit by it read high".to_string()
                }
            );
        }
        let worst = report
            .snapshot
            .objects
            .iter()
            .map(|o| o.uncertainty.clipped_light_sigma)
            .fold(0.0f32, f32::max);
        if worst > 0.1 {
            println!(
                "warning: albedos resting on clipped emitters are uncertain by up to {:.0} % (per object: \
                 uncertainty.clipped_light_sigma)",
                100.0 * worst
            );
        }
    }
    if !l.assumed_ceilings.is_empty() {
        println!(
            "no frame saw the ceiling (objects {:?}): it reflects with the ceiling albedo prior",
            l.assumed_ceilings
        );
    }
}

/// The table of objects of a run's final snapshot.
fn print_objects(report: &RunReport) {
    println!(
        "{:>4} {:<14} {:>20} {:>6} {:>6} {:>5} {:>8} {:>9}",
        "id", "name", "albedo", "rough", "spec", "emit", "conf", "obs"
    );
    for o in &report.snapshot.objects {
        let albedo = match (o.albedo, o.emission) {
            (_, Some(e)) => format!("L {:.2} {:.2} {:.2}", e[0], e[1], e[2]),
            (Some(a), _) => format!("{:.3} {:.3} {:.3}", a[0], a[1], a[2]),
            _ => "-".into(),
        };
        println!(
            "{:>4} {:<14} {:>20} {:>6.3} {:>6.3} {:>5} {:>8.2} {:>9}",
            o.id,
            o.name.as_deref().unwrap_or("-"),
            albedo,
            o.roughness,
            o.specular,
            if o.emitter { "yes" } else { "" },
            o.uncertainty.albedo_confidence,
            o.observations
        );
    }
}
