//! The budget sweep: the budgets varied one at a time and all together around the defaults,
//! each setting replayed on ground-truth sequences and measured (errors against the truth,
//! held-out HDR-FLIP, wall time, per-frame work); the combined score and the analysis of
//! `sweep.csv`.

use std::path::{Path, PathBuf};

use super::plot::draw_sweep;
use super::rows::{fill_combined, SweepRow};
use super::{material_errors, read_json, write_csv};
use crate::app::views::{estimate_scene, held_out_views, render_view, HeldOutView, Holdout, ViewSettings};
use crate::eval::flip::{hdr_flip, FlipOptions};
use crate::io::load_mesh;
use crate::io::sequence::open_sequence;
use crate::mesh::Mesh;
use crate::pipeline::{Pipeline, PipelineOptions, RunReport};
use crate::raycast::RayCaster;
use crate::render::estimated::{EstimatedMaterials, Reconstruction};
use crate::{Error, Result};

/// A budget the sweep varies ([`settings`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Knob {
    /// Every budget below at once.
    All,
    /// Pixels per frame ([`FrameBudget::pixels`](crate::pipeline::FrameBudget::pixels)).
    Pixels,
    /// Monte Carlo samples per element: initial and next-event irradiance samples, radiosity
    /// samples of unobserved elements.
    ElementSamples,
    /// BRDF directions per observation (and the top-ups' ceiling with them).
    ObservationSamples,
    /// Irradiance refinement rays per frame.
    Refinement,
    /// BRDF rays per frame.
    BrdfRays,
}

impl Knob {
    /// Every knob, in the sweep's order.
    pub const EVERY: [Knob; 6] = [
        Knob::All,
        Knob::Pixels,
        Knob::ElementSamples,
        Knob::ObservationSamples,
        Knob::Refinement,
        Knob::BrdfRays,
    ];

    /// The knob's name in `sweep.csv` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Knob::All => "all",
            Knob::Pixels => "pixels",
            Knob::ElementSamples => "element_samples",
            Knob::ObservationSamples => "observation_samples",
            Knob::Refinement => "refinement",
            Knob::BrdfRays => "brdf_rays",
        }
    }

    /// The factors the sweep applies to the knob.
    fn factors(self) -> &'static [f64] {
        match self {
            Knob::All => &[0.125, 0.25, 0.375, 0.5, 0.75, 2.0],
            Knob::Pixels => &[0.0625, 0.25],
            Knob::ElementSamples => &[0.25, 4.0],
            Knob::ObservationSamples => &[0.25, 0.5, 2.0],
            Knob::Refinement => &[0.25, 4.0],
            Knob::BrdfRays => &[0.25, 4.0],
        }
    }

    /// Whether applying `self` changes `knob` (`All` changes every one).
    fn covers(self, knob: Knob) -> bool {
        self == Knob::All || self == knob
    }
}

impl std::str::FromStr for Knob {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Knob::EVERY.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Knob::EVERY.iter().map(|k| k.name()).collect();
            format!("unknown knob {s:?} (knobs: {})", names.join(", "))
        })
    }
}

/// The name of the default setting's knob in `sweep.csv`.
pub const DEFAULT_KNOB: &str = "default";

/// One setting of the sweep: the options and what was changed.
#[derive(Clone, Debug)]
pub struct Setting {
    /// Short name (`default`, `all x0.25`, `pixels x0.25`, ...).
    pub name: String,
    /// The knob changed; `None` for the default setting.
    pub knob: Option<Knob>,
    /// The factor applied to it.
    pub factor: f64,
    /// The run's options.
    pub opts: PipelineOptions,
}

impl Setting {
    /// The knob's name in `sweep.csv` ([`DEFAULT_KNOB`] for the default setting).
    pub fn knob_name(&self) -> &'static str {
        self.knob.map_or(DEFAULT_KNOB, Knob::name)
    }
}

fn scaled(v: u64, f: f64) -> u64 {
    ((v as f64 * f).round() as u64).max(1)
}

