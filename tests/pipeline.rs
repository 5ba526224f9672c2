//! The replay pipeline end to end on the shipped sample (`replay/sample_room`, 128x96):
//! outputs and their fields, determinism across thread counts, bad input, real-time drops.
//! Small settings (a subset of frames, a pixel grid, few BRDF offers) keep it fast; no
//! timing is asserted.

use std::path::{Path, PathBuf};
use std::time::Duration;

use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::{FrameBudget, Pipeline, PipelineOptions, RunReport, SkipReason};

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room")
}

fn small(frames: usize) -> PipelineOptions {
    PipelineOptions {
        max_frames: Some(frames),
        budget: FrameBudget {
            publish_every: 3,
            pixels: 3_500,
            irradiance_rays: 7_000,
            brdf_offers_per_object: 24,
            ..FrameBudget::full()
        },
        ..Default::default()
    }
}

fn replay(seq: &Path, out: &Path, opts: PipelineOptions) -> RunReport {
    let (mesh, warning) = load_mesh(&seq.join("mesh.ply")).unwrap();
    assert!(warning.is_none(), "{warning:?}");
    Pipeline::replay(open_sequence(seq).unwrap(), mesh, out, opts)
        .run()
        .unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn replay_writes_the_three_files_with_their_fields() {
    let out = tempfile::tempdir().unwrap();
    let mut opts = small(6);
    opts.names = Some([(1, "floor".to_string())].into());
    let (mesh, _) = load_mesh(&sample().join("mesh.ply")).unwrap();
    let mut r = Pipeline::replay(open_sequence(sample()).unwrap(), mesh, out.path(), opts);
    let subscriber = r.subscribe();
    let report = r.run().unwrap();
    let versions: Vec<u64> = subscriber.iter().map(|s| s.version).collect();
    // After frames 3 and 6, and once more at the end when the end-of-stream flush of the
    // deferred irradiance rays cast any (it does with this small budget).
    assert_eq!(
        versions,
        vec![1, 2, 3],
        "snapshots after frames 3 and 6, and the flushed end"
    );
    assert_eq!(report.snapshot.version, 3);
    assert_eq!(report.snapshot.frames_seen, 6);

    let m = json(&out.path().join("materials.json"));
    assert_eq!(m["version"], 3);
    assert_eq!(m["frames_seen"], 6);
    assert_eq!(m["frames_used"], 6);
    let objects = m["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 11);
    assert_eq!(objects[0]["name"], "floor");
    assert!(objects[1].get("name").is_none());
    for o in objects {
        for k in [
            "id",
            "albedo",
            "roughness",
            "specular",
            "diffuse_only",
            "emitter",
            "observations",
        ] {
            assert!(o.get(k).is_some(), "{k} missing in {o}");
        }
        for k in [
            "albedo_confidence",
            "roughness_sigma",
            "specular_sigma",
            "observed_fraction",
        ] {
            assert!(o["uncertainty"].get(k).is_some(), "uncertainty.{k} missing in {o}");
        }
        if o["emitter"].as_bool().unwrap() {
            assert_eq!(o["emission"].as_array().unwrap().len(), 3);
            assert!(o["albedo"].is_null());
        } else {
            assert!(o.get("emission").is_none());
        }
        if o["diffuse_only"].as_bool().unwrap() {
            assert_eq!(
                (o["roughness"].as_f64(), o["specular"].as_f64()),
                (Some(1.0), Some(0.0))
            );
        }
        // A glossy object's roughness lies in its published confidence set; a diffuse one
        // has none.
        match o["uncertainty"].get("roughness_range") {
            Some(r) => {
                assert!(!o["diffuse_only"].as_bool().unwrap(), "range on a diffuse object: {o}");
                let (lo, hi) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
                let x = o["roughness"].as_f64().unwrap();
                assert!(
                    0.0 <= lo && lo <= x && x <= hi && hi <= 1.0,
                    "roughness_range {r} vs {x}"
                );
            }
            None => assert!(
                o["diffuse_only"].as_bool().unwrap() || o["emitter"].as_bool().unwrap(),
                "glossy object without roughness_range: {o}"
            ),
        }
    }
    // Six frames see too little of the room for the irradiance, so emitter flags are not
    // asserted here (tests/estimate_albedo.rs checks the estimate on all 40 frames).

    let mt = json(&out.path().join("metrics.json"));
    assert_eq!(mt["frames"]["frames_in"], 6);
    assert_eq!(mt["frames"]["used"], 6);
    assert_eq!(mt["frames"]["dropped"], 0);
    for stage in ["overall", "decode", "associate", "accumulate", "snapshot", "publish"] {
        for q in ["p50", "p95", "p99", "max"] {
            assert!(mt["latency_ms"][stage][q].is_number(), "{stage}.{q}");
        }
    }
    assert!(mt["rays"]["total"].as_u64().unwrap() > 0);
    assert!(mt["rays"]["monte_carlo_samples"].as_u64().unwrap() > 0);
    assert!(mt["wall_time_s"].as_f64().unwrap() > 0.0);

    let ply = matfusion::io::ply::read_ply(&out.path().join("albedo.ply")).unwrap();
    assert_eq!(ply.num_triangles(), report.snapshot.mesh.num_triangles());
    assert_eq!(ply.face_object, report.snapshot.mesh.face_object);
    let bytes = std::fs::read(out.path().join("albedo.ply")).unwrap();
    let head = String::from_utf8_lossy(&bytes[..bytes.windows(10).position(|w| w == b"end_header").unwrap()]);
    for p in [
        "float albedo_r",
        "float albedo_g",
        "float albedo_b",
        "uchar red",
        "uchar green",
        "uchar blue",
        "float confidence",
        "int object_id",
    ] {
        assert!(head.contains(p), "{p} not in header:\n{head}");
    }
    // Per-vertex confidence: in [0, 1], 0 on emitters, and where a vertex's confidence is
    // positive it was estimated (its object observed).
    let s = &report.snapshot;
    assert_eq!(s.vertex_confidence.len(), ply.positions.len());
    let mesh = &s.mesh;
    let mut positive = 0;
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let o = s.objects.iter().find(|o| o.id == mesh.face_object[t]).unwrap();
        for &v in tri {
            let c = s.vertex_confidence[v as usize];
            assert!((0.0..=1.0).contains(&c), "vertex {v}: {c}");
            if o.emitter {
                assert_eq!(c, 0.0, "emitter {} vertex {v}", o.id);
            }
            if c > 0.0 {
                positive += 1;
                assert!(o.uncertainty.observed_fraction > 0.0, "object {} unobserved", o.id);
            }
        }
    }
    assert!(positive > 0, "some vertex has confidence");
    // The glTF export of the same snapshot: one material per object, named as the objects.
    let glb = std::fs::read(out.path().join("materials.glb")).unwrap();
    let (doc, bin) = matfusion::export::gltf::parse_glb(&glb).unwrap();
    assert_eq!(doc["materials"].as_array().unwrap().len(), 11);
    assert_eq!(doc["materials"][0]["name"], "floor");
    assert_eq!(
        doc["accessors"][0]["count"].as_u64().unwrap() as usize,
        ply.positions.len()
    );
    assert_eq!(doc["buffers"][0]["byteLength"].as_u64().unwrap() as usize, bin.len());
    // The Mitsuba scene: one shape per object, the default view the last frame integrated.
    let xml = std::fs::read_to_string(out.path().join("mitsuba/scene.xml")).unwrap();
    assert_eq!(xml.matches("<shape type=\"ply\"").count(), 11);
    // Frames 0-5 see neither the ceiling light nor the window, so nothing is an emitter yet
    // (the walls they light are not flagged: `estimate::albedo`, "Emitters"; this test once
    // counted on such false emitters), and the scene has as many area emitters as the
    // snapshot (the writer's emitter branch is tested in `io::mitsuba`).
    let emitters = s.objects.iter().filter(|o| o.emitter).count();
    assert_eq!(emitters, 0, "no lamp in frames 0-5");
    assert_eq!(xml.matches("<emitter type=\"area\">").count(), emitters);
    let view = s.view.expect("a view");
    assert_eq!(view.frame, 5, "the last of the 6 frames");
    assert!(xml.contains(&format!("frame {} of the capture", view.frame)));
    assert!(out.path().join("mitsuba/meshes/object_11.ply").exists());
    assert!(!out.path().join("materials.json.tmp").exists());
}

#[test]
fn materials_are_identical_with_one_or_two_threads() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let mut o1 = small(5);
    o1.threads = Some(1);
    o1.holdout_every = Some(4);
    let mut o2 = o1.clone();
    o2.threads = Some(2);
    let r1 = replay(&sample(), a.path(), o1);
    let r2 = replay(&sample(), b.path(), o2);
    assert_eq!((r1.metrics.threads, r2.metrics.threads), (1, 2));
    assert_eq!(r1.metrics.frames.skipped_by_reason.get(&SkipReason::Holdout), Some(&1));
    for f in ["materials.json", "albedo.ply"] {
        let x = std::fs::read(a.path().join(f)).unwrap();
        let y = std::fs::read(b.path().join(f)).unwrap();
        assert!(x == y, "{f} differs between 1 and 2 threads");
    }
}

