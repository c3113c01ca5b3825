//! Online calibration (issue #14) on `quick_loop` with a rough calibration:
//! each run's true camera differs from the nominal one the filter is told,
//! drawn per run with the magnitudes of `scenarios/vicon_loops_calib.toml`
//! (about 1° and 2 cm in the extrinsics, 10 ms in the time offset, 1 % in
//! the focal lengths, 2 px in the principal point, 1 % of the radial
//! distortion), and the filter's calibration prior has exactly those σ.
//! 8 runs per check.
//!
//! - Extrinsics and time offset estimated (their errors drawn): `msckf`,
//!   `full_loops` and `schmidt` pass the sharp pose-NEES check, their
//!   calibration NEES at the end lies inside its χ² band, rotation ≤ 0.1°,
//!   time offset ≤ 0.5 ms, translation below ¾ of the prior's error.
//! - Intrinsics and time offset: the same for `msckf`, focal length and
//!   principal point below a quarter of the prior's error.
//! - Everything at once: the calibration NEES is inside its band and every
//!   error shrinks as above, but on these 8 runs the pose NEES is above the
//!   band (`msckf` about 4.3 / 5.3 against 3). The test bounds it (< 6) so
//!   that it cannot silently grow, and does not call it consistent. On 20
//!   runs `msckf` is inside the band and passes the sharp check (3.13 /
//!   3.82; two of these 8 runs are overconfident even without calibration),
//!   `schmidt` fails it mildly (3.73), and the ideal filter with the true
//!   calibration keeps the excess, so it is not the linearization's
//!   (`reports/online_calibration/README.md`, section 1).
//! - Negative control, the same data with online calibration off: the pose
//!   NEES check fails (`msckf`, `schmidt`).
//! - Negative controls of the calibration NEES on both sides: a filter told
//!   every noise σ × 0.5 (overconfident) puts it above its band, σ × 2
//!   (underconfident) below.

mod common;

use common::describe;
use estimator::{OnlineCalibrationConfig, Variant};
use testbed::metrics::calibration::CalibrationInstant;
use testbed::runner::RunOptions;
use testbed::scenario::Scenario;
use testbed::summary::{EstimatorSummary, Summary};

const RUNS: u64 = 8;

/// Which calibration groups have errors and are estimated.
#[derive(Clone, Copy)]
struct Groups {
    extrinsics: bool,
    intrinsics: bool,
    time_offset: bool,
}

const EXTRINSICS_AND_TIME: Groups = Groups {
    extrinsics: true,
    intrinsics: false,
    time_offset: true,
};
const INTRINSICS_AND_TIME: Groups = Groups {
    extrinsics: false,
    intrinsics: true,
    time_offset: true,
};
const ALL: Groups = Groups {
    extrinsics: true,
    intrinsics: true,
    time_offset: true,
};

/// `quick_loop` with the errors of `g`, estimated online when `on`.
fn scenario(g: Groups, on: bool) -> Scenario {
    let mut sc = Scenario::builtin();
    let e = &mut sc.cameras[0].errors;
    if g.intrinsics {
        e.focal_length_sigma_px = 4.58;
        e.principal_point_sigma_px = 2.0;
        e.distortion_sigma = vec![2.8e-3, 7.5e-4, 1.0e-4, 1.0e-4];
    }
    if g.extrinsics {
        e.rotation_sigma_rad = 0.01;
        e.translation_sigma_m = 0.0115;
    }
    if g.time_offset {
        e.time_offset_sigma_s = 0.010;
    }
    sc.estimator.calibration = OnlineCalibrationConfig {
        extrinsics: on && g.extrinsics,
        extrinsic_rotation_sigma_rad: 0.01,
        extrinsic_translation_sigma_m: 0.0115,
        time_offset: on && g.time_offset,
        time_offset_sigma_s: 0.010,
        intrinsics: on && g.intrinsics,
        focal_length_sigma_px: 4.58,
        principal_point_sigma_px: 2.0,
        distortion_sigma: [2.8e-3, 7.5e-4, 1.0e-4, 1.0e-4],
        ..Default::default()
    };
    sc
}

fn monte_carlo(sc: &Scenario, variants: &[Variant], options: &RunOptions) -> Summary {
    common::monte_carlo_with(sc, variants, RUNS, options)
}

fn instants(e: &EstimatorSummary) -> (&CalibrationInstant, &CalibrationInstant) {
    let c = e.calibration.as_ref().expect("calibration summary");
    (
        c.prior.as_ref().expect("prior"),
        c.last.as_ref().expect("last"),
    )
}

