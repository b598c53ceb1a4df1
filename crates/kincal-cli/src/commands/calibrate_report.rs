//! `kincal calibrate --report`: the report an engineer hands on, as one self-contained HTML
//! file (SVG figures inline), as Markdown with PNG and SVG figures beside it, or as a folder
//! holding both and the JSON. Every figure comes from the library's
//! [`CalibrationReport`] and [`HeldOut`]; this module only lays them out.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use kincal::solve::calibration::CalibrationReport;
use kincal::solve::diagnostics::{self, ResidualKind, RowResidual};
use kincal::solve::validate::HeldOut;
use kincal::{JointKind, Problem, io};

use crate::plots::{self, Figure, HistogramFigure, Panel, PanelGrid};

/// At most this many points are drawn per scatter (an even stride of the readings).
const MAX_SCATTER_POINTS: usize = 5000;

/// Where and how the report is written, from the `--report` path.
#[derive(Clone, Debug, PartialEq)]
pub enum ReportForm {
    /// `x.md`: Markdown, figures as `x_<name>.png` / `.svg` beside it.
    Markdown(PathBuf),
    /// `x.html`: one file, figures inline.
    Html(PathBuf),
    /// Any other path: a folder with `report.html`, `report.md`, the figures and `report.json`.
    Folder(PathBuf),
}

impl ReportForm {
    pub fn of(path: &Path) -> ReportForm {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
        {
            Some(e) if e == "md" || e == "markdown" => ReportForm::Markdown(path.into()),
            Some(e) if e == "html" || e == "htm" => ReportForm::Html(path.into()),
            _ => ReportForm::Folder(path.into()),
        }
    }
    /// The files the report will write, to check against the inputs before anything is written.
    pub fn main_file(&self) -> PathBuf {
        match self {
            ReportForm::Markdown(p) | ReportForm::Html(p) => p.clone(),
            ReportForm::Folder(d) => d.join("report.html"),
        }
    }
}

/// One report figure: a file-name stem, a caption, and what to draw.
struct Fig<'a> {
    name: &'static str,
    caption: String,
    figure: Drawn<'a>,
}