/// Pixels in bands (the real-time budget's plan): decode skips the rows no selected pixel
/// lies in, yet every selected pixel was decoded (none counts as flagged), the result is the
/// same with one or two threads, and the bands cover the frame over the frames.
#[test]
fn banded_plans_skip_rows_and_stay_deterministic() {
    use matfusion::estimate::{BandOptions, PixelPlan};
    let mut o1 = small(8);
    o1.budget.bands = Some(BandOptions::default());
    o1.threads = Some(1);
    let mut o2 = o1.clone();
    o2.threads = Some(2);
    // Three 32-row bands in a 96-row frame: one band per frame, so 2/3 of the rows are not
    // decoded.
    let plan = PixelPlan::new(128, 96, 0, &o1.observe_options());
    assert!(plan.rows().len() <= 32 && plan.len() <= 3_500, "{}", plan.len());
    let seq = open_sequence(sample()).unwrap();
    let frame = seq.read_frame_rows(0, plan.rows()).unwrap();
    let not_decoded = frame
        .image
        .flags
        .iter()
        .filter(|f| **f & matfusion::frame::pixel_flags::NOT_DECODED != 0)
        .count();
    assert_eq!(not_decoded, 64 * 128, "two of the three PIZ blocks skipped");
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let r1 = replay(&sample(), a.path(), o1);
    let r2 = replay(&sample(), b.path(), o2);
    assert_eq!((r1.metrics.frames.used, r2.metrics.threads), (8, 2));
    assert_eq!(r1.metrics.pixels.flagged, 0, "a selected pixel was not decoded");
    assert!(r1.metrics.pixels.observed > 8 * 1000, "{:?}", r1.metrics.pixels);
    for f in ["materials.json", "albedo.ply"] {
        let x = std::fs::read(a.path().join(f)).unwrap();
        let y = std::fs::read(b.path().join(f)).unwrap();
        assert!(x == y, "{f} differs between 1 and 2 threads");
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let name = e.file_name();
        if name == "holdout" || name == "truth" {
            continue;
        }
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(&name));
        } else {
            std::fs::copy(e.path(), to.join(&name)).unwrap();
        }
    }
}

