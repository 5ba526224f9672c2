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
//!
//! An edge module: it runs replays and renders and writes files; the numbers it reports
//! come from [`crate::pipeline::Metrics`] and from comparisons with the truth.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::camera::Camera;
use crate::eval::flip::{hdr_flip, FlipOptions};
use crate::frame::Frame;
use crate::io::sequence::{open_sequence, FrameInfo, SequenceReader};
use crate::mesh::Mesh;
use crate::pipeline::{load_mesh, Budget, Replay, ReplayOptions, ReplayReport};
use crate::publish::ObjectMaterial;
use crate::raycast::RayCaster;
use crate::render::estimated::{EstimatedMaterials, Reconstruction};
use crate::render::{PathTracer, RenderSettings, ShadedScene};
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
pub fn material_errors(est: &[ObjectMaterial], truth: &serde_json::Value) -> MaterialErrors {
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

// ---------------------------------------------------------------------------------------
// The budget sweep

/// One setting of the sweep: the options and what was changed.
#[derive(Clone, Debug)]
pub struct Setting {
    /// Short name (`default`, `all x0.25`, `pixels x0.25`, ...).
    pub name: String,
    /// The knob changed (`default`, `all`, `pixels`, `element_samples`,
    /// `observation_samples`, `refinement`, `brdf_rays`).
    pub knob: &'static str,
    /// The factor applied to it.
    pub factor: f64,
    /// The replay options.
    pub opts: ReplayOptions,
}

fn scaled(v: u64, f: f64) -> u64 {
    ((v as f64 * f).round() as u64).max(1)
}

/// Applies `factor` to one knob of `o` (`frame_pixels`: pixels of the sequence's frames, the
/// pixel budget's effective base).
fn apply(o: &mut ReplayOptions, knob: &str, factor: f64, frame_pixels: usize) {
    let all = knob == "all";
    if all || knob == "pixels" {
        let base = o.observe.pixel_budget.min(frame_pixels);
        o.observe.pixel_budget = scaled(base as u64, factor) as usize;
    }
    if all || knob == "element_samples" {
        o.irradiance.initial_samples = scaled(o.irradiance.initial_samples as u64, factor) as u32;
        o.irradiance.light_samples = scaled(o.irradiance.light_samples as u64, factor) as u32;
        o.unobserved_samples = scaled(o.unobserved_samples as u64, factor) as u32;
    }
    if all || knob == "observation_samples" {
        // Even and at least 2 (the split halves of the estimator).
        let s = (o.brdf.samples_per_lobe as f64 * factor / 2.0).round().max(1.0) as u32 * 2;
        // The top-ups' ceiling scales with the offers' directions (batches of `s`).
        let ratio = o.brdf.max_samples_per_lobe as f64 / o.brdf.samples_per_lobe.max(1) as f64;
        o.brdf.max_samples_per_lobe = (s as f64 * ratio).round() as u32;
        o.brdf.samples_per_lobe = s;
    }
    if all || knob == "refinement" {
        o.irradiance_rays_per_frame = scaled(o.irradiance_rays_per_frame, factor);
    }
    if all || knob == "brdf_rays" {
        o.brdf_rays_per_frame = scaled(o.brdf_rays_per_frame, factor);
    }
}

/// The sweep's settings around `base`: the default, all budgets together at 1/8 .. 2x, and
/// each knob alone at its factors.
pub fn settings(base: &ReplayOptions, frame_pixels: usize) -> Vec<Setting> {
    let mut out = vec![Setting {
        name: "default".into(),
        knob: "default",
        factor: 1.0,
        opts: base.clone(),
    }];
    let plan: [(&'static str, &[f64]); 6] = [
        ("all", &[0.125, 0.25, 0.375, 0.5, 0.75, 2.0]),
        ("pixels", &[0.0625, 0.25]),
        ("element_samples", &[0.25, 4.0]),
        ("observation_samples", &[0.25, 0.5, 2.0]),
        ("refinement", &[0.25, 4.0]),
        ("brdf_rays", &[0.25, 4.0]),
    ];
    for (knob, factors) in plan {
        for &f in factors {
            let mut o = base.clone();
            apply(&mut o, knob, f, frame_pixels);
            out.push(Setting {
                name: format!("{knob} x{f}"),
                knob,
                factor: f,
                opts: o,
            });
        }
    }
    out
}

/// One measured setting (a row of `sweep.csv`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct SweepRow {
    /// The sequence folder's name.
    pub sequence: String,
    /// Setting name.
    pub setting: String,
    /// Knob changed.
    pub knob: String,
    /// Factor applied.
    pub factor: f64,
    /// Seed of the run.
    pub seed: u64,
    /// Replay wall time, seconds (the renders for HDR-FLIP excluded).
    pub wall_s: f64,
    /// Per-frame work, median: associate + accumulate medians, ms (the latency of a frame
    /// when the pipeline is not behind, decoding apart).
    pub frame_ms_p50: f64,
    /// Per-frame work, 99th percentile: associate + accumulate p99, ms.
    pub frame_ms_p99: f64,
    /// Rays cast, millions.
    pub mrays: f64,
    /// Errors against the truth.
    pub albedo_rel: f64,
    /// Mean roughness error of glossy objects.
    pub roughness: f64,
    /// Mean specular error of glossy objects.
    pub specular: f64,
    /// Mean HDR-FLIP of the held-out views rendered with the estimate (NaN without views).
    pub hdr_flip: f64,
    /// The four errors in one number ([`fill_combined`]): the mean over them of the ratio to
    /// the sequence's median of that error over the sweep's settings (1: a typical setting).
    pub combined: f64,
    /// The same of albedo and HDR-FLIP only: the errors that do not hinge on whether a
    /// glossy object's lobe was found.
    pub combined_af: f64,
}

/// The errors the combined scores are made of (albedo, roughness, specular, HDR-FLIP), and
/// which of them [`SweepRow::combined_af`] takes.
const COMBINED_OF: [RowValue; 4] = [|r| r.albedo_rel, |r| r.roughness, |r| r.specular, |r| r.hdr_flip];
const COMBINED_AF: [bool; 4] = [true, false, false, true];

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Fills [`SweepRow::combined`] and [`SweepRow::combined_af`]: per sequence, each error's reference is its median over the
/// settings (each setting's mean over seeds), a value the default does not set; a row's
/// score is the mean over the errors of `error / reference` (errors without a finite,
/// positive reference, such as roughness in a scene without glossy objects, are left out).
/// Each error so counts alike whatever its unit, and a setting twice as accurate in
/// everything scores half.
pub fn fill_combined(rows: &mut [SweepRow]) {
    let means = mean_rows(rows);
    let seqs: Vec<String> = by_sequence(&means).into_iter().map(|v| v[0].sequence.clone()).collect();
    for seq in seqs {
        let mine: Vec<&SweepRow> = means.iter().filter(|r| r.sequence == seq).collect();
        let refs: Vec<Option<f64>> = COMBINED_OF
            .iter()
            .map(|f| median(mine.iter().map(|r| f(r)).collect()).filter(|m| *m > 0.0))
            .collect();
        for r in rows.iter_mut().filter(|r| r.sequence == seq) {
            let score = |only_af: bool| {
                let (mut sum, mut n) = (0.0, 0.0);
                for ((f, m), af) in COMBINED_OF.iter().zip(&refs).zip(COMBINED_AF) {
                    let v = f(r);
                    if let (Some(m), true, true) = (m, v.is_finite(), af || !only_af) {
                        sum += v / m;
                        n += 1.0;
                    }
                }
                if n > 0.0 {
                    sum / n
                } else {
                    f64::NAN
                }
            };
            (r.combined, r.combined_af) = (score(false), score(true));
        }
    }
}

/// The sequence name of [`overall`]'s rows.
pub const ALL_SEQUENCES: &str = "all sequences";

/// One row per setting over every sequence (sequence [`ALL_SEQUENCES`]): wall time summed
/// over the sequences (each the mean over seeds), per-frame work and the combined score
/// averaged; the single errors are not comparable across scenes and left NaN. Only settings
/// measured on every sequence appear.
pub fn overall(rows: &[SweepRow]) -> Vec<SweepRow> {
    let means = mean_rows(rows);
    let seqs = by_sequence(&means);
    let Some(first) = seqs.first() else {
        return Vec::new();
    };
    first
        .iter()
        .filter_map(|r| {
            let same: Vec<&SweepRow> = seqs
                .iter()
                .filter_map(|v| v.iter().find(|x| x.setting == r.setting))
                .collect();
            if same.len() != seqs.len() {
                return None;
            }
            let n = same.len() as f64;
            let mean = |f: fn(&SweepRow) -> f64| same.iter().map(|x| f(x)).sum::<f64>() / n;
            Some(SweepRow {
                sequence: ALL_SEQUENCES.to_string(),
                setting: r.setting.clone(),
                knob: r.knob.clone(),
                factor: r.factor,
                seed: 0,
                wall_s: same.iter().map(|x| x.wall_s).sum(),
                frame_ms_p50: mean(|x| x.frame_ms_p50),
                frame_ms_p99: mean(|x| x.frame_ms_p99),
                mrays: same.iter().map(|x| x.mrays).sum(),
                albedo_rel: f64::NAN,
                roughness: f64::NAN,
                specular: f64::NAN,
                hdr_flip: f64::NAN,
                combined: mean(|x| x.combined),
                combined_af: mean(|x| x.combined_af),
            })
        })
        .collect()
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
    /// Only these knobs (empty: all).
    pub knobs: Vec<String>,
}

/// Held-out views: camera and captured image.
type Views = Vec<(Camera, crate::frame::HdrImage)>;

/// Held-out views and the holdout rule of the replays (`None`: the sequence's own views).
type HeldOut = (Views, Option<usize>);

/// Every K-th frame is held out of a sweep's replays of a sequence without `holdout/`.
pub const SWEEP_HOLDOUT_EVERY: usize = 4;

/// The held-out views of `seq` as (camera, image): its `holdout/` folder, or else every
/// [`SWEEP_HOLDOUT_EVERY`]-th frame (then also left out of the replay: the second value).
fn held_out(seq: &Path) -> Result<HeldOut> {
    let dir = seq.join("holdout");
    let (hs, every) = if dir.is_dir() {
        (open_sequence(&dir)?, None)
    } else {
        (open_sequence(seq)?, Some(SWEEP_HOLDOUT_EVERY))
    };
    let mut v = Vec::new();
    for i in 0..hs.len() {
        if every.is_some() && !crate::pipeline::is_held_out(i, every) {
            continue;
        }
        let f = hs.read_frame(i)?;
        v.push((
            Camera {
                pose: f.pose,
                intrinsics: f.intrinsics,
            },
            f.image,
        ));
    }
    Ok((v, every))
}

/// Mean HDR-FLIP of the views rendered with `report`'s final snapshot against `views`.
fn held_out_flip(
    report: &ReplayReport,
    views: &[(Camera, crate::frame::HdrImage)],
    spp: u32,
    max_depth: u32,
    seed: u64,
) -> Result<f64> {
    if views.is_empty() {
        return Ok(f64::NAN);
    }
    let snap = &report.snapshot;
    let mesh = &*snap.mesh;
    let est = EstimatedMaterials::new(mesh, &snap.objects, &snap.vertex_albedo, Reconstruction::Full)
        .map_err(Error::Invalid)?;
    let caster = RayCaster::new(mesh);
    let shaded = ShadedScene::new(mesh, &caster, |id| est.material(id)).with_vertex_albedo(&est.vertex_albedo);
    let mut sum = 0.0;
    for (k, (cam, target)) in views.iter().enumerate() {
        let tracer = PathTracer::new(&shaded, RenderSettings::for_view(spp, max_depth, seed, k as u64));
        let (img, _) = tracer.render(cam);
        let r = hdr_flip(target, &img, &FlipOptions::default()).map_err(|e| Error::Invalid(format!("FLIP: {e}")))?;
        sum += r.mean;
    }
    Ok(sum / views.len() as f64)
}

/// Runs the sweep: every setting on every sequence and seed; writes `sweep.csv` and
/// `sweep.png` into the output folder and returns the rows. `progress(done, total, row)`
/// is called after each run.
pub fn sweep(o: &SweepOptions, progress: &mut dyn FnMut(usize, usize, &SweepRow)) -> Result<Vec<SweepRow>> {
    std::fs::create_dir_all(&o.out).map_err(|e| Error::io(&o.out, e))?;
    let mut plan = Vec::new();
    for seq in &o.sequences {
        let reader = open_sequence(seq)?;
        let k = reader.intrinsics();
        let base = ReplayOptions {
            threads: o.threads,
            ..Default::default()
        };
        for s in settings(&base, (k.width * k.height) as usize) {
            if o.knobs.is_empty() || s.knob == "default" || o.knobs.iter().any(|k| k == s.knob) {
                plan.push((seq.clone(), s));
            }
        }
    }
    let total = plan.len() * o.seeds.max(1) as usize;
    let mut rows = Vec::new();
    let mut cache: Option<(PathBuf, Mesh, serde_json::Value, HeldOut)> = None;
    for (seq, setting) in &plan {
        if cache.as_ref().is_none_or(|c| &c.0 != seq) {
            let (mesh, _) = load_mesh(&seq.join("mesh.ply"))?;
            let truth = read_json(&seq.join("truth/materials.json"))?;
            cache = Some((seq.clone(), mesh, truth, held_out(seq)?));
        }
        let (_, mesh, truth, (views, holdout_every)) = cache.as_ref().expect("cached");
        for seed in 1..=o.seeds.max(1) {
            let tmp = o.out.join("runs").join(format!(
                "{}-{}-{seed}",
                seq.file_name().and_then(|n| n.to_str()).unwrap_or("seq"),
                setting.name.replace([' ', '.'], "_")
            ));
            let opts = ReplayOptions {
                seed,
                holdout_every: *holdout_every,
                ..setting.opts.clone()
            };
            let report = Replay::new(open_sequence(seq)?, mesh.clone(), &tmp, opts).run()?;
            let e = material_errors(&report.snapshot.objects, truth);
            let flip = held_out_flip(&report, views, o.spp, o.max_depth, seed)?;
            let l = &report.metrics.latency_ms;
            let row = SweepRow {
                sequence: seq.file_name().and_then(|n| n.to_str()).unwrap_or("seq").to_string(),
                setting: setting.name.clone(),
                knob: setting.knob.to_string(),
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

/// Reads the rows of a `sweep.csv` that [`sweep`] wrote (the combined score recomputed).
pub fn read_sweep_csv(path: &Path) -> Result<Vec<SweepRow>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let bad = |line: usize, what: String| Error::Invalid(format!("{}: line {line}: {what}", path.display()));
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| bad(1, format!("no column `{name}`")))
    };
    let names = ["sequence", "setting", "knob"];
    let numbers = [
        "factor",
        "seed",
        "wall_s",
        "frame_ms_p50",
        "frame_ms_p99",
        "mrays",
        "albedo_rel",
        "roughness",
        "specular",
        "hdr_flip",
    ];
    let name_cols = names.map(col);
    let number_cols = numbers.map(col);
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != header.len() {
            return Err(bad(
                i + 2,
                format!("{} fields, the header has {}", cells.len(), header.len()),
            ));
        }
        let mut text = [String::new(), String::new(), String::new()];
        for (t, c) in text.iter_mut().zip(&name_cols) {
            *t = cells[*c.as_ref().map_err(|e| bad(1, e.to_string()))?].to_string();
        }
        let mut v = [0.0f64; 10];
        for ((x, c), name) in v.iter_mut().zip(&number_cols).zip(numbers) {
            let cell = cells[*c.as_ref().map_err(|e| bad(1, e.to_string()))?];
            *x = cell
                .parse::<f64>()
                .map_err(|_| bad(i + 2, format!("`{name}` is `{cell}`, not a number")))?;
        }
        let [sequence, setting, knob] = text;
        rows.push(SweepRow {
            sequence,
            setting,
            knob,
            factor: v[0],
            seed: v[1] as u64,
            wall_s: v[2],
            frame_ms_p50: v[3],
            frame_ms_p99: v[4],
            mrays: v[5],
            albedo_rel: v[6],
            roughness: v[7],
            specular: v[8],
            hdr_flip: v[9],
            combined: f64::NAN,
            combined_af: f64::NAN,
        });
    }
    fill_combined(&mut rows);
    Ok(rows)
}

/// Writes `sweep.png` for `rows` (as [`sweep`] does) into `out`.
pub fn plot_sweep(out: &Path, rows: &[SweepRow]) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    draw_sweep(&out.join("sweep.png"), rows)
}

