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

/// Plot area width; the legend sits in a strip to its right so that it never hides data.
const PLOT_W: u32 = 800;
const LEGEND_W: u32 = 380;
const HEIGHT: u32 = 480;

type Area<'b> = DrawingArea<SVGBackend<'b>, plotters::coord::Shift>;

fn err<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

/// Data bounds over all finite points, padded in y; unit bounds when there are none.
fn bounds<'p>(pts: impl Iterator<Item = &'p (f64, f64)>) -> (f64, f64, f64, f64) {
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
    (x0, x1, y0 - pad, y1 + pad)
}

/// Tick label with as many decimals as the axis span needs (no "1600.0").
fn tick(span: f64) -> impl Fn(&f64) -> String {
    let decimals = if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    };
    move |v: &f64| format!("{v:.decimals$}")
}

/// Draws `lines` into `area` with axes and a caption; returns nothing to label (the caller
/// draws the legend).
#[allow(clippy::too_many_arguments)]
fn draw_lines(
    area: &Area<'_>,
    caption: &str,
    caption_size: u32,
    x_label: &str,
    y_label: &str,
    lines: &[Line<'_>],
    bounds: (f64, f64, f64, f64),
    margin: u32,
) -> Result<(), String> {
    let (x0, x1, y0, y1) = bounds;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", caption_size))
        .margin(margin)
        .x_label_area_size(if x_label.is_empty() { 24 } else { 40 })
        .y_label_area_size(if y_label.is_empty() { 36 } else { 56 })
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    let (fx, fy) = (tick(x1 - x0), tick(y1 - y0));
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for (i, l) in lines.iter().enumerate() {
        if l.points.is_empty() {
            continue;
        }
        let style = colour(l, i).stroke_width(2);
        if l.dashed {
            chart
                .draw_series(DashedLineSeries::new(l.points.iter().copied(), 6, 4, style))
                .map_err(err)?;
        } else {
            chart
                .draw_series(LineSeries::new(l.points.iter().copied(), style))
                .map_err(err)?;
        }
    }
    Ok(())
}

fn colour(l: &Line<'_>, i: usize) -> RGBColor {
    COLOURS[l.colour.unwrap_or(i % 10) % COLOURS.len()]
}

/// A legend drawn in its own strip: a short sample of each line (dashed where the line is)
/// and its label.
fn legend(area: &Area<'_>, lines: &[Line<'_>]) -> Result<(), String> {
    let font = ("sans-serif", 13).into_font().color(&BLACK);
    let mut y = 40;
    for (i, l) in lines.iter().enumerate().filter(|(_, l)| !l.points.is_empty()) {
        let c = colour(l, i).stroke_width(2);
        if l.dashed {
            for k in 0..3 {
                area.draw(&PathElement::new(vec![(8 + 9 * k, y), (14 + 9 * k, y)], c))
                    .map_err(err)?;
            }
        } else {
            area.draw(&PathElement::new(vec![(8, y), (32, y)], c)).map_err(err)?;
        }
        area.draw(&Text::new(l.label.to_string(), (40, y - 7), font.clone()))
            .map_err(err)?;
        y += 20;
    }
    Ok(())
}

/// Renders a chart to an SVG string, legend to the right of the plot. Lines with no points
/// are skipped; an empty chart still renders (with unit axes).
pub fn line_chart(title: &str, x_label: &str, y_label: &str, lines: &[Line<'_>]) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (PLOT_W + LEGEND_W, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (plot, side) = root.split_horizontally(PLOT_W);
        let b = bounds(lines.iter().flat_map(|l| l.points.iter()));
        draw_lines(&plot, title, 20, x_label, y_label, lines, b, 12)?;
        legend(&side, lines)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Small multiples: one panel per line (3 columns), shared axes, each titled by its label;
/// for schedules that coincide, which one line chart would hide behind each other.
pub fn panels(title: &str, x_label: &str, y_label: &str, lines: &[Line<'_>]) -> Result<String, String> {
    let cols = 3usize.min(lines.len().max(1));
    let rows = lines.len().div_ceil(cols).max(1);
    let panel_h = 200u32;
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (PLOT_W + LEGEND_W, 40 + panel_h * rows as u32 + 20)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
        let (grid, foot) = root.split_vertically(panel_h * rows as u32);
        let b = bounds(lines.iter().flat_map(|l| l.points.iter()));
        for (i, (cell, l)) in grid.split_evenly((rows, cols)).iter().zip(lines).enumerate() {
            let one = [Line {
                label: l.label,
                points: l.points.clone(),
                dashed: l.dashed,
                colour: Some(l.colour.unwrap_or(i % 10)),
            }];
            draw_lines(cell, l.label, 14, "", "", &one, b, 6)?;
        }
        let font = ("sans-serif", 13).into_font().color(&BLACK);
        foot.draw(&Text::new(format!("x: {x_label}; y: {y_label}"), (12, 2), font))
            .map_err(err)?;
        root.present().map_err(err)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn line(label: &str, dashed: bool) -> Line<'_> {
        Line {
            label,
            points: vec![(0.0, 1.0), (900.0, 3.0), (1800.0, 2.0)],
            dashed,
            colour: None,
        }
    }

    /// The contents of the SVG's `<text>` elements.
    fn texts(svg: &str) -> Vec<String> {
        svg.split("<text")
            .skip(1)
            .filter_map(|t| {
                let body = &t[t.find('>')? + 1..];
                Some(body[..body.find("</text>")?].trim().to_string())
            })
            .collect()
    }

    #[test]
    fn legend_is_beside_the_plot_with_every_label_and_integer_ticks() {
        let lines = [line("solid one", false), line("dashed one", true)];
        let svg = line_chart("t", "time (s)", "T (°C)", &lines).unwrap();
        let t = texts(&svg);
        assert!(
            t.iter().any(|x| x == "solid one") && t.iter().any(|x| x == "dashed one"),
            "{t:?}"
        );
        assert!(svg.contains(&format!("width=\"{}\"", PLOT_W + LEGEND_W)));
        assert!(t.iter().any(|x| x == "1500" || x == "1600"), "integer ticks: {t:?}");
        assert!(
            !t.iter().any(|x| x == "1600.0" || x == "200.0"),
            "no decimals on a long axis: {t:?}"
        );
    }

    #[test]
    fn panels_draw_one_titled_panel_per_line() {
        let lines: Vec<Line> = ["A", "B", "C", "D"].iter().map(|l| line(l, false)).collect();
        let svg = panels("schedules", "time (s)", "kW", &lines).unwrap();
        let t = texts(&svg);
        for l in ["schedules", "A", "B", "C", "D"] {
            assert!(t.iter().any(|x| x == l), "title {l}: {t:?}");
        }
        // Two rows of three panels.
        assert!(svg.contains(&format!("height=\"{}\"", 40 + 200 * 2 + 20)));
    }
}
