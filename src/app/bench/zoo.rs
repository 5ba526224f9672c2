//! The scene zoo's bench (`matfusion bench zoo`): the estimator on rooms rendered by an
//! independent renderer (Mitsuba 3, `scripts/zoo/`), its errors against each scene's truth
//! per object and per vertex, and their distributions over scenes and seeds.
//!
//! # What is judged
//! - **Lambertian albedo** (`model` `diffuse`, not textured, not an emitter, seen over at
//!   least [`ZooOptions::min_visible`] of its area): the relative error of the albedo colour,
//!   `|est - truth| / |truth|` (RGB, Euclidean), and its signed bias, the relative error of
//!   the channel mean. An object reported as an emitter, or with no albedo, counts as error 1.
//! - **Textured albedo** per vertex (the vertices of textured objects whose estimate has a
//!   confidence above 0), against the true per-vertex albedo of `truth/albedo.ply`, with the
//!   same relative error.
//! - **Glossy detection**: recall over objects with a lobe (`principled` or `matfusion`,
//!   specular >= [`GLOSSY_RECALL_SPECULAR`], seen over at least `min_visible`), and the
//!   Lambertian objects reported glossy (false lobes, any visibility).
//! - **Lobes**: `|roughness - truth|` and `|specular - truth|` of the detected lobes.
//! - **Emitters**: recall over the emitters some walk frame saw (`visible_fraction > 0`),
//!   the objects reported as emitters that are not (false emitters), and the relative error
//!   of the emission of the detected ones.
//! - **Held-out views**: mean HDR-FLIP of the scene's `holdout/` views rendered with the
//!   estimate ("ours") and with its diffuse-only reconstruction (the baseline).
//!
//! The truth is the generator's (`truth/materials.json`: per object `model`, `textured`,
//! `visible_fraction` beside the fields of `matfusion synth`'s truth); nothing of it reaches
//! the estimator.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Serialize;

use super::{read_json, write_csv};
use crate::app::views::{estimate_scene, held_out_views, render_view, Holdout, ViewSettings};
use crate::color::luminance;
use crate::estimate::{InferOptions, UnobservedOptions};
use crate::eval::flip::{hdr_flip, FlipOptions};
use crate::io::atomic::write_atomic;
use crate::io::load_mesh;
use crate::io::ply::read_vertex_albedo;
use crate::io::sequence::open_sequence;
use crate::pipeline::{Budget, Pipeline, PipelineOptions};
use crate::raycast::RayCaster;
use crate::render::estimated::{EstimatedMaterials, Reconstruction};
use crate::snapshot::MaterialSnapshot;
use crate::stats::nearest_rank;
use crate::{Error, Result, Rgb};
use glam::DVec3;

/// Glossy objects of at least this specular amount count in the glossy recall.
pub const GLOSSY_RECALL_SPECULAR: f32 = 0.3;

/// Settings of [`zoo`].
#[derive(Clone, Debug)]
pub struct ZooOptions {
    /// Zoo scene folders (each with `truth/materials.json`, `truth/albedo.ply`, `holdout/`).
    pub scenes: Vec<PathBuf>,
    /// Output folder.
    pub out: PathBuf,
    /// Seeds of the estimate; every scene is replayed once per seed.
    pub seeds: Vec<u64>,
    /// The replays' budget.
    pub budget: Budget,
    /// Samples per pixel of the held-out renders (0: no renders, no FLIP).
    pub spp: u32,
    /// Path vertices of the held-out renders.
    pub max_depth: u32,
    /// Threads of each replay.
    pub threads: Option<usize>,
    /// Objects seen over less than this fraction of their area are reported but not judged
    /// (their estimate rests on a small part of them). Default 0.3.
    pub min_visible: f64,
    /// Infer light no frame saw and give never-observed ceilings the ceiling prior (the
    /// defaults, [`crate::estimate::unobserved`]); false replays without both.
    pub infer_light: bool,
    /// Replay 8-bit captures of the scenes instead of their HDR frames: each scene is
    /// converted first ([`crate::app::ldr`], these options) into `OUT/ldr/SCENE`.
    pub ldr: Option<crate::app::ldr::LdrOptions>,
    /// Replay the scenes at this frame size ([`crate::app::resample`]; written to
    /// `OUT/resampled/SCENE` and reused while its `resample.json` says this size).
    pub size: Option<[u32; 2]>,
    /// Replay every scene and seed twice, offline with [`Self::budget`] and in real time
    /// (at the frames' rate, the `realtime` budget, its finish phase), and compare the two
    /// ([`RealtimeComparison`]).
    pub realtime: bool,
}