#[test]
fn bad_frames_are_skipped_counted_and_the_outputs_still_written() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    copy_dir(&sample(), &seq);
    std::fs::write(seq.join("results/frame000001.exr"), b"not an exr at all").unwrap();
    std::fs::remove_file(seq.join("results/frame000003.exr")).unwrap();
    let traj = std::fs::read_to_string(seq.join("traj.txt")).unwrap();
    let lines: Vec<String> = traj
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 4 {
                l.replacen("0.000000000e0", "nan", 1)
            } else {
                l.to_string()
            }
        })
        .collect();
    std::fs::write(seq.join("traj.txt"), lines.join("\n") + "\n").unwrap();

    let out = dir.path().join("out");
    let r = replay(&seq, &out, small(7));
    let f = &r.metrics.frames;
    assert_eq!(f.frames_in, 7);
    assert_eq!(f.skipped, 3, "{f:?}");
    assert_eq!(f.used, 4);
    let by = &f.skipped_by_reason;
    assert_eq!(by.get(&SkipReason::CorruptFile), Some(&1), "{by:?}");
    assert_eq!(by.get(&SkipReason::MissingFile), Some(&1), "{by:?}");
    assert_eq!(by.get(&SkipReason::BadPose), Some(&1), "{by:?}");
    let mt = json(&out.join("metrics.json"));
    assert_eq!(mt["frames"]["skipped_by_reason"]["corrupt_file"], 1);
    assert_eq!(mt["frames"]["skipped_by_reason"]["missing_file"], 1);
    assert_eq!(mt["frames"]["skipped_by_reason"]["bad_pose"], 1);
    assert_eq!(json(&out.join("materials.json"))["frames_used"], 4);
    assert!(out.join("albedo.ply").exists());
}

