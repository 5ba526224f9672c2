//! `bench sweep` and `bench scale`: the measurements with a progress bar and one line per run.

use anyhow::{bail, Context, Result};
use matfusion::app::bench::zoo::{is_zoo_scene, zoo, Distribution, RealtimeComparison, Share, ZooOptions, ZooSummary};
use matfusion::app::bench::{
    default_position, is_ground_truth, plot_sweep, read_sweep_csv, scale, sweep, ScaleOptions, SweepOptions, SweepRow,
    RETURNS_GAIN,
};
use matfusion::render::DEFAULT_MAX_DEPTH;
use std::path::{Path, PathBuf};

use super::args::BenchCommand;
use super::progress_bar;

/// `matfusion bench`.
pub fn bench(b: BenchCommand, threads: Option<usize>) -> Result<()> {
    match b {
        BenchCommand::Sweep {
            seq,
            from,
            out,
            seeds,
            spp,
            knobs,
        } => {
            if let Some(csv) = from {
                let rows = read_sweep_csv(&csv)?;
                plot_sweep(&out, &rows)?;
                print_default_position(&rows);
                println!("wrote {}", out.join("sweep.png").display());
                return Ok(());
            }
            for s in &seq {
                if !is_ground_truth(s) {
                    bail!(
                        "{}: not a ground-truth sequence (needs truth/materials.json and mesh.ply)",
                        s.display()
                    );
                }
            }
            let o = SweepOptions {
                sequences: seq,
                out: out.clone(),
                seeds,
                spp,
                max_depth: DEFAULT_MAX_DEPTH,
                threads,
                knobs,
            };
            run_sweep(&o)
        }
        BenchCommand::Zoo {
            scenes,
            out,
            seeds,
            budget,
            spp,
            min_visible,
            no_infer_light,
            ldr,
            size,
            realtime,
        } => {
            let scenes = if scenes.is_empty() {
                zoo_scenes(Path::new("replay/zoo"))?
            } else {
                scenes
            };
            for s in &scenes {
                if !is_zoo_scene(s) {
                    bail!(
                        "{}: not a zoo scene (needs truth/materials.json and truth/albedo.ply)",
                        s.display()
                    );
                }
            }
            let o = ZooOptions {
                scenes,
                out,
                seeds,
                budget: budget.into(),
                spp,
                max_depth: DEFAULT_MAX_DEPTH,
                threads,
                min_visible,
                infer_light: !no_infer_light,
                ldr: ldr.then(Default::default),
                size,
                realtime,
            };
            run_zoo(&o)
        }
        BenchCommand::Scale {
            seq,
            out,
            faces,
            frames,
            window,
        } => {
            let o = ScaleOptions {
                sequence: seq,
                out: out.clone(),
                faces,
                frames,
                window,
                threads,
            };
            let (_, runs) = scale(&o, &mut |r| {
                println!(
                    "{} faces ({} elements): {} frames in {:.1} s; latency p50 {:.2} ms p99 {:.2} ms \
                     (associate {:.2}, accumulate {:.2}); final snapshot {:.0} ms; RSS {:.0} -> {:.0} MB (peak {:.0})",
                    r.faces,
                    r.elements,
                    r.frames_used,
                    r.wall_s,
                    r.latency_p50_ms,
                    r.latency_p99_ms,
                    r.associate_p50_ms,
                    r.accumulate_p50_ms,
                    r.snapshot_ms,
                    r.rss_first_mb,
                    r.rss_last_mb,
                    r.peak_mb
                );
            })?;
            println!(
                "{} runs; wrote {}, scale_runs.json and scale.png",
                runs.len(),
                out.join("scale.csv").display()
            );
            Ok(())
        }
    }
}

/// The sweep with one line per run.
fn run_sweep(o: &SweepOptions) -> Result<()> {
    println!(
        "{:<12} {:<26} {:>7} {:>9} {:>9} {:>7} {:>8} {:>8} {:>8} {:>8}",
        "sequence", "setting", "wall s", "frame p50", "frame p99", "Mrays", "albedo", "rough", "spec", "HDR-FLIP"
    );
    let pb = progress_bar(0, "sweep");
    let rows = sweep(o, &mut |done, total, r| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
        let line = format!(
            "{:<12} {:<26} {:>7.2} {:>9.2} {:>9.2} {:>7.2} {:>8.4} {:>8.4} {:>8.4} {:>8.4}",
            r.sequence,
            r.setting,
            r.wall_s,
            r.frame_ms_p50,
            r.frame_ms_p99,
            r.mrays,
            r.albedo_rel,
            r.roughness,
            r.specular,
            r.hdr_flip
        );
        if pb.is_hidden() {
            println!("{line}");
        } else {
            pb.println(line);
        }
    })?;
    pb.finish_and_clear();
    print_default_position(&rows);
    println!(
        "wrote {} and {}",
        o.out.join("sweep.csv").display(),
        o.out.join("sweep.png").display()
    );
    Ok(())
}