/// One true object of a zoo scene.
#[derive(Clone, Debug, PartialEq)]
pub struct TrueObject {
    /// Object id.
    pub id: u32,
    /// Name.
    pub name: String,
    /// Albedo (area-weighted mean for a textured object; zero for emitters).
    pub albedo: Rgb,
    /// Perceptual roughness (1 for diffuse objects).
    pub roughness: f32,
    /// Specular amount (0 for diffuse objects).
    pub specular: f32,
    /// Emitted radiance, for emitters.
    pub emission: Option<Rgb>,
    /// The renderer's model: `diffuse`, `principled`, `matfusion` or `emitter`.
    pub model: String,
    /// Spatially varying albedo.
    pub textured: bool,
    /// What the object is (`wall`, `lamp`, `window`, `small`, ...).
    pub kind: String,
    /// Share of its area some walk frame sees.
    pub visible_fraction: f64,
    /// Area, m^2 (NaN when the truth does not give it).
    pub area_m2: f64,
}

impl TrueObject {
    /// Whether it has a specular lobe.
    pub fn glossy(&self) -> bool {
        self.emission.is_none() && self.specular > 0.0
    }
}

/// A zoo scene's truth.
#[derive(Clone, Debug)]
pub struct ZooTruth {
    /// The scene's name.
    pub scene: String,
    /// Its objects.
    pub objects: Vec<TrueObject>,
    /// True albedo per mesh vertex (`truth/albedo.ply`), when the scene has it.
    pub vertex_albedo: Option<Vec<Rgb>>,
}

/// Reads `SCENE/truth/materials.json` and `SCENE/truth/albedo.ply`.
pub fn read_zoo_truth(scene: &Path) -> Result<ZooTruth> {
    let path = scene.join("truth/materials.json");
    let doc = read_json(&path)?;
    let bad = |what: String| Error::Sequence {
        path: path.clone(),
        reason: what,
    };
    let rgb = |v: &serde_json::Value| -> Option<Rgb> {
        let a = v.as_array().filter(|a| a.len() == 3)?;
        Some(Rgb::new(
            a[0].as_f64()? as f32,
            a[1].as_f64()? as f32,
            a[2].as_f64()? as f32,
        ))
    };
    let mut objects = Vec::new();
    for (i, o) in doc["objects"]
        .as_array()
        .ok_or_else(|| bad("no objects".into()))?
        .iter()
        .enumerate()
    {
        let id = o["id"].as_u64().ok_or_else(|| bad(format!("objects[{i}].id")))? as u32;
        let emitter = o["emitter"].as_bool().unwrap_or(false);
        objects.push(TrueObject {
            id,
            name: o["name"].as_str().unwrap_or_default().to_string(),
            albedo: rgb(&o["albedo"]).ok_or_else(|| bad(format!("objects[{i}].albedo")))?,
            roughness: o["roughness"].as_f64().unwrap_or(1.0) as f32,
            specular: o["specular"].as_f64().unwrap_or(0.0) as f32,
            emission: if emitter { rgb(&o["emission"]) } else { None },
            model: o["model"].as_str().unwrap_or("diffuse").to_string(),
            textured: o["textured"].as_bool().unwrap_or(false),
            kind: o["kind"].as_str().unwrap_or_default().to_string(),
            visible_fraction: o["visible_fraction"].as_f64().unwrap_or(1.0),
            area_m2: o["area_m2"].as_f64().unwrap_or(f64::NAN),
        });
    }
    let ply = scene.join("truth/albedo.ply");
    let vertex_albedo = if ply.exists() {
        Some(read_vertex_albedo(&ply)?)
    } else {
        None
    };
    let mut name = doc["scene"].as_str().map(String::from).unwrap_or_else(|| {
        scene
            .file_name()
            .map_or("scene".into(), |n| n.to_string_lossy().into_owned())
    });
    // An 8-bit capture made by `matfusion ldr` (its ldr.json here, or one level up in the
    // NICE-SLAM layout): radiance in the camera's units, the exposure times the truth's.
    let ldr = [scene.join("ldr.json"), scene.join("../ldr.json")]
        .into_iter()
        .find(|p| p.is_file());
    if let Some(p) = ldr {
        let doc = read_json(&p)?;
        let exposure = doc["exposure"].as_f64().ok_or_else(|| Error::Sequence {
            path: p.clone(),
            reason: "no exposure".into(),
        })? as f32;
        for o in &mut objects {
            o.emission = o.emission.map(|l| l * exposure);
        }
        name.push_str("_ldr");
    }
    Ok(ZooTruth {
        scene: name,
        objects,
        vertex_albedo,
    })
}

/// Whether a folder is a zoo scene.
pub fn is_zoo_scene(dir: &Path) -> bool {
    dir.join("truth/materials.json").is_file() && dir.join("truth/albedo.ply").is_file()
}

/// The relative error of an albedo colour: `|est - truth| / |truth|` (Euclidean over RGB).
pub fn colour_error(est: Rgb, truth: Rgb) -> f64 {
    ((est - truth).length() / truth.length().max(1e-6)) as f64
}

