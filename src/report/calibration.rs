//! The report's online-calibration section: the calibration errors at 60 s
//! and at the end against the truth, the calibration NEES against its band,
//! and the per-estimator figures of the error with ±3σ.

use super::doc::Block;
use super::sections::ReportInputs;
use crate::metrics::calibration::{CalibrationFigures, CalibrationInstant, EARLY_SNAPSHOT_S};

/// Empty when no estimator estimates any calibration.
pub(super) fn calibration_section(r: &ReportInputs) -> Vec<Block> {
    let s = r.summary;
    let with: Vec<&String> = r
        .ids
        .iter()
        .filter(|id| s.estimators[*id].calibration.is_some())
        .collect();
    if with.is_empty() {
        return Vec::new();
    }
    let mut b = vec![Block::Heading(2, "Online calibration".into())];
    let opt = |v: Option<f64>, digits: usize| v.map_or("—".into(), |x| format!("{x:.digits$}"));
    let figs = |f: &CalibrationFigures| {
        vec![
            opt(f.rotation_deg, 3),
            opt(f.translation_mm, 2),
            opt(f.time_offset_ms, 3),
            opt(f.focal_px, 2),
            opt(f.principal_point_px, 2),
        ]
    };
    let nees = |i: &CalibrationInstant| match (&i.band, i.consistent) {
        (Some(band), Some(ok)) => format!(
            "{:.1} [{:.1}, {:.1}] {}",
            i.nees,
            band.lower,
            band.upper,
            if ok { "inside" } else { "**outside**" }
        ),
        _ => format!("{:.1}", i.nees),
    };
    let mut rows = Vec::new();
    for id in &with {
        let c = s.estimators[*id].calibration.as_ref().expect("filtered");
        for (label, inst) in [("prior", &c.prior), ("60 s", &c.early), ("end", &c.last)] {
            let Some(inst) = inst else {
                continue;
            };
            let mut row = vec![
                format!("`{id}`"),
                label.to_string(),
                format!("{:.0}", inst.t_s),
            ];
            row.extend(figs(&inst.mean));
            row.extend(figs(&inst.max).into_iter().take(4));
            row.push(nees(inst));
            rows.push(row);
        }
    }
    b.push(Block::Table(
        vec![
            "estimator".into(),
            "when".into(),
            "t (s)".into(),
            "rotation (deg)".into(),
            "translation (mm)".into(),
            "time offset (ms)".into(),
            "focal (px)".into(),
            "principal point (px)".into(),
            "max rotation".into(),
            "max translation".into(),
            "max time offset".into(),
            "max focal".into(),
            "calibration NEES [95% band]".into(),
        ],
        rows,
    ));
    b.extend(imu_table(r, &with, &nees));
    let dof = s.estimators[with[0]]
        .calibration
        .as_ref()
        .map_or(0, |c| c.names.len());
    b.push(Block::Para(format!(
        "The calibration error is truth ⊟ estimate in the filter's convention; each figure is the mean over the {} run(s) that did not diverge of the largest over the cameras (rotation: |δφ| of `imu_from_cam`; translation: |δp|; focal: max(|δfx|, |δfy|)), the `max` columns the largest over the runs. The calibration NEES is over all {dof} estimated entries at that instant (`prior`: before the first update; `60 s`: the first frame {EARLY_SNAPSHOT_S:.0} s after the start), averaged over the runs, against the two-sided 95% χ² band of that average: the calibration states are static, so their errors are correlated in time and the check is made at single instants, not averaged over time.",
        s.estimators[with[0]].calibration.as_ref().map_or(0, |c| c.runs),
    )));
    for id in with {
        b.extend(r.figure(&format!("calibration_{id}.svg")));
    }
    b
}

/// The IMU intrinsics' figures (empty when no estimator estimates them):
/// scale in ‰, misalignment and g-sensitivity in the data sheet's units.
fn imu_table(
    r: &ReportInputs,
    with: &[&String],
    nees: &dyn Fn(&CalibrationInstant) -> String,
) -> Vec<Block> {
    let s = r.summary;
    let opt = |v: Option<f64>, scale: f64, digits: usize| {
        v.map_or("—".into(), |x| format!("{:.digits$}", x * scale))
    };
    // rad/s per m/s² → (°/s)/g.
    let dps_per_g = 180.0 / std::f64::consts::PI * 9.80665;
    let mut rows = Vec::new();
    for id in with {
        let c = s.estimators[*id].calibration.as_ref().expect("filtered");
        for (label, inst) in [("prior", &c.prior), ("60 s", &c.early), ("end", &c.last)] {
            let Some(inst) = inst else {
                continue;
            };
            let f = &inst.mean;
            if f.gyro_scale.is_none() {
                continue;
            }
            rows.push(vec![
                format!("`{id}`"),
                label.to_string(),
                opt(f.gyro_scale, 1e3, 2),
                opt(f.gyro_misalignment_rad.map(f64::to_degrees), 1.0, 3),
                opt(f.accel_scale, 1e3, 2),
                opt(f.accel_misalignment_rad.map(f64::to_degrees), 1.0, 3),
                opt(f.gyro_rotation_deg, 1.0, 3),
                opt(f.g_sensitivity, dps_per_g, 4),
                nees(inst),
            ]);
        }
    }
    if rows.is_empty() {
        return Vec::new();
    }
    vec![
        Block::Table(
            vec![
                "estimator".into(),
                "when".into(),
                "gyro scale (‰)".into(),
                "gyro misalignment (deg)".into(),
                "accel scale (‰)".into(),
                "accel misalignment (deg)".into(),
                "gyro-to-IMU rotation (deg)".into(),
                "g-sensitivity ((°/s)/g)".into(),
                "calibration NEES [95% band]".into(),
            ],
            rows,
        ),
        Block::Para("The IMU intrinsics (`imu_intrinsics`, `imu_g_sensitivity`): each figure is the mean over the runs of the largest error over the axes (scale: the diagonal of `D_w` / `D_a`; misalignment: their entries below it; rotation: |δθ| of the gyro triad's rotation; g-sensitivity: the largest entry of `T_s`), in the units of the ADIS16448 data sheet that gives their priors.".into()),
    ]
}
