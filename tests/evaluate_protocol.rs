//! The source paper's protocol end to end on the shipped sample (`matfusion evaluate`):
//! the estimate with its non-diffuse lobes beats the diffuse-only baseline on the held-out
//! views in mean L2 and mean HDR-FLIP. The held-out views were rendered by `matfusion synth`
//! with the true materials; neither the estimate nor the renders of it saw them.

use std::path::Path;

use matfusion::app::protocol::{run_protocol, ProtocolRequest, ProtocolStep};
use matfusion::app::views::ViewSettings;

#[test]
fn the_estimate_beats_the_diffuse_baseline_on_the_samples_held_out_views() {
    let seq = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room");
    let out = tempfile::tempdir().unwrap();
    let req = ProtocolRequest {
        seq: seq.clone(),
        out: out.path().to_path_buf(),
        mesh: None,
        holdout_every: None,
        frames: None,
        view: ViewSettings {
            spp: 48,
            max_depth: matfusion::render::DEFAULT_MAX_DEPTH,
            seed: 1,
            progressive: false,
        },
        threads: None,
    };
    let mut steps = Vec::new();
    let done = run_protocol(&req, &mut |s| steps.push(s), &|_, _| {}).expect("the protocol runs");
    assert_eq!(steps.len(), 4);
    assert_eq!(steps[1], ProtocolStep::Targets(seq.join("holdout")));
    assert_eq!(
        done.replay.metrics.frames.used, 40,
        "no frame of the sequence is a target"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("report/report.json")).unwrap()).unwrap();
    let sets = report["sets"].as_array().unwrap();
    let mean = |set: &str, metric: &str| -> f64 {
        let s = sets
            .iter()
            .find(|s| s["name"] == set)
            .unwrap_or_else(|| panic!("set {set}"));
        s[metric]["mean"]
            .as_f64()
            .unwrap_or_else(|| panic!("{set} {metric}: {}", s[metric]))
    };
    for metric in ["l2", "hdr_flip"] {
        let (ours, base) = (mean("ours", metric), mean("baseline", metric));
        println!("{metric}: ours {ours:.4e}, baseline {base:.4e}");
        assert!(ours < base, "{metric}: ours {ours} is not below the baseline's {base}");
    }
    for d in ["ours", "baseline", "targets"] {
        assert!(out.path().join(d).join("frame000000.exr").is_file(), "{d}");
    }
    assert!(out.path().join("report/plots/errors.png").is_file());
}
