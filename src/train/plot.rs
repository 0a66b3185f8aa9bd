//! Learning-curve PNGs with plotters. The font is embedded (egui's Ubuntu-Light, from
//! `epaint_default_fonts`), so text renders on machines with no system fonts.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::error::{Error, Result};

/// One curve: a label and its (x, y) points.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // Invariant: the embedded TTF parses (it is the one egui ships and loads).
        let _ = register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

/// The mean of several seeds with its ± one standard deviation edges, at shared x values.
pub struct Band {
    pub mean: Vec<(f64, f64)>,
    pub lo: Vec<(f64, f64)>,
    pub hi: Vec<(f64, f64)>,
}

/// Draws `series` on one chart, with an optional across-seeds `band` (shaded, its mean thick
/// in black) and an optional horizontal reference line (e.g. a zero-shot return), and writes a
/// PNG to `path` atomically.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    band: Option<&Band>,
    hline: Option<(&str, f64)>,
) -> Result<()> {
    fonts();
    let band_pts = band.into_iter().flat_map(|b| b.lo.iter().chain(&b.hi));
    let pts: Vec<&(f64, f64)> =
        series.iter().flat_map(|s| s.points.iter()).chain(band_pts).collect();
    if pts.is_empty() {
        return Err(Error::Other(format!("{}: nothing to plot", path.display())));
    }
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for &&(x, y) in &pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if let Some((_, h)) = hline {
        y0 = y0.min(h);
        y1 = y1.max(h);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    let (w, h) = (800u32, 500u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let err = |e: &dyn std::fmt::Display| Error::Other(format!("{}: {e}", path.display()));
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| err(&e))?;
        let palette = [
            RGBColor(31, 119, 180),
            RGBColor(255, 127, 14),
            RGBColor(44, 160, 44),
            RGBColor(214, 39, 40),
            RGBColor(148, 103, 189),
        ];
        // The band is shaded and its mean drawn thick in black, so neither is mistaken for one
        // of the runs.
        if let Some(b) = band {
            let outline: Vec<(f64, f64)> = b.lo.iter().chain(b.hi.iter().rev()).copied().collect();
            let grey = RGBColor(120, 120, 120).mix(0.25).filled();
            chart
                .draw_series(std::iter::once(Polygon::new(outline, grey)))
                .map_err(|e| err(&e))?
                .label("mean ± std")
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], grey));
        }
        let styled = series
            .iter()
            .enumerate()
            .map(|(i, s)| (s.label.as_str(), &s.points, palette[i % palette.len()], 2))
            .chain(band.map(|b| ("mean", &b.mean, RGBColor(0, 0, 0), 3)));
        for (label, points, c, width) in styled {
            chart
                .draw_series(LineSeries::new(points.iter().copied(), c.stroke_width(width)))
                .map_err(|e| err(&e))?
                .label(label.to_string())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(width))
                });
        }
        if let Some((label, v)) = hline {
            let c = RGBColor(90, 90, 90);
            chart
                .draw_series(LineSeries::new(vec![(x0, v), (x1, v)], c.stroke_width(1)))
                .map_err(|e| err(&e))?
                .label(label.to_string())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    let mut png = Vec::new();
    {
        use image_png::encode_rgb;
        encode_rgb(&mut png, &buf, w, h)
            .map_err(|e| Error::Other(format!("{}: {e}", path.display())))?;
    }
    super::write_atomic(path, &png)
}

/// PNG encoding through tiny-skia's encoder, which the renderer already uses.
mod image_png {
    pub fn encode_rgb(out: &mut Vec<u8>, rgb: &[u8], w: u32, h: u32) -> Result<(), String> {
        let mut pm = tiny_skia::Pixmap::new(w, h).ok_or("empty image")?;
        for (px, c) in pm.pixels_mut().iter_mut().zip(rgb.chunks(3)) {
            *px = tiny_skia::PremultipliedColorU8::from_rgba(c[0], c[1], c[2], 255)
                .ok_or("bad pixel")?;
        }
        *out = pm.encode_png().map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// (step, metric) points of a run's `metrics.jsonl`, skipping lines without the metric.
pub fn metric_series(
    rows: &[serde_json::Map<String, serde_json::Value>],
    x: &str,
    metric: &str,
) -> Vec<(f64, f64)> {
    rows.iter().filter_map(|r| Some((r.get(x)?.as_f64()?, r.get(metric)?.as_f64()?))).collect()
}

/// `swarmrl plot`: one curve per run, and with several runs (seeds of one configuration, which
/// log at the same steps) their mean ± one standard deviation at the x values they share,
/// unless `compare` says the runs are different configurations.
pub fn plot_runs(
    runs: &[std::path::PathBuf],
    x: &str,
    metric: &str,
    out: &Path,
    compare: bool,
) -> Result<()> {
    if !matches!(x, "step" | "wall_s") {
        return Err(Error::Config(format!("--x must be step or wall_s, got '{x}'")));
    }
    let mut series = Vec::new();
    for dir in runs {
        let run = super::RunDir::open(dir)?;
        let points = metric_series(&run.read_metrics()?, x, metric);
        if points.is_empty() {
            return Err(Error::Config(format!(
                "{}: metrics.jsonl has no '{metric}' values",
                dir.display()
            )));
        }
        series.push(Series { label: dir.display().to_string(), points });
    }
    let mut band = None;
    if series.len() > 1 && x == "step" && !compare {
        let mut mean = Vec::new();
        let (mut lo, mut hi) = (Vec::new(), Vec::new());
        for &(sx, _) in &series[0].points {
            let ys: Vec<f64> = series
                .iter()
                .filter_map(|s| s.points.iter().find(|p| p.0 == sx).map(|p| p.1))
                .collect();
            if ys.len() == series.len() {
                let m = ys.iter().sum::<f64>() / ys.len() as f64;
                let sd = (ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / ys.len() as f64).sqrt();
                mean.push((sx, m));
                lo.push((sx, m - sd));
                hi.push((sx, m + sd));
            }
        }
        if !mean.is_empty() {
            band = Some(Band { mean, lo, hi });
        }
    }
    let x_label = if x == "step" { "env steps" } else { "seconds" };
    line_chart(out, metric, x_label, metric, &series, band.as_ref(), None)?;
    eprintln!("swarmrl: wrote {}", out.display());
    Ok(())
}
