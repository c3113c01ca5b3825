//! The online-calibration figure: per estimated entry, the error of the
//! filter's calibration against the run's truth over time with the filter's
//! ±3σ, from the lowest run whose results hold a calibration series.

use plotters::style::RGBColor;

use super::NamedFigure;
use crate::metrics::calibration::CalibrationMetrics;
use crate::report::plot::{Figure, Mark, Panel, Series, estimator_color};
use crate::runner::RunResult;

/// Display scale and unit of an entry, from its name.
fn unit(name: &str) -> (f64, &'static str) {
    let what = name.rsplit('.').next().unwrap_or(name);
    match what {
        "t_d" => (1e3, "ms"),
        "rot_x" | "rot_y" | "rot_z" => (180.0 / std::f64::consts::PI, "deg"),
        "p_x" | "p_y" | "p_z" => (1e3, "mm"),
        "fx" | "fy" | "cx" | "cy" => (1.0, "px"),
        "rot_gyro_x" | "rot_gyro_y" | "rot_gyro_z" => (180.0 / std::f64::consts::PI, "deg"),
        // D_w, D_a entries (dimensionless) and T_s (rad/s per m/s²).
        w if w.starts_with("dw_") || w.starts_with("da_") => (1e3, "‰"),
        w if w.starts_with("ts_") => (1e3, "mrad/s per m/s²"),
        _ => (1.0, ""),
    }
}

/// One figure per estimator of `ids` with a calibration series, from the
/// lowest run that has one.
pub(super) fn calibration_figures(results: &[RunResult], ids: &[String]) -> Vec<NamedFigure> {
    let mut out = Vec::new();
    for id in ids {
        let found = results.iter().find_map(|r| {
            r.estimators
                .iter()
                .find(|(i, _)| i == id)
                .and_then(|(_, m)| m.calibration.as_ref())
                .map(|c| (r.run, c))
        });
        if let Some((run, c)) = found {
            out.push((
                format!("calibration_{id}.svg"),
                format!(
                    "Run {run}, `{id}`: online calibration error (truth ⊟ estimate, the filter's error convention) with the filter's ±3σ, one panel per estimated entry."
                ),
                figure(id, c),
            ));
        }
    }
    out
}

fn figure(id: &str, c: &CalibrationMetrics) -> Figure {
    let t0 = c.series.first().map_or(0.0, |s| s.t_s);
    let color = estimator_color(id);
    let bound = RGBColor(90, 90, 90);
    let panels = c
        .names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let (scale, unit) = unit(name);
            let pts = |f: &dyn Fn(f64, f64) -> f64| {
                c.series
                    .iter()
                    .map(|s| (s.t_s - t0, f(s.error[k], s.sigma[k]) * scale))
                    .collect::<Vec<_>>()
            };
            Panel {
                title: format!("{id} {name}"),
                x_label: "time (s)".into(),
                y_label: if unit.is_empty() {
                    "error".into()
                } else {
                    format!("error ({unit})")
                },
                series: vec![
                    Series::new(Some("error"), color, Mark::Line(1), pts(&|e, _| e)),
                    Series::new(Some("±3σ"), bound, Mark::Faint, pts(&|_, s| 3.0 * s)),
                    Series::new(None, bound, Mark::Faint, pts(&|_, s| -3.0 * s)),
                ],
                ..Default::default()
            }
        })
        .collect();
    Figure {
        panels,
        cols: 4,
        panel_size: (360, 240),
    }
}
