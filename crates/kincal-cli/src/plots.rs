//! Figures for reports, as PNG and SVG. Text uses the embedded DejaVu Sans, so no system fonts
//! are needed. Each figure is drawn to a temporary file and renamed into place.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use kincal::solve::diagnostics::{self, Histogram};

const SIZE: (u32, u32) = (900, 560);
const FONT: &str = "sans-serif";

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TTF shipped by the dejavu crate; failure would be a build bug.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// A figure that can draw itself on any plotters backend.
pub trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
    /// Pixels (PNG) or user units (SVG).
    fn size(&self) -> (u32, u32) {
        SIZE
    }
}

/// The figure as an SVG document (for inlining in an HTML report).
pub fn svg_string(figure: &impl Figure) -> Result<String> {
    register_fonts();
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, figure.size()).into_drawing_area();
        figure.draw(&root)?;
        root.present().map_err(|e| anyhow!("drawing an SVG: {e}"))?;
    }
    Ok(out)
}

/// Draws one figure into `<stem>.png` and `<stem>.svg` and returns both paths.
pub fn draw_both(stem: &Path, figure: &impl Figure) -> Result<Vec<PathBuf>> {
    register_fonts();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let tmp = |p: &Path, ext: &str| {
        let name = p.file_stem().and_then(|s| s.to_str()).unwrap_or("figure");
        p.with_file_name(format!(".{name}.partial.{ext}"))
    };
    let png_tmp = tmp(&png, "png");
    {
        let root = BitMapBackend::new(&png_tmp, figure.size()).into_drawing_area();
        figure.draw(&root)?;
        root.present()
            .map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
    }
    std::fs::rename(&png_tmp, &png).with_context(|| format!("writing {}", png.display()))?;
    kincal::io::write_atomic(&svg, svg_string(figure)?.as_bytes())?;
    Ok(vec![png, svg])
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plotting: {e:?}")
}

/// A tick label with `digits` decimals that never reads "-0.00".
pub fn tick(v: f64, digits: usize) -> String {
    let s = format!("{v:.digits$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// Decimals that resolve a tick step of about `span / 5`.
fn digits_for(span: f64) -> usize {
    let step = (span / 5.0).abs().max(1e-12);
    (-step.log10().floor()).clamp(0.0, 6.0) as usize
}

/// A residual histogram with its Gaussian; the bins ([`kincal::solve::diagnostics::histogram`])
/// cover every value, so the legend's n is what is drawn.
pub struct HistogramFigure<'a> {
    pub histogram: &'a Histogram,
    pub title: &'a str,
    /// `"residual: measured - computed length (mm)"`.
    pub x_desc: &'a str,
    pub unit: &'a str,
}

impl Figure for HistogramFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let h = self.histogram;
        let (lo, hi) = (h.lo, h.hi().max(h.lo + 1e-12));
        let ymax =
            (h.counts.iter().copied().max().unwrap_or(1) as f64).max(h.gaussian(h.mean)) * 1.3;
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, 0.0..ymax)
            .map_err(err)?;
        let d = digits_for(hi - lo);
        chart
            .configure_mesh()
            .x_desc(self.x_desc)
            .y_desc("readings per bin")
            .x_label_formatter(&|v| tick(*v, d))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT, 15))
            .draw()
            .map_err(err)?;
        let fill = BLUE.mix(0.45).filled();
        chart
            .draw_series(h.counts.iter().enumerate().map(|(k, &c)| {
                let x0 = lo + k as f64 * h.width;
                Rectangle::new([(x0, 0.0), (x0 + h.width, c as f64)], fill)
            }))
            .map_err(err)?
            .label(format!("residuals (n = {}, all shown)", h.n))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], fill));
        let curve: Vec<(f64, f64)> = (0..=200)
            .map(|i| {
                let x = lo + (hi - lo) * i as f64 / 200.0;
                (x, h.gaussian(x))
            })
            .collect();
        let u = self.unit;
        chart
            .draw_series(LineSeries::new(curve, RED.stroke_width(2)))
            .map_err(err)?
            .label(format!(
                "Gaussian: mean {} {u}, sd {} {u}",
                tick(h.mean, 4),
                tick(h.sd, 4)
            ))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        Ok(())
    }
}

