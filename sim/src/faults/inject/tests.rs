//! Each fault's statistics against its configuration, determinism, and the
//! clean pass-through, on synthetic streams (no simulation needed).

use nalgebra::{Vector2, Vector3};

use super::*;
use crate::camera::FeatureMeasurement;
use crate::faults::FaultWindow;

const IMU_PERIOD_NS: i64 = 5_000_000;
const CAM_PERIOD_NS: i64 = 50_000_000;

fn imu(n: usize) -> Vec<ImuSample> {
    (0..n)
        .map(|k| ImuSample {
            t_ns: k as i64 * IMU_PERIOD_NS,
            gyro: Vector3::new(k as f64, 0.1, 0.2),
            accel: Vector3::new(0.0, 0.0, 9.81),
        })
        .collect()
}

/// `n` instants of `cams` cameras, 3 features each.
fn frames(n: usize, cams: usize) -> Vec<FeatureFrame> {
    let mut v = Vec::new();
    for k in 0..n {
        for c in 0..cams {
            v.push(FeatureFrame {
                t_ns: k as i64 * CAM_PERIOD_NS,
                camera: c,
                features: (0..3)
                    .map(|i| FeatureMeasurement {
                        landmark_id: i,
                        uv: Vector2::new(k as f64, i as f64),
                    })
                    .collect(),
                wrong_associations: Vec::new(),
                dynamic_observations: Vec::new(),
            });
        }
    }
    v
}

fn count(log: &[InjectedFault], class: FaultClass) -> usize {
    log.iter().filter(|f| f.class == class).count()
}

/// `|k - n p| <= 4 sqrt(n p (1 - p))` (plus one for the rounding).
fn assert_binomial(k: usize, n: usize, p: f64, what: &str) {
    let mean = n as f64 * p;
    let sd = (mean * (1.0 - p)).sqrt();
    eprintln!(
        "{what}: {k} of {n}, expected {mean:.1} ± {:.1} (4σ)",
        4.0 * sd
    );
    assert!(
        (k as f64 - mean).abs() <= 4.0 * sd + 1.0,
        "{what}: {k} of {n}, expected {mean:.1} ± {:.1}",
        4.0 * sd
    );
}

/// `(s² / σ², 4 sqrt(2 / n))`.
fn chi2_ratio(x: &[f64], sigma: f64) -> (f64, f64) {
    let n = x.len() as f64;
    let ratio = x.iter().map(|v| v * v).sum::<f64>() / (n * sigma * sigma);
    (ratio, 4.0 * (2.0 / n).sqrt())
}

/// The sample variance of `x` (mean known zero) against σ²: `n s² / σ² ~ χ²(n)`,
/// within 4 of its standard deviations `sqrt(2 n)`.
fn assert_chi2_std(x: &[f64], sigma: f64, what: &str) {
    let (ratio, tol) = chi2_ratio(x, sigma);
    eprintln!(
        "{what}: s²/σ² = {ratio:.4} over {} draws, tolerance ±{tol:.4}",
        x.len()
    );
    assert!(
        (ratio - 1.0).abs() <= tol,
        "{what}: s²/σ² = {ratio:.4}, tolerance ±{tol:.4}"
    );
}

#[test]
fn no_faults_delivers_the_clean_streams() {
    let cfg = FaultsConfig::default();
    let s = imu(5000);
    let f = frames(500, 2);
    let (si, li) = inject_imu(&s, &cfg, 7);
    let (sf, lf) = inject_camera(&f, &cfg, 7);
    assert_eq!(si, s);
    assert_eq!(sf, f);
    assert!(li.is_empty() && lf.is_empty());
}

#[test]
fn imu_dropout_windows_are_exactly_empty() {
    let cfg = FaultsConfig {
        imu_dropouts: vec![
            FaultWindow {
                start_s: 1.0,
                duration_s: 0.5,
            },
            FaultWindow {
                start_s: 3.0,
                duration_s: 0.0125,
            },
        ],
        ..Default::default()
    };
    let s = imu(1000);
    let (out, log) = inject_imu(&s, &cfg, 1);
    let inside = |t: i64| cfg.imu_dropouts.iter().any(|w| w.contains_ns(t));
    assert!(out.iter().all(|m| !inside(m.t_ns)));
    let expected: Vec<i64> = s.iter().map(|m| m.t_ns).filter(|t| !inside(*t)).collect();
    assert_eq!(out.iter().map(|m| m.t_ns).collect::<Vec<_>>(), expected);
    // 0.5 s at 200 Hz = 100 samples, 12.5 ms = 3 samples (3.0, 3.005, 3.010).
    assert_eq!(count(&log, FaultClass::ImuDropout), 103);
    assert_eq!(out.len(), 1000 - 103);
}

