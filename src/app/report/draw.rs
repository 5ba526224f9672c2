//! The report's pictures: `plots/errors.png` (error per frame) and the side-by-side strips
//! of the frames of largest improvement and deterioration.

use std::path::Path;

use super::{
    folder_name, read_image, stem, ChangeRow, ComparisonReport, EvalConfig, FrameRow, SetReport, StripRow, PLOT_SIZE,
    STRIP_GAP,
};
use crate::app::plot::{plot_err, register_font};
use crate::eval::display::{compose_strip, display_scale, tone_map_srgb8, Strip, Tile};
use crate::io::image::write_rgb8_png;
use crate::{Error, Result};

/// Picks one metric of a row.
type RowMetric = fn(&FrameRow) -> f64;

/// Colours of the sets' lines, in order (then repeated).
const SET_COLOURS: [(u8, u8, u8); 6] = [
    (214, 39, 40),
    (31, 119, 180),
    (44, 160, 44),
    (148, 103, 189),
    (255, 127, 14),
    (23, 190, 207),
];

/// `plots/errors.png`: three panels (L2, LDR-FLIP, HDR-FLIP), x = frame index, y = error,
/// one line (with markers) per set, legend.
pub(super) fn draw_plot(path: &Path, sets: &[SetReport]) -> Result<()> {
    use plotters::prelude::*;
    register_font()?;
    let (w, h) = PLOT_SIZE;
    let mut buf = vec![255u8; 3 * w as usize * h as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let panels = root.split_evenly((3, 1));
        let metrics: [(&str, RowMetric); 3] = [
            ("L2 (mean squared error, linear radiance)", |r| r.l2),
            ("LDR-FLIP", |r| r.ldr_flip),
            ("HDR-FLIP", |r| r.hdr_flip),
        ];
        let all = || sets.iter().flat_map(|s| s.frames.iter());
        let xmin = all().map(|r| r.index).min().unwrap_or(0) as f64;
        let mut xmax = all().map(|r| r.index).max().unwrap_or(1) as f64;
        if xmax <= xmin {
            xmax = xmin + 1.0;
        }
        for (area, (title, f)) in panels.iter().zip(metrics) {
            let ymax = all().map(f).filter(|v| v.is_finite()).fold(0.0f64, f64::max);
            let ymax = if ymax > 0.0 { ymax * 1.1 } else { 1.0 };
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(80)
                .build_cartesian_2d(xmin..xmax, 0.0..ymax)
                .map_err(|e| plot_err(path, e))?;
            chart
                .configure_mesh()
                .x_desc("frame index")
                .y_desc("error")
                .y_label_formatter(&|v| format!("{v:.3e}"))
                // Frame indices are integers: at most one tick per frame, none between.
                .x_labels(((xmax - xmin) as usize + 1).clamp(2, 11))
                .x_label_formatter(&|v| {
                    if (v - v.round()).abs() < 1e-6 {
                        format!("{v:.0}")
                    } else {
                        String::new()
                    }
                })
                .draw()
                .map_err(|e| plot_err(path, e))?;
            for (k, set) in sets.iter().enumerate() {
                let (r, g, b) = SET_COLOURS[k % SET_COLOURS.len()];
                let colour = RGBColor(r, g, b);
                let pts: Vec<(f64, f64)> = set.frames.iter().map(|row| (row.index as f64, f(row))).collect();
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                    .map_err(|e| plot_err(path, e))?
                    .label(set.name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(|e| plot_err(path, e))?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| plot_err(path, e))?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_rgb8_png(path, w, h, &buf)
}

/// The label band's height for tiles `h` pixels high.
pub fn strip_label_height(h: u32) -> u32 {
    (h / 14).clamp(16, 40)
}

/// Writes the strips of the frames of largest improvement and deterioration by HDR-FLIP
/// and by L2.
pub(super) fn write_strips(config: &EvalConfig, c: &ComparisonReport, sets: &[SetReport]) -> Result<Vec<StripRow>> {
    let mut picks: Vec<(&str, &str, &ChangeRow)> = Vec::new();
    for (metric, mc) in [("hdr_flip", &c.hdr_flip), ("l2", &c.l2)] {
        if let Some(r) = mc.largest_improvements.first() {
            picks.push((metric, "improvement", r));
        }
        if let Some(r) = mc.largest_deteriorations.first() {
            picks.push((metric, "deterioration", r));
        }
    }
    let mut rows = Vec::new();
    for (metric, kind, change) in picks {
        let file = format!("strips/{metric}_{kind}_{}.png", stem(&change.frame));
        let hdr = (hdr_of(sets, 0, &change.frame), hdr_of(sets, 1, &change.frame));
        write_strip(config, &change.frame, hdr, &config.out.join(&file))?;
        rows.push(StripRow {
            file,
            metric: metric.to_string(),
            kind: kind.to_string(),
            frame: change.frame.clone(),
            improvement: change.improvement,
        });
    }
    Ok(rows)
}

/// HDR-FLIP of `frame` in set `s` (NaN when the set lacks it, which a compared frame never does).
fn hdr_of(sets: &[SetReport], s: usize, frame: &str) -> f64 {
    sets[s]
        .frames
        .iter()
        .find(|r| r.frame == frame)
        .map_or(f64::NAN, |r| r.hdr_flip)
}

fn write_strip(config: &EvalConfig, frame: &str, hdr: (f64, f64), path: &Path) -> Result<()> {
    let ref_path = config.reference.join(frame);
    let reference = read_image(&ref_path)?;
    let ours = read_image(&config.tests[0].1.join(frame))?;
    let base = read_image(&config.tests[1].1.join(frame))?;
    let (w, h) = (reference.width, reference.height);
    // The HDR-FLIP maps as written under maps/ (the same colours as `magma_rgb8_image` of
    // the maps: PNG is lossless), rather than evaluating HDR-FLIP again.
    let map_of = |set: usize| -> Result<Vec<u8>> {
        let p = config
            .out
            .join("maps")
            .join(folder_name(&config.tests[set].0))
            .join(format!("{}_hdr_flip.png", stem(frame)));
        let img = image::open(&p).map_err(|e| Error::Image {
            path: p.clone(),
            reason: format!("cannot read back the map: {e}"),
        })?;
        if (img.width(), img.height()) != (w, h) {
            return Err(Error::Image {
                path: p,
                reason: format!("map is {}x{}, the frame {w}x{h}", img.width(), img.height()),
            });
        }
        Ok(img.into_rgb8().into_raw())
    };
    let scale = display_scale(&reference);
    let pictures = [
        (tone_map_srgb8(&reference, scale), "reference".to_string()),
        (tone_map_srgb8(&ours, scale), config.tests[0].0.clone()),
        (tone_map_srgb8(&base, scale), config.tests[1].0.clone()),
        (map_of(0)?, format!("HDR-FLIP {} {:.4}", config.tests[0].0, hdr.0)),
        (map_of(1)?, format!("HDR-FLIP {} {:.4}", config.tests[1].0, hdr.1)),
    ];
    let tiles: Vec<Tile<'_>> = pictures
        .iter()
        .map(|(rgb, _)| Tile {
            width: w,
            height: h,
            rgb,
        })
        .collect();
    let label_h = strip_label_height(h);
    let mut strip = compose_strip(&tiles, STRIP_GAP, label_h).map_err(|e| Error::Image {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let labels: Vec<String> = pictures
        .iter()
        .enumerate()
        .map(|(i, (_, l))| {
            if i == 0 {
                format!("{l} {}", stem(frame))
            } else {
                l.clone()
            }
        })
        .collect();
    draw_labels(path, &mut strip, &labels, label_h, w)?;
    write_rgb8_png(path, strip.width, strip.height, &strip.rgb)
}

/// Draws each label in its tile's label band, in a font sized to the band, clipped to
/// the tile's width.
fn draw_labels(path: &Path, strip: &mut Strip, labels: &[String], label_h: u32, tile_w: u32) -> Result<()> {
    use plotters::prelude::*;
    register_font()?;
    let (sw, sh) = (strip.width, strip.height);
    let origins = strip.label_origins.clone();
    let root = BitMapBackend::with_buffer(&mut strip.rgb, (sw, sh)).into_drawing_area();
    let size = (label_h as f64 * 0.7).max(10.0);
    for (&(x, y), label) in origins.iter().zip(labels) {
        let area = root.clone().shrink((x, y), (tile_w, label_h));
        area.draw(&Text::new(
            label.as_str(),
            (2, (label_h as i32 - size as i32) / 2),
            ("sans-serif", size).into_font().color(&BLACK),
        ))
        .map_err(|e| plot_err(path, e))?;
    }
    root.present().map_err(|e| plot_err(path, e))
}
