//! Monte-Carlo NEES consistency on `quick_loop` (20 runs), with negative
//! controls on both sides.
//!
//! Two checks per estimator:
//! - the reported one: the Monte-Carlo average NEES (3 DoF, orientation and
//!   position separately), averaged over time after a 5 s warm-up, inside the
//!   two-sided 95% χ² band of the Monte-Carlo average for 20 runs,
//!   `[χ²₆₀(0.025)/20, χ²₆₀(0.975)/20] = [2.02, 4.16]` (the OpenVINS
//!   convention, conservative for a time average);
//! - the sharp one (`testbed::metrics::sharp`): 3 inside the 95% interval of
//!   the time average computed over the runs as independent batches, and the
//!   fraction of steps inside the per-step band above its floor.
//!
//! - `msckf`, `full_loops` and `schmidt` pass both, with the keyframe
//!   detector's independent pixels (the model the filter assumes) and with the
//!   reused keyframe pixels (today's default);
//! - `exact_keyframes` (keyframes treated as exact) fails both;
//! - a filter told σ × 0.85 (overconfident) and σ × 1.2 (underconfident)
//!   fails the sharp check, for `msckf`, `full_loops` and `schmidt`;
//! - an MSCKF told the IMU noise is 10x smaller than it is fails the band.

mod common;

use estimator::Variant;
use rayon::prelude::*;
use testbed::keyframe_pixels::KeyframePixels;
use testbed::runner::{self, RunOptions, RunResult};
use testbed::scenario::Scenario;
use testbed::summary::{self, EstimatorSummary};

const RUNS: u64 = 20;

fn monte_carlo(variants: &[Variant], options: &RunOptions) -> testbed::summary::Summary {
    let scenario = Scenario::builtin();
    let results: Vec<RunResult> = (0..RUNS)
        .into_par_iter()
        .map(|k| {
            runner::run_once(&scenario, k, variants, options)
                .expect("run")
                .0
        })
        .collect();
    summary::summarize(&results)
}

fn describe(id: &str, e: &EstimatorSummary) -> String {
    let sharp = |c: &Option<testbed::metrics::SharpNees>| {
        c.as_ref()
            .map(|c| {
                format!(
                    "CI [{:.2}, {:.2}] inside {:.3} (floor {:.3}, τ {:.0} steps) {}",
                    c.ci[0],
                    c.ci[1],
                    c.inside_fraction,
                    c.inside_floor,
                    c.autocorrelation_steps,
                    if c.pass { "pass" } else { "fail" }
                )
            })
            .unwrap_or_else(|| "-".into())
    };
    format!(
        "{id}: nees_pos {:.2}, nees_ori {:.2}, band [{:.2}, {:.2}], rmse {:.3} m, diverged {}; sharp position {}; orientation {}; consistent {:?}",
        e.nees_pos,
        e.nees_ori,
        e.nees_band[0],
        e.nees_band[1],
        e.rmse_pos_m,
        e.diverged_runs,
        sharp(&e.nees_sharp_pos),
        sharp(&e.nees_sharp_ori),
        e.nees_consistent
    )
}

fn four_estimators(keyframe_pixels: KeyframePixels) {
    let options = RunOptions {
        keyframe_pixels,
        ..RunOptions::default()
    };
    let s = monte_carlo(&Variant::ALL, &options);
    for (id, e) in &s.estimators {
        eprintln!("[{}] {}", keyframe_pixels.id(), describe(id, e));
    }
    for id in ["msckf", "full_loops", "schmidt"] {
        let e = &s.estimators[id];
        assert_eq!(e.diverged_runs, 0, "{}", describe(id, e));
        assert!(
            common::inside_band(e),
            "{} is outside the 95% band",
            describe(id, e)
        );
        assert_eq!(
            e.nees_consistent,
            Some(true),
            "{} fails the sharp check",
            describe(id, e)
        );
    }
    let e = &s.estimators["exact_keyframes"];
    assert!(
        e.nees_pos > e.nees_band[1] || e.nees_ori > e.nees_band[1],
        "{}: treating keyframes as exact should make the filter overconfident",
        describe("exact_keyframes", e)
    );
    assert_eq!(
        e.nees_consistent,
        Some(false),
        "{}",
        describe("exact_keyframes", e)
    );
    // Loop closures must actually have happened for the comparison to mean anything.
    assert!(s.estimators["schmidt"].loop_closures > 0.0);
}

#[test]
fn four_estimators_nees_with_independent_keyframe_pixels() {
    four_estimators(KeyframePixels::Independent);
}

#[test]
fn four_estimators_nees_with_reused_keyframe_pixels() {
    four_estimators(KeyframePixels::Reused);
}

/// The filter told σ × K for every noise (IMU and pixels): K = 0.85 makes its
/// covariance about 28 % too small, K = 1.2 about 44 % too large. The
/// conservative band passes K = 1.2; the sharp check must fail both.
#[test]
fn sharp_check_fails_filters_told_the_wrong_noise() {
    for k in [0.85, 1.2] {
        let options = RunOptions {
            filter_noise_scale: k,
            keyframe_pixels: KeyframePixels::Independent,
            ..RunOptions::default()
        };
        let s = monte_carlo(
            &[Variant::Msckf, Variant::FullLoops, Variant::Schmidt],
            &options,
        );
        assert_eq!(s.filter_noise_scale, k);
        for (id, e) in &s.estimators {
            eprintln!("[K = {k}] {}", describe(id, e));
        }
        for (id, e) in &s.estimators {
            assert_eq!(
                e.nees_consistent,
                Some(false),
                "the sharp check must fail a filter told σ × {k}: {}",
                describe(id, e)
            );
        }
    }
}

#[test]
fn negative_control_imu_noise_assumed_ten_times_too_small() {
    let options = RunOptions {
        imu_noise_scale: 0.1,
        ..RunOptions::default()
    };
    let s = monte_carlo(&[Variant::Msckf], &options);
    let e = &s.estimators["msckf"];
    eprintln!("{}", describe("msckf (IMU noise x0.1)", e));
    assert!(
        e.diverged_runs > 0 || e.nees_pos > e.nees_band[1] || e.nees_ori > e.nees_band[1],
        "the NEES check must fail for a filter that assumes 10x too little IMU noise: {}",
        describe("msckf", e)
    );
}
