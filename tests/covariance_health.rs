//! Covariance health on a long run (issue #12 part 6): the whole 13-minute
//! `vicon_loops` (1.2 km, about 380 keyframes and thousands of loop-closure
//! updates) in all four modes. At every frame the estimator's always-on
//! O(dim) check (`Covariance::check_health`: finite, symmetric `P_AA`,
//! positive diagonal) must pass — a failure ends the run with
//! "covariance unhealthy" — and the test repeats it; every
//! `EIGEN_EVERY` frames the whole covariance is assembled (`to_dense`) and
//! its smallest eigenvalue must be ≥ −1e-9 of its largest diagonal entry,
//! its asymmetry ≤ 1e-9 of it.
//!
//! Long (about 15 CPU-minutes, full_loops' O(n²) updates and the dense
//! eigenvalue checks dominate), so ignored:
//! `cargo test --release --test covariance_health -- --ignored --nocapture`.
//! The CI-sized version is `tests/covariance_psd.rs` (90 s, a dense check at
//! every frame).

mod common;

use estimator::Variant;
use testbed::runner::{self, RunOptions};

/// Frames between two dense eigenvalue checks.
const EIGEN_EVERY: usize = 500;

#[test]
#[ignore = "long: the whole vicon_loops in four modes"]
fn covariance_stays_healthy_over_the_whole_vicon_loops() {
    let scenario = common::scenario("vicon_loops");
    let data = runner::simulate(&scenario, 0).unwrap();
    for v in Variant::ALL {
        let mut frames = 0usize;
        let mut dense_checks = 0usize;
        let mut worst_eig = f64::INFINITY;
        let mut worst_asym: f64 = 0.0;
        let trace = runner::run_estimator_observed(
            &scenario,
            &data,
            v,
            &RunOptions::default(),
            &mut |est| {
                let cov = est.covariance().expect("initialized");
                if let Err(e) = cov.check_health() {
                    panic!("{} frame {frames}: {e}", v.id());
                }
                if frames.is_multiple_of(EIGEN_EVERY) {
                    let p = cov.to_dense();
                    let scale = p.diagonal().max().max(1e-300);
                    let asym = (&p - p.transpose()).abs().max() / scale;
                    let eig = p.symmetric_eigen().eigenvalues.min() / scale;
                    worst_eig = worst_eig.min(eig);
                    worst_asym = worst_asym.max(asym);
                    dense_checks += 1;
                }
                frames += 1;
            },
        );
        let stats = trace.stats.clone().unwrap_or_default();
        eprintln!(
            "{}: {frames} frames, {} keyframes, {} keyframe observations used, {dense_checks} dense checks, \
             min eigenvalue / max diag {worst_eig:.2e}, asymmetry {worst_asym:.2e}, failure {:?}",
            v.id(),
            stats.keyframes,
            stats.keyframe_obs_used,
            trace.failure
        );
        assert!(trace.failure.is_none(), "{}: {:?}", v.id(), trace.failure);
        assert!(frames > 15_000, "{}: only {frames} frames", v.id());
        assert!(worst_eig >= -1e-9, "{}: eigenvalue {worst_eig:e}", v.id());
        assert!(worst_asym <= 1e-9, "{}: asymmetry {worst_asym:e}", v.id());
    }
}
