//! SVG line charts with `plotters` (SVG back end only; text is emitted as SVG `<text>`, so no
//! system fonts are needed).

use plotters::prelude::*;

/// One line: legend label and (x, y) points.
#[derive(Clone)]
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

/// Canvas of a line chart; the legend goes inside the plot, in the corner with least data.
const WIDTH: u32 = 960;
const HEIGHT: u32 = 540;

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
    // A value that rounds to zero is written as 0, so no tick reads "-0.0".
    move |v: &f64| {
        format!(
            "{:.decimals$}",
            if v.abs() < 0.5 * 10f64.powi(-(decimals as i32)) {
                0.0
            } else {
                *v
            }
        )
    }
}

/// Lines whose points coincide (to 1e-9 of the data's span) are drawn once, their labels
/// joined with " = ", so the legend never lists a line hidden behind another. Returns the
/// label and the index of the line drawn, in order.
fn merge_identical(lines: &[Line<'_>]) -> Vec<(String, usize)> {
    let (_, _, y0, y1) = bounds(lines.iter().flat_map(|l| l.points.iter()));
    let tol = 1e-9 * (y1 - y0).abs().max(1.0);
    let same = |a: &[(f64, f64)], b: &[(f64, f64)]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(p, q)| (p.0 - q.0).abs() <= 1e-9 * p.0.abs().max(1.0) && (p.1 - q.1).abs() <= tol)
    };
    let mut out: Vec<(String, usize)> = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        if l.points.is_empty() {
            continue;
        }
        let twin = out
            .iter_mut()
            .find(|(_, j)| lines[*j].dashed == l.dashed && same(&lines[*j].points, &l.points));
        match twin {
            Some(o) => o.0 = format!("{} = {}", o.0, l.label),
            None => out.push((l.label.to_string(), i)),
        }
    }
    out
}

