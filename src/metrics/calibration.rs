//! Online-calibration evaluation: the error of the filter's calibration
//! estimate against the run's true calibration, its σ and NEES over time,
//! and the figures of merit (rotation, translation, time offset, focal
//! length) at 60 s and at the end.
//!
//! The error follows the estimator's convention ([`estimator::calibration`]):
//! `δt_d = t_d,true − t_d`; extrinsics `δφ = Log(R_IC,estᵀ R_IC,true)`,
//! `δp = p_true − p_est`; intrinsics `true − est`; IMU intrinsics as
//! [`estimator::ImuIntrinsics::intrinsics_error`] (entries `true − est`, the
//! gyro rotation `Log(R_estᵀ R_true)`). The NEES of one sample is
//! `eᵀ P⁻¹ e` over every estimated calibration entry (`dof` of them), with
//! `P` the filter's marginal covariance of those blocks. Calibration states
//! are static, so their errors are strongly correlated in time: the
//! Monte-Carlo check is on the NEES at one instant (60 s, the end), averaged
//! over the runs, against the χ² band of `N` terms.

use estimator::{CalibVar, CalibrationLayout, CalibrationState};
use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// When the "after 60 s" snapshot is taken (s from the first frame).
pub const EARLY_SNAPSHOT_S: f64 = 60.0;
/// Spacing of the stored calibration series (s).
pub const SERIES_SPACING_S: f64 = 1.0;

/// One calibration sample: error, σ and NEES at a frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationSample {
    /// Frame time (s, IMU clock).
    pub t_s: f64,
    /// `truth ⊟ estimate` per entry, layout order.
    pub error: Vec<f64>,
    /// The filter's σ per entry.
    pub sigma: Vec<f64>,
    /// `eᵀ P⁻¹ e` (NaN when `P` is not positive definite).
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub nees: f64,
}

/// The figures of merit of one sample: the largest over the cameras.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFigures {
    /// `|δφ|` of the extrinsic rotation (deg).
    pub rotation_deg: Option<f64>,
    /// `|δp|` of the extrinsic translation (mm).
    pub translation_mm: Option<f64>,
    /// `|δt_d|` (ms).
    pub time_offset_ms: Option<f64>,
    /// `max(|δfx|, |δfy|)` (px).
    pub focal_px: Option<f64>,
    /// `max(|δcx|, |δcy|)` (px).
    pub principal_point_px: Option<f64>,
    /// Largest `|δD_w,ii|` (the gyro scale factors' error, dimensionless).
    #[serde(default)]
    pub gyro_scale: Option<f64>,
    /// Largest `|δD_w,ij|`, `i > j` (gyro axis misalignment, rad).
    #[serde(default)]
    pub gyro_misalignment_rad: Option<f64>,
    /// Largest `|δD_a,ii|` (accelerometer scale factors, dimensionless).
    #[serde(default)]
    pub accel_scale: Option<f64>,
    /// Largest `|δD_a,ij|`, `i > j` (accelerometer misalignment, rad).
    #[serde(default)]
    pub accel_misalignment_rad: Option<f64>,
    /// `|δθ|` of the gyro-to-IMU rotation (deg).
    #[serde(default)]
    pub gyro_rotation_deg: Option<f64>,
    /// Largest `|δT_s,ij|` (g-sensitivity, rad/s per m/s²).
    #[serde(default)]
    pub g_sensitivity: Option<f64>,
}

/// What a run's result file holds about the online calibration of one
/// estimator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationMetrics {
    /// One name per estimated entry, layout order (`cam0.rot_x`, `t_d`, …).
    pub names: Vec<String>,
    /// The series, one sample per [`SERIES_SPACING_S`] and the last frame.
    pub series: Vec<CalibrationSample>,
    /// The first sample at or after [`EARLY_SNAPSHOT_S`] (None: shorter run).
    pub early: Option<CalibrationSample>,
    /// The sample of the last frame.
    pub last: Option<CalibrationSample>,
    /// The prior: the error and σ before the first update.
    pub prior: Option<CalibrationSample>,
}

impl CalibrationMetrics {
    /// Degrees of freedom of a sample's NEES.
    pub fn dof(&self) -> usize {
        self.names.len()
    }
}

/// Records a run's calibration samples (the driver feeds it every frame).
#[derive(Clone, Debug)]
pub struct CalibrationRecorder {
    layout: CalibrationLayout,
    truth: CalibrationState,
    metrics: CalibrationMetrics,
    first_t_s: Option<f64>,
    next_series_t_s: f64,
}