#[test]
fn imu_jitter_has_the_configured_std() {
    let sigma = 1e-3;
    let cfg = FaultsConfig {
        imu_jitter_s: sigma,
        ..Default::default()
    };
    let s = imu(20_000);
    for seed in 2..8 {
        let (out, _) = inject_imu(&s, &cfg, seed);
        assert_eq!(out.len(), s.len());
        let d: Vec<f64> = out
            .iter()
            .zip(&s)
            .map(|(o, c)| (o.t_ns - c.t_ns) as f64 * 1e-9)
            .collect();
        assert_chi2_std(&d, sigma, "IMU jitter");
        // Negative control: a σ 10% off is refused by the same check.
        let (ratio, tol) = chi2_ratio(&d, 1.1 * sigma);
        assert!((ratio - 1.0).abs() > tol, "10% wrong σ passed: {ratio}");
    }
}

#[test]
fn imu_duplicates_out_of_order_and_non_finite_counts() {
    let n = 20_000;
    let s = imu(n);
    // Duplicates: each sample twice with probability r, adjacent and equal.
    let r = 0.05;
    let cfg = FaultsConfig {
        imu_duplicate_rate: r,
        ..Default::default()
    };
    let (out, log) = inject_imu(&s, &cfg, 3);
    let dups = count(&log, FaultClass::ImuDuplicate);
    assert_binomial(dups, n, r, "duplicates");
    assert_eq!(out.len(), n + dups);
    assert_eq!(out.windows(2).filter(|w| w[0] == w[1]).count(), dups);
    // Out of order: a swap hits r / (1 + r) of the samples; every swap is one
    // decreasing stamp in the delivered stream.
    let cfg = FaultsConfig {
        imu_out_of_order_rate: r,
        ..Default::default()
    };
    let (out, log) = inject_imu(&s, &cfg, 4);
    let swaps = count(&log, FaultClass::ImuOutOfOrder);
    assert_binomial(swaps, n, r / (1.0 + r), "swaps");
    assert_eq!(out.len(), n);
    assert_eq!(
        out.windows(2).filter(|w| w[1].t_ns < w[0].t_ns).count(),
        swaps
    );
    // Non-finite: one component of a fraction r of the samples.
    let cfg = FaultsConfig {
        imu_non_finite_rate: r,
        ..Default::default()
    };
    let (out, log) = inject_imu(&s, &cfg, 5);
    let bad = count(&log, FaultClass::ImuNonFinite);
    assert_binomial(bad, n, r, "non-finite");
    let finite = |m: &ImuSample| m.gyro.iter().chain(m.accel.iter()).all(|v| v.is_finite());
    assert_eq!(out.iter().filter(|m| !finite(m)).count(), bad);
    assert!(out.iter().all(|m| {
        m.gyro
            .iter()
            .chain(m.accel.iter())
            .filter(|v| !v.is_finite())
            .count()
            <= 1
    }));
}

