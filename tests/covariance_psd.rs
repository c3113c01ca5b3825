//! The covariance stays symmetric and positive semi-definite at every step of a
//! run (here the first 90 s of `vicon_loops`, with keyframes and loop closures;
//! `testbed` reports the same check for a full run).

mod common;

use estimator::Variant;
use nalgebra::DMatrix;
use testbed::runner::{self, RunOptions};

/// Smallest eigenvalue relative to the largest diagonal entry, and the largest asymmetry.
fn psd_margin(p: &DMatrix<f64>) -> (f64, f64) {
    let asym = (p - p.transpose()).abs().max();
    let scale = p.diagonal().max().max(1e-300);
    let eig = p.clone().symmetric_eigen();
    (eig.eigenvalues.min() / scale, asym / scale)
}

#[test]
fn covariance_is_symmetric_psd_at_every_frame() {
    let mut scenario = common::scenario("vicon_loops");
    scenario.trajectory.laps = 8; // about 100 s
    let data = runner::simulate(&scenario, 0).unwrap();
    let t_end = 90_000_000_000i64;
    let data = runner::SensorData {
        frames: data
            .frames
            .iter()
            .filter(|f| f.t_ns <= t_end)
            .cloned()
            .collect(),
        ..data
    };
    for v in [Variant::Schmidt, Variant::FullLoops] {
        let mut frames = 0usize;
        let mut worst_eig = f64::INFINITY;
        let mut worst_asym: f64 = 0.0;
        let mut max_keyframes = 0;
        let trace = runner::run_estimator_observed(
            &scenario,
            &data,
            v,
            &RunOptions::default(),
            &mut |est| {
                let cov = est.covariance().expect("initialized");
                let p = cov.to_dense();
                // Every frame: symmetric, and P + 1e-9·scale·I is positive definite
                // (P itself is singular right after cloning: the newest clone equals
                // the IMU pose until the next propagation). Every 10th frame: the
                // smallest eigenvalue.
                let scale = p.diagonal().max();
                let asym = (&p - p.transpose()).abs().max() / scale;
                worst_asym = worst_asym.max(asym);
                let n = p.nrows();
                let jittered = &p + DMatrix::<f64>::identity(n, n) * (1e-9 * scale);
                assert!(
                    jittered.cholesky().is_some(),
                    "not positive semi-definite at frame {frames}"
                );
                if frames.is_multiple_of(10) {
                    let (eig, _) = psd_margin(&p);
                    worst_eig = worst_eig.min(eig);
                }
                max_keyframes = max_keyframes.max(cov.num_keyframes());
                frames += 1;
                assert!(
                    p.iter().all(|x| x.is_finite()),
                    "non-finite covariance at frame {frames}"
                );
            },
        );
        eprintln!(
            "{}: {frames} frames, {max_keyframes} keyframes, min eigenvalue/scale {worst_eig:.3e}, max asymmetry/scale {worst_asym:.3e}",
            v.id()
        );
        assert!(trace.failure.is_none(), "{:?}", trace.failure);
        assert!(frames > 1500);
        assert!(max_keyframes > 20, "the run must exercise keyframes");
        assert!(
            worst_eig > -1e-9,
            "{}: covariance lost PSD: {worst_eig:e}",
            v.id()
        );
        assert!(
            worst_asym < 1e-12,
            "{}: covariance lost symmetry: {worst_asym:e}",
            v.id()
        );
    }
}