impl CalibrationRecorder {
    /// A recorder for `layout` against the run's true calibration; `None`
    /// when nothing is estimated.
    pub fn new(layout: &CalibrationLayout, truth: CalibrationState) -> Option<Self> {
        (!layout.is_empty()).then(|| Self {
            layout: layout.clone(),
            truth,
            metrics: CalibrationMetrics {
                names: entry_names(layout),
                series: Vec::new(),
                early: None,
                last: None,
                prior: None,
            },
            first_t_s: None,
            next_series_t_s: f64::NEG_INFINITY,
        })
    }

    /// Record the prior (before the first frame).
    pub fn record_prior(&mut self, t_s: f64, est: &CalibrationState, cov: &DMatrix<f64>) {
        self.metrics.prior = Some(sample(&self.layout, t_s, est, &self.truth, cov));
    }

    /// Record the estimate after a frame at `t_s`.
    pub fn record(&mut self, t_s: f64, est: &CalibrationState, cov: &DMatrix<f64>) {
        let s = sample(&self.layout, t_s, est, &self.truth, cov);
        let t0 = *self.first_t_s.get_or_insert(t_s);
        if self.metrics.early.is_none() && t_s - t0 >= EARLY_SNAPSHOT_S {
            self.metrics.early = Some(s.clone());
        }
        if t_s >= self.next_series_t_s {
            self.metrics.series.push(s.clone());
            self.next_series_t_s = t_s + SERIES_SPACING_S;
        }
        self.metrics.last = Some(s);
    }

    /// The metrics, with the last frame's sample closing the series.
    pub fn finish(mut self) -> CalibrationMetrics {
        if let Some(last) = &self.metrics.last
            && self.metrics.series.last().map(|s| s.t_s) != Some(last.t_s)
        {
            self.metrics.series.push(last.clone());
        }
        self.metrics
    }
}

/// One name per entry of `layout`, in layout order.
pub fn entry_names(layout: &CalibrationLayout) -> Vec<String> {
    let mut names = Vec::with_capacity(layout.dim());
    for (var, _) in layout.blocks() {
        match var {
            CalibVar::ImuIntrinsics => {
                for triad in ["dw", "da"] {
                    for (i, j) in estimator::imu_intrinsics::LOWER {
                        names.push(format!("imu.{triad}_{i}{j}"));
                    }
                }
                for a in ["x", "y", "z"] {
                    names.push(format!("imu.rot_gyro_{a}"));
                }
            }
            CalibVar::GSensitivity => {
                for k in 0..9 {
                    names.push(format!("imu.ts_{}{}", k / 3, k % 3));
                }
            }
            CalibVar::TimeOffset => names.push("t_d".to_string()),
            CalibVar::Extrinsics(i) => {
                for a in ["rot_x", "rot_y", "rot_z", "p_x", "p_y", "p_z"] {
                    names.push(format!("cam{i}.{a}"));
                }
            }
            CalibVar::Intrinsics(i) => {
                for a in ["fx", "fy", "cx", "cy", "d1", "d2", "d3", "d4"] {
                    names.push(format!("cam{i}.{a}"));
                }
            }
        }
    }
    names
}

/// `truth ⊟ est` over `layout` (module docs for the convention).
pub fn calibration_error(
    layout: &CalibrationLayout,
    est: &CalibrationState,
    truth: &CalibrationState,
) -> DVector<f64> {
    let mut e = Vec::with_capacity(layout.dim());
    for (var, _) in layout.blocks() {
        match var {
            CalibVar::ImuIntrinsics => e.extend(est.imu.intrinsics_error(&truth.imu)),
            CalibVar::GSensitivity | CalibVar::Intrinsics(_) => {
                let (v_est, v_true) = (est.values(*var), truth.values(*var));
                e.extend(v_true.iter().zip(&v_est).map(|(t, s)| t - s));
            }
            CalibVar::TimeOffset => e.push(truth.time_offset_s - est.time_offset_s),
            CalibVar::Extrinsics(i) => {
                let (ce, ct) = (&est.cameras[*i], &truth.cameras[*i]);
                let r_est: Matrix3<f64> = ce.rot_cam_from_imu.transpose();
                let r_true: Matrix3<f64> = ct.rot_cam_from_imu.transpose();
                let dphi = UnitQuaternion::from_matrix(&(r_est.transpose() * r_true)).scaled_axis();
                let dp = ct.p_cam_in_imu - ce.p_cam_in_imu;
                e.extend(dphi.iter().chain(dp.iter()));
            }
        }
    }
    DVector::from_vec(e)
}