/// The calibration's checks at the end of the runs: NEES inside its band,
/// rotation ≤ 0.1°, time offset ≤ 0.5 ms, translation below ¾ and focal
/// length and principal point below ¼ of the prior's mean error (each
/// where estimated).
fn check_calibration(e: &EstimatorSummary, d: &str) {
    let (prior, last) = instants(e);
    assert_eq!(last.consistent, Some(true), "calibration NEES: {d}");
    let m = &last.mean;
    if let Some(r) = m.rotation_deg {
        assert!(r <= 0.1, "rotation: {d}");
    }
    if let Some(t) = m.time_offset_ms {
        assert!(t <= 0.5, "time offset: {d}");
    }
    for (now, before, limit, what) in [
        (
            m.translation_mm,
            prior.mean.translation_mm,
            0.75,
            "translation",
        ),
        (m.focal_px, prior.mean.focal_px, 0.25, "focal"),
        (
            m.principal_point_px,
            prior.mean.principal_point_px,
            0.25,
            "principal point",
        ),
    ] {
        if let (Some(now), Some(before)) = (now, before) {
            assert!(now <= limit * before, "{what} {now} vs prior {before}: {d}");
        }
    }
}

#[test]
fn extrinsics_and_time_offset_online_restore_consistency() {
    let variants = [Variant::Msckf, Variant::FullLoops, Variant::Schmidt];
    let s = monte_carlo(
        &scenario(EXTRINSICS_AND_TIME, true),
        &variants,
        &RunOptions::default(),
    );
    for v in variants {
        let e = &s.estimators[v.id()];
        let d = describe(v.id(), e);
        println!("{d}");
        assert_eq!(e.diverged_runs, 0, "{d}");
        assert_eq!(e.nees_consistent, Some(true), "{d}");
        check_calibration(e, &d);
    }
}

#[test]
fn intrinsics_and_time_offset_online_restore_consistency() {
    let s = monte_carlo(
        &scenario(INTRINSICS_AND_TIME, true),
        &[Variant::Msckf],
        &RunOptions::default(),
    );
    let e = &s.estimators["msckf"];
    let d = describe("msckf", e);
    println!("{d}");
    assert_eq!(e.diverged_runs, 0, "{d}");
    assert_eq!(e.nees_consistent, Some(true), "{d}");
    check_calibration(e, &d);
}

#[test]
fn everything_online_calibrates_and_bounds_the_known_overconfidence() {
    let variants = [Variant::Msckf, Variant::Schmidt];
    let s = monte_carlo(&scenario(ALL, true), &variants, &RunOptions::default());
    for v in variants {
        let e = &s.estimators[v.id()];
        let d = describe(v.id(), e);
        println!("{d}");
        assert_eq!(e.diverged_runs, 0, "{d}");
        check_calibration(e, &d);
        // The documented finding: above the band, bounded.
        assert!(e.nees_pos < 6.0 && e.nees_ori < 6.0, "{d}");
    }
}

#[test]
fn without_online_calibration_the_same_data_is_inconsistent() {
    let variants = [Variant::Msckf, Variant::Schmidt];
    let s = monte_carlo(&scenario(ALL, false), &variants, &RunOptions::default());
    for v in variants {
        let e = &s.estimators[v.id()];
        let d = describe(v.id(), e);
        println!("{d}");
        assert!(e.calibration.is_none(), "{d}");
        assert!(
            e.diverged_runs > 0
                || (e.nees_consistent == Some(false) && e.nees_pos > e.nees_band[1]),
            "{d}"
        );
    }
}

#[test]
fn calibration_nees_catches_a_wrong_noise_on_both_sides() {
    let sc = scenario(EXTRINSICS_AND_TIME, true);
    for (k, above) in [(0.5, true), (2.0, false)] {
        let options = RunOptions {
            filter_noise_scale: k,
            ..Default::default()
        };
        let s = monte_carlo(&sc, &[Variant::Msckf], &options);
        let e = &s.estimators["msckf"];
        let d = describe("msckf", e);
        println!("K = {k}: {d}");
        let (_, last) = instants(e);
        let band = last.band.expect("band");
        assert_eq!(last.consistent, Some(false), "K = {k}: {d}");
        if above {
            assert!(last.nees > band.upper, "K = {k}: {d}");
        } else {
            assert!(last.nees < band.lower, "K = {k}: {d}");
        }
    }
}

/// `vicon_loops_calib.toml` is `vicon_loops.toml` plus its calibration
/// errors, `[estimator.calibration]` and the pixel-metric refinement of the
/// triangulated points that estimating the intrinsics asks for
/// (`triangulation.pixel_gauss_newton_iterations`), nothing else (so the
/// two reports compare like with like, and a change to one cannot silently
/// miss the other).
#[test]
fn vicon_loops_calib_is_vicon_loops_plus_calibration() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let base = Scenario::load(&dir.join("vicon_loops.toml")).expect("vicon_loops");
    let mut calib = Scenario::load(&dir.join("vicon_loops_calib.toml")).expect("vicon_loops_calib");
    assert!(calib.estimator.calibration.extrinsics);
    assert!(
        calib
            .cameras
            .iter()
            .all(|c| c.errors.rotation_sigma_rad > 0.0)
    );
    for c in &mut calib.cameras {
        c.errors = Default::default();
    }
    calib.estimator.calibration = OnlineCalibrationConfig::default();
    assert_eq!(
        calib.estimator.triangulation.pixel_gauss_newton_iterations,
        10
    );
    calib.estimator.triangulation.pixel_gauss_newton_iterations = 0;
    calib.name = base.name.clone();
    calib.description = base.description.clone();
    assert_eq!(calib.to_toml_string(), base.to_toml_string());
}
