//! `calib_degenerate` (issue #14's degenerate motion): planar, yaw-only,
//! constant-velocity straights, mono; 5 runs.
//!
//! The scenario linearizes at the current estimates
//! (`first_estimate_jacobians = false`): both first-estimate schemes invent
//! information on this motion (`reports/online_calibration/README.md`,
//! section 3).
//!
//! - **With a perfect calibration** msckf, full_loops and schmidt are
//!   inside the band and pass the sharp check. On the same data the default
//!   first-estimate Jacobians are grossly overconfident (position NEES above
//!   twice the band's top: the negative control on that side), and the
//!   filter told every noise σ × 1.5 fails the sharp check from below (the
//!   control on the other side: its NEES, 1.2-1.7, sits at the bottom of
//!   five runs' wide band).
//! - **With the rough calibration estimated online** (the scenario as
//!   shipped) the three filters are inside the band, full_loops and schmidt
//!   pass the sharp check, the calibration NEES is inside its band at 60 s
//!   and at the end, and the calibration entries end within 3σ of the truth
//!   (at most one of each filter's 75 beyond 3σ, none beyond 4σ). msckf,
//!   which drifts without loop closures, is not held to the sharp check
//!   (20 runs: 4.11 inside [2.02, 4.16], sharp check failed). Negative
//!   controls on the same data: the observability-constrained Jacobians
//!   (the scenario's choice before session 20) are overconfident, position
//!   NEES above the band's top; the first-estimate ones above twice its top;
//!   and the filter told σ × 1.5 fails the sharp check from below.

mod common;

use estimator::{MeasurementJacobians, Variant};
use testbed::runner::{RunOptions, RunResult};
use testbed::scenario::Scenario;
use testbed::summary::{self, Summary};

const RUNS: u64 = 5;
const ALL: [Variant; 3] = [Variant::Msckf, Variant::FullLoops, Variant::Schmidt];
const KEYFRAME_FILTERS: [Variant; 2] = [Variant::FullLoops, Variant::Schmidt];

/// The shipped scenario with first-estimate Jacobians (the default) instead.
fn first_estimate(sc: &Scenario) -> Scenario {
    let mut fej = sc.clone();
    fej.estimator.first_estimate_jacobians = true;
    fej.estimator.measurement_jacobians = MeasurementJacobians::FirstEstimate;
    fej
}

/// The shipped scenario with observability-constrained Jacobians instead.
fn constrained(sc: &Scenario) -> Scenario {
    let mut oc = sc.clone();
    oc.estimator.first_estimate_jacobians = true;
    oc.estimator.measurement_jacobians = MeasurementJacobians::ObservabilityConstrained;
    oc
}

/// The filter told every noise σ × 1.5.
fn underconfident() -> RunOptions {
    RunOptions {
        filter_noise_scale: 1.5,
        ..Default::default()
    }
}

/// Five runs' band is too wide to catch a 2.25x covariance (its NEES
/// sits in the band's lower half: 1.2-1.7 with a perfect calibration,
/// 1.5-2.6 with the calibration online, whose prior σ is not scaled); the
/// sharp check does, and both NEES below their expected 3 say it fails
/// on the underconfident side.
fn assert_underconfident(s: &Summary, label: &str) {
    for v in ALL {
        let u = &s.estimators[v.id()];
        assert!(
            u.nees_consistent == Some(false) && u.nees_pos < 3.0 && u.nees_ori < 3.0,
            "{label}, σ x 1.5 must be underconfident: {}",
            common::describe(v.id(), u)
        );
    }
}

