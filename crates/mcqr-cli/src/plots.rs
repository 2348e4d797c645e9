//! Line charts with 95% CI bands, as PNG and SVG (plotters).
//!
//! Text needs a TrueType font: plotters' `ab_glyph` renderer gets one at run time from
//! `$MCQR_FONT` or a few standard paths (DejaVu, Liberation, FreeFont; on Debian/Ubuntu
//! `apt-get install fonts-dejavu-core`). Without one the figures are still written, with
//! their curves, bands and frame but no text, and a warning says so.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::stats::Summary;

/// One curve: x values, means and CI bounds.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// x values.
    pub xs: Vec<f64>,
    /// Means.
    pub mean: Vec<f64>,
    /// CI lower bounds (= mean without a CI).
    pub lo: Vec<f64>,
    /// CI upper bounds.
    pub hi: Vec<f64>,
    /// Dashed line without a band (baselines, "without MAML").
    pub dashed: bool,
    /// Join the points with a line (false: a scatter of points).
    pub line: bool,
}

impl Series {
    /// An empty series.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.into(),
            xs: Vec::new(),
            mean: Vec::new(),
            lo: Vec::new(),
            hi: Vec::new(),
            dashed: false,
            line: true,
        }
    }

    /// Appends a point (skipped when its mean is not finite).
    pub fn push(&mut self, x: f64, s: Summary) {
        if !s.mean.is_finite() {
            return;
        }
        self.xs.push(x);
        self.mean.push(s.mean);
        self.lo.push(s.lo());
        self.hi.push(s.hi());
    }
}

const FONT_PATHS: [&str; 6] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Registers a font once; false when none was found.
fn font_available() -> bool {
    static FONT: OnceLock<bool> = OnceLock::new();
    *FONT.get_or_init(|| {
        let from_env = std::env::var_os("MCQR_FONT").map(PathBuf::from);
        if from_env.as_deref() == Some(Path::new("none")) {
            return false;
        }
        for p in from_env.into_iter().chain(FONT_PATHS.iter().map(PathBuf::from)) {
            if let Ok(bytes) = std::fs::read(&p) {
                // plotters keeps fonts for the whole process (it wants &'static bytes).
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        eprintln!(
            "warning: no TrueType font found (set MCQR_FONT=path.ttf or install fonts-dejavu-core); figures are drawn without text"
        );
        false
    })
}

const COLORS: [RGBColor; 12] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 0),
    RGBColor(90, 90, 200),
];

fn range(series: &[Series], f: impl Fn(&Series) -> Vec<f64>) -> (f64, f64) {
    let v: Vec<f64> = series
        .iter()
        .flat_map(f)
        .filter(|x| x.is_finite())
        .collect();
    let (mut a, mut b) = (
        v.iter().copied().fold(f64::INFINITY, f64::min),
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    if !a.is_finite() {
        (a, b) = (0.0, 1.0);
    }
    if b - a < 1e-9 {
        a -= 0.5;
        b += 0.5;
    }
    let pad = 0.05 * (b - a);
    (a - pad, b + pad)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    points: bool,
    text: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (x0, x1) = range(series, |s| s.xs.clone());
    let (y0, y1) = range(series, |s| s.lo.iter().chain(&s.hi).copied().collect());
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(title, ("sans-serif", 22))
            .x_label_area_size(45)
            .y_label_area_size(70);
    }
    let mut chart = b.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?;
    if text {
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .label_style(("sans-serif", 14))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
    } else {
        let frame = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)];
        chart
            .draw_series(std::iter::once(PathElement::new(frame, BLACK)))
            .map_err(e)?;
    }
    for (k, s) in series.iter().enumerate() {
        let c = COLORS[k % COLORS.len()];
        if s.xs.is_empty() {
            continue;
        }
        let has_band = !s.dashed && s.lo.iter().zip(&s.hi).any(|(l, h)| h > l);
        if has_band {
            let mut poly: Vec<(f64, f64)> =
                s.xs.iter().copied().zip(s.hi.iter().copied()).collect();
            poly.extend(s.xs.iter().copied().zip(s.lo.iter().copied()).rev());
            chart
                .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.15))))
                .map_err(e)?;
        }
        let pts: Vec<(f64, f64)> = s.xs.iter().copied().zip(s.mean.iter().copied()).collect();
        let style = c.stroke_width(2);
        let anno = if !s.line {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled())))
                .map_err(e)?
        } else if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(pts.clone(), 6, 4, style))
                .map_err(e)?
        } else {
            chart
                .draw_series(LineSeries::new(pts.clone(), style))
                .map_err(e)?
        };
        if text {
            anno.label(s.name.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
            });
        }
        if points || s.xs.len() == 1 {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(e)?;
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

fn tmp_of(path: &Path, ext: &str) -> PathBuf {
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!(".{stem}.tmp-{}.{ext}", std::process::id()))
}

/// Writes `stem.png` (1000×650) and `stem.svg`, each through a temporary file and a
/// rename. Returns the two paths.
pub fn line_chart(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    points: bool,
) -> Result<Vec<PathBuf>> {
    let text = font_available();
    let size = (1000, 650);
    let mut written = Vec::new();
    for ext in ["png", "svg"] {
        let path = stem.with_extension(ext);
        let tmp = tmp_of(&path, ext);
        let res = if ext == "png" {
            draw(
                BitMapBackend::new(&tmp, size).into_drawing_area(),
                title,
                xlabel,
                ylabel,
                series,
                points,
                text,
            )
        } else {
            draw(
                SVGBackend::new(&tmp, size).into_drawing_area(),
                title,
                xlabel,
                ylabel,
                series,
                points,
                text,
            )
        };
        if let Err(err) = res {
            let _ = std::fs::remove_file(&tmp);
            anyhow::bail!("drawing {}: {err}", path.display());
        }
        std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}