/// One scatter panel: points `(x, y)` with a zero line when `zero_line`.
pub struct Panel<'a> {
    pub xs: &'a [f64],
    pub ys: &'a [f64],
    pub x_desc: String,
    pub y_desc: String,
    pub caption: String,
    /// A y axis symmetric about 0 with a zero line (residuals), else from 0 up (sizes).
    pub signed: bool,
}

fn range(v: &[f64]) -> (f64, f64) {
    let (a, b) = v
        .iter()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    if a.is_finite() { (a, b) } else { (0.0, 1.0) }
}

impl Panel<'_> {
    fn draw_on<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>, font: u32) -> Result<()> {
        let (xlo, xhi) = range(self.xs);
        let pad = ((xhi - xlo) * 0.03).max(1e-9);
        let (xlo, xhi) = (xlo - pad, xhi + pad);
        let big = self.ys.iter().fold(0.0f64, |m, y| m.max(y.abs())).max(1e-9) * 1.1;
        let (ylo, yhi) = if self.signed { (-big, big) } else { (0.0, big) };
        let mut chart = ChartBuilder::on(area)
            .caption(&self.caption, (FONT, font + 4))
            .margin(8)
            .x_label_area_size(font * 3)
            .y_label_area_size(font * 4)
            .build_cartesian_2d(xlo..xhi, ylo..yhi)
            .map_err(err)?;
        let (dx, dy) = (digits_for(xhi - xlo), digits_for(yhi - ylo));
        chart
            .configure_mesh()
            .x_desc(self.x_desc.as_str())
            .y_desc(self.y_desc.as_str())
            .x_labels(if font > 12 { 12 } else { 6 })
            .y_labels(if font > 12 { 10 } else { 6 })
            .light_line_style(TRANSPARENT)
            .x_label_formatter(&|v| tick(*v, dx))
            .y_label_formatter(&|v| tick(*v, dy))
            .label_style((FONT, font))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(
                self.xs
                    .iter()
                    .zip(self.ys)
                    .map(|(&x, &y)| Circle::new((x, y), 2, BLUE.mix(0.5).filled())),
            )
            .map_err(err)?;
        if self.signed {
            chart
                .draw_series(LineSeries::new(
                    [(xlo, 0.0), (xhi, 0.0)],
                    BLACK.stroke_width(1),
                ))
                .map_err(err)?;
        }
        Ok(())
    }
}

/// Scatter panels on a grid of `columns` columns under one title.
pub struct PanelGrid<'a> {
    pub title: &'a str,
    pub panels: Vec<Panel<'a>>,
    pub columns: usize,
}

impl Figure for PanelGrid<'_> {
    fn size(&self) -> (u32, u32) {
        let rows = self.panels.len().div_ceil(self.columns.max(1)) as u32;
        (SIZE.0, SIZE.1.max(60 + 330 * rows))
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(self.title, (FONT, 22)).map_err(err)?;
        let cols = self.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(cols).max(1);
        let font = if self.panels.len() > 1 { 12 } else { 15 };
        let areas = root.split_evenly((rows, cols));
        for (panel, area) in self.panels.iter().zip(&areas) {
            panel.draw_on(area, font)?;
        }
        Ok(())
    }
}

/// Fig. 4: histogram of residuals (mm) with the fitted Gaussian.
pub fn residual_histogram(stem: &Path, residuals_mm: &[f64], title: &str) -> Result<Vec<PathBuf>> {
    let histogram = diagnostics::histogram(residuals_mm, 40);
    draw_both(
        stem,
        &HistogramFigure {
            histogram: &histogram,
            title,
            x_desc: "residual: measured - computed length (mm)",
            unit: "mm",
        },
    )
}