/// One sample: error, σ and NEES.
fn sample(
    layout: &CalibrationLayout,
    t_s: f64,
    est: &CalibrationState,
    truth: &CalibrationState,
    cov: &DMatrix<f64>,
) -> CalibrationSample {
    let e = calibration_error(layout, est, truth);
    let sigma = (0..cov.nrows())
        .map(|i| cov[(i, i)].max(0.0).sqrt())
        .collect();
    let nees = match cov.clone().cholesky() {
        Some(ch) => e.dot(&ch.solve(&e)),
        None => f64::NAN,
    };
    CalibrationSample {
        t_s,
        error: e.iter().copied().collect(),
        sigma,
        nees,
    }
}

/// The figures of merit of `s` (entries named by `names`).
pub fn figures(names: &[String], s: &CalibrationSample) -> CalibrationFigures {
    let mut f = CalibrationFigures::default();
    let mut cams: std::collections::BTreeMap<String, [f64; 10]> = Default::default();
    let mut gyro_rot = [0.0; 3];
    for (name, e) in names.iter().zip(&s.error) {
        if let Some(what) = name.strip_prefix("imu.") {
            imu_figure(&mut f, &mut gyro_rot, what, *e);
            continue;
        }
        if name == "t_d" {
            f.time_offset_ms = Some(e.abs() * 1e3);
            continue;
        }
        let Some((cam, what)) = name.split_once('.') else {
            continue;
        };
        let slot = [
            "rot_x", "rot_y", "rot_z", "p_x", "p_y", "p_z", "fx", "fy", "cx", "cy",
        ]
        .iter()
        .position(|w| *w == what);
        if let Some(k) = slot {
            cams.entry(cam.to_string()).or_insert([f64::NAN; 10])[k] = *e;
        }
    }
    let max = |a: Option<f64>, b: f64| {
        if b.is_nan() {
            a
        } else {
            Some(a.map_or(b, |x: f64| x.max(b)))
        }
    };
    for v in cams.values() {
        let norm3 = |o: usize| (v[o] * v[o] + v[o + 1] * v[o + 1] + v[o + 2] * v[o + 2]).sqrt();
        f.rotation_deg = max(f.rotation_deg, norm3(0).to_degrees());
        f.translation_mm = max(f.translation_mm, norm3(3) * 1e3);
        f.focal_px = max(f.focal_px, v[6].abs().max(v[7].abs()));
        f.principal_point_px = max(f.principal_point_px, v[8].abs().max(v[9].abs()));
    }
    f
}

/// Folds the IMU entry `what` (`dw_10`, `rot_gyro_x`, `ts_21`, …) of error
/// `e` into `f`; `gyro_rot` collects the rotation's three components.
fn imu_figure(f: &mut CalibrationFigures, gyro_rot: &mut [f64; 3], what: &str, e: f64) {
    let larger = |a: &mut Option<f64>| *a = Some(a.map_or(e.abs(), |x| x.max(e.abs())));
    if let Some(axis) = what.strip_prefix("rot_gyro_") {
        if let Some(k) = ["x", "y", "z"].iter().position(|w| *w == axis) {
            gyro_rot[k] = e;
            let n = gyro_rot.iter().map(|x| x * x).sum::<f64>().sqrt();
            f.gyro_rotation_deg = Some(n.to_degrees());
        }
        return;
    }
    let (kind, ij) = what.split_at(what.len().saturating_sub(2));
    let b = ij.as_bytes();
    let diagonal = b.len() == 2 && b[0] == b[1];
    match (kind, diagonal) {
        ("dw_", true) => larger(&mut f.gyro_scale),
        ("dw_", false) => larger(&mut f.gyro_misalignment_rad),
        ("da_", true) => larger(&mut f.accel_scale),
        ("da_", false) => larger(&mut f.accel_misalignment_rad),
        ("ts_", _) => larger(&mut f.g_sensitivity),
        _ => {}
    }
}

/// One instant (prior, 60 s, end) of the online calibration over the runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationInstant {
    /// Mean time of the instant over the runs (s).
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub t_s: f64,
    /// Mean over the runs of each figure of merit.
    pub mean: CalibrationFigures,
    /// Largest over the runs of each figure of merit.
    pub max: CalibrationFigures,
    /// Mean over the runs of the filter's σ per entry.
    pub sigma_mean: Vec<f64>,
    /// Mean over the runs of the calibration NEES (`dof` DoF each).
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub nees: f64,
    /// The two-sided 95 % band of that mean for this many runs.
    pub band: Option<super::NeesBand>,
    /// `nees` inside `band` (`None` without a band).
    pub consistent: Option<bool>,
}

