//! The estimator on rooms of the scene zoo, rendered by an independent renderer (Mitsuba 3,
//! `scripts/zoo/`), each isolating a failure class that the estimator's own renders could
//! not show. The truth is the generator's (`truth/`); the estimator sees frames, poses and
//! the mesh only. `matfusion bench zoo` measures the whole zoo over seeds.

use std::path::{Path, PathBuf};

use matfusion::app::bench::zoo::{compare_run, read_zoo_truth, ObjectRow, ZooTruth};
use matfusion::io::load_mesh;
use matfusion::io::sequence::open_sequence;
use matfusion::pipeline::{Pipeline, PipelineOptions};
use matfusion::snapshot::LightReport;

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/zoo").join(name)
}

/// Replays zoo scene `name` under `full` at seed 1; the truth, one row per true object and
/// the final snapshot's light report.
fn replay_light(name: &str) -> (ZooTruth, Vec<ObjectRow>, LightReport) {
    let dir = scene(name);
    let truth = read_zoo_truth(&dir).unwrap();
    let (mesh, _) = load_mesh(&dir.join("mesh.ply")).unwrap();
    let out = tempfile::tempdir().unwrap();
    let report = Pipeline::replay(
        open_sequence(&dir).unwrap(),
        mesh,
        out.path(),
        PipelineOptions::default(),
    )
    .run()
    .unwrap();
    let (rows, _) = compare_run(&truth, &report.snapshot, 1, 0.3);
    for r in &rows {
        println!(
            "{name} {:>2} {:<14} {:<10} vis {:.2} albedo err {:.4} emitter {}/{} emission err {:.4} glossy {}/{} \
             roughness {:.3}/{:.3} specular {:.3}/{:.3}",
            r.id,
            r.name,
            r.model,
            r.visible_fraction,
            r.albedo_error,
            r.truth_emitter,
            r.est_emitter,
            r.emission_error,
            r.truth_glossy,
            r.est_glossy,
            r.truth_roughness,
            r.est_roughness,
            r.truth_specular,
            r.est_specular
        );
    }
    println!("{name} light: {:?}", report.snapshot.light);
    (truth, rows, report.snapshot.light.clone())
}

/// [`replay_light`] where no test needs the light report: it must not infer light that
/// every frame's view of the emitters already accounts for.
fn replay(name: &str) -> (ZooTruth, Vec<ObjectRow>) {
    let (truth, rows, light) = replay_light(name);
    let unseen = truth
        .objects
        .iter()
        .any(|t| t.emission.is_some() && t.visible_fraction <= 0.0);
    if !unseen {
        assert!(
            !light.accepted,
            "{name}: every emitter is seen, yet light was inferred: {light:?}"
        );
    }
    (truth, rows)
}

fn row<'a>(rows: &'a [ObjectRow], name: &str) -> &'a ObjectRow {
    rows.iter()
        .find(|r| r.name == name)
        .unwrap_or_else(|| panic!("no object {name}"))
}

/// Relative error allowed of a found emitter's emission.
const EMISSION_TOLERANCE: f64 = 0.02;

/// The emitters some frame saw are found with their emission, and nothing else is one.
fn emitters_found_and_no_false_ones(rows: &[ObjectRow]) {
    for r in rows {
        if r.truth_emitter && r.visible_fraction > 0.0 {
            assert!(r.est_emitter, "{} ({}) is an emitter some frame saw", r.name, r.id);
            assert!(
                r.emission_error <= EMISSION_TOLERANCE,
                "{}: emission error {}",
                r.name,
                r.emission_error
            );
        }
        assert!(r.truth_emitter || !r.est_emitter, "{} ({}) is no emitter", r.name, r.id);
    }
}

/// No object without a lobe is reported with one.
fn no_false_lobes(rows: &[ObjectRow]) {
    for r in rows {
        assert!(r.truth_glossy || !r.est_glossy, "{} has no lobe", r.name);
    }
}