/// Fig. 3: residual (mm) against the longitude (deg) of the data point on its shell.
pub fn residual_vs_longitude(
    stem: &Path,
    longitude_deg: &[f64],
    residuals_mm: &[f64],
    title: &str,
) -> Result<Vec<PathBuf>> {
    draw_both(
        stem,
        &PanelGrid {
            title,
            columns: 1,
            panels: vec![Panel {
                xs: longitude_deg,
                ys: residuals_mm,
                x_desc: "longitude on the shell (deg)".into(),
                y_desc: "residual (mm)".into(),
                caption: String::new(),
                signed: true,
            }],
        },
    )
}

/// Plate-centre position error (mm) of held-out poses, before and after calibration: each set
/// sorted, against the share of poses with a smaller error (a distribution, log scale).
pub fn position_error_before_after(
    stem: &Path,
    before_mm: &[f64],
    after_mm: &[f64],
    title: &str,
) -> Result<Vec<PathBuf>> {
    draw_both(
        stem,
        &BeforeAfter {
            before_mm,
            after_mm,
            title,
        },
    )
}

struct BeforeAfter<'a> {
    before_mm: &'a [f64],
    after_mm: &'a [f64],
    title: &'a str,
}

impl Figure for BeforeAfter<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let all = || self.before_mm.iter().chain(self.after_mm);
        let lo = all().fold(f64::INFINITY, |m, &v| m.min(v)).max(1e-6) * 0.5;
        // Room above the data for the legend (a decade on the log axis).
        let hi = all().fold(0.0f64, |m, &v| m.max(v)).max(lo * 10.0) * 12.0;
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..100.0, (lo..hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("held-out poses with a smaller error (%)")
            .y_desc("plate-centre position error (mm)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| {
                let d = if *v >= 1.0 { 0 } else { digits_for(*v * 5.0) };
                tick(*v, d)
            })
            .label_style((FONT, 15))
            .draw()
            .map_err(err)?;
        for (values, color, label) in [
            (self.before_mm, RED, "before calibration (design model)"),
            (self.after_mm, BLUE, "after calibration"),
        ] {
            let mut sorted = values.to_vec();
            sorted.sort_by(f64::total_cmp);
            let n = sorted.len().max(1) as f64;
            let points: Vec<(f64, f64)> = sorted
                .iter()
                .enumerate()
                .map(|(i, &v)| (100.0 * (i as f64 + 0.5) / n, v.max(lo)))
                .collect();
            chart
                .draw_series(LineSeries::new(points, color.stroke_width(2)))
                .map_err(err)?
                .label(format!("{label}: n = {}", values.len()))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 15))
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        Ok(())
    }
}

/// The predicted 1-sigma end-point error over a region: a map of the points' world x-y positions
/// (the horizontal plane through the fixture), coloured by the error, beside its histogram.
pub fn predicted_error(
    stem: &Path,
    positions_mm: &[[f64; 3]],
    sigma_mm: &[f64],
    title: &str,
) -> Result<Vec<PathBuf>> {
    draw_both(
        stem,
        &PredictedError {
            positions_mm,
            sigma_mm,
            title,
        },
    )
}

struct PredictedError<'a> {
    positions_mm: &'a [[f64; 3]],
    sigma_mm: &'a [f64],
    title: &'a str,
}

/// Blue (low) through green to red (high), for `t` in [0, 1].
fn heat(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let (r, g, b) = if t < 0.5 {
        (0.0, 2.0 * t, 1.0 - 2.0 * t)
    } else {
        (2.0 * t - 1.0, 2.0 - 2.0 * t, 0.0)
    };
    RGBColor((r * 220.0) as u8, (g * 200.0) as u8, (b * 230.0) as u8)
}

