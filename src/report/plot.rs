//! Small SVG chart helpers over `plotters`: panels of line series, markers and
//! horizontal bands, written as an SVG string.
//!
//! plotters is built without its font back end (`ttf`): text sizes come from
//! its built-in estimate and the SVG names a generic font family, so the same
//! input gives the same SVG bytes on every machine.

use std::ops::Range;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

/// Most points drawn per line series: long runs are thinned to this, or to two
/// points per two pixel columns of the panel (the minimum and the
/// maximum of each bucket of consecutive samples, so peaks survive), whichever is fewer.
pub const MAX_POINTS_PER_SERIES: usize = 2000;

/// Most markers (keyframes, loop closures) drawn per series (evenly thinned).
pub const MAX_MARKERS_PER_SERIES: usize = 150;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mark {
    /// A polyline of the given stroke width.
    Line(u32),
    /// A thin, half-transparent polyline (σ bounds).
    Faint,
    /// Small filled circles.
    Dots,
    /// Crosses.
    Crosses,
}

/// One series of a panel.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label (`None`: not in the legend).
    pub label: Option<String>,
    /// Colour.
    pub color: RGBColor,
    /// Drawing style.
    pub mark: Mark,
    /// Points `(x, y)`; non-finite points are dropped.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series; markers are thinned to [`MAX_MARKERS_PER_SERIES`], lines when
    /// drawn (see [`MAX_POINTS_PER_SERIES`]).
    pub fn new(label: Option<&str>, color: RGBColor, mark: Mark, points: Vec<(f64, f64)>) -> Self {
        let points: Vec<(f64, f64)> = points
            .into_iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let points = match mark {
            Mark::Line(_) | Mark::Faint => points,
            Mark::Dots | Mark::Crosses => decimate(&points, MAX_MARKERS_PER_SERIES),
        };
        Self {
            label: label.map(str::to_string),
            color,
            mark,
            points,
        }
    }
}

/// One chart of a figure.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// X-axis label.
    pub x_label: String,
    /// Y-axis label.
    pub y_label: String,
    /// Logarithmic y axis (non-positive values are dropped).
    pub log_y: bool,
    /// Equal metres per pixel on both axes (top views).
    pub equal_aspect: bool,
    /// Horizontal bands `[lo, hi]` shaded across the chart, with their colour.
    pub bands: Vec<([f64; 2], RGBColor)>,
    /// The series, drawn in order.
    pub series: Vec<Series>,
}

/// A figure: panels on a grid of `cols` columns, `panel_size` pixels each.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Panels, row-major.
    pub panels: Vec<Panel>,
    /// Columns of the grid.
    pub cols: usize,
    /// Size of one panel in pixels.
    pub panel_size: (u32, u32),
}

/// Keeps at most `max` items, evenly spaced, always including the last one.
pub fn decimate<T: Copy>(v: &[T], max: usize) -> Vec<T> {
    if v.len() <= max || max < 2 {
        return v.to_vec();
    }
    let step = (v.len() - 1) as f64 / (max - 1) as f64;
    (0..max)
        .map(|i| v[((i as f64 * step).round() as usize).min(v.len() - 1)])
        .collect()
}

/// Keeps at most `max` points of a curve: the lowest and the highest `y` of
/// each of `max / 2` buckets of consecutive points, in their original order.
pub fn decimate_min_max(v: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if v.len() <= max || max < 4 {
        return v.to_vec();
    }
    let per = v.len().div_ceil(max / 2);
    let mut out = Vec::with_capacity(max);
    for chunk in v.chunks(per) {
        let lo = (0..chunk.len()).min_by(|&a, &b| chunk[a].1.total_cmp(&chunk[b].1));
        let hi = (0..chunk.len()).max_by(|&a, &b| chunk[a].1.total_cmp(&chunk[b].1));
        let (Some(lo), Some(hi)) = (lo, hi) else {
            continue;
        };
        let (a, b) = (lo.min(hi), lo.max(hi));
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    out
}

/// A palette with one stable colour per estimator id.
pub fn estimator_color(id: &str) -> RGBColor {
    match id {
        "truth" => RGBColor(0, 0, 0),
        "msckf" => RGBColor(214, 39, 40),
        "full_loops" => RGBColor(31, 119, 180),
        "schmidt" => RGBColor(44, 160, 44),
        "exact_keyframes" => RGBColor(255, 127, 14),
        _ => RGBColor(148, 103, 189),
    }
}

/// Component colours of the cost plots.
pub const COMPONENT_COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(0, 0, 0),
];

fn range_of(values: impl Iterator<Item = f64>, log: bool) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { 0.1..10.0 } else { 0.0..1.0 };
    }
    if log {
        let (lo, hi) = (lo * 0.8, hi * 1.25);
        if hi / lo < 10.0 {
            (lo.min(hi / 10.0))..hi
        } else {
            lo..hi
        }
    } else {
        let pad = ((hi - lo) * 0.05).max(1e-9 + lo.abs().max(hi.abs()) * 1e-3);
        (lo - pad)..(hi + pad)
    }
}

type Result<T> = std::result::Result<T, String>;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

