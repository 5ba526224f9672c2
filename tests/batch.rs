//! `matfusion batch` on one machine: a manifest of small sequences with a corrupt one, two
//! jobs at a time; the good ones identical to single replays, the corrupt one recorded with
//! its reason; a second run reuses what is finished and redoes what failed or changed.

use std::path::{Path, PathBuf};

use matfusion::app::batch::{read_manifest, run_batch, run_entries, summarize, EntryStatus};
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
    let s = run_batch(&entries, &out, 2, None, &|_| {}).unwrap();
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
    // (the folder of a process that is gone: no such pid)
    let stale = out.join(".partial/sample_room-2.4294967000");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(stale.join("materials.json"), "{").unwrap();
    let s = run_batch(&entries, &out, 2, None, &|_| {}).unwrap();
    assert!(!stale.exists(), "a lost run's partial folder is removed");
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
    let s = run_batch(&read_manifest(&manifest).unwrap(), &out, 1, None, &|_| {}).unwrap();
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

/// What a cluster's tasks do (scripts/ray/): each entry run on its own (`batch --only NAME`),
/// then the summary written from the lines they recorded. The same statuses and bytes as a
/// local batch; an entry whose task left no line is recorded failed.
#[test]
fn entries_run_apart_are_summarised_as_a_batch() {
    let tmp = tempfile::tempdir().unwrap();
    let manifest = tmp.path().join("m.json");
    std::fs::write(
        &manifest,
        format!(
            r#"[{{"sequence": "{s}", "frames": 4, "seed": 1, "name": "a"}},
               {{"sequence": "{s}", "frames": 4, "seed": 2, "name": "b"}},
               {{"sequence": "missing", "frames": 4, "name": "c"}},
               {{"sequence": "{s}", "frames": 4, "seed": 3, "name": "d"}}]"#,
            s = sample().display()
        ),
    )
    .unwrap();
    let entries = read_manifest(&manifest).unwrap();
    let local = tmp.path().join("local");
    let whole = run_batch(&entries, &local, 1, Some(1), &|_| {}).unwrap();
    assert_eq!((whole.done, whole.failed), (3, 1));

    let apart = tmp.path().join("apart");
    // a, b and c each by a "task" of its own; d's task is lost before it records anything.
    for e in &entries[..3] {
        let (rows, _, _) = run_entries(std::slice::from_ref(e), &apart, 1, Some(1), &|_| {}).unwrap();
        assert_eq!(rows.len(), 1);
        assert!(!apart.join("batch.json").exists(), "a single entry writes no summary");
    }
    let s = summarize(&entries, &apart, 2, 1).unwrap();
    let st: Vec<_> = s.entries.iter().map(|r| r.status).collect();
    assert_eq!(
        st,
        [
            EntryStatus::Done,
            EntryStatus::Done,
            EntryStatus::Failed,
            EntryStatus::Failed
        ]
    );
    assert_eq!(s.entries[2].reason, whole.entries[2].reason);
    assert!(s.entries[2].reason.contains("missing"), "{}", s.entries[2].reason);
    assert_eq!(s.entries[3].reason, "no result recorded");
    assert_eq!((s.jobs, s.threads_per_job), (2, 1));
    assert!(s.wall_s > 0.0 && s.entries[0].wall_s > 0.0);
    for n in ["a", "b"] {
        assert_eq!(materials(&apart.join(n)), materials(&local.join(n)), "{n}");
    }
    // The summary is a file like the local batch's.
    let text = std::fs::read_to_string(apart.join("batch.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["entries"].as_array().unwrap().len(), 4);
    let header = |p: &Path| std::fs::read_to_string(p).unwrap().lines().next().unwrap().to_string();
    assert_eq!(header(&apart.join("batch.csv")), header(&local.join("batch.csv")));
    // Run again apart: the finished entries are reused.
    let (rows, _, _) = run_entries(&entries[..1], &apart, 1, Some(1), &|_| {}).unwrap();
    assert_eq!(rows[0].status, EntryStatus::Reused);
}
