//! The source paper's protocol end to end on the shipped sample (`matfusion evaluate`):
//! the estimate with its non-diffuse lobes beats the diffuse-only baseline on the held-out
//! views in mean L2 and mean HDR-FLIP. The held-out views were rendered by `matfusion synth`
//! with the true materials; neither the estimate nor the renders of it saw them.

use std::path::Path;
use std::process::Command;

#[test]
fn the_estimate_beats_the_diffuse_baseline_on_the_samples_held_out_views() {
    let seq = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room");
    let out = tempfile::tempdir().unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_matfusion"))
        .arg("evaluate")
        .arg(&seq)
        .arg("--out")
        .arg(out.path())
        .args(["--spp", "48"])
        .status()
        .expect("runs matfusion");
    assert!(status.success());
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