enum Drawn<'a> {
    Histogram(HistogramFigure<'a>),
    Grid(PanelGrid<'a>),
}

impl Figure for Drawn<'_> {
    fn draw<DB: plotters::prelude::DrawingBackend>(
        &self,
        root: &plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<()> {
        match self {
            Drawn::Histogram(f) => f.draw(root),
            Drawn::Grid(f) => f.draw(root),
        }
    }
    fn size(&self) -> (u32, u32) {
        match self {
            Drawn::Histogram(f) => f.size(),
            Drawn::Grid(f) => f.size(),
        }
    }
}

/// The data behind the figures, borrowed by them.
struct FigureData {
    kind: ResidualKind,
    /// The histograms' axis: what the residual is, in its unit.
    x_desc: String,
    histogram: diagnostics::Histogram,
    /// Per drawn row: reading number (1-based), residual, the joint readings.
    reading_no: Vec<f64>,
    values: Vec<f64>,
    joints: Vec<Vec<f64>>,
    joint_units: Vec<&'static str>,
    predicted_distance_mm: Vec<f64>,
    predicted_mm: Vec<f64>,
    held_out: Option<diagnostics::Histogram>,
    stride: usize,
}

/// The kind of residual with the most rows: the one the figures show.
fn main_kind(rows: &[RowResidual]) -> Option<ResidualKind> {
    let kinds = [
        ResidualKind::BallBar,
        ResidualKind::Position,
        ResidualKind::PosePosition,
        ResidualKind::PoseOrientation,
    ];
    kinds
        .into_iter()
        .map(|k| (k, rows.iter().filter(|r| r.kind == k).count()))
        .filter(|(_, n)| *n > 0)
        .max_by_key(|(_, n)| *n)
        .map(|(k, _)| k)
}

fn figure_data(
    problem: &Problem,
    report: &CalibrationReport,
    held_out_rows: Option<&[RowResidual]>,
) -> Option<FigureData> {
    let rows = diagnostics::row_residuals(problem, &report.summary.params);
    let kind = main_kind(&rows)?;
    let rows: Vec<RowResidual> = rows.into_iter().filter(|r| r.kind == kind).collect();
    let all: Vec<f64> = rows.iter().map(|r| r.value).collect();
    let histogram = diagnostics::histogram(&all, 40);
    let stride = rows.len().div_ceil(MAX_SCATTER_POINTS).max(1);
    let drawn: Vec<&RowResidual> = rows.iter().step_by(stride).collect();
    let nj = problem.model.n_readings();
    let joints = (0..nj)
        .map(|j| drawn.iter().map(|r| problem.data.q(r.reading)[j]).collect())
        .collect();
    let joint_units = problem
        .model
        .reading_joints()
        .map(|j| match j.kind {
            JointKind::Revolute => "deg",
            JointKind::Prismatic => "mm",
        })
        .collect();
    // The workspace's natural coordinate: how far the point is from the chucks that measured it.
    let chucks = &problem.fixture.chucks_mm;
    let centroid = chucks.iter().sum::<nalgebra::Vector3<f64>>() / chucks.len().max(1) as f64;
    let (predicted_distance_mm, predicted_mm) = report
        .predicted_accuracy
        .as_ref()
        .map(|p| {
            let s = p.points.len().div_ceil(MAX_SCATTER_POINTS).max(1);
            p.points
                .iter()
                .step_by(s)
                .map(|c| {
                    let w = nalgebra::Vector3::from(c.point_world_mm);
                    ((w - centroid).norm(), c.error_mm)
                })
                .unzip()
        })
        .unwrap_or_default();
    let held_out = held_out_rows.map(|r| {
        let v: Vec<f64> = r
            .iter()
            .filter(|r| r.kind == kind)
            .map(|r| r.value)
            .collect();
        diagnostics::histogram(&v, 40)
    });
    Some(FigureData {
        kind,
        x_desc: format!(
            "{} residual: measured - computed ({})",
            kind_words(kind),
            kind.unit()
        ),
        histogram,
        reading_no: drawn.iter().map(|r| r.reading as f64 + 1.0).collect(),
        values: drawn.iter().map(|r| r.value).collect(),
        joints,
        joint_units,
        predicted_distance_mm,
        predicted_mm,
        held_out,
        stride,
    })
}

fn kind_words(kind: ResidualKind) -> &'static str {
    match kind {
        ResidualKind::BallBar => "ball-bar length",
        ResidualKind::Position => "tracker position (per axis)",
        ResidualKind::PosePosition => "pose position (per axis)",
        ResidualKind::PoseOrientation => "pose orientation (per axis)",
        ResidualKind::Socket => "ball-in-socket position (per axis)",
        ResidualKind::Distance => "socket distance",
        ResidualKind::Prior => "prior",
    }
}

