//! Line charts with 95% CI bands, and x–y charts of points with 95% CI error bars in both
//! coordinates, as PNG and SVG (plotters).
//!
//! Text needs a TrueType font: plotters' `ab_glyph` renderer gets one at run time from
//! `$MCQR_FONT` or a few standard paths (DejaVu, Liberation, FreeFont; on Debian/Ubuntu
//! `apt-get install fonts-dejavu-core`). Without one the figures are still written, with
//! their curves, bands and frame but no text, and a warning says so.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::coord::cartesian::Cartesian2d;
use plotters::coord::types::RangedCoordf64;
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

/// One point of an x–y chart: both coordinates with their spread, and a text label.
#[derive(Debug, Clone)]
pub struct XyPoint {
    /// x mean and CI.
    pub x: Summary,
    /// y mean and CI.
    pub y: Summary,
    /// Drawn next to the point (e.g. `λ=100`).
    pub label: String,
}

/// A line through labelled points in their given order (e.g. increasing λ), with error
/// bars for the 95% CI of each coordinate.
#[derive(Debug, Clone)]
pub struct XySeries {
    /// Legend name.
    pub name: String,
    /// Points, joined in this order.
    pub points: Vec<XyPoint>,
    /// Dashed line ("without MAML").
    pub dashed: bool,
}

impl XySeries {
    /// An empty series.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.into(),
            points: Vec::new(),
            dashed: false,
        }
    }

    /// Appends a point (skipped when either mean is not finite, e.g. the power of a
    /// policy that never transmitted).
    pub fn push(&mut self, x: Summary, y: Summary, label: &str) {
        if x.mean.is_finite() && y.mean.is_finite() {
            self.points.push(XyPoint {
                x,
                y,
                label: label.into(),
            });
        }
    }
}

/// What a figure shows.
enum Plot<'a> {
    /// Curves with CI bands over a shared x axis.
    Lines { series: &'a [Series], points: bool },
    /// Labelled points with error bars in x and y.
    Xy { series: &'a [XySeries] },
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
pub(crate) fn font_available() -> bool {
    static FONT: OnceLock<bool> = OnceLock::new();
    *FONT.get_or_init(|| {
        let from_env = std::env::var_os("MCQR_FONT").map(PathBuf::from);
        if from_env.as_deref() == Some(Path::new("none")) {
            return false;
        }
        for p in from_env.clone().into_iter().chain(FONT_PATHS.iter().map(PathBuf::from)) {
            if let Some(bytes) = font_bytes(&p, from_env.as_ref() == Some(&p)) {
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

/// The bytes of the font file `p`, through the bounded reader (only a regular file of at
/// most [`crate::io::MAX_FONT_BYTES`]: a FIFO or a device must not hang the report). A
/// refused or unreadable `MCQR_FONT` file is said; the system fonts are tried next.
fn font_bytes(p: &Path, from_env: bool) -> Option<Vec<u8>> {
    match crate::io::read_bytes(p, "font file", crate::io::MAX_FONT_BYTES) {
        Ok(bytes) => Some(bytes),
        Err(e) => {
            if from_env {
                eprintln!(
                    "warning: MCQR_FONT={}: {e:#}; trying the system fonts",
                    p.display()
                );
            }
            None
        }
    }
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

fn range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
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

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    plot: &Plot,
    text: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let ((x0, x1), (y0, y1)) = match plot {
        Plot::Lines { series, .. } => (
            range(series.iter().flat_map(|s| s.xs.iter().copied())),
            range(
                series
                    .iter()
                    .flat_map(|s| s.lo.iter().chain(&s.hi).copied()),
            ),
        ),
        Plot::Xy { series } => {
            let pts = || series.iter().flat_map(|s| s.points.iter());
            (
                range(pts().flat_map(|p| [p.x.lo(), p.x.hi()])),
                range(pts().flat_map(|p| [p.y.lo(), p.y.hi()])),
            )
        }
    };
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
    match plot {
        Plot::Lines { series, points } => {
            draw_lines(&mut chart, series, *points, text).map_err(e)?
        }
        Plot::Xy { series } => draw_xy(&mut chart, series, text).map_err(e)?,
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

/// A solid or dashed line through `pts`, with a legend entry when `label` is given.
fn draw_path<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    pts: &[(f64, f64)],
    c: RGBColor,
    dashed: bool,
    label: Option<&str>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let style = c.stroke_width(2);
    let anno = if dashed {
        chart.draw_series(DashedLineSeries::new(pts.to_vec(), 6, 4, style))?
    } else {
        chart.draw_series(LineSeries::new(pts.to_vec(), style))?
    };
    if let Some(name) = label {
        anno.label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    Ok(())
}

fn draw_lines<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    series: &[Series],
    points: bool,
    text: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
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
            chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.15))))?;
        }
        let pts: Vec<(f64, f64)> = s.xs.iter().copied().zip(s.mean.iter().copied()).collect();
        let label = text.then_some(s.name.as_str());
        if s.line {
            draw_path(chart, &pts, c, s.dashed, label)?;
        } else {
            let anno = chart.draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled())))?;
            if let Some(name) = label {
                anno.label(name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            }
        }
        if points || s.xs.len() == 1 {
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
        }
    }
    Ok(())
}

