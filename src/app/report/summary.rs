//! The one-screen summary of a report, as text (the caller prints it).

use std::path::Path;

use super::{stem, Report};

/// The one-screen summary: per set and metric the mean (and median), the comparison's
/// improvement counts, missing frames.
pub fn summary(report: &Report, out: &Path, seconds: f64) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "eval: {} reference frames from {}, {} test set(s), {:.1} s -> {}",
        report.reference_frames,
        report.reference,
        report.sets.len(),
        seconds,
        out.display()
    );
    let _ = writeln!(
        s,
        "{:<16} {:>6}  {:>21}  {:>17}  {:>17}",
        "set", "frames", "L2 mean (median)", "LDR-FLIP mean (med)", "HDR-FLIP mean (med)"
    );
    for set in &report.sets {
        let _ = writeln!(
            s,
            "{:<16} {:>6}  {:>9.3e} ({:>9.3e})  {:>7.4} ({:>7.4})  {:>7.4} ({:>7.4})",
            set.name,
            set.frames.len(),
            set.l2.mean,
            set.l2.median,
            set.ldr_flip.mean,
            set.ldr_flip.median,
            set.hdr_flip.mean,
            set.hdr_flip.median
        );
    }
    if let Some(c) = &report.comparison {
        let _ = writeln!(
            s,
            "{} vs {} over {} frames (improvement = baseline - ours):",
            c.ours, c.baseline, c.frames
        );
        for (label, m) in [("L2", &c.l2), ("LDR-FLIP", &c.ldr_flip), ("HDR-FLIP", &c.hdr_flip)] {
            let best = m
                .largest_improvements
                .first()
                .map(|r| format!("best {} ({:+.3e})", stem(&r.frame), r.improvement))
                .unwrap_or_default();
            let worst = m
                .largest_deteriorations
                .first()
                .map(|r| format!("worst {} ({:+.3e})", stem(&r.frame), r.improvement))
                .unwrap_or_default();
            let _ = writeln!(
                s,
                "  {label:<9} improves {}/{}, worse {}, equal {}; mean {:+.3e}  {best}  {worst}",
                m.improved, c.frames, m.deteriorated, m.unchanged, m.mean_improvement
            );
        }
    }
    for set in &report.sets {
        if !set.missing.is_empty() {
            let shown: Vec<&str> = set.missing.iter().take(5).map(String::as_str).collect();
            let more = if set.missing.len() > 5 { ", ..." } else { "" };
            let _ = writeln!(
                s,
                "  {} lacks {} frame(s), skipped: {}{more}",
                set.name,
                set.missing.len(),
                shown.join(", ")
            );
        }
    }
    let _ = writeln!(
        s,
        "report.json, {}, maps/, strips/ ({} written)",
        report.plot,
        report.strips.len()
    );
    s
}
