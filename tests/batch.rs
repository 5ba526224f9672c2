//! `matfusion batch` on one machine: a manifest of small sequences with a corrupt one, two
//! jobs at a time; the good ones identical to single replays, the corrupt one recorded with
//! its reason; a second run reuses what is finished and redoes what failed or changed.

use std::path::{Path, PathBuf};

use matfusion::app::batch::{read_manifest, run_batch, EntryStatus};
use matfusion::pipeline::PipelineOptions;

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room")
}

fn materials(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("materials.json")).unwrap()
}

#[test]
fn a_manifest_runs_two_at_a_time_records_failures_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    // A copy of the sample whose mesh is cut short: a corrupt input.
    let broken = tmp.path().join("broken");
    std::fs::create_dir_all(broken.join("results")).unwrap();
    for f in ["cam_params.json", "traj.txt"] {
        std::fs::copy(sample().join(f), broken.join(f)).unwrap();
    }
    for i in 0..6 {
        let f = format!("results/frame{i:06}.exr");
        std::fs::copy(sample().join(&f), broken.join(&f)).unwrap();
    }
    let mesh = std::fs::read(sample().join("mesh.ply")).unwrap();
    std::fs::write(broken.join("mesh.ply"), &mesh[..mesh.len() / 3]).unwrap();
    let manifest = tmp.path().join("m.json");
    std::fs::write(
        &manifest,
        format!(
            r#"[{{"sequence": "{s}", "frames": 6}},
               {{"sequence": "{s}", "frames": 6, "seed": 2}},
               {{"sequence": "broken", "frames": 6}}]"#,
            s = sample().display()
        ),
    )
    .unwrap();
    let entries = read_manifest(&manifest).unwrap();
    let names: Vec<_> = entries.iter().map(|e| e.name.clone().unwrap()).collect();
    assert_eq!(names, ["sample_room", "sample_room-2", "broken"]);

    let out = tmp.path().join("out");
    let s = run_batch(&entries, &out, 2, &|_| {}).unwrap();
    assert_eq!((s.done, s.reused, s.failed), (2, 0, 1), "{:?}", s.entries);
    let bad = &s.entries[2];
    assert_eq!(bad.status, EntryStatus::Failed);
    assert!(bad.reason.contains("mesh.ply"), "{}", bad.reason);
    assert!(!out.join("broken").exists() && !out.join(".partial/broken").exists());
    assert!(out.join("batch.json").exists() && out.join("batch.csv").exists());

    // Each good sequence as a replay on its own (one job, default threads) gives the same bytes.
    for (e, name) in entries.iter().zip(&names).take(2) {
        let single = tmp.path().join(format!("single-{name}"));
        let opts = PipelineOptions {
            seed: e.seed,
            max_frames: e.frames,
            ..PipelineOptions::default()
        };
        matfusion::app::replay::replay(&e.sequence, &single, None, opts).unwrap();
        assert_eq!(materials(&single), materials(&out.join(name)), "{name}");
    }
    assert_ne!(
        materials(&out.join("sample_room")),
        materials(&out.join("sample_room-2"))
    );

    // Again, with the mesh repaired and the second entry's run interrupted (its folder gone,
    // a half-written .partial left behind): the first is reused, the other two redone.
    std::fs::write(broken.join("mesh.ply"), &mesh).unwrap();
    let kept = materials(&out.join("sample_room"));
    std::fs::remove_dir_all(out.join("sample_room-2")).unwrap();
    std::fs::create_dir_all(out.join(".partial/sample_room-2")).unwrap();
    std::fs::write(out.join(".partial/sample_room-2/materials.json"), "{").unwrap();
    let s = run_batch(&entries, &out, 2, &|_| {}).unwrap();
    let st: Vec<_> = s.entries.iter().map(|r| r.status).collect();
    assert_eq!(
        st,
        [EntryStatus::Reused, EntryStatus::Done, EntryStatus::Done],
        "{:?}",
        s.entries
    );
    assert_eq!(materials(&out.join("sample_room")), kept);
    assert!(s.entries[1].frames_used == 6 && s.entries[2].frames_used == 6);
    // The sample has a truth: its errors are in the summary.
    assert!(s.entries[0].albedo_error.is_some_and(f64::is_finite));

    // A changed input (the seed) is not reused.
    std::fs::write(
        &manifest,
        format!(
            r#"{{"sequences": [{{"sequence": "{}", "frames": 6, "seed": 3}}]}}"#,
            sample().display()
        ),
    )
    .unwrap();
    let s = run_batch(&read_manifest(&manifest).unwrap(), &out, 1, &|_| {}).unwrap();
    assert_eq!(s.entries[0].status, EntryStatus::Done);
}

#[test]
fn bad_manifests_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("m.csv");
    std::fs::write(&p, "sequence,seed\nsome/where,x\n").unwrap();
    let e = read_manifest(&p).unwrap_err().to_string();
    assert!(e.contains("m.csv") && e.contains("line 2") && e.contains("seed"), "{e}");
    std::fs::write(&p, "path\nsome/where\n").unwrap();
    assert!(read_manifest(&p).unwrap_err().to_string().contains("sequence"));
    let j = tmp.path().join("m.json");
    std::fs::write(&j, r#"[{"sequence": "a", "budget": "fast"}]"#).unwrap();
    assert!(read_manifest(&j).unwrap_err().to_string().contains("fast"));
    std::fs::write(&j, r#"[{"sequence": "a", "colour": 1}]"#).unwrap();
    assert!(read_manifest(&j).unwrap_err().to_string().contains("colour"));
}