/// An L-shaped room with a lamp on a table, three daylight windows 4-25 times dimmer than
/// the lamp (one seen over 5 % of its area), textured tables and objects with matfusion's
/// own BRDF: every window is found with its emission (the unobserved-light bound is the
/// brightest surface that is not itself a lamp), the table under the lamp has no lobe (the
/// lobe it had took 27 % off it) and its albedo within 3 % (7 % dark while its elements'
/// mean light stood for the light at the points seen, `estimate::albedo`, "Where on the
/// element"), the other Lambertian objects
/// within 6 % and the room's surfaces within 3 %, the sharp-lobed sphere found.
#[test]
fn z02_windows_beside_a_lamp_and_a_table_under_it() {
    let (_, rows) = replay("z02");
    emitters_found_and_no_false_ones(&rows);
    no_false_lobes(&rows);
    for r in &rows {
        let judged = r.judged && !r.truth_emitter && !r.truth_glossy && !r.textured;
        if judged && matches!(r.kind.as_str(), "wall" | "floor" | "ceiling") {
            assert!(r.albedo_error <= 0.03, "{}: albedo error {}", r.name, r.albedo_error);
        }
        let bound = if r.name == "table8" { 0.03 } else { 0.06 };
        if judged {
            assert!(r.albedo_error <= bound, "{}: albedo error {}", r.name, r.albedo_error);
        }
    }
    let sphere = row(&rows, "sphere15");
    assert!(sphere.est_glossy, "the sharp lobe is found");
    assert!((sphere.est_roughness - sphere.truth_roughness).abs() <= 0.06);
    assert!((sphere.est_specular - sphere.truth_specular).abs() <= 0.15);
}

/// The room a user reported, as drawn with a walk that never looks up (its ceiling and
/// ceiling panel unseen): the window 17 times dimmer than the lamp beside it is found with
/// its emission, the table carrying the lamp has no lobe, and the weak sharp lobe of the
/// principled sphere (roughness 0.2, specular 0.5) is found. The unseen panel's light is
/// inferred from what the walls and floor need (its flux within 15 %), the unseen ceiling
/// reflects with the ceiling prior, and the room's walls and floor come out within 5 %
/// (17-33 % high without the inferred light).
#[test]
fn z00_dim_window_beside_a_bright_lamp_and_a_weak_lobe() {
    let (truth, rows, light) = replay_light("z00_reported");
    emitters_found_and_no_false_ones(&rows);
    unseen_panel_inferred(&truth, &rows, &light, 0.15, 0.05);
    let table = row(&rows, "table");
    assert!(!table.est_glossy, "the table is diffuse");
    assert!(row(&rows, "glossy_sphere").est_glossy, "the weak sharp lobe is found");
}

/// Small glossy balls and picture frames seen in a few pixels each: a highlight in one
/// observation is no emitter. The ceiling panel, ten times the window, no frame sees: its
/// light is inferred within 15 % of its flux and the walls and floor come out within 5 %
/// (the least-squares fit on noisy geometry factors returned 65-82 % of the flux, and the
/// room read 5-15 % high).
#[test]
fn z01_a_highlight_on_a_small_ball_is_no_emitter() {
    let (truth, rows, light) = replay_light("z01");
    emitters_found_and_no_false_ones(&rows);
    no_false_lobes(&rows);
    unseen_panel_inferred(&truth, &rows, &light, 0.15, 0.05);
}

/// The inferred light is accepted, its flux within `flux` (relative) of the never-seen
/// panels' and the walls' and floor's albedo within `albedo`.
fn unseen_panel_inferred(truth: &ZooTruth, rows: &[ObjectRow], light: &LightReport, flux: f64, albedo: f64) {
    assert!(light.accepted, "the unseen panel's light is inferred: {light:?}");
    let true_power: f64 = truth
        .objects
        .iter()
        .filter(|t| t.kind == "panel" && t.visible_fraction == 0.0)
        .filter_map(|t| {
            t.emission
                .map(|e| e.dot(glam::Vec3::splat(1.0 / 3.0)) as f64 * std::f64::consts::PI * t.area_m2)
        })
        .sum();
    assert!(true_power > 0.0, "the scene has a panel no frame sees");
    let power: f64 = light.inferred.iter().map(|x| x.power.iter().sum::<f64>() / 3.0).sum();
    assert!(
        (power / true_power - 1.0).abs() <= flux,
        "inferred flux {power:.2} for {true_power:.2}"
    );
    for r in rows.iter().filter(|r| matches!(r.kind.as_str(), "wall" | "floor")) {
        assert!(r.albedo_error <= albedo, "{}: albedo error {}", r.name, r.albedo_error);
    }
}