/// The online calibration of one estimator over a Monte-Carlo set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationSummary {
    /// The estimated entries.
    pub names: Vec<String>,
    /// Runs aggregated (those that did not diverge).
    pub runs: usize,
    /// Before the first update.
    pub prior: Option<CalibrationInstant>,
    /// At [`EARLY_SNAPSHOT_S`].
    pub early: Option<CalibrationInstant>,
    /// At the last frame.
    pub last: Option<CalibrationInstant>,
}

/// Aggregates the runs' calibration metrics (`None` when no run has any).
pub fn summarize(runs: &[&CalibrationMetrics]) -> Option<CalibrationSummary> {
    let first = runs.first()?;
    let names = first.names.clone();
    let runs: Vec<&CalibrationMetrics> =
        runs.iter().copied().filter(|m| m.names == names).collect();
    let instant = |pick: fn(&CalibrationMetrics) -> Option<&CalibrationSample>| {
        let samples: Vec<&CalibrationSample> = runs.iter().filter_map(|m| pick(m)).collect();
        aggregate(&names, &samples)
    };
    Some(CalibrationSummary {
        runs: runs.len(),
        prior: instant(|m| m.prior.as_ref()),
        early: instant(|m| m.early.as_ref()),
        last: instant(|m| m.last.as_ref()),
        names,
    })
}