fn write_csv<T: serde::Serialize>(path: &Path, rows: &[T]) -> Result<()> {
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
    crate::publish::write_atomic(path, text.as_bytes())
}

/// A point of a panel: (cost, error, setting name).
type Point = (f64, f64, String);

/// Settings averaged over seeds, per sequence: (sequence, setting) -> mean row.
fn mean_rows(rows: &[SweepRow]) -> Vec<SweepRow> {
    let mut out: Vec<(SweepRow, f64)> = Vec::new();
    for r in rows {
        match out
            .iter_mut()
            .find(|(m, _)| m.sequence == r.sequence && m.setting == r.setting)
        {
            Some((m, n)) => {
                *n += 1.0;
                let w = 1.0 / *n;
                let mix = |a: &mut f64, b: f64| *a += (b - *a) * w;
                mix(&mut m.wall_s, r.wall_s);
                mix(&mut m.frame_ms_p50, r.frame_ms_p50);
                mix(&mut m.frame_ms_p99, r.frame_ms_p99);
                mix(&mut m.mrays, r.mrays);
                mix(&mut m.albedo_rel, r.albedo_rel);
                mix(&mut m.roughness, r.roughness);
                mix(&mut m.specular, r.specular);
                mix(&mut m.hdr_flip, r.hdr_flip);
                mix(&mut m.combined, r.combined);
                mix(&mut m.combined_af, r.combined_af);
            }
            None => out.push((r.clone(), 1.0)),
        }
    }
    out.into_iter().map(|(m, _)| m).collect()
}