#[test]
fn realtime_with_a_slow_accumulate_drops_frames_and_counts_them() {
    let out = tempfile::tempdir().unwrap();
    let mut opts = small(24);
    opts.realtime = true;
    opts.channel_capacity = 1;
    opts.budget.publish_every = 0;
    opts.extra_delay_per_frame = Duration::from_millis(150);
    let r = replay(&sample(), out.path(), opts);
    let f = &r.metrics.frames;
    assert_eq!(f.frames_in, 24);
    assert!(f.dropped > 0, "{f:?}");
    assert_eq!(f.frames_in, f.used + f.skipped + f.dropped, "{f:?}");
    let mt = json(&out.path().join("metrics.json"));
    assert_eq!(mt["frames"]["dropped"].as_u64(), Some(f.dropped));
    assert_eq!(
        json(&out.path().join("materials.json"))["frames_used"].as_u64(),
        Some(f.used)
    );
}

/// A real-time run whose accumulate cannot keep up (a delay per frame that no scale
/// removes): the adaptive budget comes down to its floor, frames are dropped with their
/// reasons, snapshots' verdicts are applied as they arrive. All of that is timing; the
/// record in metrics.json must let an offline replay, with no delay and no clock, give the
/// same materials bit for bit.
#[test]
fn a_realtime_run_is_reproduced_from_its_recorded_decisions() {
    let live = tempfile::tempdir().unwrap();
    let mut opts = small(30);
    opts.realtime = true;
    opts.channel_capacity = 1;
    opts.extra_delay_per_frame = Duration::from_millis(45);
    // A finish long enough to take steps (bounded by time, so they are recorded).
    opts.finish = Some(Duration::from_secs(5));
    let r = replay(&sample(), live.path(), opts.clone());
    let d = &r.metrics.decisions;
    assert!(d.adaptive);
    assert_eq!(d.finish.len(), 1, "one end of stream, one finish: {:?}", d.finish);
    assert!(d.finish[0] > 0, "the finish took no step");
    assert_eq!(
        json(&live.path().join("materials.json"))["finish"]["steps"],
        d.finish[0]
    );
    assert!(d.scale.iter().any(|c| c.scale < 1.0), "{:?}", d.scale);
    assert!(!d.dropped.is_empty(), "{:?}", r.metrics.frames);
    let verdicts = d.verdicts.as_ref().expect("real time records its verdicts");
    assert!(!verdicts.is_empty(), "no snapshot verdict reached accumulate");
    assert_eq!(
        r.metrics.frames.dropped_by_reason.values().sum::<u64>(),
        r.metrics.frames.dropped
    );
    assert!(r.metrics.budget_scale.min < 1.0 && r.metrics.budget_scale.reduced > 0);

    let recorded = matfusion::app::replay::read_decisions(&live.path().join("metrics.json")).unwrap();
    assert_eq!(&recorded, d);
    let again = tempfile::tempdir().unwrap();
    let offline = PipelineOptions {
        realtime: false,
        decisions: Some(recorded),
        extra_delay_per_frame: Duration::ZERO,
        ..opts
    };
    let r2 = replay(&sample(), again.path(), offline);
    assert_eq!(r2.metrics.frames.used, r.metrics.frames.used);
    assert_eq!(r2.metrics.frames.dropped, r.metrics.frames.dropped);
    let without_version = |p: &Path| {
        let mut v = json(&p.join("materials.json"));
        v.as_object_mut().unwrap().remove("version");
        v
    };
    assert_eq!(without_version(live.path()), without_version(again.path()));
    assert_eq!(
        std::fs::read(live.path().join("albedo.ply")).unwrap(),
        std::fs::read(again.path().join("albedo.ply")).unwrap()
    );
    // The replay's own record is the same decisions (its drops now "recorded").
    let d2 = &r2.metrics.decisions;
    assert_eq!(
        d2.scale.iter().map(|c| (c.frame, c.scale)).collect::<Vec<_>>(),
        d.scale.iter().map(|c| (c.frame, c.scale)).collect::<Vec<_>>()
    );
    assert_eq!(d2.verdicts, d.verdicts);
    assert_eq!(d2.finish, d.finish);
}