fn draw_panel<DB: DrawingBackend, Y>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    x: Range<f64>,
    y: Y,
) -> Result<()>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(x.clone(), y)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .x_labels(8)
        .y_labels(6)
        .light_line_style(WHITE.mix(0.0))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    for (band, color) in &panel.bands {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x.start, band[0]), (x.end, band[1])],
                color.mix(0.15).filled(),
            )))
            .map_err(err)?;
    }
    let mut any_label = false;
    for s in &panel.series {
        any_label |= draw_series(&mut chart, s)?;
    }
    if any_label {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 11))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// Draws one series (and its legend entry when it has a label): whether it has one.
fn draw_series<DB: DrawingBackend, CT: CoordTranslate<From = (f64, f64)>>(
    chart: &mut ChartContext<'_, DB, CT>,
    s: &Series,
) -> Result<bool> {
    let color = s.color;
    let anno = match s.mark {
        Mark::Line(w) => chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(w),
            ))
            .map_err(err)?,
        Mark::Faint => chart
            .draw_series(LineSeries::new(s.points.iter().copied(), color.mix(0.5)))
            .map_err(err)?,
        Mark::Dots => chart
            .draw_series(
                s.points
                    .iter()
                    .map(|p| Circle::new(*p, 2, color.mix(0.7).filled())),
            )
            .map_err(err)?,
        Mark::Crosses => chart
            .draw_series(s.points.iter().map(|p| Cross::new(*p, 4, color)))
            .map_err(err)?,
    };
    let Some(label) = &s.label else {
        return Ok(false);
    };
    match s.mark {
        Mark::Dots => anno
            .label(label.as_str())
            .legend(move |(x, y)| Circle::new((x + 8, y), 3, color.filled())),
        Mark::Crosses => anno
            .label(label.as_str())
            .legend(move |(x, y)| Cross::new((x + 8, y), 4, color)),
        _ => anno.label(label.as_str()).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
        }),
    };
    Ok(true)
}

/// Renders a figure to an SVG string.
pub fn render_svg(fig: &Figure) -> Result<String> {
    let cols = fig.cols.max(1);
    let rows = fig.panels.len().div_ceil(cols).max(1);
    let (w, h) = fig.panel_size;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w * cols as u32, h * rows as u32))
            .into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((rows, cols));
        let max_points = (w as usize).min(MAX_POINTS_PER_SERIES);
        for (panel, area) in fig.panels.iter().zip(&areas) {
            let mut panel = panel.clone();
            for s in &mut panel.series {
                match s.mark {
                    Mark::Line(_) => s.points = decimate_min_max(&s.points, max_points),
                    Mark::Faint => s.points = decimate(&s.points, max_points / 4),
                    Mark::Dots | Mark::Crosses => {}
                }
            }
            let panel = &panel;
            let xs = panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.0));
            let mut x = range_of(xs, false);
            let ys = panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.1))
                .chain(panel.bands.iter().flat_map(|(b, _)| b.iter().copied()));
            let mut y = range_of(ys, panel.log_y);
            if panel.equal_aspect {
                let (pw, ph) = (f64::from(w) - 80.0, f64::from(h) - 70.0);
                let scale = ((x.end - x.start) / pw).max((y.end - y.start) / ph);
                let (cx, cy) = ((x.start + x.end) / 2.0, (y.start + y.end) / 2.0);
                x = (cx - scale * pw / 2.0)..(cx + scale * pw / 2.0);
                y = (cy - scale * ph / 2.0)..(cy + scale * ph / 2.0);
            }
            if panel.log_y {
                let mut p = panel.clone();
                for s in &mut p.series {
                    s.points.retain(|q| q.1 > 0.0);
                }
                draw_panel(area, &p, x, y.log_scale())?;
            } else {
                draw_panel(area, panel, x, y)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimate_keeps_ends_and_count() {
        let v: Vec<usize> = (0..10_000).collect();
        let d = decimate(&v, 2000);
        assert_eq!(d.len(), 2000);
        assert_eq!(d[0], 0);
        assert_eq!(*d.last().unwrap(), 9999);
        assert_eq!(decimate(&v[..5], 2000), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn min_max_decimation_keeps_peaks() {
        let mut v: Vec<(f64, f64)> = (0..10_000).map(|i| (i as f64, 0.0)).collect();
        v[4321].1 = 9.0;
        v[777].1 = -5.0;
        let d = decimate_min_max(&v, 500);
        assert!(d.len() <= 500);
        assert!(d.contains(&(4321.0, 9.0)) && d.contains(&(777.0, -5.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn renders_a_well_formed_svg() {
        let fig = Figure {
            panels: vec![
                Panel {
                    title: "t".into(),
                    x_label: "x".into(),
                    y_label: "y".into(),
                    series: vec![Series::new(
                        Some("a"),
                        estimator_color("schmidt"),
                        Mark::Line(1),
                        (0..100).map(|i| (i as f64, (i as f64).sin())).collect(),
                    )],
                    ..Default::default()
                },
                Panel {
                    log_y: true,
                    bands: vec![([2.0, 4.0], RGBColor(0, 0, 0))],
                    series: vec![Series::new(
                        None,
                        RGBColor(1, 2, 3),
                        Mark::Crosses,
                        vec![(0.0, 1.0), (1.0, 100.0), (2.0, -1.0)],
                    )],
                    ..Default::default()
                },
            ],
            cols: 1,
            panel_size: (400, 300),
        };
        let svg = render_svg(&fig).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..50]);
        assert!(svg.trim_end().ends_with("</svg>"));
    }
}