/// Indices of the points on the Pareto front (no other point has lower or equal cost and
/// lower or equal error, one of them strictly), by ascending cost.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].0.is_finite() && points[i].1.is_finite())
        .collect();
    idx.sort_by(|&a, &b| {
        points[a]
            .0
            .total_cmp(&points[b].0)
            .then(points[a].1.total_cmp(&points[b].1))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in idx {
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

/// The knee of a front (indices into `points`, by ascending cost): the front point farthest
/// from the chord joining its ends, in log cost and error normalised to the front's range.
pub fn knee(points: &[(f64, f64)], front: &[usize]) -> Option<usize> {
    if front.len() < 3 {
        return front.first().copied();
    }
    let (a, b) = (points[front[0]], points[*front.last()?]);
    let lx = |x: f64| x.max(1e-12).ln();
    let (x0, x1) = (lx(a.0), lx(b.0));
    let (y0, y1) = (b.1, a.1);
    let nx = |x: f64| (lx(x) - x0) / (x1 - x0).max(1e-12);
    let ny = |y: f64| (y - y0) / (y1 - y0).max(1e-12);
    // Chord from (0, 1) to (1, 0): distance of (x, y) below it is (1 - x - y) / sqrt 2.
    front.iter().copied().max_by(|&i, &j| {
        let d = |k: usize| 1.0 - nx(points[k].0) - ny(points[k].1);
        d(i).total_cmp(&d(j))
    })
}

/// The knee of diminishing returns of a front (indices into `points`, by ascending cost):
/// the cheapest front point from which no dearer front point lowers the error by more than
/// `gain` (relative) per doubling of the cost, i.e. `e_p / e_q - 1 < gain log2(c_q / c_p)`
/// for every dearer `q`. Unlike the chord rule it does not depend on how far the sweep
/// reaches below the knee (a collapsed cheapest setting moves the chord, not this).
pub fn returns_knee(points: &[(f64, f64)], front: &[usize], gain: f64) -> Option<usize> {
    front.iter().enumerate().find_map(|(i, &p)| {
        let (cp, ep) = points[p];
        front[i + 1..]
            .iter()
            .all(|&q| {
                let (cq, eq) = points[q];
                eq <= 0.0 || ep / eq - 1.0 < gain * (cq / cp).log2()
            })
            .then_some(p)
    })
}

/// The gain per doubling of cost below which [`default_position`] calls a front flat
/// ([`returns_knee`]): 5 %.
pub const RETURNS_GAIN: f64 = 0.05;

/// Where the default sits on each panel's front: `(panel, on_front, chord knee, returns
/// knee)` ([`knee`], [`returns_knee`] at [`RETURNS_GAIN`]).
pub fn default_position(rows: &[SweepRow]) -> Vec<(String, bool, String, String)> {
    let mut out = Vec::new();
    let mut all = mean_rows(rows);
    all.extend(overall(rows));
    for seq_rows in by_sequence(&all) {
        for (cost_name, cost) in COSTS {
            for (err_name, err) in ERRORS {
                if !seq_rows.iter().any(|r| err(r).is_finite()) {
                    continue;
                }
                let pts: Vec<(f64, f64)> = seq_rows.iter().map(|r| (cost(r), err(r))).collect();
                let front = pareto_front(&pts);
                let on = front.iter().any(|&i| seq_rows[i].setting == "default");
                let name = |k: Option<usize>| k.map_or("-".to_string(), |i| seq_rows[i].setting.clone());
                let k = name(knee(&pts, &front));
                let r = name(returns_knee(&pts, &front, RETURNS_GAIN));
                out.push((format!("{}: {err_name} vs {cost_name}", seq_rows[0].sequence), on, k, r));
            }
        }
    }
    out
}

/// Three significant digits, without exponent for the ranges a sweep spans.
fn sig3(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

fn by_sequence(rows: &[SweepRow]) -> Vec<Vec<SweepRow>> {
    let mut out: Vec<Vec<SweepRow>> = Vec::new();
    for r in rows {
        match out.iter_mut().find(|v| v[0].sequence == r.sequence) {
            Some(v) => v.push(r.clone()),
            None => out.push(vec![r.clone()]),
        }
    }
    out
}

type RowValue = fn(&SweepRow) -> f64;
const COSTS: [(&str, RowValue); 2] = [
    ("wall time (s)", |r| r.wall_s),
    ("per-frame work p99 (ms)", |r| r.frame_ms_p99),
];
const ERRORS: [(&str, RowValue); 6] = [
    ("albedo rel. error", |r| r.albedo_rel),
    ("roughness error", |r| r.roughness),
    ("specular error", |r| r.specular),
    ("held-out HDR-FLIP", |r| r.hdr_flip),
    ("combined (all four)", |r| r.combined),
    ("combined (albedo, FLIP)", |r| r.combined_af),
];

const KNOB_COLOURS: [(&str, (u8, u8, u8)); 7] = [
    ("default", (0, 0, 0)),
    ("all", (214, 39, 40)),
    ("pixels", (31, 119, 180)),
    ("element_samples", (44, 160, 44)),
    ("observation_samples", (148, 103, 189)),
    ("refinement", (255, 127, 14)),
    ("brdf_rays", (23, 190, 207)),
];

/// `sweep.png`: per sequence, 2 rows (wall time, per-frame work p99) x 6 columns (the four
/// errors and the two combined scores), then for all sequences together the combined
/// scores against both costs ([`overall`]); points coloured by knob, the Pareto front as a line, the
/// default as a ring; points above a panel's range are left out.
fn draw_sweep(path: &Path, rows: &[SweepRow]) -> Result<()> {
    use plotters::prelude::*;
    crate::evaluate::register_font()?;
    let mut seqs = by_sequence(&mean_rows(rows));
    // One row more for all sequences together (their four panels fit in one).
    let extra = usize::from(seqs.len() > 1);
    if extra == 1 {
        seqs.push(overall(rows));
    }
    let panel_rows = (2 * (seqs.len() - extra) + extra).max(1);
    let (pw, ph) = (380u32, 320u32);
    let (w, h) = (pw * ERRORS.len() as u32, ph * panel_rows as u32);
    let mut buf = vec![255u8; 3 * w as usize * h as usize];
    let pe = |e: &dyn std::fmt::Display| crate::evaluate::plot_err(path, e);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| pe(&e))?;
        let panels = root.split_evenly((panel_rows, ERRORS.len()));
        let mut k = 0;
        for seq_rows in seqs.iter().filter(|v| !v.is_empty()) {
            let all = seq_rows[0].sequence == ALL_SEQUENCES;
            for (cost_name, cost) in COSTS {
                for (err_name, err) in ERRORS {
                    // Over all sequences only the combined scores exist: their four
                    // panels side by side on the first row of the pair.
                    if all && !err_name.starts_with("combined") {
                        continue;
                    }
                    let area = &panels[k];
                    k += 1;
                    let pts: Vec<Point> = seq_rows.iter().map(|r| (cost(r), err(r), r.knob.clone())).collect();
                    let xy: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
                    let finite = || xy.iter().filter(|p| p.0.is_finite() && p.1.is_finite());
                    if finite().next().is_none() {
                        continue;
                    }
                    let xmin = finite().map(|p| p.0).fold(f64::INFINITY, f64::min).max(1e-6);
                    let xmax = finite().map(|p| p.0).fold(0.0, f64::max).max(xmin * 1.01);
                    let ymax = finite().map(|p| p.1).fold(0.0, f64::max);
                    let ymax = if ymax > 0.0 { ymax * 1.1 } else { 1.0 };
                    // The combined score of a collapsed setting (tens of times the median)
                    // would flatten the rest: the axis stops at 4, such points are left out.
                    let ymax = if err_name.starts_with("combined") {
                        ymax.min(4.0)
                    } else {
                        ymax
                    };
                    let mut chart = ChartBuilder::on(area)
                        .caption(format!("{}: {err_name}", seq_rows[0].sequence), ("sans-serif", 15))
                        .margin(8)
                        .x_label_area_size(34)
                        .y_label_area_size(58)
                        .build_cartesian_2d((xmin * 0.8..xmax * 1.25).log_scale(), 0.0..ymax)
                        .map_err(|e| pe(&e))?;
                    chart
                        .configure_mesh()
                        .x_desc(cost_name)
                        .x_labels(6)
                        .y_labels(6)
                        .x_label_formatter(&|v| sig3(*v))
                        .y_label_formatter(&|v| format!("{v:.3}"))
                        .label_style(("sans-serif", 11))
                        .draw()
                        .map_err(|e| pe(&e))?;
                    let front = pareto_front(&xy);
                    chart
                        .draw_series(LineSeries::new(
                            front.iter().map(|&i| xy[i]).filter(|p| p.1 <= ymax),
                            BLACK.mix(0.5).stroke_width(1),
                        ))
                        .map_err(|e| pe(&e))?;
                    for (knob, (r, g, b)) in KNOB_COLOURS {
                        let colour = RGBColor(r, g, b);
                        let mine: Vec<(f64, f64)> = pts
                            .iter()
                            .filter(|p| p.2 == knob && p.0.is_finite() && p.1.is_finite() && p.1 <= ymax)
                            .map(|p| (p.0, p.1))
                            .collect();
                        let series = chart
                            .draw_series(mine.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                            .map_err(|e| pe(&e))?;
                        if k == 1 {
                            series
                                .label(knob)
                                .legend(move |(x, y)| Circle::new((x + 6, y), 4, colour.filled()));
                        }
                    }
                    if let Some(d) = seq_rows.iter().find(|r| r.setting == "default") {
                        chart
                            .draw_series(std::iter::once(Circle::new(
                                (cost(d), err(d)),
                                9,
                                BLACK.stroke_width(2),
                            )))
                            .map_err(|e| pe(&e))?;
                    }
                    if k == 1 {
                        chart
                            .configure_series_labels()
                            .position(SeriesLabelPosition::LowerLeft)
                            .label_font(("sans-serif", 11))
                            .background_style(WHITE.mix(0.85))
                            .border_style(BLACK)
                            .draw()
                            .map_err(|e| pe(&e))?;
                    }
                }
            }
        }
        root.present().map_err(|e| pe(&e))?;
    }
    crate::io::image::write_rgb8_png(path, w, h, &buf)
}

// ---------------------------------------------------------------------------------------
// Scale

/// A sequence's frames cycled to `len` frames (frame `i` is frame `i mod n` of the inner
/// sequence, with index `i` and timestamp `i / fps`): a long capture from a short one.
pub struct Cycled {
    inner: Box<dyn SequenceReader>,
    frames: Vec<FrameInfo>,
}

impl Cycled {
    /// `inner` cycled to `len` frames.
    pub fn new(inner: Box<dyn SequenceReader>, len: usize) -> Self {
        let n = inner.len().max(1);
        let fps = inner.fps().max(1e-3);
        let frames = (0..len)
            .filter_map(|i| {
                inner.frame_info(i % n).map(|f| FrameInfo {
                    index: i as u64,
                    source_index: i as u64,
                    timestamp: i as f64 / fps,
                    ..f.clone()
                })
            })
            .collect();
        Cycled { inner, frames }
    }

    fn fix(&self, i: usize, f: Result<Frame>) -> Result<Frame> {
        f.map(|mut f| {
            f.index = i as u64;
            f.timestamp = self.frames[i].timestamp;
            f
        })
    }
}

impl SequenceReader for Cycled {
    fn layout(&self) -> crate::io::sequence::Layout {
        self.inner.layout()
    }
    fn root(&self) -> &Path {
        self.inner.root()
    }
    fn len(&self) -> usize {
        self.frames.len()
    }
    fn intrinsics(&self) -> crate::camera::Intrinsics {
        self.inner.intrinsics()
    }
    fn depth_intrinsics(&self) -> Option<crate::camera::Intrinsics> {
        self.inner.depth_intrinsics()
    }
    fn fps(&self) -> f64 {
        self.inner.fps()
    }
    fn frame_info(&self, i: usize) -> Option<&FrameInfo> {
        self.frames.get(i)
    }
    fn read_frame(&self, i: usize) -> Result<Frame> {
        if i >= self.frames.len() {
            return Err(Error::Invalid(format!("frame {i} out of range")));
        }
        self.fix(i, self.inner.read_frame(i % self.inner.len().max(1)))
    }
    fn read_frame_rows(&self, i: usize, rows: &[u32]) -> Result<Frame> {
        if i >= self.frames.len() {
            return Err(Error::Invalid(format!("frame {i} out of range")));
        }
        self.fix(i, self.inner.read_frame_rows(i % self.inner.len().max(1), rows))
    }
    fn diagnostics(&self) -> &crate::io::sequence::SequenceDiagnostics {
        self.inner.diagnostics()
    }
}

/// `mesh` with every triangle split into four (edge midpoints, shared between neighbours)
/// until it has at least `min_faces` faces; object ids carried over. The surface is the
/// same, so frames of the original mesh are frames of the subdivided one.
pub fn subdivide(mesh: &Mesh, min_faces: usize) -> Result<Mesh> {
    use std::collections::HashMap;
    let mut pos = mesh.positions.clone();
    let mut tris = mesh.triangles.clone();
    let mut ids = mesh.face_object.clone();
    while tris.len() < min_faces {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::with_capacity(tris.len() * 2);
        let mut next_tris = Vec::with_capacity(tris.len() * 4);
        let mut next_ids = Vec::with_capacity(tris.len() * 4);
        for (t, id) in tris.iter().zip(&ids) {
            let mut m = |a: u32, b: u32| {
                let key = (a.min(b), a.max(b));
                *mid.entry(key).or_insert_with(|| {
                    pos.push((pos[a as usize] + pos[b as usize]) * 0.5);
                    (pos.len() - 1) as u32
                })
            };
            let [a, b, c] = *t;
            let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
            next_tris.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            next_ids.extend([*id; 4]);
        }
        tris = next_tris;
        ids = next_ids;
    }
    Mesh::new(pos, None, tris, Some(ids)).map_err(Error::Invalid)
}

/// Resident and peak resident memory of this process, MB (Linux; 0 elsewhere).
pub fn memory_mb() -> (f64, f64) {
    let text = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
            .map_or(0.0, |kb| kb / 1024.0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// Resets the peak-resident counter (`VmHWM`) of this process (Linux; ignored elsewhere).
fn reset_peak_memory() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// A window of a scale run (a row of `scale.csv`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct ScaleRow {
    /// Faces of the mesh.
    pub faces: usize,
    /// Surface elements of the estimate.
    pub elements: usize,
    /// Frames integrated at the end of the window.
    pub frames: u64,
    /// Mean wall time per frame over the window, ms.
    pub ms_per_frame: f64,
    /// Resident memory at the end of the window, MB.
    pub rss_mb: f64,
}

/// Settings of [`scale`].
#[derive(Clone, Debug)]
pub struct ScaleOptions {
    /// The sequence whose frames are cycled and whose mesh is subdivided.
    pub sequence: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Smallest face count per run (the mesh is subdivided until it has at least this many).
    pub faces: Vec<usize>,
    /// Frames per run.
    pub frames: usize,
    /// Frames per window.
    pub window: u64,
    /// Threads.
    pub threads: Option<usize>,
}

/// Summary of one scale run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ScaleRun {
    /// Faces of the mesh.
    pub faces: usize,
    /// Surface elements.
    pub elements: usize,
    /// Frames used.
    pub frames_used: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Per-frame latency p50 / p99, ms.
    pub latency_p50_ms: f64,
    /// Per-frame latency p99, ms.
    pub latency_p99_ms: f64,
    /// Accumulate p50, ms.
    pub accumulate_p50_ms: f64,
    /// Associate p50, ms.
    pub associate_p50_ms: f64,
    /// Solving the final snapshot, ms.
    pub snapshot_ms: f64,
    /// Resident memory after the first window and at the end, MB.
    pub rss_first_mb: f64,
    /// Resident memory at the end, MB.
    pub rss_last_mb: f64,
    /// Peak resident memory of the run, MB.
    pub peak_mb: f64,
}

/// Runs the scale measurement; writes `scale.csv`, `scale_runs.json` and `scale.png`.
pub fn scale(o: &ScaleOptions, progress: &mut dyn FnMut(&ScaleRun)) -> Result<(Vec<ScaleRow>, Vec<ScaleRun>)> {
    std::fs::create_dir_all(&o.out).map_err(|e| Error::io(&o.out, e))?;
    let (base, _) = load_mesh(&o.sequence.join("mesh.ply"))?;
    let mut rows = Vec::new();
    let mut runs = Vec::new();
    for &faces in &o.faces {
        let mesh = subdivide(&base, faces)?;
        let nf = mesh.num_triangles();
        let opts = ReplayOptions {
            threads: o.threads,
            // Per-frame budgets bounded (the real-time preset), one snapshot at the end so
            // that the per-frame timings are not interleaved with snapshot solves (whose
            // cost is reported apart).
            publish_every: 0,
            ..ReplayOptions::default().with_budget(Budget::Realtime)
        };
        let elements = crate::estimate::SurfaceElements::new(&mesh, &opts.elements).len();
        let seq = Cycled::new(open_sequence(&o.sequence)?, o.frames);
        let dir = o.out.join("runs").join(format!("faces_{nf}"));
        reset_peak_memory();
        let mut replay = Replay::new(Box::new(seq), mesh, &dir, opts);
        let prog = replay.progress();
        let window = o.window.max(1);
        let (report, mine) = std::thread::scope(|s| {
            let run = s.spawn(move || replay.run());
            let mut mine = Vec::new();
            let mut t = Instant::now();
            let mut last = 0u64;
            for p in prog {
                if p.frames_used >= last + window {
                    let now = Instant::now();
                    let ms = (now - t).as_secs_f64() * 1e3 / (p.frames_used - last) as f64;
                    mine.push(ScaleRow {
                        faces: nf,
                        elements,
                        frames: p.frames_used,
                        ms_per_frame: ms,
                        rss_mb: memory_mb().0,
                    });
                    t = now;
                    last = p.frames_used;
                }
            }
            (run.join(), mine)
        });
        let report = report.map_err(|_| Error::Invalid("scale run panicked".into()))??;
        let m = &report.metrics;
        let run = ScaleRun {
            faces: nf,
            elements,
            frames_used: m.frames.used,
            wall_s: m.wall_time_s,
            latency_p50_ms: m.latency_ms.overall.p50,
            latency_p99_ms: m.latency_ms.overall.p99,
            accumulate_p50_ms: m.latency_ms.accumulate.p50,
            associate_p50_ms: m.latency_ms.associate.p50,
            snapshot_ms: m.latency_ms.snapshot.max,
            rss_first_mb: mine.first().map_or(0.0, |r| r.rss_mb),
            rss_last_mb: mine.last().map_or(0.0, |r| r.rss_mb),
            peak_mb: memory_mb().1,
        };
        progress(&run);
        rows.extend(mine);
        runs.push(run);
        drop(report);
        // Written after every run, so that a long sweep stopped half-way keeps what it
        // measured.
        write_csv(&o.out.join("scale.csv"), &rows)?;
        let text = serde_json::to_string_pretty(&runs).map_err(|e| Error::Invalid(e.to_string()))? + "\n";
        crate::publish::write_atomic(&o.out.join("scale_runs.json"), text.as_bytes())?;
        draw_scale(&o.out.join("scale.png"), &rows)?;
    }
    Ok((rows, runs))
}

/// `scale.png`: time per frame and resident memory against frames, one line per mesh size.
fn draw_scale(path: &Path, rows: &[ScaleRow]) -> Result<()> {
    use plotters::prelude::*;
    crate::evaluate::register_font()?;
    let (w, h) = (1200u32, 460u32);
    let mut buf = vec![255u8; 3 * w as usize * h as usize];
    let pe = |e: &dyn std::fmt::Display| crate::evaluate::plot_err(path, e);
    let mut sizes: Vec<usize> = rows.iter().map(|r| r.faces).collect();
    sizes.dedup();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| pe(&e))?;
        let panels = root.split_evenly((1, 2));
        let xmax = rows.iter().map(|r| r.frames).max().unwrap_or(1) as f64;
        type ScaleValue = fn(&ScaleRow) -> f64;
        let metrics: [(&str, ScaleValue); 2] = [
            ("wall time per frame (ms), window means", |r| r.ms_per_frame),
            ("resident memory (MB)", |r| r.rss_mb),
        ];
        for (area, (title, f)) in panels.iter().zip(metrics) {
            let ymax = rows.iter().map(f).fold(0.0, f64::max).max(1e-3) * 1.15;
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 17))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..xmax, 0.0..ymax)
                .map_err(|e| pe(&e))?;
            chart
                .configure_mesh()
                .x_desc("frames integrated")
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(|e| pe(&e))?;
            for (k, &faces) in sizes.iter().enumerate() {
                let (r, g, b) = KNOB_COLOURS[(k + 1) % KNOB_COLOURS.len()].1;
                let colour = RGBColor(r, g, b);
                let pts: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| r.faces == faces)
                    .map(|r| (r.frames as f64, f(r)))
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                    .map_err(|e| pe(&e))?
                    .label(format!("{faces} faces"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .label_font(("sans-serif", 12))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| pe(&e))?;
        }
        root.present().map_err(|e| pe(&e))?;
    }
    crate::io::image::write_rgb8_png(path, w, h, &buf)
}

