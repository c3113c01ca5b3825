//! `calib_degenerate` (issue #14's degenerate motion): planar, yaw-only,
//! constant-velocity straights, mono; 5 runs.
//!
//! - **With a perfect calibration** the scenario's observability-constrained
//!   Jacobians (current estimates, constrained to the first-estimate
//!   nullspace; `measurement_jacobians = "observability_constrained"`) keep
//!   msckf, full_loops and schmidt inside the band. On the same data the
//!   default first-estimate Jacobians are grossly overconfident (position
//!   NEES above twice the band's top: the negative control on that side),
//!   and the constrained filter told every noise σ × 1.5 fails the sharp
//!   check from below (the control on the other side: its NEES, 1.3-1.5,
//!   sits at the bottom of five runs' wide band). The constrained filters
//!   pass the band and the sharp check.
//! - **With the rough calibration estimated online** (the scenario as
//!   shipped) the constrained filters keep a milder excess (10 runs:
//!   position NEES 5.5 / 6.3 / 7.9 against the band's 4.70), against 44-54
//!   with first-estimate Jacobians. The ideal filter on the same data (every
//!   Jacobian at the true states and the true calibration,
//!   `--jacobians-at-truth`; residuals and means the filter's) brings the
//!   keyframe filters inside the band, so what is left is information the
//!   linearization at the estimates invents, not the motion's and not the
//!   calibration's (`reports/online_calibration/README.md`, section 3). The
//!   test pins the ideal filters inside the band, the first-estimate ones
//!   above twice its top, and bounds the shipped ones below that (so the
//!   excess cannot silently grow; they are not called consistent).
//!   `msckf` is left out of the ideal check: without loop closures its
//!   estimate drifts far enough that Jacobians at the true poses with a
//!   point triangulated at the drifted estimate are no clean ideal filter
//!   (the report has the figures with the true landmark too).

mod common;

use estimator::{MeasurementJacobians, Variant};
use testbed::runner::RunOptions;
use testbed::scenario::Scenario;

const RUNS: u64 = 5;
const ALL: [Variant; 3] = [Variant::Msckf, Variant::FullLoops, Variant::Schmidt];
const KEYFRAME_FILTERS: [Variant; 2] = [Variant::FullLoops, Variant::Schmidt];

/// The shipped scenario with first-estimate measurement Jacobians instead.
fn first_estimate(sc: &Scenario) -> Scenario {
    let mut fej = sc.clone();
    fej.estimator.measurement_jacobians = MeasurementJacobians::FirstEstimate;
    fej
}

#[test]
fn constrained_jacobians_keep_degenerate_motion_consistent_and_fej_does_not() {
    let mut sc = common::scenario("calib_degenerate");
    assert_eq!(
        sc.estimator.measurement_jacobians,
        MeasurementJacobians::ObservabilityConstrained
    );
    for c in &mut sc.cameras {
        c.errors = Default::default();
    }
    sc.estimator.calibration = Default::default();
    let constrained = common::monte_carlo(&sc, &ALL, RUNS);
    let fej = common::monte_carlo(&first_estimate(&sc), &ALL, RUNS);
    let wide = RunOptions {
        filter_noise_scale: 1.5,
        ..Default::default()
    };
    let under = common::monte_carlo_with(&sc, &ALL, RUNS, &wide);
    common::print_summary("constrained", &constrained);
    common::print_summary("first estimate", &fej);
    common::print_summary("constrained, noise x1.5", &under);
    for v in ALL {
        let (c, f, u) = (
            &constrained.estimators[v.id()],
            &fej.estimators[v.id()],
            &under.estimators[v.id()],
        );
        assert_eq!(c.diverged_runs, 0, "{}", common::describe(v.id(), c));
        assert!(
            common::inside_band(c),
            "constrained {}",
            common::describe(v.id(), c)
        );
        assert_eq!(
            c.nees_consistent,
            Some(true),
            "constrained {}",
            common::describe(v.id(), c)
        );
        assert!(
            f.nees_pos > 2.0 * f.nees_band[1],
            "first estimate must be overconfident: {}",
            common::describe(v.id(), f)
        );
        // Five runs' band is too wide to catch a 2.25x covariance (its
        // NEES 1.3-1.5 sits at the band's bottom); the sharp check does.
        assert!(
            u.nees_consistent == Some(false) && u.nees_pos < 2.0 && u.nees_ori < 2.0,
            "σ x 1.5 must be underconfident: {}",
            common::describe(v.id(), u)
        );
    }
}

#[test]
fn with_online_calibration_the_excess_left_is_the_linearization_point() {
    let sc = common::scenario("calib_degenerate");
    assert!(sc.estimator.calibration.extrinsics && sc.estimator.calibration.intrinsics);
    let ideal = common::monte_carlo_ideal(&sc, &KEYFRAME_FILTERS, RUNS);
    let shipped = common::monte_carlo(&sc, &ALL, RUNS);
    let fej = common::monte_carlo(&first_estimate(&sc), &KEYFRAME_FILTERS, RUNS);
    common::print_summary("ideal", &ideal);
    common::print_summary("constrained", &shipped);
    common::print_summary("first estimate", &fej);
    for v in KEYFRAME_FILTERS {
        let i = &ideal.estimators[v.id()];
        assert_eq!(i.diverged_runs, 0, "{}", common::describe(v.id(), i));
        assert!(
            common::inside_band(i),
            "ideal {}",
            common::describe(v.id(), i)
        );
        let f = &fej.estimators[v.id()];
        assert!(
            f.nees_pos > 2.0 * f.nees_band[1],
            "first estimate must be overconfident: {}",
            common::describe(v.id(), f)
        );
    }
    for v in ALL {
        let s = &shipped.estimators[v.id()];
        assert_eq!(s.diverged_runs, 0, "{}", common::describe(v.id(), s));
        assert!(
            s.nees_pos < 2.0 * s.nees_band[1] && s.nees_ori < 2.0 * s.nees_band[1],
            "constrained, calibration online: {}",
            common::describe(v.id(), s)
        );
    }
}