/// The corner of the plot (as plotters' label position) whose legend box covers the fewest
/// data points; the box size is estimated from the labels in pixels of a `w` x `h` plot.
fn best_corner(
    lines: &[Line<'_>],
    labels: &[(String, usize)],
    b: (f64, f64, f64, f64),
    w: u32,
    h: u32,
) -> SeriesLabelPosition {
    let longest = labels.iter().map(|(l, _)| l.chars().count()).max().unwrap_or(0);
    let fx = ((longest as f64 * 7.5 + 60.0) / w as f64).min(0.9);
    let fy = ((labels.len() as f64 * 20.0 + 20.0) / h as f64).min(0.9);
    let (x0, x1, y0, y1) = b;
    let count = |left: bool, top: bool| {
        lines
            .iter()
            .flat_map(|l| l.points.iter())
            .filter(|(x, y)| {
                let u = (x - x0) / (x1 - x0);
                let v = (y - y0) / (y1 - y0);
                let in_x = if left { u <= fx } else { u >= 1.0 - fx };
                let in_y = if top { v >= 1.0 - fy } else { v <= fy };
                in_x && in_y
            })
            .count()
    };
    let corners = [
        (SeriesLabelPosition::UpperLeft, count(true, true)),
        (SeriesLabelPosition::UpperRight, count(false, true)),
        (SeriesLabelPosition::LowerRight, count(false, false)),
        (SeriesLabelPosition::LowerLeft, count(true, false)),
    ];
    corners
        .into_iter()
        .min_by_key(|c| c.1)
        .map(|c| c.0)
        .unwrap_or(SeriesLabelPosition::UpperLeft)
}

/// Draws `lines` into `area` with axes, a caption and (if `legend`) a legend inside the plot.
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
    legend: bool,
) -> Result<(), String> {
    let (x0, x1, y0, y1) = bounds;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", caption_size))
        .margin(margin)
        .margin_right(margin + 16)
        .x_label_area_size(if x_label.is_empty() { 28 } else { 44 })
        .y_label_area_size(if y_label.is_empty() { 44 } else { 64 })
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    let (fx, fy) = (tick(x1 - x0), tick(y1 - y0));
    // About one x tick label per 80 px, so that labels such as "1000" never run together in
    // the narrow panels of a grid.
    let n_x = (area.dim_in_pixel().0 / 80).clamp(3, 10) as usize;
    chart
        .configure_mesh()
        .x_labels(n_x)
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .axis_desc_style(("sans-serif", 15))
        .label_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    let labels = merge_identical(lines);
    for (label, i) in &labels {
        let l = &lines[*i];
        let c = colour(l, *i);
        let style = c.stroke_width(2);
        let series = if l.dashed {
            chart
                .draw_series(DashedLineSeries::new(l.points.iter().copied(), 6, 4, style))
                .map_err(err)?
        } else {
            chart
                .draw_series(LineSeries::new(l.points.iter().copied(), style))
                .map_err(err)?
        };
        if legend {
            let dashed = l.dashed;
            series.label(label.clone()).legend(move |(x, y)| {
                if dashed {
                    PathElement::new(vec![(x, y), (x + 8, y)], c.stroke_width(2))
                } else {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                }
            });
        }
    }
    if legend && !labels.is_empty() {
        let (w, h) = area.dim_in_pixel();
        chart
            .configure_series_labels()
            .position(best_corner(lines, &labels, bounds, w, h))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(190, 190, 190))
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

fn colour(l: &Line<'_>, i: usize) -> RGBColor {
    COLOURS[l.colour.unwrap_or(i % 10) % COLOURS.len()]
}

/// Renders a chart to an SVG string, the legend inside the plot in the corner with least data
/// and identical lines listed once. Lines with no points are skipped; an empty chart still
/// renders (with unit axes).
pub fn line_chart(title: &str, x_label: &str, y_label: &str, lines: &[Line<'_>]) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let b = bounds(lines.iter().flat_map(|l| l.points.iter()));
        draw_lines(&root, title, 20, x_label, y_label, lines, b, 12, true)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Small multiples: one panel per line (up to 3 columns), shared axes, each titled by its
/// label, axis titles on the outer panels; for schedules that coincide, which one line chart
/// would hide behind each other. `y_range` fixes the value axis (a schedule's control range,
/// so an all-zero schedule still shows where zero sits among the levels).
pub fn panels(
    title: &str,
    x_label: &str,
    y_label: &str,
    lines: &[Line<'_>],
    y_range: Option<(f64, f64)>,
) -> Result<String, String> {
    let cols = 3usize.min(lines.len().max(1));
    let rows = lines.len().div_ceil(cols).max(1);
    let panel_h = 230u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, 40 + panel_h * rows as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
        let mut b = bounds(lines.iter().flat_map(|l| l.points.iter()));
        if let Some((lo, hi)) = y_range.filter(|(lo, hi)| hi > lo) {
            let pad = (hi - lo) * 0.05;
            (b.2, b.3) = (lo - pad, hi + pad);
        }
        for (i, (cell, l)) in root.split_evenly((rows, cols)).iter().zip(lines).enumerate() {
            let one = [Line {
                label: l.label,
                points: l.points.clone(),
                dashed: l.dashed,
                colour: Some(l.colour.unwrap_or(i % 10)),
            }];
            let (r, c) = (i / cols, i % cols);
            // Axis titles once per row and column, on the outer panels.
            let last_row = r == rows - 1 || i + cols >= lines.len();
            let xl = if last_row { x_label } else { "" };
            let yl = if c == 0 { y_label } else { "" };
            draw_lines(cell, l.label, 15, xl, yl, &one, b, 8, false)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Charts stacked vertically over a shared x axis, one per group (for example one per unit),
/// each with its own y label and legend: `kirchhoff plot` of a simulation's CSV.
pub fn stacked(title: &str, x_label: &str, groups: &[(String, Vec<Line<'_>>)]) -> Result<String, String> {
    let n = groups.len().max(1);
    let panel_h = if n == 1 { HEIGHT } else { 320 };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, 40 + panel_h * n as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
        let x = bounds(
            groups
                .iter()
                .flat_map(|(_, ls)| ls.iter().flat_map(|l| l.points.iter())),
        );
        for (i, (cell, (y_label, lines))) in root.split_evenly((n, 1)).iter().zip(groups).enumerate() {
            let mut b = bounds(lines.iter().flat_map(|l| l.points.iter()));
            (b.0, b.1) = (x.0, x.1);
            let xl = if i + 1 == n { x_label } else { "" };
            draw_lines(cell, "", 1, xl, y_label, lines, b, 10, true)?;
        }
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
    fn legend_is_inside_the_plot_with_every_label_and_integer_ticks() {
        let lines = [line("solid one", false), line("dashed one", true)];
        let svg = line_chart("t", "time (s)", "T (°C)", &lines).unwrap();
        let t = texts(&svg);
        assert!(
            t.iter().any(|x| x == "solid one") && t.iter().any(|x| x == "dashed one"),
            "{t:?}"
        );
        // No strip beside the plot: the canvas is the plot.
        assert!(svg.contains(&format!("width=\"{WIDTH}\"")));
        assert!(t.iter().any(|x| x == "1500" || x == "1600"), "integer ticks: {t:?}");
        assert!(
            !t.iter().any(|x| x == "1600.0" || x == "200.0"),
            "no decimals on a long axis: {t:?}"
        );
    }

    #[test]
    fn identical_lines_are_drawn_once_with_joined_labels() {
        let lines = [line("A", false), line("B", false), line("C", true), line("D", false)];
        let mut other = line("E", false);
        other.points[1].1 = 2.5;
        let mut all = lines.to_vec();
        all.push(other);
        let merged = merge_identical(&all);
        let labels: Vec<&str> = merged.iter().map(|(l, _)| l.as_str()).collect();
        // A dashed line is never merged with a solid one.
        assert_eq!(labels, ["A = B = D", "C", "E"]);
        let svg = line_chart("t", "time (s)", "T (°C)", &all).unwrap();
        assert!(texts(&svg).iter().any(|x| x == "A = B = D"));
    }

    #[test]
    fn the_legend_goes_to_the_emptiest_corner() {
        // A line rising to the upper right leaves the upper left empty...
        let rising = [Line {
            label: "rising",
            points: (0..=100).map(|i| (i as f64, (i as f64 / 10.0).powi(2))).collect(),
            dashed: false,
            colour: None,
        }];
        let labels = merge_identical(&rising);
        let b = bounds(rising[0].points.iter());
        assert!(matches!(
            best_corner(&rising, &labels, b, WIDTH, HEIGHT),
            SeriesLabelPosition::UpperLeft
        ));
        // ...and a falling one the upper right.
        let falling = [Line {
            label: "falling",
            points: (0..=100)
                .map(|i| (i as f64, (10.0 - i as f64 / 10.0).powi(2)))
                .collect(),
            dashed: false,
            colour: None,
        }];
        let b = bounds(falling[0].points.iter());
        assert!(matches!(
            best_corner(&falling, &labels, b, WIDTH, HEIGHT),
            SeriesLabelPosition::UpperRight
        ));
    }

    #[test]
    fn panels_draw_one_titled_panel_per_line() {
        let lines: Vec<Line> = ["A", "B", "C", "D"].iter().map(|l| line(l, false)).collect();
        let svg = panels("schedules", "time (s)", "kW", &lines, Some((0.0, 10.0))).unwrap();
        let t = texts(&svg);
        for l in ["schedules", "A", "B", "C", "D", "time (s)", "kW"] {
            assert!(t.iter().any(|x| x == l), "title {l}: {t:?}");
        }
        // Two rows of three panels.
        assert!(svg.contains(&format!("height=\"{}\"", 40 + 230 * 2)));
    }

    #[test]
    fn an_all_zero_schedule_keeps_the_control_axis() {
        let zero = [Line {
            label: "none",
            points: vec![(0.0, 0.0), (1800.0, 0.0)],
            dashed: false,
            colour: None,
        }];
        let t = texts(&panels("s", "time (s)", "kW", &zero, Some((0.0, 10.0))).unwrap());
        assert!(
            t.iter().any(|x| x == "10.0" || x == "10"),
            "the axis reaches the top level: {t:?}"
        );
    }
}