fn figures<'a>(d: &'a FigureData, model_joint_names: &[String]) -> Vec<Fig<'a>> {
    let unit = d.kind.unit();
    let what = kind_words(d.kind);
    let sampled = if d.stride > 1 {
        format!(" (every {}th residual drawn)", d.stride)
    } else {
        String::new()
    };
    let y_desc = format!("residual ({unit})");
    let mut out = vec![Fig {
        name: "residual_histogram",
        caption: format!(
            "Final {what} residuals (measured - computed) with the Gaussian of their mean and \
             standard deviation. The bins cover every residual ({}).",
            d.histogram.n
        ),
        figure: Drawn::Histogram(HistogramFigure {
            histogram: &d.histogram,
            title: "Final residuals",
            x_desc: &d.x_desc,
            unit,
        }),
    }];
    let panels = d
        .joints
        .iter()
        .enumerate()
        .map(|(j, xs)| Panel {
            xs,
            ys: &d.values,
            x_desc: format!("{} reading ({})", model_joint_names[j], d.joint_units[j]),
            y_desc: y_desc.clone(),
            caption: model_joint_names[j].clone(),
            signed: true,
        })
        .collect();
    out.push(Fig {
        name: "residual_vs_joints",
        caption: format!(
            "Final residuals against each joint's reading{sampled}. A trend or a step with one \
             joint points at a parameter the model lacks on it (backlash, a cyclic error)."
        ),
        figure: Drawn::Grid(PanelGrid {
            title: "Residuals against each joint",
            columns: 3,
            panels,
        }),
    });
    out.push(Fig {
        name: "residual_vs_order",
        caption: format!(
            "Final residuals in the order the readings were taken{sampled}. A drift (warm-up, \
             temperature) or a jump (a bar reset, a loose chuck) shows here."
        ),
        figure: Drawn::Grid(PanelGrid {
            title: "Residuals in reading order",
            columns: 1,
            panels: vec![Panel {
                xs: &d.reading_no,
                ys: &d.values,
                x_desc: "reading (row of the data, from 1)".into(),
                y_desc,
                caption: String::new(),
                signed: true,
            }],
        }),
    });
    if !d.predicted_mm.is_empty() {
        out.push(Fig {
            name: "predicted_accuracy",
            caption: "Predicted 1-sigma end-point position error at each reading's configuration \
                      (the parameter covariance propagated to the point measured), against the \
                      point's distance from the chucks. It holds the noise model's independent \
                      noise only; systematic errors (backlash, compliance) add to it."
                .into(),
            figure: Drawn::Grid(PanelGrid {
                title: "Predicted end-point accuracy over the data's workspace",
                columns: 1,
                panels: vec![Panel {
                    xs: &d.predicted_distance_mm,
                    ys: &d.predicted_mm,
                    x_desc: "distance of the measured point from the chucks' centroid (mm)".into(),
                    y_desc: "predicted 1-sigma position error (mm)".into(),
                    caption: String::new(),
                    signed: false,
                }],
            }),
        });
    }
    if let Some(h) = &d.held_out {
        out.push(Fig {
            name: "validation_histogram",
            caption: format!(
                "Held-out {what} residuals with the calibrated model (not fitted to them; {} \
                 residuals, all in the bins).",
                h.n
            ),
            figure: Drawn::Histogram(HistogramFigure {
                histogram: h,
                title: "Validation: held-out residuals",
                x_desc: &d.x_desc,
                unit,
            }),
        });
    }
    out
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// What the report holds besides the figures: titled text sections and the verdict line.
pub struct ReportText<'a> {
    pub title: String,
    pub verdict: String,
    pub usable: bool,
    pub sections: &'a [(String, String)],
}