fn draw_xy<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    series: &[XySeries],
    text: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for (k, s) in series.iter().enumerate() {
        let c = COLORS[k % COLORS.len()];
        if s.points.is_empty() {
            continue;
        }
        let pts: Vec<(f64, f64)> = s.points.iter().map(|p| (p.x.mean, p.y.mean)).collect();
        draw_path(chart, &pts, c, s.dashed, text.then_some(s.name.as_str()))?;
        // Error bars: the CI of each coordinate, with 4-pixel caps (none without a CI).
        let thin = c.mix(0.8).stroke_width(1);
        for p in &s.points {
            let (x, y) = (p.x.mean, p.y.mean);
            if p.x.hi() > p.x.lo() {
                let (l, h) = (p.x.lo(), p.x.hi());
                chart.draw_series([PathElement::new(vec![(l, y), (h, y)], thin)])?;
                for end in [l, h] {
                    chart
                        .draw_series([EmptyElement::at((end, y))
                            + PathElement::new(vec![(0, -4), (0, 4)], thin)])?;
                }
            }
            if p.y.hi() > p.y.lo() {
                let (l, h) = (p.y.lo(), p.y.hi());
                chart.draw_series([PathElement::new(vec![(x, l), (x, h)], thin)])?;
                for end in [l, h] {
                    chart
                        .draw_series([EmptyElement::at((x, end))
                            + PathElement::new(vec![(-4, 0), (4, 0)], thin)])?;
                }
            }
        }
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
        if text {
            // Points at the same place share one label ("λ=100, λ=1000"), so none hides
            // another.
            for (k, p) in s.points.iter().enumerate() {
                let at = |q: &XyPoint| q.x.mean == p.x.mean && q.y.mean == p.y.mean;
                if s.points[..k].iter().any(at) {
                    continue;
                }
                let label: Vec<&str> = s.points[k..]
                    .iter()
                    .filter(|q| at(q))
                    .map(|q| q.label.as_str())
                    .collect();
                chart.draw_series([EmptyElement::at((p.x.mean, p.y.mean))
                    + Text::new(
                        label.join(", "),
                        (7, -18),
                        ("sans-serif", 13).into_font().color(&c),
                    )])?;
            }
        }
    }
    Ok(())
}

/// `rgb` (8-bit RGB, row by row) encoded as a PNG file.
pub(crate) fn png_bytes(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(out)
}

/// Writes `stem.png` (1000×650) and `stem.svg` of a line chart (curves with CI bands;
/// `points` marks every point), each drawn in memory and written atomically. Returns the
/// two paths.
pub fn line_chart(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    points: bool,
) -> Result<Vec<PathBuf>> {
    write_figure(stem, title, xlabel, ylabel, &Plot::Lines { series, points })
}

/// Writes `stem.png` and `stem.svg` of an x–y chart: per series a line through its
/// labelled points in order, with 95% CI error bars in both coordinates.
pub fn xy_chart(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[XySeries],
) -> Result<Vec<PathBuf>> {
    write_figure(stem, title, xlabel, ylabel, &Plot::Xy { series })
}

fn write_figure(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    plot: &Plot,
) -> Result<Vec<PathBuf>> {
    let text = font_available();
    let size = (1000, 650);
    let mut written = Vec::new();
    for ext in ["png", "svg"] {
        let path = stem.with_extension(ext);
        let failed = |err: String| anyhow::anyhow!("drawing {}: {err}", path.display());
        let bytes = if ext == "png" {
            let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
            let area = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
            draw(area, title, xlabel, ylabel, plot, text).map_err(|e| failed(e.to_string()))?;
            png_bytes(&rgb, size).map_err(|e| failed(e.to_string()))?
        } else {
            let mut svg = String::new();
            let area = SVGBackend::with_string(&mut svg, size).into_drawing_area();
            draw(area, title, xlabel, ylabel, plot, text).map_err(|e| failed(e.to_string()))?;
            svg.into_bytes()
        };
        crate::io::write_atomic(&path, &bytes)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(mean: f64, ci95: f64) -> Summary {
        Summary {
            n: 2,
            mean,
            ci95,
            ..Summary::empty()
        }
    }

    #[test]
    fn xy_chart_writes_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = XySeries::new("with MAML");
        a.push(summary(3.0, 0.2), summary(7.0, 0.5), "λ=100");
        a.push(summary(3.4, f64::NAN), summary(5.0, 0.3), "λ=1000");
        // A point whose power is undefined is left out, not drawn at NaN.
        a.push(summary(3.5, 0.1), summary(f64::NAN, f64::NAN), "λ=2000");
        assert_eq!(a.points.len(), 2);
        let mut b = XySeries::new("without MAML");
        b.dashed = true;
        b.push(summary(3.1, 0.1), summary(6.5, 0.2), "λ=100");
        let files = xy_chart(
            &dir.path().join("xy"),
            "t",
            "x",
            "y",
            &[a, b, XySeries::new("empty")],
        )
        .unwrap();
        assert_eq!(files.len(), 2);
        let png = std::fs::read(&files[0]).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(svg.contains("<svg"));
    }
}