#[test]
fn at_the_current_estimates_degenerate_motion_is_consistent_and_fej_is_not() {
    let mut sc = common::scenario("calib_degenerate");
    assert!(!sc.estimator.first_estimate_jacobians);
    for c in &mut sc.cameras {
        c.errors = Default::default();
    }
    sc.estimator.calibration = Default::default();
    let shipped = common::monte_carlo(&sc, &ALL, RUNS);
    let fej = common::monte_carlo(&first_estimate(&sc), &ALL, RUNS);
    let under = common::monte_carlo_with(&sc, &ALL, RUNS, &underconfident());
    common::print_summary("current estimates", &shipped);
    common::print_summary("first estimate", &fej);
    common::print_summary("current estimates, noise x1.5", &under);
    for v in ALL {
        let (s, f) = (&shipped.estimators[v.id()], &fej.estimators[v.id()]);
        let d = common::describe(v.id(), s);
        assert_eq!(s.diverged_runs, 0, "{d}");
        assert!(common::inside_band(s), "current estimates {d}");
        assert_eq!(s.nees_consistent, Some(true), "current estimates {d}");
        assert!(
            f.nees_pos > 2.0 * f.nees_band[1],
            "first estimate must be overconfident: {}",
            common::describe(v.id(), f)
        );
    }
    assert_underconfident(&under, "perfect calibration");
}

/// Each estimator's calibration entries at the end of every run, as
/// `error / σ`.
fn normalized_calibration_errors(results: &[RunResult], id: &str) -> Vec<f64> {
    results
        .iter()
        .flat_map(|r| r.estimators.iter().filter(move |(e, _)| e == id))
        .flat_map(|(_, m)| {
            let last = m
                .calibration
                .as_ref()
                .and_then(|c| c.last.as_ref())
                .expect("calibration at the end");
            last.error
                .iter()
                .zip(&last.sigma)
                .map(|(e, s)| e / s)
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn with_online_calibration_the_filters_and_the_calibration_stay_consistent() {
    let sc = common::scenario("calib_degenerate");
    assert!(sc.estimator.calibration.extrinsics && sc.estimator.calibration.intrinsics);
    let results = common::run_results(&sc, &ALL, RUNS, &RunOptions::default());
    let shipped = summary::summarize(&results);
    let oc = common::monte_carlo(&constrained(&sc), &ALL, RUNS);
    let fej = common::monte_carlo(&first_estimate(&sc), &KEYFRAME_FILTERS, RUNS);
    let under = common::monte_carlo_with(&sc, &ALL, RUNS, &underconfident());
    common::print_summary("current estimates", &shipped);
    common::print_summary("constrained", &oc);
    common::print_summary("first estimate", &fej);
    common::print_summary("current estimates, noise x1.5", &under);
    for v in ALL {
        let s = &shipped.estimators[v.id()];
        let d = common::describe(v.id(), s);
        assert_eq!(s.diverged_runs, 0, "{d}");
        assert!(common::inside_band(s), "current estimates {d}");
        if v != Variant::Msckf {
            assert_eq!(s.nees_consistent, Some(true), "current estimates {d}");
        }
        let c = s.calibration.as_ref().expect("calibration summary");
        for (when, instant) in [("at 60 s", &c.early), ("at the end", &c.last)] {
            let i = instant.as_ref().expect("calibration instant");
            assert_eq!(i.consistent, Some(true), "calibration NEES {when}: {d}");
        }
        let z = normalized_calibration_errors(&results, v.id());
        assert_eq!(z.len(), RUNS as usize * c.names.len());
        let beyond_3 = z.iter().filter(|z| z.abs() > 3.0).count();
        let largest = z.iter().fold(0.0_f64, |m, z| m.max(z.abs()));
        assert!(
            beyond_3 <= 1 && largest <= 4.0,
            "{}: {beyond_3} of {} calibration entries beyond 3σ at the end, the largest {largest:.2}σ",
            v.id(),
            z.len()
        );
        let o = &oc.estimators[v.id()];
        assert!(
            o.nees_pos > o.nees_band[1],
            "constrained must be overconfident: {}",
            common::describe(v.id(), o)
        );
    }
    for v in KEYFRAME_FILTERS {
        let f = &fej.estimators[v.id()];
        assert!(
            f.nees_pos > 2.0 * f.nees_band[1],
            "first estimate must be overconfident: {}",
            common::describe(v.id(), f)
        );
    }
    assert_underconfident(&under, "calibration online");
}
