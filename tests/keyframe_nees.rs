//! The keyframes' own NEES over time (ignored: about 4 min): every frame,
//! each keyframe's estimate against the truth at its time with its 6×6
//! block of the covariance, run-averaged in 10 s bins, for schmidt and
//! full_loops on `phone_imu` (10 runs, independent keyframe pixels), with
//! the Jacobians at the estimates and at the true states
//! (`--jacobians-at-truth`). The table of `reports/phone_imu/README.md`
//! ("The keyframes themselves"):
//!
//! `cargo test --release --test keyframe_nees -- --ignored --nocapture`

mod common;

use estimator::{StateVar, Variant};
use nalgebra::{Matrix3, Vector3};
use testbed::keyframe_pixels::KeyframePixels;
use testbed::metrics::{PoseSample, pose_error};
use testbed::runner::{self, RunOptions};

const RUNS: u64 = 10;
const BIN_S: f64 = 10.0;

/// Per bin: sum of position NEES, of squared error, of the σ² trace, count.
type Bins = Vec<[f64; 4]>;

fn keyframe_bins(variant: Variant, options: &RunOptions) -> Bins {
    let sc = common::scenario("phone_imu");
    let mut bins: Bins = Vec::new();
    for run in 0..RUNS {
        let data = runner::simulate(&sc, run).expect("simulate");
        let t0 = data.frames_delivered()[0].t_ns;
        runner::run_estimator_observed(&sc, &data, variant, options, &mut |est| {
            let b = ((est.state().t_ns - t0) as f64 * 1e-9 / BIN_S) as usize;
            if bins.len() <= b {
                bins.resize(b + 1, [0.0; 4]);
            }
            let cov = est.covariance().expect("initialized");
            for k in est.keyframes() {
                let truth = runner::pose_of_truth(&data.sim.truth_at(k.t_ns));
                let estimate = PoseSample::new(k.t_ns, k.rot_world_from_imu, k.p_imu_in_world);
                let (_, dp): (Vector3<f64>, Vector3<f64>) = pose_error(&estimate, &truth);
                let var = StateVar::Keyframe(k.index);
                let p: Matrix3<f64> = cov.block(var, var).fixed_view::<3, 3>(3, 3).into_owned();
                let chol = p.cholesky().expect("keyframe position covariance");
                bins[b][0] += dp.dot(&chol.solve(&dp));
                bins[b][1] += dp.norm_squared();
                bins[b][2] += p.trace();
                bins[b][3] += 1.0;
            }
        });
    }
    bins
}

#[test]
#[ignore = "about 4 min: the keyframe-NEES table of reports/phone_imu"]
fn keyframe_nees_over_time_on_phone_imu() {
    let mut last = Vec::new();
    for at_truth in [false, true] {
        let options = RunOptions {
            keyframe_pixels: KeyframePixels::Independent,
            jacobians_at_truth: at_truth,
            ..Default::default()
        };
        for v in [Variant::Schmidt, Variant::FullLoops] {
            let bins = keyframe_bins(v, &options);
            let label = if at_truth {
                "at the true states"
            } else {
                "at the estimates"
            };
            println!(
                "{} ({label}): keyframe position NEES, RMS error / RMS σ (cm)",
                v.id()
            );
            for (i, b) in bins.iter().enumerate().filter(|(_, b)| b[3] > 0.0) {
                println!(
                    "  {:>3}-{:>3} s  NEES {:.2}  {:.1} / {:.1}",
                    i as f64 * BIN_S,
                    (i + 1) as f64 * BIN_S,
                    b[0] / b[3],
                    100.0 * (b[1] / b[3]).sqrt(),
                    100.0 * (b[2] / b[3]).sqrt()
                );
            }
            last.push((v, at_truth, bins));
        }
    }
    // The last full bin: full_loops' keyframes are overconfident at the
    // estimates and not at the true states.
    let nees = |v: Variant, t: bool| {
        let (_, _, bins) = last
            .iter()
            .find(|(w, u, _)| *w == v && *u == t)
            .expect("run");
        let b = bins
            .iter()
            .rev()
            .find(|b| b[3] > 1000.0)
            .expect("a full bin");
        b[0] / b[3]
    };
    assert!(nees(Variant::FullLoops, false) > 5.0);
    assert!(nees(Variant::FullLoops, true) < 4.0);
}