/// Applies `factor` to `knob` of `o` (`frame_pixels`: pixels of the sequence's frames, the
/// pixel budget's effective base).
fn apply(o: &mut PipelineOptions, knob: Knob, factor: f64, frame_pixels: usize) {
    if knob.covers(Knob::Pixels) {
        let base = o.budget.pixels.min(frame_pixels);
        o.budget.pixels = scaled(base as u64, factor) as usize;
    }
    if knob.covers(Knob::ElementSamples) {
        o.irradiance.initial_samples = scaled(o.irradiance.initial_samples as u64, factor) as u32;
        o.irradiance.light_samples = scaled(o.irradiance.light_samples as u64, factor) as u32;
        o.unobserved_samples = scaled(o.unobserved_samples as u64, factor) as u32;
    }
    if knob.covers(Knob::ObservationSamples) {
        // Even and at least 2 (the split halves of the estimator).
        let s = (o.brdf.samples_per_lobe as f64 * factor / 2.0).round().max(1.0) as u32 * 2;
        // The top-ups' ceiling scales with the offers' directions (batches of `s`).
        let ratio = o.brdf.max_samples_per_lobe as f64 / o.brdf.samples_per_lobe.max(1) as f64;
        o.brdf.max_samples_per_lobe = (s as f64 * ratio).round() as u32;
        o.brdf.samples_per_lobe = s;
    }
    if knob.covers(Knob::Refinement) {
        o.budget.irradiance_rays = scaled(o.budget.irradiance_rays, factor);
    }
    if knob.covers(Knob::BrdfRays) {
        o.budget.brdf_rays = scaled(o.budget.brdf_rays, factor);
    }
}

/// The sweep's settings around `base`: the default, all budgets together at 1/8 .. 2x, and
/// each knob alone at its factors.
pub fn settings(base: &PipelineOptions, frame_pixels: usize) -> Vec<Setting> {
    let mut out = vec![Setting {
        name: DEFAULT_KNOB.into(),
        knob: None,
        factor: 1.0,
        opts: base.clone(),
    }];
    for knob in Knob::EVERY {
        for &f in knob.factors() {
            let mut o = base.clone();
            apply(&mut o, knob, f, frame_pixels);
            out.push(Setting {
                name: format!("{} x{f}", knob.name()),
                knob: Some(knob),
                factor: f,
                opts: o,
            });
        }
    }
    out
}

/// Settings of [`sweep`].
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Ground-truth sequences (each with `truth/materials.json`; held-out views from
    /// `holdout/`, or else every [`SWEEP_HOLDOUT_EVERY`]-th frame).
    pub sequences: Vec<PathBuf>,
    /// Output folder.
    pub out: PathBuf,
    /// Seeds per setting (errors are averaged over them in the plot; each run is a row).
    pub seeds: u64,
    /// Samples per pixel of the held-out renders.
    pub spp: u32,
    /// Path vertices of the held-out renders.
    pub max_depth: u32,
    /// Threads of each replay.
    pub threads: Option<usize>,
    /// Only these knobs (empty: all); the default setting is always run.
    pub knobs: Vec<Knob>,
}

/// Every K-th frame is held out of a sweep's replays of a sequence without `holdout/`.
pub const SWEEP_HOLDOUT_EVERY: usize = 4;

/// The held-out views of `seq`: its `holdout/` folder, or else every
/// [`SWEEP_HOLDOUT_EVERY`]-th frame (then also left out of the replay).
fn held_out(seq: &Path) -> Result<(Vec<HeldOutView>, Holdout)> {
    let rule = Holdout::for_sequence(seq, None).unwrap_or(Holdout::Every(SWEEP_HOLDOUT_EVERY));
    Ok((held_out_views(seq, rule, None)?, rule))
}

/// Mean HDR-FLIP of the views rendered with `report`'s final snapshot against `views`
/// (each view's random stream keyed by its position).
fn held_out_flip(report: &RunReport, views: &[HeldOutView], settings: &ViewSettings) -> Result<f64> {
    if views.is_empty() {
        return Ok(f64::NAN);
    }
    let snap = &report.snapshot;
    let mesh = &*snap.mesh;
    let est = EstimatedMaterials::new(mesh, &snap.objects, &snap.vertex_albedo, Reconstruction::Full)
        .map_err(Error::Invalid)?;
    let caster = RayCaster::new(mesh);
    let shaded = estimate_scene(mesh, &caster, &est);
    let mut sum = 0.0;
    for (k, v) in views.iter().enumerate() {
        let img = render_view(&shaded, &v.camera, k as u64, settings);
        let r = hdr_flip(&v.image, &img, &FlipOptions::default()).map_err(|e| Error::Invalid(format!("FLIP: {e}")))?;
        sum += r.mean;
    }
    Ok(sum / views.len() as f64)
}