fn html(text: &ReportText, figs: &[(String, String)]) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>{t}</title>\n<style>body{{font-family:sans-serif;max-width:72em;margin:2em auto;\
         padding:0 1em}} pre{{background:#f6f6f6;padding:.6em;overflow-x:auto}} \
         .verdict{{padding:.6em;font-weight:bold;border:2px solid}} .ok{{border-color:#2a2}} \
         .bad{{border-color:#c22}} figure{{margin:1em 0}} svg{{max-width:100%;height:auto}}\
         </style></head><body>\n<h1>{t}</h1>\n<p class=\"verdict {c}\">{v}</p>\n",
        t = html_escape(&text.title),
        c = if text.usable { "ok" } else { "bad" },
        v = html_escape(&text.verdict)
    );
    for (title, body) in text.sections {
        let _ = write!(
            s,
            "<h2>{}</h2>\n<pre>{}</pre>\n",
            html_escape(title),
            html_escape(body)
        );
    }
    if !figs.is_empty() {
        s.push_str("<h2>Figures</h2>\n");
    }
    for (caption, svg) in figs {
        // The SVG document's XML declaration is not allowed inside HTML.
        let body = svg.find("<svg").map_or(svg.as_str(), |i| &svg[i..]);
        let _ = writeln!(
            s,
            "<figure>{body}<figcaption>{}</figcaption></figure>",
            html_escape(caption)
        );
    }
    s.push_str("</body></html>\n");
    s
}

fn markdown(text: &ReportText, figs: &[(String, String)]) -> String {
    let mut s = format!("# {}\n\n**{}**\n\n", text.title, text.verdict);
    for (title, body) in text.sections {
        let _ = write!(s, "## {title}\n\n```text\n{body}```\n\n");
    }
    if !figs.is_empty() {
        s.push_str("## Figures\n\n");
    }
    for (caption, file) in figs {
        let _ = write!(s, "![{caption}]({file})\n\n{caption}\n\n");
    }
    s
}

/// Writes the report in `form`; returns the files written.
pub fn write_report(
    form: &ReportForm,
    problem: &Problem,
    report: &CalibrationReport,
    text: &ReportText,
    held_out: Option<(&Problem, &HeldOut)>,
    json: &str,
) -> Result<Vec<PathBuf>> {
    let held_rows = held_out.map(|(p, _)| diagnostics::row_residuals(p, &report.summary.params));
    let data = figure_data(problem, report, held_rows.as_deref());
    let names: Vec<String> = problem
        .model
        .reading_joints()
        .map(|j| j.name.clone())
        .collect();
    let figs = data
        .as_ref()
        .map(|d| figures(d, &names))
        .unwrap_or_default();
    let mut files = Vec::new();
    let svgs = || -> Result<Vec<(String, String)>> {
        figs.iter()
            .map(|f| Ok((f.caption.clone(), plots::svg_string(&f.figure)?)))
            .collect()
    };
    // Markdown figures: `<prefix><name>.png` and `.svg`, linked by file name.
    let mut md_figures = |dir: &Path, prefix: &str| -> Result<Vec<(String, String)>> {
        let mut linked = Vec::new();
        for f in &figs {
            let stem = dir.join(format!("{prefix}{}", f.name));
            files.extend(plots::draw_both(&stem, &f.figure)?);
            linked.push((f.caption.clone(), format!("{prefix}{}.png", f.name)));
        }
        Ok(linked)
    };
    let mut written = Vec::new();
    match form {
        ReportForm::Html(p) => {
            io::write_atomic(p, html(text, &svgs()?).as_bytes())?;
            written.push(p.clone());
        }
        ReportForm::Markdown(p) => {
            let dir = p.parent().filter(|d| !d.as_os_str().is_empty());
            let dir = dir.unwrap_or(Path::new("."));
            let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("report");
            let linked = md_figures(dir, &format!("{stem}_"))?;
            io::write_atomic(p, markdown(text, &linked).as_bytes())?;
            written.push(p.clone());
        }
        ReportForm::Folder(d) => {
            if d.is_file() {
                bail!(
                    "--report {}: a file; give a folder, x.md or x.html",
                    d.display()
                );
            }
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            let linked = md_figures(d, "")?;
            io::write_atomic(&d.join("report.md"), markdown(text, &linked).as_bytes())?;
            io::write_atomic(&d.join("report.html"), html(text, &svgs()?).as_bytes())?;
            io::write_atomic(&d.join("report.json"), json.as_bytes())?;
            written.extend(["report.html", "report.md", "report.json"].map(|f| d.join(f)));
        }
    }
    written.extend(files);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_path_says_the_form() {
        assert_eq!(
            ReportForm::of(Path::new("a/r.md")),
            ReportForm::Markdown("a/r.md".into())
        );
        assert_eq!(
            ReportForm::of(Path::new("r.HTML")),
            ReportForm::Html("r.HTML".into())
        );
        assert_eq!(
            ReportForm::of(Path::new("out/rep")),
            ReportForm::Folder("out/rep".into())
        );
    }

    #[test]
    fn html_escapes_text_and_inlines_svg_without_its_xml_declaration() {
        let sections = vec![("A <b>".to_string(), "x < y & z\n".to_string())];
        let text = ReportText {
            title: "T".into(),
            verdict: "USABLE".into(),
            usable: true,
            sections: &sections,
        };
        let figs = vec![(
            "cap".to_string(),
            "<?xml version=\"1.0\"?>\n<svg width=\"1\"></svg>".to_string(),
        )];
        let h = html(&text, &figs);
        assert!(h.contains("x &lt; y &amp; z") && h.contains("A &lt;b&gt;"));
        assert!(h.contains("<figure><svg width=\"1\"></svg>") && !h.contains("<?xml"));
    }
}