/// The signed relative error of the channel mean (`> 0`: the estimate is too bright).
pub fn colour_bias(est: Rgb, truth: Rgb) -> f64 {
    ((est.element_sum() - truth.element_sum()) / truth.element_sum().max(1e-6)) as f64
}

/// One object of one run (a row of `zoo_objects.csv`).
#[derive(Clone, Debug, Serialize)]
pub struct ObjectRow {
    /// Scene.
    pub scene: String,
    /// Seed of the run.
    pub seed: u64,
    /// `full` (offline) or `realtime`.
    pub mode: String,
    /// Object id.
    pub id: u32,
    /// Name.
    pub name: String,
    /// The renderer's model.
    pub model: String,
    /// What the object is.
    pub kind: String,
    /// Textured albedo.
    pub textured: bool,
    /// Share of its area seen.
    pub visible_fraction: f64,
    /// Judged (seen over at least `min_visible`).
    pub judged: bool,
    /// True albedo, channel mean.
    pub truth_albedo: f64,
    /// Estimated albedo, channel mean (NaN without one).
    pub est_albedo: f64,
    /// Relative colour error of the albedo (NaN for emitters and glossy objects' own rows).
    pub albedo_error: f64,
    /// Signed relative error of the albedo's channel mean.
    pub albedo_bias: f64,
    /// The estimate's albedo confidence.
    pub confidence: f64,
    /// A true emitter.
    pub truth_emitter: bool,
    /// Reported as an emitter.
    pub est_emitter: bool,
    /// Relative colour error of the emission of a detected emitter.
    pub emission_error: f64,
    /// True lobe (specular > 0).
    pub truth_glossy: bool,
    /// Reported with a lobe.
    pub est_glossy: bool,
    /// True roughness and specular.
    pub truth_roughness: f64,
    /// True specular.
    pub truth_specular: f64,
    /// Estimated roughness and specular (as published: 1 and 0 when diffuse).
    pub est_roughness: f64,
    /// Estimated specular.
    pub est_specular: f64,
}

/// Compares one run's snapshot with the truth: a row per true object, and the per-vertex
/// relative errors of textured objects' vertices with an estimate.
pub fn compare_run(
    truth: &ZooTruth,
    snap: &MaterialSnapshot,
    seed: u64,
    min_visible: f64,
) -> (Vec<ObjectRow>, Vec<f64>) {
    let mut rows = Vec::new();
    for t in &truth.objects {
        let e = snap.objects.iter().find(|o| o.id == t.id);
        let est_albedo = e.and_then(|o| o.albedo).map(Rgb::from_array);
        let est_emitter = e.is_some_and(|o| o.emitter);
        let est_glossy = e.is_some_and(|o| !o.diffuse_only && !o.emitter);
        let truth_emitter = t.emission.is_some();
        let lambertian = !truth_emitter && !t.glossy();
        let (albedo_error, albedo_bias) = match (lambertian, est_albedo) {
            (true, Some(a)) if !est_emitter => (colour_error(a, t.albedo), colour_bias(a, t.albedo)),
            (true, _) => (1.0, f64::NAN),
            (false, _) => (f64::NAN, f64::NAN),
        };
        let emission_error = match (t.emission, e.and_then(|o| o.emission)) {
            (Some(te), Some(ee)) if est_emitter => colour_error(Rgb::from_array(ee), te),
            _ => f64::NAN,
        };
        rows.push(ObjectRow {
            scene: truth.scene.clone(),
            seed,
            mode: "full".into(),
            id: t.id,
            name: t.name.clone(),
            model: t.model.clone(),
            kind: t.kind.clone(),
            textured: t.textured,
            visible_fraction: t.visible_fraction,
            judged: t.visible_fraction >= min_visible,
            truth_albedo: t.albedo.element_sum() as f64 / 3.0,
            est_albedo: est_albedo.map_or(f64::NAN, |a| a.element_sum() as f64 / 3.0),
            albedo_error,
            albedo_bias,
            confidence: e.map_or(0.0, |o| o.uncertainty.albedo_confidence as f64),
            truth_emitter,
            est_emitter,
            emission_error,
            truth_glossy: t.glossy(),
            est_glossy,
            truth_roughness: t.roughness as f64,
            truth_specular: t.specular as f64,
            est_roughness: e.map_or(f64::NAN, |o| o.roughness as f64),
            est_specular: e.map_or(f64::NAN, |o| o.specular as f64),
        });
    }
    let mut vertex = Vec::new();
    if let Some(tv) = &truth.vertex_albedo {
        let textured: Vec<u32> = truth
            .objects
            .iter()
            .filter(|t| t.textured && t.emission.is_none() && !t.glossy())
            .map(|t| t.id)
            .collect();
        let mesh = &snap.mesh;
        let mut is_textured = vec![false; mesh.positions.len()];
        for (f, tri) in mesh.triangles.iter().enumerate() {
            if textured.contains(&mesh.face_object[f]) {
                for &v in tri {
                    is_textured[v as usize] = true;
                }
            }
        }
        for (v, &on) in is_textured.iter().enumerate() {
            if on && v < tv.len() && snap.vertex_confidence[v] > 0.0 {
                vertex.push(colour_error(snap.vertex_albedo[v], tv[v]));
            }
        }
    }
    (rows, vertex)
}