/// A window seen over a fifth of its area, 100 times dimmer than the lamp on a table: the
/// table's top beside the lamp is seven times brighter than the window, so no bound of
/// unobserved light by the brightest surface seen can tell the window from a reflector; it
/// is found because its observed light explains less than a twentieth of what it sends.
///
/// Its handle11 has hardly a whole pixel (19 % albedo error from the few it had): the
/// pixels straddling it, unmixed with the wall's radiance behind, bring it within 10 %.
/// Its picture frame15 is seen whole, but no element of it had half of its hemisphere's
/// light observed: it takes its albedo from its elements with a quarter or more, within
/// 8 %, its confidence kept below one half.
#[test]
fn z10_window_beside_a_lamp_100_times_brighter() {
    let (_, rows) = replay("z10");
    emitters_found_and_no_false_ones(&rows);
    no_false_lobes(&rows);
    let handle = row(&rows, "handle11");
    assert!(
        handle.albedo_error <= 0.10,
        "handle11: albedo error {}",
        handle.albedo_error
    );
    let frame = row(&rows, "frame15");
    assert!(
        frame.albedo_error <= 0.08,
        "frame15: albedo error {}",
        frame.albedo_error
    );
    assert!(frame.confidence < 0.5, "frame15: confidence {}", frame.confidence);
}

/// An L-shaped room whose lamp (85 times the window) stands on a diffuse table: the table's
/// irradiance falls steeply across its elements, and the fit asks for a lobe stronger than
/// the model has in every jackknife repeat (specular pinned at 1, sigma 0) while explaining
/// only 0.42 of the view-dependent variance: reported diffuse. The table's points under the
/// lamp, which no camera sees and whose rays reach the lamp's underside a millimetre away,
/// are left out of its irradiance (covered points): 17 % dark with them, 9 % without, and
/// within 7.5 % with the light taken at the points the cameras saw of each element (the
/// strip at the lamp's foot is hidden behind it). The principled cabinet beside it, also
/// pinned at the bound but explaining all of its view dependence, keeps its lobe.
#[test]
fn z35_a_table_carrying_a_lamp_gets_no_pinned_lobe() {
    let (_, rows) = replay("z35");
    emitters_found_and_no_false_ones(&rows);
    let table = row(&rows, "table8");
    assert!(!table.est_glossy, "the table under the lamp is diffuse");
    assert!(
        table.albedo_error <= 0.075,
        "table8: albedo error {}",
        table.albedo_error
    );
    assert!(
        row(&rows, "cabinet9").est_glossy,
        "the strong sharp lobe at the bound is kept"
    );
}

/// A room lit only by a window seen over a quarter of its area: the window is found, and
/// its unseen part shines at its emission (not as a reflector of albedo 1), so the box in
/// its light receives what it reflects: no emitter, its albedo within 3 % (it read as a lamp
/// while the window's unseen part was a reflector); the room's surfaces within 1 %. The
/// Lambertian box that carries it has no lobe and its albedo within 5 %: the light's
/// variation within its elements (the carried box's shadow) read as a broad lobe, whose
/// removal took 27 % off it.
#[test]
fn z40_a_partly_seen_window_lights_the_room() {
    let (_, rows) = replay("z40");
    emitters_found_and_no_false_ones(&rows);
    let box8 = row(&rows, "box8");
    assert!(box8.albedo_error <= 0.03, "box8: albedo error {}", box8.albedo_error);
    let box7 = row(&rows, "box7");
    assert!(!box7.est_glossy, "box7 is Lambertian");
    assert!(box7.albedo_error <= 0.05, "box7: albedo error {}", box7.albedo_error);
    for r in rows.iter().filter(|r| r.judged && !r.textured) {
        if matches!(r.kind.as_str(), "wall" | "floor" | "ceiling") {
            assert!(r.albedo_error <= 0.01, "{}: albedo error {}", r.name, r.albedo_error);
        }
    }
}

/// Copies the frames, depth maps and metadata of zoo scene `name` into `dst`, every frame's
/// pixels multiplied by `1 + s z` (`z` standard normal, keyed per pixel): a known relative
/// pixel noise added to the renderer's own.
fn copy_with_noise(name: &str, dst: &Path, s: f32) {
    use matfusion::io::image::{read_exr, write_exr, ExrCompression, ExrPrecision};
    let src = scene(name);
    std::fs::create_dir_all(dst.join("results")).unwrap();
    for f in ["cam_params.json", "traj.txt"] {
        std::fs::copy(src.join(f), dst.join(f)).unwrap();
    }
    for entry in std::fs::read_dir(src.join("results")).unwrap() {
        let p = entry.unwrap().path();
        let file = p.file_name().unwrap().to_string_lossy().into_owned();
        if !file.ends_with(".exr") {
            std::fs::copy(&p, dst.join("results").join(&file)).unwrap();
            continue;
        }
        let mut img = read_exr(&p).unwrap();
        let frame: u64 = file
            .trim_start_matches("frame")
            .trim_end_matches(".exr")
            .parse()
            .unwrap();
        let mut rng = matfusion::rng::Pcg32::keyed(7, &[frame]);
        for px in img.pixels.iter_mut() {
            *px *= 1.0 + s * rng.next_standard_normal();
        }
        write_exr(
            dst.join("results").join(&file),
            &img,
            ExrPrecision::Float,
            ExrCompression::ZIP16,
        )
        .unwrap();
    }
}

