//! `bench sweep` and `bench scale`: the measurements with a progress bar and one line per run.

use anyhow::{bail, Result};
use matfusion::app::bench::{
    default_position, is_ground_truth, plot_sweep, read_sweep_csv, scale, sweep, ScaleOptions, SweepOptions, SweepRow,
    RETURNS_GAIN,
};
use matfusion::render::DEFAULT_MAX_DEPTH;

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
