//! `phone_imu` (issue #12 part 8): `quick_loop` with a phone-grade IMU (all
//! four noise figures 10x the EuRoC ADIS16448's), 10 runs.
//!
//! - With first-estimate Jacobians (OpenVINS' FEJ, our default) a clone moves
//!   about 1 cm from its first estimate before it leaves the window, the
//!   Jacobians are that far off, and msckf and schmidt become overconfident:
//!   their position NEES leaves the 10-run band (the negative control).
//! - With the scenario's observability-constrained Jacobians (current
//!   estimates, constrained to the first-estimate nullspace) msckf and
//!   schmidt are inside the band and pass the sharp check, on the same data.
//! - Schmidt, which ignores information, is no less conservative than
//!   full_loops.
//!
//! These are the checks on these 10 runs. On 30 runs msckf stays
//! consistent, but schmidt's position NEES is 4.45 and full_loops' 5.98
//! (band 3.94): with loop closures both keyframe filters stay overconfident
//! at this IMU noise. The cause is where they linearize:
//! - the second test runs the *ideal* filter on the same data, every
//!   Jacobian (measurement and `Φ`) at the true states
//!   (`--jacobians-at-truth`; residuals and means stay the filter's): msckf,
//!   schmidt and full_loops are then all inside the band and pass the sharp
//!   check, while the real full_loops is above it
//!   (`reports/phone_imu/README.md`).

mod common;

use common::describe;
use estimator::{MeasurementJacobians, Variant};

const RUNS: u64 = 10;

#[test]
fn constrained_jacobians_make_the_phone_imu_consistent_and_fej_does_not() {
    let constrained = common::scenario("phone_imu");
    assert_eq!(
        constrained.estimator.measurement_jacobians,
        MeasurementJacobians::ObservabilityConstrained
    );
    let mut fej = constrained.clone();
    fej.estimator.measurement_jacobians = MeasurementJacobians::FirstEstimate;

    let s = common::monte_carlo(
        &constrained,
        &[Variant::Msckf, Variant::Schmidt, Variant::FullLoops],
        RUNS,
    );
    let c = common::monte_carlo(&fej, &[Variant::Msckf, Variant::Schmidt], RUNS);
    common::print_summary("constrained", &s);
    common::print_summary("first estimate", &c);
    for id in ["msckf", "schmidt"] {
        let e = &s.estimators[id];
        assert!(common::inside_band(e), "constrained {}", describe(id, e));
        assert_eq!(
            e.nees_consistent,
            Some(true),
            "constrained {}",
            describe(id, e)
        );
        let f = &c.estimators[id];
        assert!(
            f.nees_pos > f.nees_band[1],
            "first estimate must be overconfident: {}",
            describe(id, f)
        );
    }
    let (sch, full) = (&s.estimators["schmidt"], &s.estimators["full_loops"]);
    assert!(
        sch.nees_pos <= full.nees_pos,
        "schmidt {} / full_loops {}",
        describe("schmidt", sch),
        describe("full_loops", full)
    );
}

/// The ideal filter (measurement Jacobians and `Φ` at the true states) on
/// the same 10 runs: msckf, schmidt and full_loops inside the band and
/// consistent by the sharp check; the real full_loops, linearized at its
/// estimates, above the band (the negative control: the excess is the
/// linearization point's).
#[test]
fn jacobians_at_the_true_states_make_the_filters_consistent() {
    let sc = common::scenario("phone_imu");
    let variants = [Variant::Msckf, Variant::Schmidt, Variant::FullLoops];
    let ideal = common::monte_carlo_ideal(&sc, &variants, RUNS);
    let real = common::monte_carlo(&sc, &[Variant::FullLoops], RUNS);
    for (id, e) in &ideal.estimators {
        eprintln!("at the true states: {}", describe(id, e));
    }
    let r = &real.estimators["full_loops"];
    eprintln!("at the estimates: {}", describe("full_loops", r));
    for id in ["msckf", "schmidt", "full_loops"] {
        let e = &ideal.estimators[id];
        assert!(
            common::inside_band(e),
            "at the true states {}",
            describe(id, e)
        );
        assert_eq!(
            e.nees_consistent,
            Some(true),
            "at the true states {}",
            describe(id, e)
        );
    }
    assert!(
        r.nees_pos > r.nees_band[1],
        "full_loops at its estimates must be overconfident: {}",
        describe("full_loops", r)
    );
}