/// Prints, per panel of a sweep, whether the default is on the Pareto front and the knee.
fn print_default_position(rows: &[SweepRow]) {
    println!(
        "where the default sits (Pareto front of each panel; its knee by the chord rule, and where \
         doubling the cost stops buying {:.0} % lower error):",
        100.0 * RETURNS_GAIN
    );
    for (panel, on, knee, returns) in default_position(rows) {
        println!(
            "  {panel}: default {} the front; knee: {knee} (chord), {returns} (returns)",
            if on { "on" } else { "OFF" }
        );
    }
}

/// The zoo scenes under `dir`, by name.
fn zoo_scenes(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_zoo_scene(p))
        .collect();
    v.sort();
    if v.is_empty() {
        bail!("no zoo scenes under {}", dir.display());
    }
    Ok(v)
}

/// The zoo bench with one line per run and the summary.
fn run_zoo(o: &ZooOptions) -> Result<()> {
    println!(
        "{:<16} {:>4} {:>8} {:>7} {:>6} {:>9} {:>9} {:>9} {:>7} {:>8} {:>8}",
        "scene",
        "seed",
        "mode",
        "wall s",
        "frames",
        "FLIP ours",
        "FLIP base",
        "vtx p90",
        "dropped",
        "p99 ms",
        "final s"
    );
    let pb = progress_bar(0, "zoo");
    let report = zoo(o, &mut |done, total, r| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
        let line = format!(
            "{:<16} {:>4} {:>8} {:>7.1} {:>6} {:>9.4} {:>9.4} {:>9.4} {:>7} {:>8.1} {:>8.2}",
            r.scene,
            r.seed,
            r.mode,
            r.wall_s,
            r.frames,
            r.flip_ours,
            r.flip_baseline,
            r.vertex_p90,
            r.dropped,
            r.latency_p99_ms,
            r.final_snapshot_s
        );
        if pb.is_hidden() {
            println!("{line}");
        } else {
            pb.println(line);
        }
    })?;
    pb.finish_and_clear();
    match &report.comparison {
        Some(c) => print_comparison(c),
        None => print_zoo_summary(&report.summary),
    }
    println!(
        "wrote {}, zoo_runs.csv and zoo.json",
        o.out.join("zoo_objects.csv").display()
    );
    Ok(())
}

/// Real time against offline: both summaries, then the comparison.
fn print_comparison(c: &RealtimeComparison) {
    println!("offline (full budget):");
    print_zoo_summary(&c.full);
    println!("real time (realtime budget, at the frames' rate, with its finish):");
    print_zoo_summary(&c.realtime);
    let d = |name: &str, d: &Distribution| {
        println!(
            "  {name:<34} n {:>4}  median {:>8.3}  p90 {:>8.3}  max {:>8.3}",
            d.n, d.median, d.p90, d.max
        )
    };
    println!("real time against offline on the same frames:");
    println!(
        "  Lambertian albedo error ratio      median {:.2}  p90 {:.2}",
        c.albedo_ratio_median, c.albedo_ratio_p90
    );
    println!(
        "  lobe error ratio (medians)         roughness {:.2}  specular {:.2}",
        c.roughness_ratio_median, c.specular_ratio_median
    );
    println!(
        "  same emitters found                {} / {} runs",
        c.same_emitters.hits, c.same_emitters.of
    );
    println!(
        "  same glossy objects found          {} / {} runs",
        c.same_glossy.hits, c.same_glossy.of
    );
    println!("  frames dropped                     {}", c.dropped);
    d("per-frame latency p99, ms", &c.latency_p99_ms);
    d("last frame to final snapshot, s", &c.final_snapshot_s);
    d("run start to final emitters held, s", &c.emitters_held_s);
    d("run start to final lobes held, s", &c.lobes_held_s);
}

/// The zoo's distributions, one line each.
pub fn print_zoo_summary(s: &ZooSummary) {
    let d = |name: &str, d: &Distribution| {
        println!(
            "  {name:<34} n {:>4}  median {:>8.4}  p90 {:>8.4}  max {:>8.4}",
            d.n, d.median, d.p90, d.max
        )
    };
    let sh = |name: &str, s: &Share| println!("  {name:<34} {} / {} ({:.0} %)", s.hits, s.of, 100.0 * s.ratio());
    println!("zoo over {} runs:", s.runs);
    d("Lambertian albedo rel. error", &s.lambertian_albedo);
    d("Lambertian albedo bias (signed)", &s.lambertian_bias);
    d("textured per-vertex rel. error", &s.textured_vertex);
    sh("glossy recall (specular >= 0.3)", &s.glossy_recall);
    sh("Lambertian objects reported glossy", &s.false_lobes);
    d("roughness error of detected lobes", &s.roughness_error);
    d("specular error of detected lobes", &s.specular_error);
    sh("emitter recall (seen emitters)", &s.emitter_recall);
    sh("false emitters (of reported)", &s.false_emitters);
    d("emission rel. error", &s.emission_error);
    sh("held-out HDR-FLIP below baseline", &s.flip_below_baseline);
    d("inferred / unseen emitter power", &s.inferred_power_ratio);
    sh("runs with unseen emitters, light accepted", &s.unseen_light_accepted);
    d("unexplained light (unseen emitters)", &s.unexplained_unseen);
    sh("runs with all light seen, light inferred", &s.false_inferred_light);
    d("frames' relative pixel noise", &s.pixel_noise);
}