#[test]
fn camera_random_drops_bursts_windows_jitter_and_featureless() {
    let n = 20_000;
    let f = frames(n, 2);
    // Random drops of whole instants.
    let r = 0.1;
    let cfg = FaultsConfig {
        camera_drop_rate: r,
        ..Default::default()
    };
    let (out, log) = inject_camera(&f, &cfg, 6);
    let dropped = count(&log, FaultClass::CameraDropRandom);
    assert_eq!(dropped % 2, 0, "both cameras of an instant go together");
    assert_binomial(dropped / 2, n, r, "random drops");
    assert_eq!(out.len(), 2 * n - dropped);
    // Bursts: every burst exactly L instants; their number ≈ rate · time outside bursts.
    let (rate, l) = (0.5, 7);
    let cfg = FaultsConfig {
        camera_burst_rate_hz: rate,
        camera_burst_frames: l,
        ..Default::default()
    };
    let (_, log) = inject_camera(&f, &cfg, 7);
    let mut lengths = std::collections::BTreeMap::<String, usize>::new();
    for e in log.iter().filter(|e| e.sensor == FaultSensor::Camera(0)) {
        assert_eq!(e.class, FaultClass::CameraDropBurst);
        let id = e.detail.split(',').next().unwrap().to_string();
        *lengths.entry(id).or_default() += 1;
    }
    let bursts = lengths.len();
    let last = lengths.values().last().copied();
    assert!(
        lengths.values().rev().skip(1).all(|&k| k == l) && last <= Some(l),
        "burst lengths {lengths:?}"
    );
    let dt = CAM_PERIOD_NS as f64 * 1e-9;
    let p = 1.0 - (-rate * dt).exp();
    // Renewal: a geometric wait (mean 1/p instants, the start included),
    // then L - 1 instants that cannot start a burst.
    let expected = n as f64 * p / (1.0 + p * (l - 1) as f64);
    eprintln!(
        "bursts: {bursts}, expected {expected:.1} ± {:.1}",
        4.0 * expected.sqrt()
    );
    assert!(
        (bursts as f64 - expected).abs() <= 4.0 * expected.sqrt() + 1.0,
        "{bursts} bursts, expected {expected:.1}"
    );
    // Windows: exactly empty; featureless frames present without features; jitter σ.
    let sigma = 2e-3;
    let cfg = FaultsConfig {
        camera_drop_windows: vec![FaultWindow {
            start_s: 10.0,
            duration_s: 2.0,
        }],
        featureless_windows: vec![FaultWindow {
            start_s: 20.0,
            duration_s: 1.0,
        }],
        camera_jitter_s: sigma,
        ..Default::default()
    };
    let (out, log) = inject_camera(&f, &cfg, 8);
    assert_eq!(count(&log, FaultClass::CameraDropWindow), 2 * 40);
    assert_eq!(count(&log, FaultClass::Featureless), 2 * 20);
    assert_eq!(out.len(), 2 * n - 80);
    let clean_t = |e: &InjectedFault| f[e.index].t_ns;
    for e in &log {
        assert_eq!(clean_t(e), e.t_ns);
    }
    let mut jitter = Vec::new();
    for e in log.iter().filter(|e| e.class == FaultClass::CameraJitter) {
        let ns: i64 = e.detail.split(' ').next().unwrap().parse().unwrap();
        if e.sensor == FaultSensor::Camera(0) {
            jitter.push(ns as f64 * 1e-9);
        }
    }
    let dark = out.iter().filter(|d| d.features.is_empty()).count();
    assert_eq!(dark, 40);
    // Nothing delivered from inside the drop window (by clean stamp).
    let delivered: Vec<usize> = log
        .iter()
        .filter(|e| e.class == FaultClass::CameraDropWindow)
        .map(|e| e.index)
        .collect();
    assert!(delivered.iter().all(|&i| (200..240).contains(&(i / 2))));
    assert_chi2_std(&jitter, sigma, "camera jitter");
}

#[test]
fn same_seed_same_faults() {
    let cfg = FaultsConfig {
        imu_dropouts: vec![FaultWindow {
            start_s: 2.0,
            duration_s: 0.3,
        }],
        imu_jitter_s: 2e-4,
        imu_duplicate_rate: 0.01,
        imu_out_of_order_rate: 0.01,
        imu_non_finite_rate: 0.01,
        camera_drop_rate: 0.05,
        camera_burst_rate_hz: 0.2,
        camera_burst_frames: 4,
        camera_jitter_s: 1e-3,
        ..Default::default()
    };
    let (s, f) = (imu(4000), frames(400, 2));
    let a = (inject_imu(&s, &cfg, 11), inject_camera(&f, &cfg, 12));
    let b = (inject_imu(&s, &cfg, 11), inject_camera(&f, &cfg, 12));
    // NaN != NaN: compare the bits through the CSV-like debug text.
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
    let c = (inject_imu(&s, &cfg, 13), inject_camera(&f, &cfg, 14));
    assert_ne!(format!("{a:?}"), format!("{c:?}"));
}