/// A sequence as the sweep uses it: its folder, mesh, truth and held-out views.
type Loaded = (PathBuf, Mesh, serde_json::Value, (Vec<HeldOutView>, Holdout));

/// Runs the sweep: every setting on every sequence and seed; writes `sweep.csv` and
/// `sweep.png` into the output folder and returns the rows. `progress(done, total, row)`
/// is called after each run.
pub fn sweep(o: &SweepOptions, progress: &mut dyn FnMut(usize, usize, &SweepRow)) -> Result<Vec<SweepRow>> {
    std::fs::create_dir_all(&o.out).map_err(|e| Error::io(&o.out, e))?;
    let mut plan = Vec::new();
    for seq in &o.sequences {
        let reader = open_sequence(seq)?;
        let k = reader.intrinsics();
        let base = PipelineOptions {
            threads: o.threads,
            ..Default::default()
        };
        for s in settings(&base, (k.width * k.height) as usize) {
            if o.knobs.is_empty() || s.knob.is_none_or(|k| o.knobs.contains(&k)) {
                plan.push((seq.clone(), s));
            }
        }
    }
    let total = plan.len() * o.seeds.max(1) as usize;
    let mut rows = Vec::new();
    let mut cache: Option<Loaded> = None;
    for (seq, setting) in &plan {
        if cache.as_ref().is_none_or(|c| &c.0 != seq) {
            let (mesh, _) = load_mesh(&seq.join("mesh.ply"))?;
            let truth = read_json(&seq.join("truth/materials.json"))?;
            cache = Some((seq.clone(), mesh, truth, held_out(seq)?));
        }
        let (_, mesh, truth, (views, rule)) = cache.as_ref().expect("cached");
        for seed in 1..=o.seeds.max(1) {
            let tmp = o.out.join("runs").join(format!(
                "{}-{}-{seed}",
                seq.file_name().and_then(|n| n.to_str()).unwrap_or("seq"),
                setting.name.replace([' ', '.'], "_")
            ));
            let opts = PipelineOptions {
                seed,
                holdout_every: rule.replay_every(),
                ..setting.opts.clone()
            };
            let report = Pipeline::replay(open_sequence(seq)?, mesh.clone(), &tmp, opts).run()?;
            let e = material_errors(&report.snapshot.objects, truth);
            let view = ViewSettings {
                spp: o.spp,
                max_depth: o.max_depth,
                seed,
                progressive: false,
            };
            let flip = held_out_flip(&report, views, &view)?;
            let l = &report.metrics.latency_ms;
            let row = SweepRow {
                sequence: seq.file_name().and_then(|n| n.to_str()).unwrap_or("seq").to_string(),
                setting: setting.name.clone(),
                knob: setting.knob_name().to_string(),
                factor: setting.factor,
                seed,
                wall_s: report.metrics.wall_time_s,
                frame_ms_p50: l.associate.p50 + l.accumulate.p50,
                frame_ms_p99: l.associate.p99 + l.accumulate.p99,
                mrays: report.metrics.rays.total as f64 / 1e6,
                albedo_rel: e.albedo_rel,
                roughness: e.roughness,
                specular: e.specular,
                hdr_flip: flip,
                combined: f64::NAN,
                combined_af: f64::NAN,
            };
            rows.push(row);
            progress(rows.len(), total, rows.last().expect("row"));
        }
    }
    fill_combined(&mut rows);
    write_csv(&o.out.join("sweep.csv"), &rows)?;
    draw_sweep(&o.out.join("sweep.png"), &rows)?;
    Ok(rows)
}

