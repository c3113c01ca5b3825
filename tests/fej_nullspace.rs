//! FEJ shown to do its job (issue #12 part 3): on the Jacobians the filter
//! really used over the first 20 s of `quick_loop` (msckf, run 0), the four
//! unobservable directions of VIO (global position and yaw) at each
//! feature's first clone satisfy `H·Φ·N ≈ 0` to rounding with first-estimate
//! Jacobians, and do not without them (see `estimator::observability` for
//! the formula). The observability-constrained Jacobians
//! (`measurement_jacobians = "observability_constrained"`) keep them to
//! rounding as well, and so does the ideal filter (`--jacobians-at-truth`),
//! at the true states. The Monte-Carlo effect of FEJ off on the NEES is in the
//! README's consistency section (`scenarios/quick_loop_no_fej.toml`).

use estimator::{MeasurementJacobians, Variant};
use testbed::runner::{self, EstimatorDriver, RunOptions};
use testbed::scenario::Scenario;

/// `(largest relative residual, features evaluated)` over 400 frames.
fn residual(fej: bool, jacobians: MeasurementJacobians) -> (f64, usize) {
    residual_with(fej, jacobians, &RunOptions::default())
}

fn residual_with(fej: bool, jacobians: MeasurementJacobians, options: &RunOptions) -> (f64, usize) {
    let mut sc = Scenario::builtin();
    sc.estimator.first_estimate_jacobians = fej;
    sc.estimator.measurement_jacobians = jacobians;
    let data = runner::simulate(&sc, 0).unwrap();
    let mut driver = EstimatorDriver::new(&sc, &data, Variant::Msckf, options, None);
    driver
        .estimator_mut()
        .expect("initialized")
        .enable_linearization_log(2000);
    for frame in data.frames.iter().take(400) {
        driver.step(&data, frame);
    }
    assert!(!driver.failed());
    let log = driver.estimator().unwrap().linearization_log().unwrap();
    log.nullspace_residual()
}

#[test]
fn fej_keeps_the_unobservable_directions_and_no_fej_does_not() {
    let (on, n_on) = residual(true, MeasurementJacobians::FirstEstimate);
    let (off, n_off) = residual(false, MeasurementJacobians::FirstEstimate);
    eprintln!(
        "H·Φ·N relative residual: FEJ on {on:.2e} ({n_on} features), FEJ off {off:.2e} ({n_off} features)"
    );
    assert!(n_on >= 1000 && n_off >= 1000, "{n_on} / {n_off} features");
    assert!(on < 1e-10, "FEJ on: {on:e}");
    assert!(off > 1e-5, "FEJ off: {off:e}");
}

/// The observability-constrained Jacobians (current estimates, constrained
/// to the first-estimate nullspace) keep the four directions exactly too,
/// although every Jacobian is evaluated at a pose that has moved since it
/// was cloned.
#[test]
fn observability_constrained_jacobians_keep_the_unobservable_directions() {
    let (oc, n) = residual(true, MeasurementJacobians::ObservabilityConstrained);
    eprintln!("H·Φ·N relative residual: observability-constrained {oc:.2e} ({n} features)");
    assert!(n >= 1000, "{n} features");
    assert!(oc < 1e-10, "observability-constrained: {oc:e}");
}

/// The ideal filter (`--jacobians-at-truth`: measurement Jacobians and `Φ`
/// at the true states) keeps them exactly at the truth, whatever the
/// filter's own FEJ setting says.
#[test]
fn the_ideal_filter_keeps_the_unobservable_directions_at_the_truth() {
    let ideal = RunOptions {
        jacobians_at_truth: true,
        ..Default::default()
    };
    let (t, n) = residual_with(false, MeasurementJacobians::FirstEstimate, &ideal);
    eprintln!("H·Φ·N relative residual: Jacobians at the true states {t:.2e} ({n} features)");
    assert!(n >= 1000, "{n} features");
    assert!(t < 1e-10, "at the true states: {t:e}");
}