/// The end of a real-time stream: without a finish the deferred work stays undone and
/// the final snapshot says how much; a complete finish leaves nothing undone; a finish
/// bounded by a generous time does everything a complete one does and then refines, and
/// says so. What each spent is in materials.json and metrics.json.
#[test]
fn the_finish_phase_does_the_deferred_work_and_says_what_it_left() {
    let run = |finish: Option<Duration>| {
        let out = tempfile::tempdir().unwrap();
        let opts = PipelineOptions {
            realtime: true,
            max_frames: Some(30),
            adaptive: None,
            finish,
            seed: 3,
            ..PipelineOptions::preset(matfusion::pipeline::Budget::Realtime)
        };
        let r = replay(&sample(), out.path(), opts);
        let m = json(&out.path().join("materials.json"));
        (r, m, out)
    };
    let (none, _, _d0) = run(Some(Duration::ZERO));
    let f0 = none.metrics.finish.as_ref().expect("metrics.json has the finish");
    assert_eq!(f0.spent.steps, 0);
    assert!(!f0.spent.complete);
    assert!(
        f0.spent.elements_pending > 0,
        "the real-time budget deferred no element's initial samples: {f0:?}"
    );
    assert_eq!(f0.budget_s, Some(0.0));
    assert!(f0.spent.offers_pending > 0, "the shares deferred no BRDF offer: {f0:?}");

    let (all, m1, _d1) = run(None);
    let f1 = &all.metrics.finish.as_ref().unwrap().spent;
    assert!(
        f1.complete && f1.elements_pending == 0 && f1.glossy_pending == 0,
        "{f1:?}"
    );
    assert!(f1.initial_rays > 0 && f1.offers > 0 && f1.offers_pending == 0, "{f1:?}");
    assert_eq!(m1["finish"]["complete"], true);
    assert!(
        all.metrics.decisions.finish.is_empty(),
        "a complete finish has nothing to record"
    );

    let (long, m2, _d2) = run(Some(Duration::from_secs(60)));
    let f2 = &long.metrics.finish.as_ref().unwrap().spent;
    assert!(
        f2.complete && f2.elements_pending == 0 && f2.glossy_pending == 0,
        "{f2:?}"
    );
    assert!(f2.steps > 0 && f2.initial_rays > 0, "{f2:?}");
    assert_eq!((f2.offers, f2.offers_pending), (f1.offers, 0), "{f2:?}");
    assert_eq!(long.metrics.decisions.finish, vec![f2.steps]);
    assert_eq!(m2["finish"]["steps"], f2.steps);
    // Every element has an albedo in both complete finishes, none missing.
    for m in [&m1, &m2] {
        let missing = m["objects"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|o| o["albedo"].is_null() && o["emitter"] == false)
            .count();
        assert_eq!(missing, 0, "{m}");
    }
}

#[test]
fn a_bad_decisions_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("metrics.json");
    std::fs::write(&p, "{\"frames\": {}}").unwrap();
    let e = matfusion::app::replay::read_decisions(&p).unwrap_err().to_string();
    assert!(e.contains("metrics.json") && e.contains("decisions"), "{e}");
    std::fs::write(
        &p,
        r#"{"decisions": {"adaptive": true, "scale": [{"frame": 4, "at_s": 0, "scale": 0.5}, {"frame": 2, "at_s": 0, "scale": 0.5}], "dropped": [], "verdicts": null}}"#,
    )
    .unwrap();
    let e = matfusion::app::replay::read_decisions(&p).unwrap_err().to_string();
    assert!(e.contains("increasing"), "{e}");
}

/// `publish_interval`: in real time a snapshot by time as well as by frames; offline it is
/// ignored (hand-overs are fixed points of the result there).
#[test]
fn snapshots_by_time_in_real_time_only() {
    let mut opts = small(24);
    opts.budget.publish_every = 0;
    opts.publish_interval = Some(Duration::from_millis(60));
    let out = tempfile::tempdir().unwrap();
    let offline = replay(&sample(), out.path(), opts.clone());
    assert_eq!(offline.metrics.snapshots, 1);

    opts.realtime = true;
    opts.adaptive = None;
    // Each frame takes at least 40 ms, so 24 frames span about a second: several intervals.
    opts.extra_delay_per_frame = Duration::from_millis(40);
    let out = tempfile::tempdir().unwrap();
    let r = replay(&sample(), out.path(), opts);
    assert!(
        r.metrics.snapshots + r.metrics.states_superseded >= 4,
        "{} snapshots, {} superseded",
        r.metrics.snapshots,
        r.metrics.states_superseded
    );
    assert_eq!(r.snapshot.frames_used, r.metrics.frames.used);
}