/// Writes `sweep.png` for `rows` (as [`sweep`] does) into `out`.
pub fn plot_sweep(out: &Path, rows: &[SweepRow]) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    draw_sweep(&out.join("sweep.png"), rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::bench::default_position;
    use crate::app::bench::rows::{overall, read_sweep_csv, ALL_SEQUENCES};

    /// The directions per observation scale the offers' directions and the top-ups'
    /// ceiling together (8 and 32 by default).
    #[test]
    fn observation_samples_scale_the_top_ups_too() {
        let base = PipelineOptions::default();
        let (n, max) = (base.brdf.samples_per_lobe, base.brdf.max_samples_per_lobe);
        for (f, want) in [(0.25, (2, 8)), (0.5, (4, 16)), (2.0, (16, 64))] {
            let mut o = base.clone();
            apply(&mut o, Knob::ObservationSamples, f, 1000);
            assert_eq!((o.brdf.samples_per_lobe, o.brdf.max_samples_per_lobe), want, "x{f}");
            assert_eq!(o.brdf.max_samples_per_lobe * n, o.brdf.samples_per_lobe * max);
        }
    }

    fn row(seq: &str, setting: &str, seed: u64, wall: f64, errors: [f64; 4]) -> SweepRow {
        SweepRow {
            sequence: seq.into(),
            setting: setting.into(),
            knob: setting.into(),
            factor: 1.0,
            seed,
            wall_s: wall,
            frame_ms_p50: wall,
            frame_ms_p99: 2.0 * wall,
            mrays: wall,
            albedo_rel: errors[0],
            roughness: errors[1],
            specular: errors[2],
            hdr_flip: errors[3],
            combined: f64::NAN,
            combined_af: f64::NAN,
        }
    }

    /// The combined score: each error over its median across the settings (seeds averaged
    /// first), averaged over the errors a sequence has; across sequences, wall times add up
    /// and scores average. A CSV written and read back gives the same rows.
    #[test]
    fn combined_score_and_overall() {
        let nan = f64::NAN;
        let mut rows = vec![
            // Sequence a: medians over the settings' means (0.2, 0.4, 0.1, 1.0).
            row("a", "cheap", 1, 1.0, [0.4, 0.8, 0.2, 2.0]),
            row("a", "cheap", 2, 3.0, [0.4, 0.8, 0.2, 2.0]),
            row("a", "default", 1, 4.0, [0.2, 0.4, 0.1, 1.0]),
            row("a", "dear", 1, 8.0, [0.1, 0.4, 0.1, 0.5]),
            // Sequence b: no glossy objects (roughness and specular NaN), medians 0.3, 0.6.
            row("b", "cheap", 1, 1.0, [0.6, nan, nan, 0.9]),
            row("b", "default", 1, 2.0, [0.3, nan, nan, 0.6]),
            row("b", "dear", 1, 4.0, [0.15, nan, nan, 0.3]),
        ];
        fill_combined(&mut rows);
        let c: Vec<f64> = rows.iter().map(|r| r.combined).collect();
        let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
        assert!(close(c[0], 2.0) && close(c[1], 2.0), "{c:?}");
        assert!(close(c[2], 1.0));
        assert!(close(c[3], (0.5 + 1.0 + 1.0 + 0.5) / 4.0));
        assert!(close(c[4], (2.0 + 1.5) / 2.0) && close(c[5], 1.0) && close(c[6], 0.5));
        // Albedo and HDR-FLIP only: "dear" on a is 0.5 in both.
        assert!(close(rows[3].combined_af, 0.5) && close(rows[0].combined_af, 2.0));
        let all = overall(&rows);
        assert_eq!(all.len(), 3);
        let cheap = all.iter().find(|r| r.setting == "cheap").unwrap();
        assert_eq!(cheap.sequence, ALL_SEQUENCES);
        assert!(close(cheap.wall_s, 2.0 + 1.0), "seed mean 2 on a, plus 1 on b");
        assert!(close(cheap.combined, (2.0 + 1.75) / 2.0));
        assert!(cheap.albedo_rel.is_nan());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sweep.csv");
        write_csv(&path, &rows).unwrap();
        let back = read_sweep_csv(&path).unwrap();
        assert_eq!(back.len(), rows.len());
        for (a, b) in rows.iter().zip(&back) {
            assert_eq!((&a.sequence, &a.setting, a.seed), (&b.sequence, &b.setting, b.seed));
            assert!(close(a.combined, b.combined));
            assert_eq!(a.roughness.is_nan(), b.roughness.is_nan());
        }
        let pos = default_position(&rows);
        assert!(pos
            .iter()
            .any(|(p, ..)| p.starts_with("all sequences: combined (all four)")));
        assert!(
            !pos.iter().any(|(p, ..)| p.starts_with("b: roughness")),
            "no finite roughness on b"
        );
        // A malformed CSV names the file and the line.
        std::fs::write(&path, "sequence,setting\nx\n").unwrap();
        let err = read_sweep_csv(&path).unwrap_err().to_string();
        assert!(err.contains("sweep.csv") && err.contains("line 2"), "{err}");
    }
}