/// One run (a row of `zoo_runs.csv`).
#[derive(Clone, Debug, Serialize)]
pub struct RunRow {
    /// Scene.
    pub scene: String,
    /// Seed.
    pub seed: u64,
    /// Replay wall time, seconds.
    pub wall_s: f64,
    /// Frames used.
    pub frames: u64,
    /// Mean HDR-FLIP of the held-out views rendered with the estimate.
    pub flip_ours: f64,
    /// The same with the diffuse-only reconstruction.
    pub flip_baseline: f64,
    /// Whether the scene has a glossy object.
    pub has_glossy: bool,
    /// 90th percentile of the textured vertices' relative albedo error (NaN without).
    pub vertex_p90: f64,
    /// Luminance of the radiant flux `pi L A` of the true emitters no walk frame sees (0
    /// when there are none).
    pub unseen_emitter_power: f64,
    /// Luminance of the flux of the light the snapshot inferred (0 when none).
    pub inferred_power: f64,
    /// Whether the snapshot accepted inferred light.
    pub light_accepted: bool,
    /// The snapshot's unexplained-light share.
    pub unexplained_light: f64,
    /// The frames' relative pixel noise ([`crate::eval::noise`]; every 4th frame): what bounds
    /// how weak a lobe can be told from noise. NaN without depth maps.
    pub pixel_noise: f64,
    /// `full` (offline) or `realtime`.
    pub mode: String,
    /// Frames dropped (real time).
    pub dropped: u64,
    /// Per-frame latency, median and 99th percentile, milliseconds.
    pub latency_p50_ms: f64,
    /// 99th percentile of the per-frame latency.
    pub latency_p99_ms: f64,
    /// Real time: seconds from the last frame's arrival to the final snapshot on disk (NaN
    /// offline).
    pub final_snapshot_s: f64,
    /// Real time: seconds from the run's start (its set-up included) until a published
    /// snapshot holds every emitter of the final one and from then on keeps them (NaN
    /// offline, or when the final snapshot has none).
    pub emitters_held_s: f64,
    /// The same for the final snapshot's glossy objects.
    pub lobes_held_s: f64,
}

/// Median, 90th percentile and maximum of a set of values (nearest rank), and its size.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Distribution {
    /// Values.
    pub n: usize,
    /// Median (nearest rank).
    pub median: f64,
    /// 90th percentile (nearest rank).
    pub p90: f64,
    /// Largest.
    pub max: f64,
}

