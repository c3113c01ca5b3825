//! The flown platform against its command (`[platform]`, `sim::platform`):
//! `platform.csv` (written by `testbed run` when a physics platform flies
//! the spline) and its figure `platform_tracking.svg`.
//!
//! `platform.csv`: `# t_s,cmd_x,cmd_y,cmd_z,flown_x,flown_y,flown_z`, one row
//! per [`PLATFORM_SAMPLE_S`], the commanded spline position and the
//! physics truth [m].

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;

use super::figures::NamedFigure;
use super::plot::{Figure, Mark, Panel, Series, estimator_color};
use crate::io::write_atomic;

/// Sample spacing of `platform.csv` [s].
pub const PLATFORM_SAMPLE_S: f64 = 0.02;

/// File name of the commanded-against-flown table in an output folder.
pub const PLATFORM_CSV: &str = "platform.csv";

/// One row: time [s], commanded and flown position [m].
type Row = (f64, [f64; 3], [f64; 3]);

/// Writes `platform.csv` into `out` when `sim` is flown by a physics
/// platform (nothing otherwise).
pub fn write_platform_csv(out: &Path, sim: &sim::Simulation) -> anyhow::Result<()> {
    let traj = sim.trajectory();
    if traj.flown().is_none() {
        return Ok(());
    }
    let mut text = String::from("# t_s,cmd_x,cmd_y,cmd_z,flown_x,flown_y,flown_z\n");
    let n = (traj.duration_s() / PLATFORM_SAMPLE_S).floor() as usize;
    for i in 0..=n {
        let t = i as f64 * PLATFORM_SAMPLE_S;
        let c = traj.commanded_state_at_s(t).p_imu_in_world;
        let f = traj.state_at_s(t).p_imu_in_world;
        let _ = writeln!(
            text,
            "{t:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            c.x, c.y, c.z, f.x, f.y, f.z
        );
    }
    let path = out.join(PLATFORM_CSV);
    write_atomic(&path, text.as_bytes())
        .with_context(|| format!("{}: cannot write", path.display()))
}

fn read_rows(dir: &Path) -> Option<Vec<Row>> {
    let text = std::fs::read_to_string(dir.join(PLATFORM_CSV)).ok()?;
    let mut rows = Vec::new();
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let v: Vec<f64> = line.split(',').filter_map(|x| x.parse().ok()).collect();
        if v.len() != 7 {
            return None;
        }
        rows.push((v[0], [v[1], v[2], v[3]], [v[4], v[5], v[6]]));
    }
    (!rows.is_empty()).then_some(rows)
}

/// The tracking figure of `dir`'s `platform.csv`, when there is one: top
/// view of the commanded and the flown path, and the tracking error over
/// time.
pub(super) fn platform_figures(dir: &Path) -> Vec<NamedFigure> {
    let Some(rows) = read_rows(dir) else {
        return Vec::new();
    };
    let max_err = rows.iter().map(|(_, c, f)| dist(c, f)).fold(0.0, f64::max);
    vec![(
        "platform_tracking.svg".into(),
        format!(
            "The physics platform against its command: top view of the commanded spline and the flown truth, and the tracking error |flown − commanded| over time (largest {:.1} mm).",
            max_err * 1e3
        ),
        tracking_figure(&rows),
    )]
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn tracking_figure(rows: &[Row]) -> Figure {
    let top = Panel {
        title: "Top view: commanded and flown".into(),
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        equal_aspect: true,
        series: vec![
            Series::new(
                Some("commanded (spline)"),
                estimator_color("msckf"),
                Mark::Line(2),
                rows.iter().map(|(_, c, _)| (c[0], c[1])).collect(),
            ),
            Series::new(
                Some("flown (physics truth)"),
                estimator_color("truth"),
                Mark::Line(1),
                rows.iter().map(|(_, _, f)| (f[0], f[1])).collect(),
            ),
        ],
        ..Default::default()
    };
    let error = Panel {
        title: "Tracking error".into(),
        x_label: "time (s)".into(),
        y_label: "|flown − commanded| (mm)".into(),
        series: vec![Series::new(
            Some("position"),
            estimator_color("truth"),
            Mark::Line(1),
            rows.iter()
                .map(|(t, c, f)| (*t, dist(c, f) * 1e3))
                .collect(),
        )],
        ..Default::default()
    };
    Figure {
        panels: vec![top, error],
        cols: 2,
        panel_size: (640, 520),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The figure is drawn from `platform.csv` when there is one, with the
    /// largest tracking error in its caption, and left out otherwise.
    #[test]
    fn tracking_figure_reads_the_table() {
        let dir = tempfile::tempdir().unwrap();
        assert!(platform_figures(dir.path()).is_empty());
        std::fs::write(
            dir.path().join(PLATFORM_CSV),
            "# t_s,cmd_x,cmd_y,cmd_z,flown_x,flown_y,flown_z\n0.0,0,0,1,0,0,1\n0.02,1,0,1,1,0.003,1.004\n",
        )
        .unwrap();
        let figs = platform_figures(dir.path());
        assert_eq!(figs.len(), 1);
        assert!(figs[0].1.contains("largest 5.0 mm"), "{}", figs[0].1);
        assert_eq!(figs[0].2.panels.len(), 2);
        assert!(super::super::plot::render_svg(&figs[0].2).is_ok());
    }
}
