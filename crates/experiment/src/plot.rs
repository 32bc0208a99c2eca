//! SVG line charts with `plotters` (SVG back end only; text is emitted as SVG `<text>`, so no
//! system fonts are needed).

use plotters::prelude::*;

/// One line: legend label and (x, y) points.
pub struct Line<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Dashed instead of solid.
    pub dashed: bool,
    /// Palette index; `None` uses the line's position.
    pub colour: Option<usize>,
}

/// Palette; the last two (black, grey) are meant for reference lines such as baselines.
pub const COLOURS: [RGBColor; 12] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
    RGBColor(0, 0, 0),
    RGBColor(90, 90, 90),
];

/// Renders a chart to an SVG string. Lines with no points are skipped; an empty chart still
/// renders (with unit axes).
pub fn line_chart(title: &str, x_label: &str, y_label: &str, lines: &[Line<'_>]) -> Result<String, String> {
    let mut svg = String::new();
    {
        let pts = lines.iter().flat_map(|l| l.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in pts.filter(|p| p.0.is_finite() && p.1.is_finite()) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 - x0 < 1e-12 {
            x1 = x0 + 1.0;
        }
        let pad = ((y1 - y0) * 0.05).max(0.5);
        let (y0, y1) = (y0 - pad, y1 + pad);

        let root = SVGBackend::with_string(&mut svg, (800, 480)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
        for (i, l) in lines.iter().enumerate() {
            if l.points.is_empty() {
                continue;
            }
            let c = COLOURS[l.colour.unwrap_or(i % 10) % COLOURS.len()];
            let style = c.stroke_width(2);
            let series = if l.dashed {
                chart.draw_series(DashedLineSeries::new(l.points.iter().copied(), 6, 4, style))
            } else {
                chart.draw_series(LineSeries::new(l.points.iter().copied(), style))
            };
            series
                .map_err(e)?
                .label(l.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok(svg)
}

/// Step-function points of a piecewise-constant schedule `(start, value)` ending at `t_end`.
pub fn steps(schedule: &[(f64, f64)], t_end: f64) -> Vec<(f64, f64)> {
    let mut pts = Vec::new();
    for (i, &(t, v)) in schedule.iter().enumerate() {
        let next = schedule.get(i + 1).map_or(t_end, |n| n.0);
        pts.push((t, v));
        pts.push((next, v));
    }
    pts
}
