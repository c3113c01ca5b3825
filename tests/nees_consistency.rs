//! Monte-Carlo NEES consistency on `quick_loop` (20 runs), with negative controls.
//!
//! The statistic is the Monte-Carlo average NEES (3 DoF, orientation and
//! position separately), averaged over time after a 5 s warm-up, compared with
//! the two-sided 95% χ² band of the Monte-Carlo average for 20 runs,
//! `[χ²₆₀(0.025)/20, χ²₆₀(0.975)/20] = [2.02, 4.16]`.
//!
//! - `msckf`, `full_loops` and `schmidt` must be inside the band;
//! - `exact_keyframes` (keyframes treated as exact) must be above it;
//! - negative control: an MSCKF told the IMU noise is 10x smaller than it is must be above it.

use estimator::Variant;
use rayon::prelude::*;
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

fn inside(e: &EstimatorSummary) -> bool {
    let [lo, hi] = e.nees_band;
    (lo..=hi).contains(&e.nees_pos) && (lo..=hi).contains(&e.nees_ori)
}

fn describe(id: &str, e: &EstimatorSummary) -> String {
    format!(
        "{id}: nees_pos {:.2}, nees_ori {:.2}, band [{:.2}, {:.2}], rmse {:.3} m, diverged {}",
        e.nees_pos, e.nees_ori, e.nees_band[0], e.nees_band[1], e.rmse_pos_m, e.diverged_runs
    )
}

#[test]
fn four_estimators_nees_on_quick_loop() {
    let s = monte_carlo(&Variant::ALL, &RunOptions::default());
    for (id, e) in &s.estimators {
        eprintln!("{}", describe(id, e));
    }
    for id in ["msckf", "full_loops", "schmidt"] {
        let e = &s.estimators[id];
        assert_eq!(e.diverged_runs, 0, "{}", describe(id, e));
        assert!(inside(e), "{} is outside the 95% band", describe(id, e));
    }
    let e = &s.estimators["exact_keyframes"];
    assert!(
        e.nees_pos > e.nees_band[1] || e.nees_ori > e.nees_band[1],
        "{}: treating keyframes as exact should make the filter overconfident",
        describe("exact_keyframes", e)
    );
    // Loop closures must actually have happened for the comparison to mean anything.
    assert!(s.estimators["schmidt"].loop_closures > 0.0);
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