/// The frames' pixel noise that `bench zoo` reports (and `inspect` prints) is measured
/// from the frames alone: on a zoo scene with a known relative noise added to every pixel,
/// it reads the quadrature sum of the renderer's and the added noise.
#[test]
fn pixel_noise_measures_noise_added_to_a_zoo_scene() {
    use matfusion::app::bench::zoo::frame_noise;
    let own = frame_noise(&*open_sequence(scene("z40")).unwrap(), 4).unwrap();
    assert!(own > 0.0 && own < 0.1, "z40's own noise {own}");
    for s in [0.05f32, 0.2] {
        let dir = tempfile::tempdir().unwrap();
        copy_with_noise("z40", dir.path(), s);
        let got = frame_noise(&*open_sequence(dir.path()).unwrap(), 4).unwrap();
        let want = (own * own + (s * s) as f64).sqrt();
        println!("z40 noise {own:.4} + {s}: measured {got:.4}, expected {want:.4}");
        assert!((got / want - 1.0).abs() < 0.15, "measured {got}, expected {want}");
    }
}

/// The share of every 7th pixel of frame `i` of `seq`, where its depth map is smooth (the
/// four neighbours within 1 %), whose depth agrees within 2 % with the z-distance of the
/// mesh hit of the ray the sequence's camera casts through it: what ties the intrinsics,
/// the pose and the depth map to the geometry.
fn depth_agreement(seq: &Path, i: usize) -> f64 {
    use matfusion::camera::Camera;
    use matfusion::raycast::RayCaster;
    let (mesh, _) = load_mesh(&seq.join("mesh.ply")).unwrap();
    let caster = RayCaster::new(&mesh);
    let reader = open_sequence(seq).unwrap();
    let f = reader.read_frame(i).unwrap();
    let d = f.depth.as_ref().expect("zoo frames have depth");
    let (w, h) = (f.image.width as usize, f.image.height as usize);
    let cam = Camera {
        pose: f.pose,
        intrinsics: f.intrinsics,
    };
    let forward = f.pose.dir_to_world(glam::Vec3::Z);
    let (mut agree, mut n) = (0usize, 0usize);
    for y in (1..h - 1).step_by(7) {
        for x in (1..w - 1).step_by(7) {
            let z = d.depth_m[y * w + x];
            let smooth = [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)]
                .iter()
                .all(|&(a, b)| (d.depth_m[b * w + a] - z).abs() <= 0.01 * z);
            if !(z > 0.0 && smooth) {
                continue;
            }
            let (o, dir) = cam.ray(x as f32, y as f32);
            let Some(hit) = caster.closest_hit(o, dir, 1e-4, f32::INFINITY) else {
                continue;
            };
            n += 1;
            agree += ((hit.t * dir.dot(forward) - z).abs() <= 0.02 * z) as usize;
        }
    }
    assert!(n > 100, "{n} smooth pixels");
    agree as f64 / n as f64
}

/// `matfusion resample`: a zoo scene at another size and aspect (scaled 2.34 times, 55 rows
/// cropped top and bottom) keeps its camera model: the resampled depth maps agree with the
/// mesh through the rescaled intrinsics as well as the originals do.
#[test]
fn a_resampled_scene_keeps_its_geometry() {
    let out = tempfile::tempdir().unwrap();
    let r = matfusion::app::resample::resample_sequence(&scene("z40"), out.path(), [600, 340]).unwrap();
    assert_eq!((r.from, r.to, r.frames), ([256, 192], [600, 340], 40));
    let k = matfusion::io::sequence::read_intrinsics(&out.path().join("cam_params.json")).unwrap();
    assert_eq!((k.width, k.height), (600, 340));
    for i in [0, 17, 39] {
        let (orig, res) = (depth_agreement(&scene("z40"), i), depth_agreement(out.path(), i));
        assert!(orig > 0.95, "frame {i}: original {orig}");
        assert!(res > orig - 0.02, "frame {i}: resampled {res} against original {orig}");
    }
}