impl Figure for PredictedError<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(self.title, (FONT, 22)).map_err(err)?;
        let (left, right) = root.split_horizontally(SIZE.0 as i32 * 11 / 20);
        let range = |k: usize| {
            let (lo, hi) = self
                .positions_mm
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p[k]), b.max(p[k]))
                });
            if lo.is_finite() && hi > lo {
                let pad = 0.05 * (hi - lo);
                (lo - pad, hi + pad)
            } else {
                (-1.0, 1.0)
            }
        };
        let ((x0, x1), (y0, y1)) = (range(0), range(1));
        let smax = self.sigma_mm.iter().fold(1e-12f64, |m, &v| m.max(v));
        let mut map = ChartBuilder::on(&left)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        map.configure_mesh()
            .x_desc("world x (mm)")
            .y_desc("world y (mm)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT, 14))
            .draw()
            .map_err(err)?;
        map.draw_series(
            self.positions_mm
                .iter()
                .zip(self.sigma_mm)
                .map(|(p, &s)| Circle::new((p[0], p[1]), 3, heat(s / smax).filled())),
        )
        .map_err(err)?;
        map.draw_series(std::iter::once(Text::new(
            format!("colour: 0 (blue) to {smax:.3} mm (red)"),
            (x0 + 0.02 * (x1 - x0), y1 - 0.04 * (y1 - y0)),
            (FONT, 14),
        )))
        .map_err(err)?;
        let bins = 30usize;
        let width = smax * 1.02 / bins as f64;
        let mut counts = vec![0usize; bins];
        for &s in self.sigma_mm {
            counts[((s / width) as usize).min(bins - 1)] += 1;
        }
        let ymax = counts.iter().copied().max().unwrap_or(1) as f64 * 1.1;
        let mut hist = ChartBuilder::on(&right)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..smax * 1.02, 0.0..ymax)
            .map_err(err)?;
        hist.configure_mesh()
            .x_desc("predicted 1-sigma end-point error (mm)")
            .y_desc("configurations")
            .x_label_formatter(&|v| format!("{v:.3}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT, 14))
            .draw()
            .map_err(err)?;
        hist.draw_series(counts.iter().enumerate().map(|(k, &c)| {
            let a = k as f64 * width;
            Rectangle::new(
                [(a, 0.0), (a + width, c as f64)],
                heat((a + 0.5 * width) / smax).filled(),
            )
        }))
        .map_err(err)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_are_written_as_png_and_svg_with_text() {
        let dir = std::env::temp_dir().join(format!("kincal-plots-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r: Vec<f64> = (0..500)
            .map(|i| ((i * 37 % 101) as f64 - 50.0) * 0.002)
            .collect();
        let lon: Vec<f64> = (0..500).map(|i| (i % 36) as f64 * 10.0 - 180.0).collect();
        let mut files = residual_histogram(&dir.join("fig4"), &r, "Fig. 4").unwrap();
        files.extend(residual_vs_longitude(&dir.join("fig3"), &lon, &r, "Fig. 3").unwrap());
        let before: Vec<f64> = r.iter().map(|v| v.abs() * 100.0 + 0.5).collect();
        let after: Vec<f64> = r.iter().map(|v| v.abs() + 1e-3).collect();
        files
            .extend(position_error_before_after(&dir.join("err"), &before, &after, "err").unwrap());
        for f in &files {
            let bytes = std::fs::read(f).unwrap();
            assert!(bytes.len() > 1000, "{} is too small", f.display());
            if f.extension().unwrap() == "svg" {
                let text = String::from_utf8(bytes).unwrap();
                assert!(
                    text.contains("<svg") && text.contains("<text"),
                    "{}",
                    f.display()
                );
            } else {
                assert_eq!(&bytes[1..4], b"PNG");
            }
        }
        // No temporary file is left behind.
        let leftovers = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .contains("partial")
            })
            .count();
        assert_eq!(leftovers, 0);
        if std::env::var_os("KINCAL_KEEP_PLOTS").is_none() {
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }
}