/// One instant over the runs' samples.
fn aggregate(names: &[String], samples: &[&CalibrationSample]) -> Option<CalibrationInstant> {
    if samples.is_empty() {
        return None;
    }
    let n = samples.len() as f64;
    let figs: Vec<CalibrationFigures> = samples.iter().map(|s| figures(names, s)).collect();
    let combine = |f: fn(&CalibrationFigures) -> Option<f64>, mean: bool| -> Option<f64> {
        let v: Vec<f64> = figs.iter().filter_map(f).collect();
        if v.is_empty() {
            None
        } else if mean {
            Some(v.iter().sum::<f64>() / v.len() as f64)
        } else {
            Some(v.iter().copied().fold(f64::NEG_INFINITY, f64::max))
        }
    };
    let pick_all = |mean: bool| CalibrationFigures {
        rotation_deg: combine(|f| f.rotation_deg, mean),
        translation_mm: combine(|f| f.translation_mm, mean),
        time_offset_ms: combine(|f| f.time_offset_ms, mean),
        focal_px: combine(|f| f.focal_px, mean),
        principal_point_px: combine(|f| f.principal_point_px, mean),
        gyro_scale: combine(|f| f.gyro_scale, mean),
        gyro_misalignment_rad: combine(|f| f.gyro_misalignment_rad, mean),
        accel_scale: combine(|f| f.accel_scale, mean),
        accel_misalignment_rad: combine(|f| f.accel_misalignment_rad, mean),
        gyro_rotation_deg: combine(|f| f.gyro_rotation_deg, mean),
        g_sensitivity: combine(|f| f.g_sensitivity, mean),
    };
    let dim = names.len();
    let sigma_mean = (0..dim)
        .map(|i| samples.iter().map(|s| s.sigma[i]).sum::<f64>() / n)
        .collect();
    let nees = samples.iter().map(|s| s.nees).sum::<f64>() / n;
    let band = super::nees_band(samples.len(), dim.max(1), 0.95).ok();
    Some(CalibrationInstant {
        t_s: samples.iter().map(|s| s.t_s).sum::<f64>() / n,
        mean: pick_all(true),
        max: pick_all(false),
        sigma_mean,
        nees,
        consistent: band.map(|b| b.contains(nees)),
        band,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use estimator::{CameraModel, Distortion, OnlineCalibrationConfig};
    use nalgebra::Vector3;

    fn state() -> CalibrationState {
        CalibrationState {
            cameras: vec![CameraModel {
                intrinsics: [450.0, 451.0, 320.0, 240.0],
                distortion: Distortion::Radtan {
                    k1: -0.28,
                    k2: 0.07,
                    p1: 0.0,
                    p2: 0.0,
                },
                rot_cam_from_imu: Matrix3::identity(),
                p_cam_in_imu: Vector3::new(0.01, 0.02, 0.03),
                pixel_noise_px: 1.0,
            }],
            time_offset_s: 0.0,
            imu: estimator::ImuIntrinsics::default(),
        }
    }

    /// Applying `δ` to the estimate through the estimator's own `apply`
    /// gives back `δ` as the error of the unperturbed truth against it
    /// (the metric and the filter agree on the convention), and the
    /// figures read the right entries.
    #[test]
    fn error_inverts_the_filters_correction() {
        let cfg = OnlineCalibrationConfig {
            extrinsics: true,
            time_offset: true,
            intrinsics: true,
            ..Default::default()
        };
        let layout = CalibrationLayout::new(&cfg, 1);
        let truth = state();
        let d: Vec<f64> = (0..layout.dim())
            .map(|i| 1e-3 * (i as f64 + 1.0) * if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let mut est = truth.clone();
        for (var, o) in layout.blocks() {
            // est = truth ⊞ (−δ) ⇒ truth ⊟ est = δ (to first order for the rotation).
            let neg: Vec<f64> = d[*o..*o + var.dim()].iter().map(|x| -x).collect();
            est.apply(*var, &neg);
        }
        let e = calibration_error(&layout, &est, &truth);
        for (i, (a, b)) in e.iter().zip(&d).enumerate() {
            assert!(
                (a - b).abs() < 1e-6 * (1.0 + b.abs()),
                "entry {i}: {a} vs {b}"
            );
        }
        let names = entry_names(&layout);
        let cov = DMatrix::identity(layout.dim(), layout.dim());
        let s = sample(&layout, 0.0, &est, &truth, &cov);
        assert!((s.nees - e.norm_squared()).abs() < 1e-12);
        let f = figures(&names, &s);
        assert!((f.time_offset_ms.unwrap() - 1.0).abs() < 1e-9);
        let rot = (d[1] * d[1] + d[2] * d[2] + d[3] * d[3])
            .sqrt()
            .to_degrees();
        assert!((f.rotation_deg.unwrap() - rot).abs() < 1e-6);
        assert!((f.focal_px.unwrap() - d[7].abs().max(d[8].abs())).abs() < 1e-9);
    }

    /// The same with the IMU blocks: the 24 IMU entries invert, and the IMU
    /// figures read the diagonal (scale), the strictly lower entries
    /// (misalignment), the rotation and the g-sensitivity.
    #[test]
    fn imu_error_inverts_and_its_figures_read_the_right_entries() {
        let cfg = OnlineCalibrationConfig {
            time_offset: true,
            imu_intrinsics: true,
            imu_g_sensitivity: true,
            ..Default::default()
        };
        let layout = CalibrationLayout::new(&cfg, 1);
        assert_eq!(layout.imu_dim(), 24);
        let truth = state();
        let d: Vec<f64> = (0..layout.dim())
            .map(|i| 1e-4 * (i as f64 + 1.0) * if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let mut est = truth.clone();
        for (var, o) in layout.blocks() {
            let neg: Vec<f64> = d[*o..*o + var.dim()].iter().map(|x| -x).collect();
            est.apply(*var, &neg);
        }
        let e = calibration_error(&layout, &est, &truth);
        for (i, (a, b)) in e.iter().zip(&d).enumerate() {
            assert!(
                (a - b).abs() < 1e-6 * (1.0 + b.abs()),
                "entry {i}: {a} vs {b}"
            );
        }
        let names = entry_names(&layout);
        assert_eq!(names[1], "imu.dw_10");
        let s = sample(&layout, 0.0, &est, &truth, &DMatrix::identity(25, 25));
        let f = figures(&names, &s);
        let largest = |idx: &[usize]| idx.iter().map(|&i| e[i].abs()).fold(0.0, f64::max);
        let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-12;
        assert!(close(f.gyro_scale, largest(&[0, 2, 5])));
        assert!(close(f.gyro_misalignment_rad, largest(&[1, 3, 4])));
        assert!(close(f.accel_scale, largest(&[6, 8, 11])));
        assert!(close(f.accel_misalignment_rad, largest(&[7, 9, 10])));
        let rot = (e[12] * e[12] + e[13] * e[13] + e[14] * e[14]).sqrt();
        assert!(close(f.gyro_rotation_deg, rot.to_degrees()));
        assert!(close(
            f.g_sensitivity,
            largest(&(15..24).collect::<Vec<_>>())
        ));
        assert!(f.rotation_deg.is_none() && f.focal_px.is_none());
    }
}
