//! The benches' plots: `sweep.png` (Pareto fronts per panel) and `scale.png`.

use std::path::Path;

use super::front::pareto_front;
use super::rows::{by_sequence, mean_rows, overall, SweepRow, ALL_SEQUENCES, COSTS, ERRORS};
use super::ScaleRow;
use crate::app::plot::{plot_err, register_font};
use crate::Result;

/// Three significant digits, without exponent for the ranges a sweep spans.
fn sig3(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

/// A point of a panel: (cost, error, setting name).
type Point = (f64, f64, String);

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
pub(super) fn draw_sweep(path: &Path, rows: &[SweepRow]) -> Result<()> {
    use plotters::prelude::*;
    register_font()?;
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
    let pe = |e: &dyn std::fmt::Display| plot_err(path, e);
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

/// `scale.png`: time per frame and resident memory against frames, one line per mesh size.
pub(super) fn draw_scale(path: &Path, rows: &[ScaleRow]) -> Result<()> {
    use plotters::prelude::*;
    register_font()?;
    let (w, h) = (1200u32, 460u32);
    let mut buf = vec![255u8; 3 * w as usize * h as usize];
    let pe = |e: &dyn std::fmt::Display| plot_err(path, e);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_significant_digits() {
        assert_eq!(sig3(12.345), "12.3");
        assert_eq!(sig3(0.0123), "0.0123");
    }
}
