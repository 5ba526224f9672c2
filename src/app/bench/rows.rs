//! The rows of a sweep (`sweep.csv`) and what is computed from them alone: the combined
//! score, the means over seeds, the overall rows across sequences, and the CSV read back.

use std::path::Path;

use crate::stats::finite_median;
use crate::{Error, Result};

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
            .map(|f| finite_median(mine.iter().map(|r| f(r)).collect()).filter(|m| *m > 0.0))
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

/// Reads the rows of a `sweep.csv` that [`super::sweep()`] wrote (the combined score recomputed).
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

/// Settings averaged over seeds, per sequence: (sequence, setting) -> mean row.
pub(super) fn mean_rows(rows: &[SweepRow]) -> Vec<SweepRow> {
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

pub(super) type RowValue = fn(&SweepRow) -> f64;
pub(super) const COSTS: [(&str, RowValue); 2] = [
    ("wall time (s)", |r| r.wall_s),
    ("per-frame work p99 (ms)", |r| r.frame_ms_p99),
];
pub(super) const ERRORS: [(&str, RowValue); 6] = [
    ("albedo rel. error", |r| r.albedo_rel),
    ("roughness error", |r| r.roughness),
    ("specular error", |r| r.specular),
    ("held-out HDR-FLIP", |r| r.hdr_flip),
    ("combined (all four)", |r| r.combined),
    ("combined (albedo, FLIP)", |r| r.combined_af),
];

pub(super) fn by_sequence(rows: &[SweepRow]) -> Vec<Vec<SweepRow>> {
    let mut out: Vec<Vec<SweepRow>> = Vec::new();
    for r in rows {
        match out.iter_mut().find(|v| v[0].sequence == r.sequence) {
            Some(v) => v.push(r.clone()),
            None => out.push(vec![r.clone()]),
        }
    }
    out
}
