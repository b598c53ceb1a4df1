//! Figures for reports, as PNG and SVG. Text uses the embedded DejaVu Sans, so no system fonts
//! are needed. Each figure is drawn to a temporary file and renamed into place.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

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
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Draws one figure into `<stem>.png` and `<stem>.svg` and returns both paths.
fn draw_both(stem: &Path, figure: &impl Figure) -> Result<Vec<PathBuf>> {
    register_fonts();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let tmp = |p: &Path, ext: &str| {
        let name = p.file_stem().and_then(|s| s.to_str()).unwrap_or("figure");
        p.with_file_name(format!(".{name}.partial.{ext}"))
    };
    let (png_tmp, svg_tmp) = (tmp(&png, "png"), tmp(&svg, "svg"));
    {
        let root = BitMapBackend::new(&png_tmp, SIZE).into_drawing_area();
        figure.draw(&root)?;
        root.present()
            .map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg_tmp, SIZE).into_drawing_area();
        figure.draw(&root)?;
        root.present()
            .map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
    }
    for (from, to) in [(&png_tmp, &png), (&svg_tmp, &svg)] {
        std::fs::rename(from, to).with_context(|| format!("writing {}", to.display()))?;
    }
    Ok(vec![png, svg])
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plotting: {e:?}")
}

/// Mean and (population) standard deviation.
pub fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Fig. 4: histogram of residuals (mm) with the fitted Gaussian (same mean and sd, scaled to the
/// histogram's area).
pub fn residual_histogram(stem: &Path, residuals_mm: &[f64], title: &str) -> Result<Vec<PathBuf>> {
    draw_both(
        stem,
        &Histogram {
            residuals_mm,
            title,
        },
    )
}

struct Histogram<'a> {
    residuals_mm: &'a [f64],
    title: &'a str,
}

impl Figure for Histogram<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let residuals_mm = self.residuals_mm;
        let (mean, sd) = mean_sd(residuals_mm);
        let sd = sd.max(1e-9);
        let half = 4.0 * sd;
        let (lo, hi) = (mean - half, mean + half);
        let bins = 40usize;
        let width = (hi - lo) / bins as f64;
        let mut counts = vec![0usize; bins];
        for &r in residuals_mm {
            let k = ((r - lo) / width).floor();
            if k >= 0.0 && (k as usize) < bins {
                counts[k as usize] += 1;
            }
        }
        let n = residuals_mm.len() as f64;
        let gauss = |x: f64| {
            n * width * (-(x - mean).powi(2) / (2.0 * sd * sd)).exp()
                / (sd * (2.0 * std::f64::consts::PI).sqrt())
        };
        let ymax = (counts.iter().copied().max().unwrap_or(1) as f64).max(gauss(mean)) * 1.15;
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("residual: measured - computed length (mm)")
            .y_desc("readings")
            .x_label_formatter(&|v| format!("{:.2}", v + 0.0))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT, 15))
            .draw()
            .map_err(err)?;
        let fill = BLUE.mix(0.45).filled();
        chart
            .draw_series(counts.iter().enumerate().map(|(k, &c)| {
                let x0 = lo + k as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], fill)
            }))
            .map_err(err)?
            .label(format!("residuals (n = {})", residuals_mm.len()))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], fill));
        let curve: Vec<(f64, f64)> = (0..=200)
            .map(|i| {
                let x = lo + (hi - lo) * i as f64 / 200.0;
                (x, gauss(x))
            })
            .collect();
        chart
            .draw_series(LineSeries::new(curve, RED.stroke_width(2)))
            .map_err(err)?
            .label(format!(
                "Gaussian: mean {:.4} mm, sd {sd:.4} mm",
                mean + 0.0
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

/// Fig. 3: residual (mm) against the longitude (deg) of the data point on its shell.
pub fn residual_vs_longitude(
    stem: &Path,
    longitude_deg: &[f64],
    residuals_mm: &[f64],
    title: &str,
) -> Result<Vec<PathBuf>> {
    draw_both(
        stem,
        &Scatter {
            longitude_deg,
            residuals_mm,
            title,
        },
    )
}

struct Scatter<'a> {
    longitude_deg: &'a [f64],
    residuals_mm: &'a [f64],
    title: &'a str,
}

impl Figure for Scatter<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let (_, sd) = mean_sd(self.residuals_mm);
        let ylim = self
            .residuals_mm
            .iter()
            .fold(4.0 * sd, |m, r| m.max(r.abs()))
            .max(1e-6)
            * 1.1;
        let (xlo, xhi) = self
            .longitude_deg
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let (xlo, xhi) = if xlo.is_finite() {
            (xlo - 5.0, xhi + 5.0)
        } else {
            (-180.0, 180.0)
        };
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(xlo..xhi, -ylim..ylim)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("longitude on the shell (deg)")
            .y_desc("residual (mm)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{:.2}", v + 0.0))
            .label_style((FONT, 15))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(
                self.longitude_deg
                    .iter()
                    .zip(self.residuals_mm)
                    .map(|(&x, &y)| Circle::new((x, y), 2, BLUE.mix(0.6).filled())),
            )
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                [(xlo, 0.0), (xhi, 0.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(err)?;
        Ok(())
    }
}

/// End-point position error (mm) per held-out pose, before and after calibration, log scale.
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
        let hi = all().fold(0.0f64, |m, &v| m.max(v)).max(lo * 10.0) * 2.0;
        let n = self.before_mm.len().max(self.after_mm.len()).max(1) as f64;
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..n, (lo..hi).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("held-out pose")
            .y_desc("end-point position error (mm)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT, 15))
            .draw()
            .map_err(err)?;
        for (values, color, label) in [
            (self.before_mm, RED, "before calibration (design model)"),
            (self.after_mm, BLUE, "after calibration"),
        ] {
            chart
                .draw_series(
                    values
                        .iter()
                        .enumerate()
                        .map(|(i, &v)| Circle::new((i as f64, v.max(lo)), 2, color.filled())),
                )
                .map_err(err)?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, color.filled()));
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 15))
            .position(SeriesLabelPosition::UpperRight)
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
