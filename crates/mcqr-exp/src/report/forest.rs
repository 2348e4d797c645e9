//! The forest plot that opens a report: every comparison of every claim as its estimate
//! and 95% interval in units of its δ (so all metrics share one axis), the ±δ band of
//! practical equivalence shaded, the paper's value marked, and the interval coloured by
//! its direction.

use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::claims::{Claim, MIN_SEEDS, comparison_label};
use super::plot::{font_available, png_bytes};
use crate::stats::Verdict;

/// One row of the plot, in units of δ.
struct Row {
    label: String,
    mean: f64,
    lo: f64,
    hi: f64,
    paper: Option<(f64, bool)>,
    verdict: Verdict,
    interval: bool,
}

fn rows(claims: &[Claim]) -> Vec<Row> {
    let mut v = Vec::new();
    for c in claims {
        for p in &c.parts {
            let d = p.delta;
            if !(d.is_finite() && d > 0.0 && p.diff.mean.is_finite()) {
                continue;
            }
            let interval = !p.needs_seeds && p.diff.ci95.is_finite();
            let (lo, hi) = if interval {
                (p.diff.lo() / d, p.diff.hi() / d)
            } else {
                (p.diff.mean / d, p.diff.mean / d)
            };
            v.push(Row {
                label: format!(
                    "{}: {}{}",
                    c.id,
                    comparison_label(p),
                    if p.needs_seeds {
                        format!(" [needs ≥ {MIN_SEEDS} seeds]")
                    } else {
                        String::new()
                    }
                ),
                mean: p.diff.mean / d,
                lo,
                hi,
                paper: p.paper.as_ref().map(|x| (x.value / d, x.at_most)),
                verdict: p.verdict,
                interval,
            });
        }
    }
    v
}

fn colour(v: Verdict) -> RGBColor {
    match v {
        Verdict::Supported => RGBColor(0, 128, 60),
        Verdict::Contradicted => RGBColor(200, 30, 30),
        Verdict::Inconclusive => RGBColor(60, 90, 170),
    }
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    rows: &[Row],
    text: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let n = rows.len().max(1);
    let (x0, x1) = x_range(rows);
    let (y0, y1) = (-0.5, n as f64 - 0.5);
    let mut b = ChartBuilder::on(&root);
    b.margin(12);
    if text {
        b.caption(
            "Each comparison a − b in units of its δ: 95% interval, paper's value (red), ±δ shaded",
            ("sans-serif", 18),
        )
        .x_label_area_size(40)
        .y_label_area_size(700);
    }
    let mut chart = b.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?;
    // Row i is drawn at y = n − 1 − i: the first comparison on top.
    let y_of = |i: usize| (n - 1 - i) as f64;
    if text {
        let label = |y: &f64| {
            let k = y.round();
            if (y - k).abs() > 1e-6 || k < 0.0 || k as usize >= n {
                return String::new();
            }
            rows.get(n - 1 - k as usize)
                .map_or(String::new(), |r| r.label.clone())
        };
        chart
            .configure_mesh()
            .y_labels(n)
            .y_label_formatter(&label)
            .x_desc("(a − b) / δ")
            .label_style(("sans-serif", 12))
            .light_line_style(WHITE)
            .draw()
            .map_err(e)?;
    } else {
        let frame = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)];
        chart
            .draw_series(std::iter::once(PathElement::new(frame, BLACK)))
            .map_err(e)?;
    }
    // The ±δ band and the zero line.
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(-1.0, y0), (1.0, y1)],
            RGBColor(225, 225, 225).filled(),
        )))
        .map_err(e)?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            [(0.0, y0), (0.0, y1)],
            BLACK.stroke_width(1),
        )))
        .map_err(e)?;
    for (i, r) in rows.iter().enumerate() {
        draw_row(&mut chart, r, y_of(i), 0.03 * (x1 - x0))?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// The x range of the plot: every interval and paper's value, and ±1.5 δ, padded by 4%.
fn x_range(rows: &[Row]) -> (f64, f64) {
    let vals = rows
        .iter()
        .flat_map(|r| [r.lo, r.hi].into_iter().chain(r.paper.map(|p| p.0)))
        .chain([-1.5, 1.5])
        .filter(|x| x.is_finite());
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals {
        x0 = x0.min(v);
        x1 = x1.max(v);
    }
    let pad = 0.04 * (x1 - x0);
    let (x0, x1) = (x0 - pad, x1 + pad);
    (x0, x1)
}

/// One comparison at height `y`: its interval and estimate (hollow without an interval),
/// and the paper's value as a red cross (with an arrow of length `arrow` for a bound).
fn draw_row<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    r: &Row,
    y: f64,
    arrow: f64,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let c = colour(r.verdict);
    if r.interval {
        chart
            .draw_series(std::iter::once(PathElement::new(
                [(r.lo, y), (r.hi, y)],
                c.stroke_width(3),
            )))
            .map_err(e)?;
        chart
            .draw_series(std::iter::once(Circle::new((r.mean, y), 4, c.filled())))
            .map_err(e)?;
    } else {
        // No interval (fewer than 3 seeds): the estimate alone, hollow.
        chart
            .draw_series(std::iter::once(Circle::new(
                (r.mean, y),
                4,
                c.stroke_width(2),
            )))
            .map_err(e)?;
    }
    if let Some((v, at_most)) = r.paper {
        let red = RGBColor(220, 0, 0);
        chart
            .draw_series(std::iter::once(Cross::new((v, y), 6, red.stroke_width(2))))
            .map_err(e)?;
        if at_most {
            // A bound (a − b ≤ v): an arrow to the left.
            chart
                .draw_series(std::iter::once(PathElement::new(
                    [(v, y), (v - arrow, y)],
                    red.stroke_width(2),
                )))
                .map_err(e)?;
        }
    }
    Ok(())
}

