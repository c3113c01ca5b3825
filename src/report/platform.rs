//! The flown platform against its command (`[platform]`, `sim::platform`):
//! `platform.csv` (written by `testbed run` when a physics platform flies
//! the spline) and its figure `platform_tracking.svg`.
//!
//! `platform.csv`: `# t_s,cmd_x,cmd_y,cmd_z,flown_x,flown_y,flown_z`, one row
//! per [`PLATFORM_SAMPLE_S`], the commanded spline position and the
//! physics truth \[m\]. A ground robot's table starts with the line
//! [`GROUND_ROBOT_TAG`]: its spline's height is not followed (the floors
//! decide it), so its figure shows the horizontal tracking error and the
//! driven height.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;

use super::figures::NamedFigure;
use super::plot::{Figure, Mark, Panel, Series, estimator_color};
use crate::io::write_atomic;

/// Sample spacing of `platform.csv` \[s\].
pub const PLATFORM_SAMPLE_S: f64 = 0.02;

/// File name of the commanded-against-flown table in an output folder.
pub const PLATFORM_CSV: &str = "platform.csv";

/// First line of a ground robot's `platform.csv`.
pub const GROUND_ROBOT_TAG: &str = "# platform = ground_robot";

/// One row: time \[s\], commanded and flown position \[m\].
type Row = (f64, [f64; 3], [f64; 3]);

/// Writes `platform.csv` into `out` when `sim` is flown by a physics
/// platform (nothing otherwise).
pub fn write_platform_csv(out: &Path, sim: &sim::Simulation) -> anyhow::Result<()> {
    let traj = sim.trajectory();
    if traj.flown().is_none() {
        return Ok(());
    }
    let mut text = String::new();
    if sim.config().platform.kind == sim::PlatformKind::GroundRobot {
        text.push_str(GROUND_ROBOT_TAG);
        text.push('\n');
    }
    text.push_str("# t_s,cmd_x,cmd_y,cmd_z,flown_x,flown_y,flown_z\n");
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

/// The rows of `dir`'s `platform.csv` and whether a ground robot drove it.
fn read_rows(dir: &Path) -> Option<(Vec<Row>, bool)> {
    let text = std::fs::read_to_string(dir.join(PLATFORM_CSV)).ok()?;
    let ground = text.lines().next() == Some(GROUND_ROBOT_TAG);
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
    (!rows.is_empty()).then_some((rows, ground))
}

/// The tracking figure of `dir`'s `platform.csv`, when there is one: top
/// view of the commanded and the flown path, and the tracking error over
/// time; for a ground robot the error is horizontal and a third panel
/// shows the driven height against the commanded one.
pub(super) fn platform_figures(dir: &Path) -> Vec<NamedFigure> {
    let Some((rows, ground)) = read_rows(dir) else {
        return Vec::new();
    };
    if ground {
        let max_err = rows
            .iter()
            .map(|(_, c, f)| horizontal_dist(c, f))
            .fold(0.0, f64::max);
        return vec![(
            "platform_tracking.svg".into(),
            format!(
                "The ground robot against its command: top view of the commanded spline and the driven truth, the horizontal tracking error |driven − commanded| over time (largest {:.1} mm), and the height: the floors, the ramp and the humps decide the driven one, the spline's is only commanded.",
                max_err * 1e3
            ),
            ground_figure(&rows),
        )];
    }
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

fn horizontal_dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn ground_figure(rows: &[Row]) -> Figure {
    let mut f = tracking_figure(rows);
    f.panels[0].title = "Top view: commanded and driven".into();
    f.panels[0].series[1].label = Some("driven (physics truth)".into());
    f.panels[1] = Panel {
        title: "Horizontal tracking error".into(),
        x_label: "time (s)".into(),
        y_label: "|driven − commanded| horizontal (mm)".into(),
        series: vec![Series::new(
            Some("horizontal position"),
            estimator_color("truth"),
            Mark::Line(1),
            rows.iter()
                .map(|(t, c, f)| (*t, horizontal_dist(c, f) * 1e3))
                .collect(),
        )],
        ..Default::default()
    };
    f.panels.push(Panel {
        title: "Height: commanded and driven".into(),
        x_label: "time (s)".into(),
        y_label: "z (m)".into(),
        series: vec![
            Series::new(
                Some("commanded (spline)"),
                estimator_color("msckf"),
                Mark::Line(2),
                rows.iter().map(|(t, c, _)| (*t, c[2])).collect(),
            ),
            Series::new(
                Some("driven (physics truth)"),
                estimator_color("truth"),
                Mark::Line(1),
                rows.iter().map(|(t, _, f)| (*t, f[2])).collect(),
            ),
        ],
        ..Default::default()
    });
    f.cols = 3;
    f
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

    /// A ground robot's table gives the horizontal error (the commanded
    /// height is not followed) and a third panel, the height.
    #[test]
    fn ground_robot_figure_shows_the_height() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join(PLATFORM_CSV),
            format!(
                "{GROUND_ROBOT_TAG}\n# t_s,cmd_x,cmd_y,cmd_z,flown_x,flown_y,flown_z\n0.0,0,0,1,0,0,0.55\n0.02,1,0,1,1,0.004,0.55\n"
            ),
        )
        .unwrap();
        let figs = platform_figures(dir.path());
        assert_eq!(figs.len(), 1);
        assert!(figs[0].1.contains("largest 4.0 mm"), "{}", figs[0].1);
        assert_eq!(figs[0].2.panels.len(), 3);
        assert!(super::super::plot::render_svg(&figs[0].2).is_ok());
    }
}