impl Distribution {
    /// The distribution of the finite values of `v` (all NaN when there are none).
    pub fn of(v: impl IntoIterator<Item = f64>) -> Self {
        let mut s: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
        s.sort_by(f64::total_cmp);
        let q = |p: f64| nearest_rank(&s, p).unwrap_or(f64::NAN);
        Distribution {
            n: s.len(),
            median: q(0.5),
            p90: q(0.9),
            max: s.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// A share `hits / of` (NaN when `of` is 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Share {
    /// Counted.
    pub hits: usize,
    /// Out of.
    pub of: usize,
}

impl Share {
    /// `hits / of`.
    pub fn ratio(&self) -> f64 {
        if self.of == 0 {
            f64::NAN
        } else {
            self.hits as f64 / self.of as f64
        }
    }
}

/// The zoo's figures over every run (`zoo.json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct ZooSummary {
    /// Runs.
    pub runs: usize,
    /// Relative colour error of judged Lambertian objects' albedo.
    pub lambertian_albedo: Distribution,
    /// Signed bias of the same (median is the figure; NaN rows left out).
    pub lambertian_bias: Distribution,
    /// Relative colour error of textured objects' vertices.
    pub textured_vertex: Distribution,
    /// Glossy objects (specular >= [`GLOSSY_RECALL_SPECULAR`], judged) found glossy.
    pub glossy_recall: Share,
    /// Lambertian objects reported glossy (of all Lambertian objects).
    pub false_lobes: Share,
    /// `|roughness - truth|` of detected lobes.
    pub roughness_error: Distribution,
    /// `|specular - truth|` of detected lobes.
    pub specular_error: Distribution,
    /// Seen emitters found.
    pub emitter_recall: Share,
    /// Objects reported as emitters that are not (of all reported emitters).
    pub false_emitters: Share,
    /// Relative colour error of detected emitters' emission.
    pub emission_error: Distribution,
    /// Runs of scenes with a glossy object whose held-out HDR-FLIP is below the baseline's.
    pub flip_below_baseline: Share,
    /// Over runs of scenes with an emitter no frame sees: inferred over true unseen flux.
    pub inferred_power_ratio: Distribution,
    /// Runs of scenes with an emitter no frame sees whose snapshot accepted inferred light.
    pub unseen_light_accepted: Share,
    /// The unexplained-light share of the runs of scenes with an emitter no frame sees.
    pub unexplained_unseen: Distribution,
    /// Runs of scenes whose every emitter some frame sees that inferred light anyway.
    pub false_inferred_light: Share,
    /// The frames' relative pixel noise over the runs ([`RunRow::pixel_noise`]).
    pub pixel_noise: Distribution,
}

/// The summary of `rows` (every object of every run) and `runs`; `vertex` the textured
/// vertices' errors of every run.
pub fn summarise(rows: &[ObjectRow], runs: &[RunRow], vertex: &[f64]) -> ZooSummary {
    let judged = |r: &&ObjectRow| r.judged;
    let lambertian = || {
        rows.iter()
            .filter(judged)
            .filter(|r| !r.truth_emitter && !r.truth_glossy && !r.textured)
    };
    let glossy = || rows.iter().filter(judged).filter(|r| r.truth_glossy);
    let detected = || rows.iter().filter(|r| r.truth_glossy && r.est_glossy);
    let seen_emitters = || rows.iter().filter(|r| r.truth_emitter && r.visible_fraction > 0.0);
    let with_glossy = runs.iter().filter(|r| r.has_glossy && r.flip_ours.is_finite());
    let unseen = || runs.iter().filter(|r| r.unseen_emitter_power > 0.0);
    let seen = || runs.iter().filter(|r| r.unseen_emitter_power <= 0.0);
    ZooSummary {
        runs: runs.len(),
        lambertian_albedo: Distribution::of(lambertian().map(|r| r.albedo_error)),
        lambertian_bias: Distribution::of(lambertian().map(|r| r.albedo_bias)),
        textured_vertex: Distribution::of(vertex.iter().copied()),
        glossy_recall: Share {
            hits: glossy()
                .filter(|r| r.truth_specular >= GLOSSY_RECALL_SPECULAR as f64 && r.est_glossy)
                .count(),
            of: glossy()
                .filter(|r| r.truth_specular >= GLOSSY_RECALL_SPECULAR as f64)
                .count(),
        },
        false_lobes: Share {
            hits: rows
                .iter()
                .filter(|r| !r.truth_glossy && !r.truth_emitter && r.est_glossy)
                .count(),
            of: rows.iter().filter(|r| !r.truth_glossy && !r.truth_emitter).count(),
        },
        roughness_error: Distribution::of(detected().map(|r| (r.est_roughness - r.truth_roughness).abs())),
        specular_error: Distribution::of(detected().map(|r| (r.est_specular - r.truth_specular).abs())),
        emitter_recall: Share {
            hits: seen_emitters().filter(|r| r.est_emitter).count(),
            of: seen_emitters().count(),
        },
        false_emitters: Share {
            hits: rows.iter().filter(|r| r.est_emitter && !r.truth_emitter).count(),
            of: rows.iter().filter(|r| r.est_emitter).count(),
        },
        emission_error: Distribution::of(rows.iter().map(|r| r.emission_error)),
        flip_below_baseline: Share {
            hits: with_glossy.clone().filter(|r| r.flip_ours < r.flip_baseline).count(),
            of: with_glossy.count(),
        },
        inferred_power_ratio: Distribution::of(unseen().map(|r| r.inferred_power / r.unseen_emitter_power)),
        unseen_light_accepted: Share {
            hits: unseen().filter(|r| r.light_accepted).count(),
            of: unseen().count(),
        },
        unexplained_unseen: Distribution::of(unseen().map(|r| r.unexplained_light)),
        false_inferred_light: Share {
            hits: seen().filter(|r| r.light_accepted).count(),
            of: seen().count(),
        },
        pixel_noise: Distribution::of(runs.iter().map(|r| r.pixel_noise)),
    }
}

/// The relative pixel noise of every `every`-th frame of `seq` ([`crate::eval::noise`]),
/// pixels darker than [`crate::eval::noise::MIN_LUMINANCE`] left out; NaN without depth
/// maps.
pub fn frame_noise(seq: &dyn crate::io::sequence::SequenceReader, every: usize) -> Result<f64> {
    let mut residuals = Vec::new();
    for i in (0..seq.len()).step_by(every.max(1)) {
        let f = seq.read_frame(i)?;
        if let Some(d) = &f.depth {
            residuals.extend(crate::eval::noise::smooth_residuals(
                &f.image,
                d,
                crate::eval::noise::MIN_LUMINANCE,
            ));
        }
    }
    Ok(crate::eval::noise::relative_noise(&mut residuals).unwrap_or(f64::NAN))
}

/// Mean HDR-FLIP of `scene`'s held-out views rendered with `snap` as `which`.
fn held_out_flip(scene: &Path, snap: &MaterialSnapshot, which: Reconstruction, view: &ViewSettings) -> Result<f64> {
    let views = held_out_views(scene, Holdout::Folder, None)?;
    let mesh = &*snap.mesh;
    let est = EstimatedMaterials::new(mesh, &snap.objects, &snap.vertex_albedo, which).map_err(Error::Invalid)?;
    let caster = RayCaster::new(mesh);
    let shaded = estimate_scene(mesh, &caster, &est);
    let mut sum = 0.0;
    for v in &views {
        let img = render_view(&shaded, &v.camera, v.number, view);
        let r = hdr_flip(&v.image, &img, &FlipOptions::default()).map_err(|e| Error::Invalid(format!("FLIP: {e}")))?;
        sum += r.mean;
    }
    Ok(sum / views.len() as f64)
}

/// Real time against offline on the same frames ([`ZooOptions::realtime`]): each mode's
/// figures, the ratios of real time's errors to offline's, whether the same emitters and
/// glossy objects were found, and real time's own figures (drops, latency, the final
/// snapshot's delay, when an operator first sees the final emitters and lobes).
#[derive(Clone, Debug, Default, Serialize)]
pub struct RealtimeComparison {
    /// The offline runs.
    pub full: ZooSummary,
    /// The real-time runs.
    pub realtime: ZooSummary,
    /// Real time's over offline's Lambertian albedo error, at the median and at p90.
    pub albedo_ratio_median: f64,
    /// At p90.
    pub albedo_ratio_p90: f64,
    /// Real time's over offline's roughness error of detected lobes (medians).
    pub roughness_ratio_median: f64,
    /// The same for the specular error.
    pub specular_ratio_median: f64,
    /// Runs whose real-time emitters are offline's.
    pub same_emitters: Share,
    /// Runs whose real-time glossy objects are offline's.
    pub same_glossy: Share,
    /// Frames dropped over the real-time runs.
    pub dropped: u64,
    /// Per-frame latency p99 over the real-time runs, milliseconds.
    pub latency_p99_ms: Distribution,
    /// Last frame to the final snapshot on disk over the real-time runs, seconds.
    pub final_snapshot_s: Distribution,
    /// The run's start to a snapshot that holds (and keeps) the final emitters, seconds.
    pub emitters_held_s: Distribution,
    /// The same for the final glossy objects.
    pub lobes_held_s: Distribution,
}

/// The comparison of `rows`/`runs` of both modes ([`RealtimeComparison`]).
pub fn compare_modes(rows: &[ObjectRow], runs: &[RunRow], vertex: &[(String, f64)]) -> RealtimeComparison {
    let of = |mode: &str| {
        let r: Vec<ObjectRow> = rows.iter().filter(|r| r.mode == mode).cloned().collect();
        let u: Vec<RunRow> = runs.iter().filter(|r| r.mode == mode).cloned().collect();
        let v: Vec<f64> = vertex.iter().filter(|v| v.0 == mode).map(|v| v.1).collect();
        summarise(&r, &u, &v)
    };
    let (full, realtime) = (of("full"), of("realtime"));
    let set = |mode: &str, scene: &str, seed: u64, pick: &dyn Fn(&ObjectRow) -> bool| {
        rows.iter()
            .filter(|r| r.mode == mode && r.scene == scene && r.seed == seed && pick(r))
            .map(|r| r.id)
            .collect::<std::collections::BTreeSet<u32>>()
    };
    let rt: Vec<&RunRow> = runs.iter().filter(|r| r.mode == "realtime").collect();
    let same = |pick: &dyn Fn(&ObjectRow) -> bool| Share {
        hits: rt
            .iter()
            .filter(|r| set("realtime", &r.scene, r.seed, pick) == set("full", &r.scene, r.seed, pick))
            .count(),
        of: rt.len(),
    };
    let ratio = |a: f64, b: f64| a / b;
    RealtimeComparison {
        albedo_ratio_median: ratio(realtime.lambertian_albedo.median, full.lambertian_albedo.median),
        albedo_ratio_p90: ratio(realtime.lambertian_albedo.p90, full.lambertian_albedo.p90),
        roughness_ratio_median: ratio(realtime.roughness_error.median, full.roughness_error.median),
        specular_ratio_median: ratio(realtime.specular_error.median, full.specular_error.median),
        same_emitters: same(&|r| r.est_emitter),
        same_glossy: same(&|r| r.est_glossy),
        dropped: rt.iter().map(|r| r.dropped).sum(),
        latency_p99_ms: Distribution::of(rt.iter().map(|r| r.latency_p99_ms)),
        final_snapshot_s: Distribution::of(rt.iter().map(|r| r.final_snapshot_s)),
        emitters_held_s: Distribution::of(rt.iter().map(|r| r.emitters_held_s)),
        lobes_held_s: Distribution::of(rt.iter().map(|r| r.lobes_held_s)),
        full,
        realtime,
    }
}

/// What [`zoo`] measured.
#[derive(Clone, Debug)]
pub struct ZooReport {
    /// Every object of every run.
    pub objects: Vec<ObjectRow>,
    /// Every run.
    pub runs: Vec<RunRow>,
    /// The figures over all runs (with [`ZooOptions::realtime`], over the real-time ones).
    pub summary: ZooSummary,
    /// With [`ZooOptions::realtime`]: real time against offline.
    pub comparison: Option<RealtimeComparison>,
}

/// A scene as the bench replays it: resampled and/or made 8-bit first when asked.
fn prepared_scene(scene: &Path, o: &ZooOptions) -> Result<PathBuf> {
    let name = scene
        .file_name()
        .map_or("scene".into(), |n| n.to_string_lossy().into_owned());
    let mut path = scene.to_path_buf();
    if let Some(size) = o.size {
        let dir = o.out.join("resampled").join(&name);
        let done = read_json(&dir.join("resample.json"))
            .ok()
            .is_some_and(|j| j["to"] == serde_json::json!(size) && j["source"] == serde_json::json!(scene));
        if !done {
            if dir.exists() {
                std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            }
            crate::app::resample::resample_sequence(scene, &dir, size)?;
        }
        path = dir;
    }
    if let Some(l) = &o.ldr {
        let dir = o.out.join("ldr").join(&name);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
        path = crate::app::ldr::convert_to_ldr(&path, &dir, l)?.sequence;
    }
    Ok(path)
}

/// When, after the run's start, the published snapshots first held each final emitter
/// and lobe for good: `(emitters, lobes)` seconds, NaN where the final snapshot has none.
fn held_since(published: &[(f64, Arc<MaterialSnapshot>)]) -> (f64, f64) {
    let Some((_, last)) = published.last() else {
        return (f64::NAN, f64::NAN);
    };
    let emitters = |s: &MaterialSnapshot| s.objects.iter().filter(|o| o.emitter).map(|o| o.id).collect::<Vec<_>>();
    let lobes = |s: &MaterialSnapshot| {
        s.objects
            .iter()
            .filter(|o| !o.emitter && !o.diffuse_only)
            .map(|o| o.id)
            .collect::<Vec<_>>()
    };
    let since = |pick: &dyn Fn(&MaterialSnapshot) -> Vec<u32>| {
        let want = pick(last);
        if want.is_empty() {
            return f64::NAN;
        }
        // The earliest snapshot from which on every later one holds all of them.
        let mut t = published.last().map_or(f64::NAN, |p| p.0);
        for (at, s) in published.iter().rev() {
            let have = pick(s);
            if want.iter().all(|id| have.contains(id)) {
                t = *at;
            } else {
                break;
            }
        }
        t
    };
    (since(&emitters), since(&lobes))
}

/// Runs the bench: every scene at every seed; writes `zoo_objects.csv`, `zoo_runs.csv` and
/// `zoo.json` into the output folder. `progress(done, total, run)` after each run.
pub fn zoo(o: &ZooOptions, progress: &mut dyn FnMut(usize, usize, &RunRow)) -> Result<ZooReport> {
    std::fs::create_dir_all(&o.out).map_err(|e| Error::io(&o.out, e))?;
    let modes: &[&str] = if o.realtime { &["full", "realtime"] } else { &["full"] };
    let total = o.scenes.len() * o.seeds.len() * modes.len();
    let (mut objects, mut runs, mut vertex) = (Vec::new(), Vec::new(), Vec::new());
    for scene in &o.scenes {
        let prepared = prepared_scene(scene, o)?;
        let scene = prepared.as_path();
        let truth = read_zoo_truth(scene)?;
        let (mesh, _) = load_mesh(&scene.join("mesh.ply"))?;
        let pixel_noise = frame_noise(&*open_sequence(scene)?, 4)?;
        for &seed in &o.seeds {
            for &mode in modes {
                let rt = mode == "realtime";
                let tmp = o
                    .out
                    .join("runs")
                    .join(format!("{}-{seed}{}", truth.scene, if rt { "-rt" } else { "" }));
                let opts = if rt {
                    PipelineOptions {
                        realtime: true,
                        seed,
                        threads: o.threads,
                        ..PipelineOptions::preset(Budget::Realtime)
                    }
                } else {
                    PipelineOptions {
                        seed,
                        threads: o.threads,
                        ..PipelineOptions::preset(o.budget)
                    }
                };
                let opts = if o.infer_light {
                    opts
                } else {
                    PipelineOptions {
                        unobserved: UnobservedOptions {
                            infer: InferOptions {
                                enabled: false,
                                ..opts.unobserved.infer
                            },
                            ceiling_albedo: None,
                            ..opts.unobserved
                        },
                        ..opts
                    }
                };
                let mut pipeline = Pipeline::replay(open_sequence(scene)?, mesh.clone(), &tmp, opts);
                let snapshots = pipeline.subscribe();
                let start = std::time::Instant::now();
                // Real time: when each snapshot reached the bench (for when the final
                // emitters and lobes were first held).
                let (report, published) = std::thread::scope(|s| {
                    let watcher = s.spawn(move || {
                        snapshots
                            .iter()
                            .map(|snap| (start.elapsed().as_secs_f64(), snap))
                            .collect::<Vec<_>>()
                    });
                    let report = pipeline.run();
                    (report, watcher.join().unwrap_or_default())
                });
                let report = report?;
                let snap = &report.snapshot;
                let (mut rows, v) = compare_run(&truth, snap, seed, o.min_visible);
                for r in &mut rows {
                    r.mode = mode.into();
                }
                let view = ViewSettings {
                    spp: o.spp,
                    max_depth: o.max_depth,
                    seed,
                    progressive: false,
                };
                // The held-out views of an 8-bit capture are the HDR truth's, in other units
                // than the capture's estimate: no FLIP for them.
                let flip = |which| {
                    if o.spp == 0 || o.ldr.is_some() {
                        Ok(f64::NAN)
                    } else {
                        held_out_flip(scene, snap, which, &view)
                    }
                };
                let m = &report.metrics;
                let (emitters_held_s, lobes_held_s) = if rt {
                    held_since(&published)
                } else {
                    (f64::NAN, f64::NAN)
                };
                let run = RunRow {
                    scene: truth.scene.clone(),
                    seed,
                    wall_s: m.wall_time_s,
                    frames: m.frames.used,
                    flip_ours: flip(Reconstruction::Full)?,
                    flip_baseline: flip(Reconstruction::DiffuseOnly)?,
                    has_glossy: truth.objects.iter().any(|t| t.glossy() && t.visible_fraction > 0.0),
                    vertex_p90: Distribution::of(v.iter().copied()).p90,
                    unseen_emitter_power: truth
                        .objects
                        .iter()
                        .filter(|t| t.visible_fraction <= 0.0)
                        .filter_map(|t| {
                            t.emission
                                .map(|l| luminance(l) as f64 * std::f64::consts::PI * t.area_m2)
                        })
                        .sum(),
                    inferred_power: snap
                        .light
                        .inferred
                        .iter()
                        .map(|x| luminance(DVec3::from_array(x.power).as_vec3()) as f64)
                        .sum(),
                    light_accepted: snap.light.accepted,
                    unexplained_light: snap.light.unexplained as f64,
                    pixel_noise,
                    mode: mode.into(),
                    dropped: m.frames.dropped,
                    latency_p50_ms: m.latency_ms.overall.p50,
                    latency_p99_ms: m.latency_ms.overall.p99,
                    final_snapshot_s: m
                        .finish
                        .as_ref()
                        .filter(|_| rt)
                        .and_then(|f| f.last_frame_to_snapshot_s)
                        .unwrap_or(f64::NAN),
                    emitters_held_s,
                    lobes_held_s,
                };
                objects.extend(rows);
                vertex.extend(v.into_iter().map(|x| (mode.to_string(), x)));
                runs.push(run);
                progress(runs.len(), total, runs.last().expect("run"));
            }
        }
    }
    let comparison = o.realtime.then(|| compare_modes(&objects, &runs, &vertex));
    let summary = match &comparison {
        Some(c) => c.realtime.clone(),
        None => summarise(&objects, &runs, &vertex.iter().map(|v| v.1).collect::<Vec<_>>()),
    };
    write_csv(&o.out.join("zoo_objects.csv"), &objects)?;
    write_csv(&o.out.join("zoo_runs.csv"), &runs)?;
    let text = match &comparison {
        Some(c) => serde_json::to_string_pretty(c),
        None => serde_json::to_string_pretty(&summary),
    }
    .map_err(|e| Error::Invalid(e.to_string()))?
        + "\n";
    write_atomic(&o.out.join("zoo.json"), text.as_bytes())?;
    Ok(ZooReport {
        objects,
        runs,
        summary,
        comparison,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_error_and_bias() {
        let t = Rgb::new(0.3, 0.4, 0.0);
        assert!((colour_error(t * 1.1, t) - 0.1).abs() < 1e-6);
        assert!((colour_bias(t * 0.9, t) + 0.1).abs() < 1e-6);
        assert_eq!(colour_error(t, t), 0.0);
    }

    #[test]
    fn distribution_nearest_rank_and_shares() {
        let d = Distribution::of((1..=10).map(f64::from).chain([f64::NAN]));
        assert_eq!((d.n, d.median, d.p90, d.max), (10, 5.0, 9.0, 10.0));
        assert!(Distribution::of([]).median.is_nan());
        assert_eq!(Share { hits: 1, of: 4 }.ratio(), 0.25);
        assert!(Share::default().ratio().is_nan());
    }
}