/// Sequences under `dir` that [`sweep`] can use (a `truth/materials.json` and a mesh).
pub fn is_ground_truth(seq: &Path) -> bool {
    seq.join("truth/materials.json").exists() && seq.join("mesh.ply").exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_front_and_knee() {
        // (cost, error): 3 dominates 4, the front is 0, 1, 2, 5 by cost.
        let p = [
            (1.0, 0.9),
            (2.0, 0.3),
            (4.0, 0.2),
            (3.0, 0.35),
            (5.0, 0.25),
            (8.0, 0.18),
        ];
        assert_eq!(pareto_front(&p), vec![0, 1, 2, 5]);
        assert_eq!(knee(&p, &pareto_front(&p)), Some(1));
        // Returns: from 1 (2.0, 0.3), doubling to 2 buys 50 % (> 5 %): not flat; from 2
        // (4.0, 0.2), 8.0 buys 11 % for one doubling: flat at 20 %, not at 5 %.
        let f = pareto_front(&p);
        assert_eq!(returns_knee(&p, &f, 0.2), Some(2));
        assert_eq!(returns_knee(&p, &f, 0.05), Some(5));
        assert_eq!(returns_knee(&p, &f, 1.0), Some(1), "0.3 / 0.2 - 1 = 0.5 < 1");
        // A collapsed cheapest point moves the chord knee, not the returns knee.
        let mut q = p.to_vec();
        q[0] = (0.1, 50.0);
        let g = pareto_front(&q);
        assert_eq!(returns_knee(&q, &g, 0.2), Some(2));
    }

    /// The directions per observation scale the offers' directions and the top-ups'
    /// ceiling together (8 and 32 by default).
    #[test]
    fn observation_samples_scale_the_top_ups_too() {
        let base = ReplayOptions::default();
        let (n, max) = (base.brdf.samples_per_lobe, base.brdf.max_samples_per_lobe);
        for (f, want) in [(0.25, (2, 8)), (0.5, (4, 16)), (2.0, (16, 64))] {
            let mut o = base.clone();
            apply(&mut o, "observation_samples", f, 1000);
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

    #[test]
    fn cycled_frames_repeat_with_new_indices() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room");
        let inner = open_sequence(&root).unwrap();
        let n = inner.len();
        let c = Cycled::new(open_sequence(&root).unwrap(), 2 * n + 3);
        assert_eq!(c.len(), 2 * n + 3);
        let (a, b) = (c.read_frame(1).unwrap(), c.read_frame(n + 1).unwrap());
        assert_eq!((a.index, b.index), (1, n as u64 + 1));
        assert_eq!(a.image, b.image);
        assert_eq!(a.pose, b.pose);
        assert!(b.timestamp > a.timestamp);
        assert!(c.read_frame(2 * n + 3).is_err());
        assert_eq!(sig3(12.345), "12.3");
        assert_eq!(sig3(0.0123), "0.0123");
    }

    #[test]
    fn subdivision_keeps_the_surface_and_ids() {
        let m = Mesh::new(
            vec![glam::Vec3::ZERO, glam::Vec3::X, glam::Vec3::Y, glam::Vec3::ONE],
            None,
            vec![[0, 1, 2], [1, 3, 2]],
            Some(vec![4, 7]),
        )
        .unwrap();
        let s = subdivide(&m, 20).unwrap();
        assert_eq!(s.num_triangles(), 32);
        let area = |m: &Mesh| (0..m.num_triangles()).map(|t| m.face_area(t) as f64).sum::<f64>();
        assert!((area(&s) - area(&m)).abs() < 1e-6);
        assert_eq!(s.face_object.iter().filter(|&&i| i == 4).count(), 16);
        // Shared midpoints: 2 triangles -> 4 + 5 + ... vertices, no duplicates.
        assert_eq!(s.positions.len(), 25);
    }
}