/// Writes `figures/forest.png` and `figures/forest.svg` of `claims` under `out`; returns
/// the paths (none when no comparison has a δ).
pub fn write(out: &Path, claims: &[Claim]) -> Result<Vec<PathBuf>> {
    let rows = rows(claims);
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let figs = out.join("figures");
    std::fs::create_dir_all(&figs)?;
    let text = font_available();
    let size = (1800u32, 90 + 22 * rows.len() as u32);
    let mut written = Vec::new();
    for ext in ["png", "svg"] {
        let path = figs.join(format!("forest.{ext}"));
        let failed = |err: String| anyhow::anyhow!("drawing {}: {err}", path.display());
        let bytes = if ext == "png" {
            let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
            let area = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
            draw(area, &rows, text).map_err(failed)?;
            png_bytes(&rgb, size).map_err(|e| failed(e.to_string()))?
        } else {
            let mut svg = String::new();
            let area = SVGBackend::with_string(&mut svg, size).into_drawing_area();
            draw(area, &rows, text).map_err(failed)?;
            svg.into_bytes()
        };
        crate::io::write_atomic(&path, &bytes)?;
        written.push(path);
    }
    Ok(written)
}

/// The report's opening table: every claim × its three answers (and its direction under
/// the other rules).
pub fn claims_table(claims: &[Claim]) -> String {
    let mut s = String::from(
        "| # | Claim | Direction | The paper's size | Equivalence at δ | Direction under the other rules |\n|---:|---|---|---|---|---|\n",
    );
    for (k, c) in claims.iter().enumerate() {
        let others: Vec<String> = c
            .sensitivity
            .iter()
            .map(|x| format!("{}: {}", x.rule.name(), x.verdict))
            .collect();
        s.push_str(&format!(
            "| {} | `{}` | {} | {} | {} | {} |\n",
            k + 1,
            c.id,
            c.direction_words(),
            c.size.words(c.size_excluded),
            c.equivalence.words(c.equivalent_parts),
            others.join("; ")
        ));
    }
    s
}
